#!/usr/bin/env python3
"""What the live viewer costs: lockstep training throughput without it, with it and no client,
and with one Foxglove client subscribed to every channel.

Runs ``./run.sh --no-record --episodes N --seed S`` three ways, in rotating order ``--rounds``
times so the shared machine's changing load falls on all alike: ``off`` (no viewer), ``idle``
(``--view``, nobody connected) and ``client`` (``--view`` and Foxglove's own client,
tests/foxglove_client/client.js in ``count`` mode, subscribed to every advertised channel: every
ROS topic and every derived channel, more than a layout shows). The seed makes every run do the
same work (checked). The throughput is the agent's own ``steps_per_s`` from ``summary.json``.
The CPU time of every node is sampled from ``/proc``: the viewer's CPU as a share of the other
nodes' is what it takes from a CPU-bound graph, a measure much less noisy than steps/s on a
shared machine.

    bash -c 'source scripts/setup_env.sh && sapi_setup && \
        nice -n 10 python bench/viewer_overhead.py'

``--record`` runs the same three modes with recording on (``./run.sh`` as it is by default):
``off`` is then the recorder alone, and ``--view`` starts ``recorder_viewer_node``, the viewer
in the recorder's process forwarding the bytes the recorder takes; its CPU is the recorder's
and the viewer's together, so the viewer's share is not printed, only the CPU of all nodes.

Cost = 1 - mean(steps/s of a mode) / mean(steps/s off); targets: idle not measurable, one client
<= 5 % (issue 19). On a shared machine the steps/s of equal runs spread widely (printed), so
the script also prints the CPU all nodes spent for the same work against the runs without a
viewer. Prints a markdown table and writes ``<work-dir>/viewer_overhead.json``.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from graph_runs import ROOT, cpu_seconds, rotating_order, run_graph

CLIENT = ROOT / 'tests' / 'foxglove_client' / 'client.js'
MODES = ('off', 'idle', 'client')
TARGET_CLIENT = 0.05
RECORD_SHARE = ' (the recorder process with the viewer less the recorder alone)'
NODES = ('sim_node', 'monitor_node', 'agent_node', 'viewer_node', 'recorder_node',
         'recorder_viewer_node')


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(('127.0.0.1', port)) == 0


def run_once(work: Path, label: str, mode: str, args: argparse.Namespace) -> dict:
    run_dir = work / label
    port = free_port()
    argv = [str(ROOT / 'run.sh'), '--map', args.map, '--episodes', str(args.episodes),
            '--seed', str(args.seed), '--max-episode-steps', str(args.max_episode_steps),
            '--run-dir', str(run_dir), *(['--bag-dir', str(work / 'bags')] if args.record
                                         else ['--no-record'])]
    if mode != 'off':
        argv += ['--view', str(port)]
    client_out = work / f'{label}.client.jsonl'
    clients = []

    def connect_client() -> None:
        if mode == 'client' and not clients and listening(port):
            clients.append(subprocess.Popen(
                ['node', str(CLIENT), 'count', f'ws://127.0.0.1:{port}', str(args.timeout)],
                stdout=open(client_out, 'w'), stderr=subprocess.STDOUT,
                start_new_session=True))

    try:
        run = run_graph('viewer_overhead', label, argv, run_dir, work / f'{label}.log',
                        args.timeout, NODES, while_running=connect_client)
    finally:
        client_cpu = [cpu_seconds(client.pid) for client in clients]
        for client in clients:
            client.send_signal(signal.SIGTERM)
            client.wait(10)
    summary, cpu = run.summary, run.cpu_s
    result = {'label': label, 'mode': mode, 'steps_per_s': summary['steps_per_s'],
              'env_steps': summary['env_steps'], 'updates': summary['updates'],
              'agent_wall_s': summary['wall_time_s'], 'cpu_s': cpu}
    graph_cpu = sum(v for n, v in cpu.items() if n not in ('viewer_node',
                                                              'recorder_viewer_node'))
    # The viewer's CPU as a share of the graph's: what it takes from training where the graph
    # is CPU-bound, and far less noisy on a shared machine than steps/s.
    result['viewer_cpu_share'] = round(cpu.get('viewer_node', 0.0) / max(graph_cpu, 1e-9), 4)
    if mode == 'client':
        counts = [json.loads(line) for line in client_out.read_text().splitlines()
                  if line.startswith('{"event":"counts"')]
        if not counts or counts[-1]['messages'] == 0:
            raise SystemExit(f'viewer_overhead: {label}: the client received nothing; see '
                             f'{client_out}')
        result['client'] = counts[-1]
        # the Foxglove client runs on this machine too (on a robot it would be elsewhere)
        result['client_cpu_s'] = client_cpu[0] if client_cpu else None
    print(f'  {label:<10} {result["steps_per_s"]:7.1f} steps/s  {result["env_steps"]} steps  '
          f'cpu {result["cpu_s"]}  {result.get("client", "")}', flush=True)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rounds', type=int, default=3,
                        help='rounds of the three modes, order rotating (default: 3)')
    parser.add_argument('--episodes', type=int, default=15, help='episodes per run (default: 15)')
    parser.add_argument('--max-episode-steps', type=int, default=500)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--map', default='map2_easy')
    parser.add_argument('--timeout', type=float, default=600.0)
    parser.add_argument('--work-dir', type=Path, default=None)
    parser.add_argument('--warmup', type=int, default=1,
                        help='runs without a viewer first, not counted: the first run after '
                             'a quiet spell is the slowest (default: 1)')
    parser.add_argument('--record', action='store_true',
                        help='record in every run (off = the recorder alone; --view then runs '
                             'the viewer in the recorder\'s process)')
    args = parser.parse_args(argv)
    work = (args.work_dir or Path(tempfile.mkdtemp(prefix='viewer_overhead_'))).resolve()
    work.mkdir(parents=True, exist_ok=True)
    print(f'viewer_overhead: {args.rounds} rounds of ./run.sh '
          f'{"" if args.record else "--no-record "}--map {args.map} '
          f'--episodes {args.episodes} --seed {args.seed} [--view [+ client]]; in {work}',
          flush=True)
    for index in range(args.warmup):
        run_once(work, f'warmup{index}', 'off', args)
    runs = [run_once(work, f'{index}_{mode}', mode, args)
            for index, mode in rotating_order(MODES, args.rounds)]
    work_done = {(r['env_steps'], r['updates']) for r in runs}
    if len(work_done) != 1:
        print(f'viewer_overhead: warning: runs did different work: {sorted(work_done)}',
              file=sys.stderr)
    mean = {m: statistics.mean(r['steps_per_s'] for r in runs if r['mode'] == m) for m in MODES}
    cost = {m: round(1.0 - mean[m] / mean['off'], 4) for m in ('idle', 'client')}
    nodes = [n for n in NODES if any(n in r['cpu_s'] for r in runs)]
    print(f'\n| run | viewer | env steps | agent wall (s) | steps/s | CPU s: {", ".join(nodes)} '
          f'| viewer CPU / graph CPU | client messages | client CPU s |')
    print('|---|---|---|---|---|---|---|---|---|')
    for r in runs:
        cpu_text = ', '.join(str(r['cpu_s'].get(n, '-')) for n in nodes)
        print(f'| {r["label"]} | {r["mode"]} | {r["env_steps"]} | {r["agent_wall_s"]} | '
              f'{r["steps_per_s"]} | {cpu_text} | {r["viewer_cpu_share"]:.1%} | '
              f'{r.get("client", {}).get("messages", "")} | {r.get("client_cpu_s") or ""} |')
    share = {m: statistics.mean(r['viewer_cpu_share'] for r in runs if r['mode'] == m)
             for m in ('idle', 'client')}
    # The same work in every run: the CPU of all nodes (the viewer's included) per mode against
    # the runs without a viewer is what the viewer adds, far steadier than steps/s here.
    total = {m: statistics.mean(sum(r['cpu_s'].values()) for r in runs if r['mode'] == m)
             for m in MODES}
    extra_cpu = {m: round(total[m] / total['off'] - 1.0, 4) for m in ('idle', 'client')}
    if args.record:
        # the viewer's CPU: its process (the recorder's) against the recorder alone
        recorder = statistics.mean(r['cpu_s'].get('recorder_node', 0.0) for r in runs
                                   if r['mode'] == 'off')
        share = {m: statistics.mean(r['cpu_s'].get('recorder_viewer_node', 0.0) - recorder
                                    for r in runs if r['mode'] == m) / total['off']
                 for m in ('idle', 'client')}
    off = [r['steps_per_s'] for r in runs if r['mode'] == 'off']
    spread = (max(off) - min(off)) / statistics.mean(off)
    print(f'\nmean steps/s: off {mean["off"]:.1f} (runs {min(off)}..{max(off)}: spread '
          f'{spread:.0%} of the mean), idle {mean["idle"]:.1f} (cost {cost["idle"]:.1%}), one '
          f'client {mean["client"]:.1f} (cost {cost["client"]:.1%}; target <= '
          f'{TARGET_CLIENT:.0%}: {"met" if cost["client"] <= TARGET_CLIENT else "NOT met"}'
          f'{", within the spread" if abs(cost["client"]) < spread else ""})'
          f'\nviewer CPU / graph CPU: idle {share["idle"]:.1%} (its start-up included), one '
          f'client {share["client"]:.1%}'
          f'{RECORD_SHARE if args.record else ""}'
          f'\nCPU of all nodes for the same work, against no viewer: idle '
          f'{extra_cpu["idle"]:+.1%}, one client {extra_cpu["client"]:+.1%}')
    (work / 'viewer_overhead.json').write_text(json.dumps(
        {'runs': runs, 'mean_steps_per_s': mean, 'cost': cost, 'viewer_cpu_share': share,
         'extra_cpu': extra_cpu, 'off_spread': round(spread, 4)},
        indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
