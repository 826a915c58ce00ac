"""crm_agent.crm: counterfactual experiences, from Task-style tables and from dfa/step rows."""

import numpy as np
import pytest

from crm_agent.crm import (CounterfactualTables, crm_from_rows, crm_from_tables,
                           decision_states)
from sapientino_contract.dfa_step import decode_dfa_step

# A hand-made "blue then green, never red" DFA: 0 start, 1 blue seen, 2 goal, 3 failure.
# Symbols: 0 = no event, 1 = blue, 2 = green, 3 = red.
NEXT = np.array([[0, 1, 0, 3],
                 [1, 1, 2, 3],
                 [2, 2, 2, 2],
                 [3, 3, 3, 3]])
REWARD = np.array([[-0.1, 1.0, -0.1, -10.0],
                   [-0.1, -0.1, 10.0, -10.0],
                   [0.0, 0.0, 0.0, 0.0],
                   [0.0, 0.0, 0.0, 0.0]], dtype=np.float32)
TERMINAL = np.isin(NEXT, [2, 3])
TABLES = CounterfactualTables(NEXT, REWARD, TERMINAL, decision_states(4, [2], [3]))


def steps(b=3, obs_dim=6, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(b, obs_dim)).astype(np.float32), rng.integers(0, 2, b),
            rng.integers(0, 5, b), rng.normal(size=(b, obs_dim)).astype(np.float32))


def test_decision_states_skip_accepting_and_failure():
    np.testing.assert_array_equal(decision_states(4, [2], [3]), [0, 1])
    np.testing.assert_array_equal(decision_states(3, [2], []), [0, 1])


@pytest.mark.parametrize('symbol', [0, 1, 2, 3])
def test_one_experience_per_decision_state_with_its_own_outcome(symbol):
    obs, u, action, next_obs = steps(b=3)
    out = crm_from_tables(obs, u, action, next_obs, np.full(3, symbol), TABLES, use_crm=True)
    assert out.size == 3 * 2  # |U| = 4 minus the goal and the failure state
    for robot in range(3):
        for k, u_bar in enumerate([0, 1]):
            i = robot * 2 + k
            assert out.dfa_state[i] == u_bar
            assert out.next_dfa_state[i] == NEXT[u_bar, symbol]
            assert out.reward[i] == REWARD[u_bar, symbol]
            assert out.terminal[i] == float(NEXT[u_bar, symbol] in (2, 3))
            np.testing.assert_array_equal(out.obs[i], obs[robot])
            np.testing.assert_array_equal(out.next_obs[i], next_obs[robot])
            assert out.action[i] == action[robot]


def test_goal_from_one_state_is_not_terminal_from_another():
    obs, u, action, next_obs = steps(b=1)
    out = crm_from_tables(obs, u, action, next_obs, np.array([2]), TABLES)  # green
    assert list(out.terminal) == [0.0, 1.0]       # green ends the episode only after blue
    assert list(out.reward) == pytest.approx([-0.1, 10.0])


def test_crm_off_gives_only_the_real_transition():
    obs, _, action, next_obs = steps(b=2)
    u = np.array([1, 0])
    out = crm_from_tables(obs, u, action, next_obs, np.array([2, 1]), TABLES, use_crm=False)
    assert out.size == 2
    np.testing.assert_array_equal(out.dfa_state, [1, 0])
    np.testing.assert_array_equal(out.next_dfa_state, [2, 1])
    np.testing.assert_array_equal(out.terminal, [1.0, 0.0])


def dfa_step_message(symbol, u, episode=3, step=17):
    """The numbers a monitor publishes on dfa/step for this DFA (docs/interfaces.md)."""
    table = []
    for u_bar in range(4):
        v = NEXT[u_bar, symbol]
        table += [v, REWARD[u_bar, symbol], float(v in (2, 3)), float(v == 2)]
    v = NEXT[u, symbol]
    return [episode, step, u, v, REWARD[u, symbol], float(v in (2, 3)), float(v == 2), *table]


@pytest.mark.parametrize('use_crm', [True, False])
@pytest.mark.parametrize('symbol,u', [(0, 0), (1, 0), (2, 1), (3, 1), (2, 0)])
def test_rows_and_tables_agree(symbol, u, use_crm):
    obs, _, action, next_obs = steps(b=1)
    record = decode_dfa_step(dfa_step_message(symbol, u), n_states=4)
    assert (record.episode, record.step, record.dfa_state) == (3, 17, u)
    from_rows = crm_from_rows(obs[0], int(action[0]), next_obs[0], record,
                              TABLES.decision_states, use_crm)
    from_tables = crm_from_tables(obs, np.array([u]), action, next_obs, np.array([symbol]),
                                  TABLES, use_crm)
    for a, b in zip(from_rows, from_tables):
        np.testing.assert_allclose(a, b, rtol=1e-6)
        assert a.dtype == b.dtype


def test_malformed_dfa_step_is_rejected_with_reason():
    good = dfa_step_message(1, 0)
    with pytest.raises(ValueError, match='expected 23'):
        decode_dfa_step(good[:-1], n_states=4)
    bad = list(good)
    bad[3] = 7
    with pytest.raises(ValueError, match='outside 0..3'):
        decode_dfa_step(bad, n_states=4)
    bad = list(good)
    bad[4] = float('nan')
    with pytest.raises(ValueError, match='non-finite'):
        decode_dfa_step(bad, n_states=4)
