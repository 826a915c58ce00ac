"""The recorder as a real process: what it writes is what was published, after SIGINT or SIGKILL.

Publishers are small scripts of our own (std_msgs/String, nav_msgs/Odometry,
std_msgs/Float64MultiArray and a transient-local String) started after the recorder, so every
topic appears after the recorder started.
"""

import signal
import textwrap
import time

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.mcap_scan import McapScan
from sapientino_bag.metadata import read_metadata
from sapientino_bag.recover import recover_bag

N = 40
TOPICS = ['/task', '/chatter', '/odom', '/dfa/step']

PUBLISHER = textwrap.dedent('''
    import sys, time
    from pathlib import Path
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray, String

    n, done = int(sys.argv[1]), Path(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('test_publisher')
    task = node.create_publisher(String, 'task', QoSProfile(
        depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    task.publish(String(data='visit red then blue'))     # latched before anyone listens
    pubs = [node.create_publisher(String, 'chatter', 100),
            node.create_publisher(Odometry, 'odom', 100),
            node.create_publisher(Float64MultiArray, 'dfa/step', 100)]
    while any(p.get_subscription_count() < 1 for p in pubs + [task]):
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(float(sys.argv[3]) if len(sys.argv) > 3 else 0.0)
    for i in range(n):
        odom = Odometry()
        odom.header.stamp.sec = i
        odom.pose.pose.position.x = float(i)
        pubs[0].publish(String(data=f'm{i}'))
        pubs[1].publish(odom)
        pubs[2].publish(Float64MultiArray(data=[0.0, float(i), 0.5]))
        time.sleep(0.005)
    for p in pubs:
        p.wait_for_all_acked(Duration(seconds=10))
    done.write_text('done')
    rclpy.spin(node)
''')


def start_recorder(ros_graph, output, *params):
    args = ['--ros-args', '-p', f'output:={output}', '-p', 'chunk_interval:=0.2',
            '-p', f'topics:={TOPICS}', *sum((['-p', p] for p in params), [])]
    return ros_graph.start_node('recorder', 'sapientino_bag', 'recorder_node', args)


def start_publisher(ros_graph, n=N):
    script = ros_graph.tmp_path / 'publisher.py'
    script.write_text(PUBLISHER)
    done = ros_graph.tmp_path / 'published'
    proc = ros_graph.start_python('publisher', str(script), [str(n), str(done)])
    return proc, done


def flushed_messages(path) -> int:
    files = sorted(path.glob('*.mcap'))
    return sum(McapScan(f).run().messages for f in files)


def wait_recorded(ros_graph, output, count, timeout=30.0):
    ros_graph.spin_until(lambda: output.exists() and flushed_messages(output) >= count, timeout,
                         f'{count} messages flushed to {output}')


def test_sigint_leaves_a_complete_bag_that_rosbags_decodes(ros_graph):
    output = ros_graph.tmp_path / 'bag'
    recorder = start_recorder(ros_graph, output)
    t_start = time.time_ns()
    _, done = start_publisher(ros_graph)
    ros_graph.spin_until(done.exists, 40, 'the publisher to finish')
    t_end = time.time_ns()
    wait_recorded(ros_graph, output, 1 + 3 * N)
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.popen.wait(20) == 0

    metadata = read_metadata(output)
    counts = {t.name: t.message_count for t in metadata.topics}
    assert counts == {'/task': 1, '/chatter': N, '/odom': N, '/dfa/step': N}
    types = {t.name: t.type for t in metadata.topics}
    assert types['/odom'] == 'nav_msgs/msg/Odometry'
    latched = {t.name: t.offered_qos_profiles[0].durability for t in metadata.topics}
    assert latched['/task'] == 'transient_local' and latched['/chatter'] == 'volatile'
    assert all(t.type_description_hash.startswith('RIHS01_') for t in metadata.topics)

    store = get_typestore(Stores.EMPTY)
    decoded = {}
    with Reader(output) as reader:
        assert reader.message_count == metadata.message_count
        assert reader.start_time == metadata.starting_time_ns
        for connection in reader.connections:
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        for connection, timestamp, data in reader.messages():
            assert t_start <= timestamp <= t_end + 5_000_000_000
            decoded.setdefault(connection.topic, []).append(
                store.deserialize_cdr(data, connection.msgtype))
    assert [m.data for m in decoded['/chatter']] == [f'm{i}' for i in range(N)]
    assert [m.pose.pose.position.x for m in decoded['/odom']] == [float(i) for i in range(N)]
    assert [m.header.stamp.sec for m in decoded['/odom']] == list(range(N))
    assert [list(m.data) for m in decoded['/dfa/step']][:2] == [[0, 0, 0.5], [0, 1, 0.5]]
    assert decoded['/task'][0].data == 'visit red then blue'
    # publish time = the publisher's source timestamp, never after the receive time
    for message in BagReader(output).messages():
        assert t_start <= message.publish_time <= message.log_time


def test_sigkill_leaves_a_recoverable_prefix(ros_graph):
    output = ros_graph.tmp_path / 'bag'
    recorder = start_recorder(ros_graph, output)
    _, done = start_publisher(ros_graph)
    ros_graph.spin_until(done.exists, 40, 'the publisher to finish')
    wait_recorded(ros_graph, output, 1 + 3 * N)
    recorder.popen.send_signal(signal.SIGKILL)
    recorder.popen.wait(10)
    assert not (output / 'metadata.yaml').exists()

    metadata, recovered = recover_bag(output)
    assert len(recovered) == 1
    assert metadata.message_count == 1 + 3 * N
    chatter = [m.data for m in BagReader(output).messages(['/chatter'])]
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String
    assert [deserialize_message(d, String).data for d in chatter] == [f'm{i}' for i in range(N)]


def test_split_by_size_and_sigterm(ros_graph):
    output = ros_graph.tmp_path / 'bag'
    recorder = start_recorder(ros_graph, output, 'max_bag_size:=3000', 'compression:=none')
    _, done = start_publisher(ros_graph)
    ros_graph.spin_until(done.exists, 40, 'the publisher to finish')
    wait_recorded(ros_graph, output, 1 + 3 * N)
    recorder.popen.send_signal(signal.SIGTERM)
    assert recorder.popen.wait(20) == 0
    metadata = read_metadata(output)
    assert len(metadata.files) >= 2
    assert [f.path for f in metadata.files][:2] == ['bag_0.mcap', 'bag_1.mcap']
    assert sum(f.message_count for f in metadata.files) == metadata.message_count == 1 + 3 * N
