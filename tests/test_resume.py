"""./run.sh --resume RUN_DIR: a run whose agent was killed (SIGKILL) continues from its last
checkpoint, the learner exactly as stored, the history up to it, the bag in a new split."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess

import numpy as np
import pytest

from test_respawn import episodes_logged, finish, node_pid
from test_run_sh import ROOT, assert_no_survivors, wait_for

EPISODES, EVERY = 12, 3
FLAGS = ['--episodes', str(EPISODES), '--max-episode-steps', '30',
         '--agent-param', f'checkpoint_every:={EVERY}', '--agent-param', 'eval_every:=0',
         '--agent-param', 'hidden:=16', '--agent-param', 'learning_starts:=50']


def run_sh(tmp_path, name, *argv) -> tuple[subprocess.Popen, object]:
    out = tmp_path / f'{name}.out'
    with open(out, 'w') as handle:
        proc = subprocess.Popen([str(ROOT / 'run.sh'), *argv], cwd=ROOT, stdout=handle,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
    return proc, out


def test_resume_after_the_agent_was_killed_continues_from_the_checkpoint(tmp_path):
    from crm_agent.checkpoint import load_checkpoint, state_digest
    from crm_agent.replay_buffer import Transitions
    from sapientino_bag.metadata import read_metadata

    run_dir, bag_dir = tmp_path / 'run', tmp_path / 'bags'
    proc, out = run_sh(tmp_path, 'first', '--run-dir', str(run_dir), '--bag-dir', str(bag_dir),
                       *FLAGS)
    try:
        wait_for(lambda: episodes_logged(run_dir) >= 2 * EVERY + 1 or proc.poll() is not None,
                 300, 'two checkpoints')
        assert proc.poll() is None, out.read_text()
        os.kill(node_pid(run_dir, 'agent_node'), signal.SIGKILL)
        text = finish(proc, out, timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1 and 'agent_node exited with code -9' in text, text
    assert not (run_dir / 'summary.json').exists()
    saved = shutil.copy(run_dir / 'checkpoints' / 'last.pt', tmp_path / 'saved.pt')
    stored = load_checkpoint(saved)
    done = stored.learner.episodes
    assert done % EVERY == 0 and EVERY <= done < EPISODES
    lost = episodes_logged(run_dir) - done
    assert 0 < lost <= EVERY + 1        # at most checkpoint_every episodes (+ the one under way)

    proc, out = run_sh(tmp_path, 'resumed', '--resume', str(run_dir))
    text = finish(proc, out, timeout=300)
    assert proc.returncode == 0, text
    learner = stored.learner
    assert (f'training episodes done, {learner.env_steps} env steps, {learner.updates} updates, '
            f'replay buffer {len(learner.buffer)}, state digest {state_digest(learner)}') in text
    assert f'resumed from {run_dir / "checkpoints" / "last.pt"}: {done} training' in text

    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['episodes'] == EPISODES and summary['interrupted'] is False
    final = load_checkpoint(run_dir / 'checkpoints' / 'last.pt').learner
    assert final.episodes == EPISODES and final.env_steps > learner.env_steps
    assert final.updates > learner.updates
    # The replay buffer continued: what was stored comes first, unchanged.
    before, after = learner.buffer.state_dict(), final.buffer.state_dict()
    n = before['size']
    assert after['size'] > n
    for name in Transitions._fields:
        np.testing.assert_array_equal(after[name][:n].numpy(), before[name].numpy())
    # The history tells one run: every training episode once, the lost ones run again.
    rows = list(csv.DictReader((run_dir / 'episodes.csv').open()))
    assert [int(r['episode']) for r in rows if r['greedy'] == '0'] == list(
        range(1, EPISODES + 1))
    # The recording continues in a new split of the same bag.
    (bag,) = list(bag_dir.iterdir())
    files = [f.path for f in read_metadata(bag).files]
    assert files == [f'{bag.name}_0.mcap', f'{bag.name}_1.mcap'], files
    launch = json.loads((run_dir / 'launch.json').read_text())
    assert launch['resumes'] == 1
    assert_no_survivors(run_dir)


@pytest.mark.parametrize('prepare, message', [
    (lambda d: None, 'no launch.json there'),
    (lambda d: (d / 'launch.json').write_text('{}'), 'no checkpoint'),
])
def test_resume_without_a_run_or_a_checkpoint_is_a_named_error(tmp_path, prepare, message):
    run_dir = tmp_path / 'run'
    run_dir.mkdir()
    prepare(run_dir)
    proc = subprocess.run([str(ROOT / 'run.sh'), '--resume', str(run_dir)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and message in proc.stderr and str(run_dir) in proc.stderr
