"""A value prior from the map model: Q = network + the value of a cell-level plan (no ROS).

Why: the network starts at zero everywhere and learns a state's value only as TD backups carry
it back from the colours; on a large map, and where a forbidden colour stands between the robot
and its goal, the values far from the goal stay flat for many episodes (the greedy policy
dithers at rest, LEFT/RIGHT alternating with Q-values within a few hundredths). What the agent
already knows gives a first guess of those values: the walls, the cells where it has seen a
colour (the lookahead's :class:`~crm_agent.lookahead.MapModel`) and the task's tables.

:class:`MapPrior` solves the task on the cell graph by value iteration, with the robot's own
time: a cell move takes ``k = 1 / v_max`` steps at top speed (no robot gets there sooner). From
DFA state ``u`` in cell ``c`` a move to a free 4-neighbour ``c'`` pays the task's living cost
``reward[u, no event]`` for its first ``k - 1`` steps and then ``reward[u, symbol(c')]`` for
the step that enters ``c'`` (discounted by ``gamma`` per step), goes to
``next_state[u, symbol(c')]`` and ends there when that is terminal; the rest is discounted by
``gamma ** k``. Staying put forever pays the living cost at every step,
``reward[u, no event] / (1 - gamma)`` (0 in a task without one), and so does wandering: a cell
no robot has entered counts as no event, so colours never seen add nothing and, until the
goal's colour has been seen, the prior is the value of staying, the same in every cell.

Why not value staying at 0 and a move at one step's reward (the first version, kept as
``living_cost=False``, ``DQNConfig.prior_living_cost``, for runs made with it): with a living
cost, a colour some ten cells away is then worth less than 0 on the generated maps, staying
beats every path, and the prior was flat (no guidance, for the greedy plan and for training)
wherever the next colour was far (docs/experiments.md, 2026-12-24, "planning on the map model
alone"). Counted in steps, a path is worth ``stay + gamma ** t * (what it earns - stay)``
after ``t`` steps: it beats staying whenever it earns more than staying, however far it goes.
``prior(obs, u)`` is
``weight`` times the value of arriving in the cells around the position (the step's event and
``V`` after it, :meth:`MapPrior.arrival`), interpolated bilinearly between cell centres.

The learner's Q-values are the network's plus the prior, everywhere: the TD targets bootstrap
from them, the network learns the residual, greedy actions, the lookahead and the published
Q-values see their sum. That is potential-based shaping with the prior as the potential, in the
form of Wiewiora (2003, "Potential-based shaping and Q-value initialization are equivalent"):
it leaves the optimal policy unchanged. The plain argmax of one state is the network's own (the
prior is the same for every action); what moves is what the targets learn.
"""

from __future__ import annotations

import numpy as np

from crm_agent.lookahead import NO_EVENT, MapModel, check_extent, task_tables
from sapientino_contract.features import OBS_DIM, Extent

#: The four cell moves (row, column).
_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


def free_moves(free: np.ndarray, dr: int, dc: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every move by ``(dr, dc)`` from a free cell to a free cell of the grid ``free`` (bool
    ``[rows, cols]``): the source rows and columns, then the target rows and columns."""
    rows, cols = free.shape
    src_r, src_c = np.nonzero(free)
    dst_r, dst_c = src_r + dr, src_c + dc
    inside = (dst_r >= 0) & (dst_r < rows) & (dst_c >= 0) & (dst_c < cols)
    src_r, src_c, dst_r, dst_c = (a[inside] for a in (src_r, src_c, dst_r, dst_c))
    ok = free[dst_r, dst_c]
    return tuple(a[ok] for a in (src_r, src_c, dst_r, dst_c))


def solve_cell_plan(stay: np.ndarray, shape: tuple[int, int], moves: list) -> np.ndarray:
    """Value iteration of a plan on a cell graph: V float64 ``[n_states, rows, cols]``, the
    best of staying put forever (``stay[u]``) and every move ``(src_r, src_c, dst_r, dst_c,
    u_next, gain, discount)``, which from the source cells pays ``gain`` ``[n_states, k]`` and
    then ``discount`` ``[n_states, k]`` (0 where the move ends the task) times V of ``u_next``
    ``[n_states, k]`` at the target cells."""
    n_states = stay.shape[0]
    stay = np.broadcast_to(stay[:, None, None], (n_states,) + tuple(shape))
    value = stay.copy()
    for _ in range(n_states * shape[0] * shape[1] + 1):
        best = stay.copy()                    # staying put, forever
        for src_r, src_c, dst_r, dst_c, u_next, gain, discount in moves:
            q = gain + discount * value[u_next, dst_r[None], dst_c[None]]   # [n_states, k]
            # each (row, column) appears once per move, so a fancy-index update is exact
            best[:, src_r, src_c] = np.maximum(best[:, src_r, src_c], q)
        if np.allclose(best, value, rtol=0.0, atol=1e-9):
            return best
        value = best
    return value


class SeenColourPlan:
    """A plan's table solved from the colours ``model`` (a :class:`MapModel`) has seen:
    ``solve(codes)`` with the task symbol entering each cell gives (0 = none, so a colour no
    robot has seen gives no event), solved again only when those codes change."""

    def __init__(self, model: MapModel, solve) -> None:
        self.model, self._solve = model, solve
        self._version = -1
        self.codes: np.ndarray | None = None
        self._table: np.ndarray | None = None
        self.recomputed = 0                      # how often it was solved

    def table(self) -> np.ndarray:
        """The table for the model as it is now."""
        if self._version != self.model.version or self._table is None:
            self._version = self.model.version
            codes = np.where(self.model.symbols > NO_EVENT, self.model.symbols, NO_EVENT)
            if self._table is None or not np.array_equal(codes, self.codes):
                self.codes, self._table = codes, self._solve(codes)
                self.recomputed += 1
        return self._table


class MapPrior:
    """``values(obs, u)``: float32 ``[B]``, ``weight`` times the cell plan's value (module
    docstring); recomputed when the colours the model has seen change.

    ``next_state``, ``reward``, ``terminal``: the task's tables ``[n_states, n_symbols]``.
    """

    def __init__(self, model: MapModel, next_state: np.ndarray, reward: np.ndarray,
                 terminal: np.ndarray, extent: Extent, gamma: float, weight: float = 1.0,
                 living_cost: bool = True) -> None:
        if weight <= 0:
            raise ValueError(f'map prior weight must be > 0, got {weight}')
        check_extent(model, extent)
        self.model = model
        self.next_state, self.reward, self.terminal = task_tables(next_state, reward, terminal)
        self.extent = extent
        self.weight = float(weight)
        gamma = self.gamma = float(gamma)
        steps = 1.0 / extent.v_max                # the steps of a cell move at top speed
        self.cell_discount = gamma ** steps
        self.living_cost = bool(living_cost)
        living = self.reward[:, NO_EVENT]         # what a step without an event pays, per state
        if not self.living_cost:                  # the first rule: staying 0, one step's reward
            living, steps_before_entry = np.zeros_like(living), 0.0
        else:
            steps_before_entry = steps - 1.0
        # staying put forever; and a cell move: the living cost of its first steps, then the
        # reward of the step that enters the cell (its event's), discounted over those steps
        self.stay = living * discounted_steps(gamma, np.inf)
        self.move_cost = living * discounted_steps(gamma, steps_before_entry)
        self.entry_discount = gamma ** steps_before_entry
        self._plan = SeenColourPlan(
            model, lambda codes: (self.weight * self.solve(codes)).astype(np.float32))
        self._arrival: np.ndarray | None = None
        self._arrival_of: np.ndarray | None = None
        self._flat_of = self._flat = self._free = None

    @property
    def recomputed(self) -> int:
        """How often the plan was solved (for tests)."""
        return self._plan.recomputed

    def table(self) -> np.ndarray:
        """``weight * V`` float32 ``[n_states, rows, cols]`` for the model as it is now."""
        return self._plan.table()

    def solve(self, symbols: np.ndarray) -> np.ndarray:
        """V float64 ``[n_states, rows, cols]`` by value iteration on the cell graph (free cells;
        walls the value of staying), ``symbols`` the task symbol a step into each cell gives
        (0 = none)."""
        walls = self.model.walls
        rows, cols = walls.shape
        free = ~walls
        # Per move: the cells it can be made from, and what entering the target cell does.
        moves = []
        for dr, dc in _MOVES:
            src_r, src_c, dst_r, dst_c = free_moves(free, dr, dc)
            sym = symbols[dst_r, dst_c]
            entry = (self.move_cost[:, None]
                     + self.entry_discount * self.reward[:, sym])   # [n_states, k]
            moves.append((src_r, src_c, dst_r, dst_c, self.next_state[:, sym],
                          entry, self.cell_discount * ~self.terminal[:, sym]))
        return solve_cell_plan(self.stay, (rows, cols), moves)

    def arrival(self) -> np.ndarray:
        """``weight *`` the value of arriving in each cell in each DFA state, the step's event
        included: ``reward[u, s] + g * (not terminal) * V[next_state[u, s], cell]`` with ``s``
        the cell's symbol; float64 ``[n_states, rows, cols]``, NaN on walls."""
        solved = self.table()
        if self._arrival is None or self._arrival_of is not solved:
            table = solved.astype(np.float64) / self.weight
            sym = self._plan.codes
            n_states = table.shape[0]
            u = np.arange(n_states)[:, None, None]
            u_next = self.next_state[u, sym[None]]
            rows, cols = np.indices(sym.shape)
            arrival = self.reward[u, sym[None]] + self.cell_discount * ~self.terminal[
                u, sym[None]] * table[u_next, rows[None], cols[None]]
            arrival[:, self.model.walls] = np.nan
            self._arrival, self._arrival_of = self.weight * arrival, solved
        return self._arrival

    def values(self, obs: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
        """The prior float32 ``[B]`` of observations ``[B, 6]`` in DFA states ``[B]``: the
        :meth:`arrival` values of the four cell centres around the position, bilinearly
        interpolated (walls left out), so that it rises as a robot moves towards a better
        cell and falls towards a forbidden one within a cell too."""
        arrival = self.arrival()
        if self._flat_of is not arrival:
            self._flat = np.nan_to_num(arrival).ravel()
            self._free = (~np.isnan(arrival)).astype(np.float64).ravel()
            self._flat_of = arrival
        rows, cols = arrival.shape[1:]
        f = np.asarray(obs, dtype=np.float64).reshape(-1, OBS_DIM)
        # map coordinates as sapientino_contract.features.pose_from_features has them
        x = np.clip((f[:, 0] + 1.0) / 2.0 * max(cols - 1, 1), 0.0, cols - 1.0)
        y = np.clip((rows - 1) - (f[:, 1] + 1.0) / 2.0 * max(rows - 1, 1), 0.0, rows - 1.0)
        u = np.asarray(dfa_state, dtype=np.int64).reshape(-1)
        c0 = np.minimum(x.astype(np.int64), max(cols - 2, 0))     # x >= 0: floor
        r0 = np.minimum(y.astype(np.int64), max(rows - 2, 0))
        fx, fy = x - c0, y - r0
        c1, r1 = np.minimum(c0 + 1, cols - 1), np.minimum(r0 + 1, rows - 1)
        base = u * (rows * cols)
        index = np.stack([base + r0 * cols + c0, base + r0 * cols + c1,
                          base + r1 * cols + c0, base + r1 * cols + c1])
        w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
        w = w * self._free[index]
        weight = w.sum(0)
        total = (w * self._flat[index]).sum(0)
        own = self._flat[base + np.rint(y).astype(np.int64) * cols
                         + np.rint(x).astype(np.int64)]
        return np.where(weight > 1e-9, total / np.maximum(weight, 1e-9), own).astype(
            np.float32)


def map_prior_for(model: MapModel | None, task, extent: Extent, gamma: float, weight: float,
                  living_cost: bool = True, per_action: bool = False, dyn=None):
    """The prior ``weight`` asks for (``task``: an ``automaton_monitor.task.Task``): a
    :class:`MapPrior`, or with ``per_action`` a :class:`crm_agent.action_prior.ActionPrior`
    over it stepping ``dyn`` (the contract's dynamics at the extent's top speed when None);
    None for weight 0 or no model."""
    if weight <= 0 or model is None:
        return None
    prior = MapPrior(model, task.next_state, task.reward, task.terminal, extent, gamma, weight,
                     living_cost)
    if per_action:
        from crm_agent.action_prior import ActionPrior   # it imports this module
        return ActionPrior(prior, dyn)
    return prior


def discounted_steps(gamma: float, steps: float) -> float:
    """``sum(gamma ** i for i < steps)`` for a real ``steps`` (inf: forever). Undiscounted
    (``gamma`` 1), forever is a horizon of 1e6 steps: staying with a living cost is then far
    below any path, and finite."""
    if gamma >= 1.0:
        return 1e6 if np.isinf(steps) else steps
    return (1.0 - gamma ** steps) / (1.0 - gamma)
