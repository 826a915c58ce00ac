"""Greedy acting that never repeats an action from the same state (crm_agent.loop_breaker)."""

import numpy as np
import pytest
import torch

from automaton_monitor.task import Task
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lookahead import attach_lookahead
from crm_agent.loop_breaker import LoopBreaker, rollout_policy
from sapientino_contract.dynamics import Action, Dynamics
from sapientino_contract.features import OBS_DIM, Extent, map_state_features
from sapientino_contract.maps import parse_map
from sapientino_train.evaluation import evaluate, evaluation_starts, rollouts

GRID = parse_map('|    |\n|   b|\n|    |\n')


def test_it_allows_what_was_not_taken_from_a_state_until_all_was():
    breaker = LoopBreaker(n_actions=3)
    obs = np.array([[0.5, 0.25], [0.5, 0.25]], np.float32)
    u = np.array([0, 1])
    assert breaker.allowed(['a', 'b'], obs, u) is None        # nothing met before
    breaker.record(['a', 'b'], obs, u, np.array([2, 0]))
    np.testing.assert_array_equal(breaker.allowed(['a', 'b'], obs, u),
                                  [[True, True, False], [False, True, True]])
    # another DFA state, another robot, another observation: not the same state
    assert breaker.allowed(['a'], obs[:1], np.array([1])) is None
    assert breaker.allowed(['c'], obs[:1], u[:1]) is None
    assert breaker.allowed(['a'], obs[:1] + 1e-3, u[:1]) is None
    breaker.record(['a'], obs[:1], u[:1], np.array([0]))
    breaker.record(['a'], obs[:1], u[:1], np.array([1]))
    assert breaker.allowed(['a'], obs[:1], u[:1]) is None     # all taken: all allowed again
    breaker.record(['a'], obs[:1], u[:1], np.array([1]))      # ... and counting starts anew
    np.testing.assert_array_equal(breaker.allowed(['a'], obs[:1], u[:1]), [[True, False, True]])
    breaker.reset('a')
    assert breaker.allowed(['a'], obs[:1], u[:1]) is None


def test_the_learner_takes_the_best_allowed_action_and_the_shield_comes_first():
    learner = Learner(3, 1, DQNConfig(hidden=8, policy_tau=1.0, lookahead=0), seed=0)
    obs = np.zeros((2, 3), np.float32)
    u = np.zeros(2, np.int64)
    q = learner.policy_values(obs, u)[0]
    order = np.argsort(-q)
    allowed = np.ones((2, 5), bool)
    allowed[:, order[0]] = False
    assert (learner.act(obs, u, greedy=True, allowed=allowed) == order[1]).all()

    class OnlyBest:                     # a shield that allows only the network's first choice
        def safe(self, obs, u):
            safe = np.zeros((len(u), 5), bool)
            safe[:, order[0]] = True
            return safe
    learner.shield = OnlyBest()
    # nothing both safe and allowed: the shield's choice stands
    assert (learner.act(obs, u, greedy=True, allowed=allowed) == order[0]).all()


def spinning_learner(config: DQNConfig) -> Learner:
    """A learner whose Q-values are all 0: its greedy action is LEFT everywhere (it spins)."""
    task = Task.from_task_string('blue')
    learner = Learner(OBS_DIM, task.n_states, config, seed=0)
    with torch.no_grad():
        for param in learner.q_net.parameters():
            param.zero_()
    return learner


def test_an_evaluation_through_the_loop_breaker_gets_out_of_a_greedy_loop():
    """The evaluation protocol as the trainers run it (rollout_policy): a policy that spins
    on the spot forever times out from every start; with the loop breaker no robot takes an
    action twice from a state until it has taken every action from it, and some get to blue."""
    task = Task.from_task_string('blue')
    config = DQNConfig(hidden=4, policy_tau=1.0, lookahead=0)
    plain = spinning_learner(DQNConfig(hidden=4, policy_tau=1.0, lookahead=0,
                                       break_loops=False))
    stuck = evaluate(rollout_policy(plain), GRID, task, n_random=10, max_steps=300)
    assert stuck.success_rate == 0 and stuck.mean_length == 300
    learner = spinning_learner(config)
    x, y, theta = evaluation_starts(GRID, Dynamics(), 10)
    taken: list[dict] = [{} for _ in range(len(x))]
    repeated = []
    policy = rollout_policy(learner)

    def watch(obs, u):
        actions = policy(obs, u)
        for i, (o, uu, a) in enumerate(zip(obs, u, actions)):
            done = taken[i].setdefault((o.tobytes(), int(uu)), set())
            if a in done and len(done) < 5:
                repeated.append(i)
            done.add(int(a))
        return actions
    result = rollouts(watch, GRID, task, x, y, theta, None, 300)
    assert not repeated
    assert result.success.any()
    assert policy.breaker.broken > 0


def test_old_runs_act_without_it():
    assert DQNConfig().break_loops
    assert not DQNConfig.from_stored({}).break_loops


def pose_obs(*poses, extent):
    """Features of (column, row, heading deg, speed) poses, as the agent sees them."""
    x, y, theta, v = (np.array(c, dtype=np.float64) for c in zip(*poses))
    return map_state_features(x, y, theta, v, extent).astype(np.float32)


def test_re_entering_a_pose_it_left_it_takes_another_action_but_may_stay_in_one():
    """The near-repeat of the generated benchmark's gen08 (seed 0, final policy): pushed against
    the left border the robot turns and drives on, and comes back to heading 120 a few hundredths
    of a cell from where it was: no exact repeat, so only the pose rule sees the loop."""
    extent = Extent(12, 10, 0.4)
    first, turned, back = pose_obs((0.0, 0.37, 120, 0.0), (0.0, 0.29, 150, 0.0),
                                   (0.0, 0.29, 120, 0.0), extent=extent)
    u = np.zeros(1, np.int64)
    exact, by_pose = LoopBreaker(5), LoopBreaker(5, extent, 0.25)
    for breaker in (exact, by_pose):
        breaker.record(['r'], first[None], u, np.array([Action.FORWARD]))
        breaker.record(['r'], turned[None], u, np.array([Action.RIGHT]))
    assert exact.allowed(['r'], back[None], u) is None      # a state it never acted from
    allowed = by_pose.allowed(['r'], back[None], u)
    assert allowed is not None and not allowed[0, Action.FORWARD] and allowed[0].sum() == 4
    # another DFA state or a pose further than the resolution: not the same pose
    assert by_pose.allowed(['r'], back[None], np.ones(1, np.int64)) is None
    assert by_pose.allowed(['r'], pose_obs((0.0, 0.6, 120, 0.0), extent=extent), u) is None
    # staying in a pose (driving straight through it, several real-time ticks) is free
    moving = pose_obs((3.0, 3.0, 0, 0.4), (3.04, 3.0, 0, 0.4), (3.08, 3.0, 0, 0.4),
                      extent=extent)
    for k in range(3):
        assert by_pose.allowed(['s'], moving[k:k + 1], u) is None
        by_pose.record(['s'], moving[k:k + 1], u, np.array([Action.NOP]))
    by_pose.reset('r')
    assert by_pose.allowed(['r'], back[None], u) is None


def test_rollouts_key_poses_by_the_map_the_lookahead_knows():
    """What the trainers' evaluations get (rollout_policy): the learner's config and the extent
    attach_lookahead gave it; old runs and ``loop_resolution=0`` keep exact states only."""
    task = Task.from_task_string('blue')
    learner = spinning_learner(DQNConfig(hidden=4, policy_tau=1.0))
    extent = Extent(GRID.cols, GRID.rows, 0.4)
    attach_lookahead(learner, None, task, extent)
    breaker = rollout_policy(learner).breaker
    assert breaker.resolution == DQNConfig().loop_resolution == 0.25
    assert breaker.extent is extent
    learner.config.loop_resolution = 0.0
    assert rollout_policy(learner).breaker.resolution == 0.0
    assert DQNConfig.from_stored({}).loop_resolution == 0.0
    with pytest.raises(ValueError, match='loop_resolution'):
        DQNConfig(loop_resolution=-1.0).validate()


def test_a_loaded_checkpoint_keys_poses_with_or_without_a_map_model(tmp_path):
    """``agent_node mode:=eval`` and the offline tools act from a loaded checkpoint: its
    rollouts key poses by the stored extent even where no map model was stored."""
    from crm_agent.checkpoint import load_checkpoint, save_checkpoint
    task = Task.from_task_string('blue')
    learner = spinning_learner(DQNConfig(hidden=4, lookahead=0, map_prior=0.0))
    path = save_checkpoint(tmp_path / 'c.pt', learner, task.to_description(), Extent(4, 3, 0.4))
    loaded = load_checkpoint(path)
    breaker = rollout_policy(loaded.learner).breaker
    assert breaker.resolution == 0.25
    assert (breaker.extent.width, breaker.extent.height) == (4, 3)
