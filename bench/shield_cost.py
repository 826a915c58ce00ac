#!/usr/bin/env python3
"""What a shield call costs, with and without the re-check near cell boundaries (a probe).

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/shield_cost.py'

On ``--map`` / ``--task`` (default gen13 of the generated suite, every colour known to the
model), :meth:`crm_agent.shield.Shield.safe` for the 101 evaluation starts at several speeds,
``--calls`` times each, alternating: ``before`` = no continuation counted as near a boundary
(the shield as it was before the re-check), ``after`` = the shield as it is. Prints ms per
call of 101 robots.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--map', default=str(ROOT / 'bench' / 'generated_suite' /
                                             'gen13_16x12_never4.txt'))
    parser.add_argument('--task', default='G(!yellow) & F(blue & X F(red & X F green))')
    parser.add_argument('--calls', type=int, default=20)
    args = parser.parse_args(argv)

    import crm_agent.shield as shield_module
    from automaton_monitor.task import Task
    from crm_agent.lookahead import MapModel
    from sapientino_contract.dynamics import Dynamics
    from sapientino_contract.features import Extent, map_state_features
    from sapientino_contract.maps import load_map
    from sapientino_train.evaluation import evaluation_starts

    grid, task = load_map(args.map), Task.from_task_string(args.task)
    model, extent = MapModel.from_grid(grid, task), Extent(grid.cols, grid.rows)
    x, y, theta = evaluation_starts(grid, Dynamics(), 100)
    failure = np.array([u in task.dfa.failure for u in range(task.dfa.n_states)])
    u = np.full(len(x), task.dfa.initial, dtype=np.int64)
    near = shield_module._near_boundary
    modes = {'before': lambda coord: np.zeros(coord.shape, dtype=bool), 'after': near}
    try:
        for speed in (0.0, 0.2, 0.3):
            obs = map_state_features(x, y, theta, np.full(x.shape, speed), extent)
            for _ in range(2):
                for mode, check in modes.items():
                    shield_module._near_boundary = check
                    shield = shield_module.Shield(model, task.next_state, task.terminal,
                                                  failure, extent, 3)
                    shield.safe(obs, u)
                    start = time.perf_counter()
                    for _ in range(args.calls):
                        shield.safe(obs, u)
                    ms = 1e3 * (time.perf_counter() - start) / args.calls
                    print(f'speed {speed}: {mode:6s} {ms:6.1f} ms per call of {len(x)} robots',
                          flush=True)
    finally:
        shield_module._near_boundary = near
    return 0


if __name__ == '__main__':
    sys.exit(main())
