"""Split bags: the latched state of a series, with and without ``repeat_transient_local``.

A window of a ``./run.sh`` bag (its latched state, then up to 3 s before the steps and the
steps) is replayed into two live recorders splitting every 2.5 s, one repeating the latched
messages at the start of every file. Both series read as the original window, bag episodes
and ``train_offline`` work on them, and on a later file alone: the file itself has the
latched state when it was repeated, else the reader takes it from the series' first file. The
later file of the plain series is replayed into a fresh recorder: latched state first.
"""

import shutil

from sapientino_train.offline_trainer import main as train_offline
from sapientino_bag.bag_cli import main as bag_main
from sapientino_bag.bag_reader import BagReader
from run_sh_bag import (assert_same_messages, by_topic, expected_window,  # noqa: F401
                        replay_into_recorder, run_sh_bag, step_times)

import pytest

LATCHED_TASK = ('/map', '/map_markers', '/dfa/description')


def later_file_with_steps(folder):
    """The split file (not the first) holding the most dfa/step messages."""
    files = sorted(folder.glob('*.mcap'), key=lambda p: int(p.stem.rsplit('_', 1)[1]))
    assert len(files) >= 2, f'not split: {files}'
    counts = {f: BagReader(f).summaries[0].topics.get('/dfa/step') for f in files}
    best = max(files[1:], key=lambda f: counts[f].message_count if counts[f] else 0)
    assert counts[best] and counts[best].message_count > 10
    return best


def bag_cli(capsys, *args):
    with pytest.raises(SystemExit) as exit_info:
        bag_main([str(a) for a in args])
    assert exit_info.value.code == 0
    return capsys.readouterr().out


def test_split_series_and_their_later_files_keep_the_latched_state(ros_graph, run_sh_bag,
                                                                   tmp_path, capsys):
    bag = BagReader(run_sh_bag)
    steps = step_times(bag)
    # up to 3 s before the first step, never before the bag itself starts
    start = max(steps[0] - 3_000_000_000, bag.metadata.starting_time_ns)
    end = steps[-1] + 200_000_000
    offset = (start - bag.metadata.starting_time_ns) / 1e9
    expected = expected_window(bag, start, end)
    plain_path, repeat_path = tmp_path / 'split', tmp_path / 'split_1'
    replay_into_recorder(ros_graph, run_sh_bag, plain_path, 'split', [
        '--start-offset', f'{offset:.9f}', '--duration', f'{(end - start) / 1e9:.9f}'],
        expected,
        recorder_params=({'max_bag_duration': 2.5},
                         {'max_bag_duration': 2.5, 'repeat_transient_local': 'true'}))
    for series in (plain_path, repeat_path):
        # read as a whole: the recorded window, each repeated copy once
        assert_same_messages(expected, BagReader(series))
        later = later_file_with_steps(series)
        alone = tmp_path / f'{series.name}_alone' / later.name
        alone.parent.mkdir()
        shutil.copy(later, alone)
        alone_topics = {m.topic for m in BagReader(alone).messages()}
        if series == repeat_path:     # the file itself starts with the latched state
            assert set(LATCHED_TASK) <= alone_topics
        else:                         # rosbag2's layout: only the first file has it
            assert not set(LATCHED_TASK) & alone_topics
        # in place, a later file starts with the series' latched state
        reader = BagReader(later)
        head = list(reader.messages())[:len(reader.latched_topics)]
        assert set(LATCHED_TASK) <= {m.topic for m in head}
        for topic in LATCHED_TASK:
            assert [m.data for m in head if m.topic == topic] == expected[topic]
        for target in (series, later):
            table = bag_cli(capsys, 'episodes', target)
            assert 'success rate' in table, table
            out = tmp_path / f'offline_{target.name}'
            assert train_offline([str(target), '--out', str(out), '--updates', '20',
                                  '--no-evaluate']) == 0, capsys.readouterr().err
            assert (out / 'checkpoints' / 'last.pt').exists()

    # the plain series' later file replayed alone: latched state first, then the file
    later = BagReader(later_file_with_steps(plain_path))
    own = list(later.messages(start_ns=later.metadata.starting_time_ns))
    state = later.latched_state(later.latched_topics, later.metadata.starting_time_ns)
    expected_later = by_topic(state + [m for m in own if m not in state])
    replayed = replay_into_recorder(ros_graph, later.path, tmp_path / 'from_later', 'later', [],
                                    expected_later)
    assert set(LATCHED_TASK) <= set(expected_later)
    assert_same_messages(expected_later, replayed)
