"""A bag recorded by ``./run.sh`` itself, and replaying a bag into a fresh recorder.

``run_sh_bag`` is a module-scoped fixture (import it into a test module): one short real
launcher run (2 episodes of at most 30 steps, the bag in a temporary folder) per module. As in
every ``./run.sh`` bag, the recorder starts before the simulator and the monitor, so the latched
``map``, ``map_markers`` and ``dfa/description`` are first heard after the bag's start.
"""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from sapientino_bag.bag_reader import BagReader
from std_srvs.srv import Trigger
from test_recorder_node import wait_recorded

ROOT = Path(__file__).resolve().parents[1]
# Topics every ROS node publishes on its own: a fresh recorder also hears the replay's and its
# own, so the recorded ones must appear among them in order, not alone.
LIVE_TOO = ('/rosout', '/parameter_events')


def record_with_run_sh(folder: Path, *extra: str) -> Path:
    """Run ``./run.sh`` briefly; returns its bag folder."""
    argv = [str(ROOT / 'run.sh'), '--episodes', '2', '--max-episode-steps', '30',
            '--run-dir', str(folder / 'run'), '--bag-dir', str(folder / 'bags'), *extra]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, out
    [bag] = [p.parent for p in (folder / 'bags').glob('*/metadata.yaml')]
    return bag


@pytest.fixture(scope='module')
def run_sh_bag(tmp_path_factory) -> Path:
    return record_with_run_sh(tmp_path_factory.mktemp('run_sh'))


def by_topic(messages) -> dict[str, list[bytes]]:
    found: dict[str, list[bytes]] = {}
    for m in messages:
        found.setdefault(m.topic, []).append(bytes(m.data))
    return found


def is_subsequence(wanted: list[bytes], got: list[bytes]) -> bool:
    remaining = iter(got)
    return all(any(w == g for g in remaining) for w in wanted)


def assert_same_messages(expected: dict[str, list[bytes]], replayed: BagReader) -> None:
    """Topic by topic: the same number of messages with the same bytes, in the same order."""
    got = by_topic(replayed.messages())
    for topic, datas in expected.items():
        if topic in LIVE_TOO:
            assert is_subsequence(datas, got.get(topic, [])), \
                f'{topic}: the recorded messages are not all replayed in order'
        else:
            assert len(got.get(topic, [])) == len(datas), \
                f'{topic}: {len(got.get(topic, []))} replayed, {len(datas)} expected'
            assert got[topic] == datas, f'{topic}: other bytes'
    extra = set(got) - set(expected) - set(LIVE_TOO)
    assert not extra, f'replayed topics that were not selected: {extra}'


def finished(ros_graph, proc) -> None:
    """A child that ended as it should: not a failure for the harness' liveness checks."""
    ros_graph.group.processes.remove(proc)


def replay_into_recorder(ros_graph, bag: Path, output: Path, name: str, replay_args=(),
                         expected_count: int = 0, stop_when=None) -> BagReader:
    """Play ``bag`` into a fresh recorder (all topics) writing ``output``; returns that bag.

    The replay starts paused and is resumed once the recorder has matched every played topic.
    It ends by itself unless ``stop_when(output)`` is given (``--loop``): then it is stopped
    with SIGINT once that holds.
    """
    recorder = ros_graph.start_node(f'recorder_{name}', 'sapientino_bag', 'recorder_node', [
        '--ros-args', '-p', f'output:={output}', '-p', 'chunk_interval:=0.2'])
    resume = ros_graph.node.create_client(Trigger, '/replay/resume')  # before the server
    player = ros_graph.start_node(f'replay_{name}', 'sapientino_bag', 'replay', [
        str(bag), '--wait-for-subscribers', '1', '--start-paused', *replay_args])
    topics = [t for t in BagReader(bag).topics if t not in LIVE_TOO]
    if '--topics' in replay_args:
        topics = [t for t in topics if t in replay_args]
    ros_graph.spin_until(lambda: all(f'{t}: 1 publisher(s) matched' in
                                     recorder.log_path.read_text(errors='replace')
                                     for t in topics), 40, f'the recorder to match {topics}')
    assert ros_graph.call(resume, Trigger.Request()).message == 'playing'
    if stop_when is not None:
        ros_graph.spin_until(lambda: stop_when(output), 60, 'the looped replay')
        player.popen.send_signal(signal.SIGINT)
    ros_graph.spin_until(lambda: player.popen.poll() is not None, 60, 'the replay to end')
    assert player.popen.returncode == 0, player.log_path.read_text(errors='replace')
    finished(ros_graph, player)
    if expected_count:
        wait_recorded(ros_graph, output, expected_count)
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.popen.wait(20) == 0
    finished(ros_graph, recorder)
    return BagReader(output)
