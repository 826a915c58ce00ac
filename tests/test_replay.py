"""Replay as a real process: record -> replay -> record gives the same bytes in the same order."""

import signal
import subprocess
import sys

from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.playback import PlaybackClock, playback_order
from sapientino_bag.qos_profile import QosProfile
from test_recorder_node import wait_recorded

T0 = 1_700_000_000_000_000_000
LATCHED = QosProfile(history='unknown', depth=0, durability='transient_local')
VOLATILE = QosProfile(history='unknown', depth=0)


def sample_bag(folder, n=25, spacing_ns=20_000_000):
    """A latched task first, then Strings and Float64MultiArrays alternating."""
    with BagWriter(folder) as writer:
        writer.add_topic(TopicSpec('/task', 'std_msgs/msg/String', [LATCHED]))
        writer.add_topic(TopicSpec('/chatter', 'std_msgs/msg/String', [VOLATILE]))
        writer.add_topic(TopicSpec('/dfa/step', 'std_msgs/msg/Float64MultiArray', [VOLATILE]))
        writer.write('/task', serialize_message(String(data='visit red')), T0)
        for i in range(n):
            t = T0 + (2 * i + 1) * spacing_ns
            writer.write('/chatter', serialize_message(String(data=f'm{i}')), t)
            writer.write('/dfa/step', serialize_message(Float64MultiArray(data=[0.0, i])),
                         t + spacing_ns)
    return [(m.topic, m.data) for m in BagReader(folder).messages()]


def test_playback_clock_and_latched_state_first():
    clock = PlaybackClock(bag_start_ns=T0, wall_start=100.0, rate=2.0)
    assert clock.wall_time(T0 + 1_000_000_000) == 100.5
    assert clock.bag_time(101.0) == T0 + 2_000_000_000

    class M:
        def __init__(self, topic, log_time):
            self.topic, self.log_time = topic, log_time

    msgs = [M('/map', 0), M('/a', 1), M('/map', 2), M('/a', 3), M('/desc', 5), M('/a', 6)]
    state, timed = playback_order(msgs, {'/map', '/desc'}, start_ns=3)
    assert [(m.topic, m.log_time) for m in state] == [('/map', 2), ('/desc', 5)]
    assert [(m.topic, m.log_time) for m in timed] == [('/a', 3), ('/a', 6)]


def replay_and_record(ros_graph, bag, output, name, *replay_args):
    """Play ``bag`` into a fresh recorder writing ``output``; returns the recorded bag."""
    recorder = ros_graph.start_node(f'recorder_{name}', 'sapientino_bag', 'recorder_node', [
        '--ros-args', '-p', f'output:={output}', '-p', 'chunk_interval:=0.2',
        '-p', "topics:=['/task', '/chatter', '/dfa/step']"])
    resume = ros_graph.node.create_client(Trigger, '/replay/resume')  # before the server
    player = ros_graph.start_node(f'replay_{name}', 'sapientino_bag', 'replay', [
        str(bag), '--wait-for-subscribers', '1', '--start-paused', *replay_args])
    # Both sides matched before the first message: the player sees the recorder
    # (--wait-for-subscribers), the recorder says it sees the player's topics (its log).
    topics = list(BagReader(bag).topics)
    ros_graph.spin_until(lambda: all(f'{t}: 1 publisher(s) matched' in
                                     recorder.log_path.read_text(errors='replace')
                                     for t in topics), 30, f'the recorder to match {topics}')
    assert ros_graph.call(resume, Trigger.Request()).message == 'playing'
    ros_graph.spin_until(lambda: player.popen.poll() is not None, 40, 'the replay to end')
    assert player.popen.returncode == 0
    finished(ros_graph, player)
    wait_recorded(ros_graph, output, len(list(BagReader(bag).messages())))
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.popen.wait(20) == 0
    finished(ros_graph, recorder)
    return BagReader(output)


def finished(ros_graph, proc):
    """A child that ended as it should: not a failure for the harness' liveness checks."""
    ros_graph.group.processes.remove(proc)


def test_record_replay_record_gives_the_same_bytes_in_order(ros_graph, tmp_path):
    sample_bag(tmp_path / 'written')
    clock = ros_graph.collect(Clock, '/clock')
    # A recording from live publishers (the DDS layer pads CDR to 4 bytes; serialize_message
    # does not), then the replay of that recording recorded again.
    first = replay_and_record(ros_graph, tmp_path / 'written', tmp_path / 'first', 'a',
                              '--clock', '50')
    second = replay_and_record(ros_graph, tmp_path / 'first', tmp_path / 'second', 'b')
    recorded = [(m.topic, m.data) for m in first.messages()]
    assert [(m.topic, m.data) for m in second.messages()] == recorded
    assert len(recorded) == 51 and recorded[0][0] == '/task'
    written = [(m, msg) for m, msg in BagReader(tmp_path / 'written').decoded()]
    assert [(m.topic, str(msg)) for m, msg in first.decoded()] == \
        [(m.topic, str(msg)) for m, msg in written]
    assert second.topics['/task'].offered_qos_profiles[0].durability == 'transient_local'
    # recorded timing kept: 2 * 25 * 20 ms = 1.0 s of messages after the latched one
    times = [m.log_time for m in second.messages(['/chatter', '/dfa/step'])]
    assert 0.8e9 < times[-1] - times[0] < 1.6e9
    bag_times = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clock]
    assert bag_times and all(T0 <= t <= T0 + 2_000_000_000 for t in bag_times)
    assert bag_times == sorted(bag_times)


def test_replay_topic_selection_remap_and_bad_input(ros_graph, tmp_path):
    sample_bag(tmp_path / 'bag', n=5)
    renamed = ros_graph.collect(String, '/renamed', 10)
    is_paused = ros_graph.node.create_client(Trigger, '/replay/is_paused')
    toggle = ros_graph.node.create_client(Trigger, '/replay/toggle_paused')
    player = ros_graph.start_node('replay', 'sapientino_bag', 'replay', [
        str(tmp_path / 'bag'), '--topics', '/chatter', '--remap', '/chatter:=/renamed',
        '--rate', '4', '--wait-for-subscribers', '1', '--start-paused'])
    assert ros_graph.call(is_paused, Trigger.Request()).success
    assert not renamed
    assert ros_graph.call(toggle, Trigger.Request()).message == 'playing'
    ros_graph.spin_until(lambda: len(renamed) == 5, 30, '5 messages on /renamed')
    assert [m.data for m in renamed] == [f'm{i}' for i in range(5)]
    assert player.popen.wait(20) == 0

    for args, problem in (([str(tmp_path / 'nothing')], 'no such bag'),
                          ([str(tmp_path / 'bag'), '--topics', '/nope'], 'no topic /nope')):
        result = subprocess.run(
            [sys.executable, '-c', 'from sapientino_bag.replay import main; main()', *args],
            capture_output=True, text=True, timeout=60, env=ros_graph.env)
        assert result.returncode == 1 and problem in result.stderr
        assert 'Traceback' not in result.stderr
    assert deserialize_message(serialize_message(String(data='x')), String).data == 'x'
