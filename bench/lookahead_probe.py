"""Evaluate checkpoints with a chosen lookahead (docs/crm_agent.md, "Lookahead").

Loads each checkpoint with ``lookahead`` and ``lookahead_margin`` overridden and runs the
benchmark's greedy evaluation (100 random starts + the fixed start, 500 steps). The model the
lookahead steps through is the checkpoint's own map model, or with ``--true-map`` (and for
checkpoints older than the map model) the map itself: its walls and every cell's colour.

    python bench/lookahead_probe.py --map map3_hard --horizon 3 --margin 0.02 \\
        bench_out_pa/runs/map3_hard_crm_s{0,1,2,3,4,5}/checkpoints/last.pt

``--margin inf`` = no trust region; ``--horizon 0`` = plain greedy.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace


def probe(path: str, map_name: str, horizon: int, margin: float, use_true_map: bool) -> dict:
    from automaton_monitor.task import Task
    from crm_agent.checkpoint import load_checkpoint
    from crm_agent.loop_breaker import rollout_policy
    from sapientino_train.evaluation import evaluate
    from crm_agent.lookahead import MapModel, attach_lookahead
    from sapientino_contract.dynamics import Dynamics
    from sapientino_contract.maps import load_map

    stored = load_checkpoint(path)
    config = replace(stored.learner.config, lookahead=horizon,
                     lookahead_margin=1e9 if math.isinf(margin) else margin)
    loaded = load_checkpoint(path, config=config)
    grid = load_map(map_name)
    task = Task.from_description(loaded.dfa_description)
    dyn = Dynamics(v_max=loaded.extent.v_max)
    model = loaded.map_model
    if use_true_map or model is None:
        model = MapModel.from_grid(grid, task)
    attach_lookahead(loaded.learner, model, task, loaded.extent, dyn)
    result = evaluate(rollout_policy(loaded.learner), grid, task, dyn)
    return {'checkpoint': path, 'horizon': horizon, 'margin': margin,
            'model': 'true map' if model is not loaded.map_model else 'checkpoint',
            'success_rate': round(result.success_rate, 4),
            'mean_length': round(result.mean_length, 2),
            'fixed_start_success': result.fixed_start_success,
            'fixed_start_length': result.fixed_start_length}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('checkpoints', nargs='+')
    parser.add_argument('--map', required=True, help='seed map the checkpoints were trained on')
    parser.add_argument('--horizon', type=int, default=3)
    parser.add_argument('--margin', type=float, default=0.02, help='inf = no trust region')
    parser.add_argument('--true-map', action='store_true',
                        help="look ahead through the map itself, not the checkpoint's model")
    args = parser.parse_args(argv)
    import torch
    # the trainer's one thread: at another count greedy choices between near-equal Q-values
    # can flip (docs/experiments.md, 2026-12-24)
    torch.set_num_threads(1)
    rows = [probe(p, args.map, args.horizon, args.margin, args.true_map)
            for p in args.checkpoints]
    for row in rows:
        print(json.dumps(row), flush=True)
    lengths = [r['fixed_start_length'] for r in rows]
    print(f'fixed-start lengths {lengths}, mean {sum(lengths) / len(lengths):.2f}; success '
          f'{min(r["success_rate"] for r in rows):.0%}..{max(r["success_rate"] for r in rows):.0%}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
