"""Offline learning benchmark: a ./run.sh training run, its bag, train_offline, both evaluated.

1. ``./run.sh`` trains online through the ROS graph and records its bag (skipped with ``--bag``
   and ``--online-run`` to reuse a finished run); the agent also writes its own transitions.csv.
2. The bag's reconstruction is checked against the agent's transitions.csv: every transition the
   agent stored must come back with the same step, DFA state, action and features.
3. ``train_offline`` learns from the bag alone (CRM on, and with ``--no-crm-too`` also off).
4. The online agent's last checkpoint and the offline checkpoints get the same greedy evaluation
   (``sapientino_train.evaluation``: 100 random starts + the fixed start), printed as a table and
   written to ``OUT/offline_bench.json``.

    bash -c 'source scripts/setup_env.sh && sapi_setup && \
        python bench/offline_bench.py --map map2_easy --episodes 150 --out /tmp/offline_bench'
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from crm_agent.checkpoint import load_checkpoint
from crm_agent.crm import tables_from_task
from crm_agent.loop_breaker import rollout_policy
from sapientino_train.evaluation import evaluate
from sapientino_train.offline_trainer import (build_dataset, episode_transitions, main as train_main,
                                       read_bag, relabel_episode)

ROOT = Path(__file__).resolve().parents[1]


def greedy(checkpoint_path: Path, map_name: str, max_steps: int) -> dict:
    """The greedy evaluation of a checkpoint on ``map_name`` (the online/offline yardstick)."""
    from automaton_monitor.task import Task
    from sapientino_contract.maps import load_map

    checkpoint = load_checkpoint(checkpoint_path)
    task = Task.from_description(checkpoint.dfa_description)
    learner = checkpoint.learner
    result = evaluate(rollout_policy(learner), load_map(map_name), task,
                      max_steps=max_steps)
    return result.to_dict()


def check_against_agent_log(bag: Path, transitions_csv: Path) -> dict:
    """Compare the bag's reconstruction with what agent_node logged for each real step."""
    from automaton_monitor.task import Task
    from sapientino_contract.dynamics import Dynamics

    with transitions_csv.open() as stream:
        logged = {(int(r['monitor_episode']), int(r['step'])): r for r in csv.DictReader(stream)}
    (recording,) = read_bag(bag)
    task = Task.from_description(recording.description)
    tables = tables_from_task(task)
    dataset = build_dataset([recording], Dynamics(), use_crm=False)   # for the extent
    compared = action_mismatch = state_mismatch = worst_obs = 0.0
    found = set()
    for episode in recording.episodes:
        relabelled = relabel_episode(episode, task, tables)
        experiences, counts = episode_transitions(episode, relabelled, task, tables,
                                                  dataset.extent, Dynamics(), use_crm=False)
        # Step k -> k+1 is what the agent logs under the record of step k+1.
        for i, k in enumerate(counts['steps']):
            step = k + 1
            row = logged.get((episode.episode, step))
            if row is None:
                continue
            found.add((episode.episode, step))
            compared += 1
            action_mismatch += int(row['action']) != int(experiences.action[i])
            state_mismatch += int(row['dfa_state']) != int(experiences.dfa_state[i])
            obs = np.array(row['obs'].split(), dtype=np.float64)
            worst_obs = max(worst_obs, float(np.abs(obs - experiences.obs[i]).max()))
    return {'agent_logged': len(logged), 'compared': int(compared),
            'logged_but_not_reconstructed': len(set(logged) - found),
            'action_mismatches': int(action_mismatch), 'dfa_state_mismatches': int(state_mismatch),
            'max_feature_difference': worst_obs}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--map', default='map2_easy')
    parser.add_argument('--episodes', type=int, default=150, help='online training episodes')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--updates', type=int, default=20_000, help='offline DQN updates')
    parser.add_argument('--out', type=Path, default=Path('/tmp/offline_bench'))
    parser.add_argument('--bag', type=Path, default=None, help='reuse this bag (skip run.sh)')
    parser.add_argument('--online-run', type=Path, default=None,
                        help='run folder of the run that recorded --bag')
    parser.add_argument('--no-crm-too', action='store_true',
                        help='also train offline with CRM off')
    parser.add_argument('--offline-arg', action='append', default=[],
                        help='extra train_offline argument, repeatable (e.g. --tau=1.0)')
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict = {'map': args.map, 'episodes': args.episodes, 'seed': args.seed,
                    'updates': args.updates}

    if args.bag is None:
        run_dir, bag_root = args.out / 'online', args.out / 'bags'
        command = [str(ROOT / 'run.sh'), '--map', args.map, '--episodes', str(args.episodes),
                   '--seed', str(args.seed), '--run-dir', str(run_dir), '--bag-dir',
                   str(bag_root), '--agent-param', 'record_transitions:=true']
        print('$', ' '.join(command), flush=True)
        before = set(bag_root.iterdir()) if bag_root.is_dir() else set()
        start = time.monotonic()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        report['online_wall_s'] = round(time.monotonic() - start, 1)
        # --out may hold the bags of earlier runs: this run's is the one that is new.
        new_bags = sorted(set(bag_root.iterdir()) - before)
        if len(new_bags) != 1:
            raise SystemExit(f'offline_bench: expected one new bag in {bag_root}, found '
                             f'{len(new_bags)}')
        (bag,) = new_bags
    else:
        bag, run_dir = args.bag, args.online_run
    report['bag'] = str(bag)
    if run_dir is not None:
        report['online_summary'] = json.loads((run_dir / 'summary.json').read_text())
        if (run_dir / 'transitions.csv').exists():
            report['reconstruction_check'] = check_against_agent_log(
                bag, run_dir / 'transitions.csv')
            print('reconstruction vs agent_node transitions.csv:',
                  report['reconstruction_check'], flush=True)
        report['online'] = greedy(run_dir / 'checkpoints' / 'last.pt', args.map, 500)

    variants = [('offline_crm', [])] + ([('offline_no_crm', ['--no-crm'])]
                                        if args.no_crm_too else [])
    for name, extra in variants:
        out = args.out / name
        command = [str(bag), '--out', str(out), '--updates', str(args.updates), '--seed',
                   str(args.seed), '--map', args.map, *extra, *args.offline_arg]
        print('$ train_offline', ' '.join(command), flush=True)
        start = time.monotonic()
        if train_main(command) != 0:
            return 1
        report[f'{name}_wall_s'] = round(time.monotonic() - start, 1)
        summary = json.loads((out / 'summary.json').read_text())
        report['dataset'] = summary['dataset'] if name == 'offline_crm' else report['dataset']
        report[name] = greedy(out / 'checkpoints' / 'last.pt', args.map, 500)

    print()
    print(f'{"policy":<16} {"success":>8} {"random":>8} {"fixed":>6} {"mean len":>9}')
    for name in ('online', *(v for v, _ in variants)):
        if name in report:
            r = report[name]
            print(f'{name:<16} {r["success_rate"]:>8.1%} {r["random_success_rate"]:>8.1%} '
                  f'{"ok" if r["fixed_start_success"] else "fail":>6} {r["mean_length"]:>9.1f}')
    (args.out / 'offline_bench.json').write_text(json.dumps(report, indent=2) + '\n')
    print(f'\nwritten {args.out / "offline_bench.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
