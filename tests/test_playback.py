"""Playback order on the bag reader's real generators (a list's iterator cannot be closed).

The bug this guards against: the latched-state look-ahead abandoned a generator that delegated
to the reader's merged stream (``yield from``), which closed that stream, so a ``./run.sh`` bag
(whose latched topics are first heard after its start) replayed 21 of 93,624 messages.
"""

import gc

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.playback import PlaybackClock, WithoutState, changed_state
from sapientino_bag.qos_profile import QosProfile

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
LATCHED = QosProfile(history='unknown', depth=0, durability='transient_local')
VOLATILE = QosProfile(history='unknown', depth=0)


def late_latched_bag(folder, n=2000):
    """/chatter from the start; the latched /map and /task first heard later (as in run.sh).

    Small chunks so the stream spans many chunks (the reader's generators do real work).
    """
    with BagWriter(folder, chunk_size=2048) as writer:
        writer.add_topic(TopicSpec('/chatter', 'std_msgs/msg/String', [VOLATILE]))
        writer.add_topic(TopicSpec('/map', 'std_msgs/msg/String', [LATCHED]))
        writer.add_topic(TopicSpec('/task', 'std_msgs/msg/String', [LATCHED]))
        for i in range(n):
            writer.write('/chatter', serialize_message(String(data=f'm{i}')), T0 + i * MS)
            if i == 3:
                writer.write('/map', serialize_message(String(data='map v1')), T0 + i * MS + 1)
            if i == 700:
                writer.write('/task', serialize_message(String(data='task')), T0 + i * MS + 1)
            if i == 1500:
                writer.write('/map', serialize_message(String(data='map v2')), T0 + i * MS + 1)
    return BagReader(folder)


def play(bag, start_ns, end_ns=None):
    """What replay publishes: latched state first, then the timed stream without it."""
    state = bag.latched_state(bag.latched_topics, start_ns)
    return state, list(WithoutState(state, bag.messages(None, start_ns, end_ns)))


def test_playback_clock():
    clock = PlaybackClock(bag_start_ns=T0, wall_start=100.0, rate=2.0)
    assert clock.wall_time(T0 + 1_000_000_000) == 100.5
    assert clock.bag_time(101.0) == T0 + 2_000_000_000
    later = clock.at(T0 + 5_000_000_000, 200.0, rate=4.0)
    assert later.wall_time(T0 + 9_000_000_000) == 201.0


def test_latched_topics_heard_after_the_start_come_first_and_nothing_is_lost(tmp_path):
    bag = late_latched_bag(tmp_path / 'bag')
    everything = list(bag.messages())
    assert len(everything) == 2003
    state, timed = play(bag, bag.metadata.starting_time_ns)
    assert [(m.topic, m.data) for m in state] == [
        ('/map', serialize_message(String(data='map v1'))),
        ('/task', serialize_message(String(data='task')))]
    # every message exactly once: the latched state pulled forward, the rest in order
    assert len(state) + len(timed) == len(everything)
    assert [m for m in everything if m not in state] == timed


def test_a_late_start_gets_the_state_at_that_time(tmp_path):
    bag = late_latched_bag(tmp_path / 'bag')
    start = T0 + 1600 * MS
    state, timed = play(bag, start, T0 + 1700 * MS)
    assert [(m.topic, m.log_time) for m in state] == [('/task', T0 + 700 * MS + 1),
                                                       ('/map', T0 + 1500 * MS + 1)]
    assert [m.log_time for m in timed] == [T0 + i * MS for i in range(1600, 1701)]


def test_an_abandoned_timed_stream_does_not_close_the_readers_stream(tmp_path):
    bag = late_latched_bag(tmp_path / 'bag')
    stream = bag.messages()
    timed = WithoutState([], stream)
    first = [next(timed) for _ in range(5)]
    del timed
    gc.collect()
    rest = list(stream)             # a closed generator would yield nothing here
    assert len(first) + len(rest) == 2003


def test_changed_state_sends_only_what_changed_between_windows(tmp_path):
    bag = late_latched_bag(tmp_path / 'bag')
    published = {}
    first = changed_state(bag.latched_state(bag.latched_topics, T0), published)
    assert [m.topic for m in first] == ['/map', '/task']
    assert changed_state(bag.latched_state(bag.latched_topics, T0 + 800 * MS), published) == []
    [new_map] = changed_state(bag.latched_state(bag.latched_topics, T0 + 1800 * MS), published)
    assert new_map.log_time == T0 + 1500 * MS + 1


def test_the_damaged_file_path_reads_ranges_and_latched_state(tmp_path):
    """A file a killed recorder left (no summary): the scan path, also a real generator."""
    writer = BagWriter(tmp_path / 'bag', chunk_size=2048, chunk_interval=0.0)
    writer.add_topic(TopicSpec('/chatter', 'std_msgs/msg/String', [VOLATILE]))
    writer.add_topic(TopicSpec('/map', 'std_msgs/msg/String', [LATCHED]))
    for i in range(300):
        writer.write('/chatter', serialize_message(String(data=f'm{i}')), T0 + i * MS)
        if i == 50:
            writer.write('/map', serialize_message(String(data='map')), T0 + i * MS + 1)
        writer.poll()
    bag = BagReader(tmp_path / 'bag')       # never closed: read by scanning its chunks
    assert not bag.summaries[0].has_summary
    readable = list(bag.messages())
    assert 250 < len(readable) <= 301
    state, timed = play(bag, T0 + 100 * MS, T0 + 120 * MS)
    assert [(m.topic, m.log_time) for m in state] == [('/map', T0 + 50 * MS + 1)]
    assert [m.log_time for m in timed] == [T0 + i * MS for i in range(100, 121)]
    state, timed = play(bag, T0, T0 + 60 * MS)         # the map pulled forward, sent once
    assert [m.topic for m in state] == ['/map'] and len(timed) == 61
    assert list(bag.messages(None, T0 + 5 * MS, T0 + 4 * MS)) == []
