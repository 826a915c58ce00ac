"""Start ROS executables as child processes and guarantee none outlives its parent.

No ROS here: this is what ``ros2 run`` / ``ros2 launch`` do for us, reduced to what the
project needs. Each child gets its own process group and ``PR_SET_PDEATHSIG`` so that it is
killed by the kernel if the parent dies without cleaning up (even on SIGKILL).
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """preexec_fn: the kernel sends SIGTERM to the child when its parent exits."""
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    os.setpgid(0, 0)


def find_executable(package: str, executable: str) -> Path:
    """Find ``lib/<package>/<executable>`` under the package's prefix, like ``ros2 run``."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / 'lib' / package / executable
    if not path.is_file():
        raise FileNotFoundError(f'no executable {executable!r} in package {package!r} ({path})')
    return path


def ros_args(node_name: str | None = None, namespace: str | None = None,
             params: dict | None = None, remaps: dict | None = None) -> list[str]:
    """Build a ``--ros-args`` argument list (node name, namespace, -p and -r options)."""
    args = ['--ros-args']
    if node_name:
        args += ['-r', f'__node:={node_name}']
    if namespace:
        args += ['-r', f'__ns:={namespace}']
    for key, value in (remaps or {}).items():
        args += ['-r', f'{key}:={value}']
    for key, value in (params or {}).items():
        if isinstance(value, bool):
            value = 'true' if value else 'false'
        args += ['-p', f'{key}:={value}']
    return args


@dataclass
class ManagedProcess:
    name: str
    popen: subprocess.Popen
    log_path: Path | None = None
    argv: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    inherit_output: bool = False
    restarts: int = 0          # how often :meth:`ProcessGroup.restart` brought it back

    def alive(self) -> bool:
        return self.popen.poll() is None


@dataclass
class ProcessGroup:
    """A set of child processes stopped together: SIGINT, then SIGTERM, then SIGKILL."""

    env: dict[str, str] = field(default_factory=lambda: dict(os.environ))
    log_dir: Path | None = None
    processes: list[ManagedProcess] = field(default_factory=list)
    #: Append to the children's logs (a resumed run keeps what the earlier one logged).
    append_logs: bool = False

    def start(self, name: str, argv: list[str], extra_env: dict | None = None,
              inherit_output: bool = False) -> ManagedProcess:
        env = dict(self.env)
        env.update(extra_env or {})
        env.setdefault('PYTHONUNBUFFERED', '1')
        log_path = None
        if not inherit_output and self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log_path = self.log_dir / f'{name}.log'
        mode = 'ab' if self.append_logs else 'wb'
        proc = ManagedProcess(name, self._spawn(argv, env, inherit_output, log_path, mode),
                              log_path, list(argv), env, inherit_output)
        self.processes.append(proc)
        return proc

    def restart(self, proc: ManagedProcess) -> ManagedProcess:
        """Start a dead child again with the same command line and environment (what a
        launch file's ``respawn`` does); its log continues after a marker line."""
        if proc.alive():
            raise RuntimeError(f'{proc.name} is still running (pid {proc.popen.pid})')
        try:  # anything the dead child left in its process group
            os.killpg(proc.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if proc.log_path is not None:
            with open(proc.log_path, 'ab') as log:
                log.write(f'\n--- {proc.name} exited with code {proc.popen.returncode}; '
                          f'restarted ---\n'.encode())
        proc.popen = self._spawn(proc.argv, proc.env, proc.inherit_output, proc.log_path, 'ab')
        proc.restarts += 1
        return proc

    @staticmethod
    def _spawn(argv: list[str], env: dict, inherit_output: bool, log_path: Path | None,
               log_mode: str) -> subprocess.Popen:
        stdout = stderr = None
        if not inherit_output:
            if log_path is not None:
                stdout = open(log_path, log_mode)  # noqa: SIM115 - closed with the process
                stderr = subprocess.STDOUT
            else:
                stdout = subprocess.DEVNULL
                stderr = subprocess.DEVNULL
        popen = subprocess.Popen(argv, env=env, stdout=stdout, stderr=stderr,
                                 stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        if stdout not in (None, subprocess.DEVNULL):
            stdout.close()
        return popen

    def start_node(self, name: str, package: str, executable: str, args: list[str] = (),
                   **kwargs) -> ManagedProcess:
        argv = [str(find_executable(package, executable)), *args]
        return self.start(name, argv, **kwargs)

    def start_python(self, name: str, module_or_script: str, args: list[str] = (),
                     **kwargs) -> ManagedProcess:
        """Run a Python script (path) or module (dotted name) with this interpreter."""
        if module_or_script.endswith('.py'):
            argv = [sys.executable, module_or_script, *args]
        else:
            argv = [sys.executable, '-m', module_or_script, *args]
        return self.start(name, argv, **kwargs)

    def dead(self) -> list[ManagedProcess]:
        return [p for p in self.processes if not p.alive()]

    def stop(self, timeout: float = 5.0) -> None:
        """Stop every child: SIGINT (lets nodes save), then SIGTERM, then SIGKILL."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 2.0),
                          (signal.SIGKILL, 2.0)):
            alive = [p for p in self.processes if p.alive()]
            if not alive:
                break
            for proc in alive:
                try:
                    os.killpg(proc.popen.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for proc in alive:
                remaining = max(0.0, deadline - time.monotonic())
                try:
                    proc.popen.wait(remaining)
                except subprocess.TimeoutExpired:
                    pass
        # Reap anything left in the children's process groups (grandchildren).
        for proc in self.processes:
            try:
                os.killpg(proc.popen.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    def __enter__(self) -> 'ProcessGroup':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def tail(path: Path | None, lines: int = 20) -> str:
    """The last lines of a child's log, for error messages."""
    if path is None or not path.exists():
        return ''
    return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
