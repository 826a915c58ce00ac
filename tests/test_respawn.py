"""./run.sh --respawn: nodes killed with SIGKILL during training come back, and training goes on.

The real launcher runs the whole graph; the test kills ``sim_node``, then ``monitor_node`` (then,
in the second test, the recorder) by pid. Every transition the agent stored is then checked
against the simulator's steps as the bag recorded them, replayed through the DFA
(tests/transition_replay.py): an episode cut by a dying peer is abandoned and begun again,
nothing misaligned is learned.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
from pathlib import Path

from test_run_sh import ROOT, assert_no_survivors, processes_mentioning, wait_for
from transition_replay import check_against_stream, robot_steps_from_bag

EPISODES, MAX_STEPS = 12, 40
RECORDER_EPISODES = 60
AGENT = ['--agent-param', 'record_transitions:=true', '--agent-param', 'eval_every:=0',
         '--agent-param', 'hidden:=16', '--agent-param', 'learning_starts:=50']


def start(tmp_path: Path, *extra: str, episodes: int = EPISODES
          ) -> tuple[subprocess.Popen, Path, Path, Path]:
    run_dir, bag_dir, out = tmp_path / 'run', tmp_path / 'bags', tmp_path / 'run_sh.out'
    argv = [str(ROOT / 'run.sh'), '--run-dir', str(run_dir), '--bag-dir', str(bag_dir),
            '--episodes', str(episodes), '--max-episode-steps', str(MAX_STEPS), '--respawn',
            *AGENT, *extra]
    with open(out, 'w') as handle:  # a file, not a pipe: nobody has to drain it meanwhile
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=handle, stderr=subprocess.STDOUT,
                                text=True, start_new_session=True)
    return proc, run_dir, bag_dir, out


def episodes_logged(run_dir: Path) -> int:
    path = run_dir / 'episodes.csv'
    return max(0, len(path.read_text().splitlines()) - 1) if path.exists() else 0


def node_pid(run_dir: Path, name: str) -> int | None:
    found = [pid for pid, cmd in processes_mentioning(str(run_dir)) if f'/{name} ' in cmd]
    return found[0] if found else None


def kill_and_wait_for_return(proc, run_dir: Path, name: str) -> None:
    """SIGKILL ``name`` once training has logged another episode; wait for its successor and
    for two more finished episodes after it."""
    before = episodes_logged(run_dir)
    wait_for(lambda: episodes_logged(run_dir) > before or proc.poll() is not None, 240,
             f'an episode before killing {name}')
    assert proc.poll() is None, 'the run ended before the kill'
    pid = node_pid(run_dir, name)
    assert pid, f'{name} is not running'
    os.kill(pid, signal.SIGKILL)
    wait_for(lambda: node_pid(run_dir, name) not in (None, pid), 60, f'{name} to come back')
    count = episodes_logged(run_dir)
    wait_for(lambda: episodes_logged(run_dir) >= min(count + 2, EPISODES)
             or proc.poll() is not None, 240, f'training to go on after {name} came back')


def finish(proc, out: Path, timeout: float = 300) -> str:
    try:
        proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return out.read_text(errors='replace')


def check_stored_transitions(run_dir: Path, bag_dir: Path, sim_restarts: int = 0
                             ) -> tuple[dict, int]:
    from automaton_monitor.task import Task

    from crm_agent.checkpoint import load_checkpoint

    summary = json.loads((run_dir / 'summary.json').read_text())
    checkpoint = load_checkpoint(run_dir / 'checkpoints' / 'last.pt')
    task = Task.from_description(checkpoint.dfa_description)
    decision = int((~task.is_terminal_state).sum())
    rows = list(csv.DictReader((run_dir / 'transitions.csv').open()))
    assert len(rows) == summary['env_steps'] == checkpoint.learner.env_steps
    assert len(checkpoint.learner.buffer) == len(rows) * decision
    (bag,) = list(bag_dir.iterdir())
    steps = robot_steps_from_bag(str(bag), '', checkpoint.extent)
    # A respawned simulator's first steps can be missing from the bag (check_against_stream).
    cut, _ = check_against_stream(task, rows, steps, decision, MAX_STEPS,
                                  lost_heads=sim_restarts)
    return summary, cut


def test_killed_sim_and_monitor_come_back_and_training_finishes(tmp_path):
    proc, run_dir, bag_dir, out = start(tmp_path)
    try:
        kill_and_wait_for_return(proc, run_dir, 'sim_node')
        kill_and_wait_for_return(proc, run_dir, 'monitor_node')
        text = finish(proc, out)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, text
    for name in ('sim_node', 'monitor_node'):
        assert f'run.sh: {name} died (exit code -9); restarting it' in text, text
        assert f'run.sh: {name} restarted (pid ' in text
    assert 'the simulator restarted; restarting the episode it cut' in text
    assert 'the monitor restarted; restarting the episode it cut' in text
    summary, cut = check_stored_transitions(run_dir, bag_dir, sim_restarts=1)
    assert summary['episodes'] == EPISODES and summary['interrupted'] is False
    assert summary['misaligned_steps'] == 0
    assert summary['restarted_after_peer_return'] == 2, summary
    assert summary['restarted_episodes'] >= 2
    assert cut <= 2
    # The logs of both lives are kept, one after the other.
    log = (run_dir / 'logs' / 'sim_node.log').read_text(errors='replace')
    assert 'exited with code -9; restarted ---' in log
    assert_no_survivors(run_dir)


LATCHED_TOPICS = ('/map', '/map_markers', '/dfa/description')


def flushed_topics(bag_dir: Path) -> set[str]:
    """Topics with a message in a chunk the recorder has already written to its open file."""
    from mcap.records import Message

    from sapientino_bag.mcap_scan import McapScan

    topics = set()
    for path in bag_dir.glob('*/*.mcap'):
        scan = McapScan(path)
        topics |= {scan.channels[r.channel_id].topic for r in scan.records()
                   if isinstance(r, Message) and r.channel_id in scan.channels}
    return topics


def test_a_killed_recorder_continues_the_bag_in_a_new_split(tmp_path):
    from sapientino_bag.bag_reader import BagReader
    from sapientino_bag.metadata import read_metadata

    # Long enough that the respawned recorder is subscribed while training still runs (with
    # 12 short episodes a loaded machine could finish them all before it records a step).
    proc, run_dir, bag_dir, out = start(tmp_path, episodes=RECORDER_EPISODES)
    try:
        wait_for(lambda: bag_dir.exists() and any(bag_dir.iterdir()), 120, 'the bag folder')
        # The killed recorder loses its open chunk: kill it only once the latched messages
        # (received when it subscribed, late on a loaded machine) are in a written one.
        wait_for(lambda: set(LATCHED_TOPICS) <= flushed_topics(bag_dir), 120,
                 'the latched topics in the first split')
        kill_and_wait_for_return(proc, run_dir, 'recorder_node')
        text = finish(proc, out)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, text
    assert 'run.sh: recorder_node died (exit code -9); restarting it' in text
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['episodes'] == RECORDER_EPISODES
    (bag,) = list(bag_dir.iterdir())
    metadata = read_metadata(bag)
    names = [f.path for f in metadata.files]
    assert names == [f'{bag.name}_0.mcap', f'{bag.name}_1.mcap'], names
    assert (bag / f'{bag.name}_0.mcap.damaged').exists()   # the killed recorder's original
    recorded = {}
    for message in BagReader(bag).messages():
        recorded[message.topic] = recorded.get(message.topic, 0) + 1
    stored = {t.name: t.message_count for t in metadata.topics if t.message_count}
    # The new recorder's latched subscriptions get the map and the task delivered again, so
    # the second split starts with them too (as repeat_transient_local would write them);
    # read as one series, the bag yields each such copy once (the same publish time and bytes).
    for topic in LATCHED_TOPICS:
        assert stored[topic] == 2 and recorded[topic] == 1, topic
        stored[topic] = 1
    assert recorded == stored
    assert sum(f.message_count for f in metadata.files) == metadata.message_count
    # Both splits hold steps, the new one after the old; what the killed recorder had not
    # flushed (at most one chunk_interval) and what was published while no recorder ran are
    # missing (the steps it logged go on in the second split).
    first, second = metadata.files
    assert first.message_count > 0 and second.message_count > 0
    assert second.starting_time_ns >= first.starting_time_ns + first.duration_ns
    assert 0 < recorded['/odom'] <= summary['env_steps'] + RECORDER_EPISODES + 2
    log = (run_dir / 'logs' / 'recorder_node.log').read_text(errors='replace')
    assert 'continuing' in log and 'new split follows' in log
    assert_no_survivors(run_dir)
