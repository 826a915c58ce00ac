"""Reading damaged and incomplete bags: clear one-line errors, and what is readable is read.

Also the recovery of a file a killed recorder left (no summary, half a chunk at the end).
"""

import shutil
import subprocess
import sys

import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import String

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.errors import BagError
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.recover import recover_bag

T0 = 1_700_000_000_000_000_000


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def unfinished_bag(folder, n=100, chunk_interval=0.5):
    """A bag whose writer is still open: as a SIGKILLed recorder leaves it. Returns payloads."""
    clock = FakeClock()
    writer = BagWriter(folder, chunk_interval=chunk_interval, clock=clock)
    writer.add_topic(TopicSpec('/chatter', 'std_msgs/msg/String'))
    payloads = []
    for i in range(n):
        clock.now = i * 0.1         # 10 messages per second, a chunk every 0.5 s
        data = serialize_message(String(data=f'm{i}'))
        writer.write('/chatter', data, T0 + i * 100_000_000)
        payloads.append(data)
    return writer, payloads


def bag_cli(*args):
    return subprocess.run([sys.executable, '-c', 'from sapientino_bag.bag_cli import main; main()',
                           *map(str, args)], capture_output=True, text=True, timeout=60)


def test_killed_writer_leaves_a_readable_prefix_and_recover_rebuilds_it(tmp_path):
    writer, payloads = unfinished_bag(tmp_path / 'bag')
    mcap = writer.current_file
    # SIGKILL mid-write: the file ends inside the last chunk record
    mcap.write_bytes(mcap.read_bytes()[:-25])
    bag = BagReader(tmp_path / 'bag')
    assert any('metadata.yaml: missing' in p for p in bag.problems)
    assert any('truncated' in p and 'bag recover' in p for p in bag.problems)
    prefix = [m.data for m in bag.messages()]
    assert 80 <= len(prefix) < 100 and prefix == payloads[:len(prefix)]

    metadata, recovered = recover_bag(tmp_path / 'bag')
    assert [r.path for r in recovered] == [mcap] and recovered[0].messages == len(prefix)
    assert (tmp_path / 'bag' / (mcap.name + '.damaged')).exists()
    assert metadata.message_count == len(prefix)
    assert metadata.topics[0].name == '/chatter' and metadata.topics[0].message_count == len(
        prefix)
    repaired = BagReader(tmp_path / 'bag')
    assert repaired.problems == [] and repaired.summaries[0].has_summary
    with Reader(tmp_path / 'bag') as reader:       # an independent reader accepts it
        assert [data for _, _, data in reader.messages()] == prefix


def test_open_chunk_is_flushed_after_chunk_interval(tmp_path):
    writer, _ = unfinished_bag(tmp_path / 'bag', n=12, chunk_interval=0.5)
    shutil.copy(writer.current_file, tmp_path / 'copy.mcap')
    # messages 0..5 (t = 0..0.5 s) form the first chunk, 6..11 the second one
    assert len(list(BagReader(tmp_path / 'copy.mcap').messages())) == 12
    writer.close()


def test_corrupt_chunk_is_reported_and_recover_skips_it(tmp_path):
    writer, payloads = unfinished_bag(tmp_path / 'bag')
    writer.close()
    mcap = writer.files[0].path
    data = bytearray((tmp_path / 'bag' / mcap).read_bytes())
    data[len(data) // 2] ^= 0xFF                       # inside a chunk in the middle
    (tmp_path / 'bag' / mcap).write_bytes(bytes(data))
    bag = BagReader(tmp_path / 'bag')                  # the summary is still fine
    with pytest.raises(BagError, match=r'bag_0\.mcap: damaged chunk'):
        list(bag.messages())
    metadata, recovered = recover_bag(tmp_path / 'bag')
    assert 'corrupt' in recovered[0].problem
    left = [m.data for m in BagReader(tmp_path / 'bag').messages()]
    assert 80 <= len(left) < 100 and set(left) <= set(payloads)
    assert left == sorted(left, key=payloads.index)


def test_not_mcap_empty_and_missing_files_give_one_line_errors(tmp_path):
    (tmp_path / 'text.mcap').write_text('definitely not an MCAP file')
    (tmp_path / 'empty.mcap').write_bytes(b'')
    for name, problem in (('text.mcap', 'not an MCAP file'), ('empty.mcap', 'empty file'),
                          ('nothing', 'no such bag')):
        with pytest.raises(BagError, match=problem) as info:
            BagReader(tmp_path / name)
        assert str(tmp_path / name) in str(info.value)
        result = bag_cli('info', tmp_path / name)
        assert result.returncode == 1 and 'Traceback' not in result.stderr
        assert result.stderr.strip().count('\n') == 0
        assert problem in result.stderr and name in result.stderr


def test_info_works_without_metadata_yaml_and_with_a_broken_one(tmp_path):
    writer, _ = unfinished_bag(tmp_path / 'bag', n=10)
    writer.close()
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    result = bag_cli('info', tmp_path / 'bag')
    assert result.returncode == 0, result.stderr
    assert 'Messages:          10' in result.stdout
    assert 'Topic: /chatter | Type: std_msgs/msg/String | Count: 10' in result.stdout
    assert 'metadata.yaml: missing' in result.stdout
    (tmp_path / 'bag' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2\n')
    result = bag_cli('info', tmp_path / 'bag')
    assert result.returncode == 0 and 'metadata.yaml: not valid YAML' in result.stdout
    assert 'Messages:          10' in result.stdout


def test_unknown_message_type_is_a_clear_error(tmp_path):
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic(TopicSpec('/alien', 'alien_msgs/msg/Thing'))
        writer.write('/alien', b'\x00\x01\x00\x00', T0)
    bag = BagReader(tmp_path / 'bag')
    assert [m.type for m in bag.messages()] == ['alien_msgs/msg/Thing']
    with pytest.raises(BagError, match=r"unknown message type 'alien_msgs/msg/Thing' on /alien"):
        list(bag.decoded())
    result = bag_cli('episodes', tmp_path / 'bag')
    assert result.returncode == 0 and 'no episodes' in result.stdout
