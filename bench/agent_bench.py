"""Agent benchmark (issue 4/7): training steps/s through the ROS graph with and without CRM,
the headless rate, and episodes to 95 % greedy success on map2_easy. Not a test.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/agent_bench.py'
    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/agent_bench.py --quick'

1. ROS lockstep: sim_node + monitor_node + agent_node as processes on an isolated domain (no
   recorder), ``--ros-steps`` training steps after ``learning_starts``; the agent's own
   summary gives steps/s (env steps / wall time of the training phase).
2. Headless: the same DQN configuration (the defaults, 2 updates per env step) with 1 and 8
   robots, 8 robots at 1 update per step, and ``--robots`` robots at 1 update per
   ``--fast-train-every`` env steps (default ``robots / 4``), batch ``--fast-batch-size``.
3. Episodes to solved: headless training on map2_easy for ``--seeds`` seeds, greedy
   evaluation (100 random starts + fixed start) every 10 episodes; first evaluation >= 95 %.
Results are printed as a Markdown table (paste into docs/crm_agent.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import torch


def ros_rate(steps: int, crm: bool, workdir: Path, extra: dict) -> dict:
    """Steps/s of lockstep training through the graph (one robot)."""
    import yaml

    from sapientino_launch.process_group import ProcessGroup
    from sapientino_launch.ros_domain import reserve_domain

    run_dir = workdir / f'ros_{"crm" if crm else "nocrm"}'
    lease = reserve_domain()
    group = ProcessGroup(log_dir=run_dir / 'logs')
    group.env.update(lease.env())
    episode_steps = 250
    agent = {'mode': 'train', 'episodes': max(1, steps // episode_steps),
             'max_episode_steps': episode_steps, 'crm': crm, 'run_dir': str(run_dir),
             'eval_every': 0, 'checkpoint_every': 0, 'save_buffer': False, **extra}
    params = run_dir / 'agent.yaml'
    params.parent.mkdir(parents=True, exist_ok=True)
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': agent}}))
    try:
        group.start_node('sim', 'sapientino_sim', 'sim_node',
                         ['--ros-args', '-p', 'map:=map2_easy', '-p', 'mode:=lockstep'])
        group.start_node('monitor', 'automaton_monitor', 'monitor_node',
                         ['--ros-args', '-p', 'task:=blue,green', '-p', 'mode:=lockstep'])
        proc = group.start_node('agent', 'crm_agent', 'agent_node',
                                ['--ros-args', '--params-file', str(params)])
        proc.popen.wait(timeout=1800)
    finally:
        group.stop()
        lease.release()
    summary = json.loads((run_dir / 'summary.json').read_text())
    return {'steps_per_s': summary['steps_per_s'], 'env_steps': summary['env_steps'],
            'updates': summary['updates'], 'replay_buffer': summary['replay_buffer']}


def headless_rate(steps: int, robots: int, crm: bool, config) -> dict:
    from sapientino_train.headless_trainer import TrainerOptions, train

    episode_steps = 250
    episodes = max(robots, steps // episode_steps)
    result = train(TrainerOptions(map='map2_easy', episodes=episodes, robots=robots, crm=crm,
                                  random_start=False, max_episode_steps=episode_steps,
                                  eval_every=0, eval_starts=1, quiet=True, tensorboard=False),
                   config)
    return {'steps_per_s': result.sps, 'env_steps': result.env_steps,
            'updates': result.updates}


def episodes_to_solved(seeds: int, episodes: int, config, robots: int) -> list[dict]:
    from sapientino_train.headless_trainer import TrainerOptions, train

    rows = []
    for seed in range(seeds):
        start = time.monotonic()
        result = train(TrainerOptions(map='map2_easy', episodes=episodes, seed=seed,
                                      robots=robots, eval_every=10, quiet=True,
                                      tensorboard=False), config)
        rows.append({'seed': seed, 'first_solved_episode': result.first_solved_episode,
                     'solved_from_episode': result.solved_from_episode,
                     'best_success': result.best['success_rate'],
                     'best_episode': result.best['episode'],
                     'best_fixed_start_length': result.best['fixed_start_length'],
                     'env_steps': result.env_steps, 'wall_s': round(time.monotonic() - start, 1)})
        print(f'  seed {seed}: {rows[-1]}', flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    from crm_agent.dqn import DQNConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='small numbers (smoke use)')
    parser.add_argument('--ros-steps', type=int, default=2000)
    parser.add_argument('--headless-steps', type=int, default=20000)
    parser.add_argument('--robots', type=int, default=32, help='fast-path robots')
    parser.add_argument('--fast-train-every', type=int, default=0,
                        help='env steps per update of the fast-path row (default: robots / 4)')
    parser.add_argument('--fast-batch-size', type=int, default=128,
                        help='minibatch of the fast-path row (default: 128, as the defaults)')
    parser.add_argument('--seeds', type=int, default=3)
    parser.add_argument('--episodes', type=int, default=100)
    parser.add_argument('--skip-ros', action='store_true')
    parser.add_argument('--skip-solve', action='store_true')
    args = parser.parse_args(argv)
    if args.quick:
        args.ros_steps, args.headless_steps, args.seeds, args.episodes = 500, 2000, 1, 20
    torch.set_num_threads(1)
    config = DQNConfig()   # the defaults of every path: 2 updates / step
    one = DQNConfig(gradient_steps=1)
    fast = DQNConfig(gradient_steps=1, batch_size=args.fast_batch_size,
                     train_every=args.fast_train_every or max(1, args.robots // 4))
    lines = [f'# agent_bench ({time.strftime("%Y-%m-%d %H:%M")}, {os.cpu_count()} CPUs)', '',
             '| path | CRM | robots | DQN schedule | env steps/s |', '|---|---|---|---|---|']
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if not args.skip_ros:
            for crm, cfg, label in ((True, config, '2 updates / step (defaults)'),
                                    (False, config, '2 updates / step (defaults)'),
                                    (True, one, '1 update / step')):
                extra = {'learning_starts': 500, 'gradient_steps': cfg.gradient_steps}
                r = ros_rate(args.ros_steps, crm, work / label.split()[0], extra)
                print(f'ROS lockstep, CRM {crm}, {label}: {r}', flush=True)
                lines.append(f'| ROS lockstep | {"on" if crm else "off"} | 1 | {label} '
                             f'| {r["steps_per_s"]:.0f} |')
        for robots, cfg, label in ((1, config, '2 updates / step (defaults)'),
                                   (8, config, '2 updates / step (defaults)'),
                                   (8, one, '1 update / step'),
                                   (args.robots, fast,
                                    f'1 update / {fast.train_every} steps, batch '
                                    f'{fast.batch_size}')):
            r = headless_rate(args.headless_steps, robots, True, cfg)
            print(f'headless, {robots} robots, {label}: {r}', flush=True)
            lines.append(f'| headless | on | {robots} | {label} | {r["steps_per_s"]:.0f} |')
    if not args.skip_solve:
        print(f'episodes to 95 % greedy success on map2_easy ({args.seeds} seeds):', flush=True)
        rows = episodes_to_solved(args.seeds, args.episodes, config, robots=8)
        lines += ['', '| seed | first eval >= 95 % (episode) | solved from (episode) | best '
                      'success | fixed-start length | env steps | wall s |',
                  '|---|---|---|---|---|---|---|']
        for row in rows:
            lines.append(f'| {row["seed"]} | {row["first_solved_episode"]} | '
                         f'{row["solved_from_episode"]} | {row["best_success"]:.0%} | '
                         f'{row["best_fixed_start_length"]} | {row["env_steps"]} | '
                         f'{row["wall_s"]} |')
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(main())
