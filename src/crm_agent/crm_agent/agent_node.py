"""ROS 2 node of the learning agent: odom and the monitor's topics in, cmd_vel out.

An adapter: it declares parameters (:mod:`crm_agent.agent_options`), converts messages and
wires subscriptions, service clients and timers to the ROS-free cores -- start-up in
:mod:`crm_agent.agent_setup`, lockstep driving in :mod:`crm_agent.lockstep_driver`, real-time
driving in :mod:`crm_agent.realtime_driver`, the run's outputs in :mod:`crm_agent.run_outputs`.
Protocol: docs/interfaces.md; parameters and outputs: docs/crm_agent.md.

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
from crm_agent.agent_setup import (build_agent, initial_extent, odometry_from_cdr,
                                   options_from_parameters)
from crm_agent.episode_resets import RealtimeResets, ResetClients, robot_topic as _topic
from crm_agent.latched_inputs import Heard, LatchedInputs
from crm_agent.lockstep_driver import LockstepDriver, LockstepPort
from crm_agent.peer_return import Announcement
from crm_agent.q_value_publisher import QValuePublisher
from crm_agent.realtime import LatestOdometry
from crm_agent.realtime_driver import DriverPort, RealtimeDriver, not_holding
from crm_agent.realtime_learning import TickClock
from crm_agent.run_outputs import RunOutputs
from crm_agent.start_conditions import missing_inputs
from crm_agent.twist import action_to_twist
from sapientino_contract.dfa_step import dfa_step_from_cdr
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


class AgentNode(Node):
    """Parameters: the fields of :class:`~crm_agent.agent_options.AgentOptions` and of
    :class:`~crm_agent.dqn.DQNConfig`."""

    def __init__(self) -> None:
        super().__init__('agent_node')
        self.o, self.config, self.checkpoint = options_from_parameters(self._declare)
        o = self.o
        torch.set_num_threads(max(1, o.torch_threads))
        self.robot_names = names = o.robot_names
        self.inputs = LatchedInputs(initial_extent(o, self.checkpoint), o.v_max,
                                    self.config.gamma)   # the task and the map, once heard
        self.learner = self.realtime = None
        self.outputs: RunOutputs | None = None          # once built
        self.lockstep: LockstepDriver | None = None     # once built, lockstep
        self.driver: RealtimeDriver | None = None       # once built, real time
        self.finished, self.exit_code = False, 0        # finished: stopped, or driven to the end
        self.clock = TickClock(o.control_period, o.learn_fraction)
        self.latest_dfa_state: dict[str, int] = {}
        self.latest_odometry = {name: LatestOdometry() for name in names}
        self.q_values = QValuePublisher(self, names, _topic, o.q_values)
        self.cmd_pubs = {n: self.create_publisher(Twist, _topic(n, 'cmd_vel'), STEP_QOS)
                         for n in names}
        self.reset_clients = {n: self.create_client(Trigger, _topic(n, 'reset')) for n in names}
        self.episode_clients = ResetClients(   # (Node.clients is rclpy's)
            {n: self.create_client(Trigger, _topic(n, 'dfa/reset')) for n in names},
            self.reset_clients, Trigger.Request)
        # "hold and wait" (real time): the operator resumes the robot's next episode
        self.resume_services = {} if o.lockstep else {n: self.create_service(
            Trigger, _topic(n, 'resume_episode'),
            lambda request, response, n=n: self.on_resume(n, response)) for n in names}
        odom_qos = STEP_QOS if o.lockstep else REALTIME_ODOM_QOS
        # (type, topic, callback, QoS, raw): the per-step topics are taken as CDR bytes and
        # read at their offsets (sapientino_contract.cdr_fields; no rclpy message built)
        inputs = [(OdometryMsg, 'odom', self.on_odom, odom_qos, True),
                  (Float64MultiArray, 'dfa/step', self.on_dfa_step, STEP_QOS, True),
                  (String, 'dfa/description', self.on_description, LATCHED_QOS, False),
                  (OccupancyGrid, 'map', self.on_map, LATCHED_QOS, False)]
        if not o.lockstep:   # lockstep reads the state from the records (one message less per
            # step); real time needs the latched state between events
            inputs.append((Int32, 'dfa/state', self.on_dfa_state, LATCHED_QOS, False))
        self.subscriptions_ = [self.create_subscription(
            msg_type, _topic(n, topic), functools.partial(callback, n), qos, raw=raw)
            for n in names for msg_type, topic, callback, qos, raw in inputs]
        self.setup_timer = self.create_timer(0.2, self.try_start)
        self.watchdog = self.create_timer(1.0, self.check_progress)
        self.control_timer = None
        self.get_logger().info(
            f'{o.mode} mode, {"lockstep" if o.lockstep else "real-time"}, robots '
            f'{names}, CRM {"on" if o.crm else "off"}; waiting for the DFA '
            f'description{"" if self.inputs.extent else " and the map"}')

    @property
    def done(self) -> bool:
        """Stop spinning: the run stopped (an error) or every episode was driven."""
        return self.finished or (self.lockstep is not None and self.lockstep.done)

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
            self.exit_code, self.finished = 2, True
        elif self.lockstep is None:
            self.get_logger().info(f'{_topic(robot, topic)} announced again, unchanged (the '
                                   f'{peer} restarted)')
        else:
            self.lockstep.peer_returned(robot, _topic(robot, topic), peer)

    def try_start(self) -> None:
        """Build the learner once the task, the extent and the services are known
        (:mod:`crm_agent.start_conditions`)."""
        inputs = self.inputs
        if (self.outputs is not None or self.done or inputs.description is None
                or not inputs.extent):
            return
        missing = missing_inputs(self.robot_names, self.o.lockstep, self.o.episode_reset,
                                 self.episode_clients, self.latest_dfa_state, inputs.map_seen,
                                 self.count_publishers, self.o.wait_for_recorder,
                                 self.subscriber_nodes)
        if missing:
            self.get_logger().info(f'waiting for {", ".join(missing)}',
                                   throttle_duration_sec=WARN_PERIOD_S)
            return
        try:
            self._build()
        except ConfigError as error:
            self.get_logger().error(str(error))
            self.exit_code, self.finished = 2, True
            return
        self.destroy_timer(self.setup_timer)
        if self.lockstep is not None:
            self.lockstep.begin()
        else:
            self.finished = self.driver.begin(self.latest_dfa_state) or self.finished
            self.control_timer = self.create_timer(self.o.control_period, self.on_control)

    def subscriber_nodes(self, topic: str) -> set[str]:
        """The names of the nodes with a subscription to ``topic``, as discovered."""
        return {info.node_name for info in self.get_subscriptions_info_by_topic(topic)}

    def _build(self) -> None:
        inputs, log = self.inputs, self.get_logger()
        run = build_agent(self.o, self.config, inputs.description, inputs.extent, self.checkpoint,
                          inputs.map_walls, self.latest_odometry)
        for level, text in run.notes:
            # one call site per level: rclpy refuses two severities from one line
            if level == 'error':
                log.error(text)
            elif level == 'warning':
                log.warning(text)
            else:
                log.info(text)
        self.learner, self.realtime = run.learner, run.realtime
        outputs = RunOutputs(self.o, run, inputs, self.checkpoint, self.clock, log.info)
        if self.o.lockstep:
            self.lockstep = LockstepDriver(self.o, run.lockstep, outputs, self.episode_clients,
                                           LockstepPort(self._publish, self._warn, log.warning))
        else:
            resets = RealtimeResets(self.realtime, self.episode_clients,
                                    functools.partial(self._warn, error=True))
            port = DriverPort(self._publish, lambda name: self.cmd_pubs[name].publish(Twist()),
                              self._warn, log.info,
                              lambda name: self.reset_clients[name].service_is_ready(),
                              lambda name: self.resume_services[name].srv_name)
            self.driver = RealtimeDriver(self.o, self.realtime, outputs, resets, self.clock,
                                         port)
        self.outputs = outputs

    # -- steps, commands and the watchdog ------------------------------------------------------

    def on_odom(self, name: str, data: bytes) -> None:
        try:
            odometry = odometry_from_cdr(data, self.inputs.extent)
        except ValueError as error:
            self._warn(f'{_topic(name, "odom")}: message dropped ({error})')
            return
        if self.o.lockstep:   # every message is a step (crm_agent.lockstep_driver)
            if self.lockstep is not None:
                self.lockstep.on_odometry(name, odometry)
            return
        held = self.latest_odometry[name].held_stamp_ns
        if not self.latest_odometry[name].offer(odometry, time.monotonic()):
            self._warn(f'{_topic(name, "odom")}: stamp {odometry.stamp_ns} ns is not newer '
                       f'than the held {held} ns (out of order or repeated): message dropped')

    def on_dfa_step(self, name: str, data: bytes) -> None:
        if self.outputs is None or not (self.o.lockstep or self.o.train):
            return
        try:
            record = dfa_step_from_cdr(data, self.learner.n_dfa_states)
        except ValueError as error:
            self._warn(f'{_topic(name, "dfa/step")}: message dropped ({error})')
            return
        if self.lockstep is not None:
            self.lockstep.on_record(name, record)
        else:  # real-time training: folded into the next control tick
            self.realtime.on_record(name, record)

    def on_dfa_state(self, name: str, msg: Int32) -> None:
        self.latest_dfa_state[name] = int(msg.data)
        if self.realtime is not None:
            self.realtime.on_dfa_state(name, int(msg.data))

    def _publish(self, name: str, action: int, v_last: float) -> None:
        twist = action_to_twist(action, v_last, self.o.turn_deg, self.o.accel, self.o.dt)
        msg = Twist()
        msg.linear.x, msg.angular.z = twist.linear_x, twist.angular_z
        self.cmd_pubs[name].publish(msg)
        if self.q_values.watched(name):   # the values the action was chosen from
            features, u, greedy = (self.lockstep or self.driver).acted_from(name)
            self.q_values.publish(name, self.learner, features, u, action, greedy)

    def check_progress(self) -> None:
        """Lockstep watchdog (crm_agent.lockstep_driver): stuck episodes are restarted."""
        if self.lockstep is not None:
            self.lockstep.check_progress(time.monotonic())

    # -- real-time driving (lockstep:=false) ---------------------------------------------------

    def on_control(self) -> None:
        self.finished = self.driver.tick(time.monotonic(), self.done) or self.finished

    def on_resume(self, name: str, response: Trigger.Response) -> Trigger.Response:
        """An operator put the robot where its next episode starts (``hold``)."""
        if self.driver is None:
            response.success, response.message = False, not_holding(name)
            return response
        response.success, response.message = self.driver.resume(name)
        self.finished = self.finished or self.realtime.done
        return response

    def finish(self, interrupted: bool = False) -> dict:
        """Save the checkpoint, write summary.json and the learning curve (no ROS needed)."""
        return self.outputs.finish(interrupted, getattr(self.lockstep, 'aborted', 0))


def _spin(node: AgentNode, stop_requested) -> None:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not node.done and not stop_requested() and executor.context.ok():
        executor.spin_once(timeout_sec=0.1)


def _close(node: AgentNode, interrupted: bool) -> None:
    if node.outputs is None:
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
