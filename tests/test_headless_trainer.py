"""sapientino_train.headless_trainer and sapientino_train.evaluation: the fast path without ROS."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from automaton_monitor.task import Task
from crm_agent.checkpoint import load_checkpoint
from crm_agent.dqn import DQNConfig
from sapientino_contract.features import Extent, odometry_features
from sapientino_train.evaluation import EVAL_SEED, evaluate, evaluation_starts
from sapientino_train.headless_trainer import HeadlessTrainer, TrainerOptions, train
from sapientino_contract.dynamics import Dynamics, RobotState, start_event, step, to_ros
from sapientino_contract.maps import load_map

torch.set_num_threads(1)

TINY = DQNConfig(hidden=16, batch_size=16, learning_starts=20, buffer_size=5000)


def scripted_policy(obs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Deterministic, state-dependent, not trivially constant."""
    key = np.floor((obs[:, 0] * 3.1 + obs[:, 1] * 1.7 + obs[:, 3] + u) * 4.0)
    return (key.astype(np.int64) % 5 + 5) % 5


def test_vectorised_evaluation_matches_scalar_episodes():
    grid, task, dyn = load_map('map2_easy'), Task.from_task_string('blue,green'), Dynamics()
    result = evaluate(scripted_policy, grid, task, dyn, n_random=12, max_steps=60)
    x, y, theta = evaluation_starts(grid, dyn, 12)
    extent = Extent(grid.cols, grid.rows, dyn.v_max)
    successes, lengths = [], []
    for i in range(13):
        state = RobotState(x[i], y[i], theta[i], 0.0)
        outcome = task.step(task.initial, start_event(grid, state))
        u, length, ok = outcome.u_next, 0, outcome.success
        while not outcome.terminal and length < 60:
            features = odometry_features(*to_ros(grid, state), state.v, extent)
            action = int(scripted_policy(features[None], np.array([u]))[0])
            state, event = step(grid, dyn, state, action)
            outcome = task.step(u, event)
            u, length, ok = outcome.u_next, length + 1, outcome.success
        successes.append(ok)
        lengths.append(length)
    assert result.episodes == 13
    assert result.fixed_start_success == successes[0]
    assert result.fixed_start_length == lengths[0]
    assert result.success_rate == pytest.approx(np.mean(successes))
    assert result.mean_length == pytest.approx(np.mean(lengths))


def test_evaluation_starts_are_fixed_free_and_uncoloured():
    grid, dyn = load_map('map3_hard'), Dynamics()
    x, y, theta = evaluation_starts(grid, dyn, 100, EVAL_SEED)
    again = evaluation_starts(grid, dyn, 100, EVAL_SEED)
    assert all(np.array_equal(a, b) for a, b in zip((x, y, theta), again))
    assert (x[0], y[0], theta[0]) == (2.0, 2.0, 90.0)
    for col, row in zip(x.astype(int), y.astype(int)):
        assert not grid.is_blocked(col, row) and grid.colour_at(col, row) is None
    assert set(np.unique(theta[1:] % 30)) == {0.0}


def test_standing_still_never_succeeds():
    grid, task = load_map('map1_easy'), Task.from_task_string('blue')
    result = evaluate(lambda o, u: np.full(len(u), 4), grid, task, n_random=5, max_steps=20)
    assert result.success_rate == 0.0 and result.mean_length == 20.0 and not result.solved


def test_training_run_writes_everything_and_counts_episodes_exactly(tmp_path):
    options = TrainerOptions(map='map1_easy', episodes=7, robots=3, max_episode_steps=40,
                             eval_every=3, eval_starts=5, run_dir=str(tmp_path), seed=2,
                             save_buffer=True, quiet=True)
    result = train(options, TINY)
    assert result.episodes == 7
    episodes = list(csv.DictReader((tmp_path / 'episodes.csv').open()))
    assert [int(r['episode']) for r in episodes] == list(range(1, 8))
    assert result.env_steps == sum(int(r['length']) for r in episodes)
    evaluations = list(csv.DictReader((tmp_path / 'evaluations.csv').open()))
    assert [int(r['episode']) for r in evaluations] == [3, 6, 7]
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['episodes'] == 7 and summary['task'] == 'blue'
    assert list((tmp_path / 'tensorboard').iterdir())
    assert (tmp_path / 'learning_curve.png').stat().st_size > 1000
    last = load_checkpoint(result.last_checkpoint)
    assert last.learner.env_steps == result.env_steps
    assert last.extent == Extent(8, 4, 0.4) and last.map_name == 'map1_easy'
    # CRM on: one experience per decision state (blue: 2 states, 1 decision state... or more).
    task = Task.from_description(last.dfa_description)
    decision = int((~task.is_terminal_state).sum())
    assert len(last.learner.buffer) == result.env_steps * decision
    assert load_checkpoint(result.best_checkpoint).learner.updates <= result.updates


def test_crm_off_stores_one_experience_per_step(tmp_path):
    result = train(TrainerOptions(map='map2_easy', episodes=2, robots=2, max_episode_steps=30,
                                  eval_every=0, eval_starts=2, crm=False, run_dir=str(tmp_path),
                                  save_buffer=True, quiet=True, tensorboard=False), TINY)
    assert len(load_checkpoint(result.last_checkpoint).learner.buffer) == result.env_steps


def test_same_seed_same_run(tmp_path):
    options = dict(map='map1_easy', episodes=3, robots=2, max_episode_steps=30, eval_every=0,
                   eval_starts=3, quiet=True, tensorboard=False)
    a = train(TrainerOptions(**options), TINY)
    b = train(TrainerOptions(**options), TINY)
    assert (a.env_steps, a.updates, a.evaluations[-1]['mean_length']) == (
        b.env_steps, b.updates, b.evaluations[-1]['mean_length'])


def test_random_start_speed_starts_that_share_of_episodes_moving():
    def starts(**options):
        trainer = HeadlessTrainer(TrainerOptions(map='map3_hard', quiet=True, tensorboard=False,
                                                 **options), TINY)
        return [trainer.next_start() for _ in range(600)]

    at_rest, half = starts(), starts(random_start_speed=0.5)
    assert {speed for *_, speed in at_rest} == {0.0}
    # the start cells and headings do not change (the speeds come from a stream of their own)
    assert [(x[0], y[0], t[0]) for x, y, t, _ in at_rest] == \
        [(x[0], y[0], t[0]) for x, y, t, _ in half]
    speeds = [speed for *_, speed in half]
    assert 0.4 < np.mean([s > 0 for s in speeds]) < 0.6
    assert set(speeds) == {0.0, 0.1, 0.2, 0.3, 0.4}
    assert {speed for *_, speed in starts(random_start_speed=1.0)} == {0.1, 0.2, 0.3, 0.4}
    # the fixed start is the seed's: at rest whatever the share
    assert {speed for *_, speed in starts(random_start=False, random_start_speed=1.0)} == {0.0}
    with pytest.raises(ValueError, match='random_start_speed'):
        starts(random_start_speed=1.5)


def test_later_starts_begin_that_share_of_episodes_in_a_later_dfa_state():
    from sapientino_train.headless_trainer import later_states

    def starts(**options):
        trainer = HeadlessTrainer(TrainerOptions(map='map3_hard', quiet=True, tensorboard=False,
                                                 robots=1, episodes=10_000, **options), TINY)
        trainer.u = np.zeros(1, dtype=np.int64)
        trainer.length, trainer.ret = np.zeros(1, dtype=np.int64), np.zeros(1)
        trainer.active, trainer.started = np.zeros(1, dtype=bool), 0
        out = []
        for _ in range(400):
            trainer._start(np.array([0]))
            out.append((int(trainer.u[0]), trainer.sim.x[0], trainer.sim.y[0],
                        trainer.sim.theta_deg[0]))
        return trainer.task, out

    task, initial = starts()
    later = set(later_states(task).tolist())
    # map3_hard's task visits three colours in order: two states lie between start and goal
    assert len(later) == 2 and task.initial not in later
    assert {u for u, *_ in initial} == {task.initial}
    _, half = starts(later_starts=0.5)
    assert 0.4 < np.mean([u in later for u, *_ in half]) < 0.6
    assert {u for u, *_ in half} == later | {task.initial}     # both later states drawn
    # the start poses do not change (the later states come from a stream of their own)
    assert [pose for _, *pose in initial] == [pose for _, *pose in half]
    _, every = starts(later_starts=1.0)
    assert {u for u, *_ in every} == later
    with pytest.raises(ValueError, match='later_starts'):
        starts(later_starts=1.5)


def test_learns_map1_easy(tmp_path):
    """A real (small) learning check: one colour, random starts, a few thousand steps."""
    result = train(TrainerOptions(map='map1_easy', episodes=30, robots=8, eval_every=10,
                                  eval_starts=20, quiet=True, tensorboard=False, seed=0),
                   DQNConfig())
    assert result.best['success_rate'] >= 0.8, result.evaluations


def test_cli_smoke_and_clear_errors(tmp_path):
    run = [sys.executable, '-m', 'sapientino_train.headless_trainer']
    ok = subprocess.run(run + ['--map', 'map1_easy', '--episodes', '2', '--robots', '2',
                               '--max-episode-steps', '20', '--eval-starts', '2',
                               '--hidden', '8', '--learning-starts', '5', '--no-tensorboard',
                               '--run-dir', str(tmp_path)],
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert 'best checkpoint' in ok.stdout
    later = subprocess.run(run + ['--map', 'map2_easy', '--episodes', '4', '--robots', '2',
                                  '--max-episode-steps', '20', '--eval-starts', '2',
                                  '--hidden', '8', '--learning-starts', '5', '--no-tensorboard',
                                  '--later-starts', '0.5', '--run-dir', str(tmp_path / 'later')],
                           capture_output=True, text=True, timeout=120)
    assert later.returncode == 0, later.stderr
    stored = load_checkpoint(tmp_path / 'later' / 'checkpoints' / 'last.pt')
    assert stored.metadata['later_starts'] == 0.5



@pytest.mark.parametrize('args,message', [(['--map', 'no_such_map'], 'no_such_map'),
                                          (['--gamma', '2'], 'gamma'),
                                          (['--task', 'F(purple'], 'purple'),
                                          (['--checkpoint', 'missing.pt'], 'missing.pt'),
                                          (['--later-starts', '1.5'], 'later_starts')])
def test_bad_input_is_a_clear_error(args, message, capsys):
    from sapientino_train.headless_trainer import main

    assert main(args + ['--no-tensorboard', '--quiet']) == 2
    err = capsys.readouterr().err
    assert message in err and 'Traceback' not in err


def test_checkpoints_keep_the_map_the_robots_learned_and_the_lookahead_uses_it(tmp_path):
    from dataclasses import replace

    grid = load_map('map1_easy')
    result = train(TrainerOptions(map='map1_easy', episodes=6, robots=4, max_episode_steps=150,
                                  eval_every=0, eval_starts=3, run_dir=str(tmp_path),
                                  quiet=True, tensorboard=False, seed=1),
                   replace(TINY, lookahead=0))
    plain = load_checkpoint(result.last_checkpoint)
    model = plain.map_model
    assert model is not None and (model.walls == grid.blocked_grid).all()
    assert plain.learner.lookahead is None  # the run asked for none, the model is kept
    task = Task.from_description(plain.dfa_description)
    seen = model.symbols >= 0
    assert seen.sum() > 5  # the robots entered cells
    for row, col in zip(*np.nonzero(seen)):  # and what they learned is what the map says
        assert model.symbols[row, col] == task.symbol_index(grid.colour_at(col, row))
    looking = load_checkpoint(result.last_checkpoint, config=replace(TINY, lookahead=2))
    assert looking.learner.lookahead is not None
    assert (looking.learner.lookahead.model.symbols == model.symbols).all()
    # Greedy evaluation through the lookahead runs and is deterministic.
    act = lambda obs, u: looking.learner.act(obs, u, greedy=True)  # noqa: E731
    first = evaluate(act, grid, task, n_random=5, max_steps=60)
    assert first == evaluate(act, grid, task, n_random=5, max_steps=60)


def test_a_users_map_and_failure_task_train_with_a_shield(tmp_path):
    """``train_headless --map FILE --task`` as the README has it, on a map that is not a seed
    map with a task that forbids a colour: the checkpoint's learner carries the shield, its map
    model knows yellow from exploration, and the greedy action next to a known yellow cell is
    one of the shield's safe ones (moving on would enter it)."""
    from sapientino_contract.dynamics import Action
    from sapientino_contract.features import map_state_features
    map_file = tmp_path / 'never.txt'
    map_file.write_text('|       |\n|  yyy b|\n|       |\n')
    run = [sys.executable, '-m', 'sapientino_train.headless_trainer']
    done = subprocess.run(run + ['--map', str(map_file), '--task', 'G(!yellow) & F blue',
                                 '--episodes', '12', '--robots', '4', '--max-episode-steps',
                                 '60', '--random-start', '--eval-starts', '4', '--hidden', '8',
                                 '--learning-starts', '20', '--no-tensorboard', '--seed', '1',
                                 '--run-dir', str(tmp_path / 'run')],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    loaded = load_checkpoint(tmp_path / 'run' / 'checkpoints' / 'last.pt')
    learner, task = loaded.learner, Task.from_description(loaded.dfa_description)
    assert learner.config.shield == 3 and learner.shield is not None
    yellow = task.symbol_index('yellow')
    known = np.argwhere(loaded.map_model.symbols == yellow)
    assert len(known), 'exploration never entered yellow'
    row, col = known[0]
    # one cell west of the known yellow cell, heading east at top speed: after FORWARD no
    # continuation keeps out of it
    obs = map_state_features(np.array([col - 1.0]), np.array([float(row)]), np.array([0.0]),
                             np.array([0.4]), loaded.extent).astype(np.float32)
    u = np.array([task.initial])
    safe = learner.safe_actions(obs, u)
    assert safe is not None and not safe[0, Action.FORWARD]
    assert safe[0, learner.act(obs, u, greedy=True)[0]]
