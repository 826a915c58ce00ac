"""Greedy evaluation that measures a policy, not one path (issue 7). No ROS here.

The simulator is deterministic, so one greedy episode from the fixed start is a single
trajectory. The protocol: greedy episodes from ``n_random`` (100) random starts -- free,
uncoloured cells, headings multiples of ``turn_deg`` (30 degrees), drawn with a fixed
evaluation seed so every evaluation of every run uses the same starts -- plus the map's fixed
start (initial cell, heading 90). All episodes run at once on a :class:`VectorSim`.

"Solved" means a greedy success rate of at least 95 % over those ``n_random + 1`` episodes.
With a task that has failure states (a colour to avoid) it also counts the episodes that ended
in one: the goal for such a task is that no evaluation start ever does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable, NamedTuple

import numpy as np

from sapientino_contract.dynamics import Dynamics
from sapientino_contract.features import Extent, map_state_features
from sapientino_contract.vector_sim import VectorSim, random_starts

#: The evaluation starts are the same for every run: drawn from this seed.
EVAL_SEED = 20240607
SOLVED_SUCCESS = 0.95

Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""obs float32 [B, 6], dfa_state int64 [B] -> actions int64 [B]."""


@dataclass
class EvalResult:
    """Outcome of one evaluation (lengths in steps; a failed episode counts its full length)."""

    success_rate: float           # over all episodes (random starts + the fixed start)
    random_success_rate: float    # over the random starts only
    mean_length: float            # over all episodes, failures included
    mean_success_length: float    # over successful episodes (nan if none)
    fixed_start_success: bool
    fixed_start_length: int
    episodes: int
    failures: int = 0             # episodes that ended in a failure state of the task's DFA
    failure_rate: float = 0.0     # failures / episodes

    @property
    def solved(self) -> bool:
        return self.success_rate >= SOLVED_SUCCESS

    def to_dict(self) -> dict:
        data = asdict(self)
        data['solved'] = self.solved
        return data


def evaluation_starts(grid, dyn, n_random: int = 100, eval_seed: int = EVAL_SEED
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, theta_deg) of the fixed start (index 0) and ``n_random`` random starts."""
    x, y, theta = random_starts(grid, dyn, np.random.default_rng(eval_seed), n_random)
    col, row = grid.initial_cell
    return (np.concatenate([[float(col)], x]), np.concatenate([[float(row)], y]),
            np.concatenate([[90.0], theta]))


class Rollouts(NamedTuple):
    """Per-episode outcome of :func:`rollouts` (arrays over the starts)."""

    success: np.ndarray  # bool [n]
    length: np.ndarray   # int64 [n]: steps taken; a failed episode counts its full length
    failure: np.ndarray  # bool [n]: the episode ended in a failure state (not the time limit)


StepHook = Callable[[int, object, np.ndarray, np.ndarray, np.ndarray], None]
"""(step, sim after the step, dfa_state before it, actions, active mask) -> None."""


def rollouts(policy: Policy, grid, task, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
             dyn=None, max_steps: int = 500, on_step: StepHook | None = None) -> Rollouts:
    """Greedy episodes of ``policy`` from the starts ``(x, y, theta)``, all at once, until goal,
    failure or ``max_steps``; ``on_step`` sees every step (diagnostics)."""
    dyn = dyn or Dynamics()
    extent = Extent(grid.cols, grid.rows, dyn.v_max)
    n = x.shape[0]
    sim = VectorSim(grid, dyn, n)
    symbol_of_code = np.append(task.symbol_index_for_colours(grid.colour_names), 0)  # -1 -> 0
    codes = sim.reset(np.arange(n), x, y, theta)
    # Step 0 as the monitor does it: the start cell's colour event from the initial state.
    start = (np.full(n, task.initial), symbol_of_code[codes])
    u = task.next_state[start].copy()
    done = task.terminal[start].copy()
    success = task.success[start].copy()
    length = np.zeros(n, dtype=np.int64)
    for step in range(max_steps):
        if done.all():
            break
        obs = map_state_features(sim.x, sim.y, sim.theta_deg, sim.v, extent)
        actions = np.asarray(policy(obs, u), dtype=np.int64)
        # Finished robots keep being stepped (cheaper than compacting) but are not counted.
        symbol = symbol_of_code[sim.step(np.where(done, 4, actions))]
        active = ~done
        if on_step is not None:
            on_step(step, sim, u, actions, active)
        length[active] += 1
        success[active] = task.success[u[active], symbol[active]]
        done[active] = task.terminal[u[active], symbol[active]]
        u = np.where(active, task.next_state[u, symbol], u)
    return Rollouts(success.astype(bool), length, done & ~success)


def evaluate(policy: Policy, grid, task, dyn=None, n_random: int = 100,
             eval_seed: int = EVAL_SEED, max_steps: int = 500) -> EvalResult:
    """Run the greedy ``policy`` from every evaluation start until goal, failure or time limit.

    ``task`` is an ``automaton_monitor.task.Task`` (its numpy tables); ``grid`` a ``GridMap``.
    """
    dyn = dyn or Dynamics()
    x, y, theta = evaluation_starts(grid, dyn, n_random, eval_seed)
    n = x.shape[0]
    ok, length, failed = rollouts(policy, grid, task, x, y, theta, dyn, max_steps)
    return EvalResult(
        success_rate=float(ok.mean()), random_success_rate=float(ok[1:].mean()) if n > 1 else
        float(ok[0]), mean_length=float(length.mean()),
        mean_success_length=float(length[ok].mean()) if ok.any() else float('nan'),
        fixed_start_success=bool(ok[0]), fixed_start_length=int(length[0]), episodes=n,
        failures=int(failed.sum()), failure_rate=float(failed.mean()))
