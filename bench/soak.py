#!/usr/bin/env python3
"""Soak: N robots train through the ROS graph with the recorder for M minutes (not a test).

Runs ``./run.sh --robots N`` (every node its own process, lockstep DDS, the recorder on) for
``--minutes``, samples every node's resident memory (``VmRSS`` from /proc) every
``--sample-every`` seconds, then stops the run with Ctrl-C (the agent saves, the recorder
closes the bag) and reports:

* each node's memory when training has begun (the first finished episode), at the end, and the
  growth; the agent's growth is set against the replay buffer's (its arrays are preallocated
  with ``np.zeros``, whose pages become resident as they are first written: 80 bytes per
  stored experience, up to ``buffer_size``);
* misaligned steps and restarted episodes (the agent's ``summary.json``);
* bag completeness: per robot the counts of ``odom``, ``colour`` and ``dfa/step`` in the bag,
  which are equal when nothing was lost (one of each per step, step 0 included).

    bash -c 'source scripts/setup_env.sh && sapi_setup && nice -n 10 python bench/soak.py \\
        --robots 8 --minutes 20'

Prints a markdown report and writes ``--out`` (JSON).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from graph_runs import ROOT, node_processes, rss_mib, stop_group

SOAK_NODES = ('sim_node', 'monitor_node', 'agent_node', 'recorder_node')
#: Bytes one stored experience occupies in the replay buffer's arrays (obs and next_obs: 6
#: float32 each; dfa_state, action, next_dfa_state: int64; reward, terminal: float32).
EXPERIENCE_BYTES = 2 * 6 * 4 + 3 * 8 + 2 * 4


def episodes_logged(run_dir: Path) -> int:
    path = run_dir / 'episodes.csv'
    return max(0, len(path.read_text().splitlines()) - 1) if path.exists() else 0


def bag_counts(bag: Path, robots: int) -> dict[str, dict[str, int]]:
    from sapientino_bag.bag_reader import BagReader

    counts: dict[str, int] = {}
    for message in BagReader(bag).messages():
        counts[message.topic] = counts.get(message.topic, 0) + 1
    names = [''] if robots == 1 else [f'robot{i}' for i in range(1, robots + 1)]
    return {name or '/': {topic: counts.get(f'/{name}/{topic}' if name else f'/{topic}', 0)
                          for topic in ('odom', 'colour', 'dfa/step')} for name in names}


def soak(args: argparse.Namespace) -> dict:
    work = Path(args.work or tempfile.mkdtemp(prefix='soak_')).resolve()
    work.mkdir(parents=True, exist_ok=True)
    run_dir, bag_dir = work / 'run', work / 'bags'
    argv = [str(ROOT / 'run.sh'), '--map', args.map, '--robots', str(args.robots),
            '--episodes', '1000000', '--max-episode-steps', str(args.max_episode_steps),
            '--seed', str(args.seed), '--random-start', '--run-dir', str(run_dir),
            '--bag-dir', str(bag_dir), '--agent-param', 'eval_every:=0']
    for param in args.agent_param:
        argv += ['--agent-param', param]
    log = open(work / 'run_sh.log', 'w')  # noqa: SIM115 - the child's output
    started = time.monotonic()
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    samples: dict[str, list[tuple[float, float]]] = {}
    first: dict[str, float] = {}
    try:
        while episodes_logged(run_dir) < 1:
            if proc.poll() is not None:
                raise SystemExit(f'soak: run.sh ended early; see {work / "run_sh.log"}')
            if time.monotonic() - started > 600:
                raise SystemExit('soak: no episode finished within 10 minutes')
            time.sleep(1.0)
        training_from = time.monotonic()
        deadline = training_from + 60.0 * args.minutes
        while True:
            now = time.monotonic()
            for label, pid in node_processes(run_dir, SOAK_NODES).items():
                value = rss_mib(pid)
                if value is not None:
                    samples.setdefault(label, []).append((round(now - training_from, 1),
                                                          round(value, 1)))
                    first.setdefault(label, value)
            if now >= deadline or proc.poll() is not None:
                break
            time.sleep(min(args.sample_every, max(0.0, deadline - now)))
        ended_early = proc.poll() is not None
    finally:
        stop_group(proc, signal.SIGINT)   # Ctrl-C: the agent saves, the recorder closes the bag
        log.close()
    summary = json.loads((run_dir / 'summary.json').read_text())
    bags = [p for p in bag_dir.iterdir() if p.is_dir()]
    counts = bag_counts(bags[0], args.robots) if bags else {}
    memory = {label: {'start_mib': points[0][1], 'end_mib': points[-1][1],
                      'max_mib': max(v for _, v in points),
                      'growth_mib': round(points[-1][1] - points[0][1], 1)}
              for label, points in sorted(samples.items())}
    buffer_mib = summary['replay_buffer'] * EXPERIENCE_BYTES / 2 ** 20
    return {
        'robots': args.robots, 'minutes': args.minutes, 'map': args.map,
        'ended_early': ended_early, 'wall_s': round(time.monotonic() - started, 1),
        'episodes': summary['episodes'], 'env_steps': summary['env_steps'],
        'steps_per_s': summary['steps_per_s'], 'replay_buffer': summary['replay_buffer'],
        'replay_buffer_mib': round(buffer_mib, 1),
        'misaligned_steps': summary['misaligned_steps'],
        'restarted_episodes': summary['restarted_episodes'],
        'memory': memory, 'bag_counts': counts,
        'bag_complete': all(len(set(c.values())) == 1 for c in counts.values()) and bool(counts),
        'samples': samples, 'work': str(work),
    }


def report(result: dict) -> str:
    lines = [f'Soak: {result["robots"]} robots, {result["minutes"]} min of training on '
             f'{result["map"]} with the recorder ({result["episodes"]} episodes, '
             f'{result["env_steps"]} env steps, {result["steps_per_s"]} steps/s)', '',
             '| node | RSS at start (MiB) | at end | max | growth |', '|---|---|---|---|---|']
    for label, m in result['memory'].items():
        lines.append(f'| {label} | {m["start_mib"]} | {m["end_mib"]} | {m["max_mib"]} | '
                     f'{m["growth_mib"]:+} |')
    lines += ['', f'replay buffer at the end: {result["replay_buffer"]} experiences = '
                  f'{result["replay_buffer_mib"]} MiB of its preallocated arrays in use',
              f'misaligned steps: {result["misaligned_steps"]}; restarted episodes: '
              f'{result["restarted_episodes"]}', '',
              '| robot | odom | colour | dfa/step | equal |', '|---|---|---|---|---|']
    for robot, c in result['bag_counts'].items():
        lines.append(f'| {robot} | {c["odom"]} | {c["colour"]} | {c["dfa/step"]} | '
                     f'{"yes" if len(set(c.values())) == 1 else "NO"} |')
    if result['ended_early']:
        lines.append('\nrun.sh ended before the time was up: see the log in ' + result['work'])
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='bench/soak.py', description=__doc__.split('\n')[0])
    parser.add_argument('--robots', type=int, default=8)
    parser.add_argument('--minutes', type=float, default=20.0,
                        help='training time after the first finished episode')
    parser.add_argument('--map', default='map2_easy')
    parser.add_argument('--max-episode-steps', type=int, default=200)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--sample-every', type=float, default=10.0, metavar='S',
                        help='seconds between memory samples')
    parser.add_argument('--agent-param', action='append', default=[], metavar='NAME:=VALUE')
    parser.add_argument('--work', default=None, help='output folder (default: a temp folder)')
    parser.add_argument('--out', default=None, help='write the result as JSON here')
    args = parser.parse_args(argv)
    result = soak(args)
    print(report(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + '\n')
    return 0 if result['bag_complete'] and result['misaligned_steps'] == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
