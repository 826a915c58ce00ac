"""Many Sapientino robots stepped at once with numpy (the fast, headless training path).

No ROS here. ``VectorSim`` applies exactly the rules of :mod:`sapientino_contract.dynamics` to n
independent robots on one map, and gives bit-identical states (tested against
``dynamics.step`` on random action sequences). Colour events are integer codes: -1 = no event,
otherwise an index into ``grid.colour_names`` (every legend colour, sorted alphabetically:
blue, green, orange, pink, red, yellow).

Exactness: numpy's vectorised ``cos``/``sin`` may differ from ``math.cos`` in the last bit, so
the trigonometry is evaluated by :func:`~sapientino_contract.dynamics.heading_cos_sin` (exact at
the axis headings) once per distinct heading (headings are few: multiples of ``turn_deg``) and
gathered; everything else is IEEE arithmetic that numpy and
Python perform identically.
"""

from __future__ import annotations

import math

import numpy as np

from sapientino_contract.dynamics import (SPEED_DECIMALS, TURN_DECIMALS, Action, Dynamics,
                                     heading_cos_sin)
from sapientino_contract.maps import GridMap

_TURN_SCALE = 10.0 ** TURN_DECIMALS
_SPEED_SCALE = 10.0 ** SPEED_DECIMALS


class VectorSim:
    """n robots on one map. State arrays (float64, shape (n,)): ``x``, ``y``, ``theta_deg``, ``v``.

    All robots start on ``grid.initial_cell`` with heading 90 and speed 0; use :meth:`reset`.
    """

    def __init__(self, grid: GridMap, dyn: Dynamics | None = None, n: int = 1,
                 codes: np.ndarray | None = None) -> None:
        """``codes``: the event code of every cell, int64 ``[rows, cols]`` (-1 = none), to
        report instead of ``grid.colour_code_grid`` (a learner's own model of the map)."""
        if n < 1:
            raise ValueError(f'n must be >= 1, got {n}')
        self.grid = grid
        self.dyn = dyn or Dynamics()
        self.n = n
        col, row = grid.initial_cell
        self.x = np.full(n, float(col))
        self.y = np.full(n, float(row))
        self.theta_deg = np.full(n, 90.0)
        self.v = np.zeros(n)
        # Padded lookup tables: one extra ring of blocked cells around the grid, so "outside"
        # and "wall" are one gather. Index (row + 1, col + 1).
        blocked = np.ones((grid.rows + 2, grid.cols + 2), dtype=bool)
        blocked[1:-1, 1:-1] = grid.blocked_grid
        self._blocked = blocked
        self._codes = self._checked_codes(codes)
        self._turn = np.array([self.dyn.turn_deg if a == Action.LEFT else
                               -self.dyn.turn_deg if a == Action.RIGHT else 0.0
                               for a in Action])
        self._accel = np.array([self.dyn.accel if a == Action.FORWARD else
                                -self.dyn.accel if a == Action.BACKWARD else 0.0
                                for a in Action])
        self._trig: dict[float, tuple[float, float]] = {}

    def _checked_codes(self, codes: np.ndarray | None) -> np.ndarray:
        grid = self.grid
        if codes is None:
            return grid.colour_code_grid
        codes = np.asarray(codes, dtype=np.int64)
        if codes.shape != (grid.rows, grid.cols):
            raise ValueError(f'codes must have shape ({grid.rows}, {grid.cols}), got '
                             f'{codes.shape}')
        return codes

    def with_robots(self, n: int, codes: np.ndarray | None = None) -> VectorSim:
        """A new sim of ``n`` robots on this one's map and dynamics, as ``VectorSim(grid, dyn,
        n, codes)`` makes it, sharing this one's fixed tables (the padded walls, the actions'
        turns and accelerations, the cache of headings' cos and sin) instead of building them:
        for the many small batches a learner steps through its map model."""
        if n < 1:
            raise ValueError(f'n must be >= 1, got {n}')
        other = object.__new__(VectorSim)
        other.__dict__.update(self.__dict__)
        other.n = n
        col, row = self.grid.initial_cell
        other.x = np.full(n, float(col))
        other.y = np.full(n, float(row))
        other.theta_deg = np.full(n, 90.0)
        other.v = np.zeros(n)
        other._codes = self._checked_codes(codes)
        return other

    # -- episodes -------------------------------------------------------------------------

    def reset(self, indices, x, y, theta_deg=90.0, speed=0.0) -> np.ndarray:
        """Place robots ``indices`` at (x, y) map coordinates with heading and speed (default
        at rest; any other speed must lie in [v_min, v_max]).

        Returns the start colour codes of those robots (-1 when the start cell is uncoloured).
        """
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        v = np.broadcast_to(np.asarray(speed, dtype=np.float64), idx.shape)
        if ((v != 0.0) & ((v < self.dyn.v_min) | (v > self.dyn.v_max))).any():
            raise ValueError(f'start speed must lie in [{self.dyn.v_min}, {self.dyn.v_max}], '
                             f'got {v.min()}..{v.max()}')
        self.x[idx] = x
        self.y[idx] = y
        theta = np.broadcast_to(np.asarray(theta_deg, dtype=np.float64), idx.shape) % 360.0
        self.theta_deg[idx] = np.where(theta >= 360.0, 0.0, theta)
        self.v[idx] = v
        return self._codes[np.rint(self.y[idx]).astype(np.int64),
                           np.rint(self.x[idx]).astype(np.int64)].copy()

    def random_starts(self, rng: np.random.Generator,
                      k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """k random starts: cell centres uniform over free, uncoloured cells, headings uniform
        over the multiples of ``turn_deg`` in [0, 360). Returns (x, y, theta_deg) arrays."""
        return random_starts(self.grid, self.dyn, rng, k)

    # -- stepping -------------------------------------------------------------------------

    def step(self, actions) -> np.ndarray:
        """Advance every robot by one discrete action (int array of shape (n,)).

        Returns colour codes, int64 shape (n,): -1 = no event, else index into
        ``grid.colour_names``.
        """
        a = np.asarray(actions, dtype=np.int64)
        if a.shape != (self.n,):
            raise ValueError(f'actions must have shape ({self.n},), got {a.shape}')
        if a.min() < 0 or a.max() > 4:
            raise ValueError('actions must be in 0..4 (Action)')
        return self.step_command(self._turn[a], self.v + self._accel[a])

    def step_command(self, dtheta_deg, v_cmd) -> np.ndarray:
        """Advance every robot by a continuous command (degrees, m/s; arrays or scalars)."""
        dyn = self.dyn
        turn = np.rint(np.asarray(dtheta_deg, dtype=np.float64) * _TURN_SCALE) / _TURN_SCALE
        theta = (self.theta_deg + turn) % 360.0
        theta[theta >= 360.0] = 0.0
        v = np.rint(np.asarray(v_cmd, dtype=np.float64) * _SPEED_SCALE) / _SPEED_SCALE
        v = np.minimum(np.maximum(v, dyn.v_min), dyn.v_max)
        v = np.broadcast_to(v, theta.shape).copy()
        cos, sin = self._cos_sin(theta)
        dist = v * dyn.dt
        x = self.x + dist * cos
        y = self.y - dist * sin
        col = np.rint(x).astype(np.int64)
        row = np.rint(y).astype(np.int64)
        # Clip before the gather so far-away candidates index the padding ring (blocked).
        blocked = self._blocked[np.clip(row, -1, self.grid.rows) + 1,
                                np.clip(col, -1, self.grid.cols) + 1]
        x_max, y_max = self.grid.cols - 1.0, self.grid.rows - 1.0
        border = ~blocked & ((x < 0.0) | (x > x_max) | (y < 0.0) | (y > y_max))
        x = np.where(blocked, self.x, np.minimum(np.maximum(x, 0.0), x_max))
        y = np.where(blocked, self.y, np.minimum(np.maximum(y, 0.0), y_max))
        v[blocked | border] = 0.0
        old_col = np.rint(self.x).astype(np.int64)
        old_row = np.rint(self.y).astype(np.int64)
        moved = ~blocked & ((col != old_col) | (row != old_row))
        codes = np.full(self.n, -1, dtype=np.int64)
        codes[moved] = self._codes[row[moved], col[moved]]
        self.x, self.y, self.theta_deg, self.v = x, y, theta, v
        return codes

    def _cos_sin(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """cos and sin of headings (degrees), :func:`heading_cos_sin` per distinct heading."""
        values, inverse = np.unique(theta, return_inverse=True)
        trig = self._trig
        cos = np.empty(values.shape)
        sin = np.empty(values.shape)
        for i, t in enumerate(values.tolist()):
            cs = trig.get(t)
            if cs is None:
                cs = trig[t] = heading_cos_sin(t)
                if len(trig) > 4096:  # continuous headings: keep the cache bounded
                    trig.clear()
            cos[i], sin[i] = cs
        return cos[inverse], sin[inverse]


def random_starts(grid: GridMap, dyn: Dynamics, rng: np.random.Generator,
                  k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """k random starts (see :meth:`VectorSim.random_starts`); shared with the env and the node."""
    cells = [(c, r) for c, r in grid.free_cells() if grid.colour_at(c, r) is None]
    if not cells:
        raise ValueError(f'{grid.source}: no free uncoloured cell for a random start')
    n_headings = max(1, math.ceil(360.0 / dyn.turn_deg - 1e-9))
    pick = rng.integers(0, len(cells), size=k)
    heading = rng.integers(0, n_headings, size=k)
    table = np.array(cells, dtype=np.float64)
    theta = (heading * dyn.turn_deg) % 360.0
    return table[pick, 0], table[pick, 1], theta


def speed_levels(dyn: Dynamics) -> np.ndarray:
    """Rest (0) and the speeds FORWARD reaches from it, one step after another: ``v + accel``
    rounded and clipped to [v_min, v_max] as :meth:`VectorSim.step` does, up to v_max."""
    levels = [0.0]
    while levels[-1] < dyn.v_max:
        step = float(np.rint((levels[-1] + dyn.accel) * _SPEED_SCALE) / _SPEED_SCALE)
        levels.append(min(max(step, dyn.v_min), dyn.v_max))
    return np.array(levels)


def random_start_speed(dyn: Dynamics, rng: np.random.Generator, share: float) -> float:
    """A random start's speed: with probability ``share`` one of the moving
    :func:`speed_levels`, uniformly, else at rest (0 draws nothing from ``rng``); shared with
    the node's simulator."""
    if share and rng.random() < share:
        return float(rng.choice(speed_levels(dyn)[1:]))
    return 0.0
