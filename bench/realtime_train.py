#!/usr/bin/env python3
"""Train in real time on the example third-party robot, then measure the policy.

    ./ros2run ... (or: bash -c 'source scripts/setup_env.sh && sapi_setup && \
        python bench/realtime_train.py --map map1_easy --episodes 60')

Starts examples/third_party_robot.py (its own odometry rate, ``--time-scale`` model seconds per
wall second, no reset service), ``monitor_node mode:=realtime`` and ``agent_node mode:=train
lockstep:=false`` in a private ROS domain; the robot's ``reset`` puts it on a random free cell
(``--robot-reset random``, the default; ``none``: a robot that cannot reset, each episode
starts where the last ended). Waits for the agent's episode budget or ``--wall-limit``, then
evaluates the saved checkpoint greedily from the 101 evaluation starts of the evaluation
protocol (sapientino_train.evaluation: the contract's model, whose dynamics the robot
implements); the greedy episodes through the robot (``eval_every`` 10) are reported too.
``--checkpoint`` fine-tunes a headless or lockstep checkpoint; ``--robot sim`` puts
``sim_node mode:=realtime`` (which offers ``reset``) in the robot's place, integrating like the
example robot (``rate`` = ``--rate``, ``dt`` = ``--time-scale`` / ``--rate`` model seconds per
step); ``--robot lockstep`` trains through ``sim_node`` and the agent in lockstep instead (the
comparison: same maps, same episode limit, one robot, random starts).

The learning curve: the agent saves ``last.pt`` every ``--checkpoint-every`` training episodes;
each one is copied as it appears and evaluated afterwards, so the output has, besides the final
checkpoint's success, the first checkpoint at >= ``--target`` (episodes, env steps, wall s).
Prints one JSON line: the run's summary.json fields that matter, the evaluation's success rate.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from automaton_monitor.task import Task
from crm_agent.checkpoint import load_checkpoint
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.maps import SEED_TASKS, load_map
from sapientino_launch.process_group import ProcessGroup, ros_args, tail
from sapientino_launch.ros_domain import reserve_domain
from crm_agent.loop_breaker import rollout_policy
from sapientino_train.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / 'examples' / 'third_party_robot.py'
MAPS = ROOT / 'src' / 'sapientino_sim' / 'maps'


def evaluate_checkpoint(path: Path, map_name: str) -> dict:
    """Greedy success from the evaluation starts (plain greedy, as in real time)."""
    loaded = load_checkpoint(path)
    task = Task.from_description(loaded.dfa_description)
    loaded.learner.lookahead = None
    result = evaluate(rollout_policy(loaded.learner), load_map(map_name),
                      task, Dynamics(v_max=loaded.extent.v_max))
    return {'eval_success_rate': round(result.success_rate, 4),
            'eval_mean_length': round(result.mean_length, 2)}


class CurveKeeper:
    """Copies ``checkpoints/last.pt`` each time the agent saves it (atomically: a rename), as
    ``curve/epNNNN.pt`` by the episodes it holds, with the wall seconds since the start."""

    def __init__(self, run_dir: Path, started: float) -> None:
        self.last = run_dir / 'checkpoints' / 'last.pt'
        self.folder = run_dir / 'curve'
        self.started, self.seen, self.copies = started, None, []

    def poll(self) -> None:
        try:
            stat = self.last.stat()
        except FileNotFoundError:
            return
        if stat.st_mtime_ns == self.seen:
            return
        self.seen = stat.st_mtime_ns
        self.folder.mkdir(exist_ok=True)
        copy = self.folder / f'copy{len(self.copies)}.pt'
        shutil.copyfile(self.last, copy)
        self.copies.append((copy, round(time.monotonic() - self.started, 1)))


def learning_curve(copies: list[tuple[Path, float]], map_name: str, target: float) -> dict:
    """Every kept checkpoint evaluated; the first one at >= ``target``."""
    rows = []
    for path, wall_s in copies:
        learner = load_checkpoint(path).learner
        rows.append({'episodes': learner.episodes, 'env_steps': learner.env_steps,
                     'wall_s': wall_s, **evaluate_checkpoint(path, map_name)})
    rows.sort(key=lambda row: row['episodes'])
    first = next((row for row in rows if row['eval_success_rate'] >= target), None)
    return {'curve': rows, 'target': target, 'first_at_target': first}


def start_robot(group: ProcessGroup, robot: str, map_name: str, rate: float, time_scale: float,
                robot_reset: str, robot_args: list[str]) -> None:
    if robot == 'example':
        group.start_python('robot', str(EXAMPLE), [
            '--map-file', str(MAPS / f'{map_name}.txt'), '--rate', str(rate),
            '--time-scale', str(time_scale), '--reset', robot_reset, *robot_args])
        return
    params = {'map': map_name, 'random_start': robot_reset == 'random'}
    if robot == 'sim':   # a model step of time_scale / rate model seconds every 1/rate s
        params.update(mode='realtime', rate=rate, dt=time_scale / rate)
    group.start_node('robot', 'sapientino_sim', 'sim_node', ros_args(params=params))


def run(map_name: str, episodes: int, rate: float, time_scale: float, control_period: float,
        max_episode_steps: int, wall_limit: float, run_dir: Path, checkpoint: str = '',
        episode_reset: str = 'auto', seed: int = 0, extra_params: dict | None = None,
        robot_args: list[str] = (), robot: str = 'example', robot_reset: str = 'random',
        checkpoint_every: int = 10, target: float = 0.9) -> dict:
    lease = reserve_domain()
    task = ','.join(SEED_TASKS[map_name])
    grid = load_map(map_name)
    lockstep = robot == 'lockstep'
    params = {'mode': 'train', 'map_width': grid.cols, 'map_height': grid.rows,
              'lockstep': lockstep, 'episodes': episodes, 'seed': seed,
              'max_episode_steps': max_episode_steps, 'episode_reset': episode_reset,
              'eval_every': 10, 'eval_episodes': 1, 'run_dir': str(run_dir),
              'checkpoint_every': checkpoint_every, 'learning_starts': 200,
              **({} if lockstep else {'control_period': control_period,
                                      'odom_timeout': max(0.5, 5 * control_period)}),
              **({'checkpoint': checkpoint} if checkpoint else {}), **(extra_params or {})}
    started = time.monotonic()
    keeper = CurveKeeper(run_dir, started)
    try:
        with ProcessGroup(env={**os.environ, **lease.env()}, log_dir=run_dir / 'logs') as group:
            start_robot(group, robot, map_name, rate, time_scale, robot_reset, list(robot_args))
            group.start_node('monitor', 'automaton_monitor', 'monitor_node', ros_args(params={
                'task': task, 'mode': 'lockstep' if lockstep else 'realtime'}))
            agent = group.start_node('agent', 'crm_agent', 'agent_node', ros_args(params=params))
            while agent.alive() and time.monotonic() - started < wall_limit:
                keeper.poll()
                time.sleep(0.2)
            interrupted = agent.alive()
            group.stop(timeout=30.0)
            if agent.popen.returncode not in (0, None) and not interrupted:
                raise RuntimeError(f'agent_node failed:\n{tail(agent.log_path, 40)}')
    finally:
        lease.release()
    keeper.poll()   # the final save, when it came after the last look
    summary = json.loads((run_dir / 'summary.json').read_text())
    out = {'map': map_name, 'episodes': summary['episodes'], 'env_steps': summary['env_steps'],
           'updates': summary['updates'], 'wall_s': round(time.monotonic() - started, 1),
           'train_success_rate': summary['success_rate'],
           'greedy_success_rate_through_robot': summary['greedy_success_rate'],
           'greedy_episodes_through_robot': summary['greedy_episodes'],
           'control': summary.get('control'), 'interrupted': interrupted}
    out.update(evaluate_checkpoint(Path(summary['checkpoint']), map_name))
    if checkpoint_every:
        out.update(learning_curve(keeper.copies, map_name, target))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--map', default='map1_easy')
    parser.add_argument('--episodes', type=int, default=60)
    parser.add_argument('--rate', type=float, default=40.0, help="robot's odometry rate, Hz")
    parser.add_argument('--time-scale', type=float, default=20.0)
    parser.add_argument('--control-period', type=float, default=0.05,
                        help='wall seconds (time-scale x period = 1 model second per command)')
    parser.add_argument('--max-episode-steps', type=int, default=100)
    parser.add_argument('--wall-limit', type=float, default=600.0, help='seconds')
    parser.add_argument('--checkpoint', default='', help='fine-tune this checkpoint')
    parser.add_argument('--episode-reset', default='auto')
    parser.add_argument('--robot-reset', default='random', choices=('none', 'start', 'random'),
                        help="the example robot's reset service (none: it cannot reset)")
    parser.add_argument('--robot', default='example', choices=('example', 'sim', 'lockstep'),
                        help='the example third-party robot, sim_node mode:=realtime (the same '
                        '--rate and --time-scale; random starts unless --robot-reset start), or '
                        'sim_node and the agent in lockstep (the comparison)')
    parser.add_argument('--checkpoint-every', type=int, default=10,
                        help='training episodes between the checkpoints of the learning curve '
                        '(0: evaluate the final checkpoint only)')
    parser.add_argument('--target', type=float, default=0.9,
                        help='success from the evaluation starts the curve reports the first '
                        'checkpoint at')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--run-dir', default='')
    args = parser.parse_args(argv)
    import torch
    # the trainer's one thread: at another count greedy choices between near-equal Q-values
    # can flip (docs/experiments.md, 2026-12-24)
    torch.set_num_threads(1)
    run_dir = Path(args.run_dir or tempfile.mkdtemp(prefix='realtime_train_'))
    result = run(args.map, args.episodes, args.rate, args.time_scale, args.control_period,
                 args.max_episode_steps, args.wall_limit, run_dir, args.checkpoint,
                 args.episode_reset, args.seed, robot=args.robot,
                 robot_reset=args.robot_reset, checkpoint_every=args.checkpoint_every,
                 target=args.target)
    print(json.dumps(result), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
