"""A bag recorded by ``./run.sh`` itself, and replaying a bag into a fresh recorder.

``run_sh_bag`` is a module-scoped fixture (import it into a test module): one short real
launcher run (2 episodes of at most 30 steps, the bag in a temporary folder), made once per
test session and shared by the modules that use it (tests only read it). As in
every ``./run.sh`` bag, the recorder starts before the simulator and the monitor, so the latched
``map``, ``map_markers`` and ``dfa/description`` are first heard after the bag's start.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from mcap.records import Message
from std_srvs.srv import Trigger

from sapientino_bag.bag_reader import BagReader
from sapientino_bag.mcap_scan import McapScan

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


_RECORDED: list[Path] = []     # this module is imported once per session: one recording


@pytest.fixture(scope='module')
def run_sh_bag(tmp_path_factory) -> Path:
    if not _RECORDED:
        _RECORDED.append(record_with_run_sh(tmp_path_factory.mktemp('run_sh')))
    return _RECORDED[0]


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


def expected_window(bag: BagReader, start_ns: int, end_ns: int, topics=None):
    """What a replay of [start_ns, end_ns] must publish, worked out from the full list: per
    latched topic its last message at or before the start (else its first one), then every
    message of the window in order, each once."""
    everything = [m for m in bag.messages() if topics is None or m.topic in topics]
    state = []
    for topic in {m.topic for m in everything} & bag.latched_topics:
        mine = [m for m in everything if m.topic == topic]
        before = [m for m in mine if m.log_time <= start_ns]
        state.append(before[-1] if before else mine[0])
    window = [m for m in everything if start_ns <= m.log_time <= end_ns and m not in state]
    return by_topic(sorted(state, key=lambda m: m.log_time) + window)


def step_times(bag: BagReader) -> list[int]:
    return [m.log_time for m in bag.messages(['/dfa/step'])]


def wait_answered(ros_graph, client, timeout: float = 30.0) -> None:
    """Call a Trigger service until a response arrives.

    A server answers only a client whose response reader it has discovered (Fast DDS drops
    the response after 100 ms otherwise, "failed to send response (timeout)"); on a loaded
    machine that can take longer than the client's creation before the server's start
    buys. A harmless call (``is_paused``) that is answered proves the path for the next one.
    """
    deadline = time.monotonic() + timeout
    ros_graph.wait_service(client, timeout)
    while True:
        future = client.call_async(Trigger.Request())
        attempt_end = time.monotonic() + 2.0
        while not future.done() and time.monotonic() < attempt_end:
            ros_graph.executor.spin_once(timeout_sec=0.05)
        if future.done():
            return
        client.remove_pending_request(future)
        assert time.monotonic() < deadline, f'no answer from {client.srv_name}'


def finished(ros_graph, proc) -> None:
    """A child that ended as it should: not a failure for the harness' liveness checks."""
    ros_graph.group.processes.remove(proc)


def recorded_counts(path: Path) -> dict[str, int]:
    """Messages per topic in the chunks flushed to ``path``'s MCAP files so far."""
    counts: dict[str, int] = {}
    for file in sorted(path.glob('*.mcap')):
        scan = McapScan(file)
        for record in scan.records():
            if isinstance(record, Message):
                topic = scan.channels[record.channel_id].topic
                counts[topic] = counts.get(topic, 0) + 1
    return counts


def wait_recorded_topics(ros_graph, output: Path, expected: dict[str, list[bytes]],
                         timeout: float = 30.0) -> None:
    """Until every expected topic has its messages on disk. A total count is not enough:
    the live nodes' own ``/rosout`` and ``/parameter_events`` add to it."""
    def done() -> bool:
        counts = recorded_counts(output) if output.exists() else {}
        return all(counts.get(topic, 0) >= len(datas) for topic, datas in expected.items())
    ros_graph.spin_until(done, timeout, f'the expected messages of every topic in {output}')


def replay_into_recorder(ros_graph, bag: Path, output: Path, name: str, replay_args=(),
                         expected: dict[str, list[bytes]] | None = None, stop_when=None,
                         recorder_params=({},)) -> BagReader:
    """Play ``bag`` into a fresh recorder (all topics) writing ``output``; returns that bag.

    The replay starts paused and is resumed once the recorder has matched every played topic.
    It ends by itself unless ``stop_when(output)`` is given (``--loop``): then it is stopped
    with SIGINT once that holds. With several ``recorder_params`` (extra parameters), one
    recorder each records the same replay, into ``output``, ``output`` + ``_1``, ...
    """
    outputs = [output] + [output.with_name(f'{output.name}_{i}')
                          for i in range(1, len(recorder_params))]
    recorders = [ros_graph.start_node(f'recorder_{name}_{i}', 'sapientino_bag', 'recorder_node', [
        '--ros-args', '-p', f'output:={out}', '-p', 'chunk_interval:=0.2',
        *[a for k, v in params.items() for a in ('-p', f'{k}:={v}')]])
        for i, (out, params) in enumerate(zip(outputs, recorder_params))]
    resume = ros_graph.node.create_client(Trigger, '/replay/resume')  # before the server
    is_paused = ros_graph.node.create_client(Trigger, '/replay/is_paused')
    player = ros_graph.start_node(f'replay_{name}', 'sapientino_bag', 'replay', [
        str(bag), '--wait-for-subscribers', '1', '--start-paused', *replay_args])
    topics = [t for t in BagReader(bag).topics if t not in LIVE_TOO]
    if '--topics' in replay_args:
        topics = [t for t in topics if t in replay_args]
    ros_graph.spin_until(lambda: all(f'{t}: 1 publisher(s) matched' in
                                     recorder.log_path.read_text(errors='replace')
                                     for t in topics for recorder in recorders), 40,
                         f'the recorder to match {topics}')
    wait_answered(ros_graph, is_paused)
    assert ros_graph.call(resume, Trigger.Request(), resend_every=2.0).message == 'playing'
    if stop_when is not None:
        ros_graph.spin_until(lambda: stop_when(output), 60, 'the looped replay')
        player.popen.send_signal(signal.SIGINT)
    ros_graph.spin_until(lambda: player.popen.poll() is not None, 60, 'the replay to end')
    assert player.popen.returncode == 0, player.log_path.read_text(errors='replace')
    finished(ros_graph, player)
    for out, recorder in zip(outputs, recorders):
        if expected:
            wait_recorded_topics(ros_graph, out, expected)
        recorder.popen.send_signal(signal.SIGINT)
        assert recorder.popen.wait(20) == 0
        finished(ros_graph, recorder)
    return BagReader(output)
