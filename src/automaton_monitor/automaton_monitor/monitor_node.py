"""ROS 2 node of the automaton monitor: ``colour`` in; DFA state, reward and step records out.

Thin adapter: the task (:mod:`automaton_monitor.task`) and the episode bookkeeping
(:mod:`automaton_monitor.monitor`) decide everything; this module reads parameters, converts
messages and wires callbacks. Topics, QoS and the ``dfa/step`` layout are in docs/interfaces.md;
parameters and behaviour in docs/automaton_monitor.md.
"""

from __future__ import annotations

import json
import time

from automaton_monitor.description import to_json
from automaton_monitor.formula import FormulaError
from automaton_monitor.monitor import MONITOR_MODES, EpisodeMonitor, StepRecord
from automaton_monitor.shaping import SHAPING_KINDS, RewardSettings
from automaton_monitor.task import Task
from sapientino_contract.node_main import run_node
from sapientino_contract.dfa_step import HEADER_LENGTH, ROW_LABEL, ROW_WIDTH

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray, Int32, MultiArrayDimension, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

STEP_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
WARN_PERIOD_S = 5.0


class ConfigError(ValueError):
    """A parameter that stops start-up; the message names it."""


def step_message(record: StepRecord) -> Float64MultiArray:
    """The ``dfa/step`` message of one record (layout in docs/interfaces.md)."""
    n = len(record.counterfactual)
    msg = Float64MultiArray()
    msg.layout.data_offset = HEADER_LENGTH
    msg.layout.dim = [
        MultiArrayDimension(label='dfa_state', size=n, stride=ROW_WIDTH * n),
        MultiArrayDimension(label=ROW_LABEL, size=ROW_WIDTH, stride=ROW_WIDTH),
    ]
    msg.data = record.to_array()
    return msg


class MonitorNode(Node):
    """Parameters: ``task``, ``mode``, ``map_colours`` and the fields of RewardSettings."""

    def __init__(self) -> None:
        super().__init__('monitor_node')
        defaults = RewardSettings()
        task_string = self._declare('task', '', 'LDLf/LTLf formula or colour list (blue,green)')
        mode = self._declare('mode', 'lockstep', f'one of {", ".join(MONITOR_MODES)}')
        debounce = self._declare('debounce', 0.0, 'realtime mode: the same colour again within '
                                 'this many seconds is one entry reported twice (0: off)')
        reward = {
            'step_cost': self._declare('step_cost', defaults.step_cost, 'reward of every step'),
            'goal_reward': self._declare('goal_reward', defaults.goal_reward,
                                         'added on the accepting step'),
            'failure_reward': self._declare('failure_reward', defaults.failure_reward,
                                            'added on the step into a failure state'),
            'shaping': self._declare('shaping', defaults.shaping,
                                     f'one of {", ".join(SHAPING_KINDS)}'),
            'gamma': self._declare('gamma', defaults.gamma, 'discount of the potential shaping'),
            'shaping_scale': self._declare('shaping_scale', defaults.shaping_scale,
                                           'scale of the potential (>= 0)'),
            'advance_reward': self._declare('advance_reward', defaults.advance_reward,
                                            'seed_advance only: reward per automaton advance'),
        }
        # Declared by type: an empty-list default would make it a byte array.
        map_colours = self.declare_parameter(
            'map_colours', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
                type=ParameterType.PARAMETER_STRING_ARRAY,
                description='colours of the map (warns about other propositions); empty: '
                            'read them from the latched map_markers topic')).value or []
        task_string, mode = str(task_string), str(mode)
        if not task_string.strip():
            raise ConfigError("parameter 'task' is required: an LDLf/LTLf formula or a colour "
                              "list such as 'blue,green'")
        for name, value in reward.items():
            if name != 'shaping':
                try:
                    reward[name] = float(value)
                except (TypeError, ValueError):
                    raise ConfigError(f'parameter {name!r} must be a number, got {value!r}')
        try:
            settings = RewardSettings(**{**reward, 'shaping': str(reward['shaping'])})
        except ValueError as error:
            raise ConfigError(f'reward parameters: {error}') from error
        try:
            self.task = Task.from_task_string(task_string, settings)
        except FormulaError as error:
            raise ConfigError(f"parameter 'task': {error}") from error
        if mode not in MONITOR_MODES:
            raise ConfigError(f"parameter 'mode' must be one of {', '.join(MONITOR_MODES)}, "
                              f'got {mode!r}')
        try:
            self.monitor = EpisodeMonitor(self.task, mode, debounce_s=float(debounce))
        except (TypeError, ValueError) as error:
            raise ConfigError(f"parameter 'debounce': {error}") from error

        self.description_pub = self.create_publisher(String, 'dfa/description', LATCHED_QOS)
        self.state_pub = self.create_publisher(Int32, 'dfa/state', LATCHED_QOS)
        self.reward_pub = self.create_publisher(Float64, 'dfa/reward', STEP_QOS)
        self.step_pub = self.create_publisher(Float64MultiArray, 'dfa/step', STEP_QOS)
        self.colour_sub = self.create_subscription(
            String, 'colour', self.on_colour, STEP_QOS,
            event_callbacks=SubscriptionEventCallbacks(matched=self.on_colour_matched))
        self.reset_srv = self.create_service(Trigger, 'dfa/reset', self.on_reset)
        self.markers_sub = None
        if map_colours:
            self._use_map_colours(list(map_colours), 'parameter map_colours')
        else:
            self.markers_sub = self.create_subscription(
                MarkerArray, 'map_markers', self.on_map_markers, LATCHED_QOS)

        self.description_pub.publish(String(data=to_json(self.task.to_description())))
        self._publish_state()
        self.get_logger().info(
            f'task {task_string!r} ({self.task.formula_kind}): {self.task.n_states} DFA states, '
            f'propositions {list(self.task.propositions)}, mode {mode}, shaping '
            f'{settings.shaping}')

    def on_colour_matched(self, status) -> None:
        """Say when a colour source connects or goes: the first thing to check on a robot.

        A publisher that sees this subscription may start before this side has matched it
        (DDS discovery is not symmetric); this line is the monitor's own word that it has.
        """
        change = 'matched' if status.current_count_change > 0 else 'gone'
        self.get_logger().info(f'colour: publisher {change} ({status.current_count} now)')

    def _declare(self, name: str, default, description: str):
        # Dynamic typing: `-p step_cost:=-1` (an integer) must not abort start-up with a type
        # error; values are converted and checked by RewardSettings below.
        return self.declare_parameter(name, default, ParameterDescriptor(
            description=description, dynamic_typing=True)).value

    def _use_map_colours(self, colours: list[str], source: str) -> None:
        missing = self.monitor.set_map_colours(colours)
        if missing:
            self.get_logger().warning(
                f'task propositions {missing} are not colours of the map ({source}: '
                f'{sorted(colours)}): those steps can never happen')

    def _publish_state(self) -> None:
        """``dfa/state`` is published at start-up, at every reset and when a step changes the
        state (not at every step: it is latched, the last value is what a late joiner gets)."""
        self._published_state = self.monitor.dfa_state
        self.state_pub.publish(Int32(data=self._published_state))

    def on_map_markers(self, msg: MarkerArray) -> None:
        colours = {m.ns for m in msg.markers if m.action == Marker.ADD and m.ns}
        if colours:
            self._use_map_colours(sorted(colours), 'topic map_markers')
            # The map is latched and fixed: one message is all we need.
            self.destroy_subscription(self.markers_sub)
            self.markers_sub = None

    def on_colour(self, msg: String) -> None:
        try:
            colour_event = msg.data
            if self.monitor.is_unknown(colour_event):
                self.get_logger().warning(
                    f'unknown colour {colour_event[:40]!r} in a colour event (not a proposition '
                    'of the task nor a colour of the map): treated as no event',
                    throttle_duration_sec=WARN_PERIOD_S)
            was_done = self.monitor.done
            record = self.monitor.on_colour(colour_event, time.monotonic())
            if record is None:
                if was_done and colour_event:
                    self.get_logger().info('episode over: event ignored until dfa/reset',
                                           throttle_duration_sec=WARN_PERIOD_S)
                return
            self.step_pub.publish(step_message(record))
            self.reward_pub.publish(Float64(data=record.result.reward))
            if self.monitor.dfa_state != self._published_state:
                self._publish_state()   # latched: a step that stays in its state adds nothing
        except Exception as error:  # never die of a message
            self.get_logger().error(f'colour message {msg.data[:40]!r} dropped: {error!r}',
                                    throttle_duration_sec=WARN_PERIOD_S)

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        episode = self.monitor.reset()
        self._publish_state()
        response.success = True
        response.message = json.dumps({'episode': episode})
        return response


def main(args: list[str] | None = None) -> None:
    run_node('monitor_node', MonitorNode, args, config_errors=(ConfigError, ParameterException))


if __name__ == '__main__':
    main()
