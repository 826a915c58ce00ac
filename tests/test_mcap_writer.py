"""The MCAP writer writes what `ros2 bag record -s mcap` writes, and an independent reader agrees.

No ROS processes: messages are serialized with rclpy and written with BagWriter directly.
"""

import re
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from mcap.reader import make_reader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from std_msgs.msg import Float64MultiArray, String

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.errors import BagError
from sapientino_bag.message_definition import DELIMITER, full_definition, type_description_hash
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.metadata import BagMetadata, read_metadata
from sapientino_bag.qos_profile import (QosProfile, adapt_request_to_offers, dump_profiles,
                                        load_profiles)

T0 = 1_700_000_000_000_000_000
LATCHED = QosProfile(history='unknown', depth=0, durability='transient_local')
VOLATILE = QosProfile(history='unknown', depth=0)


def odometry(i: int) -> Odometry:
    msg = Odometry()
    msg.header.stamp.sec = i
    msg.header.frame_id = 'odom'
    msg.pose.pose.position.x = float(i)
    msg.twist.twist.linear.x = 0.5 * i
    return msg


def write_sample(folder: Path, n: int = 20, **options) -> list[tuple[str, bytes, int, int]]:
    """A bag of a latched String, Strings, Odometry and Float64MultiArray; returns what went in."""
    written = []
    with BagWriter(folder, **options) as writer:
        writer.add_topic(TopicSpec('/task', 'std_msgs/msg/String', [LATCHED]))
        writer.add_topic(TopicSpec('/chatter', 'std_msgs/msg/String', [VOLATILE]))
        writer.add_topic(TopicSpec('/odom', 'nav_msgs/msg/Odometry', [VOLATILE]))
        writer.add_topic(TopicSpec('/dfa/step', 'std_msgs/msg/Float64MultiArray', [VOLATILE]))
        items = [('/task', serialize_message(String(data='visit red then blue')))]
        for i in range(n):
            items += [('/chatter', serialize_message(String(data=f'm{i}'))),
                      ('/odom', serialize_message(odometry(i))),
                      ('/dfa/step', serialize_message(Float64MultiArray(data=[0.0, i, 1.5])))]
        for k, (topic, data) in enumerate(items):
            log_time = T0 + k * 10_000_000
            writer.write(topic, data, log_time, log_time - 1000)
            written.append((topic, data, log_time, log_time - 1000))
    return written


def test_definition_text_is_rosbag2_layout():
    text = full_definition('nav_msgs/msg/Odometry').text
    own = Path(get_package_share_directory('nav_msgs')) / 'msg' / 'Odometry.msg'
    assert text.startswith(own.read_text())
    names = re.findall(r'^MSG: (\S+)$', text, re.MULTILINE)
    # depth first, dependencies of each type in sorted order, each exactly once
    assert names == ['geometry_msgs/PoseWithCovariance', 'geometry_msgs/Pose',
                     'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                     'geometry_msgs/TwistWithCovariance', 'geometry_msgs/Twist',
                     'geometry_msgs/Vector3', 'std_msgs/Header', 'builtin_interfaces/Time']
    assert text.count('\n' + DELIMITER + 'MSG: ') == len(names)
    assert DELIMITER == '=' * 80 + '\n'


def test_definition_parses_in_an_independent_type_system():
    store = get_typestore(Stores.EMPTY)
    for name in ('nav_msgs/msg/Odometry', 'std_msgs/msg/Float64MultiArray'):
        store.register(get_types_from_msg(full_definition(name).text, name))
    assert 'builtin_interfaces/msg/Time' in store.fielddefs
    assert 'std_msgs/msg/MultiArrayDimension' in store.fielddefs


def test_unknown_type_has_no_definition_and_no_hash():
    assert full_definition('no_such_msgs/msg/Thing').encoding == ''
    assert type_description_hash('no_such_msgs/msg/Thing') == ''
    assert type_description_hash('std_msgs/msg/String').startswith('RIHS01_')


def test_file_has_ros2_profile_schemas_channels_chunks_and_summary(tmp_path):
    written = write_sample(tmp_path / 'bag')
    path = tmp_path / 'bag' / 'bag_0.mcap'
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == 'ros2' and 'sapientino_bag' in header.library
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {'std_msgs/msg/String', 'nav_msgs/msg/Odometry',
                                'std_msgs/msg/Float64MultiArray'}
        assert all(s.encoding == 'ros2msg' for s in schemas.values())
        assert schemas['nav_msgs/msg/Odometry'].data.decode() == \
            full_definition('nav_msgs/msg/Odometry').text
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
            qos = load_profiles(channel.metadata['offered_qos_profiles'])
            assert qos == [LATCHED if channel.topic == '/task' else VOLATILE]
        assert summary.statistics.message_count == len(written)
        assert summary.statistics.message_start_time == written[0][2]
        assert summary.chunk_indexes and all(c.compression == 'zstd' and c.message_index_offsets
                                             for c in summary.chunk_indexes)
        assert 'rosbag2' in {m.name for m in reader.iter_metadata()}
        got = [(c.topic, m.data, m.log_time, m.publish_time)
               for _, c, m in reader.iter_messages(log_time_order=True)]
    assert got == written
    with open(path, 'rb') as stream:
        kinds = {type(r) for r in StreamReader(stream, emit_chunks=True).records}
    assert Chunk in kinds and MessageIndex in kinds


def test_qos_string_is_rosbag2_yaml():
    text = dump_profiles([LATCHED])
    assert text.splitlines()[:4] == ['- history: unknown', '  depth: 0',
                                     '  reliability: reliable', '  durability: transient_local']
    assert '  deadline:\n    sec: 9223372036\n    nsec: 854775807' in text
    assert load_profiles(text) == [LATCHED]
    # metadata version <= 8 stored integer policies
    assert load_profiles('- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n'
                         '  liveliness: 1\n')[0].reliability == 'best_effort'


def test_request_matches_all_offers():
    assert adapt_request_to_offers([LATCHED]).durability == 'transient_local'
    mixed = adapt_request_to_offers([LATCHED, VOLATILE])
    assert mixed.durability == 'volatile' and mixed.reliability == 'reliable'
    best_effort = QosProfile(reliability='best_effort')
    assert adapt_request_to_offers([VOLATILE, best_effort]).reliability == 'best_effort'


def test_metadata_yaml_is_version_9_and_round_trips(tmp_path):
    written = write_sample(tmp_path / 'bag')
    raw = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    info = raw['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert (info['version'], info['storage_identifier'], info['ros_distro']) == \
        (9, 'mcap', 'jazzy')
    assert info['message_count'] == len(written)
    assert info['duration']['nanoseconds'] == written[-1][2] - written[0][2]
    assert info['relative_file_paths'] == ['bag_0.mcap']
    topic = info['topics_with_message_count'][0]
    assert topic['topic_metadata']['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert topic['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    metadata = read_metadata(tmp_path / 'bag')
    assert BagMetadata.from_rosbag2(metadata.to_rosbag2()) == metadata
    counts = {t.name: t.message_count for t in metadata.topics}
    assert counts == {'/task': 1, '/chatter': 20, '/odom': 20, '/dfa/step': 20}


def test_rosbags_decodes_every_message_with_its_own_cdr_decoder(tmp_path):
    written = write_sample(tmp_path / 'bag')
    store = get_typestore(Stores.EMPTY)
    got = []
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == len(written)
        for connection in reader.connections:
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        for connection, timestamp, data in reader.messages():
            got.append((connection.topic, timestamp,
                        store.deserialize_cdr(data, connection.msgtype)))
    assert [(t, ts) for t, ts, _ in got] == [(t, ts) for t, _, ts, _ in written]
    odom = [m for t, _, m in got if t == '/odom']
    assert [m.pose.pose.position.x for m in odom] == [float(i) for i in range(20)]
    assert odom[3].header.stamp.sec == 3 and odom[3].header.frame_id == 'odom'
    assert [m.data for t, _, m in got if t == '/chatter'][:2] == ['m0', 'm1']
    assert list(next(m for t, _, m in got if t == '/dfa/step').data) == [0.0, 0.0, 1.5]


def test_split_by_size_and_by_duration(tmp_path):
    written = write_sample(tmp_path / 'by_size', n=400, max_bag_size=20_000,
                           compression='none')
    bag = BagReader(tmp_path / 'by_size')
    names = [s.path.name for s in bag.summaries]
    assert len(names) > 2 and names[:2] == ['by_size_0.mcap', 'by_size_1.mcap']
    # data beyond the limit by at most one chunk, plus the summary (schemas repeated) per file
    assert all(20_000 < s.size < 20_000 + 20_000 for s in bag.summaries[:-1])
    assert [(m.topic, m.data) for m in bag.messages()] == [(t, d) for t, d, _, _ in written]
    assert sum(f.message_count for f in bag.metadata.files) == len(written)

    write_sample(tmp_path / 'by_time', n=100, max_bag_duration=0.5)   # 301 messages, 3.0 s
    files = read_metadata(tmp_path / 'by_time').files
    # a file holds 0.5 s inclusive: 51 messages 10 ms apart
    assert [f.message_count for f in files] == [51] * 5 + [46]
    assert all(f.duration_ns <= 500_000_000 for f in files)


def test_writer_refuses_bad_options_and_existing_output(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(BagError, match='exists'):
        BagWriter(tmp_path / 'full')
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'new', compression='lz5')
