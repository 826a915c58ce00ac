"""Swap the robot: a trained policy drives a third-party robot that only speaks the contract.

The robot is examples/third_party_robot.py: its own unicycle model, real-time odometry on a
timer, colour events only on entering a coloured cell, no import of any project package. It
publishes under its own names (``/my_robot/odom``, ``/my_robot/floor_colour``, listens on
``/my_robot/cmd_vel``); the monitor and the agent run in namespace ``/robot1`` and are pointed
at the robot's topics with plain ROS remaps. Nothing of the simulator runs.
"""

from __future__ import annotations

import ast
import fcntl
import json
import sys
from pathlib import Path

import pytest
import torch

from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32

from sapientino_launch.process_group import ros_args

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'examples' / 'third_party_robot.py'
PROJECT_PACKAGES = {'sapientino_sim', 'automaton_monitor', 'crm_agent', 'sapientino_bag',
                    'sapientino_launch'}
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STARTUP_TIMEOUT = 60.0  # s: torch and flloat imports on a loaded 2-core machine


@pytest.fixture(scope='module')
def trained_checkpoint(tmp_path_factory) -> Path:
    """A map2_easy policy solved by the headless trainer's evaluation (>= 95 % greedy success
    over 101 starts); about 20 s here. Trained once per session (file lock + cache in the
    session's base temp folder, so other modules can share it)."""
    from crm_agent.dqn import DQNConfig
    from sapientino_train.headless_trainer import TrainerOptions, train

    folder = tmp_path_factory.getbasetemp() / 'map2_easy_trained'
    folder.mkdir(exist_ok=True)
    path = folder / 'checkpoints' / 'best.pt'
    with open(folder / '.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.is_file():
            result = train(TrainerOptions(map='map2_easy', episodes=300, seed=0,
                                          stop_after_solved=1, run_dir=str(folder),
                                          tensorboard=False, quiet=True), DQNConfig())
            assert result.best and result.best['solved'], result.best
            assert Path(result.best_checkpoint) == path
    return path


def test_the_example_robot_uses_no_project_package():
    tree = ast.parse(EXAMPLE.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split('.')[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add((node.module or '').split('.')[0])
    assert not imported & PROJECT_PACKAGES, imported
    allowed = set(sys.stdlib_module_names) | {'rclpy', 'geometry_msgs', 'nav_msgs', 'std_msgs',
                                               'std_srvs'}
    assert imported <= allowed, imported - allowed


def test_trained_policy_drives_a_third_party_robot_to_the_goal(ros_graph, tmp_path,
                                                              trained_checkpoint):
    g = ros_graph
    # The robot, under its own names: 20 Hz odometry, 10 model seconds per wall second, so
    # one control period of 0.1 s is the 1 s step the policy was trained for.
    robot = g.start_python('third_party_robot', str(EXAMPLE), [
        '--rate', '20', '--time-scale', '10',
        '--ros-args', '-r', '__ns:=/my_robot', '-r', 'colour:=floor_colour'])
    g.start_node('monitor_node', 'automaton_monitor', 'monitor_node', [
        *ros_args(namespace='/robot1', params={'task': 'blue,green', 'mode': 'realtime'}),
        '-r', 'colour:=/my_robot/floor_colour'])
    states = g.collect(Int32, '/robot1/dfa/state', LATCHED_QOS)
    odoms = g.collect(Odometry, '/my_robot/odom', 10)
    g.spin_until(lambda: states and odoms, timeout=STARTUP_TIMEOUT,
                 what='the robot and the monitor up')
    assert states[-1].data == 0

    agent = g.start_node('agent_node', 'crm_agent', 'agent_node', [
        *ros_args(namespace='/robot1', params={
            'mode': 'eval', 'lockstep': False, 'checkpoint': str(trained_checkpoint),
            'control_period': 0.1, 'odom_timeout': 0.5, 'episodes': 1,
            'max_episode_steps': 600, 'run_dir': str(tmp_path / 'run')}),
        '-r', 'odom:=/my_robot/odom', '-r', 'cmd_vel:=/my_robot/cmd_vel'])
    visited = []

    def goal_or_exit() -> bool:
        if states and (not visited or visited[-1] != states[-1].data):
            visited.append(states[-1].data)
        return states[-1].data == 2 or not agent.alive()

    g.spin_until(goal_or_exit, timeout=STARTUP_TIMEOUT + 60.0,
                 what='the policy to reach the goal (blue, then green) on the robot')
    assert visited == [0, 1, 2], f'DFA states visited: {visited}'
    g.spin_until(lambda: not agent.alive(), timeout=30, what='agent_node to end its episode')
    log = agent.log_path.read_text(errors='replace')
    assert agent.popen.returncode == 0, log
    # This robot moves continuously between decisions (not the discrete-step model): the
    # agent says it acts plainly greedy in real time.
    assert 'real-time control: greedy actions are plain greedy' in log, log
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['mode'] == 'eval' and summary['greedy_success_rate'] == 1.0, summary
    # The robot stands on the green cell (column 8, row 3 = x 8, y 0): the 1 m square around
    # that point, not a disc: the agent stops it just after it enters, which may be near a
    # corner of the cell.
    last = odoms[-1]
    x, y = last.pose.pose.position.x, last.pose.pose.position.y
    assert abs(x - 8) <= 0.5 and abs(y - 0) <= 0.5, (x, y)
    assert robot.alive()
