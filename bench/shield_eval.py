#!/usr/bin/env python3
"""Greedy evaluation of checkpoints with the shield and the loop breaker on and off (a probe,
not a test).

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/shield_eval.py \\
        --horizons 0 3 bench_out_shield/runs/gen03_9x5_never3_crm_s0/checkpoints/last.pt ...'

For each checkpoint (a headless run of ``bench.py``: the map is read from the run's name,
``<map>_<config>_s<seed>``, in ``--suite-dir`` or else among the seed maps), each shield
horizon (0 = off), each ``--break-loops`` setting and each lookahead horizon and margin
(``--lookaheads``, ``--margins``; default the stored ones) it attaches the shield to the stored
learner (its map model as trained) and runs the evaluation protocol
(sapientino_train.evaluation: the fixed start and 100 random ones); one JSON line each:
success, failure-state entries, mean length. Separates what the shield and the loop breaker
(crm_agent.loop_breaker) do when acting from what they did to training.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

from automaton_monitor.task import Task
from crm_agent.checkpoint import load_checkpoint
from crm_agent.lookahead import attach_lookahead
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.maps import load_map
from crm_agent.loop_breaker import rollout_policy
from sapientino_train.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[1]


def map_of(checkpoint: Path, suite_dir: Path) -> str:
    run = checkpoint.parent.parent.name            # <map>_<config>_s<seed>
    name = run.rsplit('_', 2)[0]
    path = suite_dir / f'{name}.txt'
    return str(path) if path.exists() else name    # a seed map by its name


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('checkpoints', nargs='+')
    parser.add_argument('--horizons', type=int, nargs='+', default=[0, 3])
    parser.add_argument('--break-loops', nargs='+', choices=['on', 'off'], default=['on'],
                        help='greedy acting with the loop breaker, without, or both')
    parser.add_argument('--lookaheads', type=int, nargs='+', default=None,
                        help='lookahead horizons to act with (default: the stored one)')
    parser.add_argument('--margins', type=float, nargs='+', default=None,
                        help='lookahead margins to act with (default: the stored one)')
    parser.add_argument('--suite-dir', default=str(ROOT / 'bench' / 'generated_suite'))
    args = parser.parse_args(argv)
    for path in map(Path, args.checkpoints):
        grid = load_map(map_of(path, Path(args.suite_dir)))
        for horizon, breaker, ahead, margin in itertools.product(
                args.horizons, args.break_loops, args.lookaheads or [None],
                args.margins or [None]):
            loaded = load_checkpoint(path)
            learner = loaded.learner
            trained_with = learner.config.shield
            if ahead is not None:
                learner.config.lookahead = ahead
            if margin is not None:
                learner.config.lookahead_margin = margin
            task = Task.from_description(loaded.dfa_description)
            learner.config.shield = horizon
            learner.config.break_loops = breaker == 'on'
            attach_lookahead(learner, loaded.map_model, task, loaded.extent,
                             Dynamics(v_max=loaded.extent.v_max))
            result = evaluate(rollout_policy(learner), grid, task,
                              Dynamics(v_max=loaded.extent.v_max))
            print(json.dumps({'checkpoint': str(path), 'trained_with_shield': trained_with,
                              'shield': horizon, 'break_loops': breaker,
                              'lookahead': learner.config.lookahead,
                              'margin': learner.config.lookahead_margin,
                              'success': round(result.success_rate, 3),
                              'failures': result.failures,
                              'mean_length': round(result.mean_length, 1),
                              'fixed_start_success': result.fixed_start_success,
                              'fixed_start_length': result.fixed_start_length}), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
