"""ROS 2 node of the learning agent: odom and the monitor's topics in, cmd_vel out.

Thin adapter: the lockstep pairing and episode logic are in :mod:`crm_agent.lockstep`, the
learning in :mod:`crm_agent.learner`; this module declares parameters, converts messages and
wires subscriptions, service clients and timers. Protocol: docs/interfaces.md; parameters and
outputs: docs/crm_agent.md.

Per robot namespace ``ns`` (parameter ``robots``; ``''`` = the node's own namespace) it
subscribes ``ns/odom``, ``ns/dfa/step``, ``ns/dfa/description`` (latched), ``ns/dfa/state``
(latched, real-time mode) and ``ns/map`` (latched OccupancyGrid, for the extent), publishes
``ns/cmd_vel`` and calls ``ns/dfa/reset`` and ``ns/reset`` (std_srvs/Trigger). ``ns/odom`` is
reliable in lockstep (every step counts) and best-effort in real-time mode (matches robots that
publish it best-effort as well as reliable ones; only the newest message counts there).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from crm_agent.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from crm_agent.checkpoint import state_digest
from crm_agent.checkpoint import task_key as _task_key
from crm_agent.crm import decision_states, parse_dfa_step
from crm_agent.dqn import DQNConfig, field_help
from crm_agent.lookahead import MapModel, attach_lookahead, walls_from_occupancy
from crm_agent.features import OBS_DIM, Extent, odometry_features, yaw_from_quaternion
from crm_agent.learner import Learner
from crm_agent.return_bounds import describe as describe_bounds
from crm_agent.return_bounds import return_bounds
from crm_agent.learning_curve import plot_learning_curve
from crm_agent.lockstep import (TRANSITION_FIELDS, Act, EpisodeOver, LockstepAgent, Odometry,
                                Phase, RobotLockstep)
from crm_agent.peer_return import Announcement, PeerReturns, map_key
from crm_agent.realtime import LatestOdometry
from crm_agent.reset_gate import PEER_RETURN_GRACE_S, STALE_STEP_DRAIN_S, ResetGate
from crm_agent.run_log import RunLog, append_csv, drop_rows_after
from crm_agent.twist import action_to_twist

import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid
from nav_msgs.msg import Odometry as OdometryMsg
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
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
MODES = ('train', 'eval')
# realtime_steps values other than a running episode's tick count
RT_RESETTING = -2   # dfa/reset (and the robot's reset) requested, not answered yet: hold still
RT_OVER = -1        # this robot's episode is over and no other one follows: hold still


class ConfigError(ValueError):
    """A parameter that stops start-up; the message names it."""


def _topic(ns: str, name: str) -> str:
    return f'{ns.strip("/")}/{name}' if ns.strip('/') else name


class AgentNode(Node):
    """Parameters: see :data:`NODE_PARAMETERS` and the fields of :class:`DQNConfig`."""

    NODE_PARAMETERS = {
        'mode': ('train', 'train (lockstep learning) or eval (greedy, from a checkpoint)'),
        'episodes': (150, 'training episodes (eval mode: greedy episodes)'),
        'max_episode_steps': (500, 'time limit of an episode, steps (not a terminal state)'),
        'seed': (0, 'seed of network initialisation, exploration and sampling'),
        'crm': (True, 'counterfactual experiences for every DFA state (false: real one only)'),
        'robots': ([''], "robot namespaces; [''] = this node's own namespace"),
        'run_dir': ('', 'output folder: checkpoints/, episodes.csv, summary.json, ...'),
        'checkpoint': ('', 'checkpoint to resume training from or to evaluate'),
        'resume': (False, 'with checkpoint: continue that run (its episode schedule; '
                   'run_dir keeps the history up to the checkpoint) instead of training '
                   '`episodes` more from its weights'),
        'eval_every': (10, 'greedy evaluation episodes after every this many training episodes'),
        'eval_episodes': (1, 'greedy episodes per evaluation'),
        'checkpoint_every': (50, 'save checkpoints/last.pt every this many training episodes'),
        'save_buffer': (True, 'store the replay buffer in checkpoints (exact resume)'),
        'lockstep': (True, 'one cmd_vel per simulator step (false: drive on a timer)'),
        'control_period': (0.1, 'real-time mode: seconds between commands'),
        'odom_timeout': (0.5, 'real-time mode: odometry older than this (s) -> zero Twist'),
        'step_timeout': (10.0, 'lockstep: restart an episode stuck this long (s)'),
        'map_width': (0, 'map width in cells (0 = from the map topic or the checkpoint)'),
        'map_height': (0, 'map height in cells (0 = from the map topic or the checkpoint)'),
        'v_max': (0.4, 'top robot speed, m/s (feature scale)'),
        'turn_deg': (30.0, 'heading change of LEFT/RIGHT, degrees'),
        'accel': (0.1, 'speed change of FORWARD/BACKWARD, m/s'),
        'dt': (1.0, 'simulator step, s'),
        'record_transitions': (False, 'write every real transition to run_dir/transitions.csv'),
        'realtime_lookahead': (False, 'real-time mode: greedy actions look ahead too (off: a '
                               'robot moving between decisions is not the discrete-step model '
                               'the lookahead steps through; plain greedy)'),
        'torch_threads': (1, 'torch CPU threads (1: small networks gain nothing from more)'),
    }

    def __init__(self) -> None:
        super().__init__('agent_node')
        self.p = {}
        for name, (default, description) in self.NODE_PARAMETERS.items():
            self.p[name] = self.declare_parameter(
                name, default, ParameterDescriptor(description=description,
                                                   dynamic_typing=True)).value
        helps = field_help()
        dqn = {}
        for name, default in DQNConfig().to_dict().items():
            dqn[name] = self.declare_parameter(name, default, ParameterDescriptor(
                description=helps.get(name, ''), dynamic_typing=True)).value
        self._check_parameters()
        torch.set_num_threads(max(1, int(self.p['torch_threads'])))
        try:
            self.config = DQNConfig.from_dict(dqn)
        except ValueError as error:
            raise ConfigError(str(error)) from None
        self.mode = self.p['mode']
        self.train = self.mode == 'train'
        self.robot_names = [str(ns).strip('/') for ns in self.p['robots']] or ['']
        if len(set(self.robot_names)) != len(self.robot_names):
            raise ConfigError(f"parameter 'robots' lists a namespace twice: {self.robot_names}")
        self.run_dir = Path(self.p['run_dir']) if self.p['run_dir'] else None
        self.checkpoint = None
        if self.p['checkpoint']:
            try:
                self.checkpoint = load_checkpoint(self.p['checkpoint'])
            except CheckpointError as error:
                raise ConfigError(f"parameter 'checkpoint': {error}") from None
        elif not self.train:
            raise ConfigError("mode 'eval' needs parameter 'checkpoint'")

        self.description: dict | None = None
        self.extent: Extent | None = None
        self.map_walls: np.ndarray | None = None   # from the first robot's map topic
        self.map_model: MapModel | None = None
        if self.p['map_width'] and self.p['map_height']:
            self.extent = Extent(int(self.p['map_width']), int(self.p['map_height']),
                                 float(self.p['v_max']))
        elif self.checkpoint is not None:
            self.extent = self.checkpoint.extent
        self.learner: Learner | None = None
        self.agent: LockstepAgent | None = None
        self.log: RunLog | None = None
        self.done = False
        self.exit_code = 0
        self.started_wall = time.monotonic()
        self.start_env_steps = 0
        self.greedy_rows: list[dict] = []
        self.train_success: list[float] = []
        self.aborted = 0
        self.peers = PeerReturns()        # latched announcements: tells a restarted peer
        self.reset_gate = ResetGate(PEER_RETURN_GRACE_S, STALE_STEP_DRAIN_S)
        self._transition_file = None

        self.robots = {name: RobotLockstep(name) for name in self.robot_names}
        self.progress_at = {name: time.monotonic() for name in self.robot_names}
        self.cmd_pubs, self.reset_clients, self.dfa_reset_clients = {}, {}, {}
        self.latest_odometry = {name: LatestOdometry() for name in self.robot_names}
        self.latest_dfa_state: dict[str, int] = {}
        self.realtime_steps = {name: RT_RESETTING for name in self.robot_names}
        self.realtime_started = 0   # real-time episodes begun, all robots together
        odom_qos = STEP_QOS if self.p['lockstep'] else REALTIME_ODOM_QOS
        self.subscriptions_ = []
        for name in self.robot_names:
            self.cmd_pubs[name] = self.create_publisher(Twist, _topic(name, 'cmd_vel'), STEP_QOS)
            self.reset_clients[name] = self.create_client(Trigger, _topic(name, 'reset'))
            self.dfa_reset_clients[name] = self.create_client(Trigger, _topic(name, 'dfa/reset'))
            self.subscriptions_ += [
                self.create_subscription(OdometryMsg, _topic(name, 'odom'),
                                         lambda m, n=name: self.on_odom(n, m), odom_qos),
                self.create_subscription(Float64MultiArray, _topic(name, 'dfa/step'),
                                         lambda m, n=name: self.on_dfa_step(n, m), STEP_QOS),
                self.create_subscription(String, _topic(name, 'dfa/description'),
                                         lambda m, n=name: self.on_description(n, m),
                                         LATCHED_QOS),
                self.create_subscription(Int32, _topic(name, 'dfa/state'),
                                         lambda m, n=name: self.on_dfa_state(n, m),
                                         LATCHED_QOS),
                self.create_subscription(OccupancyGrid, _topic(name, 'map'),
                                         lambda m, n=name: self.on_map(n, m), LATCHED_QOS),
            ]
        self.setup_timer = self.create_timer(0.2, self.try_start)
        self.watchdog = self.create_timer(1.0, self.check_progress)
        self.control_timer = None
        self.get_logger().info(
            f'{self.mode} mode, {"lockstep" if self.p["lockstep"] else "real-time"}, robots '
            f'{self.robot_names}, CRM {"on" if self.p["crm"] else "off"}; waiting for the DFA '
            f'description{"" if self.extent else " and the map"}')

    # -- parameters ---------------------------------------------------------------------------

    def _check_parameters(self) -> None:
        p = self.p
        if p['mode'] not in MODES:
            raise ConfigError(f"parameter 'mode' must be one of {', '.join(MODES)}, "
                              f"got {p['mode']!r}")
        for name in ('episodes', 'max_episode_steps', 'seed', 'eval_every', 'eval_episodes',
                     'checkpoint_every', 'map_width', 'map_height', 'torch_threads'):
            if isinstance(p[name], bool) or not isinstance(p[name], int) or p[name] < 0:
                raise ConfigError(f'parameter {name!r} must be a non-negative integer, got '
                                  f'{p[name]!r}')
        for name in ('control_period', 'odom_timeout', 'step_timeout', 'v_max', 'turn_deg',
                     'accel', 'dt'):
            if isinstance(p[name], bool) or not isinstance(p[name], (int, float)) or not (
                    math.isfinite(p[name]) and p[name] > 0):
                raise ConfigError(f'parameter {name!r} must be a positive number, got '
                                  f'{p[name]!r}')
            p[name] = float(p[name])
        for name in ('crm', 'lockstep', 'save_buffer', 'record_transitions',
                     'realtime_lookahead', 'resume'):
            if not isinstance(p[name], bool):
                raise ConfigError(f'parameter {name!r} must be true or false, got {p[name]!r}')
        if not isinstance(p['robots'], (list, tuple)) or not all(
                isinstance(ns, str) for ns in p['robots']):
            raise ConfigError(f"parameter 'robots' must be a list of namespaces, got "
                              f"{p['robots']!r}")
        if p['mode'] == 'train' and not p['lockstep']:
            raise ConfigError("mode 'train' needs lockstep:=true (real-time mode only drives)")
        if p['resume'] and not (p['checkpoint'] and p['mode'] == 'train'):
            raise ConfigError("parameter 'resume' needs mode 'train' and a 'checkpoint'")
        if p['episodes'] < 1 or p['max_episode_steps'] < 1:
            raise ConfigError("parameters 'episodes' and 'max_episode_steps' must be >= 1")

    # -- latched inputs and start-up ----------------------------------------------------------

    def on_description(self, robot: str, msg: String) -> None:
        try:
            description = json.loads(msg.data)
            n = int(description['n_states'])
            accepting, failure = list(description['accepting']), list(description['failure'])
            if n < 1 or any(not 0 <= int(u) < n for u in accepting + failure):
                raise ValueError('states outside 0..n_states-1')
        except (ValueError, KeyError, TypeError) as error:
            self.get_logger().error(f'{_topic(robot, "dfa/description")}: unusable DFA '
                                    f'description ({error})', throttle_duration_sec=WARN_PERIOD_S)
            return
        announcement = self.peers.announced(robot, 'task', _task_key(description))
        if announcement is Announcement.CHANGED:
            self._peer_changed(robot, 'dfa/description', 'another task')
            return
        if announcement is Announcement.SAME:
            self._peer_returned(robot, 'dfa/description', 'monitor')
            return
        if self.description is None:
            self.description = description
            self._check_gamma(description)
        elif _task_key(description) != _task_key(self.description):
            self.get_logger().error(
                f'{_topic(robot, "dfa/description")} describes a different task than the first '
                f'robot: ignored (all robots must share one task)',
                throttle_duration_sec=WARN_PERIOD_S)

    def _check_gamma(self, description: dict) -> None:
        gamma = description.get('reward', {}).get('gamma')
        if gamma is not None and description['reward'].get('shaping') == 'potential' and abs(
                float(gamma) - self.config.gamma) > 1e-12:
            self.get_logger().warning(
                f'the monitor shapes with gamma {gamma} but the learner uses gamma '
                f'{self.config.gamma}: potential shaping then changes the optimal policy')

    def on_map(self, robot: str, msg: OccupancyGrid) -> None:
        try:
            extent = Extent(int(msg.info.width), int(msg.info.height), float(self.p['v_max']))
        except ValueError as error:
            self.get_logger().error(f'{_topic(robot, "map")}: {error}',
                                    throttle_duration_sec=WARN_PERIOD_S)
            return
        announcement = self.peers.announced(robot, 'map', map_key(
            extent.width, extent.height, np.asarray(msg.data, dtype=np.int8).tobytes()))
        if announcement is Announcement.CHANGED:
            self._peer_changed(robot, 'map', 'another map')
            return
        if announcement is Announcement.SAME:
            self._peer_returned(robot, 'map', 'simulator')
            return
        if abs(msg.info.resolution - 1.0) > 1e-9:
            self.get_logger().warning(f'{_topic(robot, "map")} resolution is '
                                      f'{msg.info.resolution} m; features assume 1 m cells',
                                      throttle_duration_sec=WARN_PERIOD_S)
        if self.map_walls is None and len(msg.data) == extent.width * extent.height:
            self.map_walls = walls_from_occupancy(extent.width, extent.height, msg.data)
        if self.extent is None:
            self.extent = extent
        elif (extent.width, extent.height) != (self.extent.width, self.extent.height):
            self.get_logger().warning(
                f'{_topic(robot, "map")} is {extent.width} x {extent.height} cells, the agent '
                f'uses {self.extent.width} x {self.extent.height} (checkpoint or parameters)',
                throttle_duration_sec=WARN_PERIOD_S)

    def _peer_returned(self, robot: str, topic: str, peer: str) -> None:
        """A latched input heard again, unchanged: its node restarted (crm_agent.peer_return).
        In lockstep the episode it cut is begun again once the robot's services are back."""
        if self.agent is None or not self.p['lockstep']:
            self.get_logger().info(f'{_topic(robot, topic)} announced again, unchanged (the '
                                   f'{peer} restarted)')
            return
        if self.agent.cut_by_peer(self.robots[robot]):
            self.get_logger().warning(
                f'robot {robot!r}: {_topic(robot, topic)} announced again, unchanged: the '
                f'{peer} restarted; restarting the episode it cut '
                f'({self.agent.peer_restarts} so far)')
            self.reset_gate.peer_returned(robot, time.monotonic())
            self.start_episode(robot)

    def _peer_changed(self, robot: str, topic: str, what: str) -> None:
        self.get_logger().error(
            f'{_topic(robot, topic)} announced {what} than at start-up (a node came back with '
            f'other parameters): stopping; the checkpoint is saved')
        self.exit_code = 2
        self.done = True

    def try_start(self) -> None:
        """Build the learner once the task, the extent and the services are known."""
        if self.agent is not None or self.done:
            return
        if self.description is None or self.extent is None:
            return
        missing = self._missing_for_start()
        if missing:
            self.get_logger().info(f'waiting for {", ".join(missing)}',
                                   throttle_duration_sec=WARN_PERIOD_S)
            return
        try:
            self._build()
        except ConfigError as error:
            self.get_logger().error(str(error))
            self.exit_code = 2
            self.done = True
            return
        self.destroy_timer(self.setup_timer)
        if self.p['lockstep']:
            for name in self.robot_names:
                self.start_episode(name)
        else:
            for name in self.robot_names:
                self._realtime_begin(name)
            self.control_timer = self.create_timer(self.p['control_period'], self.on_control)

    def _resumed_schedule(self) -> dict | None:
        """``resume``: the episode schedule the checkpoint stored (older checkpoints: its
        training episodes, no evaluation pending)."""
        if not self.p['resume']:
            return None
        return self.checkpoint.metadata.get('schedule') or {
            'finished_train': self.learner.episodes, 'finished_greedy': 0, 'pending_greedy': 0}

    def _missing_for_start(self) -> list[str]:
        """What start-up still waits for, besides the task and the extent.

        Lockstep needs every robot's ``dfa/reset`` and ``reset``. Real-time mode needs
        ``dfa/reset`` (the first episode starts a new task episode, whatever a previous run left
        in the monitor) and the monitor's latched ``dfa/state``: once that old value is in, the
        state published after the reset is the only newer one.
        """
        missing = []
        for name in self.robot_names:
            services = [self.dfa_reset_clients[name]]
            if self.p['lockstep']:
                services.append(self.reset_clients[name])
            missing += [f'service {c.srv_name}' for c in services if not c.service_is_ready()]
            if not self.p['lockstep'] and name not in self.latest_dfa_state:
                missing.append(f'topic {_topic(name, "dfa/state")}')
        return missing

    def _build(self) -> None:
        description = self.description
        n_states = int(description['n_states'])
        if self.checkpoint is not None:
            if _task_key(self.checkpoint.dfa_description) != _task_key(description):
                raise ConfigError(
                    f'checkpoint {self.p["checkpoint"]} was trained on task '
                    f'{self.checkpoint.dfa_description.get("formula")!r} '
                    f'({self.checkpoint.learner.n_dfa_states} DFA states); the monitor runs '
                    f'{description.get("formula")!r} ({n_states} states)')
            self.learner = self.checkpoint.learner
            self.get_logger().info(f'loaded {self.p["checkpoint"]}: {self.learner.env_steps} '
                                   f'env steps, {self.learner.episodes} episodes (its stored '
                                   f'hyperparameters are used)')
        else:
            self.learner = Learner(OBS_DIM, n_states, self.config, int(self.p['seed']))
        self._build_map_model(description)
        try:  # the bounds of the monitor's reward, which may differ from the checkpoint's
            bounds = return_bounds(description, self.learner.config.gamma)
        except ValueError as error:
            self.get_logger().error(f'{error}; training without bounded bootstrapping')
            bounds = None
        self.learner.set_return_bounds(bounds)
        decision = decision_states(n_states, description['accepting'], description['failure'])
        self.terminal_states = set(description['accepting']) | set(description['failure'])
        transition_log = None
        schedule = self._resumed_schedule()
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            if schedule is not None:
                drop_rows_after(self.run_dir, schedule['finished_train'],
                                schedule['finished_greedy'])
            if self.p['record_transitions']:
                self._transition_file, writer = append_csv(self.run_dir / 'transitions.csv',
                                                           TRANSITION_FIELDS)
                transition_log = writer.writerow
        self.log = RunLog(self.run_dir)
        self.agent = LockstepAgent(self.learner, decision, bool(self.p['crm']),
                                   int(self.p['max_episode_steps']), self.train,
                                   int(self.p['episodes']), int(self.p['eval_every']),
                                   int(self.p['eval_episodes']), transition_log,
                                   self.map_model, self.extent,
                                   (self.task.next_state, self.task.reward))
        if schedule is not None:
            try:
                self.agent.resume(schedule)
            except ValueError as error:
                raise ConfigError(f"parameter 'checkpoint': {error}") from None
            self.get_logger().info(
                f'resumed from {self.p["checkpoint"]}: {self.agent.finished_train} training '
                f'episodes done, {self.learner.env_steps} env steps, {self.learner.updates} '
                f'updates, replay buffer {len(self.learner.buffer)}, state digest '
                f'{state_digest(self.learner)}')
        self.started_wall = time.monotonic()
        self.start_env_steps = self.learner.env_steps
        self.get_logger().info(
            f'task {description.get("formula")!r}: {n_states} DFA states '
            f'({len(decision)} decision states), map extent {self.extent.width} x '
            f'{self.extent.height}; starting {self.p["episodes"]} {self.mode} episodes')
        if self.learner.config.bound_bootstrap:
            self.get_logger().info(describe_bounds(self.learner.return_bounds, decision))

    # -- lockstep episodes --------------------------------------------------------------------

    def start_episode(self, name: str) -> None:
        greedy = self.agent.next_episode()
        robot = self.robots[name]
        if greedy is None:
            robot.phase = Phase.IDLE
            self._check_all_done()
            return
        self._reset(name, greedy)

    def _reset(self, name: str, greedy: bool) -> None:
        robot = self.robots[name]
        robot.begin_reset(greedy)
        self.progress_at[name] = time.monotonic()
        self._send_reset(name)

    def _send_reset(self, name: str) -> None:
        robot = self.robots[name]
        ready = (self.dfa_reset_clients[name].service_is_ready()
                 and self.reset_clients[name].service_is_ready())
        if not self.reset_gate.may_reset(name, time.monotonic(), ready):
            return   # crm_agent.reset_gate: the watchdog asks again
        future = self.dfa_reset_clients[name].call_async(Trigger.Request())
        generation = robot.reset_generation
        future.add_done_callback(lambda f, n=name: self.on_dfa_reset(n, f, generation))

    def on_dfa_reset(self, name: str, future, generation: int) -> None:
        robot = self.robots[name]
        if generation != robot.reset_generation:
            return   # the answer to a reset that was superseded (a peer restarted)
        try:
            response = future.result()
            episode = int(json.loads(response.message)['episode'])
        except Exception as error:  # a bad response must not kill the node
            self.get_logger().error(f'{_topic(name, "dfa/reset")}: unusable response ({error}); '
                                    f'retrying', throttle_duration_sec=WARN_PERIOD_S)
            self._reset(name, robot.greedy)
            return
        held_until = self.reset_gate.monitor_answered(name, episode, generation,
                                                      time.monotonic())
        if held_until is not None:   # after a step timeout: drain (crm_agent.reset_gate)
            self.progress_at[name] = held_until
            return
        self._send_sim_reset(name, episode, generation)

    def _send_sim_reset(self, name: str, episode: int, generation: int) -> None:
        self.robots[name].monitor_reset_done(episode)
        future = self.reset_clients[name].call_async(Trigger.Request())
        future.add_done_callback(lambda f, n=name: self.on_sim_reset(n, f, generation))

    def on_sim_reset(self, name: str, future, generation: int) -> None:
        if generation != self.robots[name].reset_generation:
            return
        try:
            future.result()
        except Exception as error:
            self.get_logger().error(f'{_topic(name, "reset")} failed ({error}); retrying',
                                    throttle_duration_sec=WARN_PERIOD_S)
            self._reset(name, self.robots[name].greedy)
            return
        self.robots[name].sim_reset_done()
        self._advance(name)

    def on_odom(self, name: str, msg: OdometryMsg) -> None:
        try:
            odometry = self._odometry(msg)
        except ValueError as error:
            self.get_logger().warning(f'{_topic(name, "odom")}: message dropped ({error})',
                                      throttle_duration_sec=WARN_PERIOD_S)
            return
        if self.p['lockstep']:
            # Counted, not ordered by stamp: message #k is step k (crm_agent.lockstep).
            if self.agent is not None:
                self.robots[name].on_odometry(odometry)
                self._advance(name)
            return
        latest = self.latest_odometry[name]
        held = latest.held_stamp_ns
        if not latest.offer(odometry, time.monotonic()):
            self.get_logger().warning(
                f'{_topic(name, "odom")}: stamp {odometry.stamp_ns} ns is not newer than the '
                f'held {held} ns (out of order or repeated): message dropped',
                throttle_duration_sec=WARN_PERIOD_S)

    def _odometry(self, msg: OdometryMsg) -> Odometry:
        pose, q = msg.pose.pose.position, msg.pose.pose.orientation
        values = (pose.x, pose.y, q.x, q.y, q.z, q.w, msg.twist.twist.linear.x)
        if not all(math.isfinite(v) for v in values):
            raise ValueError('non-finite pose or twist')
        if self.extent is None:
            raise ValueError('map extent not known yet')
        yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
        v = msg.twist.twist.linear.x
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        return Odometry(odometry_features(pose.x, pose.y, yaw, v, self.extent), float(v), stamp)

    def on_dfa_step(self, name: str, msg: Float64MultiArray) -> None:
        if self.agent is None or not self.p['lockstep']:
            return
        try:
            record = parse_dfa_step(msg.data, self.learner.n_dfa_states,
                                    int(msg.layout.data_offset))
        except ValueError as error:
            self.get_logger().warning(f'{_topic(name, "dfa/step")}: message dropped ({error})',
                                      throttle_duration_sec=WARN_PERIOD_S)
            return
        self.robots[name].on_record(record)
        self._advance(name)

    def on_dfa_state(self, name: str, msg: Int32) -> None:
        self.latest_dfa_state[name] = int(msg.data)

    def _advance(self, name: str) -> None:
        robot = self.robots[name]
        try:
            while (step := robot.take_ready()) is not None:
                self.progress_at[name] = time.monotonic()
                outcome = self.agent.process(robot, step)
                if isinstance(outcome, Act):
                    self._publish(name, outcome.action, outcome.v_last)
                elif isinstance(outcome, EpisodeOver):
                    self._episode_over(outcome)
                    self.start_episode(name)
                    return
        except Exception as error:  # never die of a message: log and restart the episode
            self.get_logger().error(f'robot {name!r}: step failed ({error!r}); restarting the '
                                    f'episode', throttle_duration_sec=WARN_PERIOD_S)
            self.agent.restart(robot.greedy)
            self.start_episode(name)

    def _publish(self, name: str, action: int, v_last: float) -> None:
        twist = action_to_twist(action, v_last, self.p['turn_deg'], self.p['accel'],
                                self.p['dt'])
        msg = Twist()
        msg.linear.x = twist.linear_x
        msg.angular.z = twist.angular_z
        self.cmd_pubs[name].publish(msg)

    def _episode_over(self, outcome: EpisodeOver) -> None:
        row = dict(outcome.row, wall_s=round(time.monotonic() - self.started_wall, 3))
        self.log.episode(row)
        if row['greedy']:
            self.greedy_rows.append(row)
            if self.train:
                self._log_greedy_evaluation(row)
        else:
            self.train_success.append(float(row['success']))
            every = int(self.p['checkpoint_every'])
            if every and self.agent.finished_train % every == 0:
                self.save()
        self._progress(row)

    def _log_greedy_evaluation(self, row: dict) -> None:
        recent = self.greedy_rows[-max(int(self.p['eval_episodes']), 1):]
        ok = [r['success'] for r in recent]
        self.log.evaluation({
            'episode': self.agent.finished_train, 'env_steps': self.learner.env_steps,
            'updates': self.learner.updates, 'success_rate': float(np.mean(ok)),
            'random_success_rate': float('nan'),
            'mean_length': float(np.mean([r['length'] for r in recent])),
            'mean_success_length': float(np.mean([r['length'] for r in recent if r['success']]))
            if any(ok) else float('nan'), 'fixed_start_success': row['success'],
            'fixed_start_length': row['length'], 'episodes': len(recent),
            'solved': float(np.mean(ok)) >= 0.95, 'wall_s': row['wall_s']})

    def _progress(self, row: dict) -> None:
        learner = self.learner
        elapsed = max(time.monotonic() - self.started_wall, 1e-9)
        sps = (learner.env_steps - self.start_env_steps) / elapsed
        recent = self.train_success[-20:]
        kind = 'greedy' if row['greedy'] else 'train '
        total = self.p['episodes']
        label = f' [{row["robot"]}]' if row['robot'] else ''
        print(f'agent_node: {kind} episode {row["episode"]:4d}/{total}{label}  '
              f'{"success" if row["success"] else "fail   "}  {row["length"]:4d} steps  return '
              f'{row["return"]:7.3f}  eps {row["epsilon"]:.2f}  running success (last '
              f'{len(recent)}) {np.mean(recent) if recent else 0.0:4.0%}  buffer '
              f'{len(learner.buffer)}  {sps:.0f} steps/s', flush=True)
        self.log.scalar('charts/SPS', sps, learner.env_steps)
        if learner.last_update is not None:
            self.log.scalar('losses/td_loss', learner.last_update.td_loss, learner.env_steps)

    def check_progress(self) -> None:
        """Lockstep watchdog: a robot waiting too long for a step gets its episode restarted."""
        if self.agent is None or not self.p['lockstep']:
            return
        now = time.monotonic()
        generations = {name: r.reset_generation for name, r in self.robots.items()}
        for name, held in self.reset_gate.due_sim_resets(now, generations):
            self._send_sim_reset(name, held.episode, held.generation)
        for name in list(self.reset_gate.waiting):
            if self.robots[name].phase == Phase.RESETTING_MONITOR:
                self._send_reset(name)
            else:
                self.reset_gate.waiting.discard(name)
        for name, robot in self.robots.items():
            if robot.phase in (Phase.IDLE, Phase.OVER):
                continue
            if now - self.progress_at[name] > self.p['step_timeout']:
                self.aborted += 1
                self.get_logger().warning(
                    f'robot {name!r}: nothing for {self.p["step_timeout"]:.0f} s while waiting '
                    f'for {robot.waiting_for}; restarting the episode')
                self.agent.restart(robot.greedy)
                self.reset_gate.step_timed_out(name)
                self.start_episode(name)

    def _check_all_done(self) -> None:
        if self.agent.all_started and all(r.phase == Phase.IDLE for r in self.robots.values()):
            self.done = True

    # -- real-time driving (eval mode, lockstep:=false) ---------------------------------------

    def on_control(self) -> None:
        now = time.monotonic()
        for name in self.robot_names:
            try:
                self._control(name, now)
            except Exception as error:
                self.get_logger().error(f'robot {name!r}: control failed ({error!r})',
                                        throttle_duration_sec=WARN_PERIOD_S)
                self._publish_zero(name)

    def _control(self, name: str, now: float) -> None:
        odometry = self.latest_odometry[name].fresh(now, self.p['odom_timeout'])
        u = self.latest_dfa_state.get(name)
        if odometry is None or u is None:
            self.get_logger().warning(
                f'robot {name!r}: no fresh odometry (or DFA state): holding still',
                throttle_duration_sec=WARN_PERIOD_S)
            self._publish_zero(name)
            return
        if self.realtime_steps[name] < 0:  # resetting, or over: hold still
            self._publish_zero(name)
            return
        if u in self.terminal_states or self.realtime_steps[name] >= self.p['max_episode_steps']:
            self._publish_zero(name)
            row = {'episode': len(self.greedy_rows) + 1, 'robot': name,
                   'env_steps': 0, 'updates': self.learner.updates,
                   'length': self.realtime_steps[name], 'return': float('nan'),
                   'success': u in set(self.description['accepting']), 'epsilon': 0.0,
                   'greedy': True, 'wall_s': round(now - self.started_wall, 3)}
            self.greedy_rows.append(row)
            self.log.episode(row)
            self._progress(row)
            self.realtime_steps[name] = RT_OVER
            self._realtime_next(name)
            return
        action = int(self.learner.act(odometry.features[None], np.array([u]), greedy=True)[0])
        self._publish(name, action, odometry.v)
        self.realtime_steps[name] += 1

    def _realtime_next(self, name: str) -> None:
        """Another real-time episode if one is wanted and the robot can be reset, else stop."""
        clients = (self.dfa_reset_clients[name], self.reset_clients[name])
        if self.realtime_started < self.p['episodes'] and all(
                c.service_is_ready() for c in clients):
            self._realtime_begin(name)
        elif all(s == RT_OVER for s in self.realtime_steps.values()):
            self.done = True

    def _realtime_begin(self, name: str) -> None:
        """Start a real-time episode: a new task episode in the monitor (``dfa/reset``), then
        the robot's ``reset`` if it offers one; the robot holds still until both answered.

        The first episode of a run resets the monitor too: a robot that cannot reset is put
        back by hand, and the monitor may still hold the last run's goal state."""
        if self.realtime_started >= self.p['episodes']:
            self.realtime_steps[name] = RT_OVER
            if all(s == RT_OVER for s in self.realtime_steps.values()):
                self.done = True
            return
        self.realtime_started += 1
        self.realtime_steps[name] = RT_RESETTING
        self._realtime_reset(name)

    def _realtime_reset(self, name: str) -> None:
        def retry(service: str, problem: str) -> None:
            self.get_logger().error(f'{_topic(name, service)} failed ({problem}); retrying',
                                    throttle_duration_sec=WARN_PERIOD_S)
            self._realtime_reset(name)

        def after_robot_reset(future) -> None:
            problem = _trigger_problem(future)
            if problem:
                retry('reset', problem)
                return
            # The robot was moved: only odometry that arrives from now on describes it.
            self.latest_odometry[name].forget()
            self.realtime_steps[name] = 0

        def after_dfa_reset(future) -> None:
            problem = _trigger_problem(future)
            if problem:
                retry('dfa/reset', problem)
                return
            # The monitor is back in the initial state (it also republishes dfa/state, which
            # may arrive before or after this response; both say the same).
            self.latest_dfa_state[name] = int(self.description['initial'])
            if self.reset_clients[name].service_is_ready():
                self.reset_clients[name].call_async(Trigger.Request()).add_done_callback(
                    after_robot_reset)
            else:  # a robot that cannot reset: the episode starts where it stands
                self.realtime_steps[name] = 0

        self.dfa_reset_clients[name].call_async(Trigger.Request()).add_done_callback(
            after_dfa_reset)

    def _publish_zero(self, name: str) -> None:
        self.cmd_pubs[name].publish(Twist())

    # -- the end ------------------------------------------------------------------------------

    def _build_map_model(self, description: dict) -> None:
        """The map model greedy actions look ahead through: the checkpoint's, or the walls of
        the ``map`` topic with the colours still to be learned (as the robots enter cells)."""
        from automaton_monitor.task import Task

        self.task = Task.from_description(description)
        shape = (self.extent.height, self.extent.width)
        if self.checkpoint is not None and self.checkpoint.map_model is not None and (
                self.checkpoint.map_model.walls.shape == shape):
            self.map_model, source = self.checkpoint.map_model, "the checkpoint's map model"
        elif self.map_walls is not None and self.map_walls.shape == shape:
            self.map_model, source = MapModel(self.map_walls), 'the map topic\'s walls'
        lookahead = self.learner.config.lookahead
        self.learner.lookahead = None
        if lookahead <= 0:
            return
        if not self.p['lockstep'] and not self.p['realtime_lookahead']:
            self.get_logger().info(
                f'real-time control: greedy actions are plain greedy, not {lookahead} steps '
                f'ahead (the robot moves between decisions, which the lookahead\'s discrete '
                f'steps do not model; realtime_lookahead:=true looks ahead anyway)')
            return
        if self.map_model is None:
            self.get_logger().warning(
                f'lookahead {lookahead} needs the walls (the map topic) or a checkpoint with a '
                f'map model; neither is here: greedy actions are plain greedy')
            return
        from sapientino_sim.dynamics import Dynamics

        dyn = Dynamics(turn_deg=float(self.p['turn_deg']), accel=float(self.p['accel']),
                       v_max=float(self.p['v_max']), dt=float(self.p['dt']))
        attach_lookahead(self.learner, self.map_model, self.task, self.extent, dyn)
        self.get_logger().info(f'greedy actions look {lookahead} steps ahead through {source}')

    def save(self) -> Path | None:
        if self.learner is None or self.run_dir is None or not self.train:
            return None
        return save_checkpoint(self.run_dir / 'checkpoints' / 'last.pt', self.learner,
                               self.description, self.extent, metadata={
                                   'source': 'agent_node', 'crm': bool(self.p['crm']),
                                   'robots': self.robot_names,
                                   'episodes': self.learner.episodes,
                                   'schedule': self.agent.schedule_state() if self.agent
                                   else None},
                               include_buffer=bool(self.p['save_buffer']),
                               map_model=self.map_model)

    def finish(self, interrupted: bool = False) -> dict:
        """Save the checkpoint, write summary.json and the learning curve (no ROS needed)."""
        path = self.save() if self.train else None
        if path is None and self.checkpoint is not None:
            path = self.checkpoint.path
        greedy = self.greedy_rows
        learner = self.learner
        wall = time.monotonic() - self.started_wall
        summary = {
            'mode': self.mode, 'interrupted': interrupted,
            'task': (self.description or {}).get('formula'),
            'crm': bool(self.p['crm']), 'robots': self.robot_names,
            'episodes': self.agent.finished_train if self.agent and self.train else len(greedy),
            'success_rate': float(np.mean(self.train_success)) if self.train_success else (
                float(np.mean([r['success'] for r in greedy])) if greedy and not self.train
                else None),
            'greedy_episodes': len(greedy),
            'greedy_success_rate': float(np.mean([r['success'] for r in greedy]))
            if greedy else None,
            'mean_greedy_steps': float(np.mean([r['length'] for r in greedy]))
            if greedy else None,
            'env_steps': learner.env_steps if learner else 0,
            'updates': learner.updates if learner else 0,
            'replay_buffer': len(learner.buffer) if learner else 0,
            'steps_per_s': round((learner.env_steps - self.start_env_steps) / max(wall, 1e-9), 1)
            if learner else 0.0,
            'misaligned_steps': self.agent.misaligned if self.agent else 0,
            'restarted_episodes': self.aborted + (self.agent.peer_restarts if self.agent else 0),
            'restarted_after_peer_return': self.agent.peer_restarts if self.agent else 0,
            'wall_time_s': round(wall, 2),
            'checkpoint': str(path) if path else None,
        }
        if self._transition_file is not None:
            self._transition_file.close()
            self._transition_file = None
        if self.log is not None:
            self.log.write_summary(summary)
            self.log.close()
            if self.run_dir is not None:
                plot_learning_curve(self.run_dir, title=f'agent_node {self.mode}: '
                                                        f'{summary["task"]}')
        return summary


def _trigger_problem(future) -> str | None:
    """Why a std_srvs/Trigger call failed, or None when it succeeded."""
    try:
        response = future.result()
    except Exception as error:  # a failed call must not kill the node
        return repr(error)
    if response is None:
        return 'no response'
    if not response.success:
        return f'success false: {response.message[:80]!r}'
    return None


def main(args: list[str] | None = None) -> None:
    # Ctrl-C sets a flag that the spin loop checks between callbacks, instead of raising
    # KeyboardInterrupt wherever Python happens to be -- inside rclpy's C++ take it surfaces
    # as a RuntimeError or SystemError (seen in CI), and the checkpoint must still be saved.
    import signal

    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    sigint = []
    previous_handler = signal.signal(signal.SIGINT, lambda signum, frame: sigint.append(signum))
    node = None
    code = 0
    interrupted = False
    try:
        node = AgentNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.done and not sigint:
            executor.spin_once(timeout_sec=0.1)
        interrupted = bool(sigint)
        code = node.exit_code
    except ConfigError as error:
        print(f'agent_node: {error}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    except (RuntimeError, SystemError) as error:
        # On SIGINT rclpy's signal handler shuts the context down; a take already under way
        # then fails with a RuntimeError instead of ExternalShutdownException, or with a
        # SystemError caused by the KeyboardInterrupt when it lands in a message constructor
        # that rclpy's C++ take called.
        if rclpy.ok() and not isinstance(error.__cause__, KeyboardInterrupt):
            raise
        interrupted = True
    finally:
        if node is not None:
            if node.agent is not None:
                try:
                    summary = node.finish(interrupted or not node.done)
                    print(f'agent_node: summary {json.dumps(summary)}', flush=True)
                except Exception as error:  # still exit cleanly
                    print(f'agent_node: could not write the summary: {error!r}',
                          file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGINT, previous_handler)
    if code:
        sys.exit(code)


if __name__ == '__main__':
    main()
