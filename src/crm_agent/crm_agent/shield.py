"""A shield: actions that keep a robot out of the task's failure states (no ROS here).

A task with a failure state ("never yellow", "not yellow until blue") ends an episode the
moment the robot enters a forbidding colour. Epsilon-greedy exploration enters such cells
again and again -- every random turn near yellow can end the episode -- so few episodes get
far enough to find the goal, and a greedy policy whose values are not yet right near a
forbidden cell walks into it. The shield uses what the agent already knows: the dynamics
contract, the occupancy map's walls and the cells where a colour was seen (the lookahead's
:class:`~crm_agent.lookahead.MapModel`). An action is *safe* when some continuation of
``horizon`` actions starting with it enters no failure state by the model; the learner's
greedy actions (the argmax, the lookahead's trust region) are chosen among safe actions only,
and with ``shield_exploration`` its training actions too (the random ones included). Where no
action is safe (the robot is already committed) it does not restrict. A cell never entered counts as no event, so the shield can only keep a
robot from colours it has seen; a task without failure states never restricts anything (the
six seed tasks), and the learner's random draws are the same as without a shield there.

The pose comes from the observation's float32 features, a few millionths of a cell off the
robot's own (float64) pose, and the contract's dynamics step by exact tenths: a robot moving
along a column at 0.3 cells per step from y = 1.2 lands on the cell boundary 1.5 itself, where
which cell it enters (and so whether it enters the forbidden colour) is decided by the last
bits. So a continuation that comes within ``POSITION_TOLERANCE`` of a cell boundary counts
as safe only if it is safe from the four poses that far away diagonally too: whichever side of
the boundary the robot really is on, one of them is on that side (without this, the final
policies of two generated benchmark runs entered a failure state from one start each in that
way: docs/experiments.md, 2026-12-24). The others are checked once, as before.

Measured (BENCHMARKS.md, "Generated suite"): acting through the shield never lowered the
greedy success of a trained policy and took its failure-state entries to 0 on five of six
generated maps; shielding exploration too solved two small maps but collapsed on the largest,
so it is off by default.
"""

from __future__ import annotations

import itertools

import numpy as np

from crm_agent.lookahead import NO_EVENT, MapModel, check_extent, snapped_pose
from crm_agent.model_sim import ModelSim
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.features import Extent

#: How far (cells) the shield's pose may be from the robot's: the float32 features' position
#: error is below 2e-6 cells on maps up to 64 cells across; this leaves a margin of five.
POSITION_TOLERANCE = 1e-5
#: Where a continuation that comes that near a cell boundary is checked from besides the pose:
#: its four diagonal neighbours at that distance (x, y offsets in cells).
_AROUND = POSITION_TOLERANCE * np.array([(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)])


class Shield:
    """``safe(obs, u)``: bool ``[B, n_actions]`` by ``model``, ``horizon`` steps ahead.

    ``next_state``, ``terminal``: the task's tables ``[n_states, n_symbols]``;
    ``failure``: bool ``[n_states]``, the failure states.
    """

    def __init__(self, model: MapModel, next_state: np.ndarray, terminal: np.ndarray,
                 failure: np.ndarray, extent: Extent, horizon: int, dyn: Dynamics | None = None,
                 n_actions: int = 5) -> None:
        if horizon < 1:
            raise ValueError(f'shield horizon must be >= 1, got {horizon}')
        check_extent(model, extent)
        self.model = model
        self.next_state = np.asarray(next_state, dtype=np.int64)
        self.terminal = np.asarray(terminal, dtype=bool)
        self.failure = np.asarray(failure, dtype=bool)
        self.extent, self.horizon, self.n_actions = extent, int(horizon), n_actions
        self.dyn = dyn or Dynamics(v_max=extent.v_max)
        self.sequences = np.array(list(itertools.product(range(n_actions), repeat=horizon)),
                                  dtype=np.int64)
        self.sim = ModelSim(model, self.dyn)
        self._version, self._danger = -1, None

    @property
    def restricts(self) -> bool:
        """The task has a failure state at all (else :meth:`safe` is always all True)."""
        return bool(self.failure.any())

    def _refresh(self) -> None:
        """Event codes and the states in danger (a known symbol sequence of at most
        ``horizon`` steps leads from them to failure), after the model changed."""
        if self._version == self.model.version and self._danger is not None:
            return
        self._version = self.model.version
        codes = self.sim.codes()
        known = np.unique(codes[codes >= 0])
        symbols = np.concatenate([[NO_EVENT], known]).astype(np.int64)
        reach = self.failure.copy()      # states from which failure is k known steps away
        for _ in range(self.horizon):
            # one known symbol (or none) takes u into ``reach``
            reach |= reach[self.next_state[:, symbols]].any(axis=1)
        self._danger = reach             # failure states too: no robot acts in one

    def safe(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        """bool ``[B, n_actions]``: the first actions of a continuation that stays out of
        failure for ``horizon`` steps; all True for a robot with none (or not in danger)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, 6)
        u = np.asarray(dfa_state, dtype=np.int64).reshape(-1)
        out = np.ones((obs.shape[0], self.n_actions), dtype=bool)
        if not self.restricts:
            return out
        self._refresh()
        robots = np.nonzero(self._danger[u])[0]
        if robots.size == 0:
            return out
        n_seq = self.sequences.shape[0]
        robot = np.repeat(robots, n_seq)           # rows: robot, then sequence
        seq = np.tile(np.arange(n_seq), robots.size)
        x, y, theta, v = (np.repeat(a, n_seq)
                          for a in snapped_pose(obs[robots], self.extent, self.dyn))
        eu = u[robot]
        failed, near = self._rollouts(x, y, theta, v, eu, seq)
        # Continuations that came within the tolerance of a cell boundary: again from the
        # four poses around, and unsafe if unsafe from any of them.
        again = np.nonzero(near & ~failed)[0]
        if again.size:
            rows = np.tile(again, len(_AROUND))
            dx, dy = (np.repeat(_AROUND[:, i], again.size) for i in (0, 1))
            around, _ = self._rollouts(
                np.clip(x[rows] + dx, 0.0, self.extent.width - 1.0),
                np.clip(y[rows] + dy, 0.0, self.extent.height - 1.0),
                theta[rows], v[rows], eu[rows], seq[rows])
            failed[again] |= around.reshape(len(_AROUND), again.size).any(axis=0)
        ok = ~failed.reshape(robots.size, n_seq)
        first = self.sequences[:, 0]
        safe = np.zeros((robots.size, self.n_actions), dtype=bool)
        for a in range(self.n_actions):
            safe[:, a] = ok[:, first == a].any(axis=1)
        none = ~safe.any(axis=1)
        safe[none] = True
        out[robots] = safe
        return out

    def _rollouts(self, x, y, theta, v, u, seq) -> tuple[np.ndarray, np.ndarray]:
        """Each row's continuation ``self.sequences[seq]`` from pose ``(x, y, theta, v)`` in
        DFA state ``u``: (entered a failure state, came within ``POSITION_TOLERANCE`` of a
        cell boundary on the way), bool arrays."""
        n = x.shape[0]
        sim = self.sim.start(x, y, theta, v)
        near = _near_boundary(sim.x) | _near_boundary(sim.y)
        eu = np.array(u, dtype=np.int64)
        done = np.zeros(n, dtype=bool)
        failed = np.zeros(n, dtype=bool)
        for k in range(self.horizon):
            codes = sim.step(np.where(done, 4, self.sequences[seq, k]))
            near |= ~done & (_near_boundary(sim.x) | _near_boundary(sim.y))
            symbol = np.where(codes >= 0, codes, NO_EVENT)
            nxt = np.where(done, eu, self.next_state[eu, symbol])
            failed |= ~done & self.failure[nxt]
            done |= self.terminal[eu, symbol]
            eu = nxt
        return failed, near


def _near_boundary(coord: np.ndarray) -> np.ndarray:
    """Within ``POSITION_TOLERANCE`` of a cell boundary (a half-integer coordinate)."""
    return np.abs(np.abs(coord - np.rint(coord)) - 0.5) < POSITION_TOLERANCE
