"""Resuming into a run folder: the run log appends, and train_headless --checkpoint resumes with
the checkpoint's own settings on the same DFA (the whole automaton, not its size)."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest
import torch

from crm_agent.checkpoint import load_checkpoint
from crm_agent.dqn import DQNConfig
from sapientino_train.headless_trainer import TrainerOptions, train
from crm_agent.run_log import RunLog, RunLogError

torch.set_num_threads(1)

TINY = DQNConfig(hidden=16, buffer_size=5000, learning_starts=10, batch_size=16)


def _row(episode: int) -> dict:
    return {'episode': episode, 'robot': '', 'env_steps': 10 * episode, 'updates': episode,
            'length': 10, 'return': -0.1, 'success': False, 'epsilon': 0.5, 'greedy': False,
            'wall_s': 0.1}


def test_run_log_appends_to_an_existing_run_folder(tmp_path):
    log = RunLog(tmp_path, tensorboard=False)
    log.episode(_row(1))
    log.episode(_row(2))
    log.close()
    again = RunLog(tmp_path, tensorboard=False)
    again.episode(_row(3))
    again.close()
    lines = (tmp_path / 'episodes.csv').read_text().splitlines()
    assert lines[0].startswith('episode,robot,env_steps')
    assert sum(line.startswith('episode,') for line in lines) == 1, lines
    assert [r['episode'] for r in csv.DictReader(lines)] == ['1', '2', '3']
    # evaluations.csv: still one header after two opens
    assert (tmp_path / 'evaluations.csv').read_text().count('episode,env_steps') == 1


def test_run_log_refuses_a_csv_with_another_header(tmp_path):
    (tmp_path / 'episodes.csv').write_text('a,b\n1,2\n')
    with pytest.raises(RunLogError, match='episodes.csv'):
        RunLog(tmp_path, tensorboard=False)
    assert (tmp_path / 'episodes.csv').read_text() == 'a,b\n1,2\n'


def _first_run(tmp_path, task='blue,green'):
    return train(TrainerOptions(map='map2_easy', task=task, episodes=2, robots=2,
                                max_episode_steps=30, eval_every=0, eval_starts=2,
                                run_dir=str(tmp_path / 'first'), tensorboard=False, quiet=True),
                 TINY)


def test_headless_resume_uses_the_checkpoints_settings_not_the_flags(tmp_path):
    first = _first_run(tmp_path)
    # The command line's defaults (hidden 64, a large buffer) differ from the checkpoint's;
    # resuming keeps the stored ones (before, this failed as 'inconsistent contents').
    proc = subprocess.run(
        [sys.executable, '-m', 'sapientino_train.headless_trainer', '--map', 'map2_easy',
         '--task', 'blue,green', '--episodes', '2', '--robots', '2',
         '--max-episode-steps', '30', '--eval-every', '0', '--eval-starts', '2',
         '--checkpoint', first.last_checkpoint, '--run-dir', str(tmp_path / 'second'),
         '--no-tensorboard', '--quiet'], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    before = load_checkpoint(first.last_checkpoint).learner
    after = load_checkpoint(tmp_path / 'second' / 'checkpoints' / 'last.pt').learner
    assert after.config.hidden == 16 and after.config.buffer_size == 5000
    assert after.config == before.config
    assert after.episodes == before.episodes + 2
    assert after.env_steps > before.env_steps


def test_headless_resume_refuses_another_dfa_of_the_same_size(tmp_path):
    first = _first_run(tmp_path)
    with pytest.raises(ValueError, match="trained on task .*not on 'blue,red'"):
        train(TrainerOptions(map='map3_easy', task='blue,red', episodes=1,
                             checkpoint=first.last_checkpoint, tensorboard=False, quiet=True))
