#!/usr/bin/env python3
"""Where the learned values leave the map prior, evaluation by evaluation (a diagnostic, not a
test).

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/value_drift.py \\
        gen07_12x10_never3 --episodes 190 --dfa-state 1 --cells 0,9 2,9 4,2 8,2 10,9 11,6'

Trains one headless run as ``bench.py`` does (the map and task of a generated-suite or seed
map, seed ``--seed``, the benchmark's evaluation schedule; ``--dqn FIELD=VALUE``,
``--random-start-speed`` and ``--later-starts`` as there) and after every evaluation prints one JSON line: the greedy success, the map model's version, and
for each of ``--cells`` (column,row; the robot at rest, the values averaged over the twelve
headings) in DFA state ``--dfa-state`` the greedy Q-value of the policy network with the prior
(``q``) and the prior's own (``prior``; per action: its best action's). Where ``q`` moves far
from ``prior`` while the map model's version stays, the network, not the model, changed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

BENCH_DIR = Path(__file__).resolve().parent
if str(BENCH_DIR) not in sys.path:
    sys.path.insert(0, str(BENCH_DIR))

from bench import (Job, parse_dqn_overrides, start_shares, suite_maps,  # noqa: E402
                   trainer_options)


def parse_cell(text: str) -> tuple[int, int]:
    try:
        col, row = (int(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'cell {text!r}: expected COLUMN,ROW') from None
    return col, row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('map', help='a map of the generated or the seed suite')
    parser.add_argument('--episodes', type=int, default=0, help="default: the map's target")
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--dfa-state', type=int, default=1)
    parser.add_argument('--cells', type=parse_cell, nargs='+', required=True)
    parser.add_argument('--dqn', action='append', default=[], metavar='FIELD=VALUE')
    parser.add_argument('--random-start-speed', type=float, default=None, metavar='SHARE',
                        help="as bench.py's (default: the headless trainer's)")
    parser.add_argument('--later-starts', type=float, default=None, metavar='SHARE',
                        help="as bench.py's (default: the headless trainer's)")
    args = parser.parse_args(argv)
    entries = {m.name: m for m in suite_maps('generated') + suite_maps('seed')}
    if args.map not in entries:
        parser.error(f'{args.map!r} is not a map of the generated or the seed suite')
    entry = entries[args.map]

    import torch

    from crm_agent.dqn import DQNConfig
    from sapientino_contract.features import map_state_features
    from sapientino_train.headless_trainer import HeadlessTrainer

    torch.set_num_threads(1)
    try:
        share, later = start_shares(args.random_start_speed, args.later_starts)
        dqn = parse_dqn_overrides(args.dqn)
    except ValueError as err:
        parser.error(str(err))
    job = Job(entry.name, 'crm', args.seed, args.episodes or entry.target, eval_every=10,
              eval_starts=100, max_episode_steps=500, out='', dqn=dqn,
              random_start_speed=share, map_file=entry.map, task=entry.task,
              later_starts=later)
    trainer = HeadlessTrainer(trainer_options(job, ''), DQNConfig.from_dict(dict(dqn)))
    for col, row in args.cells:
        if not (0 <= col < trainer.grid.cols and 0 <= row < trainer.grid.rows) or \
                trainer.grid.blocked_grid[row][col]:
            parser.error(f'cell {col},{row} is not a free cell of {args.map}')
    if not 0 <= args.dfa_state < trainer.task.dfa.n_states:
        parser.error(f'--dfa-state {args.dfa_state}: the task has {trainer.task.dfa.n_states}')
    headings = np.arange(0.0, 360.0, trainer.dyn.turn_deg)
    cols = np.repeat([float(c) for c, _ in args.cells], headings.size)
    rows = np.repeat([float(r) for _, r in args.cells], headings.size)
    theta = np.tile(headings, len(args.cells))
    evaluate = HeadlessTrainer._evaluate

    def evaluate_and_report(self, wall_start):
        result = evaluate(self, wall_start)
        obs = map_state_features(cols, rows, theta, np.zeros_like(cols), self.extent)
        u = np.full(cols.size, args.dfa_state, dtype=np.int64)
        q = self.learner.policy_values(obs, u).max(axis=1)
        prior = self.learner.prior.values(obs, u) if self.learner.prior is not None else \
            np.zeros(cols.size)
        prior = prior.max(axis=1) if prior.ndim == 2 else prior
        per_cell = lambda v: [round(float(x), 3) for x in v.reshape(len(args.cells), -1).mean(1)]
        print(json.dumps({'episode': self.finished, 'success': round(result.success_rate, 3),
                          'model_version': self.map_model.version,
                          'cells': [f'{c},{r}' for c, r in args.cells],
                          'q': per_cell(q), 'prior': per_cell(prior)}), flush=True)
        return result

    HeadlessTrainer._evaluate = evaluate_and_report
    trainer.run()
    return 0


if __name__ == '__main__':
    sys.exit(main())
