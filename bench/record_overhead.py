#!/usr/bin/env python3
"""What recording every topic costs: lockstep training throughput with and without the recorder.

Runs ``./run.sh --episodes N --seed S`` (the recorder records all topics) and the same command
with ``--no-record``, alternating the two ``--pairs`` times (recorded first in even pairs, last
in odd ones) so that the shared machine's changing load falls on both alike. The seed makes
both runs do the same work (same episodes, env steps and gradient updates; checked). The
throughput is the agent's own ``steps_per_s`` from each run's ``summary.json`` (env steps per
second of training wall time, gradient steps included). While a run goes on, this script samples
the CPU time (user + system, s) of each node process from ``/proc``, so the recorder's own cost
is visible too.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/record_overhead.py'

Overhead = 1 - mean(recorded steps/s) / mean(not recorded steps/s); target <= 10 % (issue 5).
Prints a markdown table and writes ``<work-dir>/record_overhead.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

import yaml

from graph_runs import ROOT, rotating_order, run_graph

NODES = ('recorder_node', 'sim_node', 'monitor_node', 'agent_node')
TARGET = 0.10
STEP_TOPICS = ('/odom', '/colour', '/dfa/step')


def run_once(work: Path, label: str, record: bool, args: argparse.Namespace) -> dict:
    """One ``./run.sh`` run; returns its summary numbers and the nodes' CPU seconds."""
    run_dir = work / label
    argv = [str(ROOT / 'run.sh'), '--map', args.map, '--episodes', str(args.episodes),
            '--seed', str(args.seed), '--max-episode-steps', str(args.max_episode_steps),
            '--run-dir', str(run_dir), '--bag-dir', str(work / 'bags' / label)]
    if not record:
        argv.append('--no-record')
    run = run_graph('record_overhead', label, argv, run_dir, work / f'{label}.log',
                    args.timeout, NODES, poll_s=0.5)
    summary = run.summary
    result = {'label': label, 'record': record, 'steps_per_s': summary['steps_per_s'],
              'env_steps': summary['env_steps'], 'updates': summary['updates'],
              'agent_wall_s': summary['wall_time_s'], 'launcher_wall_s': run.wall_s,
              'cpu_s': run.cpu_s}
    if record:
        bags = list((work / 'bags' / label).glob('*/metadata.yaml'))
        if len(bags) != 1:
            raise SystemExit(f'record_overhead: {label}: no finalised bag in {work / "bags"}')
        info = yaml.safe_load(bags[0].read_text())['rosbag2_bagfile_information']
        result['bag_messages'] = info['message_count']
        counts = {t['topic_metadata']['name']: t['message_count']
                  for t in info['topics_with_message_count']}
        # Lockstep: one odom, colour and dfa/step record per step (resets included), so equal
        # counts mean the recorder lost none of them.
        result['bag_steps'] = {t: counts.get(t, 0) for t in STEP_TOPICS}
        result['complete'] = len(set(result['bag_steps'].values())) == 1
        result['bag_bytes'] = sum(p.stat().st_size for p in bags[0].parent.glob('*.mcap'))
    print(f'  {label:<10} {result["steps_per_s"]:7.1f} steps/s  {result["env_steps"]} steps  '
          f'cpu {result["cpu_s"]}', flush=True)
    return result


def summarise(runs: list[dict]) -> dict:
    recorded = [r['steps_per_s'] for r in runs if r['record']]
    plain = [r['steps_per_s'] for r in runs if not r['record']]
    ratios = []
    for pair in (runs[i:i + 2] for i in range(0, len(runs), 2)):
        by_mode = {r['record']: r['steps_per_s'] for r in pair}
        ratios.append(by_mode[True] / by_mode[False])
    overhead = 1.0 - statistics.mean(recorded) / statistics.mean(plain)
    recorder_cpu = [r['cpu_s'].get('recorder_node') for r in runs if r['record']]
    return {'recorded_steps_per_s': recorded, 'not_recorded_steps_per_s': plain,
            'overhead': round(overhead, 4),
            'overhead_median_of_pairs': round(1.0 - statistics.median(ratios), 4),
            'recorder_cpu_s': recorder_cpu, 'target': TARGET, 'met': overhead <= TARGET}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--pairs', type=int, default=3,
                        help='recorded / not recorded pairs, order alternating (default: 3)')
    parser.add_argument('--episodes', type=int, default=20, help='episodes per run (default: 20)')
    parser.add_argument('--max-episode-steps', type=int, default=500,
                        help="time limit per episode (default: 500, run.sh's default)")
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--map', default='map2_easy')
    parser.add_argument('--timeout', type=float, default=600.0,
                        help='give up a run after this many s (default: 600)')
    parser.add_argument('--work-dir', type=Path, default=None,
                        help='where runs and bags go (default: a temporary folder)')
    args = parser.parse_args(argv)
    if args.pairs < 1 or args.episodes < 1:
        parser.error('--pairs and --episodes must be at least 1')
    work = (args.work_dir or Path(tempfile.mkdtemp(prefix='record_overhead_'))).resolve()
    work.mkdir(parents=True, exist_ok=True)
    print(f'record_overhead: {args.pairs} pairs of ./run.sh --map {args.map} --episodes '
          f'{args.episodes} --seed {args.seed} [--no-record]; runs in {work}', flush=True)

    runs = [run_once(work, f'{pair}_{mode}', mode == 'rec', args)
            for pair, mode in rotating_order(('rec', 'norec'), args.pairs)]
    work_done = {(r['env_steps'], r['updates']) for r in runs}
    if len(work_done) != 1:
        print(f'record_overhead: warning: runs did different work (env steps, updates): '
              f'{sorted(work_done)}', file=sys.stderr)
    result = summarise(runs)

    print('\n| run | recorder | env steps | agent wall (s) | steps/s | recorder CPU (s) | '
          'bag messages (odom = colour = dfa/step) |')
    print('|---|---|---|---|---|---|---|')
    for r in runs:
        bag = ''
        if r['record']:
            bag = f'{r["bag_messages"]} ({"yes" if r["complete"] else "NO"}: ' \
                  f'{"/".join(str(n) for n in r["bag_steps"].values())})'
        print(f'| {r["label"]} | {"on" if r["record"] else "off"} | {r["env_steps"]} | '
              f'{r["agent_wall_s"]} | {r["steps_per_s"]} | '
              f'{r["cpu_s"].get("recorder_node", "")} | {bag} |')
    print(f'\noverhead {result["overhead"]:.1%} (mean steps/s '
          f'{statistics.mean(result["recorded_steps_per_s"]):.1f} recorded vs '
          f'{statistics.mean(result["not_recorded_steps_per_s"]):.1f} not); median over pairs '
          f'{result["overhead_median_of_pairs"]:.1%}; target <= {TARGET:.0%}: '
          f'{"met" if result["met"] else "NOT met"}')
    (work / 'record_overhead.json').write_text(json.dumps({'runs': runs, **result}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
