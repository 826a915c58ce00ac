"""Greedy actions with a lookahead through a model of the robot and its map (crm_agent.lookahead)."""

import itertools
import math

import numpy as np
import pytest

from automaton_monitor.task import Task
from crm_agent.dqn import DQNConfig
from crm_agent.lookahead import (NO_EVENT, UNSEEN, Lookahead, MapModel, attach_lookahead,
                                 symbol_of_table, walls_from_occupancy)
from sapientino_contract.dynamics import Dynamics, RobotState, step
from sapientino_contract.features import Extent, map_state_features
from sapientino_contract.maps import load_map


def true_model(grid, task):
    """A model that has entered every cell: the map's walls and each cell's task symbol."""
    return MapModel.from_grid(grid, task)


def linear_values(seed, n_states):
    """A fixed random 'network': Q = features @ W[u] (smooth, different per DFA state)."""
    weights = np.random.default_rng(seed).normal(size=(n_states, 6, 5))

    def values(obs, u):
        return np.einsum('bi,bia->ba', obs.astype(np.float64), weights[u])
    return values


def scalar_choice(grid, dyn, task, extent, values, state, u, horizon, margin, gamma, idle):
    """The lookahead's choice computed one sequence at a time with the scalar dynamics."""
    def features(s):
        return map_state_features(np.array([s.x]), np.array([s.y]), np.array([s.theta_deg]),
                                  np.array([s.v]), extent)

    q_now = values(features(state), np.array([u]))[0]
    best, best_action = -math.inf, None
    for seq in itertools.product(range(5), repeat=horizon):
        if q_now[seq[0]] < q_now.max() - margin:
            continue
        s, uu, score, discount, done = state, u, 0.0, 1.0, False
        for action in seq:
            nxt, event = step(grid, dyn, s, action)
            result = task.step(uu, event)
            was_idle = (nxt.x, nxt.y, nxt.theta_deg, nxt.v) == (s.x, s.y, s.theta_deg, s.v)
            score += discount * (result.reward - idle * was_idle)
            s, uu, discount = nxt, result.u_next, discount * gamma
            if result.terminal:
                done = True
                break
        if not done:
            score += discount * values(features(s), np.array([uu]))[0].max()
        if score > best + 1e-9:
            best, best_action = score, seq[0]
    return best_action


@pytest.mark.parametrize('horizon,margin', [(1, 10.0), (2, 10.0), (3, 0.3)])
def test_the_choice_equals_a_scalar_search_over_every_sequence(horizon, margin):
    grid = load_map('map3_hard')
    task = Task.from_task_string('blue,red,green')
    dyn = Dynamics()
    extent = Extent(grid.cols, grid.rows, dyn.v_max)
    values = linear_values(0, task.n_states)
    look = Lookahead(true_model(grid, task), task.next_state, task.reward, task.terminal,
                     extent, horizon, margin, 0.99, 0.02, dyn)
    rng = np.random.default_rng(1)
    cells = [c for c in grid.free_cells()]
    states, us = [], []
    for _ in range(12):
        col, row = cells[rng.integers(len(cells))]
        states.append(RobotState(float(col), float(row), float(30 * rng.integers(12)),
                                 float(np.round(0.1 * rng.integers(5), 1))))
        us.append(int(rng.integers(0, 3)))
    obs = map_state_features(np.array([s.x for s in states]), np.array([s.y for s in states]),
                             np.array([s.theta_deg for s in states]),
                             np.array([s.v for s in states]), extent)
    got = look.actions(values, obs, np.array(us))
    want = [scalar_choice(grid, dyn, task, extent, values, s, u, horizon, margin, 0.99, 0.02)
            for s, u in zip(states, us)]
    assert got.tolist() == want


def test_a_margin_of_zero_keeps_the_network_s_own_choice():
    grid = load_map('map1_easy')
    task = Task.from_task_string('blue')
    extent = Extent(grid.cols, grid.rows, 0.4)
    values = linear_values(3, task.n_states)
    look = Lookahead(true_model(grid, task), task.next_state, task.reward, task.terminal,
                     extent, 3, 0.0, 0.99)
    x, y, theta = (np.array([float(c) for c, _ in grid.free_cells()[:20]]),
                   np.array([float(r) for _, r in grid.free_cells()[:20]]), np.zeros(20))
    obs = map_state_features(x, y, theta, np.full(20, 0.2), extent)
    u = np.zeros(20, dtype=np.int64)
    assert look.actions(values, obs, u).tolist() == values(obs, u).argmax(axis=1).tolist()


def test_the_model_learns_what_entering_a_cell_gives_and_nothing_else():
    model = MapModel(np.zeros((3, 4), dtype=bool))
    assert (model.symbols == UNSEEN).all()
    # robot 0 enters (2, 1) with symbol 2; robot 1 stays in its cell (0, 0) with an event that
    # cannot be the cell's; robot 2 enters (3, 2) with no event.
    changed = model.observe([2.0, 0.0, 2.4], [1.6, 0.0, 2.0], [2.0, 0.3, 3.0], [1.4, 0.1, 2.0],
                            [2, 1, 0])
    assert changed == 2 and model.version == 1
    assert model.symbols[1, 2] == 2 and model.symbols[2, 3] == NO_EVENT
    assert model.symbols[0, 0] == UNSEEN
    assert model.event_codes()[1, 2] == 2 and model.event_codes()[2, 3] == -1
    assert model.observe([2.0], [1.6], [2.0], [1.4], [2]) == 0 and model.version == 1
    back = MapModel.from_dict(model.to_dict())
    assert (back.symbols == model.symbols).all() and (back.walls == model.walls).all()


def test_bad_models_and_settings_are_refused_by_name():
    with pytest.raises(ValueError, match='walls'):
        MapModel.from_dict({'walls': ['#.', '#'], 'symbols': [[0, 0], [0]]})
    with pytest.raises(ValueError, match='symbols have shape'):
        MapModel(np.zeros((2, 2), dtype=bool), np.zeros((3, 2), dtype=np.int64))
    task = Task.from_task_string('blue')
    model = MapModel(np.zeros((2, 2), dtype=bool))
    with pytest.raises(ValueError, match='extent'):
        Lookahead(model, task.next_state, task.reward, task.terminal, Extent(3, 2), 2, 0.1, 0.99)
    with pytest.raises(ValueError, match='horizon'):
        Lookahead(model, task.next_state, task.reward, task.terminal, Extent(2, 2), 0, 0.1, 0.99)
    with pytest.raises(ValueError, match='lookahead'):
        DQNConfig(lookahead=-1).validate()


def test_attach_follows_the_config():
    from crm_agent.learner import Learner

    grid = load_map('map1_easy')
    task = Task.from_task_string('blue')
    extent = Extent(grid.cols, grid.rows, 0.4)
    model = MapModel.from_grid(grid)
    plain = Learner(6, task.n_states, DQNConfig(lookahead=0), 0)
    assert attach_lookahead(plain, model, task, extent) is None and plain.lookahead is None
    looking = Learner(6, task.n_states, DQNConfig(lookahead=2), 0)
    assert attach_lookahead(looking, model, task, extent) is looking.lookahead
    assert looking.lookahead.horizon == 2
    calls = []
    real = looking.lookahead.actions
    looking.lookahead.actions = lambda *a: calls.append(1) or real(*a)
    obs = map_state_features(np.array([2.0]), np.array([2.0]), np.array([90.0]), np.zeros(1),
                             extent)
    looking.act(obs, np.zeros(1, dtype=np.int64), greedy=True)
    looking.act(obs, np.zeros(1, dtype=np.int64))  # training actions do not look ahead
    assert calls == [1]


def test_the_symbol_of_a_monitor_table_is_recovered_for_every_colour():
    from crm_agent.crm import decision_states

    task = Task.from_task_string('blue,red,green')
    description = task.to_description()
    decision = decision_states(task.n_states, description['accepting'], description['failure'])
    for colour in (None, 'blue', 'red', 'green', 'yellow'):
        table = np.array([[r.u_next, r.reward, r.terminal, r.success]
                          for r in task.counterfactual(colour)], dtype=np.float64)
        symbol = symbol_of_table(table, task.next_state, task.reward, decision)
        # the recovered symbol acts like the colour's in every state
        want = task.symbol_index(colour)
        assert (task.next_state[:, symbol] == task.next_state[:, want]).all(), colour
    other = np.zeros((task.n_states, 4))
    other[:, 0] = 99
    assert symbol_of_table(other, task.next_state, task.reward, decision) is None


def test_walls_from_an_occupancy_grid_put_the_bottom_row_last():
    data = [0, 100, 0,   # bottom row (row 1 of the map)
            -1, 0, 100]  # top row (row 0)
    walls = walls_from_occupancy(3, 2, data)
    assert walls.tolist() == [[False, False, True], [False, True, False]]


def test_runs_stored_before_the_lookahead_existed_stay_plain_greedy():
    stored = DQNConfig().to_dict()
    del stored['lookahead']
    assert DQNConfig.from_stored(stored).lookahead == 0
    assert DQNConfig().lookahead == 3
