"""Recorder node: subscribe to every topic raw and write a rosbag2-compatible MCAP bag.

Thin adapter: discovery, QoS conversion and subscriptions here; selection in
:mod:`sapientino_bag.topic_selection`, QoS choice in :mod:`sapientino_bag.qos_profile`,
writing in :mod:`sapientino_bag.mcap_writer`.

Parameters: ``output`` (bag folder; default ``bags/rosbag2_<date>-<time>``), ``topics``
(string list, empty = all), ``exclude`` (regex), ``include_hidden`` (bool), ``max_bag_size``
(bytes, 0 = no split), ``max_bag_duration`` (s, 0 = no split), ``repeat_transient_local``
(bool: start every split file with the last message of each latched topic), ``compression``
(zstd|none),
``chunk_interval`` (s; an open chunk is written at least this often, bounding what SIGKILL
loses), ``discovery_period`` (s), ``batch_period`` (s between takes of the pending messages),
``append`` (bool: a bag already in ``output`` is continued with a new split instead of being an
error; the files a killed recorder left are recovered first).
SIGINT/SIGTERM close the bag (summary and metadata.yaml).

The recorder also keeps the ``bag episodes`` table of what it records (``dfa/step`` and
``colour`` messages decoded as they are written) and stores it in every file it closes
(:mod:`sapientino_bag.episode_index`), so replaying one episode is an indexed jump.

Messages are not delivered one callback at a time: the executor never waits on the recorder's
subscriptions (:class:`TakenInBatches`); a timer takes every pending message of every topic each
``batch_period`` and writes them in order of reception. Waking the rclpy executor costs several
times what writing a message costs (it rebuilds its wait set over every entity of the node for
each wake-up), and recording latency does not matter, only that nothing is lost: the middleware
keeps up to ``QUEUE_DEPTH`` messages per topic between two takes.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from pathlib import Path

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, String

from sapientino_bag.bag_reader import mcap_files
from sapientino_bag.episode_index import RECORD_NAME, to_record
from sapientino_bag.episodes import COLOUR_TOPIC, STEP_TOPIC, EpisodeTable
from sapientino_bag.errors import BagError
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.metadata import BagMetadata
from sapientino_bag.qos_profile import QosProfile, adapt_request_to_offers
from sapientino_bag.recover import recover_bag
from sapientino_bag.topic_selection import TopicSelection, absolute
from sapientino_contract.node_main import run_node

#: Messages per topic the middleware keeps between two takes: a recorder starved of CPU for a
#: moment (a loaded 2-core machine) must not lose the oldest ones; 1000 is over 3 s of the
#: fastest lockstep training's steps.
QUEUE_DEPTH = 1000
# What the episode table needs decoded while recording (odometry is left to `bag episodes`).
EPISODE_TYPES = {STEP_TOPIC: ('std_msgs/msg/Float64MultiArray', Float64MultiArray),
                 COLOUR_TOPIC: ('std_msgs/msg/String', String)}


class TakenInBatches(CallbackGroup):
    """Subscriptions the executor leaves alone: the recorder takes their messages itself.

    An executor only waits on, and runs, entities whose callback group can execute them.
    """

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def take_pending(subscription) -> list[tuple[bytes, dict]]:
    """Every message waiting in a raw subscription, oldest first, with its message info.

    The call rclpy's own executors and ``wait_for_message`` make to take one message.
    """
    taken = []
    with subscription.handle:
        while True:
            message = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if message is None:
                return taken
            taken.append(message)


def qos_from_rclpy(profile: QoSProfile) -> QosProfile:
    """An endpoint's rclpy QoS as rosbag2 writes it."""
    return QosProfile(
        history=profile.history.name.lower(), depth=int(profile.depth),
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline_ns=int(profile.deadline.nanoseconds),
        lifespan_ns=int(profile.lifespan.nanoseconds),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration_ns=int(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def qos_to_rclpy(profile: QosProfile) -> QoSProfile:
    """A subscription/publisher QoS (history, depth, reliability, durability) for rclpy."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if profile.history == 'keep_all'
        else HistoryPolicy.KEEP_LAST,
        depth=max(1, profile.depth),
        reliability=ReliabilityPolicy[profile.reliability.upper()],
        durability=DurabilityPolicy[profile.durability.upper()],
        liveliness=LivelinessPolicy.AUTOMATIC)


def message_type(type_name: str):
    package, namespace, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{namespace}'), name)


def default_output() -> str:
    return time.strftime('bags/rosbag2_%Y_%m_%d-%H_%M_%S')


class RecorderNode(Node):
    """Discovers topics periodically and records each one it selects."""

    def __init__(self):
        super().__init__('recorder')
        self.declare_parameter('output', '')
        self.declare_parameter('topics', Parameter.Type.STRING_ARRAY)
        self.declare_parameter('exclude', '')
        self.declare_parameter('include_hidden', False)
        self.declare_parameter('max_bag_size', 0)
        self.declare_parameter('max_bag_duration', 0.0)
        self.declare_parameter('repeat_transient_local', False)
        self.declare_parameter('compression', 'zstd')
        self.declare_parameter('chunk_interval', 1.0)
        self.declare_parameter('discovery_period', 0.1)
        self.declare_parameter('batch_period', 0.05)
        self.declare_parameter('append', False)
        param = self.get_parameter
        try:
            topics = list(param('topics').value or [])
        except ParameterUninitializedException:
            topics = []     # a string array cannot have an empty default in rclpy
        self.selection = TopicSelection(
            [absolute(t, self.get_namespace()) for t in topics if t],
            param('exclude').value, param('include_hidden').value)
        output = param('output').value or default_output()
        self.episodes = EpisodeTable()
        self.episode_types: dict[str, type] = {}    # recorded topic -> class to decode
        self.writer = BagWriter(output, compression=param('compression').value,
                                max_bag_size=int(param('max_bag_size').value),
                                max_bag_duration=float(param('max_bag_duration').value),
                                repeat_transient_local=bool(
                                    param('repeat_transient_local').value),
                                chunk_interval=float(param('chunk_interval').value),
                                file_metadata=self.episode_record,
                                continue_from=self.continued_bag(Path(output))
                                if param('append').value else None)
        self.subscriptions_by_topic: dict[str, object] = {}
        self.skipped: set[str] = set()
        self.matched: dict[str, int] = {}
        self._last_write_error = 0.0
        #: Called with every batch written, ``[(log_time, topic, data, info), ...]`` in order of
        #: reception: a viewer in the same process forwards these bytes instead of taking them
        #: a second time (:mod:`sapientino_viewer.recorder_viewer_node`).
        self.batch_listeners: list[Callable[[list], None]] = []
        self.batch_group = TakenInBatches()
        batch_period = float(param('batch_period').value)
        if not 0.0 < batch_period <= 1.0:
            raise ValueError(f"parameter 'batch_period' must be in (0, 1] s, got {batch_period}")
        self.timer = self.create_timer(float(param('discovery_period').value), self.discover)
        self.batch_timer = self.create_timer(batch_period, self.take_and_write)
        self.get_logger().info(f'recording to {self.writer.folder}')
        self.discover()

    def episode_record(self) -> dict[str, dict[str, str]]:
        """MCAP metadata for the file being closed: the episode table so far."""
        return {RECORD_NAME: to_record(self.episodes.episodes())}

    def continued_bag(self, folder: Path) -> BagMetadata | None:
        """``append``: the files a previous recorder left in ``folder`` (one killed mid-run
        lacks its summary: recovered first, as ``bag recover`` does), or None if none."""
        if not folder.is_dir() or not mcap_files(folder):
            return None
        metadata, recovered = recover_bag(folder)
        for item in recovered:
            self.get_logger().warn(f'{item.path}: recovered {item.messages} messages '
                                   f'({item.problem}) left by the previous recorder')
        self.get_logger().info(f'continuing {folder}: {len(metadata.files)} file(s), '
                               f'{metadata.message_count} messages so far; new split follows')
        return metadata

    def discover(self) -> None:
        """Subscribe to selected topics that have publishers; flush an old open chunk."""
        self.writer.poll()
        self.report_matches()
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscriptions_by_topic or topic in self.skipped:
                continue
            if not self.selection.wants(topic):
                continue
            if len(types) != 1:
                self.get_logger().warn(f'not recording {topic}: several types {types}')
                self.skipped.add(topic)
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue    # like rosbag2: wait until someone publishes
            self.subscribe(topic, types[0], publishers)

    def subscribe(self, topic: str, type_name: str, publishers) -> None:
        try:
            msg_type = message_type(type_name)
        except (ImportError, AttributeError, ValueError):
            self.get_logger().warn(f'not recording {topic}: unknown message type {type_name}')
            self.skipped.add(topic)
            return
        for suffix, (episode_type, cls) in EPISODE_TYPES.items():
            if type_name == episode_type and (topic == '/' + suffix
                                              or topic.endswith('/' + suffix)):
                self.episode_types[topic] = cls
        offers = [qos_from_rclpy(p.qos_profile) for p in publishers]
        type_hash = str(publishers[0].topic_type_hash)
        self.writer.add_topic(TopicSpec(topic, type_name, offers,
                                        type_hash if type_hash.startswith('RIHS') else ''))
        request = adapt_request_to_offers(offers, QUEUE_DEPTH)

        def never_called(data: bytes) -> None:
            raise AssertionError('the recorder takes its messages in batches')

        self.subscriptions_by_topic[topic] = self.create_subscription(
            msg_type, topic, never_called, qos_to_rclpy(request), raw=True,
            callback_group=self.batch_group)
        self.get_logger().info(f'recording {topic} [{type_name}] '
                               f'({request.reliability}, {request.durability})')

    def report_matches(self) -> None:
        """Log when a recorded topic's matched publishers change (this side's own count).

        A publisher that sees the recorder may start before the recorder has matched it (DDS
        discovery is not symmetric); this line says when the recorder has.
        """
        for topic, subscription in self.subscriptions_by_topic.items():
            count = subscription.get_publisher_count()
            if count != self.matched.get(topic, 0):
                self.get_logger().info(f'{topic}: {count} publisher(s) matched')
                self.matched[topic] = count

    def take_and_write(self) -> None:
        """Write every pending message of every topic, in order of reception."""
        batch = []
        for topic, subscription in self.subscriptions_by_topic.items():
            for data, info in take_pending(subscription):
                # The middleware's reception time, not the time of the take: a batch holds
                # messages of several topics received over ``batch_period``.
                log_time = info.get('received_timestamp') or time.time_ns()
                batch.append((log_time, topic, data, info))
        batch.sort(key=lambda item: item[0])
        for log_time, topic, data, info in batch:
            self.record(topic, data, log_time, info)
        self.writer.poll()
        if batch:
            for listener in self.batch_listeners:
                try:
                    listener(batch)
                except Exception as exc:  # noqa: BLE001 - a viewer's fault must not stop recording
                    self.get_logger().error(f'batch listener {listener!r}: {exc!r}; the '
                                            f'recording goes on', throttle_duration_sec=30.0)

    def record(self, topic: str, data: bytes, log_time: int, info: dict) -> None:
        cls = self.episode_types.get(topic)
        if cls is not None:
            try:
                self.episodes.add(topic, log_time, deserialize_message(data, cls),
                                  info.get('source_timestamp') or log_time)
            except Exception as exc:  # noqa: BLE001 - a bad message must not stop recording
                self.get_logger().warn(f'{topic}: not in the episode index ({exc})')
        try:
            self.writer.write(topic, data, log_time, info.get('source_timestamp') or log_time,
                              info.get('publication_sequence_number') or 0)
        except (OSError, BagError) as exc:
            # A full disk must not kill the node (nor the training): say what happened once,
            # then how much is not recorded, at most every 30 s.
            now = time.monotonic()
            if not self._last_write_error:
                self.get_logger().error(f'{exc} (while writing {topic}); the other nodes go on')
                self._last_write_error = now
            elif now - self._last_write_error > 30.0:
                self._last_write_error = now
                self.get_logger().error(f'{self.writer.folder}: recording stopped, '
                                        f'{self.writer.dropped} messages not recorded')

    def close(self) -> None:
        try:
            self.take_and_write()   # what arrived since the last batch
        except Exception as exc:    # after shutdown the middleware may refuse; keep the rest
            print(f'[recorder] last messages not taken: {exc!r}', flush=True)
        # print, not the ROS logger: after SIGINT the context (and /rosout) is already gone
        try:
            metadata = self.writer.close()
        except BagError as exc:
            print(f'[recorder] bag left incomplete: {exc} ({self.writer.dropped} messages not '
                  f'recorded)', flush=True)
            return
        print(f'[recorder] bag closed: {self.writer.folder} ({metadata.message_count} '
              f'messages, {len(metadata.files)} file(s))', flush=True)


def main(args=None) -> None:
    run_node('recorder_node: error', RecorderNode, args, config_errors=(BagError, ValueError),
             config_status=1, close=lambda node, interrupted: node.close())
