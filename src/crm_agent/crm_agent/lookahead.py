"""Greedy actions that look a few steps ahead through a model of the robot and its map (no ROS).

Why: the plain greedy policy's paths on the three-colour maps enter a colour at a heading and
speed from which the next step hits the border or a wall, stop and turn on the spot
(docs/crm_agent.md, "Where the extra steps go"). The expert of the next DFA state values such
arrivals right; the expert of the current state, which has to carry that value back one step,
underestimates the arrivals it never tried. Looking ``horizon`` steps ahead computes the rewards
of those steps exactly -- across the hand-over between experts -- and asks the network only for
the values at the ends.

The model (:class:`MapModel`):

* the robot: the dynamics contract (``sapientino_contract.dynamics``, stepped by
  ``sapientino_contract.vector_sim.VectorSim``);
* the walls: the occupancy map the robot is given (the simulator's ``map`` topic; the headless
  trainer takes the same grid);
* what entering a cell does to the task: learned, the task symbol seen when a robot entered the
  cell (a cell never entered counts as no event).

The choice (:meth:`Lookahead.actions`): among the first actions whose policy Q-value lies within
``margin`` of the best one -- a trust region: away from the states the network was trained on its
values can be too high, and a lookahead free to pick any action steers into them and can loop
there -- the one whose best sequence of ``horizon`` actions scores most,
``sum_k gamma^k (r_k - idle_penalty * idle_k) + gamma^horizon * max_a Q(s_horizon, a)``
(nothing after a terminal step; ``idle_k`` = the step changed nothing, penalised as the
learner's targets are).
"""

from __future__ import annotations

import itertools
from typing import Callable

import numpy as np

from crm_agent.model_sim import ModelSim
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.features import Extent, map_state_features, pose_from_features

Values = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Q-values ``[B, n_actions]`` of observations ``[B, 6]`` in DFA states ``[B]``."""

NO_EVENT = 0
UNSEEN = -1


class MapModel:
    """Walls (given) and the task symbol each cell's entry gives (learned); map coordinates.

    ``walls`` bool ``[rows, cols]``; ``symbols`` int64 ``[rows, cols]``: ``UNSEEN`` (-1) for a
    cell no robot has entered yet, ``NO_EVENT`` (0) or the task symbol its entry gave.
    ``version`` counts the changes (a :class:`Lookahead` recomputes its event codes only when
    it moves).
    """

    def __init__(self, walls: np.ndarray, symbols: np.ndarray | None = None) -> None:
        self.walls = np.asarray(walls, dtype=bool)
        if self.walls.ndim != 2 or self.walls.size == 0:
            raise ValueError(f'map model walls must be a non-empty 2-D grid, got shape '
                             f'{self.walls.shape}')
        if symbols is None:
            symbols = np.full(self.walls.shape, UNSEEN, dtype=np.int64)
        self.symbols = np.array(symbols, dtype=np.int64)
        if self.symbols.shape != self.walls.shape:
            raise ValueError(f'map model symbols have shape {self.symbols.shape}, the walls '
                             f'{self.walls.shape}')
        if (self.symbols < UNSEEN).any():
            raise ValueError('map model symbols must be >= -1')
        self.version = 0

    @property
    def rows(self) -> int:
        return self.walls.shape[0]

    @property
    def cols(self) -> int:
        return self.walls.shape[1]

    def observe(self, old_x, old_y, new_x, new_y, symbol, keep_colours: bool = False) -> int:
        """Learn from real steps (map coordinates before and after, the step's task symbol):
        a step that ends in another cell tells what entering that cell gives. ``keep_colours``:
        an entry without an event does not erase a symbol the cell is known to give (real
        time, where a colour's record may come a tick late). Returns how many cells changed."""
        old_col, old_row = np.rint(old_x).astype(np.int64), np.rint(old_y).astype(np.int64)
        col, row = np.rint(new_x).astype(np.int64), np.rint(new_y).astype(np.int64)
        symbol = np.broadcast_to(np.asarray(symbol, dtype=np.int64), col.shape)
        entered = ((col != old_col) | (row != old_row)) & (col >= 0) & (col < self.cols) & (
            row >= 0) & (row < self.rows)
        col, row, symbol = col[entered], row[entered], symbol[entered]
        if keep_colours:
            kept = (symbol == NO_EVENT) & (self.symbols[row, col] > NO_EVENT)
            col, row, symbol = col[~kept], row[~kept], symbol[~kept]
        return self._write(row, col, symbol)

    def mark(self, x, y, symbol: int) -> int:
        """Record that the cells at map coordinates ``x``, ``y`` give ``symbol`` on entry (a
        real-time colour event, reported where the robot is when its record arrives). Returns
        how many cells changed."""
        col, row = np.rint(x).astype(np.int64), np.rint(y).astype(np.int64)
        inside = (col >= 0) & (col < self.cols) & (row >= 0) & (row < self.rows)
        return self._write(row[inside], col[inside], np.int64(symbol))

    def _write(self, row: np.ndarray, col: np.ndarray, symbol) -> int:
        """Set the cells' symbols (an array like ``row``, or one for all); ``version`` moves
        when any changed. Returns how many did."""
        changed = self.symbols[row, col] != symbol
        if changed.any():
            self.symbols[row[changed], col[changed]] = np.broadcast_to(symbol, row.shape)[
                changed]
            self.version += 1
        return int(np.count_nonzero(changed))

    def event_codes(self) -> np.ndarray:
        """Per cell the code a step into it reports: its task symbol, -1 for none (unseen
        cells included) -- ``VectorSim``'s ``codes``."""
        return np.where(self.symbols > NO_EVENT, self.symbols, -1)

    def to_dict(self) -> dict:
        return {'walls': [''.join('#' if w else '.' for w in row) for row in self.walls],
                'symbols': self.symbols.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> MapModel:
        walls = data['walls']
        if not walls or any(len(row) != len(walls[0]) or set(row) - {'#', '.'}
                            for row in walls):
            raise ValueError('map model walls must be equal-length rows of "#" and "."')
        return cls(np.array([[c == '#' for c in row] for row in walls], dtype=bool),
                   np.array(data['symbols'], dtype=np.int64))

    @classmethod
    def from_grid(cls, grid, task=None) -> MapModel:
        """The walls of a ``sapientino_contract.maps.GridMap`` (what its ``map`` topic carries);
        nothing learned yet -- or, given the ``automaton_monitor.task.Task``, every free cell's
        symbol read off the map's colours (a recorded map, the true map of a probe)."""
        model = cls(np.asarray(grid.blocked_grid, dtype=bool))
        if task is not None:
            for col, row in grid.free_cells():
                model.symbols[row, col] = task.symbol_index(grid.colour_at(col, row))
        return model


class Lookahead:
    """Greedy actions from an H-step lookahead through ``model`` (see the module docstring).

    ``next_state``, ``reward``, ``terminal``: the task's tables ``[n_states, n_symbols]``.
    """

    def __init__(self, model: MapModel, next_state: np.ndarray, reward: np.ndarray,
                 terminal: np.ndarray, extent: Extent, horizon: int, margin: float,
                 gamma: float, idle_penalty: float = 0.0, dyn=None, n_actions: int = 5) -> None:
        if horizon < 1:
            raise ValueError(f'lookahead horizon must be >= 1, got {horizon}')
        if margin < 0:
            raise ValueError(f'lookahead margin must be >= 0, got {margin}')
        check_extent(model, extent)
        self.model = model
        self.next_state, self.reward, self.terminal = task_tables(next_state, reward, terminal)
        self.extent = extent
        self.horizon = int(horizon)
        self.margin = float(margin)
        self.gamma = float(gamma)
        self.idle_penalty = float(idle_penalty)
        self.dyn = dyn or Dynamics(v_max=extent.v_max)
        self.n_actions = n_actions
        # Every action sequence, row-major: sequences[j, k] = the k-th action of sequence j.
        self.sequences = np.array(list(itertools.product(range(n_actions), repeat=horizon)),
                                  dtype=np.int64)
        self.sim = ModelSim(model, self.dyn)

    def pose(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The robots' poses from their features (:func:`snapped_pose`)."""
        return snapped_pose(obs, self.extent, self.dyn)

    def actions(self, values: Values, obs: np.ndarray, dfa_state: np.ndarray,
                safe: np.ndarray | None = None) -> np.ndarray:
        """Actions int64 ``[B]`` for observations ``[B, 6]`` in DFA states ``[B]``; ``safe``:
        bool ``[B, n_actions]``, the first actions allowed at all (crm_agent.shield)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, 6)
        u = np.asarray(dfa_state, dtype=np.int64).reshape(-1)
        n, n_seq = obs.shape[0], self.sequences.shape[0]
        q_now = values(obs, u)
        if safe is None:
            allowed = q_now >= q_now.max(axis=1, keepdims=True) - self.margin   # [B, A]
        else:   # the trust region among the shield's safe first actions
            best = np.where(safe, q_now, -np.inf).max(axis=1, keepdims=True)
            allowed = safe & (q_now >= best - self.margin)
        robot, seq = np.nonzero(allowed[:, self.sequences[:, 0]])           # candidate pairs
        x, y, theta, v = self.pose(obs)
        sim = self.sim.start(x[robot], y[robot], theta[robot], v[robot])
        eu = u[robot]
        done = np.zeros(robot.shape[0], dtype=bool)
        score = np.zeros(robot.shape[0])
        discount = 1.0
        for k in range(self.horizon):
            before = (sim.x, sim.y, sim.theta_deg, sim.v)
            codes = sim.step(np.where(done, 4, self.sequences[seq, k]))
            symbol = np.where(codes >= 0, codes, NO_EVENT)
            idle = ((sim.x == before[0]) & (sim.y == before[1]) & (sim.theta_deg == before[2])
                    & (sim.v == before[3]))
            step_reward = self.reward[eu, symbol] - self.idle_penalty * idle
            score += np.where(done, 0.0, discount * step_reward)
            ended = self.terminal[eu, symbol]
            eu = np.where(done, eu, self.next_state[eu, symbol])
            done |= ended
            discount *= self.gamma
        leaf = values(map_state_features(sim.x, sim.y, sim.theta_deg, sim.v, self.extent), eu)
        score += np.where(done, 0.0, discount * leaf.max(axis=1))
        table = np.full((n, n_seq), -np.inf)
        table[robot, seq] = score
        return self.sequences[table.argmax(axis=1), 0]


def task_tables(next_state, reward, terminal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The task's tables ``[n_states, n_symbols]`` as the models here use them: next state
    int64, reward float64, terminal bool."""
    return (np.asarray(next_state, dtype=np.int64), np.asarray(reward, dtype=np.float64),
            np.asarray(terminal, dtype=bool))


def check_extent(model: MapModel, extent: Extent) -> None:
    """Raise ValueError unless ``model`` has the extent's size."""
    if (model.cols, model.rows) != (extent.width, extent.height):
        raise ValueError(f'map model is {model.cols} x {model.rows} cells, the extent '
                         f'{extent.width} x {extent.height}')


def snapped_pose(obs: np.ndarray, extent: Extent, dyn: Dynamics
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Poses (column, row, heading degrees, speed) from features ``[B, 6]``, snapped where
    float32 rounding would change what the dynamics do next: headings within 1e-3 degrees of a
    multiple of the turn, speeds within 1e-4 of a multiple of the acceleration, positions
    within 1e-5 of the border onto it (a heading of 4e-7 degrees along the top border would
    cross it)."""
    x, y, theta, v = pose_from_features(obs, extent)
    snapped = np.round(theta / dyn.turn_deg) * dyn.turn_deg
    theta = np.where(np.abs(theta - snapped) < 1e-3, snapped % 360.0, theta)
    snapped = np.round(v / dyn.accel) * dyn.accel
    v = np.where(np.abs(v - snapped) < 1e-4, np.round(snapped, 12), v)
    v = np.clip(v, dyn.v_min, dyn.v_max)
    for coord, top in ((x, extent.width - 1.0), (y, extent.height - 1.0)):
        coord[np.abs(coord) < 1e-5] = 0.0
        coord[np.abs(coord - top) < 1e-5] = top
    return x, y, theta, v


def symbol_of_table(table: np.ndarray, next_state: np.ndarray, reward: np.ndarray,
                    decision: np.ndarray) -> int | None:
    """The task symbol a step's counterfactual table (``dfa/step``: one row ``[u_next, reward,
    terminal, success]`` per DFA state) shows, from the task's tables: the first symbol whose
    next state and reward agree in every decision state; ``None`` when none does (a monitor
    with other rules). Symbols that agree everywhere act alike, so the first one serves."""
    table = np.asarray(table, dtype=np.float64)
    decision = np.asarray(decision, dtype=np.int64)
    want_next = np.rint(table[decision, 0]).astype(np.int64)[:, None]
    agree = ((np.asarray(next_state)[decision] == want_next)
             & np.isclose(np.asarray(reward)[decision], table[decision, 1][:, None], atol=1e-6))
    match = np.flatnonzero(agree.all(axis=0))
    return int(match[0]) if match.size else None


def walls_from_occupancy(width: int, height: int, data) -> np.ndarray:
    """Walls bool ``[rows, cols]`` in map coordinates (row 0 at the top) from an OccupancyGrid's
    data (rows along +y_ros, bottom map row first; occupancy >= 50 = wall, -1 unknown = free)."""
    grid = np.asarray(data, dtype=np.int64).reshape(height, width)
    return grid[::-1] >= 50


def attach_lookahead(learner, model: MapModel | None, task, extent: Extent, dyn=None):
    """Give ``learner`` the lookahead its ``config.lookahead`` asks for (``task``: an
    ``automaton_monitor.task.Task``, its tables); ``None`` (plain greedy) when the config asks
    for none or there is no model. Returns what was attached. The same model gives it the
    shield ``config.shield`` asks for when the task has a failure state
    (``learner.shield``, crm_agent.shield) and the value prior ``config.map_prior`` asks for
    (``learner.prior``, crm_agent.map_prior)."""
    config = learner.config
    learner.extent = extent      # the loop breaker's poses (crm_agent.loop_breaker)
    if config.lookahead <= 0 or model is None:
        learner.lookahead = None
    else:
        learner.lookahead = Lookahead(model, task.next_state, task.reward, task.terminal,
                                      extent, config.lookahead, config.lookahead_margin,
                                      config.gamma, config.idle_penalty, dyn, learner.n_actions)
    from crm_agent.map_prior import map_prior_for   # it imports this module
    learner.prior = map_prior_for(model, task, extent, config.gamma, config.map_prior,
                                  config.prior_living_cost, config.prior_actions, dyn)
    from crm_agent.value_ceiling import value_ceiling_for   # it imports this module
    learner.ceiling = (value_ceiling_for(model, task, extent, config.gamma)
                       if config.value_ceiling else None)
    learner.shield = None
    if config.shield > 0 and model is not None:
        from crm_agent.shield import Shield   # it imports this module
        failure = np.array([u in task.dfa.failure for u in range(task.dfa.n_states)])
        if failure.any():
            learner.shield = Shield(model, task.next_state, task.terminal, failure, extent,
                                    config.shield, dyn, learner.n_actions)
    return learner.lookahead
