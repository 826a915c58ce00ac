"""SapientinoRos-v0 over a real graph (sim_node + monitor_node processes): gymnasium's checker,
stable-baselines3 DQN trained through it, the vector version over namespaces, real time."""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from std_msgs.msg import Float64MultiArray

import sapientino_gym  # noqa: F401  registers SapientinoRos-v0
from automaton_monitor.monitor import StepRecord
from sapientino_gym.env import SapientinoRosEnv, SapientinoRosVectorEnv
from sapientino_launch.process_group import ros_args

BENCH = Path(__file__).resolve().parents[1] / 'bench'


def start_robot(g, namespace='', map_name='map1_easy', task='blue', mode='lockstep', **sim):
    suffix = f'_{namespace}' if namespace else ''
    ns = f'/{namespace}' if namespace else None
    g.start_node(f'sim{suffix}', 'sapientino_sim', 'sim_node',
                 ros_args(namespace=ns, params={'map': map_name, 'mode': mode, **sim}))
    g.start_node(f'monitor{suffix}', 'automaton_monitor', 'monitor_node',
                 ros_args(namespace=ns, params={'task': task, 'mode': mode}))


def test_passes_gymnasiums_checker_and_rewards_come_from_the_monitor(ros_graph):
    g = ros_graph
    start_robot(g)
    env = gym.make('SapientinoRos-v0', max_episode_steps=30, timeout=60.0,
                   domain_id=g.lease.domain_id)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        # Subscribed only now (this node is not spun while the env runs, so the checker's
        # records would fill its queue) and matched before the episode starts.
        records = []
        g.wait_matched(g.node.create_subscription(
            Float64MultiArray, 'dfa/step', lambda m: records.append(StepRecord.from_array(m.data)),
            100))
        obs, info = env.reset(seed=1)
        assert env.observation_space.contains(obs)
        assert obs[6:].tolist() == [1.0, 0.0]           # task 'blue': 2 DFA states, initial
        assert info['counterfactual'].shape == (2, 4)
        start = obs
        rewards, done, steps = [], False, 0
        while not done:
            obs, reward, terminated, truncated, info = env.step(1)   # FORWARD
            rewards.append(reward)
            done, steps = terminated or truncated, steps + 1
        assert truncated and steps == 30                 # the time limit
        episode = env.unwrapped.robot.episode
        g.spin_until(lambda: sum(r.episode == episode for r in records) >= 31,
                     what="the monitor's records of the episode")
        monitor = {r.step: r.result.reward for r in records if r.episode == episode}
        assert rewards == [monitor[k] for k in range(1, 31)]
        assert obs[1] > start[1]                          # heading 90 deg: it moved up (+y)
    finally:
        env.close()


def test_stable_baselines3_dqn_trains_through_the_graph(ros_graph):
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)

    g = ros_graph
    start_robot(g, random_start=True, seed=3)
    env = Monitor(gym.make('SapientinoRos-v0', max_episode_steps=100, timeout=60.0,
                           domain_id=g.lease.domain_id))
    try:
        model = DQN('MlpPolicy', env, learning_starts=200, train_freq=8, buffer_size=5000,
                    batch_size=64, target_update_interval=200, exploration_fraction=0.5,
                    policy_kwargs={'net_arch': [64, 64]}, seed=0, device='cpu')
        model.set_logger(Logger(None, []))  # no SB3-<date> folder left in the temp dir
        model.learn(total_timesteps=2000)
        assert model.num_timesteps == 2000
        lengths = env.get_episode_lengths()
        assert len(lengths) >= 2000 // 100 and all(1 <= n <= 100 for n in lengths)
        # what was learned is a policy over this environment's observations
        action, _ = model.predict(env.reset()[0], deterministic=True)
        assert env.action_space.contains(int(action))
    finally:
        env.close()


def test_vector_env_steps_robots_in_namespaces_and_autoresets(ros_graph):
    g = ros_graph
    for ns in ('robot1', 'robot2'):
        start_robot(g, ns)
    envs = SapientinoRosVectorEnv(['robot1', 'robot2'], max_episode_steps=5, timeout=60.0,
                                  domain_id=g.lease.domain_id)
    try:
        obs, info = envs.reset(seed=0)
        assert obs.shape == (2, 8) and envs.single_observation_space.contains(obs[0])
        for step in range(1, 6):
            obs, rewards, terminated, truncated, info = envs.step(np.array([1, 0]))
        assert truncated.all() and not terminated.any()
        assert info['final_obs'].shape == (2,) and info['_final_obs'].all()
        forward, turned = info['final_obs']
        assert forward[1] > turned[1]       # robot1 went up (heading 90 deg), robot2 turned
        assert (obs[:, :6] == obs[0, :6]).all()           # both back at the start
        assert info['step'].tolist() == [0, 0]
    finally:
        envs.close()


def test_realtime_mode_drives_a_robot_on_its_own_clock(ros_graph):
    g = ros_graph
    start_robot(g, mode='realtime', rate=20.0)
    env = SapientinoRosEnv(mode='realtime', control_period=0.2, max_episode_steps=10,
                           timeout=60.0, domain_id=g.lease.domain_id)
    try:
        obs, info = env.reset()
        start_y = obs[1]
        for _ in range(6):
            obs, reward, terminated, truncated, info = env.step(1)    # FORWARD
            assert not terminated
        assert obs[1] > start_y                          # it moved while the env waited
        assert reward == pytest.approx(env.robot.task.step(info['dfa_state'], None).reward)
    finally:
        env.close()


def test_sb3_baseline_runs_through_the_graph_as_well_as_headless():
    """bench/sb3_baseline.py's flag: the same training loop, stepping sim_node + monitor_node."""
    sys.path.insert(0, str(BENCH))
    from sb3_baseline import train_sb3

    common = dict(map_name='map1_easy', task_string='blue', seed=0, episodes=2, eval_every=0,
                  eval_starts=2, max_episode_steps=30, learning_starts=20, batch_size=16)
    graph = train_sb3(**common, through_graph=True)
    headless = train_sb3(**common)
    assert graph['episodes'] == headless['episodes'] == 2
    assert graph['env_steps'] == headless['env_steps'] == 60     # two time limits of 30
    assert graph['evaluations'][-1]['episodes'] == headless['evaluations'][-1]['episodes']
