"""A ceiling on the value of every state, from what the map model knows (no ROS).

Why: the DQN target bootstraps from the network's own next-state value. The expert of a later
DFA state is trained off its own path mostly by counterfactual experiences, and there its
values drift upwards (+0.3 to +0.48 over the whole left half of gen07 in DFA state 1,
docs/experiments.md, 2026-12-24) until the greedy robot heads for a corner and success drops
to 0 %. :mod:`crm_agent.return_bounds` bounds returns per DFA state only; this bounds them per
state *and place*, as :class:`crm_agent.map_prior.MapPrior` values them, but optimistically:

- the plan moves between 8-neighbouring cells (diagonals too), each move in the time a robot at
  top speed needs for its length divided by ``1 / cos(22.5 deg)`` (the most an octile path is
  longer than the straight line, so no path of the robot, at any heading, is faster);
- a robot is taken to be at top speed from the start, and two cell moves nearer to its
  goal than the plan between cell centres says (it may be anywhere in its cell, and an event
  fires where it crosses into the colour's cell, not at the centre: up to 0.71 cells sooner
  at either end);
- a cell whose colour no robot has seen gives no event.

The returns the data can show come from events the robots had (which the model records as they
happen) at no more than top speed, so no return the replay buffer supports exceeds the
ceiling, and clipping the bootstrapped value to it (``DQNConfig.value_ceiling``) removes no
value the data can support; what it removes is a network's overestimate where no experience
holds it down. The ceiling is the task's living cost forever until the colour of the next
step has been seen (what the buffer can show then), and a move into a colour pays the task's
reward for it, so a forbidden colour is valued at its penalty.
"""

from __future__ import annotations

import math

import numpy as np

from crm_agent.lookahead import NO_EVENT, MapModel, check_extent, task_tables
from crm_agent.map_prior import SeenColourPlan, discounted_steps, free_moves, solve_cell_plan
from sapientino_contract.features import Extent, pose_from_features

#: The most an octile path (8-neighbour moves of length 1 and sqrt 2) is longer than the
#: straight line between its ends: 1 / cos(22.5 degrees).
OCTILE_SLACK = 1.0 / math.cos(math.pi / 8.0)

_MOVES = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0))


class ValueCeiling:
    """``values(obs, u)``: float32 ``[B]``, the most any return from there can be (module
    docstring); recomputed when the colours the model has seen change. ``next_state``,
    ``reward``, ``terminal``: the task's tables ``[n_states, n_symbols]``."""

    def __init__(self, model: MapModel, next_state: np.ndarray, reward: np.ndarray,
                 terminal: np.ndarray, extent: Extent, gamma: float) -> None:
        check_extent(model, extent)
        self.model = model
        self.next_state, self.reward, self.terminal = task_tables(next_state, reward, terminal)
        self.extent = extent
        self.gamma = gamma = float(gamma)
        self.cell_steps = 1.0 / extent.v_max     # steps of an orthogonal move at top speed
        living = self.reward[:, NO_EVENT]
        self.stay = living * discounted_steps(gamma, math.inf)
        # per move: the living cost of its steps but the last, the entry's reward discounted
        # by them, the rest by all of them
        self._moves = []
        for dr, dc in _MOVES:
            steps = max(self.cell_steps * math.hypot(dr, dc) / OCTILE_SLACK, 1.0)
            self._moves.append((dr, dc, living * discounted_steps(gamma, steps - 1.0),
                                gamma ** (steps - 1.0), gamma ** steps))
        # a robot anywhere in its cell, an event at the colour cell's edge: two cell moves
        self.slack = gamma ** (-2.0 * self.cell_steps) if gamma > 0 else 1.0
        self._plan = SeenColourPlan(model, self.solve)

    @property
    def recomputed(self) -> int:
        """How often the ceiling was solved (for tests)."""
        return self._plan.recomputed

    def table(self) -> np.ndarray:
        """The ceiling at each cell centre, float64 ``[n_states, rows, cols]`` (a wall: the
        highest of its neighbours', for a pose rounded into one)."""
        return self._plan.table()

    def solve(self, symbols: np.ndarray) -> np.ndarray:
        """V float64 ``[n_states, rows, cols]`` by value iteration on the 8-neighbour graph of
        the free cells (``symbols``: the task symbol entering each cell gives, 0 = none)."""
        walls = self.model.walls
        rows, cols = walls.shape
        free = ~walls
        moves = []
        for dr, dc, cost, entry, rest in self._moves:
            src_r, src_c, dst_r, dst_c = free_moves(free, dr, dc)
            sym = symbols[dst_r, dst_c]
            gain = cost[:, None] + entry * self.reward[:, sym]           # [n_states, k]
            moves.append((src_r, src_c, dst_r, dst_c, self.next_state[:, sym], gain,
                          rest * ~self.terminal[:, sym]))
        value = solve_cell_plan(self.stay, (rows, cols), moves)
        stay = self.stay[:, None, None]
        padded = np.pad(np.where(free[None], value, -np.inf), ((0, 0), (1, 1), (1, 1)),
                        constant_values=-np.inf)
        around = np.max([padded[:, 1 + dr:1 + dr + rows, 1 + dc:1 + dc + cols]
                         for dr, dc in _MOVES], axis=0)
        return np.where(free[None], value, np.maximum(around, stay))

    def values(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        """The ceiling float32 ``[B]`` of observations ``[B, 6]`` in DFA states ``[B]``."""
        table = self.table()
        rows, cols = table.shape[1:]
        x, y, _, _ = pose_from_features(obs, self.extent)
        x, y = np.clip(x, 0.0, cols - 1.0), np.clip(y, 0.0, rows - 1.0)
        u = np.asarray(dfa_state, dtype=np.int64).reshape(-1)
        here = table[u, np.rint(y).astype(np.int64), np.rint(x).astype(np.int64)]
        stay = self.stay[u]
        return (stay + (here - stay) * self.slack).astype(np.float32)


def value_ceiling_for(model: MapModel | None, task, extent: Extent, gamma: float
                      ) -> ValueCeiling | None:
    """The ceiling of ``task`` (an ``automaton_monitor.task.Task``) through ``model``; None
    without a model."""
    if model is None:
        return None
    return ValueCeiling(model, task.next_state, task.reward, task.terminal, extent, gamma)
