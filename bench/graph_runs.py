"""Shared by the benchmarks that run the ROS graph through ``./run.sh`` and watch its nodes.

bench/record_overhead.py, bench/viewer_overhead.py and bench/soak.py start ``./run.sh`` runs,
find the run's node processes in ``/proc`` (their command lines name the run folder) and sample
their CPU time or resident memory while the run goes on. The overhead benchmarks run several
modes in rotating order (:func:`rotating_order`) so that a shared machine's changing load falls
on every mode alike, and read each run's throughput from its ``summary.json``.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODES = ('sim_node', 'monitor_node', 'agent_node', 'recorder_node', 'viewer_node')


def node_processes(run_dir: Path, nodes: Sequence[str] = NODES) -> dict[str, int]:
    """{node label: pid} of the nodes started for ``run_dir``; the label is the executable,
    with ``_<namespace>`` for a namespaced node (``agent_node``, ``sim_node_robot2``)."""
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        args = [a.decode(errors='replace') for a in cmdline if a]
        if not args or not any(str(run_dir) in a for a in args):
            continue
        executable = Path(args[0]).name
        if executable.startswith('python') and len(args) > 1:
            executable = Path(args[1]).name
        if executable not in nodes:
            continue
        namespace = next((a.split(':=/', 1)[1] for a in args if a.startswith('__ns:=/')), '')
        found[f'{executable}{"_" + namespace if namespace else ""}'] = int(entry.name)
    return found


def cpu_seconds(pid: int) -> float | None:
    """CPU seconds (user + system) of a live process so far; None once it is gone."""
    try:
        # the command name may contain spaces and ')': split after its last ')'
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def rss_mib(pid: int) -> float | None:
    """Resident memory (MiB) of a live process; None once it is gone."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return None
    match = re.search(r'^VmRSS:\s+(\d+) kB', status, re.MULTILINE)
    return int(match.group(1)) / 1024 if match else None


def node_cpu_seconds(run_dir: Path, nodes: Sequence[str] = NODES) -> dict[str, float]:
    """CPU seconds so far of each live node of ``run_dir``."""
    found = {}
    for label, pid in node_processes(run_dir, nodes).items():
        value = cpu_seconds(pid)
        if value is not None:
            found[label] = value
    return found


def rotating_order(modes: Sequence[str], rounds: int) -> list[tuple[int, str]]:
    """``(round, mode)`` for ``rounds`` rounds, each round's order rotated by one (with two
    modes: alternating), so that no mode always runs first or last."""
    return [(index, mode) for index in range(rounds)
            for mode in (*modes[index % len(modes):], *modes[:index % len(modes)])]


def stop_group(proc: subprocess.Popen, sig: int = signal.SIGKILL, wait_s: float = 120.0) -> None:
    """Send ``sig`` to ``proc``'s process group (started with ``start_new_session``) and wait;
    SIGKILL if it is still there after ``wait_s``."""
    if proc.poll() is not None:
        return
    os.killpg(proc.pid, sig)
    try:
        proc.wait(wait_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@dataclass
class GraphRun:
    """One finished ``./run.sh`` run: its summary.json and the last CPU sample of each node."""

    label: str
    summary: dict
    cpu_s: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0


def run_graph(prog: str, label: str, argv: list[str], run_dir: Path, log_path: Path,
              timeout_s: float, nodes: Sequence[str] = NODES, poll_s: float = 0.2,
              while_running: Callable[[], None] | None = None) -> GraphRun:
    """Run ``argv`` (``./run.sh ...`` with ``--run-dir run_dir``) to its end, sampling its
    nodes' CPU every ``poll_s`` (the last sample before each exits counts) and calling
    ``while_running()`` between samples; SystemExit naming ``prog`` and the log when it fails
    or runs over ``timeout_s``."""
    cpu: dict[str, float] = {}
    started = time.monotonic()
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            while proc.poll() is None:
                if time.monotonic() - started > timeout_s:
                    raise SystemExit(f'{prog}: {label} ran over {timeout_s:.0f} s; '
                                     f'see {log_path}')
                if while_running is not None:
                    while_running()
                cpu.update(node_cpu_seconds(run_dir, nodes))
                time.sleep(poll_s)
        finally:
            stop_group(proc)
    summary_path = run_dir / 'summary.json'
    if proc.returncode != 0 or not summary_path.exists():
        raise SystemExit(f'{prog}: {label} failed (exit {proc.returncode}); see {log_path}')
    return GraphRun(label, json.loads(summary_path.read_text()),
                    {n: round(v, 2) for n, v in sorted(cpu.items())},
                    round(time.monotonic() - started, 1))
