"""The value prior from the map model (crm_agent.map_prior)."""

import numpy as np
import pytest

from automaton_monitor.task import Task
from crm_agent.action_prior import ActionPrior
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead
from crm_agent.map_prior import MapPrior
from sapientino_contract.features import OBS_DIM, Extent, map_state_features
from sapientino_contract.maps import parse_map

# 9 x 5, a wall and a row of yellow with blue at its end (gen03's task on it)
MAP = parse_map('|         |\n|r   #    |\n|    yyyyb|\n|         |\n|         |\n')
NEVER = 'G(!yellow) & F(blue & X F red)'
EXTENT = Extent(MAP.cols, MAP.rows)
GAMMA = 0.99


@pytest.fixture(scope='module')
def task():
    return Task.from_task_string(NEVER)


def reference_values(grid, task, symbols, gamma=GAMMA, v_max=EXTENT.v_max):
    """The cell plan's values one (state, cell) at a time, Gauss-Seidel sweeps to a fixpoint:
    staying put forever pays the living cost at every step; a cell move of k = 1 / v_max steps
    pays it for k - 1 steps and then the entering step's reward."""
    k = 1 / v_max
    cell_discount = gamma ** k
    stay = [task.reward[u, 0] / (1 - gamma) for u in range(task.n_states)]
    value = {}
    cells = [(c, r) for r in range(grid.rows) for c in range(grid.cols)
             if not grid.blocked_grid[r][c]]
    for _ in range(10_000):
        change = 0.0
        for u in range(task.n_states):
            for col, row in cells:
                best = stay[u]
                for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    c2, r2 = col + dc, row + dr
                    if (c2, r2) not in cells:
                        continue
                    sym = symbols[r2][c2]
                    u2 = int(task.next_state[u, sym])
                    go_on = not task.terminal[u, sym]
                    entry = (task.reward[u, 0] * (1 - gamma ** (k - 1)) / (1 - gamma)
                             + gamma ** (k - 1) * task.reward[u, sym])
                    best = max(best, entry
                               + cell_discount * go_on * value.get((u2, c2, r2), stay[u2]))
                change = max(change, abs(best - value.get((u, col, row), stay[u])))
                value[(u, col, row)] = best
        if change < 1e-12:
            return value
    raise AssertionError('the reference did not converge')


def test_the_prior_is_the_cell_plan_of_the_colours_seen(task):
    model = MapModel.from_grid(MAP)
    prior = MapPrior(model, task.next_state, task.reward, task.terminal, EXTENT, GAMMA, 0.5)
    stay = 0.5 * task.reward[:, 0] / (1 - GAMMA)
    # nothing seen: no colour, only the value of staying, the same in every cell
    np.testing.assert_allclose(prior.table(), np.broadcast_to(
        stay[:, None, None], prior.table().shape), rtol=1e-6)
    truth = MapModel.from_grid(MAP, task)
    model.symbols[...] = np.maximum(truth.symbols, 0)
    model.version += 1
    table = prior.table()
    cell_discount = GAMMA ** (1 / EXTENT.v_max)
    want = reference_values(MAP, task, model.symbols)
    for (u, col, row), v in want.items():
        assert table[u, row, col] == pytest.approx(0.5 * v, abs=1e-5), (u, col, row)
    np.testing.assert_allclose(table[:, MAP.blocked_grid],
                               np.repeat(stay[:, None], MAP.blocked_grid.sum(), 1), rtol=1e-6)
    # From the start state the value falls with the walking distance to blue around the
    # yellow row (the direct way down is a failure state)...
    u0 = task.initial
    assert table[u0, 1, 8] > table[u0, 1, 7] > table[u0, 1, 6]
    assert table[u0, 3, 4] < table[u0, 3, 7]
    # ... and entering yellow earns nothing: above it, the best move is along the row.
    k = 1 / EXTENT.v_max
    move = task.reward[u0, 0] * (1 - GAMMA ** (k - 1)) / (1 - GAMMA) + GAMMA ** (k - 1) * \
        task.reward[u0, 0]
    assert table[u0, 1, 5] == pytest.approx(
        cell_discount * table[u0, 1, 6] + 0.5 * move, abs=1e-5)


def test_a_far_colour_still_guides_where_every_path_costs_more_than_it_pays():
    """A corridor of 40 cells with blue at its end: the value rises towards blue all along
    it, not only within the ten-odd cells from which blue pays more than the steps cost
    (valuing staying at 0 left the rest flat at 0: docs/experiments.md, 2026-12-24)."""
    corridor = parse_map('|' + ' ' * 40 + '|\n|' + ' ' * 39 + 'b|\n|' + ' ' * 40 + '|\n')
    task = Task.from_task_string('blue')
    model = MapModel.from_grid(corridor, task)
    prior = MapPrior(model, task.next_state, task.reward, task.terminal,
                     Extent(corridor.cols, corridor.rows), GAMMA)
    row = prior.table()[task.initial, 1, :39]
    assert task.reward[task.initial, 0] < 0          # the task charges every step
    assert (np.diff(row) > 0).all()
    assert row[0] < 0 < row[-1]


def test_the_first_rule_stays_for_checkpoints_made_with_it():
    """``prior_living_cost=False`` (what a run stored before the field trained with): staying is
    worth 0 and a cell move one step's reward, so a corridor twice as long as the one above is
    flat at 0 far from blue (and so is a map with no colour seen); the learner builds its prior
    with the rule its configuration names."""
    corridor = parse_map('|' + ' ' * 80 + '|\n|' + ' ' * 79 + 'b|\n|' + ' ' * 80 + '|\n')
    task = Task.from_task_string('blue')
    model, extent = MapModel.from_grid(corridor, task), Extent(corridor.cols, corridor.rows)
    first = MapPrior(model, task.next_state, task.reward, task.terminal, extent, GAMMA,
                     living_cost=False)
    row = first.table()[task.initial, 1, :79]
    assert (row[:20] == 0).all() and row[-1] > 0
    now = MapPrior(model, task.next_state, task.reward, task.terminal, extent, GAMMA)
    assert (np.diff(now.table()[task.initial, 1, :79]) > 0).all()
    unseen = MapModel.from_grid(corridor)
    assert not MapPrior(unseen, task.next_state, task.reward, task.terminal, extent, GAMMA,
                        living_cost=False).table().any()
    assert DQNConfig.from_stored({'hidden': 8, 'map_prior': 1.0}).prior_living_cost is False
    for config, rule in ((DQNConfig(hidden=8), True),
                         (DQNConfig.from_stored({'hidden': 8, 'map_prior': 1.0}), False)):
        learner = Learner(OBS_DIM, task.n_states, config, seed=0)
        attach_lookahead(learner, model, task, extent)
        assert learner.prior.living_cost is rule
    # undiscounted, staying forever with a living cost is far below every path, and finite
    flat = MapPrior(model, task.next_state, task.reward, task.terminal, extent, 1.0)
    assert np.isfinite(flat.table()).all()
    assert flat.stay[task.initial] < flat.table()[task.initial, 1, 0] < 0


def test_it_is_solved_again_only_when_a_colour_is_seen(task):
    model = MapModel.from_grid(MAP)
    prior = MapPrior(model, task.next_state, task.reward, task.terminal, EXTENT, GAMMA)
    prior.table()
    # an empty cell entered: the model moves, the colours seen do not
    model.observe(np.array([0.0]), np.array([0.0]), np.array([1.0]), np.array([0.0]), 0)
    prior.table()
    assert prior.recomputed == 1
    blue = task.symbol_index('blue')
    model.observe(np.array([8.0]), np.array([1.0]), np.array([8.0]), np.array([2.0]), blue)
    table = prior.table()
    stay = task.reward[task.initial, 0] / (1 - GAMMA)
    # Blue seen, red not: the task pays only at the goal (its DFA shaping is potential-based),
    # so reaching blue and stopping there is worth what staying is.
    assert prior.recomputed == 2
    assert table[task.initial, 1, 8] == pytest.approx(stay, abs=1e-4)
    red = task.symbol_index('red')
    model.observe(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([1.0]), red)
    table = prior.table()
    assert prior.recomputed == 3 and table[task.initial, 1, 8] > stay + 0.1


def test_the_learner_adds_it_to_every_q_value_and_a_checkpoint_keeps_it(task, tmp_path):
    from crm_agent.checkpoint import load_checkpoint, save_checkpoint

    # the state prior (the prior per action over it: tests/test_action_prior.py)
    learner = Learner(OBS_DIM, task.n_states,
                      DQNConfig(hidden=8, map_prior=1.0, prior_actions=False), seed=0)
    model = MapModel.from_grid(MAP, task)
    attach_lookahead(learner, model, task, EXTENT)
    assert learner.prior is not None
    obs = map_state_features(np.array([0.0, 8.0]), np.array([0.0, 1.0]),
                             np.array([0.0, 270.0]), np.array([0.0, 0.4]), EXTENT)
    u = np.array([task.initial, task.initial])
    raw = learner.fast.q_values(obs, u)
    with_prior = learner.q_values(obs, u)
    np.testing.assert_allclose(with_prior - raw,
                               np.repeat(learner.prior.values(obs, u)[:, None], 5, 1),
                               atol=1e-6)
    assert (with_prior - raw)[1, 0] > (with_prior - raw)[0, 0] > 0   # nearer blue: more
    np.testing.assert_allclose(learner.policy_values(obs, u) - with_prior, 0, atol=1e-6)
    path = tmp_path / 'prior.pt'
    save_checkpoint(path, learner, task.to_description(), EXTENT, map_model=model)
    loaded = load_checkpoint(path)
    assert loaded.learner.prior is not None
    np.testing.assert_allclose(loaded.learner.q_values(obs, u), with_prior, atol=1e-6)
    # on by default; off for a run stored before it existed, and when asked
    assert DQNConfig.from_stored({}).map_prior == 0.0
    for config in (DQNConfig(hidden=8, map_prior=0.0), DQNConfig.from_stored({'hidden': 8})):
        plain = Learner(OBS_DIM, task.n_states, config, seed=0)
        attach_lookahead(plain, model, task, EXTENT)
        assert plain.prior is None
    default = Learner(OBS_DIM, task.n_states, DQNConfig(hidden=8), seed=0)
    attach_lookahead(default, model, task, EXTENT)
    assert default.prior is not None


def test_a_bad_weight_is_refused(task):
    with pytest.raises(ValueError, match='map_prior'):
        DQNConfig(map_prior=-1.0).validate()
    with pytest.raises(ValueError, match='weight'):
        MapPrior(MapModel.from_grid(MAP), task.next_state, task.reward, task.terminal,
                 EXTENT, GAMMA, 0.0)


def test_train_headless_on_a_users_map_with_the_prior(tmp_path):
    """``train_headless --map FILE --task ... --map-prior 1`` (the README's user path, on a map
    that is not a seed map): the checkpoint keeps the option, the loaded learner adds the prior
    of that map's model, which rises towards the blue cell exploration found."""
    import subprocess
    import sys

    from crm_agent.checkpoint import load_checkpoint

    map_file = tmp_path / 'corridor.txt'
    map_file.write_text('|      |\n| ###  |\n|     b|\n')
    done = subprocess.run(
        [sys.executable, '-m', 'sapientino_train.headless_trainer', '--map', str(map_file),
         '--task', 'blue', '--map-prior', '1.0', '--episodes', '12', '--robots', '4',
         '--max-episode-steps', '60', '--random-start', '--eval-starts', '4', '--hidden', '8',
         '--learning-starts', '20', '--no-tensorboard', '--seed', '1',
         '--run-dir', str(tmp_path / 'run')], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    loaded = load_checkpoint(tmp_path / 'run' / 'checkpoints' / 'last.pt')
    learner, task = loaded.learner, Task.from_description(loaded.dfa_description)
    assert learner.config.map_prior == 1.0 and learner.prior is not None
    assert learner.config.prior_living_cost and learner.prior.living_cost   # the default
    assert learner.config.prior_actions and isinstance(learner.prior, ActionPrior)  # too
    assert loaded.map_model.symbols[2, 5] == task.symbol_index('blue')
    # at rest in the top-left corner, next to blue, and between them (map coordinates)
    obs = map_state_features(np.array([0.0, 4.0, 2.0]), np.array([0.0, 2.0, 2.0]),
                             np.zeros(3), np.zeros(3), loaded.extent)
    u = np.full(3, task.initial)
    state = learner.prior.state_prior.values(obs, u)
    assert state[1] > state[2] > state[0] > 0, state
    prior = learner.prior.values(obs, u)                    # [3, 5]: one per action
    assert prior.shape == (3, 5) and (prior.max(1)[[1, 2, 0]] > 0).all(), prior
    raw = learner.fast.q_values(obs, u)
    np.testing.assert_allclose(learner.q_values(obs, u) - raw, prior, atol=1e-6)
