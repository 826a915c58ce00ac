"""The ceiling of every value by the map model (crm_agent.value_ceiling, ``value_ceiling``)."""

import numpy as np
import pytest

from automaton_monitor.task import Task
from crm_agent.dqn import DQNConfig, td_target
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead
from crm_agent.replay_buffer import Transitions
from crm_agent.return_bounds import return_bounds
from crm_agent.value_ceiling import ValueCeiling
from sapientino_contract.dynamics import RobotState
from sapientino_contract.features import OBS_DIM, Extent, map_state_features
from sapientino_contract.maps import parse_map
from sapientino_contract.vector_sim import VectorSim
from sapientino_sim.planner import plan
# 9 x 5, a wall and a row of yellow with blue at its end; never yellow, blue then red
from test_map_prior import EXTENT, GAMMA, MAP, task  # noqa: F401

# 12 x 6: walls to go around, four colours in sequence
MAZE = parse_map('|          g |\n| ####  ###  |\n|    #    #  |\n| r  # b  #  |\n'
                 '|    ####    |\n|y           |\n')
SEQUENCE = 'blue,red,yellow,green'


def ceiling_of(grid, task, seen=True):
    model = MapModel.from_grid(grid, task if seen else None)
    return model, ValueCeiling(model, task.next_state, task.reward, task.terminal,
                               Extent(grid.cols, grid.rows), GAMMA)


def returns_to_go(grid, task, start: RobotState):
    """(obs, DFA state, discounted return from there) at every state of the planner's shortest
    path from ``start`` to the goal, stepped through the simulator's dynamics."""
    result = plan(grid, task, start, resolution=0.1)
    assert result.steps, 'the planner found no path'
    extent = Extent(grid.cols, grid.rows)
    symbol_of = np.append(task.symbol_index_for_colours(grid.colour_names), 0)
    sim = VectorSim(grid, None, 1)
    code = sim.reset([0], start.x, start.y, start.theta_deg)[0]
    u = int(task.next_state[task.initial, symbol_of[code]])
    visited, rewards, success = [], [], False
    for action in result.actions:
        visited.append((map_state_features(sim.x, sim.y, sim.theta_deg, sim.v, extent)[0], u))
        symbol = symbol_of[sim.step(np.array([int(action)]))[0]]
        rewards.append(task.reward[u, symbol])
        success = bool(task.success[u, symbol])
        u = int(task.next_state[u, symbol])
    assert success, 'the plan did not reach the goal'
    togo, out = 0.0, []
    for (obs, state), reward in zip(reversed(visited), reversed(rewards)):
        togo = reward + GAMMA * togo
        out.append((obs, state, togo))
    return out[::-1]


@pytest.mark.parametrize('which', ['never', 'sequence'])
def test_no_return_of_a_shortest_path_is_above_it(task, which):
    """With every colour seen, the discounted return of the planner's shortest path from each
    of its states (from the fixed start and from random starts) is at most the ceiling there,
    and the ceiling is not loose: within 0.25 of it at the start."""
    grid, tasks = (MAP, task) if which == 'never' else (MAZE, Task.from_task_string(SEQUENCE))
    _, ceiling = ceiling_of(grid, tasks)
    rng = np.random.default_rng(1)
    free = [c for c in grid.free_cells() if grid.colour_at(*c) is None]
    starts = [RobotState(*map(float, grid.initial_cell))] + [
        RobotState(float(c), float(r), 30.0 * rng.integers(0, 12))
        for c, r in (free[i] for i in rng.choice(len(free), 4, replace=False))]
    for start in starts:
        path = returns_to_go(grid, tasks, start)
        obs = np.array([o for o, _, _ in path])
        u = np.array([s for _, s, _ in path])
        togo = np.array([g for _, _, g in path])
        above = ceiling.values(obs, u) - togo
        assert above.min() >= 0.0, (start, above.min())
        assert above[0] < 0.25, (start, above[0])


def test_until_the_next_colour_is_seen_it_is_the_value_of_staying(task):
    model, ceiling = ceiling_of(MAP, task, seen=False)
    stay = task.reward[:, 0] / (1 - GAMMA)
    np.testing.assert_allclose(ceiling.table(), np.broadcast_to(
        stay[:, None, None], ceiling.table().shape), rtol=1e-9)
    blue = task.symbol_index('blue')
    model.observe(np.array([8.0]), np.array([1.0]), np.array([8.0]), np.array([2.0]), blue)
    table = ceiling.table()
    # blue seen, red not: the task pays only at the goal, so nothing is above staying yet
    np.testing.assert_allclose(table[task.initial], stay[task.initial], atol=1e-6)
    red = task.symbol_index('red')
    model.observe(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([1.0]), red)
    table = ceiling.table()
    u0 = task.initial
    assert table[u0, 1, 8] > stay[u0] + 0.1
    # it falls with the distance to blue (and the way around the yellow row)
    assert table[u0, 1, 8] > table[u0, 1, 6] > table[u0, 1, 3]
    assert ceiling.recomputed == 3
    # an uncoloured cell entered: the model moves, the colours seen do not
    model.observe(np.array([0.0]), np.array([0.0]), np.array([1.0]), np.array([0.0]), 0)
    ceiling.table()
    assert ceiling.recomputed == 3


def test_it_is_below_the_return_bounds_of_the_task(task):
    _, ceiling = ceiling_of(MAP, task)
    bounds = return_bounds(task.to_description(), GAMMA)
    free = ~MAP.blocked_grid
    for u in range(task.n_states):
        assert (ceiling.table()[u][free] <= bounds.high[u] + 1e-6).all(), u


def test_the_target_bootstraps_at_most_the_ceiling():
    config = DQNConfig(hidden=4, advantage_learning=0.0, idle_penalty=0.0, double_dqn=False)
    batch = Transitions(obs=np.zeros((3, OBS_DIM), np.float32), dfa_state=np.zeros(3, np.int64),
                        action=np.zeros(3, np.int64), reward=np.full(3, -0.01, np.float32),
                        next_obs=np.ones((3, OBS_DIM), np.float32),
                        next_dfa_state=np.zeros(3, np.int64),
                        terminal=np.array([0.0, 0.0, 1.0], np.float32))
    values = lambda obs, u: np.full((obs.shape[0], 5), 0.5, np.float32)   # noqa: E731
    ceiling = np.array([0.2, 0.9, -1.0], np.float32)
    target = td_target(values, values, batch, config, ceiling=ceiling)
    np.testing.assert_allclose(target, [-0.01 + config.gamma * 0.2,
                                        -0.01 + config.gamma * 0.5, -0.01], rtol=1e-6)


def test_the_learner_clips_with_it_only_when_asked_and_both_paths_agree(task):
    """``value_ceiling`` attaches the ceiling with the map model (not otherwise, nor for a run
    stored before the field); the numpy and torch updates give the same weights with it, and
    not those they give without it on data whose values it binds."""
    model = MapModel.from_grid(MAP, task)
    rng = np.random.default_rng(3)
    n = 300
    cells = np.array(MAP.free_cells(), dtype=np.float64)[rng.integers(0, 36, n)]
    obs = map_state_features(cells[:, 0], cells[:, 1], rng.integers(0, 12, n) * 30.0,
                             np.zeros(n), EXTENT).astype(np.float32)
    # rewards that promise far more than the task pays: the ceiling binds
    data = Transitions(obs=obs, dfa_state=rng.integers(0, 2, n), action=rng.integers(0, 5, n),
                       reward=np.full(n, 0.5, np.float32), next_obs=np.roll(obs, 1, 0),
                       next_dfa_state=rng.integers(0, 2, n), terminal=np.zeros(n, np.float32))

    def trained(ceiling: bool, fast: bool, updates: int):
        config = DQNConfig(hidden=8, learning_starts=0, batch_size=32, value_ceiling=ceiling,
                           bound_bootstrap=False, learning_rate=2e-2, tau=0.2)
        learner = Learner(OBS_DIM, task.n_states, config, seed=0)
        if not fast:
            learner.fast, learner._policy_flat = None, None
        attach_lookahead(learner, model, task, EXTENT)
        assert (learner.ceiling is not None) is ceiling
        learner.store(data, n)
        learner.train(updates)
        return learner.q_values(obs[:20], data.dfa_state[:20])

    np.testing.assert_allclose(trained(True, True, 20), trained(True, False, 20), rtol=0,
                               atol=1e-4)
    assert trained(True, True, 60).mean() < trained(False, True, 60).mean() - 1.0
    assert DQNConfig().value_ceiling is True                 # the default since 2026-12-25
    assert DQNConfig.from_stored({'hidden': 8}).value_ceiling is False


def test_train_headless_with_the_value_ceiling(tmp_path):
    """``train_headless --map FILE --task ...`` (a user's map, the defaults): the run trains
    and its checkpoint keeps the ceiling; the loaded learner has it; ``--no-value-ceiling``
    trains without."""
    from test_action_prior import train_headless_on_a_users_map

    loaded = train_headless_on_a_users_map(tmp_path)
    assert loaded.learner.config.value_ceiling
    assert isinstance(loaded.learner.ceiling, ValueCeiling)
    plain = train_headless_on_a_users_map(tmp_path, '--no-value-ceiling')
    assert not plain.learner.config.value_ceiling and plain.learner.ceiling is None
