#!/usr/bin/env python3
"""Many robots, one learner: what N simulated robots buy through the ROS graph (issue 6).

Two measurements, both with ``./run.sh --robots N`` (N sims + monitors in /robot1../robotN, one
agent_node, every node its own process, lockstep DDS):

1. **training env-steps/s** for each N in ``--rates`` (default 1 2 4): a short run
   (``--rate-steps`` env steps in total, episodes of ``--max-episode-steps``); the rate is the
   agent's own count (``summary.json``: ``steps_per_s``, all robots together, from the first
   episode to the end, gradient steps included);
2. **wall time to 95 % greedy success** on ``--map`` (default map2_easy, with its seed task)
   for each N in ``--solve`` (default 1 4):
   training with random starts; the agent saves ``checkpoints/last.pt`` every
   ``--checkpoint-every`` training episodes and this script evaluates each new one with the
   issue-7 protocol (:func:`sapientino_train.evaluation.evaluate`: greedy, 100 fixed random starts plus
   the map's start, headless, in this process). Reported: wall time from launching run.sh to
   the first checkpoint that is solved (>= 95 %), and the agent's env steps / episodes then.
   The evaluation shares the 2 cores with the run (it takes about 0.3 s per checkpoint).

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/robots_bench.py'

Prints markdown tables and writes ``--out`` (JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def launch(run_dir: Path, robots: int, episodes: int, max_steps: int, seed: int,
           extra: list[str], map_name: str = 'map2_easy') -> subprocess.Popen:
    argv = [str(ROOT / 'run.sh'), '--map', map_name, '--robots', str(robots),
            '--episodes', str(episodes),
            '--max-episode-steps', str(max_steps), '--seed', str(seed), '--no-record',
            '--run-dir', str(run_dir), '--agent-param', 'save_buffer:=false', *extra]
    log = open(run_dir.parent / f'{run_dir.name}.log', 'w')  # noqa: SIM115 - child's output
    return subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def stop(proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """SIGINT (run.sh stops its nodes, the agent saves), then SIGKILL of the whole group."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def agent_param_args(params: list[str]) -> list[str]:
    """``['a:=1', 'b:=2']`` -> run.sh's ``['--agent-param', 'a:=1', '--agent-param', 'b:=2']``."""
    return [arg for param in params for arg in ('--agent-param', param)]


def measure_rate(work: Path, robots: int, total_steps: int, max_steps: int, seed: int,
                 agent_params: list[str], map_name: str = 'map2_easy') -> dict:
    label = ''.join(f'_{p.replace(":=", "-")}' for p in agent_params)
    run_dir = work / f'rate_{robots}{label}'
    run_dir.mkdir(parents=True)
    episodes = max(robots, total_steps // max_steps)
    started = time.monotonic()
    # Fixed start, no evaluation episodes: every robot runs full-length training episodes.
    proc = launch(run_dir, robots, episodes, max_steps, seed,
                  ['--agent-param', 'eval_every:=0', '--agent-param', 'checkpoint_every:=0',
                   *agent_param_args(agent_params)], map_name)
    try:
        proc.wait(timeout=900)
    finally:
        stop(proc)
    summary = json.loads((run_dir / 'summary.json').read_text())
    return {'robots': robots, 'agent_params': agent_params,
            'episodes': summary['episodes'], 'env_steps': summary['env_steps'],
            'agent_wall_s': summary['wall_time_s'], 'steps_per_s': summary['steps_per_s'],
            'launcher_wall_s': round(time.monotonic() - started, 1)}


def evaluate_checkpoint(path: Path, grid, dyn) -> tuple[object, object]:
    from automaton_monitor.task import Task
    from crm_agent.checkpoint import CheckpointError, load_checkpoint
    from crm_agent.loop_breaker import rollout_policy
    from sapientino_train.evaluation import evaluate

    try:
        checkpoint = load_checkpoint(path)
    except CheckpointError:
        return None, None  # being replaced right now: the next poll sees the new one
    learner = checkpoint.learner
    task = Task.from_description(checkpoint.dfa_description)
    result = evaluate(rollout_policy(learner), grid, task, dyn)
    return result, learner


def measure_time_to_solve(work: Path, robots: int, max_episodes: int, max_steps: int,
                          seed: int, checkpoint_every: int, time_cap: float,
                          agent_params: list[str], map_name: str = 'map2_easy') -> dict:
    import torch

    from sapientino_contract.dynamics import Dynamics
    from sapientino_contract.maps import load_map

    torch.set_num_threads(1)
    grid, dyn = load_map(map_name), Dynamics()
    run_dir = work / f'solve_{robots}'
    run_dir.mkdir(parents=True)
    checkpoint = run_dir / 'checkpoints' / 'last.pt'
    started = time.monotonic()
    proc = launch(run_dir, robots, max_episodes, max_steps, seed, [
        '--random-start', '--agent-param', 'eval_every:=0',
        '--agent-param', f'checkpoint_every:={checkpoint_every}',
        *agent_param_args(agent_params)], map_name)
    seen_mtime = 0.0
    evaluations = []
    solved = None
    try:
        while proc.poll() is None and time.monotonic() - started < time_cap:
            mtime = checkpoint.stat().st_mtime if checkpoint.exists() else 0.0
            if mtime == seen_mtime:
                time.sleep(0.2)
                continue
            seen_mtime = mtime
            wall = time.monotonic() - started
            result, learner = evaluate_checkpoint(checkpoint, grid, dyn)
            if result is None:
                continue
            row = {'wall_s': round(wall, 1), 'episodes': learner.episodes,
                   'env_steps': learner.env_steps, 'success_rate': result.success_rate,
                   'mean_length': round(result.mean_length, 1)}
            evaluations.append(row)
            print(f'  N={robots}: {row}', flush=True)
            if result.solved:
                solved = row
                break
    finally:
        stop(proc)
    return {'robots': robots, 'map': map_name, 'agent_params': agent_params, 'solved': solved,
            'evaluations': evaluations, 'time_cap_s': time_cap}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', type=int, nargs='*', default=[1, 2, 4],
                        help='robot counts for the steps/s runs (default: 1 2 4)')
    parser.add_argument('--rate-steps', type=int, default=3000,
                        help='env steps (all robots) of each steps/s run (default: 3000)')
    parser.add_argument('--rate-agent-param', action='append', default=[],
                        metavar='NAME:=VALUE', help='extra agent parameter of the steps/s runs, '
                        'e.g. train_every:=4 (repeatable)')
    parser.add_argument('--solve', type=int, nargs='*', default=[1, 4],
                        help='robot counts for the time-to-95%% runs (default: 1 4)')
    parser.add_argument('--solve-agent-param', action='append', default=[],
                        metavar='NAME:=VALUE', help='extra agent parameter of the time-to-95%% '
                        'runs, e.g. advantage_learning:=0.2 (repeatable)')
    parser.add_argument('--max-episode-steps', type=int, default=200,
                        help='episode time limit (default: 200)')
    parser.add_argument('--max-episodes', type=int, default=600,
                        help='training episodes budget of a time-to-solve run (default: 600)')
    parser.add_argument('--checkpoint-every', type=int, default=5,
                        help='training episodes between evaluated checkpoints (default: 5)')
    parser.add_argument('--time-cap', type=float, default=900.0,
                        help='give up a time-to-solve run after this many s (default: 900)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--map', default='map2_easy',
                        help='seed map (with its seed task) of every run (default: map2_easy)')
    parser.add_argument('--work-dir', type=Path, default=None,
                        help='where the runs go (default: a temporary folder)')
    parser.add_argument('--out', type=Path, default=None, help='write the results as JSON')
    args = parser.parse_args(argv)
    work = args.work_dir or Path(tempfile.mkdtemp(prefix='robots_bench_'))
    work.mkdir(parents=True, exist_ok=True)
    print(f'robots_bench: runs in {work}', flush=True)

    rates = [measure_rate(work, n, args.rate_steps, args.max_episode_steps, args.seed,
                          args.rate_agent_param, args.map) for n in args.rates]
    solves = [measure_time_to_solve(work, n, args.max_episodes, args.max_episode_steps,
                                    args.seed, args.checkpoint_every, args.time_cap,
                                    args.solve_agent_param, args.map)
              for n in args.solve]

    print('\n| robots | agent parameters | env steps | agent wall (s) | env steps/s (all robots) |')
    print('|---|---|---|---|---|')
    for r in rates:
        print(f'| {r["robots"]} | {" ".join(r["agent_params"]) or "defaults"} | '
              f'{r["env_steps"]} | {r["agent_wall_s"]} | {r["steps_per_s"]} |')
    print('\n| robots | agent parameters | wall time to 95 % greedy success (s) | training episodes '
          '| env steps |')
    print('|---|---|---|---|---|')
    for s in solves:
        params = ' '.join(s['agent_params']) or 'defaults'
        if s['solved']:
            print(f'| {s["robots"]} | {params} | {s["solved"]["wall_s"]} | '
                  f'{s["solved"]["episodes"]} | {s["solved"]["env_steps"]} |')
        else:
            best = max((e['success_rate'] for e in s['evaluations']), default=0.0)
            print(f'| {s["robots"]} | {params} | not within {s["time_cap_s"]:.0f} s '
                  f'(best {best:.0%}) | | |')
    if args.out:
        args.out.write_text(json.dumps({'rates': rates, 'solve': solves}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
