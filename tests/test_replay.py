"""Replay as a real process: record -> replay -> record gives the same bytes in the same order.

On a synthetic bag and on a bag recorded by ``./run.sh`` itself (one short launcher run per
module, see tests/run_sh_bag.py), whole and after ``--start-offset``, ``--duration``,
``--topics`` and ``--loop``.
"""

import signal
import subprocess
import sys

from rclpy.serialization import deserialize_message, serialize_message
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.qos_profile import QosProfile
from run_sh_bag import (assert_same_messages, by_topic, expected_window,  # noqa: F401
                        replay_into_recorder, run_sh_bag, step_times)
from test_recorder_node import flushed_messages, wait_recorded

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
    assert ros_graph.call(resume, Trigger.Request(), resend_every=2.0).message == 'playing'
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
    assert ros_graph.call(is_paused, Trigger.Request(), resend_every=2.0).success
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
        assert result.stderr.startswith('replay: error: ') and 'Traceback' not in result.stderr
    assert deserialize_message(serialize_message(String(data='x')), String).data == 'x'


def test_a_run_sh_bag_replays_every_message(ros_graph, run_sh_bag, tmp_path):
    bag = BagReader(run_sh_bag)
    # as in every ./run.sh bag: the latched topics are first heard after the bag's start
    first = {m.topic: m.log_time for m in reversed(list(bag.messages()))}
    # (one of them may be the bag's very first message; one heard later is the bug's condition)
    assert any(first[t] > bag.metadata.starting_time_ns for t in ('/map', '/dfa/description'))
    expected = by_topic(bag.messages())
    replayed = replay_into_recorder(ros_graph, run_sh_bag, tmp_path / 'out', 'all',
                                    ['--rate', '4'], expected)
    assert_same_messages(expected, replayed)
    assert sum(map(len, expected.values())) == bag.metadata.message_count > 300


def test_a_run_sh_bag_window_replays_every_message_of_it(ros_graph, run_sh_bag, tmp_path):
    bag = BagReader(run_sh_bag)
    steps = step_times(bag)
    start = steps[len(steps) // 3]
    end = steps[2 * len(steps) // 3]
    offset, duration = (start - bag.metadata.starting_time_ns) / 1e9, (end - start) / 1e9
    expected = expected_window(bag, start, end)
    assert 10 < len(expected['/dfa/step']) < len(steps)
    replayed = replay_into_recorder(ros_graph, run_sh_bag, tmp_path / 'out', 'window',
                                    ['--start-offset', f'{offset:.9f}',
                                     '--duration', f'{duration:.9f}'],
                                    expected)
    assert_same_messages(expected, replayed)


def test_a_run_sh_bag_replays_selected_topics_from_an_offset(ros_graph, run_sh_bag, tmp_path):
    bag = BagReader(run_sh_bag)
    steps = step_times(bag)
    start = steps[len(steps) // 2]
    offset = (start - bag.metadata.starting_time_ns) / 1e9
    topics = ['/odom', '/colour', '/map', '/dfa/description']
    expected = expected_window(bag, start, bag.metadata.end_time_ns, topics)
    assert set(expected) == set(topics)
    replayed = replay_into_recorder(ros_graph, run_sh_bag, tmp_path / 'out', 'topics',
                                    ['--start-offset', f'{offset:.9f}', '--topics', *topics],
                                    expected)
    assert_same_messages(expected, replayed)


def test_a_looped_run_sh_bag_sends_the_latched_state_on_every_pass(ros_graph, run_sh_bag,
                                                                   tmp_path):
    bag = BagReader(run_sh_bag)
    topics = ['/map', '/map_markers', '/odom']
    one_pass = by_topic(bag.messages(topics))
    rate = 8.0
    replayed = replay_into_recorder(
        ros_graph, run_sh_bag, tmp_path / 'out', 'loop', ['--loop', '--rate', str(rate),
                                                          '--topics', *topics],
        stop_when=lambda out: flushed_messages(out) >= 2 * sum(map(len, one_pass.values())))
    got = by_topic(replayed.messages())
    for topic, datas in one_pass.items():
        passes = len(got[topic]) // len(datas)
        assert passes >= 2 and got[topic][:2 * len(datas)] == datas * 2, topic
    # the second pass starts with the latched state again, before its first /odom
    map_times = [m.log_time for m in replayed.messages(['/map'])]
    odom_times = [m.log_time for m in replayed.messages(['/odom'])]
    assert odom_times[len(one_pass['/odom']) - 1] < map_times[1] < \
        odom_times[len(one_pass['/odom'])]
    # a pass lasts the bag's duration (not only its messages' span), at the rate asked for
    expected_s = bag.metadata.duration_ns / 1e9 / rate
    assert 0.8 * expected_s < (map_times[1] - map_times[0]) / 1e9 < 1.2 * expected_s + 0.5


def test_clock_and_wait_for_subscribers_on_a_run_sh_bag(ros_graph, run_sh_bag):
    g, bag = ros_graph, BagReader(run_sh_bag)
    steps = step_times(bag)
    offset = (steps[0] - bag.metadata.starting_time_ns) / 1e9
    window = ['--start-offset', f'{offset:.9f}', '--duration', '0.3']
    recorded_clock = [deserialize_message(m.data, Clock).clock.sec
                      for m in bag.messages(['/clock'], steps[0], steps[0] + 300_000_000)]
    assert recorded_clock and max(recorded_clock) < 1000        # sim time: 1 s per step
    clock = g.collect(Clock, '/clock', 100)
    # Only the robot-facing topics (and /clock) are waited for: nothing here subscribes to
    # dfa/reward, /rosout... of the full bag, and the replay still starts.
    for topic, msg_type in (('/odom', Odometry), ('/colour', String), ('/cmd_vel', Twist)):
        g.collect(msg_type, topic, 100)
    player = g.start_node('replay_clock', 'sapientino_bag', 'replay', [
        str(run_sh_bag), *window, '--clock', '50', '--wait-for-subscribers', '1',
        '--wait-timeout', '30'])
    g.spin_until(lambda: player.popen.poll() is not None, 60, 'the replay with --clock')
    assert player.popen.returncode == 0
    finished(g, player)
    # --clock wins: bag time only, the recorded sim time is not played
    assert clock and all(c.clock.sec > 1_000_000_000 for c in clock)
    clock.clear()
    player = g.start_node('replay_sim_clock', 'sapientino_bag', 'replay', [
        str(run_sh_bag), *window, '--wait-for-subscribers', '1', '--wait-topics', '/clock'])
    g.spin_until(lambda: player.popen.poll() is not None, 60, 'the replay without --clock')
    assert player.popen.returncode == 0
    finished(g, player)
    g.spin_until(lambda: len(clock) >= len(recorded_clock), 10, 'the recorded /clock')
    assert [c.clock.sec for c in clock] == recorded_clock

    result = subprocess.run(
        [sys.executable, '-c', 'from sapientino_bag.replay import main; main()',
         str(run_sh_bag), '--wait-for-subscribers', '1', '--wait-topics', '/dfa/reward',
         '--wait-timeout', '1'], capture_output=True, text=True, timeout=60, env=g.env)
    assert result.returncode == 1 and 'no 1 subscriber(s) on /dfa/reward' in result.stderr
