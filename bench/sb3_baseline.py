"""The off-the-shelf baseline of issue 7: stable-baselines3 DQN on ``Sapientino-v0`` + the DFA.

What a user would build instead of our agent: ``gymnasium.make('Sapientino-v0', ...)`` wrapped
so that the observation is the same six odometry features our agent sees plus a one-hot of the
DFA state, the reward is the same shaped reward (``automaton_monitor.task.Task``), the episode
terminates on goal or failure and is truncated at the time limit (gymnasium's ``TimeLimit``, so
SB3 bootstraps through truncations). Evaluation is ours (:func:`sapientino_train.evaluation.evaluate`:
100 random starts + the fixed start), every ``eval_every`` finished training episodes.

With ``through_graph=True`` (``--through-graph``) SB3 trains on the same task through the ROS
graph instead: ``sim_node`` (lockstep) and ``monitor_node`` as processes on a domain of their
own, and ``SapientinoRos-v0`` (package ``sapientino_gym``) between them and SB3; the observation
and reward are the same (the monitor's reward from the same task and gamma). Evaluation stays
headless (the same dynamics, map and task, far faster than stepping the graph).

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/sb3_baseline.py \
        --map map1_easy --episodes 30 [--through-graph]'

Hyperparameters (:data:`SB3_DQN_KWARGS`): the rl-baselines3-zoo DQN settings for LunarLander-v2,
the closest zoo task (discrete actions, shaped dense reward, episodes of hundreds of steps) --
what a user copies rather than SB3's Atari-oriented defaults (target update every 10,000 steps,
learning rate 1e-4, 1e6 buffer), which barely move within a few hundred episodes.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import time
from typing import Any, Iterator

import gymnasium as gym
import numpy as np

from automaton_monitor.shaping import RewardSettings
from automaton_monitor.task import Task
from sapientino_contract.features import OBS_DIM, Extent, map_state_features
from sapientino_train.evaluation import EVAL_SEED, evaluate

#: rl-baselines3-zoo hyperparams/dqn.yml, LunarLander-v2 (policy MlpPolicy).
SB3_DQN_KWARGS: dict[str, Any] = {
    'learning_rate': 6.3e-4,
    'batch_size': 128,
    'buffer_size': 50_000,
    'learning_starts': 0,
    'gamma': 0.99,
    'target_update_interval': 250,
    'train_freq': 4,
    'gradient_steps': -1,
    'exploration_fraction': 0.12,
    'exploration_final_eps': 0.1,
    'policy_kwargs': {'net_arch': [256, 256]},
}


class DfaTaskWrapper(gym.Wrapper):
    """Sapientino-v0 plus the task DFA: observation ``[6 features, one-hot(dfa_state)]``,
    reward and termination from the task, ``info['is_success']`` on the last step."""

    def __init__(self, env: gym.Env, task: Task) -> None:
        super().__init__(env)
        self.task = task
        grid = env.unwrapped.grid
        self.extent = Extent(grid.cols, grid.rows, env.unwrapped.dyn.v_max)
        n = OBS_DIM + task.n_states
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self.dfa_state = task.initial

    def _observation(self, info: dict) -> np.ndarray:
        features = map_state_features(np.array([info['x']]), np.array([info['y']]),
                                      np.array([info['theta_deg']]), np.array([info['v']]),
                                      self.extent)[0]
        return observation(features, self.dfa_state, self.task.n_states)

    def reset(self, **kwargs):
        _, info = self.env.reset(**kwargs)
        start = self.task.step(self.task.initial, info['colour_event'])
        if start.terminal:
            raise ValueError('the start cell already ends the task')
        self.dfa_state = start.u_next
        info['dfa_state'] = self.dfa_state
        return self._observation(info), info

    def step(self, action):
        _, _, _, truncated, info = self.env.step(action)
        result = self.task.step(self.dfa_state, info['colour_event'])
        self.dfa_state = result.u_next
        info['dfa_state'] = self.dfa_state
        info['is_success'] = result.success
        return self._observation(info), result.reward, result.terminal, truncated, info


def observation(features: np.ndarray, dfa_state, n_states: int) -> np.ndarray:
    """Features [..., 6] and DFA states [...] -> the baseline's observation [..., 6 + n]."""
    one_hot = np.eye(n_states, dtype=np.float32)[np.asarray(dfa_state, dtype=np.int64)]
    return np.concatenate([np.asarray(features, dtype=np.float32), one_hot], axis=-1)


def make_env(map_name: str, task: Task, max_episode_steps: int = 500,
             random_start: bool = True) -> gym.Env:
    """The baseline's training environment (random starts like our trainer's default)."""
    import sapientino_sim  # noqa: F401  registers Sapientino-v0

    env = gym.make('Sapientino-v0', map_name=map_name, random_start=random_start,
                   max_episode_steps=max_episode_steps)
    return DfaTaskWrapper(env, task)


class SuccessInfo(gym.Wrapper):
    """``info['is_success']`` (what SB3 and the budget callback read) from the monitor's."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info['is_success'] = bool(info['success'])
        return obs, reward, terminated, truncated, info


@contextlib.contextmanager
def graph_env(map_name: str, task_string: str, gamma: float, seed: int,
              max_episode_steps: int = 500, random_start: bool = True) -> Iterator[gym.Env]:
    """``SapientinoRos-v0`` over sim_node + monitor_node processes, stopped on exit."""
    import sapientino_gym  # noqa: F401  registers SapientinoRos-v0
    from sapientino_launch.process_group import ProcessGroup, ros_args
    from sapientino_launch.ros_domain import reserve_domain

    lease = reserve_domain()
    env_vars = dict(os.environ)
    env_vars.update(lease.env())
    group = ProcessGroup(env=env_vars)
    env = None
    try:
        group.start_node('sim_node', 'sapientino_sim', 'sim_node', ros_args(params={
            'map': map_name, 'mode': 'lockstep', 'random_start': random_start, 'seed': seed}))
        group.start_node('monitor_node', 'automaton_monitor', 'monitor_node', ros_args(params={
            'task': task_string, 'mode': 'lockstep', 'gamma': gamma}))
        env = SuccessInfo(gym.make('SapientinoRos-v0', max_episode_steps=max_episode_steps,
                                   timeout=30.0, domain_id=lease.domain_id))
        yield env
    finally:
        if env is not None:
            env.close()
        group.stop()
        lease.release()


def train_sb3(map_name: str, task_string: str, seed: int, episodes: int, eval_every: int = 10,
              eval_starts: int = 100, max_episode_steps: int = 500,
              max_env_steps: int | None = None, through_graph: bool = False,
              **overrides: Any) -> dict:
    """Train SB3 DQN for ``episodes`` training episodes; evaluate every ``eval_every``.

    Returns a dict shaped like ``sapientino_train.headless_trainer.TrainResult.to_dict()`` (the keys the
    benchmark reads: ``evaluations`` rows with ``episode``, ``env_steps``, ``success_rate``,
    ``mean_length``, ``fixed_start_success``, ``fixed_start_length``, ``solved``).
    """
    import torch

    torch.set_num_threads(1)
    kwargs = {**SB3_DQN_KWARGS, **overrides}
    task = Task.from_task_string(task_string, RewardSettings(gamma=kwargs['gamma']))
    if through_graph:
        from sapientino_contract.dynamics import Dynamics
        from sapientino_contract.maps import load_map

        with graph_env(map_name, task_string, kwargs['gamma'], seed,
                       max_episode_steps) as env:
            return _train(env, load_map(map_name), Dynamics(), task, seed, episodes,
                          eval_every, eval_starts, max_episode_steps, max_env_steps, kwargs)
    env = make_env(map_name, task, max_episode_steps)
    env.reset(seed=seed)
    return _train(env, env.unwrapped.grid, env.unwrapped.dyn, task, seed, episodes, eval_every,
                  eval_starts, max_episode_steps, max_env_steps, kwargs)


def _train(env: gym.Env, grid, dyn, task: Task, seed: int, episodes: int, eval_every: int,
           eval_starts: int, max_episode_steps: int, max_env_steps: int | None,
           kwargs: dict) -> dict:
    """SB3 DQN on ``env`` (headless or through the graph); evaluation on ``grid``/``dyn``."""
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    if task.n_states + OBS_DIM != env.observation_space.shape[0]:
        raise ValueError(f'the environment observes {env.observation_space.shape[0]} values, '
                         f'the task needs {OBS_DIM} + {task.n_states}')
    model = DQN('MlpPolicy', env, seed=seed, verbose=0, device='cpu', **kwargs)
    # SB3's default logger makes an (empty) SB3-<date> folder in the temp dir at every learn()
    model.set_logger(Logger(None, []))
    evaluations: list[dict] = []
    wall_start = time.monotonic()

    def run_evaluation(finished: int, env_steps: int) -> None:
        def policy(features: np.ndarray, dfa_state: np.ndarray) -> np.ndarray:
            obs = observation(features, dfa_state, task.n_states)
            return model.predict(obs, deterministic=True)[0]

        result = evaluate(policy, grid, task, dyn, eval_starts, EVAL_SEED, max_episode_steps)
        evaluations.append({'episode': finished, 'env_steps': env_steps, **result.to_dict(),
                            'wall_s': round(time.monotonic() - wall_start, 3)})

    class EpisodeBudget(BaseCallback):
        """Counts finished episodes, evaluates every ``eval_every``, stops at the budget."""

        def __init__(self) -> None:
            super().__init__()
            self.finished = 0
            self.successes = 0

        def _on_step(self) -> bool:
            for done, info in zip(self.locals['dones'], self.locals['infos']):
                if done:
                    self.finished += 1
                    self.successes += int(bool(info.get('is_success', False)))
                    if eval_every and self.finished % eval_every == 0 \
                            and self.finished < episodes:
                        run_evaluation(self.finished, self.num_timesteps)
            return self.finished < episodes

    budget = EpisodeBudget()
    total = max_env_steps or episodes * max_episode_steps
    model.learn(total_timesteps=total, callback=budget)
    run_evaluation(budget.finished, model.num_timesteps)
    wall = time.monotonic() - wall_start
    return {'episodes': budget.finished, 'env_steps': int(model.num_timesteps),
            'wall_s': round(wall, 3), 'sps': round(model.num_timesteps / max(wall, 1e-9), 1),
            'training_success_rate': budget.successes / max(budget.finished, 1),
            'evaluations': evaluations, 'hyperparameters': dict(kwargs)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--map', default='map1_easy')
    parser.add_argument('--task', default=None, help='default: the seed task of the map')
    parser.add_argument('--episodes', type=int, default=30)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--max-episode-steps', type=int, default=500)
    parser.add_argument('--eval-every', type=int, default=10)
    parser.add_argument('--eval-starts', type=int, default=100)
    parser.add_argument('--through-graph', action='store_true',
                        help='train through sim_node + monitor_node (SapientinoRos-v0) instead '
                             'of the headless Sapientino-v0')
    args = parser.parse_args(argv)
    from sapientino_contract.maps import SEED_TASKS

    task = args.task or ','.join(SEED_TASKS[args.map])
    result = train_sb3(args.map, task, args.seed, args.episodes, args.eval_every,
                       args.eval_starts, args.max_episode_steps,
                       through_graph=args.through_graph)
    result['through_graph'] = args.through_graph
    print(json.dumps({k: v for k, v in result.items() if k != 'hyperparameters'}, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
