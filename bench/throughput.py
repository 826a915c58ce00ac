#!/usr/bin/env python3
"""Training through the graph against its bounds, side by side in one run (issue 18).

Measured one after the other in the same run (so the machine's load is as similar as it gets):

* **relay**: the bare three-process relay with the lockstep message flow -- a client publishes
  ``cmd_vel``; a relay node (``bench/sim_bench.py --relay``) answers with ``odom`` + ``colour``;
  a monitor relay (this script, ``--monitor-relay``) turns every ``colour`` into a ``dfa/step``
  message of the real size; the client acts again once it holds odometry #k and record #k. No
  simulation, no DFA, no learning: what the three processes and DDS alone cost per step;
* **graph, no learning**: ``./run.sh`` on ``--map`` with ``learning_starts`` huge, no recorder;
* **graph, learning**: ``./run.sh`` at the default schedule (2 gradient steps per env step) for
  each robot count of ``--robots``, without and (``--recorder-robots``) with the recorder;
* **headless, 1 robot**: ``sapientino_train``'s headless trainer with one robot at the same
  schedule (the gradient steps' own bound);

then the issue's target ratios, each marked met / NOT met. The rates of the graph are the
agent's own (``summary.json``'s ``steps_per_s``: all robots, from the first episode to the
end); every run is a fixed-start training run of full-length episodes.

    bash -c 'source scripts/setup_env.sh && sapi_setup && nice -n 10 python bench/throughput.py'
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))

from robots_bench import stop  # noqa: E402  (bench/ is not a package)
from sim_bench import _step_qos, drive_lockstep  # noqa: E402

NO_LEARNING = 'learning_starts:=1000000000'


# -- the three-process relay ------------------------------------------------------------------

def run_monitor_relay(n_states: int) -> None:
    """Every ``colour`` answered with one ``dfa/step`` of the monitor's size (no DFA)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import Float64MultiArray, String

    from sapientino_contract.dfa_step import HEADER_LENGTH, encode_dfa_step

    rclpy.init()
    node = rclpy.create_node('bench_monitor_relay')
    qos = _step_qos()
    pub = node.create_publisher(Float64MultiArray, 'dfa/step', qos)
    table = np.zeros((n_states, 4))
    count = [0]

    def relay(_msg: String) -> None:
        count[0] += 1
        msg = Float64MultiArray()
        msg.layout.data_offset = HEADER_LENGTH
        msg.data = encode_dfa_step(0, count[0], 0, 0, -0.01, False, False, table)
        pub.publish(msg)

    node.create_subscription(String, 'colour', relay, qos)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def drive_relay(domain_id: int, steps: int, timeout: float = 60.0) -> float:
    """Client of the three-process relay: lockstep steps/s (cmd_vel -> odom + dfa/step)."""
    return drive_lockstep(domain_id, steps, timeout, reply='dfa/step', probe=True)


def measure_relay(steps: int, n_states: int) -> float:
    from sapientino_launch.process_group import ProcessGroup
    from sapientino_launch.ros_domain import reserve_domain

    lease = reserve_domain()
    env = dict(os.environ)
    env.update(lease.env())
    group = ProcessGroup(env=env)
    try:
        group.start('relay', [sys.executable, str(ROOT / 'bench' / 'sim_bench.py'), '--relay'])
        group.start('monitor_relay', [sys.executable, os.path.abspath(__file__),
                                      '--monitor-relay', str(n_states)])
        return drive_relay(lease.domain_id, steps)
    finally:
        group.stop()
        lease.release()


# -- ./run.sh and the headless trainer --------------------------------------------------------

def measure_graph(work: Path, label: str, map_name: str, robots: int, total_steps: int,
                  max_steps: int, seed: int, record: bool, agent_params: list[str],
                  root: Path = ROOT) -> dict:
    run_dir = work / label
    episodes = max(robots, total_steps // max_steps)
    argv = [str(root / 'run.sh'), '--map', map_name, '--robots', str(robots),
            '--episodes', str(episodes), '--max-episode-steps', str(max_steps),
            '--seed', str(seed), '--run-dir', str(run_dir),
            '--bag-dir', str(work / f'{label}_bags')]
    if not record:
        argv.append('--no-record')
    for param in ['eval_every:=0', 'checkpoint_every:=0', 'save_buffer:=false',
                  *agent_params]:
        argv += ['--agent-param', param]
    with open(work / f'{label}.log', 'w') as log:
        proc = subprocess.Popen(argv, cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            proc.wait(timeout=900)
        finally:
            stop(proc)
    summary = json.loads((run_dir / 'summary.json').read_text())
    return {'label': label, 'robots': robots, 'record': record, 'params': agent_params,
            'env_steps': summary['env_steps'], 'updates': summary['updates'],
            'misaligned': summary['misaligned_steps'], 'steps_per_s': summary['steps_per_s']}


def measure_headless(map_name: str, total_steps: int, max_steps: int, seed: int) -> dict:
    import torch

    from crm_agent.dqn import DQNConfig
    from sapientino_train.headless_trainer import TrainerOptions, train

    torch.set_num_threads(1)
    options = TrainerOptions(map=map_name, episodes=max(1, total_steps // max_steps), robots=1,
                             random_start=False, max_episode_steps=max_steps, eval_every=0,
                             eval_starts=0, seed=seed, tensorboard=False, quiet=True)
    started = time.monotonic()
    result = train(options, DQNConfig())
    return {'label': 'headless, 1 robot', 'env_steps': result.env_steps,
            'updates': result.updates, 'steps_per_s': result.sps,
            'wall_s': round(time.monotonic() - started, 1)}


# -- time to solved --------------------------------------------------------------------------

def measure_solve(work: Path, root: Path, map_name: str, seed: int, max_steps: int,
                  checkpoint_every: int, time_cap: float) -> dict:
    """``root``'s ``./run.sh`` (1 robot, random starts) until a checkpoint is solved.

    Every ``checkpoint_every`` training episodes the agent writes ``checkpoints/last.pt``; each
    new one is copied at once (with the time it was written) and evaluated in a thread of this
    process with :func:`sapientino_train.evaluation.evaluate` (greedy, 100 random starts + the
    fixed start), in order, so a slow evaluation delays the answer but not the measurement: the
    wall time reported is when the first solved checkpoint was written, from the launch."""
    import shutil
    import threading

    import torch

    from automaton_monitor.task import Task
    from crm_agent.checkpoint import CheckpointError, load_checkpoint
    from sapientino_contract.dynamics import Dynamics
    from sapientino_contract.maps import load_map
    from crm_agent.loop_breaker import rollout_policy
    from sapientino_train.evaluation import evaluate

    torch.set_num_threads(1)
    grid, dyn = load_map(map_name), Dynamics()
    label = f'solve_{root.name}_{map_name}_s{seed}'
    run_dir, copies = work / label, work / f'{label}_checkpoints'
    copies.mkdir(parents=True)
    argv = [str(root / 'run.sh'), '--map', map_name, '--episodes', '2000',
            '--max-episode-steps', str(max_steps), '--seed', str(seed), '--no-record',
            '--random-start', '--run-dir', str(run_dir)]
    for param in ['eval_every:=0', f'checkpoint_every:={checkpoint_every}',
                  'save_buffer:=false']:
        argv += ['--agent-param', param]
    pending: list[tuple[float, Path]] = []
    evaluations: list[dict] = []
    solved: list[dict] = []
    lock = threading.Condition()
    finished = threading.Event()

    def evaluator() -> None:
        while not finished.is_set():
            with lock:
                while not pending and not finished.is_set():
                    lock.wait(0.5)
                if not pending:
                    return
                wall, path = pending.pop(0)
            try:
                checkpoint = load_checkpoint(path)
            except CheckpointError:
                continue
            learner = checkpoint.learner
            task = Task.from_description(checkpoint.dfa_description)
            result = evaluate(rollout_policy(learner), grid, task, dyn)
            row = {'wall_s': round(wall, 1), 'episodes': learner.episodes,
                   'env_steps': learner.env_steps, 'success_rate': result.success_rate}
            evaluations.append(row)
            if result.solved and not solved:
                solved.append(row)
                finished.set()

    thread = threading.Thread(target=evaluator, daemon=True)
    thread.start()
    started = time.monotonic()
    with open(work / f'{label}.log', 'w') as log:
        proc = subprocess.Popen(argv, cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        checkpoint, seen, count = run_dir / 'checkpoints' / 'last.pt', 0.0, 0
        try:
            while (proc.poll() is None and not finished.is_set()
                   and time.monotonic() - started < time_cap):
                mtime = checkpoint.stat().st_mtime if checkpoint.exists() else 0.0
                if mtime != seen:
                    seen, count = mtime, count + 1
                    wall = time.monotonic() - started
                    copy = copies / f'{count:05d}.pt'
                    try:
                        shutil.copyfile(checkpoint, copy)
                    except OSError:
                        continue
                    with lock:
                        pending.append((wall, copy))
                        lock.notify()
                time.sleep(0.05)
        finally:
            stop(proc)
    # The checkpoints written before the stop are still evaluated (the first solved counts).
    with lock:
        lock.notify()
    while pending and not solved and thread.is_alive():
        time.sleep(0.2)
    finished.set()
    thread.join(timeout=120)
    return {'root': str(root), 'map': map_name, 'seed': seed,
            'solved': solved[0] if solved else None, 'evaluations': evaluations,
            'time_cap_s': time_cap}


def measure_headless_solve(map_name: str, seed: int, max_steps: int, every: int) -> dict:
    """The headless trainer, 1 robot, same evaluation every ``every`` episodes, until solved."""
    import torch

    from crm_agent.dqn import DQNConfig
    from sapientino_train import headless_trainer
    from sapientino_train.headless_trainer import TrainerOptions, train

    torch.set_num_threads(1)
    options = TrainerOptions(map=map_name, episodes=2000, robots=1, max_episode_steps=max_steps,
                             eval_every=every, seed=seed, stop_after_solved=1,
                             tensorboard=False, quiet=True)
    # The trainer's evaluations run inline (the graph's run beside it, in this process): their
    # time is measured and taken out, so both wall times are training time.
    evaluation_s = [0.0]
    inline = headless_trainer.evaluate

    def timed(*args, **kwargs):
        start = time.monotonic()
        try:
            return inline(*args, **kwargs)
        finally:
            evaluation_s[0] += time.monotonic() - start

    headless_trainer.evaluate = timed
    try:
        result = train(options, DQNConfig())
    finally:
        headless_trainer.evaluate = inline
    return {'map': map_name, 'seed': seed, 'episodes': result.first_solved_episode,
            'wall_s': round(result.wall_s - evaluation_s[0], 1),
            'wall_with_evaluations_s': result.wall_s, 'env_steps': result.first_solved_env_steps}


# -- the report -------------------------------------------------------------------------------

def targets(rates: dict) -> list[tuple[str, float, float, bool]]:
    """(target, measured, required, met) for each of the issue's rate targets."""
    rows = []
    relay, nolearn = rates.get('relay'), rates.get('nolearn')
    one, headless = rates.get('learn_1'), rates.get('headless')
    if relay and nolearn:
        rows.append(('./run.sh without learning / relay', nolearn / relay, 0.75, None))
    if one and relay and headless:
        rows.append(('./run.sh learning, 1 robot / min(relay, headless 1 robot)',
                     one / min(relay, headless), 0.8, None))
    if one and rates.get('learn_4'):
        rows.append(('4 robots / 1 robot, learning', rates['learn_4'] / one, 2.5, None))
    for n in (1, 2, 4):
        plain, recorded = rates.get(f'learn_{n}'), rates.get(f'learn_{n}_rec')
        if plain and recorded:
            rows.append((f'recorder cost, {n} robot(s) (1 - with / without)',
                         1.0 - recorded / plain, -0.10, None))
    out = []
    for name, value, required, _ in rows:
        met = value <= -required if required < 0 else value >= required
        out.append((name, value, abs(required), met))
    return out


def solve_main(args) -> int:
    work = args.work_dir or Path(tempfile.mkdtemp(prefix='throughput_solve_'))
    work.mkdir(parents=True, exist_ok=True)
    print(f'throughput --solve: runs in {work}', flush=True)
    roots = [root.resolve() for root in (args.solve or [ROOT])]
    results = []
    for seed in args.solve_seeds:
        for map_name in args.solve_maps:
            row = {'map': map_name, 'seed': seed,
                   'headless': {'episodes': None, 'wall_s': math.nan}
                   if args.solve_no_headless else
                   measure_headless_solve(map_name, seed, args.solve_max_episode_steps,
                                          args.checkpoint_every)}
            print(f'  {map_name} seed {seed} headless: {row["headless"]}', flush=True)
            for root in roots:
                row[str(root)] = measure_solve(work, root, map_name, seed,
                                               args.solve_max_episode_steps,
                                               args.checkpoint_every, args.time_cap)
                print(f'  {map_name} seed {seed} {root}: {row[str(root)]["solved"]}', flush=True)
            results.append(row)
            if args.out:
                args.out.write_text(json.dumps(results, indent=2))
    print('\n| map | seed | code | episodes to solved | wall s to solved | / headless |')
    print('|---|---|---|---|---|---|')
    for row in results:
        headless = row['headless']
        if headless['episodes'] is not None:
            print(f'| {row["map"]} | {row["seed"]} | headless, 1 robot | '
                  f'{headless["episodes"]} | {headless["wall_s"]:.1f} | 1.00 |')
        for root in roots:
            solved = row[str(root)]['solved']
            if solved is None:
                print(f'| {row["map"]} | {row["seed"]} | {root} | not within '
                      f'{args.time_cap:.0f} s | | |')
                continue
            ratio = solved['wall_s'] / headless['wall_s'] if headless['episodes'] else math.nan
            verdict = '' if math.isnan(ratio) else 'met' if ratio <= 1.5 else 'NOT met'
            print(f'| {row["map"]} | {row["seed"]} | {root} | {solved["episodes"]} | '
                  f'{solved["wall_s"]:.1f} | {ratio:.2f} {verdict} |')
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--monitor-relay', type=int, default=None, metavar='N_STATES',
                        help=argparse.SUPPRESS)
    parser.add_argument('--map', default='map2_easy')
    parser.add_argument('--steps', type=int, default=3000,
                        help='env steps (all robots) of every run (default: 3000)')
    parser.add_argument('--relay-steps', type=int, default=3000)
    parser.add_argument('--max-episode-steps', type=int, default=200)
    parser.add_argument('--robots', type=int, nargs='*', default=[1, 2, 4],
                        help='robot counts of the learning runs (default: 1 2 4)')
    parser.add_argument('--recorder-robots', type=int, nargs='*', default=[1, 4],
                        help='robot counts also run with the recorder (default: 1 4)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--repeat', type=int, default=1,
                        help='run every ./run.sh configuration this many times, alternating '
                        'with --compare; the medians count (default: 1)')
    parser.add_argument('--skip-no-learning', action='store_true',
                        help='leave out the ./run.sh runs without learning')
    parser.add_argument('--compare', type=Path, default=None, metavar='ROOT',
                        help='also run every ./run.sh configuration from this checkout (e.g. '
                        'the code before a change), right after this one\'s')
    parser.add_argument('--work-dir', type=Path, default=None)
    parser.add_argument('--out', type=Path, default=None, help='write the results as JSON')
    parser.add_argument('--solve', nargs='*', type=Path, default=None, metavar='ROOT',
                        help='instead of the rates: time to the first solved checkpoint of '
                        'each ROOT\'s ./run.sh (a checkout; e.g. the code before and after a '
                        'change) and of the headless trainer, 1 robot, on --solve-maps for '
                        '--solve-seeds')
    parser.add_argument('--solve-maps', nargs='*', default=['map2_easy', 'map3_hard'])
    parser.add_argument('--solve-seeds', type=int, nargs='*', default=[0, 1])
    parser.add_argument('--solve-max-episode-steps', type=int, default=500)
    parser.add_argument('--solve-no-headless', action='store_true',
                        help='--solve without the headless trainer\'s runs')
    parser.add_argument('--checkpoint-every', type=int, default=5)
    parser.add_argument('--time-cap', type=float, default=600.0)
    args = parser.parse_args(argv)
    if args.monitor_relay is not None:
        run_monitor_relay(args.monitor_relay)
        return 0
    if args.solve is not None:
        return solve_main(args)
    from sapientino_contract.maps import SEED_TASKS

    work = args.work_dir or Path(tempfile.mkdtemp(prefix='throughput_'))
    work.mkdir(parents=True, exist_ok=True)
    print(f'throughput: runs in {work}', flush=True)
    n_states = len(SEED_TASKS.get(args.map, ('a', 'b'))) + 2   # the monitor's table size
    rows, rates, samples = [], {}, {}

    def add(key: str, label: str, row: dict) -> None:
        # Repeated configurations (--repeat) report the median of their runs.
        samples.setdefault(key, []).append(row['steps_per_s'])
        rates[key] = float(np.median(samples[key]))
        rows.append((label, row))
        print(f'  {label}: {row}', flush=True)

    add('relay', 'bare three-process relay (lockstep flow)',
        {'label': 'relay',
         'steps_per_s': round(measure_relay(args.relay_steps, n_states), 1)})
    common = dict(map_name=args.map, total_steps=args.steps, max_steps=args.max_episode_steps,
                  seed=args.seed)

    def graph(key: str, label: str, rep: int, **kwargs) -> None:
        # The other checkout (--compare) right after this one's, for each configuration.
        add(key, label, measure_graph(work, f'{key}_r{rep}', **kwargs, **common))
        if args.compare:
            add(f'{key}_compare', f'{label} [{args.compare}]',
                measure_graph(work, f'{key}_compare_r{rep}', root=args.compare, **kwargs,
                              **common))

    for rep in range(args.repeat):
        if not args.skip_no_learning:
            graph('nolearn', './run.sh, no learning, no recorder', rep, robots=1,
                  record=False, agent_params=[NO_LEARNING])
        for n in args.robots:
            graph(f'learn_{n}', f'./run.sh, learning (defaults), {n} robot(s), no recorder',
                  rep, robots=n, record=False, agent_params=[])
        for n in args.recorder_robots:
            graph(f'learn_{n}_rec', f'./run.sh, learning (defaults), {n} robot(s), recorder',
                  rep, robots=n, record=True, agent_params=[])
    add('headless', 'headless trainer, 1 robot, same schedule',
        measure_headless(args.map, args.steps, args.max_episode_steps, args.seed))

    print(f'\nmap {args.map}, {args.steps} env steps per run, episodes of '
          f'{args.max_episode_steps} steps, seed {args.seed}\n')
    print('| what | env steps/s (median) | runs | misaligned |')
    print('|---|---|---|---|')
    labels = {}
    for label, row in rows:
        key = row.get('label', 'relay' if 'relay' in label else 'headless')
        key = key.rsplit('_r', 1)[0] if '_r' in key and key.rsplit('_r', 1)[1].isdigit() else key
        labels.setdefault(key, (label, row))
    keys = {'relay': 'relay', 'headless, 1 robot': 'headless'}
    for key, (label, row) in labels.items():
        rate_key = keys.get(key, key)
        runs = samples.get(rate_key, [row['steps_per_s']])
        print(f'| {label} | {np.median(runs):.0f} | {" / ".join(f"{r:.0f}" for r in runs)} | '
              f'{row.get("misaligned", "")} |')
    checks = targets(rates)
    tables = [('this checkout', checks)]
    if args.compare:
        other = {key[:-len('_compare')]: rate for key, rate in rates.items()
                 if key.endswith('_compare')}
        other.update(relay=rates['relay'], headless=rates['headless'])
        tables.append((str(args.compare), targets(other)))
    for title, table in tables:
        print(f'\n| target ({title}) | measured | required | |')
        print('|---|---|---|---|')
        for name, value, required, met in table:
            bound = (f'<= {required:.2f}' if name.startswith('recorder')
                     else f'>= {required:.2f}')
            print(f'| {name} | {value:.2f} | {bound} | {"met" if met else "NOT met"} |')
    if args.out:
        args.out.write_text(json.dumps({'rows': [dict(r, what=label) for label, r in rows],
                                        'targets': checks}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
