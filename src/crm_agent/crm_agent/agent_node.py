"""ROS 2 node of the learning agent: odom and the monitor's topics in, cmd_vel out.

An adapter: it declares parameters (:mod:`crm_agent.agent_options`), converts messages and
wires subscriptions, service clients and timers to the cores -- the lockstep episodes in
:mod:`crm_agent.lockstep`, the real-time episodes in :mod:`crm_agent.realtime`, the start-up
decisions in :mod:`crm_agent.agent_setup`, the learning in :mod:`crm_agent.learner` and the
run's outputs in :mod:`crm_agent.run_outputs`; real-time driving in
:mod:`crm_agent.realtime_driver`. Protocol: docs/interfaces.md; parameters and
outputs: docs/crm_agent.md.

Per robot namespace ``ns`` (parameter ``robots``; ``''`` = the node's own namespace) it
subscribes ``ns/odom``, ``ns/dfa/step``, ``ns/dfa/description`` (latched), ``ns/dfa/state``
(latched, real-time mode) and ``ns/map`` (latched OccupancyGrid, for the extent), publishes
``ns/cmd_vel`` (and ``ns/agent/q_values`` while subscribed, :mod:`crm_agent.q_value_publisher`)
and calls ``ns/dfa/reset`` and ``ns/reset`` (std_srvs/Trigger). ``ns/odom`` is
reliable in lockstep (every step counts) and best-effort in real-time mode (matches robots that
publish it best-effort as well as reliable ones; only the newest message counts there).
"""

from __future__ import annotations

import functools
import json
import time

import torch

from crm_agent.agent_options import ConfigError
from crm_agent.agent_setup import (build_agent, initial_extent, odometry_from_message,
                                   options_from_parameters)
from crm_agent.episode_resets import LockstepResets, RealtimeResets, ResetClients, robot_topic
from crm_agent.latched_inputs import Heard, LatchedInputs
from crm_agent.lockstep import Act, EpisodeOver, Phase, RobotLockstep, take_round
from crm_agent.peer_return import Announcement
from crm_agent.q_value_publisher import QValuePublisher
from crm_agent.realtime import LatestOdometry
from crm_agent.realtime_driver import DriverPort, RealtimeDriver, not_holding
from crm_agent.realtime_learning import TickClock
from crm_agent.reset_gate import PEER_RETURN_GRACE_S, STALE_STEP_DRAIN_S, ResetGate
from crm_agent.run_outputs import RunOutputs
from crm_agent.start_conditions import missing_inputs
from crm_agent.twist import action_to_twist
from sapientino_contract.dfa_step import decode_dfa_step
from sapientino_contract.node_main import run_node

from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid, Odometry as OdometryMsg
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, Int32, String
from std_srvs.srv import Trigger

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Real-time odometry: a best-effort subscription matches best-effort publishers (common for robot
# drivers) and reliable ones; a lost message only means acting on the previous one.
REALTIME_ODOM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
WARN_PERIOD_S = 5.0


_topic = robot_topic


class AgentNode(Node):
    """Parameters: the fields of :class:`~crm_agent.agent_options.AgentOptions` and of
    :class:`~crm_agent.dqn.DQNConfig`."""

    def __init__(self) -> None:
        super().__init__('agent_node')
        self.o, self.config, self.checkpoint = options_from_parameters(self._declare)
        o = self.o
        torch.set_num_threads(max(1, o.torch_threads))
        self.robot_names = o.robot_names
        self.inputs = LatchedInputs(initial_extent(o, self.checkpoint), o.v_max,
                                    self.config.gamma)   # the task and the map, once heard
        self.learner = self.agent = self.realtime = self.report = None
        self.outputs: RunOutputs | None = None        # once built
        self.driver: RealtimeDriver | None = None     # once built, real time
        self.resets: LockstepResets | RealtimeResets | None = None   # once built
        self.done, self.exit_code, self.aborted = False, 0, 0
        self.reset_gate = ResetGate(PEER_RETURN_GRACE_S, STALE_STEP_DRAIN_S)
        self.robots = {name: RobotLockstep(name) for name in self.robot_names}
        self.progress_at = {name: time.monotonic() for name in self.robot_names}
        self.cmd_pubs, self.reset_clients, self.dfa_reset_clients = {}, {}, {}
        self.resume_services = {}
        self.clock = TickClock(o.control_period, o.learn_fraction)
        self.latest_dfa_state: dict[str, int] = {}
        self.latest_odometry = {name: LatestOdometry() for name in self.robot_names}
        odom_qos = STEP_QOS if o.lockstep else REALTIME_ODOM_QOS
        self.subscriptions_ = []
        self.q_values = QValuePublisher(self, self.robot_names, _topic, o.q_values)
        for name in self.robot_names:
            self.cmd_pubs[name] = self.create_publisher(Twist, _topic(name, 'cmd_vel'), STEP_QOS)
            self.reset_clients[name] = self.create_client(Trigger, _topic(name, 'reset'))
            self.dfa_reset_clients[name] = self.create_client(Trigger, _topic(name, 'dfa/reset'))
            if not o.lockstep:  # "hold and wait": the operator resumes the robot's next episode
                self.resume_services[name] = self.create_service(
                    Trigger, _topic(name, 'resume_episode'),
                    lambda request, response, n=name: self.on_resume(n, response))
            inputs = [(OdometryMsg, 'odom', self.on_odom, odom_qos),
                      (Float64MultiArray, 'dfa/step', self.on_dfa_step, STEP_QOS),
                      (String, 'dfa/description', self.on_description, LATCHED_QOS),
                      (OccupancyGrid, 'map', self.on_map, LATCHED_QOS)]
            if not o.lockstep:   # lockstep reads the state from the records (one message
                # less per step); real time needs the latched state between events
                inputs.append((Int32, 'dfa/state', self.on_dfa_state, LATCHED_QOS))
            for msg_type, topic, callback, qos in inputs:
                self.subscriptions_.append(self.create_subscription(
                    msg_type, _topic(name, topic), lambda m, n=name, c=callback: c(n, m), qos))
        self.episode_clients = ResetClients(self.dfa_reset_clients, self.reset_clients,
                                            Trigger.Request)   # (Node.clients is rclpy's)
        self.setup_timer = self.create_timer(0.2, self.try_start)
        self.watchdog = self.create_timer(1.0, self.check_progress)
        self.control_timer = None
        self.get_logger().info(
            f'{o.mode} mode, {"lockstep" if o.lockstep else "real-time"}, robots '
            f'{self.robot_names}, CRM {"on" if o.crm else "off"}; waiting for the DFA '
            f'description{"" if self.inputs.extent else " and the map"}')

    def _declare(self, table: dict) -> dict:
        return {name: self.declare_parameter(name, default, ParameterDescriptor(
            description=description, dynamic_typing=True)).value
            for name, (default, description) in table.items()}

    def _warn(self, text: str, error: bool = False) -> None:
        log = self.get_logger().error if error else self.get_logger().warning
        log(text, throttle_duration_sec=WARN_PERIOD_S)

    # -- latched inputs and start-up ----------------------------------------------------------

    def on_description(self, robot: str, msg: String) -> None:
        self._heard(robot, 'dfa/description', 'monitor', 'another task',
                    self.inputs.on_description(robot, msg.data))

    def on_map(self, robot: str, msg: OccupancyGrid) -> None:
        self._heard(robot, 'map', 'simulator', 'another map', self.inputs.on_map(
            robot, msg.info.width, msg.info.height, msg.info.resolution, msg.data))

    def _heard(self, robot: str, topic: str, peer: str, what: str, heard: Heard) -> None:
        for level, text in heard.notes:
            self._warn(text, error=level == 'error')
        if heard.announcement is not None:
            self._peer_announced(robot, topic, peer, what, heard.announcement)

    def _peer_announced(self, robot: str, topic: str, peer: str, what: str,
                        announcement: Announcement) -> None:
        """A latched input heard again (crm_agent.peer_return): changed, the run stops (the
        checkpoint is saved); unchanged, its node restarted, and in lockstep the episode it cut
        is begun again once the robot's services are back."""
        if announcement is Announcement.CHANGED:
            self.get_logger().error(
                f'{_topic(robot, topic)} announced {what} than at start-up (a node came back '
                f'with other parameters): stopping; the checkpoint is saved')
            self.exit_code, self.done = 2, True
        elif self.agent is None or not self.o.lockstep:
            self.get_logger().info(f'{_topic(robot, topic)} announced again, unchanged (the '
                                   f'{peer} restarted)')
        elif self.agent.cut_by_peer(self.robots[robot]):
            self.get_logger().warning(
                f'robot {robot!r}: {_topic(robot, topic)} announced again, unchanged: the '
                f'{peer} restarted; restarting the episode it cut '
                f'({self.agent.peer_restarts} so far)')
            self.reset_gate.peer_returned(robot, time.monotonic())
            self.start_episode(robot)
            self._run_round()   # the other robots' round no longer waits for this one

    def try_start(self) -> None:
        """Build the learner once the task, the extent and the services are known
        (:mod:`crm_agent.start_conditions`)."""
        inputs = self.inputs
        if self.agent is not None or self.done or inputs.description is None or not inputs.extent:
            return
        missing = missing_inputs(self.robot_names, self.o.lockstep, self.o.episode_reset,
                                 self.episode_clients, self.latest_dfa_state, inputs.map_seen,
                                 self.count_publishers)
        if missing:
            self.get_logger().info(f'waiting for {", ".join(missing)}',
                                   throttle_duration_sec=WARN_PERIOD_S)
            return
        try:
            self._build()
        except ConfigError as error:
            self.get_logger().error(str(error))
            self.exit_code, self.done = 2, True
            return
        self.destroy_timer(self.setup_timer)
        if self.o.lockstep:
            for name in self.robot_names:
                self.start_episode(name)
        else:
            self.done = self.driver.begin(self.latest_dfa_state) or self.done
            self.control_timer = self.create_timer(self.o.control_period, self.on_control)

    def _build(self) -> None:
        inputs = self.inputs
        run = build_agent(self.o, self.config, inputs.description, inputs.extent, self.checkpoint,
                          inputs.map_walls, self.latest_odometry)
        for level, text in run.notes:
            {'info': self.get_logger().info, 'warning': self.get_logger().warning,
             'error': self.get_logger().error}[level](text)
        self.learner, self.report = run.learner, run.report
        self.agent, self.realtime = run.lockstep, run.realtime
        self.outputs = RunOutputs(self.o, run, inputs, self.checkpoint, self.clock,
                                  self.get_logger().info)
        warn = functools.partial(self._warn, error=True)
        if self.o.lockstep:
            self.resets = LockstepResets(self.robots, self.reset_gate, self.episode_clients,
                                         self.progress_at, warn, self._advance)
        else:
            self.resets = RealtimeResets(self.realtime, self.episode_clients, warn)
            port = DriverPort(self._publish, lambda name: self.cmd_pubs[name].publish(Twist()),
                              self._warn, self.get_logger().info,
                              lambda name: self.reset_clients[name].service_is_ready(),
                              lambda name: self.resume_services[name].srv_name)
            self.driver = RealtimeDriver(self.o, self.realtime, self.outputs, self.resets,
                                         self.clock, port)

    # -- lockstep episodes --------------------------------------------------------------------

    def start_episode(self, name: str) -> None:
        greedy = self.agent.next_episode()
        if greedy is None:
            self.robots[name].phase = Phase.IDLE
            if self.agent.all_started and all(r.phase == Phase.IDLE
                                              for r in self.robots.values()):
                self.done = True
            return
        self.resets.start(name, greedy)

    def on_odom(self, name: str, msg: OdometryMsg) -> None:
        try:
            odometry = odometry_from_message(msg, self.inputs.extent)
        except ValueError as error:
            self._warn(f'{_topic(name, "odom")}: message dropped ({error})')
            return
        if self.o.lockstep:
            # Counted, not ordered by stamp: message #k is step k (crm_agent.lockstep).
            if self.agent is not None:
                self.robots[name].on_odometry(odometry)
                self._advance(name)
            return
        held = self.latest_odometry[name].held_stamp_ns
        if not self.latest_odometry[name].offer(odometry, time.monotonic()):
            self._warn(f'{_topic(name, "odom")}: stamp {odometry.stamp_ns} ns is not newer '
                       f'than the held {held} ns (out of order or repeated): message dropped')

    def on_dfa_step(self, name: str, msg: Float64MultiArray) -> None:
        if self.agent is None or not (self.o.lockstep or self.o.train):
            return
        try:
            record = decode_dfa_step(msg.data, self.learner.n_dfa_states,
                                     int(msg.layout.data_offset))
        except ValueError as error:
            self._warn(f'{_topic(name, "dfa/step")}: message dropped ({error})')
            return
        if not self.o.lockstep:  # real-time training: folded into the next control tick
            self.realtime.on_record(name, record)
            return
        self.robots[name].on_record(record)
        self._advance(name)

    def on_dfa_state(self, name: str, msg: Int32) -> None:
        self.latest_dfa_state[name] = int(msg.data)
        if self.realtime is not None:
            self.realtime.on_dfa_state(name, int(msg.data))

    def _advance(self, name: str) -> None:
        """Hold the robot's next aligned step; once every running robot holds one, the round
        goes: all actions in one forward pass, the commands out, then the gradient steps the
        schedule owes while the simulators and monitors answer (crm_agent.lockstep)."""
        if self.robots[name].hold_ready():
            self.progress_at[name] = time.monotonic()
        self._run_round()

    def _run_round(self) -> None:
        steps = take_round(self.robots.values())
        if not steps:
            return
        try:
            outcomes = self.agent.process_round(steps)
            for outcome in outcomes:
                if isinstance(outcome, Act):
                    self._publish(outcome.robot, outcome.action, outcome.v_last)
            for outcome in outcomes:
                if isinstance(outcome, EpisodeOver):
                    self._episode_over(dict(outcome.row, wall_s=round(self.report.elapsed, 3)))
                    self.start_episode(outcome.robot)
        except Exception as error:  # never die of a message: log and restart the episodes
            for robot, _ in steps:
                if robot.phase not in (Phase.RUNNING, Phase.OVER):
                    continue   # already in its next episode
                self._warn(f'robot {robot.name!r}: step failed ({error!r}); restarting the '
                           f'episode', error=True)
                self.agent.restart(robot.greedy)
                self.start_episode(robot.name)
            return
        try:
            self.agent.learn()
        except Exception as error:  # the robots go on; the schedule asks again next round
            self._warn(f'gradient steps failed ({error!r})', error=True)

    def _publish(self, name: str, action: int, v_last: float) -> None:
        twist = action_to_twist(action, v_last, self.o.turn_deg, self.o.accel, self.o.dt)
        msg = Twist()
        msg.linear.x, msg.angular.z = twist.linear_x, twist.angular_z
        self.cmd_pubs[name].publish(msg)
        if self.q_values.watched(name):
            self._publish_q_values(name, action)

    def _publish_q_values(self, name: str, action: int) -> None:
        """The values ``action`` was chosen from (:mod:`crm_agent.q_value_publisher`)."""
        if self.o.lockstep:
            robot = self.robots[name]
            features, u = robot.last_odometry.features, robot.dfa_state
        else:
            robot = self.realtime.robots[name]
            features, u, _ = robot.last
        self.q_values.publish(name, self.learner, features, u, action,
                              robot.greedy or not self.o.train)

    def _episode_over(self, row: dict) -> None:
        self.outputs.episode_over(row)

    def check_progress(self) -> None:
        """Lockstep watchdog: a robot waiting too long for a step gets its episode restarted."""
        if self.agent is None or not self.o.lockstep:
            return
        now = time.monotonic()
        self.resets.poll(now)
        for name, robot in self.robots.items():
            if robot.phase in (Phase.IDLE, Phase.OVER) or robot.held is not None:
                continue   # a held step waits for its round, not for a message
            if now - self.progress_at[name] > self.o.step_timeout:
                self.aborted += 1
                self.get_logger().warning(
                    f'robot {name!r}: nothing for {self.o.step_timeout:.0f} s while waiting '
                    f'for {robot.waiting_for}; restarting the episode')
                self.agent.restart(robot.greedy)
                self.reset_gate.step_timed_out(name)
                self.start_episode(name)
        self._run_round()   # the robots whose round waited for a restarted one go on

    # -- real-time driving (eval mode, lockstep:=false) ---------------------------------------

    def on_control(self) -> None:
        self.done = self.driver.tick(time.monotonic(), self.done) or self.done

    def on_resume(self, name: str, response: Trigger.Response) -> Trigger.Response:
        """An operator put the robot where its next episode starts (``hold``)."""
        if self.driver is None:
            response.success, response.message = False, not_holding(name)
            return response
        response.success, response.message = self.driver.resume(name)
        self.done = self.done or self.realtime.done
        return response

    def finish(self, interrupted: bool = False) -> dict:
        """Save the checkpoint, write summary.json and the learning curve (no ROS needed)."""
        return self.outputs.finish(interrupted, self.aborted)


def _spin(node: AgentNode, stop_requested) -> None:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not node.done and not stop_requested() and executor.context.ok():
        executor.spin_once(timeout_sec=0.1)


def _close(node: AgentNode, interrupted: bool) -> None:
    if node.agent is None:
        return
    try:
        summary = node.finish(interrupted or not node.done)
        print(f'agent_node: summary {json.dumps(summary)}', flush=True)
    except Exception as error:  # still exit cleanly
        print(f'agent_node: could not write the summary: {error!r}', flush=True)


def main(args: list[str] | None = None) -> None:
    # Ctrl-C sets a flag that the spin loop checks between callbacks, instead of raising
    # KeyboardInterrupt wherever Python happens to be: the checkpoint must still be saved.
    run_node('agent_node', AgentNode, args, config_errors=(ConfigError,), spin=_spin,
             close=_close, exit_status=lambda node: node.exit_code, ctrl_c_sets_flag=True)


if __name__ == '__main__':
    main()
