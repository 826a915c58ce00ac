"""Reference optimum: breadth-first search over the robot dynamics times the task DFA.

No ROS here. The yardstick for path quality in the benchmark (issue 7): the fewest steps from a
start state to the step that reaches the DFA's accepting state without ever entering a failure
state. Any task DFA: colour sequences, either order (``F blue & F green``), a colour avoided
until another (``!red U blue``) or throughout (``G(!yellow) & F blue``); a task whose goal cannot
be reached without a failure state gets ``steps = None`` (proved unsolvable within
``max_steps``, which the map generator relies on).

Search. Every action costs one step, so breadth-first search over the product state
``(x, y, theta, v, dfa_state)`` finds the fewest steps. The successors are computed with
:class:`sapientino_contract.vector_sim.VectorSim` (bit-identical to
:func:`sapientino_contract.dynamics.step`)
on a whole BFS layer at once, and the DFA steps through the task's numpy tables
(``next_state / terminal / success[u, symbol]``). States that enter a failure state are dropped
(the episode ends there); the first layer with a successful transition gives the answer.

Resolution. Positions are not on a lattice: ``x`` moves by ``v cos(theta)`` with ``v`` in
``{0, .1, .2, .3, .4}`` and ``theta`` a multiple of 30 degrees, so reachable coordinates are
``x0 + 0.05 (a + b sqrt 3)`` for integers a, b, a set that is dense in the plane. States are
therefore deduplicated on a rounded key: ``(round(x / res), round(y / res), heading index,
speed index, dfa_state)`` with ``res = position_resolution`` cells (default 0.05; heading and
speed are exact: multiples of ``turn_deg`` and ``accel``). The first state that reaches a key
(fewest steps, then action order) represents it; later states with the same key are pruned.

Guarantee. The returned path is a real trajectory (its states are exact simulator states, and
:func:`verify_plan` re-simulates it with the scalar ``dynamics.step``), so ``steps`` is an
**upper bound** on the true optimum. It is **exact** when no pruned state differed from its
key's representative (``merged == 0`` in the layers before the goal: then the key is injective
on the states reached and the search is plain BFS); ``PlanResult.exact`` says which. Pruning a
state that is within ``res / 2`` of an already-reached one can only lose a path that exploits
that sub-resolution offset, so the gap shrinks with ``res``; :func:`kinematic_lower_bound`
gives a matching lower bound (straight-line distances through the colour cells, full
acceleration, walls ignored), so ``lower_bound <= optimum <= steps``.

Clearance. ``plan(..., clearance=c)`` with ``c > 0`` answers a different question, for
diagnosis only: the fewest steps of a path whose every state after the start (but the last,
which ends the episode) keeps the robot's centre at least ``c`` cells from every wall cell's
square and from the edges of the area the centre is clamped to (so it never touches a wall or
the border). How many steps an optimum gains by grazing walls shows how much of a learner's
gap to it is precision rather than a longer route (``bench/clearance_optima.py``). The
yardstick is always ``c = 0`` (the simulator's rules).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sapientino_contract.dynamics import Action, Dynamics, RobotState, start_event, step
from sapientino_contract.maps import GridMap
from sapientino_contract.vector_sim import VectorSim

#: Default position resolution of the search key, cells.
DEFAULT_RESOLUTION = 0.05
#: Two exact coordinates closer than this (cells, m/s) are the same state (float noise).
_SAME_STATE_TOL = 1e-9
#: Refuse key spaces larger than this (bytes of the visited table).
_MAX_KEYS = 400_000_000


class TaskTables(Protocol):
    """What the planner needs of :class:`automaton_monitor.task.Task` (numpy tables)."""

    next_state: np.ndarray
    terminal: np.ndarray
    success: np.ndarray

    def symbol_index(self, colour_event: str | None) -> int: ...


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one search. ``steps`` is None when the goal is not reachable in max_steps."""

    steps: int | None
    """Fewest steps found from the start to the accepting step (an upper bound, see module)."""
    actions: tuple[Action, ...]
    """One shortest action sequence (empty when ``steps`` is None or 0)."""
    exact: bool
    """True when no distinct state was merged into a key before the goal layer: steps is the
    exact optimum of the simulator."""
    lower_bound: int
    """Kinematic lower bound on the optimum (:func:`kinematic_lower_bound`)."""
    expanded: int
    """Number of product states expanded."""
    merged: int
    """Number of pruned states that differed from their key's representative."""
    resolution: float
    """Position resolution of the key, cells."""


def initial_dfa_state(task: TaskTables) -> int:
    """The task's initial DFA state (``Task.initial``, else its DFA's ``initial``, else 0)."""
    for owner in (task, getattr(task, 'dfa', None)):
        value = getattr(owner, 'initial', None)
        if isinstance(value, (int, np.integer)):
            return int(value)
    return 0


def plan(grid: GridMap, task: TaskTables, start: RobotState | None = None,
         dyn: Dynamics | None = None, resolution: float = DEFAULT_RESOLUTION,
         max_steps: int = 1000, clearance: float = 0.0) -> PlanResult:
    """Fewest steps from ``start`` (default: the map's start, heading 90, at rest) to the goal.

    ``resolution`` is the key's position resolution in cells (see the module docstring);
    ``clearance`` > 0 keeps every later state that far from walls and the border (module
    docstring, "Clearance"; 0 = the simulator's rules, the reference optimum).
    """
    dyn = dyn or Dynamics()
    if not resolution > 0.0 or not math.isfinite(resolution):
        raise ValueError(f'resolution must be a positive number of cells, got {resolution!r}')
    if not 0.0 <= clearance < math.inf:
        raise ValueError(f'clearance must be a non-negative number of cells, got {clearance!r}')
    if max_steps < 0:
        raise ValueError(f'max_steps must be >= 0, got {max_steps}')
    if start is None:
        col, row = grid.initial_cell
        start = RobotState(float(col), float(row), 90.0, 0.0)
    n_headings = round(360.0 / dyn.turn_deg)
    if abs(n_headings * dyn.turn_deg - 360.0) > 1e-9:
        raise ValueError(f'turn_deg={dyn.turn_deg} does not divide 360: headings are not a '
                         'finite set, the planner needs them to be')
    n_speeds = int(math.floor(dyn.v_max / dyn.accel + 1e-9)) + 1
    nx = int(math.floor((grid.cols - 1) / resolution + 0.5)) + 1
    ny = int(math.floor((grid.rows - 1) / resolution + 0.5)) + 1
    n_u = int(task.next_state.shape[0])
    n_keys = nx * ny * n_headings * n_speeds * n_u
    if n_keys > _MAX_KEYS:
        raise ValueError(f'resolution {resolution} on a {grid.cols} x {grid.rows} map with '
                         f'{n_u} DFA states needs {n_keys} keys (> {_MAX_KEYS}): coarsen it')
    lower = kinematic_lower_bound(grid, task, start, dyn)
    walls = wall_cells(grid) if clearance > 0.0 else None  # once, not per BFS layer

    # Colour code (-1 = none, else index into grid.colour_names) -> task symbol index.
    symbol_of_code = np.array([0] + [task.symbol_index(name) for name in grid.colour_names],
                              dtype=np.int64)
    next_state = np.asarray(task.next_state, dtype=np.int64)
    terminal = np.asarray(task.terminal, dtype=bool)
    success = np.asarray(task.success, dtype=bool)

    u0 = initial_dfa_state(task)
    event = start_event(grid, start)
    if event is not None:
        sym = task.symbol_index(event)
        if success[u0, sym]:
            return PlanResult(0, (), True, 0, 0, 0, resolution)
        if terminal[u0, sym]:
            return PlanResult(None, (), True, lower, 0, 0, resolution)
        u0 = int(next_state[u0, sym])

    def keys_of(x, y, theta, v, u):
        ix = np.rint(x / resolution).astype(np.int64)
        iy = np.rint(y / resolution).astype(np.int64)
        ih = np.rint(theta / dyn.turn_deg).astype(np.int64) % n_headings
        iv = np.rint(v / dyn.accel).astype(np.int64)
        return (((ix * ny + iy) * n_headings + ih) * n_speeds + iv) * n_u + u

    visited = np.zeros(n_keys, dtype=bool)
    rep_xyv = np.zeros((n_keys, 3), dtype=np.float64)
    x = np.array([start.x])
    y = np.array([start.y])
    theta = np.array([start.theta_deg % 360.0])
    v = np.array([start.v])
    u = np.array([u0], dtype=np.int64)
    k0 = keys_of(x, y, theta, v, u)
    visited[k0] = True
    rep_xyv[k0] = np.stack([x, y, v], axis=1)
    layers: list[tuple[np.ndarray, np.ndarray]] = []  # per depth: (parent index, action)
    expanded = 0
    merged = 0
    n_actions = len(Action)
    for depth in range(max_steps):
        n = x.size
        if n == 0:
            break
        expanded += n
        sim = VectorSim(grid, dyn, n * n_actions)
        sim.x = np.repeat(x, n_actions)
        sim.y = np.repeat(y, n_actions)
        sim.theta_deg = np.repeat(theta, n_actions)
        sim.v = np.repeat(v, n_actions)
        action = np.tile(np.arange(n_actions, dtype=np.int64), n)
        parent = np.repeat(np.arange(n, dtype=np.int64), n_actions)
        codes = sim.step(action)
        sym = symbol_of_code[codes + 1]
        uc = np.repeat(u, n_actions)
        won = success[uc, sym]
        if won.any():
            first = int(np.flatnonzero(won)[0])
            layers.append((parent, action))
            actions = _trace(layers, first)
            return PlanResult(depth + 1, actions, merged == 0, lower, expanded, merged,
                              resolution)
        alive = ~terminal[uc, sym]
        if clearance > 0.0:
            alive &= clearance_of(grid, sim.x, sim.y, walls) >= clearance
        un = next_state[uc, sym]
        keys = keys_of(sim.x, sim.y, sim.theta_deg, sim.v, un)
        candidates = np.flatnonzero(alive)
        keys_c = keys[candidates]
        # Keep the first candidate of each unseen key (BFS order: parent, then action).
        uniq, first_pos = np.unique(keys_c, return_index=True)
        fresh = ~visited[uniq]
        keep = candidates[np.sort(first_pos[fresh])]
        visited[keys[keep]] = True
        xyv = np.stack([sim.x, sim.y, sim.v], axis=1)
        rep_xyv[keys[keep]] = xyv[keep]
        # Pruned candidates that are not the same state as their representative.
        differs = np.abs(xyv[candidates] - rep_xyv[keys_c]).max(axis=1) > _SAME_STATE_TOL
        merged += int(differs.sum())
        layers.append((parent[keep], action[keep]))
        x, y, theta, v, u = sim.x[keep], sim.y[keep], sim.theta_deg[keep], sim.v[keep], un[keep]
    return PlanResult(None, (), merged == 0, lower, expanded, merged, resolution)


def wall_cells(grid: GridMap) -> np.ndarray:
    """(column, row) of every wall cell, float64 ``[K, 2]``."""
    return np.array([(c, r) for r in range(grid.rows) for c in range(grid.cols)
                     if grid.is_blocked(c, r)], dtype=np.float64).reshape(-1, 2)


def clearance_of(grid: GridMap, x: np.ndarray, y: np.ndarray,
                 walls: np.ndarray | None = None) -> np.ndarray:
    """Distance (cells) of robot centres ``(x, y)`` (map coordinates) to the nearest wall
    cell's square or edge of the clamping area ``[0, cols - 1] x [0, rows - 1]``
    (``walls``: :func:`wall_cells` of ``grid``, computed here when not given)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    distance = np.minimum.reduce([x, grid.cols - 1.0 - x, y, grid.rows - 1.0 - y])
    walls = wall_cells(grid) if walls is None else walls
    if walls.shape[0]:
        dx = np.maximum(np.abs(x[:, None] - walls[None, :, 0]) - 0.5, 0.0)
        dy = np.maximum(np.abs(y[:, None] - walls[None, :, 1]) - 0.5, 0.0)
        distance = np.minimum(distance, np.sqrt(dx * dx + dy * dy).min(axis=1))
    return distance


def _trace(layers: list[tuple[np.ndarray, np.ndarray]], index: int) -> tuple[Action, ...]:
    """Walk parent pointers back from ``index`` in the last layer to the start."""
    actions: list[Action] = []
    for parent, action in reversed(layers):
        actions.append(Action(int(action[index])))
        index = int(parent[index])
    return tuple(reversed(actions))


def verify_plan(grid: GridMap, task: TaskTables, start: RobotState,
                actions: tuple[Action, ...] | list[Action], dyn: Dynamics | None = None) -> bool:
    """Re-simulate ``actions`` with the scalar ``dynamics.step``: True when the last step (and
    only the last) reaches the goal without failing on the way."""
    dyn = dyn or Dynamics()
    u = initial_dfa_state(task)
    event = start_event(grid, start)
    if event is not None:
        sym = task.symbol_index(event)
        if task.success[u, sym]:
            return len(actions) == 0
        if task.terminal[u, sym]:
            return False
        u = int(task.next_state[u, sym])
    state = start
    for i, action in enumerate(actions):
        state, event = step(grid, dyn, state, action)
        sym = task.symbol_index(event)
        if task.success[u, sym]:
            return i == len(actions) - 1
        if task.terminal[u, sym]:
            return False
        u = int(task.next_state[u, sym])
    return False


def steps_to_cover(distance: float, dyn: Dynamics, v0: float = 0.0) -> int:
    """Fewest steps to travel ``distance`` cells starting at speed ``v0`` with full
    acceleration (speed after step i is ``min(v0 + i accel, v_max)``, the step moves by it)."""
    if distance <= 0.0:
        return 0
    if dyn.v_max <= 0.0:
        return math.inf  # type: ignore[return-value]
    covered, n, speed = 0.0, 0, v0
    while covered < distance - 1e-12:
        speed = min(speed + dyn.accel, dyn.v_max)
        covered += speed * dyn.dt
        n += 1
    return n


def _point_to_cell(px: float, py: float, cell: tuple[int, int]) -> float:
    """Distance from a point to the closed square of a cell (side 1, centred on the cell)."""
    dx = max(abs(px - cell[0]) - 0.5, 0.0)
    dy = max(abs(py - cell[1]) - 0.5, 0.0)
    return math.hypot(dx, dy)


def _cell_to_cell(a: tuple[int, int], b: tuple[int, int]) -> float:
    """Distance between the closed squares of two cells."""
    dx = max(abs(a[0] - b[0]) - 1.0, 0.0)
    dy = max(abs(a[1] - b[1]) - 1.0, 0.0)
    return math.hypot(dx, dy)


def kinematic_lower_bound(grid: GridMap, task: TaskTables, start: RobotState,
                          dyn: Dynamics | None = None) -> int:
    """A lower bound on the fewest steps: walls ignored, straight lines, full acceleration.

    Any successful trajectory visits a sequence of coloured cells whose colours drive the DFA
    to acceptance; its length is at least the sum of the distances between the squares of
    consecutive event cells (from the start point to the first). Dijkstra over (DFA state,
    event cell) gives the smallest such sum; :func:`steps_to_cover` turns it into steps.
    Returns a large number (10**9) when no colour sequence reaches the goal.
    """
    import heapq

    dyn = dyn or Dynamics()
    cells = [(c, r) for c, r in grid.free_cells() if grid.colour_at(c, r) is not None]
    u0 = initial_dfa_state(task)
    event = start_event(grid, start)
    if event is not None:
        sym = task.symbol_index(event)
        if task.success[u0, sym]:
            return 0
        u0 = int(task.next_state[u0, sym])
    goal = (-1, None)
    best: dict[tuple[int, tuple[int, int] | None], float] = {(u0, None): 0.0}
    # Entries (distance, tie-break counter, dfa_state, cell or None for the start point).
    queue: list[tuple[float, int, int, tuple[int, int] | None]] = [(0.0, 0, u0, None)]
    pushed = 0
    while queue:
        dist, _, u, at = heapq.heappop(queue)
        if (u, at) == goal:
            return steps_to_cover(dist, dyn, start.v)
        if dist > best.get((u, at), math.inf):
            continue
        for cell in cells:
            # Re-entering the same cell (leave, come back) costs ~0 here: a valid relaxation.
            sym = task.symbol_index(grid.colour_at(*cell))
            leg = _point_to_cell(start.x, start.y, cell) if at is None else _cell_to_cell(at, cell)
            if task.success[u, sym]:
                nxt = goal
            elif task.terminal[u, sym]:
                continue
            else:
                nxt = (int(task.next_state[u, sym]), cell)
            if dist + leg < best.get(nxt, math.inf):
                best[nxt] = dist + leg
                pushed += 1
                heapq.heappush(queue, (dist + leg, pushed, nxt[0], nxt[1]))
    return 10 ** 9
