"""Ctrl-C that lands inside rclpy's C++ take: every node still exits cleanly (status 0).

When SIGINT arrives while ``take_response`` (or any take) is building the Python message, the
KeyboardInterrupt is raised in the message constructor that C++ called, and rclpy reports it
as a ``SystemError`` caused by the KeyboardInterrupt (seen once in CI, agent_node's Ctrl-C
test, exit status 1 with a traceback). The race cannot be timed from a test, so each node's
``main`` runs in a child process whose spin raises exactly that error; a SystemError with any
other cause must still propagate.
"""

import os
import subprocess
import sys

import pytest

SCRIPT = '''
import sys
import rclpy
import rclpy.executors

cause = sys.argv[1]


def interrupted_take(*args, **kwargs):
    try:
        raise KeyboardInterrupt if cause == 'sigint' else ValueError('a real bug')
    except (KeyboardInterrupt, ValueError) as error:
        raise SystemError('take_response returned a result with an exception set') from error


rclpy.spin = interrupted_take
rclpy.executors.SingleThreadedExecutor.spin_once = interrupted_take
module = __import__(sys.argv[2], fromlist=['main'])
module.main(sys.argv[3:])
print('main returned', flush=True)
'''

NODES = [
    ('crm_agent.agent_node', ['agent_node']),
    ('automaton_monitor.monitor_node', ['monitor_node', '--ros-args', '-p', 'task:=blue,green']),
    ('sapientino_sim.sim_node', ['sim_node']),
    ('sapientino_bag.recorder_node', ['recorder_node']),
]


def run_main(tmp_path, cause: str, module: str, args: list[str]):
    from sapientino_launch.ros_domain import reserve_domain

    lease = reserve_domain()
    try:
        env = {**os.environ, **lease.env()}
        return subprocess.run([sys.executable, '-c', SCRIPT, cause, module, *args],
                              cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=90)
    finally:
        lease.release()


@pytest.mark.parametrize('module, args', NODES, ids=[m.split('.')[1] for m, _ in NODES])
def test_sigint_inside_a_take_exits_cleanly(tmp_path, module, args):
    proc = run_main(tmp_path, 'sigint', module, args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'main returned' in proc.stdout
    assert 'Traceback' not in proc.stderr


def test_a_system_error_with_another_cause_still_fails(tmp_path):
    proc = run_main(tmp_path, 'bug', 'sapientino_sim.sim_node', ['sim_node'])
    assert proc.returncode != 0
    assert 'a real bug' in proc.stderr and 'main returned' not in proc.stdout
