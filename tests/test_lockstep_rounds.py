"""Lockstep rounds (crm_agent.lockstep): act for every robot at once, learn after acting."""

import numpy as np
import torch

from crm_agent.dqn import DQNConfig
from sapientino_contract.features import OBS_DIM
from crm_agent.learner import Learner
from crm_agent.lockstep import Act, LockstepAgent, Odometry, Phase, RobotLockstep, take_round
from sapientino_contract.dfa_step import DfaStep

torch.set_num_threads(1)

N_STATES = 3


def record(episode, step, u=0):
    table = np.array([[u_bar, -0.01, 0.0, 0.0] for u_bar in range(N_STATES)])
    table[2] = [2, 0.0, 1.0, 1.0]
    return DfaStep(episode, step, u, u, -0.01, False, False, table)


def running(name, episode=1):
    robot = RobotLockstep(name)
    robot.begin_reset()
    robot.monitor_reset_done(episode)
    robot.sim_reset_done()
    return robot


def arrive(robot, k, episode=1):
    robot.on_odometry(Odometry(np.full(OBS_DIM, 0.01 * k, dtype=np.float32), v=0.1))
    robot.on_record(record(episode, k))
    return robot.hold_ready()


def agent_with(config, episodes=10):
    learner = Learner(OBS_DIM, N_STATES, config, seed=0)
    return LockstepAgent(learner, np.array([0, 1]), use_crm=True, max_episode_steps=1000,
                         train=True, episodes=episodes)


class CountingLearner:
    """Wraps a learner and counts act calls and their batch sizes."""

    def __init__(self, learner):
        self.inner, self.calls = learner, []

    def act(self, obs, dfa_state, greedy=False, **kwargs):
        self.calls.append((len(obs), greedy))
        return self.inner.act(obs, dfa_state, greedy, **kwargs)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_round_waits_for_every_running_robot_and_acts_in_one_forward_pass():
    agent = agent_with(DQNConfig(hidden=8, learning_starts=10_000))
    agent.learner = counting = CountingLearner(agent.learner)
    a, b, resetting = running('a'), running('b'), RobotLockstep('c')
    resetting.begin_reset()
    robots = [a, b, resetting]
    for robot in (a, b):
        agent.next_episode()
    assert arrive(a, 0)
    assert take_round(robots) == []                  # b still waits for its step 0
    assert 'other robots' in a.waiting_for
    assert arrive(b, 0)
    steps = take_round(robots)                       # a resetting robot holds nothing up
    assert [robot.name for robot, _ in steps] == ['a', 'b']
    assert a.held is None and b.held is None and take_round(robots) == []
    outcomes = agent.process_round(steps)
    assert [type(o) for o in outcomes] == [Act, Act] and [o.robot for o in outcomes] == ['a', 'b']
    assert counting.calls == [(2, False)]            # both actions from one forward pass
    # step 1 of both: the experiences are stored, one more batched call
    arrive(a, 1)
    arrive(b, 1)
    agent.process_round(take_round(robots))
    assert counting.calls[-1] == (2, False) and counting.inner.env_steps == 2


def test_greedy_and_training_robots_get_one_forward_pass_each():
    agent = agent_with(DQNConfig(hidden=8, learning_starts=10_000))
    agent.learner = counting = CountingLearner(agent.learner)
    a, b, c = running('a'), running('b'), running('c')
    b.greedy = True
    for robot in (a, b, c):
        arrive(robot, 0)
    outcomes = agent.process_round(take_round([a, b, c]))
    assert all(isinstance(o, Act) for o in outcomes)
    assert sorted(counting.calls) == [(1, True), (2, False)]


def test_a_held_step_is_forgotten_when_the_episode_is_restarted():
    robot = running('a')
    assert arrive(robot, 0)
    robot.begin_reset()
    assert robot.held is None and robot.phase is Phase.RESETTING_MONITOR
    assert take_round([robot]) == []


def test_a_round_stores_without_training_and_learn_runs_the_same_schedule():
    config = DQNConfig(hidden=8, learning_starts=4, batch_size=4, gradient_steps=2,
                       train_every=1)
    agent = agent_with(config)
    reference = Learner(OBS_DIM, N_STATES, config, seed=0)   # the headless order: observe()
    robots = [running('a'), running('b')]
    for robot in robots:
        agent.next_episode()
        arrive(robot, 0)
    agent.process_round(take_round(robots))
    for k in range(1, 8):
        for robot in robots:
            arrive(robot, k)
        steps = take_round(robots)
        before = agent.learner.updates
        agent.process_round(steps)
        assert agent.learner.updates == before           # acting does not train
        done = agent.learn()                               # ... learning after it does
        for robot, step in steps:
            reference.observe(agent._crm_from_rows(step.odometry.features, 0,
                                                   step.odometry.features, step.record,
                                                   agent.decision_states, True), env_steps=1)
        assert agent.learner.env_steps == reference.env_steps == 2 * k
        assert agent.learner.updates == reference.updates  # updates per env step unchanged
        assert done == agent.learner.updates - before
    assert agent.learner.updates == ((14 - 4) // 1 + 1) * 2


def test_the_map_model_learns_what_the_plain_table_match_learns():
    from automaton_monitor.task import Task
    from crm_agent.lookahead import MapModel, symbol_of_table
    from sapientino_contract.features import Extent, map_state_features, pose_from_features

    task = Task.from_task_string('blue,green')
    extent = Extent(9, 4, 0.4)
    decision = np.flatnonzero(~task.is_terminal_state)
    tables = {event: np.array([[r.u_next, r.reward, r.terminal, r.success]
                               for r in task.counterfactual(event)], dtype=np.float64)
              for event in ('', 'blue', 'green')}
    learner = Learner(OBS_DIM, task.n_states, DQNConfig(hidden=8), seed=0)
    agent = LockstepAgent(learner, decision, True, 1000, True, 1,
                          map_model=MapModel(np.zeros((4, 9), dtype=bool)), extent=extent,
                          task_tables=(task.next_state, task.reward))
    reference = MapModel(np.zeros((4, 9), dtype=bool))
    rng = np.random.default_rng(0)
    x, y = 2.0, 2.0
    for _ in range(400):   # small moves: most stay in their cell, some cross into the next
        nx = float(np.clip(x + rng.uniform(-0.4, 0.4), 0, 8))
        ny = float(np.clip(y + rng.uniform(-0.4, 0.4), 0, 3))
        table = tables[rng.choice(['', 'blue', 'green'])]
        before = map_state_features(np.array([x]), np.array([y]), np.array([90.0]),
                                    np.array([0.1]), extent)[0]
        after = map_state_features(np.array([nx]), np.array([ny]), np.array([90.0]),
                                   np.array([0.1]), extent)[0]
        record = DfaStep(1, 1, 0, int(table[0, 0]), float(table[0, 1]), False, False, table)
        agent.map_learning.learn(before, after, record.table)
        symbol = symbol_of_table(table, task.next_state, task.reward, decision)
        x0, y0, _, _ = pose_from_features(before, extent)
        x1, y1, _, _ = pose_from_features(after, extent)
        reference.observe(x0, y0, x1, y1, symbol)
        x, y = nx, ny
    assert (reference.symbols >= 0).sum() > 5
    np.testing.assert_array_equal(agent.map_model.symbols, reference.symbols)
    assert len(agent.map_learning.symbols) <= 3
