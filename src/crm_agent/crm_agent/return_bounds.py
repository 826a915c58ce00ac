"""Bounds of any return from each DFA state, from the task description alone (no ROS here).

The DQN target bootstraps from the network's own value of the next state, and nothing in the
update stops that value from growing past anything the task can pay: in one of 36 benchmark
runs (map2_hard, seed 4) the Q-values rose from 0.3 to about 6 000 while the robots were still
exploring, and the greedy policy never recovered. The task's reward is known exactly (the
``reward`` settings and ``potential`` of the ``sapientino-dfa/1`` description), so every
return has bounds that hold for every policy; clipping the bootstrapped value to them
(``DQNConfig.bound_bootstrap``) removes no true value and stops the runaway.

With potential shaping (or none) and the learner's gamma equal to the shaping gamma, the
return of an episode starting in DFA state ``u`` and ending after ``T >= 1`` steps (``T`` may
be infinite: a time limit does not end the return the learner estimates) is::

    G = sum_{t < T} gamma^t c  +  gamma^(T-1) e  -  Phi(u)

with ``c`` the step cost, ``e`` the goal reward, the failure reward or 0 (never ending), and
the shaping terms telescoping to ``-Phi(u)`` (``Phi = 0`` on terminal states). Hence, for
``c <= 0``::

    c / (1 - gamma) + min(e) - Phi(u)  <=  G  <=  c + max(e) - Phi(u)

(``c >= 0`` swaps the two step sums; ``gamma = 1`` makes a sum unbounded, and the shaping
then contributes up to ``max Phi`` more). With the defaults the first DFA state is bounded by
[-2, 0.99] and the state before the last colour of a two-colour task by [-2.5, 0.49].

The seed's ``seed_advance`` scheme pays its advance reward whenever the distance to acceptance
shrinks, which a general DFA may do more than once; and a learner gamma that differs from the
shaping gamma breaks the telescoping. For those no bounds are given (``None``): nothing is
clipped, and the caller says so.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class ReturnBounds(NamedTuple):
    """``low[u] <= G <= high[u]`` for every return from DFA state ``u`` (float32 ``[n]``)."""

    low: np.ndarray
    high: np.ndarray


def return_bounds(description: dict, gamma: float) -> ReturnBounds | None:
    """The bounds for a ``sapientino-dfa/1`` description and the learner's ``gamma``.

    ``None`` when no sound bounds follow from the description (see the module doc), or it
    has no reward settings at all. Raises ValueError naming the field when they are malformed.
    """
    if 'reward' not in description:
        return None
    try:
        reward = description['reward']
        n_states = int(description['n_states'])
        shaping = reward['shaping']
        step_cost = float(reward['step_cost'])
        ends = [0.0, float(reward['goal_reward']), float(reward['failure_reward'])]
        potential = np.zeros(n_states) if shaping == 'none' else np.asarray(
            description['potential'], dtype=np.float64)
        shaping_gamma = float(reward['gamma'])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f'DFA description cannot bound returns: missing or bad {exc}') from None
    if potential.shape != (n_states,):
        raise ValueError(f'DFA description: potential has {potential.size} entries for '
                         f'{n_states} states')
    if shaping not in ('potential', 'none'):
        return None
    if shaping == 'potential' and not math.isclose(shaping_gamma, gamma, rel_tol=0, abs_tol=1e-9):
        return None
    gamma = float(gamma)
    forever = math.inf if gamma >= 1.0 else 1.0 / (1.0 - gamma)  # sum of gamma^t, t >= 0
    if step_cost == 0:
        steps_low = steps_high = 0.0
    elif step_cost < 0:
        steps_low, steps_high = step_cost * forever, step_cost
    else:
        steps_low, steps_high = step_cost, step_cost * forever
    # gamma = 1: an endless episode keeps Phi(u_T) of wherever it wanders.
    extra = float(potential.max(initial=0.0)) if gamma >= 1.0 else 0.0
    low = steps_low + min(ends) - potential
    high = steps_high + max(ends) + extra - potential
    return ReturnBounds(low.astype(np.float32), high.astype(np.float32))


def describe(bounds: ReturnBounds | None, decision: np.ndarray | None = None) -> str:
    """One log line: ``[low, high]`` per decision state, or why there are none."""
    if bounds is None:
        return ('returns unbounded (seed_advance shaping, a learner gamma other than the '
                'shaping gamma, or no reward settings): bootstrapping is not clipped')
    states = range(len(bounds.low)) if decision is None else decision
    return 'return bounds per DFA state: ' + ', '.join(
        f'{int(u)}: [{bounds.low[u]:.3g}, {bounds.high[u]:.3g}]' for u in states)
