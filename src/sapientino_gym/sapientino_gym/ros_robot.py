"""One robot of the contract seen through the graph: act, and read what its step gave.

Thin adapter: messages to and from :mod:`sapientino_gym.step_pairing` and
:mod:`sapientino_gym.observation`; the monitor's records are decoded by
:meth:`automaton_monitor.monitor.StepRecord.from_array` (the one decoder of ``dfa/step``) and the
task is rebuilt from the latched ``dfa/description`` (:class:`automaton_monitor.task.Task`).
Only topics and services of the contract and of the monitor are used: ``odom``, ``cmd_vel``,
``map`` (optional: the extent), ``dfa/step``, ``dfa/description``, ``dfa/reset`` and the robot's
``reset`` (required in lockstep, used in real time if the robot offers it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from automaton_monitor.monitor import StepRecord
from automaton_monitor.task import StepResult, Task
from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid
from nav_msgs.msg import Odometry as OdometryMsg
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from sapientino_contract.dynamics import DEFAULT_DYNAMICS
from sapientino_contract.features import Extent, yaw_from_quaternion
from sapientino_gym.action_twist import action_to_twist
from sapientino_gym.graph_connection import GraphConnection
from sapientino_gym.observation import observation
from sapientino_gym.step_pairing import LockstepPairing, Odometry, RealtimeSteps

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
REALTIME_ODOM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
MODES = ('lockstep', 'realtime')


@dataclass(frozen=True)
class Motion:
    """The robot model's step sizes, for the action-to-Twist conversion."""

    turn_deg: float = DEFAULT_DYNAMICS.turn_deg
    accel: float = DEFAULT_DYNAMICS.accel
    dt: float = DEFAULT_DYNAMICS.dt


@dataclass(frozen=True)
class StepOutcome:
    observation: np.ndarray
    reward: float
    terminated: bool
    info: dict


def counterfactual_table(rows) -> np.ndarray:
    """``[n_states, 4]``: u_next, reward, terminal, success for every DFA state u-bar (CRM)."""
    return np.array([[r.u_next, r.reward, float(r.terminal), float(r.success)] for r in rows],
                    dtype=np.float64)


def odometry_of(msg: OdometryMsg) -> Odometry:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return Odometry(p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w),
                    msg.twist.twist.linear.x, stamp)


class RosRobot:
    """A robot namespace ('' or e.g. 'robot1'); ``act`` then ``outcome`` make one step."""

    def __init__(self, graph: GraphConnection, namespace: str = '', mode: str = 'lockstep',
                 extent: Extent | None = None, motion: Motion = Motion(),
                 control_period: float = 1.0, timeout: float = 10.0) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.graph, self.mode, self.motion = graph, mode, motion
        self.namespace = namespace.strip('/')
        self.control_period, self.timeout = control_period, timeout
        node = graph.node
        self.pairing = LockstepPairing()
        self.realtime = RealtimeSteps()
        self.description: dict | None = None
        self.map_extent: Extent | None = None
        self.extent = extent
        self.odom_sub = node.create_subscription(
            OdometryMsg, self.topic('odom'), self._on_odom,
            STEP_QOS if mode == 'lockstep' else REALTIME_ODOM_QOS)
        self.step_sub = node.create_subscription(Float64MultiArray, self.topic('dfa/step'),
                                                 self._on_step, STEP_QOS)
        node.create_subscription(String, self.topic('dfa/description'), self._on_description,
                                 LATCHED_QOS)
        node.create_subscription(OccupancyGrid, self.topic('map'), self._on_map, LATCHED_QOS)
        self.cmd_vel = node.create_publisher(Twist, self.topic('cmd_vel'), STEP_QOS)
        self.dfa_reset = node.create_client(Trigger, self.topic('dfa/reset'))
        self.robot_reset = node.create_client(Trigger, self.topic('reset'))
        self.task: Task | None = None
        self.episode = -1
        self.step_index = 0
        self.dfa_state = 0
        self.v_last = 0.0
        self.received_before = 0

    def topic(self, name: str) -> str:
        return f'/{self.namespace}/{name}' if self.namespace else name

    # --- subscriptions -----------------------------------------------------------------------
    def _on_odom(self, msg: OdometryMsg) -> None:
        odom = odometry_of(msg)
        self.pairing.on_odometry(odom)
        self.realtime.on_odometry(odom)

    def _on_step(self, msg: Float64MultiArray) -> None:
        record = StepRecord.from_array(msg.data)
        self.pairing.on_record(record)
        self.realtime.on_record(record)

    def _on_description(self, msg: String) -> None:
        self.description = json.loads(msg.data)

    def _on_map(self, msg: OccupancyGrid) -> None:
        self.map_extent = Extent(int(msg.info.width), int(msg.info.height))

    # --- connection --------------------------------------------------------------------------
    def connect(self) -> None:
        """Wait for the task, the extent and the services; fails naming what is missing."""
        g = self.graph
        g.wait_until(lambda: self.description is not None, self.timeout,
                     f'DFA description on {self.topic("dfa/description")} (start monitor_node)')
        self.task = Task.from_description(self.description)
        if self.extent is None:
            g.wait_until(lambda: self.map_extent is not None, self.timeout,
                         f'map on {self.topic("map")}: pass extent=(width, height) for a robot '
                         'that publishes no map')
            self.extent = self.map_extent
        g.wait_until(self.dfa_reset.service_is_ready, self.timeout,
                     f'service {self.topic("dfa/reset")}')
        g.wait_until(lambda: self.cmd_vel.get_subscription_count() > 0, self.timeout,
                     f'subscriber of {self.topic("cmd_vel")} (the robot)')
        if self.mode == 'lockstep':
            g.wait_until(self.robot_reset.service_is_ready, self.timeout,
                         f'service {self.topic("reset")} (sim_node with mode:=lockstep)')
            # Step 0 follows the first reset at once: this side's readers must be matched by
            # then (discovery is not symmetric: the publishers may see us first).
            g.wait_until(lambda: self.odom_sub.get_publisher_count() > 0, self.timeout,
                         f'publisher of {self.topic("odom")} matched (the robot)')
            g.wait_until(lambda: self.step_sub.get_publisher_count() > 0, self.timeout,
                         f'publisher of {self.topic("dfa/step")} matched (monitor_node)')
        # A service answers only a client whose response reader it has discovered; let the
        # servers discover this process's readers before the first call (once, at connection).
        g.spin_for(0.5)

    @property
    def n_states(self) -> int:
        return self.task.n_states

    def _observation(self, odom: Odometry, dfa_state: int) -> np.ndarray:
        return observation(odom.x, odom.y, odom.yaw, odom.v, dfa_state, self.n_states,
                           self.extent)

    def _info(self, u_before: int, rows, success: bool) -> dict:
        # No episode number: gymnasium's checker wants equal infos after equal seeded resets
        # (it is ``RosRobot.episode``).
        return {'step': self.step_index, 'dfa_state': self.dfa_state,
                'dfa_state_before': u_before, 'success': bool(success),
                'counterfactual': counterfactual_table(rows)}

    # --- episodes ----------------------------------------------------------------------------
    def reset(self) -> tuple[np.ndarray, dict]:
        g = self.graph
        response = g.call(self.dfa_reset, Trigger.Request(), self.timeout)
        self.episode = int(json.loads(response.message or '{}').get('episode', self.episode + 1))
        self.step_index = 0
        if self.mode == 'lockstep':
            self.pairing.start_episode(self.episode)
            g.call(self.robot_reset, Trigger.Request(), self.timeout)
            g.wait_until(lambda: self.pairing.pair(0) is not None, self.timeout,
                         f'step 0 (odometry #0 and dfa/step 0) after {self.topic("reset")}')
            odom, record = self.pairing.pair(0)
            self.dfa_state = record.result.u_next
            info = self._info(record.u, record.counterfactual, record.result.success)
        else:
            self.realtime.forget(self.episode)
            if self.robot_reset.service_is_ready():
                g.call(self.robot_reset, Trigger.Request(), self.timeout)
                self.realtime.forget(self.episode)
            self.cmd_vel.publish(Twist())       # stand still until the first action
            g.wait_until(lambda: self.realtime.latest is not None, self.timeout,
                         f'odometry on {self.topic("odom")}')
            odom = self.realtime.latest
            events = self.realtime.take_events()
            self.dfa_state = events[-1].result.u_next if events else self.task.initial
            rows = events[-1].counterfactual if events else self.task.counterfactual(None)
            info = self._info(self.task.initial, rows, False)
        self.v_last = odom.v
        return self._observation(odom, self.dfa_state), info

    def act(self, action: int) -> None:
        linear_x, angular_z = action_to_twist(action, self.v_last, self.motion.turn_deg,
                                              self.motion.accel, self.motion.dt)
        msg = Twist()
        msg.linear.x, msg.angular.z = linear_x, angular_z
        self.step_index += 1
        self.received_before = self.realtime.received
        self.cmd_vel.publish(msg)

    def ready(self) -> bool:
        """Lockstep: the step's odometry and record arrived. Real time: call after the period
        (some odometry must have arrived since the action)."""
        if self.mode == 'lockstep':
            return self.pairing.pair(self.step_index) is not None
        return self.realtime.received > self.received_before

    def outcome(self) -> StepOutcome:
        u_before = self.dfa_state
        if self.mode == 'lockstep':
            odom, record = self.pairing.pair(self.step_index)
            result, rows = record.result, record.counterfactual
        else:
            odom = self.realtime.latest
            events = self.realtime.take_events()
            if events:
                last = events[-1]
                result = StepResult(last.result.u_next, sum(e.result.reward for e in events),
                                    any(e.result.terminal for e in events),
                                    any(e.result.success for e in events))
                rows = last.counterfactual
            else:   # no colour event in this period: the monitor's reward for "no event"
                result = self.task.step(u_before, None)
                rows = self.task.counterfactual(None)
        self.dfa_state = result.u_next
        self.v_last = odom.v
        return StepOutcome(self._observation(odom, result.u_next), float(result.reward),
                           bool(result.terminal), self._info(u_before, rows, result.success))
