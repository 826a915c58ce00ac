"""The shield: actions that keep a robot out of the task's failure states (crm_agent.shield)."""

import itertools

import numpy as np
import pytest

from automaton_monitor.task import Task
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead, snapped_pose
from crm_agent.shield import Shield
from sapientino_contract.dynamics import Dynamics, RobotState, step
from sapientino_contract.features import OBS_DIM, Extent, map_state_features
from sapientino_contract.maps import parse_map

# 9 x 5, yellow in the middle row: "never yellow, blue then red" (gen03's task)
MAP = parse_map('|         |\n|r        |\n|    yyyyb|\n|         |\n|         |\n')
NEVER = 'G(!yellow) & F(blue & X F red)'
UNTIL = '(!yellow U blue) & F(blue & X F red)'
DYN = Dynamics()
EXTENT = Extent(MAP.cols, MAP.rows)


@pytest.fixture(scope='module')
def never():
    return Task.from_task_string(NEVER)


def failure_states(task):
    return np.array([u in task.dfa.failure for u in range(task.dfa.n_states)])


def features(states):
    return map_state_features(np.array([s.x for s in states]), np.array([s.y for s in states]),
                              np.array([s.theta_deg for s in states]),
                              np.array([s.v for s in states]), EXTENT)


def scalar_safe(grid, task, state, u, horizon):
    """Safe first actions, one sequence at a time with the scalar dynamics."""
    safe = np.zeros(5, dtype=bool)
    for seq in itertools.product(range(5), repeat=horizon):
        s, uu, ok = state, u, True
        for action in seq:
            s, event = step(grid, DYN, s, action)
            result = task.step(uu, event)
            if result.u_next in task.dfa.failure:
                ok = False
                break
            uu = result.u_next
            if result.terminal:
                break
        safe[seq[0]] |= ok
    return safe if safe.any() else np.ones(5, dtype=bool)


STATES = [RobotState(4.05, 0.93, 270.0, 0.4),   # above yellow, heading south, fast
          RobotState(2.93, 2.0, 0.0, 0.3),      # west of yellow, heading east
          RobotState(4.0, 1.43, 270.0, 0.4),    # committed: every action enters yellow
          RobotState(2.0, 2.0, 90.0, 0.0),      # far from it
          RobotState(8.0, 1.07, 270.0, 0.2)]    # above blue, beside yellow


@pytest.mark.parametrize('horizon', [1, 2, 3])
def test_safe_actions_equal_the_scalar_dynamics_enumeration(never, horizon):
    model = MapModel.from_grid(MAP, never)         # every cell's colour known
    shield = Shield(model, never.next_state, never.terminal, failure_states(never), EXTENT,
                    horizon)
    u = np.full(len(STATES), never.dfa.initial)
    obs = features(STATES)
    got = shield.safe(obs, u)
    # the reference steps from the pose the features give (float32), as the shield does
    for i, pose in enumerate(zip(*snapped_pose(obs, EXTENT, DYN))):
        state = RobotState(*(float(value) for value in pose))
        np.testing.assert_array_equal(got[i], scalar_safe(MAP, never, state, int(u[i]),
                                                          horizon), err_msg=str(state))
    if horizon >= 2:
        assert not got[1].all()    # heading at yellow: going on is unsafe two steps ahead
        assert not got[0].all()
    assert got[2].all()            # committed: nothing left to choose, no restriction


# Poses a hair from a cell boundary, one step (at their speed) short of it: the robot's own
# (float64) next position lies inside the yellow row, the float32 features' just outside it.
ON_THE_EDGE = [RobotState(6.0, 2.599999999999, 90.0, 0.1),
               RobotState(4.0, 1.400000000001, 270.0, 0.1)]


@pytest.mark.parametrize('horizon', [1, 3])
def test_no_action_is_called_safe_that_the_robots_own_pose_makes_unsafe(never, horizon):
    model = MapModel.from_grid(MAP, never)
    shield = Shield(model, never.next_state, never.terminal, failure_states(never), EXTENT,
                    horizon)
    u = np.full(len(ON_THE_EDGE), never.dfa.initial)
    got = shield.safe(features(ON_THE_EDGE), u)
    for i, state in enumerate(ON_THE_EDGE):
        truth = scalar_safe(MAP, never, state, int(u[i]), horizon)
        # the case itself: from the features' pose, NOP would look safe
        pose = RobotState(*(float(value[0]) for value in snapped_pose(
            features([state]), EXTENT, DYN)))
        assert scalar_safe(MAP, never, pose, int(u[i]), horizon)[4] and not truth[4]
        assert not (got[i] & ~truth).any(), (state, got[i], truth)
        assert got[i][3]      # braking stays safe


def test_a_colour_never_seen_is_not_avoided(never):
    shield = Shield(MapModel(MAP.blocked_grid), never.next_state, never.terminal,
                    failure_states(never), EXTENT, 3)
    assert shield.safe(features(STATES), np.zeros(len(STATES), dtype=np.int64)).all()


def test_until_the_other_colour_the_shield_lifts():
    until = Task.from_task_string(UNTIL)
    model = MapModel.from_grid(MAP, until)
    shield = Shield(model, until.next_state, until.terminal, failure_states(until), EXTENT, 3)
    state = [STATES[1]]
    before = shield.safe(features(state), np.array([until.dfa.initial]))
    after_blue = until.step(until.dfa.initial, 'blue').u_next
    after = shield.safe(features(state), np.array([after_blue]))
    assert not before.all() and after.all()


def learner_with_model(task, shield_horizon, seed=0, exploration=True):
    config = DQNConfig(shield=shield_horizon, shield_exploration=exploration,
                       epsilon_start=1.0, epsilon_end=1.0)
    learner = Learner(OBS_DIM, task.dfa.n_states, config, seed)
    attach_lookahead(learner, MapModel.from_grid(MAP, task), task, EXTENT, DYN)
    return learner


def test_exploration_and_greedy_actions_stay_safe(never):
    learner = learner_with_model(never, 3)
    assert learner.shield is not None
    obs = features([STATES[1]] * 200)
    u = np.full(200, never.dfa.initial)
    safe = learner.shield.safe(obs[:1], u[:1])[0]
    explored = learner.act(obs, u)                 # epsilon 1: every action random
    assert safe[explored].all() and len(set(explored.tolist())) == safe.sum()
    greedy = learner.act(obs[:1], u[:1], greedy=True)
    assert safe[greedy].all()
    unshielded = learner_with_model(never, 0).act(obs, u)
    assert not safe[unshielded].all()              # without it, random actions enter yellow


def test_by_default_only_greedy_actions_are_shielded(never):
    learner = learner_with_model(never, 3, exploration=False)
    obs = features([STATES[1]] * 200)
    u = np.full(200, never.dfa.initial)
    safe = learner.shield.safe(obs[:1], u[:1])[0]
    assert not safe[learner.act(obs, u)].all()     # training: epsilon-greedy as without it
    assert safe[learner.act(obs[:1], u[:1], greedy=True)].all()
    assert DQNConfig().shield == 3 and not DQNConfig().shield_exploration


def test_a_task_without_failure_states_gets_no_shield_and_the_same_actions():
    task = Task.from_task_string('blue,red')
    shielded, plain = learner_with_model(task, 3, seed=5), learner_with_model(task, 0, seed=5)
    assert shielded.shield is None
    obs = features(STATES * 20)
    u = np.zeros(len(obs), dtype=np.int64)
    np.testing.assert_array_equal(shielded.act(obs, u), plain.act(obs, u))


def test_old_checkpoints_run_without_a_shield():
    assert DQNConfig.from_stored({}).shield == 0
    with pytest.raises(ValueError, match='shield'):
        DQNConfig(shield=7).validate()
