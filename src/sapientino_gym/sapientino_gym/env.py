"""Gymnasium environments over the ROS graph: ``SapientinoRos-v0`` and its vector version.

Any robot of the contract (``odom`` in, ``cmd_vel`` out; ``sim_node`` or another) rewarded by
``monitor_node``: ``reset()`` calls the monitor's ``dfa/reset`` and the robot's ``reset``,
``step(action)`` publishes the action's Twist and returns what the step gave.

- ``mode='lockstep'`` (``sim_node mode:=lockstep``, monitor ``mode:=lockstep``): one action is
  one simulator step, paired by index (docs/interfaces.md); as fast as the graph runs.
- ``mode='realtime'`` (any other robot, monitor ``mode:=realtime``): act, wait
  ``control_period`` seconds of wall time, read the newest odometry and the colour events of
  that period; ``reset`` uses the robot's ``reset`` service only if it offers one.

Observation: float32 ``[6 + n_states]`` (:mod:`sapientino_gym.observation`), action:
``Discrete(5)`` (:mod:`sapientino_gym.action_twist`), reward and ``terminated`` from the
monitor's ``dfa/step`` (goal or failure), ``truncated`` at ``max_episode_steps``. ``info``:
``dfa_state``, ``dfa_state_before``, ``success``, ``step`` and
``counterfactual``, the monitor's table ``[n_states, 4]`` (u_next, reward, terminal, success for
every DFA state u-bar) for Counterfactual experiences for Reward Machines.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sapientino_contract.dynamics import DEFAULT_DYNAMICS
from sapientino_contract.features import Extent
from sapientino_gym.action_twist import N_ACTIONS
from sapientino_gym.graph_connection import GraphConnection
from sapientino_gym.observation import N_ODOMETRY_FEATURES
from sapientino_gym.ros_robot import Motion, RosRobot


def _extent(extent) -> Extent | None:
    if extent is None or isinstance(extent, Extent):
        return extent
    return Extent(*extent)


def _spaces(n_states: int) -> tuple[spaces.Box, spaces.Discrete]:
    size = N_ODOMETRY_FEATURES + n_states
    return (spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32), spaces.Discrete(N_ACTIONS))


class SapientinoRosEnv(gym.Env):
    """One robot namespace of the graph as a gymnasium environment (see the module docstring).

    ``namespace``: '' or e.g. 'robot1'; ``extent``: (width, height) cells for a robot that
    publishes no ``map``; ``domain_id``: the ROS domain (default: ``ROS_DOMAIN_ID``);
    ``timeout``: seconds to wait for any message before a TimeoutError
    that names it; ``turn_deg``/``accel``/``dt``: the robot model's step sizes.
    """

    metadata = {'render_modes': []}

    def __init__(self, namespace: str = '', mode: str = 'lockstep',
                 max_episode_steps: int = 500, extent=None, control_period: float = 1.0,
                 timeout: float = 10.0, turn_deg: float = DEFAULT_DYNAMICS.turn_deg,
                 accel: float = DEFAULT_DYNAMICS.accel, dt: float = DEFAULT_DYNAMICS.dt,
                 domain_id: int | None = None) -> None:
        if max_episode_steps < 1:
            raise ValueError(f'max_episode_steps must be at least 1, got {max_episode_steps}')
        self.max_episode_steps = max_episode_steps
        self.graph = GraphConnection(domain_id=domain_id)
        try:
            self.robot = RosRobot(self.graph, namespace, mode, _extent(extent),
                                  Motion(turn_deg, accel, dt), control_period, timeout)
            self.robot.connect()
        except BaseException:
            self.graph.close()
            raise
        self.observation_space, self.action_space = _spaces(self.robot.n_states)
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # The robot's start comes from its own parameters (sim_node: seed, random_start).
        super().reset(seed=seed)
        self.steps = 0
        return self.robot.reset()

    def step(self, action):
        robot = self.robot
        robot.act(int(action))
        if robot.mode == 'realtime':
            self.graph.spin_for(robot.control_period)
        self.graph.wait_until(robot.ready, robot.timeout,
                              f'step {robot.step_index} of {robot.topic("odom")} / dfa/step')
        outcome = robot.outcome()
        self.steps += 1
        truncated = not outcome.terminated and self.steps >= self.max_episode_steps
        return outcome.observation, outcome.reward, outcome.terminated, truncated, outcome.info

    def close(self) -> None:
        if getattr(self, 'graph', None) is not None:
            self.graph.close()
            self.graph = None


class SapientinoRosVectorEnv(VectorEnv):
    """Several robot namespaces stepped together (one process, one node), e.g. the robots of
    ``./run.sh --robots N`` without its agent: ``namespaces=['robot1', 'robot2']``.

    Autoreset in the same step (``AutoresetMode.SAME_STEP``): a robot that finished is reset at
    once; its last observation and info are in ``info['final_obs']``/``info['final_info']``.
    """

    metadata = {'render_modes': [], 'autoreset_mode': AutoresetMode.SAME_STEP}

    def __init__(self, namespaces: list[str], mode: str = 'lockstep',
                 max_episode_steps: int = 500, extent=None, control_period: float = 1.0,
                 timeout: float = 10.0, turn_deg: float = DEFAULT_DYNAMICS.turn_deg,
                 accel: float = DEFAULT_DYNAMICS.accel, dt: float = DEFAULT_DYNAMICS.dt,
                 domain_id: int | None = None,
                 num_envs: int | None = None) -> None:
        if not namespaces:
            raise ValueError('namespaces must name at least one robot')
        if num_envs is not None and num_envs != len(namespaces):     # gymnasium.make_vec's
            raise ValueError(f'num_envs={num_envs} but {len(namespaces)} namespaces')
        self.graph = GraphConnection('sapientino_gym_vector', domain_id)
        try:
            self.robots = [RosRobot(self.graph, ns, mode, _extent(extent),
                                    Motion(turn_deg, accel, dt), control_period, timeout)
                           for ns in namespaces]
            for robot in self.robots:
                robot.connect()
        except BaseException:
            self.graph.close()
            raise
        n_states = {r.n_states for r in self.robots}
        if len(n_states) != 1:
            raise ValueError(f'the robots run tasks with different numbers of DFA states '
                             f'{sorted(n_states)}')
        self.num_envs = len(self.robots)
        self.max_episode_steps = max_episode_steps
        self.single_observation_space, self.single_action_space = _spaces(n_states.pop())
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        observations, infos = [], {}
        for i, robot in enumerate(self.robots):
            obs, info = robot.reset()
            observations.append(obs)
            infos = self._add_info(infos, info, i)
        self.steps[:] = 0
        return np.stack(observations), infos

    def step(self, actions):
        actions = np.asarray(actions)
        for robot, action in zip(self.robots, actions):
            robot.act(int(action))
        if self.robots[0].mode == 'realtime':
            self.graph.spin_for(self.robots[0].control_period)
        self.graph.wait_until(lambda: all(r.ready() for r in self.robots),
                              self.robots[0].timeout, 'the step of every robot')
        observations = np.zeros((self.num_envs, *self.single_observation_space.shape),
                                dtype=np.float32)
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        for i, robot in enumerate(self.robots):
            outcome = robot.outcome()
            self.steps[i] += 1
            rewards[i], terminated[i] = outcome.reward, outcome.terminated
            truncated[i] = not outcome.terminated and self.steps[i] >= self.max_episode_steps
            observations[i], info = outcome.observation, outcome.info
            if terminated[i] or truncated[i]:
                infos = self._add_info(infos, {'final_obs': outcome.observation,
                                               'final_info': outcome.info}, i)
                observations[i], info = robot.reset()
                self.steps[i] = 0
            infos = self._add_info(infos, info, i)
        return observations, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs) -> None:
        if getattr(self, 'graph', None) is not None:
            self.graph.close()
            self.graph = None
