"""Counterfactual Experiences for Reward Machines (CRM; Toro Icarte et al., 2022). No ROS here.

The DFA is plain data with a stateless step, so one real transition ``(s, u, a, s', label)``
can be evaluated from every DFA state ``u-bar``. CRM stores one experience per ``u-bar``::

    (s, u-bar, a, r(u-bar, label), s', u-bar' = delta(u-bar, label), terminal(u-bar'))

so a single environment step teaches every expert of the gated network. ``terminal`` is true
only when ``u-bar'`` is accepting (goal) or a failure sink, never because of the time limit.

States that are themselves terminal (accepting or failure) are skipped as ``u-bar``: the episode
has ended there, no decision is ever made in them, and a target never bootstraps from them
(their successor's terminal flag zeroes the next value), so their Q-values are never read.
With CRM on, a step therefore yields ``len(decision_states)`` experiences (the number of DFA
states minus the terminal ones); with CRM off, exactly one (the real transition).

Two sources of the counterfactual rows, one result:

* :func:`crm_from_tables`: the ``Task`` numpy tables indexed by colour symbol, vectorised over
  robots (headless trainer, offline learning from bags);
* :func:`crm_from_rows`: the monitor's ``dfa/step`` message (the node): the real row and the
  ``n_states x [u_next, reward, terminal, success]`` counterfactual table of the same step.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from crm_agent.replay_buffer import Transitions
from sapientino_contract.dfa_step import DfaStep

class CounterfactualTables(NamedTuple):
    """The DFA step as tables over (state, symbol); symbol 0 = no event, i+1 = propositions[i]."""

    next_state: np.ndarray       # int64 [n_states, n_symbols]
    reward: np.ndarray           # float32 [n_states, n_symbols]
    terminal: np.ndarray         # bool [n_states, n_symbols]: next state accepting or failure
    decision_states: np.ndarray  # int64 [K]: states that are neither accepting nor failure

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])


def decision_states(n_states: int, accepting: Sequence[int],
                    failure: Sequence[int]) -> np.ndarray:
    """The DFA states in which the agent acts (not accepting, not failure), ascending."""
    terminal = set(int(u) for u in accepting) | set(int(u) for u in failure)
    return np.array([u for u in range(n_states) if u not in terminal], dtype=np.int64)


def tables_from_task(task) -> CounterfactualTables:
    """Wrap ``automaton_monitor.task.Task``'s numpy tables (``next_state[u, sym]`` ...).

    The decision states are the task's non-terminal states (``~task.is_terminal_state``).
    """
    return CounterfactualTables(
        next_state=np.asarray(task.next_state, dtype=np.int64),
        reward=np.asarray(task.reward, dtype=np.float32),
        terminal=np.asarray(task.terminal, dtype=bool),
        decision_states=np.flatnonzero(~np.asarray(task.is_terminal_state)).astype(np.int64))


def crm_from_tables(obs: np.ndarray, dfa_state: np.ndarray, action: np.ndarray,
                    next_obs: np.ndarray, symbol: np.ndarray, tables: CounterfactualTables,
                    use_crm: bool = True) -> Transitions:
    """Experiences for B real steps (arrays with leading dimension B).

    CRM on: ``B * K`` experiences, robot-major (robot 0's K decision states first). CRM off:
    the B real transitions, ``dfa_state`` being each robot's real DFA state before the step.
    """
    obs = np.asarray(obs, dtype=np.float32)
    next_obs = np.asarray(next_obs, dtype=np.float32)
    action = np.asarray(action, dtype=np.int64)
    symbol = np.asarray(symbol, dtype=np.int64)
    if use_crm:
        count = tables.decision_states.shape[0]
        u = np.tile(tables.decision_states, obs.shape[0])
        symbol = np.repeat(symbol, count)
        obs, next_obs = np.repeat(obs, count, axis=0), np.repeat(next_obs, count, axis=0)
        action = np.repeat(action, count)
    else:
        u = np.asarray(dfa_state, dtype=np.int64)
    return Transitions(
        obs=obs, dfa_state=u, action=action,
        reward=tables.reward[u, symbol].astype(np.float32), next_obs=next_obs,
        next_dfa_state=tables.next_state[u, symbol].astype(np.int64),
        terminal=tables.terminal[u, symbol].astype(np.float32))


def crm_from_rows(obs: np.ndarray, action: int, next_obs: np.ndarray, record: DfaStep,
                  decision: np.ndarray, use_crm: bool = True) -> Transitions:
    """Experiences for one robot's real step from the monitor's record of that step.

    ``obs``/``next_obs`` are the features [obs_dim] before/after the step, ``decision`` the
    decision states (:func:`decision_states`). CRM off: the real row only.
    """
    if use_crm:
        u = np.asarray(decision, dtype=np.int64)
        rows = record.table[u]
        next_u, reward, terminal = rows[:, 0], rows[:, 1], rows[:, 2] > 0.5
    else:
        u = np.array([record.dfa_state], dtype=np.int64)
        next_u = np.array([record.next_dfa_state])
        reward = np.array([record.reward])
        terminal = np.array([record.terminal])
    count = u.shape[0]
    return Transitions(
        obs=np.repeat(np.asarray(obs, dtype=np.float32)[None], count, axis=0),
        dfa_state=u, action=np.full(count, int(action), dtype=np.int64),
        reward=reward.astype(np.float32),
        next_obs=np.repeat(np.asarray(next_obs, dtype=np.float32)[None], count, axis=0),
        next_dfa_state=next_u.astype(np.int64), terminal=terminal.astype(np.float32))


def concat_transitions(parts: Sequence[Transitions]) -> Transitions:
    """Join experiences of several robots into one batch."""
    return Transitions(*(np.concatenate(column) for column in zip(*parts)))
