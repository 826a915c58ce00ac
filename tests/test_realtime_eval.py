"""agent_node's real-time evaluation mode against a scripted robot (the test client).

The agent drives on a timer (``lockstep:=false``) from the latest odometry and the monitor's
latched ``dfa/state``; here the test client plays the robot: it publishes ``odom`` with the
stamps it chooses and ``colour`` events, and records every ``cmd_vel``.

The odometry rule itself (newest stamp wins, staleness from the newest message's arrival) is
tested first on its core, :class:`crm_agent.realtime.LatestOdometry`, without ROS.

The checkpoint is *scripted*, not trained, so that each command tells which inputs the agent
used: its network ignores the observation and picks FORWARD in DFA state 0 and LEFT in state 1.
FORWARD's Twist is ``linear.x = v + 0.1`` with ``v`` the speed of the odometry used, so the
commanded speed says which odometry message the agent acted on; ``angular.z > 0`` says that
the agent saw the colour event.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32, String

from automaton_monitor.task import Task
from crm_agent.checkpoint import save_checkpoint
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lockstep import Odometry as AgentOdometry
from crm_agent.lookahead import MapModel
from crm_agent.realtime import LatestOdometry
from crm_agent.twist import Action
from ros_harness import workspace_env_with_only
from sapientino_contract.dynamics import DEFAULT_DYNAMICS, Dynamics
from sapientino_contract.features import OBS_DIM, Extent
from sapientino_contract.maps import load_map
from sapientino_launch.process_group import ros_args
from test_layering import closure

torch.set_num_threads(1)

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
CONTROL_PERIOD = 0.05   # s
ODOM_TIMEOUT = 0.3      # s
# Scheduling slack on this shared 2-core machine (timer and DDS latency under load), s.
SLACK = 1.0
STARTUP_TIMEOUT = 60.0  # s
TURN_RATE = math.radians(30.0)  # rad/s of LEFT with dt = 1 s
#: The deployable agent runs with only the packages the layering rule lets it import: no
#: simulator, no recorder, no trainers on its path (tests/test_layering.py).
AGENT_PACKAGES = closure('crm_agent')


def scripted_checkpoint(path, actions_by_state: dict[int, Action],
                        dynamics: Dynamics = DEFAULT_DYNAMICS, **config):
    """A checkpoint for 'blue,green' on map2_easy whose greedy action depends on u only (so
    without the loop breaker, which would change it where a state repeats, unless ``config``
    says ``break_loops=True``); ``config``: more DQNConfig fields."""
    task = Task.from_task_string('blue,green')
    learner = Learner(OBS_DIM, task.n_states,
                      DQNConfig(**{'hidden': 2, 'break_loops': False, **config}), seed=0)
    # Greedy actions come from the policy network (the online weights' average): script both.
    with torch.no_grad():
        for net in (learner.q_net, learner.policy_net):
            for p in net.parameters():
                p.zero_()
            net.b1.fill_(1.0)   # h1 = relu(0 * obs + 1) = 1 whatever the observation
            net.b2.fill_(1.0)   # h2 = 1
            for u, action in actions_by_state.items():
                net.w_head[0, u, int(action)] = 1.0
    return save_checkpoint(path, learner, task.to_description(), Extent(9, 4, 0.4), 'map2_easy',
                           {'source': 'test_realtime_eval (scripted)'}, include_buffer=False,
                           dynamics=dynamics)


class ScriptedRobot:
    """The test client as a robot: ``odom`` out (stamps chosen by the test), ``cmd_vel`` in."""

    def __init__(self, g, odom_qos: QoSProfile = STEP_QOS) -> None:
        self.g = g
        self.odom_pub = g.node.create_publisher(Odometry, 'odom', odom_qos)
        self.colour_pub = g.node.create_publisher(String, 'colour', STEP_QOS)
        self.commands: list[tuple[float, Twist]] = []   # (receive time.monotonic(), Twist)
        g.node.create_subscription(Twist, 'cmd_vel',
                                   lambda m: self.commands.append((time.monotonic(), m)),
                                   STEP_QOS)
        self.states: list[int] = []
        g.node.create_subscription(Int32, 'dfa/state', lambda m: self.states.append(m.data),
                                   QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                              durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.stamp_ns = 1_000_000_000
        self.v = 0.0
        self.publishing = True
        self.fixed_stamp_ns: int | None = None   # set: every message repeats this stamp
        self._next_publish = 0.0

    def odom(self, v: float, stamp_ns: int) -> Odometry:
        msg = Odometry()
        msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.pose.pose.position.x, msg.pose.pose.position.y = 2.0, 1.0
        msg.pose.pose.orientation.z = math.sin(math.pi / 4)
        msg.pose.pose.orientation.w = math.cos(math.pi / 4)
        msg.twist.twist.linear.x = v
        return msg

    def publish(self, v: float | None = None, stamp_ns: int | None = None) -> None:
        """One odometry message; by default the next stamp (+50 ms) and the current speed."""
        if stamp_ns is None:
            self.stamp_ns += 50_000_000
            stamp_ns = self.stamp_ns
        self.odom_pub.publish(self.odom(self.v if v is None else v, stamp_ns))

    def pump(self) -> None:
        """Called in every spin: fresh odometry at 20 Hz while ``publishing``."""
        now = time.monotonic()
        if self.publishing and now >= self._next_publish:
            self.publish(stamp_ns=self.fixed_stamp_ns)
            self._next_publish = now + 0.05

    def spin_until(self, condition, timeout: float = 60.0, what: str = 'condition') -> None:
        def pumped() -> bool:
            self.pump()
            return condition()
        self.g.spin_until(pumped, timeout, what)

    def commands_since(self, t: float) -> list[tuple[float, Twist]]:
        return [(tc, m) for tc, m in self.commands if tc >= t]


def is_zero(m: Twist) -> bool:
    return (m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z) == (
        0.0,) * 6


def forward_from(v: float, accel: float = 0.1):
    return lambda m: m.linear.x == pytest.approx(v + accel) and m.angular.z == 0.0


def start_graph(g, tmp_path, actions_by_state, odom_qos: QoSProfile = STEP_QOS,
                dynamics: Dynamics = DEFAULT_DYNAMICS, **agent_params):
    checkpoint = scripted_checkpoint(tmp_path / 'scripted.pt', actions_by_state, dynamics)
    g.start_node('monitor_node', 'automaton_monitor', 'monitor_node', ros_args(params={
        'task': 'blue,green', 'mode': 'realtime', 'map_colours': ['blue', 'green']}))
    params = {'mode': 'eval', 'lockstep': False, 'checkpoint': str(checkpoint),
              'control_period': CONTROL_PERIOD, 'odom_timeout': ODOM_TIMEOUT, 'episodes': 1,
              'max_episode_steps': 100000, 'run_dir': str(tmp_path / 'run')}
    params.update(agent_params)
    agent = g.start_node('agent_node', 'crm_agent', 'agent_node', ros_args(params=params),
                         only_packages=AGENT_PACKAGES)
    robot = ScriptedRobot(g, odom_qos)
    # Start-up (torch and flloat imports) takes long on a loaded machine.
    g.wait_matched(robot.odom_pub, timeout=STARTUP_TIMEOUT)
    g.wait_matched(robot.colour_pub, timeout=STARTUP_TIMEOUT)
    robot.spin_until(lambda: robot.states[-1:] == [0], timeout=STARTUP_TIMEOUT,
                     what='the monitor in its initial state')
    return agent, robot


def test_the_agent_path_has_no_simulator_and_still_loads_a_headless_checkpoint(tmp_path):
    """What the real-time tests below run the agent with: the simulator, recorder and trainers
    are not importable there, and a checkpoint with a lookahead map model still loads."""
    task = Task.from_task_string('blue,green')
    learner = Learner(OBS_DIM, task.n_states, DQNConfig(hidden=2, lookahead=2), seed=0)
    path = save_checkpoint(tmp_path / 'h.pt', learner, task.to_description(),
                           Extent(9, 4, 0.4), 'map2_easy',
                           map_model=MapModel.from_grid(load_map('map2_easy')))
    env = dict(os.environ, **workspace_env_with_only(dict(os.environ), AGENT_PACKAGES))
    probe = ('import importlib.util as u, sys\n'
             'from crm_agent.checkpoint import load_checkpoint\n'
             'import crm_agent.agent_node\n'
             'ck = load_checkpoint(sys.argv[1])\n'
             'print(ck.learner.lookahead is not None,'
             ' *[u.find_spec(m) is None for m in sys.argv[2:]])\n')
    out = subprocess.run([sys.executable, '-c', probe, str(path), 'sapientino_sim',
                          'sapientino_bag', 'sapientino_train'], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['True'] * 4


# -- the odometry rule, without ROS ------------------------------------------------------------

def odometry(stamp_ns: int, v: float = 0.0) -> AgentOdometry:
    return AgentOdometry(np.zeros(OBS_DIM), v, stamp_ns)


def test_only_a_newer_stamp_replaces_the_held_odometry():
    latest = LatestOdometry()
    assert latest.fresh(0.0, 1.0) is None                  # nothing yet
    assert latest.offer(odometry(200, v=0.3), received_s=10.0)
    assert not latest.offer(odometry(100, v=0.0), received_s=10.1)   # older: out of order
    assert not latest.offer(odometry(200, v=0.0), received_s=10.2)   # repeated stamp
    assert latest.fresh(10.2, 1.0).v == 0.3 and latest.dropped == 2
    assert latest.offer(odometry(201, v=0.2), received_s=10.3)
    assert latest.fresh(10.3, 1.0).v == 0.2 and latest.held_stamp_ns == 201


def test_staleness_counts_from_the_newest_accepted_message():
    latest = LatestOdometry()
    latest.offer(odometry(500), received_s=1.0)
    for t in (1.2, 1.4, 1.6):                              # repeats keep arriving
        latest.offer(odometry(500), received_s=t)
    assert latest.fresh(1.5, timeout_s=0.5) is not None
    assert latest.fresh(1.6, timeout_s=0.5) is None        # 0.6 s after the accepted one


def test_unstamped_odometry_is_taken_in_arrival_order():
    latest = LatestOdometry()
    assert latest.offer(odometry(300, v=0.1), 0.0)
    assert latest.offer(odometry(0, v=0.2), 0.1)           # no stamp: no order to check
    assert latest.offer(odometry(0, v=0.3), 0.2)
    assert latest.fresh(0.2, 1.0).v == 0.3
    assert latest.offer(odometry(5, v=0.4), 0.3)           # any stamp is newer than none


def test_forget_after_a_reset_accepts_a_restarted_clock():
    latest = LatestOdometry()
    latest.offer(odometry(9_000), 0.0)
    latest.forget()
    assert latest.fresh(0.0, 1.0) is None
    assert latest.offer(odometry(10), 0.1)                 # e.g. a simulator restarted at t = 0


# -- agent_node against the scripted robot -----------------------------------------------------

def test_a_checkpoint_trained_with_other_dynamics_drives_with_them(ros_graph, tmp_path):
    """The checkpoint stores its dynamics: FORWARD is its acceleration (0.25 m/s per step),
    LEFT its turn (45 degrees in a 0.5 s step = 90 deg/s), without any parameter given."""
    g = ros_graph
    agent, robot = start_graph(g, tmp_path, {0: Action.FORWARD, 1: Action.LEFT},
                               dynamics=Dynamics(turn_deg=45.0, accel=0.25, dt=0.5))
    robot.v = 0.1
    robot.spin_until(lambda: any(forward_from(0.1, accel=0.25)(m) for _, m in robot.commands),
                     timeout=30, what='FORWARD with the checkpoint\'s acceleration')
    robot.colour_pub.publish(String(data='blue'))          # DFA state 1: LEFT
    robot.spin_until(lambda: any(m.angular.z == pytest.approx(math.radians(45.0) / 0.5)
                                 for _, m in robot.commands), timeout=30,
                     what='LEFT with the checkpoint\'s turn and step')
    assert agent.alive()


def test_stale_odometry_stops_the_robot_and_control_resumes(ros_graph, tmp_path):
    g = ros_graph
    agent, robot = start_graph(g, tmp_path, {0: Action.FORWARD, 1: Action.LEFT})
    robot.v = 0.2
    robot.spin_until(lambda: any(forward_from(0.2)(m) for _, m in robot.commands),
                     timeout=30, what='the agent driving (FORWARD from v = 0.2)')

    # The odometry stops: within the timeout (plus a control period) a zero Twist comes, and
    # only zero Twists until the odometry is back.
    robot.publishing = False
    stopped_at = time.monotonic()
    allowed = ODOM_TIMEOUT + CONTROL_PERIOD + SLACK
    robot.spin_until(lambda: len(robot.commands_since(stopped_at + allowed)) >= 5,
                     what='commands after the odometry stopped')
    first_zero = next(t for t, m in robot.commands_since(stopped_at) if is_zero(m))
    assert first_zero - stopped_at <= allowed
    late = [m for t, m in robot.commands_since(first_zero)]
    assert all(is_zero(m) for m in late), 'commands from stale odometry'
    assert 'odometry' in agent.log_path.read_text(errors='replace').lower(), \
        'the stop is not logged'

    # Odometry returns (a different speed, so the new commands are recognisable): control
    # resumes from it.
    robot.v = 0.3
    robot.publishing = True
    resumed_at = time.monotonic()
    robot.spin_until(lambda: any(forward_from(0.3)(m) for _, m in robot.commands_since(
        resumed_at)), what='control to resume after fresh odometry')
    assert agent.alive()


def test_out_of_order_and_duplicated_stamps_never_override_newer_odometry(ros_graph, tmp_path):
    """Only odometry newer than the newest held counts: a late message with an older stamp, or
    a repeat of the newest stamp, is neither acted on nor keeps stale odometry alive."""
    g = ros_graph
    # which message is held, not what a tick predicts from it (the next test): no prediction
    agent, robot = start_graph(g, tmp_path, {0: Action.FORWARD, 1: Action.LEFT},
                               odom_timeout=1.0, odom_predict=False)
    robot.v = 0.1
    robot.spin_until(lambda: any(forward_from(0.1)(m) for _, m in robot.commands),
                     timeout=30, what='the agent driving (FORWARD from v = 0.1)')

    # The newest measurement says v = 0.3; then a message from the past (older stamp, v = 0.0)
    # and a duplicate of the newest stamp (v = 0.0) arrive, while nothing newer comes.
    robot.publishing = False
    newest = robot.stamp_ns + 50_000_000
    robot.publish(v=0.3, stamp_ns=newest)
    robot.publish(v=0.0, stamp_ns=newest - 500_000_000)
    robot.publish(v=0.0, stamp_ns=newest)
    sent_at = time.monotonic()
    robot.spin_until(lambda: len(robot.commands_since(sent_at)) >= 6,
                     what='commands after the out-of-order messages')
    after = [m for _, m in robot.commands_since(sent_at)]
    acted = [round(m.linear.x, 6) for m in after if not is_zero(m)]
    assert 0.4 in acted, 'the newest odometry (v = 0.3) was never used'
    assert acted[acted.index(0.4):] == [0.4] * len(acted[acted.index(0.4):]), \
        f'an older or duplicated odometry message overrode the newest one: {acted}'

    # Duplicates of the newest stamp, repeated at 20 Hz, are not fresh odometry: the robot is
    # stopped within the timeout (counted from the newest stamp's arrival) as if nothing came.
    robot.fixed_stamp_ns = newest
    robot.v = 0.3
    robot.publishing = True
    robot.spin_until(lambda: any(is_zero(m) for _, m in robot.commands_since(sent_at)),
                     timeout=1.0 + CONTROL_PERIOD + SLACK,
                     what='a stop while only repeats of one odometry stamp arrive')
    assert agent.alive()


def test_a_tick_without_newer_odometry_acts_on_the_predicted_pose(ros_graph, tmp_path):
    """``odom_predict`` (default on) through DDS: after one measurement (v = 0.1) and nothing
    newer, the first tick sends FORWARD from 0.1 (0.2) and the next FORWARD from the speed
    that FORWARD predicts (0.2, so 0.3), not 0.2 again."""
    g = ros_graph
    agent, robot = start_graph(g, tmp_path, {0: Action.FORWARD, 1: Action.LEFT},
                               odom_timeout=1.0)
    robot.v = 0.0
    robot.spin_until(lambda: any(forward_from(0.0)(m) for _, m in robot.commands),
                     timeout=30, what='the agent driving (FORWARD from v = 0.0)')
    robot.publishing = False
    robot.publish(v=0.1, stamp_ns=robot.stamp_ns + 50_000_000)
    sent_at = time.monotonic()
    robot.spin_until(lambda: len(robot.commands_since(sent_at)) >= 4,
                     what='commands after the last measurement')
    acted = [round(m.linear.x, 6) for _, m in robot.commands_since(sent_at) if not is_zero(m)]
    assert 0.2 in acted, acted
    assert acted[acted.index(0.2):][:3] == [0.2, 0.3, 0.4], acted
    assert agent.alive()


def test_colour_events_between_control_steps_are_all_seen(ros_graph, tmp_path):
    """Here the robot publishes its odometry **best-effort**, as many robot drivers do (the
    other tests: reliable). A reliable subscription would never match it; the agent's
    real-time subscription is best-effort, which matches both."""
    g = ros_graph
    agent, robot = start_graph(g, tmp_path, {0: Action.FORWARD, 1: Action.LEFT},
                               odom_qos=BEST_EFFORT_QOS)
    # (the node name of a discovered endpoint can lag behind the endpoint itself)
    g.spin_until(lambda: bool(g.subscription_reliabilities('odom', 'agent_node')),
                 what="agent_node's odom QoS")
    assert g.subscription_reliabilities('odom', 'agent_node') == [ReliabilityPolicy.BEST_EFFORT]
    robot.v = 0.2
    robot.spin_until(lambda: any(forward_from(0.2)(m) for _, m in robot.commands),
                     timeout=30, what='FORWARD in DFA state 0')

    # One event between two control steps: the next commands come from DFA state 1 (LEFT).
    robot.colour_pub.publish(String(data='blue'))
    sent_at = time.monotonic()
    robot.spin_until(lambda: any(m.angular.z == pytest.approx(TURN_RATE)
                                 for _, m in robot.commands_since(sent_at)),
                     what='LEFT after the blue event (DFA state 1)')
    first_left = next(t for t, m in robot.commands_since(sent_at)
                      if m.angular.z == pytest.approx(TURN_RATE))
    robot.spin_until(lambda: len(robot.commands_since(first_left)) >= 4, what='more commands')
    assert all(m.angular.z == pytest.approx(TURN_RATE)
               for _, m in robot.commands_since(first_left)), 'fell back to DFA state 0'

    # Two events in a burst (a repeated blue, then green) between control steps: the monitor
    # sees both, the task is done, the robot is stopped and the one episode ends with success.
    robot.colour_pub.publish(String(data='blue'))
    robot.colour_pub.publish(String(data='green'))
    burst_at = time.monotonic()
    robot.spin_until(lambda: not agent.alive() or any(
        is_zero(m) for _, m in robot.commands_since(burst_at)), what='a stop at the goal')
    assert robot.states[-1] == 2
    g.spin_until(lambda: not agent.alive(), what='agent_node to finish its one episode')
    assert agent.popen.returncode == 0, agent.log_path.read_text(errors='replace')
    turning_after_goal = [m for t, m in robot.commands_since(burst_at + CONTROL_PERIOD + SLACK)
                          if not is_zero(m)]
    assert not turning_after_goal, 'commands after the goal'
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['mode'] == 'eval' and summary['greedy_success_rate'] == 1.0, summary


def test_a_new_run_restarts_the_task_on_a_robot_that_cannot_reset(ros_graph, tmp_path):
    """A robot without a ``reset`` service: the operator puts it back and starts the agent
    again while the monitor still holds the last episode's goal state. The new run must start
    a new task episode (``dfa/reset``) and drive, not report the old goal as its own."""
    g = ros_graph
    checkpoint = scripted_checkpoint(tmp_path / 'scripted.pt',
                                     {0: Action.FORWARD, 1: Action.LEFT})
    g.start_node('monitor_node', 'automaton_monitor', 'monitor_node', ros_args(params={
        'task': 'blue,green', 'mode': 'realtime', 'map_colours': ['blue', 'green']}))
    robot = ScriptedRobot(g)
    g.wait_matched(robot.colour_pub, timeout=STARTUP_TIMEOUT)
    robot.spin_until(lambda: robot.states[-1:] == [0], timeout=STARTUP_TIMEOUT,
                     what='the monitor in its initial state')
    robot.colour_pub.publish(String(data='blue'))   # the last episode reached the goal
    robot.colour_pub.publish(String(data='green'))
    robot.spin_until(lambda: robot.states[-1:] == [2], what='the monitor at the goal')

    robot.v = 0.2
    agent = g.start_node('agent_node', 'crm_agent', 'agent_node', ros_args(params={
        'mode': 'eval', 'lockstep': False, 'checkpoint': str(checkpoint),
        'control_period': CONTROL_PERIOD, 'odom_timeout': ODOM_TIMEOUT, 'episodes': 1,
        'max_episode_steps': 100000, 'run_dir': str(tmp_path / 'run')}))
    robot.spin_until(lambda: not agent.alive() or any(
        forward_from(0.2)(m) for _, m in robot.commands), timeout=STARTUP_TIMEOUT,
        what='the new run to drive')
    assert agent.alive(), ('agent_node ended at once: it took the monitor\'s old goal state '
                           'for its own episode\n' + agent.log_path.read_text(errors='replace'))
    assert robot.states[-1] == 0, 'the monitor was not reset for the new episode'


def test_a_robot_with_a_reset_service_is_reset_for_every_episode(ros_graph, tmp_path):
    """``sim_node`` in real-time mode stands in for a robot that offers ``reset``: the agent
    resets the monitor and the robot before each episode and drives every episode to its
    step limit, then exits."""
    g = ros_graph
    checkpoint = scripted_checkpoint(tmp_path / 'scripted.pt',
                                     {0: Action.FORWARD, 1: Action.LEFT})
    g.start_node('sim_node', 'sapientino_sim', 'sim_node', ros_args(params={
        'map': 'map2_easy', 'mode': 'realtime', 'rate': 20.0}))
    odoms = g.collect(Odometry, 'odom', STEP_QOS)
    commands = g.collect(Twist, 'cmd_vel', STEP_QOS)
    g.spin_until(lambda: odoms, timeout=STARTUP_TIMEOUT, what='the simulator up')
    agent = g.start_node('agent_node', 'crm_agent', 'agent_node', ros_args(params={
        'mode': 'eval', 'lockstep': False, 'checkpoint': str(checkpoint),
        'control_period': CONTROL_PERIOD, 'odom_timeout': 0.5, 'episodes': 2,
        'max_episode_steps': 8, 'run_dir': str(tmp_path / 'run')}))
    # The agent starts driving only once the monitor is up: see all its commands.
    g.spin_until(lambda: g.node.count_publishers('cmd_vel') >= 1, timeout=STARTUP_TIMEOUT,
                 what="agent_node's cmd_vel publisher")
    g.start_node('monitor_node', 'automaton_monitor', 'monitor_node', ros_args(params={
        'task': 'blue,green', 'mode': 'realtime'}))
    g.spin_until(lambda: not agent.alive(), timeout=STARTUP_TIMEOUT,
                 what='agent_node to drive its two episodes')
    assert agent.popen.returncode == 0, agent.log_path.read_text(errors='replace')
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['greedy_episodes'] == 2 and summary['mean_greedy_steps'] == 8, summary
    driving = [not is_zero(m) for m in commands]
    assert sum(driving) == 16   # 8 driving commands per episode
    # Each episode's first command is FORWARD from rest (v = 0): the robot was held still
    # (zero Twists) while the reset was under way.
    firsts = [m for m, d, before in zip(commands, driving, [False] + driving) if d and not before]
    assert [round(m.linear.x, 6) for m in firsts] == [0.1, 0.1]

    # The start pose (column 2, row 2 = x 2, y 1): the robot left it in each episode and was
    # put back by the agent's reset in between.
    def at_start(m) -> bool:
        return math.hypot(m.pose.pose.position.x - 2, m.pose.pose.position.y - 1) < 1e-9
    returns = sum(1 for a, b in zip(odoms, odoms[1:]) if not at_start(a) and at_start(b))
    assert returns == 1, 'the robot was not reset between the two episodes'
    assert not at_start(odoms[-1])
