"""Viewer node: a Foxglove WebSocket server showing the ROS graph live (what foxglove_bridge does).

Every topic of the graph (topics that appear later too) is advertised as a Foxglove channel with
its full ``ros2msg`` definition (:func:`sapientino_bag.message_definition.full_definition`, the
text the recorder writes into bags) and message encoding ``cdr``; the raw CDR bytes are forwarded
as received. A ROS subscription exists only while a client is subscribed to the channel (or to a
derived channel that needs it), so with no client connected the viewer only looks at the graph
every ``discovery_period``. Messages are taken in batches every ``batch_period`` as the recorder
takes them (:class:`sapientino_bag.recorder_node.TakenInBatches`).

Derived channels per robot namespace ``NS`` (one with a ``NS/dfa/step`` topic), from
:mod:`sapientino_viewer.robot_view`: ``NS/viewer/trail`` and ``NS/viewer/dfa_graph``
(foxglove.SceneUpdate, 3D panel), ``NS/viewer/dfa``, ``NS/viewer/action``,
``NS/viewer/q_values`` (from the agent's ``NS/agent/q_values``) and ``NS/viewer/success_rate``
(JSON). A derived channel subscribes to the ROS topics it is made of only
(:data:`DERIVED_INPUTS`) while a client watches it.

Parameters: ``host`` (default 127.0.0.1: an open port on a robot's network is a door),
``port`` (8765; 0 picks a free one), ``allow_client_publish`` (false: clients cannot publish to
ROS), ``exclude`` (regex of topics not to advertise), ``discovery_period`` (s),
``batch_period`` (s), ``derived_period`` (s between two updates of the derived channels),
``trail_length`` (points), ``best_effort`` (true: volatile topics are subscribed best-effort,
so that their publishers track no acknowledgements from the viewer; false: reliable when every
publisher is, the rosbag2 rule). No services are offered to clients.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import foxglove
from foxglove import Schema
from foxglove.channels import SceneUpdateChannel
from foxglove.websocket import Capability
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy

from sapientino_bag.message_definition import full_definition
from sapientino_bag.qos_profile import adapt_request_to_offers
from sapientino_bag.recorder_node import (TakenInBatches, message_type, qos_from_rclpy,
                                          qos_to_rclpy, take_pending)
from sapientino_bag.topic_selection import TopicSelection
from sapientino_contract.node_main import run_node
from sapientino_contract.q_values import ACTION_NAMES
from sapientino_viewer.client_events import (ClientAdvertise, ClientData, ClientEvents,
                                             ClientUnadvertise)
from sapientino_viewer.robot_inputs import INPUT_ERRORS, ROBOT_INPUTS, feed
from sapientino_viewer.robot_view import RobotView
from sapientino_viewer.scene import dfa_scene, trail_scene

QUEUE_DEPTH = 100
#: Discovery rounds a topic must be missing from the graph before its channel is closed.
REMOVE_AFTER = 3
#: The inputs each derived channel is made of.
DERIVED_INPUTS = {'trail': ('odom', 'dfa/step'),
                  'dfa_graph': ('dfa/description', 'dfa/state', 'dfa/step'),
                  'dfa': ('dfa/description', 'dfa/state', 'dfa/step'),
                  'action': ('cmd_vel', 'odom'),
                  'q_values': ('agent/q_values',),
                  'success_rate': ('dfa/step',)}
#: Inputs of which only the latest message of a batch counts (decoded once per batch).
LATEST_ONLY = ('cmd_vel', 'agent/q_values')
JSON_SCHEMAS = {
    'dfa': {'type': 'object', 'properties': {
        'state': {'type': 'integer'}, 'step': {'type': 'integer'}, 'kind': {'type': 'string'},
        'distance_to_goal': {'type': 'integer'}, 'formula': {'type': 'string'},
        'n_states': {'type': 'integer'}}},
    'action': {'type': 'object', 'properties': {
        'action': {'type': 'string'}, 'linear_x': {'type': 'number'},
        'angular_z': {'type': 'number'}, 'v_last': {'type': 'number'},
        'q_values_available': {'type': 'boolean'}}},
    'q_values': {'type': 'object', 'properties': {
        **{name: {'type': 'number'} for name in ACTION_NAMES},
        'action': {'type': 'string'}, 'best': {'type': 'string'},
        'explored': {'type': 'boolean'}, 'greedy': {'type': 'boolean'},
        'dfa_state': {'type': 'integer'}, 'action_index': {'type': 'integer'}}},
    'success_rate': {'type': 'object', 'properties': {
        'episode': {'type': 'integer'}, 'episodes_ended': {'type': 'integer'},
        'successes': {'type': 'integer'}, 'failures': {'type': 'integer'},
        'time_limits': {'type': 'integer'}, 'success_rate': {'type': 'number'},
        'recent_success_rate': {'type': 'number'}, 'recent_window': {'type': 'integer'}}},
}


@dataclass
class ForwardedTopic:
    """A ROS topic and its Foxglove channel; ``subscription`` only while someone needs it."""

    name: str
    type_name: str
    channel: foxglove.Channel
    subscription: object = None
    #: Its messages come from the recorder of this process (no subscription of the viewer's).
    fed: bool = False


@dataclass
class RobotChannels:
    """The derived channels of one robot namespace."""

    view: RobotView
    scenes: dict[str, SceneUpdateChannel]
    json: dict[str, foxglove.Channel]
    inputs: dict[str, str] = field(default_factory=dict)     # absolute topic -> relative name

    def watched_inputs(self) -> set[str]:
        """The absolute topics the channels a client watches are made of."""
        names = {name for channels in (self.scenes, self.json)
                 for channel_name, channel in channels.items() if channel.has_sinks()
                 for name in DERIVED_INPUTS[channel_name]}
        return {topic for topic, name in self.inputs.items() if name in names}


def robot_namespace(topic: str) -> str | None:
    """``'/robot1/dfa/step'`` -> ``'/robot1'``, ``'/dfa/step'`` -> ``''``; None otherwise."""
    if topic.endswith('/dfa/step'):
        return topic[:-len('/dfa/step')]
    return None


class ViewerNode(Node):
    """Discovers topics, advertises them, forwards what clients subscribe to."""

    def __init__(self, recorder=None) -> None:
        """``recorder``: a :class:`sapientino_bag.recorder_node.RecorderNode` of this process
        whose batches carry the volatile topics it records (see :meth:`forward_batch`)."""
        super().__init__('viewer')
        self.recorder = recorder
        self.declare_parameter('host', '127.0.0.1')
        self.declare_parameter('port', 8765)
        self.declare_parameter('allow_client_publish', False)
        self.declare_parameter('exclude', '')
        self.declare_parameter('discovery_period', 0.5)
        self.declare_parameter('batch_period', 0.1)
        self.declare_parameter('trail_length', 2000)
        self.declare_parameter('best_effort', True)
        param = self.get_parameter
        self.selection = TopicSelection([], param('exclude').value, False)
        self.trail_length = int(param('trail_length').value)
        self.best_effort = bool(param('best_effort').value)
        self.declare_parameter('derived_period', 0.2)
        self.derived_period_ns = int(float(param('derived_period').value) * 1e9)
        self.last_derived_ns = 0
        allow_publish = bool(param('allow_client_publish').value)
        # Wakes the executor from the server's threads when a client subscribes or publishes.
        self.wake = self.create_guard_condition(self.on_client_request)
        self.events = ClientEvents(allow_publish, self.wake.trigger)
        self.fg = foxglove.Context()
        host, port = str(param('host').value), int(param('port').value)
        try:
            self.server = foxglove.start_server(
                name='sapientino', host=host, port=port, context=self.fg,
                capabilities=[Capability.ClientPublish] if allow_publish else [],
                supported_encodings=['cdr'] if allow_publish else None,
                server_listener=self.events)
        except RuntimeError as error:   # foxglove's: a port in use, an address not here
            raise OSError(f'{host}:{port}: {error}') from None
        self.address = f'ws://{host}:{self.server.port}'
        self.topics: dict[str, ForwardedTopic] = {}
        self.robots: dict[str, RobotChannels] = {}
        self.skipped: set[str] = set()
        self.absent: dict[str, int] = {}
        self.client_publishers: dict[tuple[int, int], object] = {}
        self.batch_group = TakenInBatches()
        self.create_timer(float(param('discovery_period').value), self.discover)
        # Runs only while something is subscribed: with no client the viewer only discovers.
        self.batch_timer = self.create_timer(float(param('batch_period').value),
                                             self.take_and_forward)
        self.batch_timer.cancel()
        if recorder is not None:
            recorder.batch_listeners.append(self.forward_batch)
        # print, not only the log: the launcher and users read this line
        print(f'[viewer] Foxglove WebSocket server on {self.address} (client publish '
              f'{"ON" if allow_publish else "off"}); in Foxglove: Open connection > '
              f'Foxglove WebSocket > {self.address}', flush=True)
        self.discover()

    # --- the graph -------------------------------------------------------------------------
    def discover(self) -> None:
        present = {}
        for topic, types in self.get_topic_names_and_types():
            if topic in self.skipped or not self.selection.wants(topic):
                continue
            if len(types) != 1:
                self.get_logger().warn(f'not forwarding {topic}: several types {types}')
                self.skipped.add(topic)
                continue
            if self.count_publishers(topic) == 0:
                continue
            present[topic] = types[0]
        for topic in [t for t in self.topics if t not in present]:
            # The graph seen through DDS discovery flickers: drop a topic only once it stayed
            # away for REMOVE_AFTER rounds.
            self.absent[topic] = self.absent.get(topic, 0) + 1
            if self.absent[topic] >= REMOVE_AFTER:
                self.remove_topic(topic)
        for topic in present:
            self.absent.pop(topic, None)
        for topic, type_name in present.items():
            if topic not in self.topics:
                self.add_topic(topic, type_name)
            namespace = robot_namespace(topic)
            if namespace is not None and namespace not in self.robots:
                self.add_robot(namespace)
        self.update_subscriptions()

    def add_topic(self, topic: str, type_name: str) -> None:
        definition = full_definition(type_name)
        if not definition.encoding:
            self.get_logger().warn(f'not forwarding {topic}: no definition of {type_name}')
            self.skipped.add(topic)
            return
        schema = Schema(name=type_name, encoding=definition.encoding,
                        data=definition.text.encode())
        channel = foxglove.Channel(topic, schema=schema, message_encoding='cdr', context=self.fg)
        self.topics[topic] = ForwardedTopic(topic, type_name, channel)

    def remove_topic(self, topic: str) -> None:
        forwarded = self.topics[topic]
        if forwarded.subscription is not None:
            # what arrived before the publisher left (the end of a replayed bag)
            self.take_and_forward()
        del self.topics[topic]
        self.absent.pop(topic, None)
        self.get_logger().info(f'{topic} is gone from the graph: channel closed')
        if forwarded.subscription is not None:
            self.destroy_subscription(forwarded.subscription)
        forwarded.channel.close()

    def add_robot(self, namespace: str) -> None:
        scenes = {name: SceneUpdateChannel(f'{namespace}/viewer/{name}', context=self.fg)
                  for name in ('trail', 'dfa_graph')}
        channels = {name: foxglove.Channel(f'{namespace}/viewer/{name}', schema=schema,
                                           context=self.fg)
                    for name, schema in JSON_SCHEMAS.items()}
        inputs = {f'{namespace}/{name}': name for name in ROBOT_INPUTS}
        self.robots[namespace] = RobotChannels(RobotView(namespace, self.trail_length), scenes,
                                               channels, inputs)
        self.get_logger().info(f'robot {namespace or "/"}: derived channels '
                               f'{namespace}/viewer/{{{",".join(DERIVED_INPUTS)}}}')

    def on_client_request(self) -> None:
        if self.events.subscriptions_changed.is_set():
            self.update_subscriptions()
        self.serve_client_publishing()

    def update_subscriptions(self) -> None:
        """Subscribe to what a client (directly or through a derived channel) watches only."""
        self.events.subscriptions_changed.clear()
        needed = {t for robot in self.robots.values() for t in robot.watched_inputs()}
        for topic, forwarded in self.topics.items():
            wanted = forwarded.channel.has_sinks() or topic in needed
            fed = wanted and self.recorded_volatile(topic)
            if fed and not forwarded.fed:
                self.get_logger().info(f'forwarding {topic} (from the recorder)')
            forwarded.fed = fed
            if wanted and not fed and forwarded.subscription is None:
                self.subscribe(forwarded)
                self.get_logger().info(f'forwarding {topic}')
            elif (not wanted or fed) and forwarded.subscription is not None:
                if fed:     # what it took itself until the recorder had the topic
                    self.take_and_forward()
                self.destroy_subscription(forwarded.subscription)
                forwarded.subscription = None
        if any(f.subscription is not None for f in self.topics.values()):
            if self.batch_timer.is_canceled():
                self.batch_timer.reset()
        elif not self.batch_timer.is_canceled():
            self.batch_timer.cancel()

    def recorded_volatile(self, topic: str) -> bool:
        """The recorder of this process records ``topic`` and it is not latched.

        Latched topics (the DFA description, the map) keep a subscription of the viewer's:
        the middleware hands their last message to it when a client starts watching."""
        if self.recorder is None:
            return False
        subscription = self.recorder.subscriptions_by_topic.get(topic)
        return (subscription is not None
                and subscription.qos_profile.durability == DurabilityPolicy.VOLATILE)

    def subscribe(self, forwarded: ForwardedTopic) -> None:
        publishers = self.get_publishers_info_by_topic(forwarded.name)
        offers = [qos_from_rclpy(p.qos_profile) for p in publishers]
        request = adapt_request_to_offers(offers, QUEUE_DEPTH)
        if self.best_effort and request.durability == 'volatile':
            # no acknowledgements for the publishers to track (latched topics stay reliable)
            request = replace(request, reliability='best_effort')

        def never_called(data: bytes) -> None:
            raise AssertionError('the viewer takes its messages in batches')

        forwarded.subscription = self.create_subscription(
            message_type(forwarded.type_name), forwarded.name, never_called,
            qos_to_rclpy(request), raw=True, callback_group=self.batch_group)

    # --- messages ----------------------------------------------------------------------------
    def take_and_forward(self) -> None:
        """Forward what arrived on the viewer's own subscriptions since the last take."""
        taken = []
        for forwarded in self.topics.values():
            if forwarded.subscription is None:
                continue
            for data, info in take_pending(forwarded.subscription):
                taken.append((info.get('received_timestamp') or time.time_ns(), forwarded,
                              data))
        self.forward(taken)

    def forward_batch(self, batch: list) -> None:
        """The recorder's batch (``(log_time, topic, data, info)`` in order of reception):
        forward the messages of the topics fed from it, which the viewer does not take."""
        topics = self.topics
        fed = [(log_time, topics[topic], data) for log_time, topic, data, _ in batch
               if topic in topics and topics[topic].fed]
        self.forward(fed)

    def forward(self, messages: list) -> None:
        """Forward ``[(log_time, ForwardedTopic, data), ...]`` to the clients; feed the derived
        channels of the robots someone watches. Raw forwarding keeps each topic's order (with
        its receive time); derived inputs are fed in order of reception across topics."""
        watched = {topic: robot for robot in self.robots.values()
                   for topic in robot.watched_inputs()}
        inputs = []
        sinks: dict[str, bool] = {}
        for log_time, forwarded, data in messages:
            watching = sinks.get(forwarded.name)
            if watching is None:
                watching = sinks[forwarded.name] = forwarded.channel.has_sinks()
            if watching:
                forwarded.channel.log(data, log_time=log_time)
            robot = watched.get(forwarded.name)
            if robot is not None:
                inputs.append((log_time, robot, robot.inputs[forwarded.name], data))
        inputs.sort(key=lambda item: item[0])
        latest = {}
        for _, robot, name, data in inputs:
            if name in LATEST_ONLY:   # only the latest is shown: decode that one only
                latest[robot.view.namespace, name] = (robot.view, data, robot.view.v_last)
            else:
                self.derive(robot.view, name, data)
        for (_, name), (view, data, v_last) in latest.items():
            self.derive(view, name, data, v_last)
        now = time.time_ns()
        if now - self.last_derived_ns >= self.derived_period_ns:
            self.last_derived_ns = now
            for robot in self.robots.values():
                self.publish_derived(robot, now)

    def derive(self, view: RobotView, name: str, data: bytes, v_last: float | None = None
               ) -> None:
        try:
            feed(view, name, data, v_last)
        except INPUT_ERRORS as exc:
            self.get_logger().warn(f'{view.namespace}/{name}: cannot derive from it: {exc}',
                                   throttle_duration_sec=5.0)

    def publish_derived(self, robot: RobotChannels, now: int) -> None:
        view = robot.view
        changed = view.take_changes()
        if 'trail' in changed:
            robot.scenes['trail'].log(trail_scene(view.trail, now), log_time=now)
        if 'dfa' in changed and view.graph is not None:
            robot.scenes['dfa_graph'].log(dfa_scene(view.graph, view.dfa_state, now),
                                          log_time=now)
        if 'dfa' in changed:
            robot.json['dfa'].log(view.dfa_summary(), log_time=now)
        if 'action' in changed and view.action is not None:
            robot.json['action'].log(view.action, log_time=now)
        if 'q_values' in changed and view.q_values is not None:
            robot.json['q_values'].log(view.q_values, log_time=now)
        if 'success_rate' in changed:
            robot.json['success_rate'].log(view.outcomes.summary(), log_time=now)

    def serve_client_publishing(self) -> None:
        """Only reached with ``allow_client_publish``: the listener queues nothing otherwise."""
        for event in self.events.pending():
            key = (event.client, event.channel)
            if isinstance(event, ClientAdvertise):
                if event.encoding != 'cdr':
                    self.get_logger().warn(f'client channel {event.topic}: encoding '
                                           f'{event.encoding!r} not supported (only cdr)')
                    continue
                try:
                    msg_type = message_type(event.schema_name)
                except (ImportError, AttributeError, ValueError):
                    self.get_logger().warn(f'client channel {event.topic}: unknown type '
                                           f'{event.schema_name!r}')
                    continue
                self.client_publishers[key] = self.create_publisher(msg_type, event.topic,
                                                                    QUEUE_DEPTH)
            elif isinstance(event, ClientUnadvertise):
                publisher = self.client_publishers.pop(key, None)
                if publisher is not None:
                    self.destroy_publisher(publisher)
            elif isinstance(event, ClientData) and key in self.client_publishers:
                self.client_publishers[key].publish(event.data)

    def close(self) -> None:
        self.server.stop()


def main(args=None) -> None:
    # A port in use or a bad parameter: one line 'viewer_node: error: ...' and exit status 1.
    run_node('viewer_node: error', ViewerNode, args, config_errors=(OSError, ValueError),
             config_status=1, close=lambda node, interrupted: node.close())
