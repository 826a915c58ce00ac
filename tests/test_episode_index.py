"""The episode index: stored by the recorder (and `bag recover`), read back, and replaying
episodes by it (``replay --episode K``, a range, ``--successful``).

On a bag recorded by ``./run.sh`` (tests/run_sh_bag.py) and on the committed sample (recorded
before the index existed: the scan fallback).
"""

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, String

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.episode_index import (RECORD_NAME, bag_episodes, episode_window,
                                          from_record, parse_selection, scan_episodes, select,
                                          to_record)
from sapientino_bag.errors import BagError
from sapientino_bag.mcap_writer import BagWriter, TopicSpec
from sapientino_bag.recover import recover_bag
from sapientino_contract.dfa_step import encode_dfa_step
from run_sh_bag import (assert_same_messages, expected_window,  # noqa: F401
                        replay_into_recorder, run_sh_bag)

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / 'bags' / 'sample'
T0 = 1_700_000_000_000_000_000
S = 1_000_000_000


def without_trajectories(episodes):
    return [replace(e, trajectory=[]) for e in episodes]


def stepped_bag(folder, episodes=4, steps=5, **writer_args):
    """dfa/step and colour records of ``episodes`` episodes, 1 s per step; the index stored
    the way the recorder stores it (the table so far, at each file's close)."""
    from sapientino_bag.episodes import EpisodeTable

    table = EpisodeTable()
    with BagWriter(folder, file_metadata=lambda: {RECORD_NAME: to_record(table.episodes())},
                   **writer_args) as writer:
        writer.add_topic(TopicSpec('/colour', 'std_msgs/msg/String'))
        writer.add_topic(TopicSpec('/dfa/step', 'std_msgs/msg/Float64MultiArray'))
        t = T0
        for episode in range(1, episodes + 1):
            for step in range(steps + 1):
                colour = String(data='blue' if step == steps and episode % 2 else '')
                writer.write('/colour', serialize_message(colour), t)
                table.add('/colour', t, colour)
                last = step == steps
                ok = bool(last and episode % 2)
                rows = [(1, -0.1, last, ok), (1, 0.0, last, ok)]    # two DFA states
                record = Float64MultiArray(data=encode_dfa_step(episode, step, 0, 1, -0.1, last,
                                                                ok, rows))
                writer.write('/dfa/step', serialize_message(record), t + 1)
                table.add('/dfa/step', t + 1, record)
                t += S
    return BagReader(folder)


def test_the_record_round_trips_and_selections_name_their_problem(tmp_path):
    bag = stepped_bag(tmp_path / 'bag')
    episodes = bag.episode_index()
    assert episodes == without_trajectories(scan_episodes(bag))
    assert [(e.episode, e.steps, e.success, e.colours) for e in episodes] == [
        (1, 5, True, ['blue']), (2, 5, False, []), (3, 5, True, ['blue']), (4, 5, False, [])]
    assert from_record(to_record(episodes)) == episodes
    # episode 2 spans from just after episode 1's last record to its own last record
    assert episodes[1].begin_ns == episodes[0].last_ns + 1 and episodes[0].begin_ns == 0
    window = episode_window(episodes[0], bag.metadata.starting_time_ns, bag.metadata.end_time_ns)
    assert window.start_ns == bag.metadata.starting_time_ns == T0
    assert parse_selection('2') == [(2, 2)] and parse_selection('1, 3-4') == [(1, 1), (3, 4)]
    for bad in ('x', '3-1', '1,,2'):
        with pytest.raises(ValueError):
            parse_selection(bad)
    assert [e.episode for e in select(episodes, [(2, 4)], successful=True)] == [3]
    with pytest.raises(BagError, match='no episode 7'):
        select(episodes, [(7, 7)])
    with pytest.raises(BagError, match='no robot /robot2'):
        select(episodes, namespace='/robot2')
    with pytest.raises(BagError, match='unreadable'):
        from_record({'version': '0', 'columns': 'a', 'rows': '[]'}, 'x.mcap')


def test_a_split_bag_stores_the_table_in_every_file(tmp_path):
    bag = stepped_bag(tmp_path / 'bag', episodes=6, max_bag_duration=10.0)
    files = sorted((tmp_path / 'bag').glob('*.mcap'))
    assert len(files) >= 3
    assert [e.episode for e in bag.episode_index()] == [1, 2, 3, 4, 5, 6]
    later = BagReader(files[1])       # the series' episodes that overlap that file
    own = later.summaries[0]
    overlapping = [e for e in bag.episode_index()
                   if e.first_ns <= own.end_ns and e.last_ns >= own.start_ns]
    assert 0 < len(overlapping) < 6 and later.episode_index() == overlapping


def test_the_run_sh_recorder_stores_the_index_and_recover_rebuilds_it(run_sh_bag, tmp_path):
    bag = BagReader(run_sh_bag)
    stored = bag.episode_index()
    assert stored is not None and [e.episode for e in stored] == [1, 2]
    assert stored == without_trajectories(scan_episodes(bag))
    # A recorder killed before closing writes no index: `bag recover` does.
    [mcap] = run_sh_bag.glob('*.mcap')
    killed = tmp_path / 'killed'
    killed.mkdir()
    data = mcap.read_bytes()
    (killed / mcap.name).write_bytes(data[:int(len(data) * 0.9)])
    assert BagReader(killed).episode_index() is None
    recover_bag(killed)
    rebuilt = BagReader(killed)
    assert rebuilt.episode_index() == without_trajectories(scan_episodes(rebuilt))
    assert rebuilt.episode_index()


def test_bag_episodes_prints_the_same_table_from_the_index_and_from_a_scan(run_sh_bag,
                                                                           tmp_path):
    from sapientino_bag.episodes import format_table

    def table(path):
        result = subprocess.run([sys.executable, '-c',
                                 'from sapientino_bag.bag_cli import main; main()',
                                 'episodes', str(path)], capture_output=True, text=True,
                                timeout=60)
        assert result.returncode == 0, result.stderr
        return result.stdout

    scanned = format_table(scan_episodes(BagReader(run_sh_bag)))
    assert table(run_sh_bag).strip() == scanned.strip()
    assert bag_episodes(BagReader(run_sh_bag))[1] is True
    assert bag_episodes(BagReader(SAMPLE))[1] is False      # recorded before the index


def test_replay_one_episode_of_a_run_sh_bag(ros_graph, run_sh_bag, tmp_path):
    bag = BagReader(run_sh_bag)
    second = bag.episode_index()[1]
    window = episode_window(second, bag.metadata.starting_time_ns, bag.metadata.end_time_ns)
    expected = expected_window(bag, window.start_ns, window.end_ns)
    assert len(expected['/dfa/step']) == second.steps + 1
    replayed = replay_into_recorder(ros_graph, run_sh_bag, tmp_path / 'out', 'episode',
                                    ['--episode', '2'], expected)
    assert_same_messages(expected, replayed)


def test_replay_the_successful_episodes_of_the_sample(ros_graph, tmp_path):
    bag = BagReader(SAMPLE)
    successful = [e for e in scan_episodes(bag) if e.success]
    assert [e.episode for e in successful] == [3]
    window = episode_window(successful[0], bag.metadata.starting_time_ns,
                            bag.metadata.end_time_ns)
    expected = expected_window(bag, window.start_ns, window.end_ns)
    replayed = replay_into_recorder(ros_graph, SAMPLE, tmp_path / 'out', 'successful',
                                    ['--successful', '--rate', '4'],
                                    expected)
    assert_same_messages(expected, replayed)
    steps = [m for m in replayed.decoded(['/dfa/step'])]
    assert {int(msg.data[0]) for _, msg in steps} == {3}


def test_replay_episode_errors_are_one_line(tmp_path):
    for args, problem in (([str(SAMPLE), '--episode', '9'], 'no episode 9'),
                          ([str(SAMPLE), '--episode', 'x'], '--episode takes'),
                          ([str(SAMPLE), '--episode', '1', '--start-offset', '2'],
                           'no --start-offset'),
                          ([str(SAMPLE), '--start-offset', '50'], 'past the end of the bag')):
        result = subprocess.run(
            [sys.executable, '-c', 'from sapientino_bag.replay import main; main()', *args],
            capture_output=True, text=True, timeout=60)
        assert result.returncode != 0 and problem in result.stderr, result.stderr
        assert 'Traceback' not in result.stderr


def test_a_colour_received_after_its_step_record_stays_in_that_episode():
    """Reception order is not publication order: the last step's colour, published before the
    monitor's record of it, may be received after the record. With publish times (what the
    recorder knows) it extends that episode's span instead of opening the next one's."""
    from sapientino_bag.episodes import EpisodeTable

    def record(episode, step, last=False):
        return Float64MultiArray(data=encode_dfa_step(episode, step, 0, 1 if last else 0, -0.1,
                                                      last, last, [(1, 1.0, True, True)] * 2))

    table = EpisodeTable()
    table.add('/colour', 100, String(data=''), publish_time=100)        # step 0 of episode 1
    table.add('/dfa/step', 110, record(1, 0), publish_time=105)
    table.add('/dfa/step', 200, record(1, 1, last=True), publish_time=190)
    table.add('/colour', 210, String(data='blue'), publish_time=180)     # published before it
    table.add('/colour', 300, String(data=''), publish_time=295)        # episode 2, step 0
    table.add('/dfa/step', 310, record(2, 0), publish_time=305)
    first, second = table.episodes()
    assert (first.last_ns, first.colours) == (210, ['blue'])
    assert second.begin_ns == 211 and second.colours == []
    # Without publish times (a caller that has none) nothing changes.
    plain = EpisodeTable()
    for topic, log_time, msg in [('/colour', 100, String(data='')),
                                 ('/dfa/step', 110, record(1, 0)),
                                 ('/dfa/step', 200, record(1, 1, last=True)),
                                 ('/colour', 210, String(data='blue'))]:
        plain.add(topic, log_time, msg)
    assert plain.episodes()[0].last_ns == 200


def test_a_scan_of_the_bag_reads_the_publish_times_as_the_recorder_did(tmp_path):
    """The same late colour in a bag: ``scan_episodes`` (what ``bag recover`` and ``bag
    episodes`` use without a stored index) reads each message's publish time from the file,
    so it builds the table the recorder built live."""
    from sapientino_bag.episodes import EpisodeTable

    def record(episode, step, last=False):
        return Float64MultiArray(data=encode_dfa_step(episode, step, 0, 1 if last else 0, -0.1,
                                                      last, last, [(1, 1.0, True, True)] * 2))

    live = EpisodeTable()
    sequence = [('/colour', 100, 100, String(data='')), ('/dfa/step', 110, 105, record(1, 0)),
                ('/dfa/step', 200, 190, record(1, 1, last=True)),
                ('/colour', 210, 180, String(data='blue')),
                ('/colour', 300, 295, String(data='')), ('/dfa/step', 310, 305, record(2, 0))]
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic(TopicSpec('/colour', 'std_msgs/msg/String'))
        writer.add_topic(TopicSpec('/dfa/step', 'std_msgs/msg/Float64MultiArray'))
        for topic, log_time, publish_time, msg in sequence:
            writer.write(topic, serialize_message(msg), T0 + log_time, T0 + publish_time)
            live.add(topic, T0 + log_time, msg, publish_time=T0 + publish_time)
    scanned = scan_episodes(BagReader(tmp_path / 'bag'))
    assert scanned == live.episodes()
    assert scanned[0].last_ns == T0 + 210 and scanned[0].colours == ['blue']
