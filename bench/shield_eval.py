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

``--values`` (a diagnostic) values states by the map prior alone, or by the prior at the
lookahead's leaves only, instead of by the policy network with the prior: what acting on the
agent's map model alone would do, against what the network adds.

``--table`` adds a markdown table at the end: a row per checkpoint, a column per setting, each
cell ``success % / failure-state entries / fixed-start length`` with the length as a multiple
of the planner's optimum where the run's benchmark folder has it (``planner.json`` beside
``runs/``, written by ``bench.py``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import torch

from automaton_monitor.task import Task
from crm_agent.checkpoint import load_checkpoint
from crm_agent.lookahead import attach_lookahead
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.maps import load_map
from crm_agent.loop_breaker import rollout_policy
from sapientino_train.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[1]


def run_of(checkpoint: Path) -> Path:
    """The run folder of a checkpoint, ``<out>/runs/<map>_<config>_s<seed>/checkpoints/*``."""
    return checkpoint.parent.parent


def map_name_of(checkpoint: Path) -> str:
    return run_of(checkpoint).name.rsplit('_', 2)[0]


def map_of(checkpoint: Path, suite_dir: Path) -> str:
    name = map_name_of(checkpoint)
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
    parser.add_argument('--loop-resolutions', type=float, nargs='+', default=None,
                        help='loop breaker pose resolutions (cells; 0 = exact states only) to '
                             'act with (default: the stored one)')
    parser.add_argument('--values', nargs='+', choices=VALUES, default=['network'],
                        help='what greedy acting values states by: the policy network with the '
                             'map prior (network, as trained), the map prior alone (prior: '
                             'every action of a state ties, so the lookahead over the map model '
                             'decides: planning on what the agent knows of the map), or the '
                             'network for the lookahead\'s first actions and the prior alone at '
                             'its leaves (prior-leaves); a diagnostic of what the network adds')
    parser.add_argument('--suite-dir', default=str(ROOT / 'bench' / 'generated_suite'))
    parser.add_argument('--table', action='store_true',
                        help='end with a markdown table of every checkpoint and setting')
    parser.add_argument('--threads', type=int, default=1,
                        help='torch (and numpy BLAS) CPU threads; default 1, as train_headless '
                             'and bench.py train and evaluate: another count sums the network\'s '
                             'products in another order, which can flip a greedy choice between '
                             'near-equal Q-values and so the outcome of a start')
    args = parser.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))   # before a learner is built: it sets BLAS's
    rows = []
    for path in map(Path, args.checkpoints):
        grid = load_map(map_of(path, Path(args.suite_dir)))
        for horizon, breaker, ahead, margin, resolution, values in itertools.product(
                args.horizons, args.break_loops, args.lookaheads or [None],
                args.margins or [None], args.loop_resolutions or [None], args.values):
            loaded = load_checkpoint(path)
            learner = loaded.learner
            trained_with = learner.config.shield
            if ahead is not None:
                learner.config.lookahead = ahead
            if margin is not None:
                learner.config.lookahead_margin = margin
            if resolution is not None:
                learner.config.loop_resolution = resolution
            task = Task.from_description(loaded.dfa_description)
            learner.config.shield = horizon
            learner.config.break_loops = breaker == 'on'
            attach_lookahead(learner, loaded.map_model, task, loaded.extent,
                             Dynamics(v_max=loaded.extent.v_max))
            value_by(learner, values)
            result = evaluate(rollout_policy(learner), grid, task,
                              Dynamics(v_max=loaded.extent.v_max))
            row = {'checkpoint': str(path), 'trained_with_shield': trained_with,
                   'shield': horizon, 'break_loops': breaker,
                   'lookahead': learner.config.lookahead,
                   'margin': learner.config.lookahead_margin,
                   'loop_resolution': learner.config.loop_resolution, 'values': values,
                   'success': round(result.success_rate, 3),
                   'failures': result.failures,
                   'mean_length': round(result.mean_length, 1),
                   'fixed_start_success': result.fixed_start_success,
                   'fixed_start_length': result.fixed_start_length}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.table:
        print('\n' + table(rows))
    return 0


VALUES = ('network', 'prior', 'prior-leaves')


def value_by(learner, values: str) -> None:
    """Make ``learner``'s greedy acting value states by ``values`` (see ``--values``)."""
    if values == 'network':
        return
    if learner.prior is None:
        raise SystemExit(f'--values {values}: the checkpoint has no map prior (map_prior 0 or '
                         f'no map model)')
    network = learner.policy_values
    n_actions = learner.n_actions

    def prior(obs, dfa_state):    # [B, n_actions]: the state's prior value for every action
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, learner.q_net.obs_dim)
        value = learner.prior.values(obs, dfa_state)
        # a prior per action (crm_agent.action_prior) is [B, n_actions] already
        return value if value.ndim == 2 else np.repeat(value[:, None], n_actions, axis=1)

    if values == 'prior':
        learner.policy_values = prior
        return
    lookahead = learner.lookahead
    if lookahead is None:
        raise SystemExit('--values prior-leaves needs a lookahead (lookahead > 0)')
    plain = lookahead.actions

    def actions(_values, obs, dfa_state, safe=None):
        # Lookahead.actions values the robots' own states first (the trust region of first
        # actions), then the leaves: the network for the first call, the prior for the second.
        calls = iter((network, prior))
        return plain(lambda o, u: next(calls)(o, u), obs, dfa_state, safe)

    lookahead.actions = actions


def planner_optimum(checkpoint: Path) -> int | None:
    """The planner's fixed-start optimum of the checkpoint's map, from the ``planner.json``
    of its benchmark folder (``<out>/runs/<run>/checkpoints/<file>``); None without one."""
    path = run_of(checkpoint).parent.parent / 'planner.json'
    if not path.is_file():
        return None
    name = map_name_of(checkpoint)
    for key, entry in json.loads(path.read_text()).items():
        if key.split('@')[0] == name and entry.get('steps'):
            return int(entry['steps'])
    return None


def table(rows: list[dict]) -> str:
    """Markdown: a row per checkpoint, a column per (shield, loop breaker, lookahead, margin)."""
    def setting(row):
        return (row['shield'], row['break_loops'], row['lookahead'], row['margin'],
                row['loop_resolution'], row.get('values', 'network'))

    settings = list(dict.fromkeys(setting(r) for r in rows))
    checkpoints = list(dict.fromkeys(r['checkpoint'] for r in rows))
    cells = {(r['checkpoint'], setting(r)): r for r in rows}
    head = ['run'] + [f'shield {h}, loop breaker {b} ({r}), lookahead {a} ({m})'
                      + ('' if v == 'network' else f', values: {v}')
                      for h, b, a, m, r, v in settings]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for checkpoint in checkpoints:
        optimum = planner_optimum(Path(checkpoint))
        out = [run_of(Path(checkpoint)).name]
        for key in settings:
            row = cells.get((checkpoint, key))
            if row is None:
                out.append('-')
                continue
            length = row['fixed_start_length']
            fixed = ('fixed start failed' if not row['fixed_start_success'] else
                     f'{length / optimum:.2f} x' if optimum else f'{length} steps')
            out.append(f"{100 * row['success']:.0f} % / {row['failures']} / {fixed}")
        lines.append('| ' + ' | '.join(out) + ' |')
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
