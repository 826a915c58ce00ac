#!/usr/bin/env python3
"""Greedy success of a trained policy on the example robot under each sensor fault.

    bash -c 'source scripts/setup_env.sh && sapi_setup && \
        python bench/sensor_faults.py --checkpoint runs/x/checkpoints/best.pt --map map2_easy'

For every fault (examples/third_party_robot.py's fault options: odometry noise, odometry at a
fraction of the control rate, colour entries lost, reported twice, a neighbour's colour) it
starts the robot (``--reset random``: every episode from a random free cell), ``monitor_node
mode:=realtime`` and ``agent_node mode:=eval lockstep:=false`` in a private ROS domain and
prints one JSON line per fault: greedy success and mean steps over ``--episodes`` episodes.
Without ``--checkpoint`` it first trains one headless (map2_easy, until solved).
``--agent-param NAME:=VALUE`` sets an agent parameter for every run (``realtime_lookahead:=true``
compares the lookahead with plain greedy; ``odom_predict:=false`` turns the prediction off);
``--robot sim`` drives ``sim_node mode:=realtime`` instead (``--faults none``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from sapientino_contract.maps import SEED_TASKS
from sapientino_launch.process_group import ProcessGroup, ros_args, tail
from sapientino_launch.ros_domain import reserve_domain
from sapientino_launch.train import parse_agent_params

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realtime_train import start_robot  # noqa: E402  (bench/realtime_train.py)
# 20 model seconds per wall second; the robot integrates at 40 Hz, the agent commands at 20 Hz.
TIME_SCALE, RATE, CONTROL_PERIOD = 20, 40, 0.05
FAULTS = {
    'none': [],
    'odom noise 0.03 m': ['--odom-noise', '0.03'],
    'odom noise 0.1 m': ['--odom-noise', '0.1'],
    'odom at half the control rate': ['--odom-every', '4'],
    'odom at twice the control rate': [],          # the robot's 40 Hz: the default
    '5 % colour entries lost': ['--colour-miss', '0.05'],
    '5 % colour entries twice': ['--colour-twice', '0.05'],
    '5 % neighbour colour': ['--colour-neighbour', '0.05'],
}


def headless_checkpoint(map_name: str, folder: Path) -> Path:
    from crm_agent.dqn import DQNConfig
    from sapientino_train.headless_trainer import TrainerOptions, train
    result = train(TrainerOptions(map=map_name, episodes=400, seed=0, stop_after_solved=1,
                                  run_dir=str(folder), tensorboard=False, quiet=True),
                   DQNConfig())
    return Path(result.best_checkpoint)


def run_fault(name: str, robot_args: list[str], checkpoint: Path, map_name: str,
              episodes: int, max_steps: int, run_dir: Path, timeout: float,
              extra: dict | None = None, robot: str = 'example') -> dict:
    lease = reserve_domain()
    started = time.monotonic()
    try:
        with ProcessGroup(env={**os.environ, **lease.env()}, log_dir=run_dir / 'logs') as group:
            # the example robot, or sim_node integrating as it does; random starts either way
            start_robot(group, robot, map_name, float(RATE), float(TIME_SCALE), 'random',
                        robot_args)
            group.start_node('monitor', 'automaton_monitor', 'monitor_node', ros_args(params={
                'task': ','.join(SEED_TASKS[map_name]), 'mode': 'realtime'}))
            agent = group.start_node('agent', 'crm_agent', 'agent_node', ros_args(params={
                'mode': 'eval', 'lockstep': False, 'checkpoint': str(checkpoint),
                'control_period': CONTROL_PERIOD, 'odom_timeout': 0.5, 'episodes': episodes,
                'max_episode_steps': max_steps, 'run_dir': str(run_dir), **(extra or {})}))
            while agent.alive() and time.monotonic() - started < timeout:
                time.sleep(0.5)
            group.stop(timeout=20.0)
            if agent.popen.returncode not in (0, None, -2):
                raise RuntimeError(f'{name}: agent_node failed:\n{tail(agent.log_path, 40)}')
    finally:
        lease.release()
    summary = json.loads((run_dir / 'summary.json').read_text())
    return {'fault': name, 'robot': robot, 'robot_args': ' '.join(robot_args),
            'agent_params': extra or {},
            'greedy_episodes': summary['greedy_episodes'],
            'greedy_success_rate': summary['greedy_success_rate'],
            'mean_greedy_steps': summary['mean_greedy_steps'],
            'missed_deadlines': (summary.get('control') or {}).get('missed_deadlines'),
            'wall_s': round(time.monotonic() - started, 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--checkpoint', default='')
    parser.add_argument('--map', default='map2_easy')
    parser.add_argument('--episodes', type=int, default=20)
    parser.add_argument('--max-episode-steps', type=int, default=150)
    parser.add_argument('--faults', nargs='*', default=list(FAULTS), choices=list(FAULTS))
    parser.add_argument('--timeout', type=float, default=600.0, help='seconds per fault')
    parser.add_argument('--agent-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='an agent_node parameter for every run (realtime_lookahead:=true, '
                        'odom_predict:=false, ...)')
    parser.add_argument('--robot', default='example', choices=('example', 'sim'),
                        help='the example robot (every fault) or sim_node mode:=realtime at '
                        "the robot's rate and time scale (no faults: --faults none)")
    args = parser.parse_args(argv)
    if args.robot == 'sim' and set(args.faults) != {'none'}:
        parser.error('--robot sim injects no faults: give --faults none')
    extra = parse_agent_params(args.agent_param)
    folder = Path(tempfile.mkdtemp(prefix='sensor_faults_'))
    checkpoint = Path(args.checkpoint) if args.checkpoint else headless_checkpoint(
        args.map, folder / 'headless')
    for k, name in enumerate(args.faults):
        print(json.dumps(run_fault(name, FAULTS[name], checkpoint, args.map, args.episodes,
                                   args.max_episode_steps, folder / f'fault_{k}',
                                   args.timeout, extra, args.robot)), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
