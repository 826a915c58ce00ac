"""crm_agent.dqn and crm_agent.learner: targets, the update step, schedules, the chain task."""

import argparse

import numpy as np
import pytest
import torch

from crm_agent.dqn import DQNConfig, epsilon_at, learning_rate_at, td_target, update, update_target
from crm_agent.dqn_numpy import NumpyDQN
from crm_agent.options import add_arguments, field_help, from_arguments
from crm_agent.learner import Learner
from crm_agent.network import GatedExpertQNetwork
from crm_agent.replay_buffer import Batch, Transitions

torch.set_num_threads(1)

CHAIN = 5       # positions 0..4; reaching 4 is the goal (terminal, reward 1)
RIGHT = 1       # FORWARD moves right, LEFT (0) moves left (not below 0), the others stay
GAMMA = 0.9


def chain_step(position: np.ndarray, action: np.ndarray):
    nxt = np.where(action == RIGHT, position + 1,
                   np.where(action == 0, np.maximum(position - 1, 0), position))
    done = nxt == CHAIN - 1
    return nxt, done.astype(np.float32), done.astype(np.float32)


def one_hot(position: np.ndarray) -> np.ndarray:
    return np.eye(CHAIN, dtype=np.float32)[position]


def all_chain_transitions() -> Transitions:
    pos, act = np.meshgrid(np.arange(CHAIN - 1), np.arange(5), indexing='ij')
    pos, act = pos.ravel(), act.ravel()
    nxt, reward, terminal = chain_step(pos, act)
    zeros = np.zeros_like(pos)
    return Transitions(one_hot(pos), zeros, act, reward, one_hot(nxt), zeros, terminal)


def test_update_learns_the_chain_values():
    # The plain DQN target (no action-gap terms), whose fixed point is gamma ** distance.
    config = DQNConfig(hidden=32, gamma=GAMMA, learning_rate=3e-3, batch_size=20,
                       learning_starts=0, tau=0.05, buffer_size=100, gradient_steps=1,
                       advantage_learning=0.0, idle_penalty=0.0)
    learner = Learner(CHAIN, 1, config, seed=0)
    for _ in range(20):
        learner.buffer.add_batch(all_chain_transitions())
    learner.env_steps = 1500
    learner.train_due()
    assert learner.updates == 1501
    q = learner.q_values(one_hot(np.arange(CHAIN - 1)), np.zeros(CHAIN - 1, dtype=np.int64))
    expected_right = GAMMA ** (CHAIN - 2 - np.arange(CHAIN - 1))
    np.testing.assert_allclose(q[:, RIGHT], expected_right, atol=0.05)
    assert np.all(q.argmax(axis=1) == RIGHT)


def test_learner_loop_solves_the_chain_from_experience():
    """act -> environment -> observe, the way the trainer and the node drive the learner
    (the default DQN terms: 2 updates per env step, advantage learning, idle penalty)."""
    config = DQNConfig(hidden=32, gamma=GAMMA, batch_size=32, learning_starts=50,
                       epsilon_decay_steps=400, tau=0.05, buffer_size=2000)
    learner = Learner(CHAIN, 1, config, seed=1)
    position = np.zeros(4, dtype=np.int64)
    u = np.zeros(4, dtype=np.int64)
    for _ in range(300):
        action = learner.act(one_hot(position), u)
        nxt, reward, terminal = chain_step(position, action)
        learner.observe(Transitions(one_hot(position), u, action, reward, one_hot(nxt), u,
                                    terminal), env_steps=4)
        position = np.where(terminal > 0, 0, nxt)
    assert config.gradient_steps == 2
    assert learner.env_steps == 1200 and learner.updates == 2 * (1200 - 50 + 1)
    greedy = learner.act(one_hot(np.arange(CHAIN - 1)), np.zeros(4, np.int64), greedy=True)
    assert np.all(greedy == RIGHT)


def batch_of(reward, terminal, next_state=0):
    b = len(reward)
    return Batch(obs=torch.linspace(-1, 1, 3 * b).view(b, 3), dfa_state=torch.zeros(b, dtype=torch.long),
                 action=torch.zeros(b, dtype=torch.long), reward=torch.tensor(reward),
                 next_obs=torch.ones(b, 3), next_dfa_state=torch.full((b,), next_state),
                 terminal=torch.tensor(terminal))


def test_double_dqn_target_and_terminal_mask():
    torch.manual_seed(0)
    online = GatedExpertQNetwork(3, 2, 5, 8)
    target = GatedExpertQNetwork(3, 2, 5, 8)
    batch = batch_of([1.0, 1.0], [0.0, 1.0], next_state=1)
    config = DQNConfig(gamma=0.5, double_dqn=True, advantage_learning=0.0)
    with torch.no_grad():
        a_star = online(batch.next_obs, batch.next_dfa_state).argmax(1)
        value = target(batch.next_obs, batch.next_dfa_state)[torch.arange(2), a_star]
    got = td_target(online, target, batch, config)
    assert got[0] == pytest.approx(1.0 + 0.5 * float(value[0]))
    assert got[1] == pytest.approx(1.0)  # terminal: no bootstrap
    plain = td_target(online, target, batch, DQNConfig(gamma=0.5, double_dqn=False,
                                                        advantage_learning=0.0))
    with torch.no_grad():
        best = target(batch.next_obs, batch.next_dfa_state).max(1).values
    assert plain[0] == pytest.approx(1.0 + 0.5 * float(best[0]))


def test_update_changes_only_the_active_expert_and_clips():
    torch.manual_seed(0)
    online = GatedExpertQNetwork(3, 2, 5, 8)
    target = GatedExpertQNetwork(3, 2, 5, 8)
    before = {k: v.clone() for k, v in online.state_dict().items()}
    optim = torch.optim.SGD(online.parameters(), lr=0.1)
    info = update(online, target, optim, batch_of([100.0] * 4, [1.0] * 4), DQNConfig(
        max_grad_norm=0.5))
    assert info.td_loss > 0
    assert torch.equal(online.w1[:, 1], before['w1'][:, 1])  # expert 1 saw no data
    assert not torch.equal(online.w1[:, 0], before['w1'][:, 0])
    step = torch.cat([(online.state_dict()[k] - before[k]).ravel() for k in before])
    assert step.norm() <= 0.1 * 0.5 + 1e-6  # lr * clipped gradient norm


def test_target_update_hard_and_polyak():
    torch.manual_seed(0)
    online, target = GatedExpertQNetwork(3, 2, 5, 4), GatedExpertQNetwork(3, 2, 5, 4)
    old = target.w1.detach().clone()
    update_target(online, target, tau=0.25)
    torch.testing.assert_close(target.w1, 0.25 * online.w1 + 0.75 * old)
    update_target(online, target, tau=1.0)
    assert torch.equal(target.w1, online.w1)


def test_epsilon_schedule_and_training_schedule():
    config = DQNConfig(epsilon_start=1.0, epsilon_end=0.1, epsilon_decay_steps=100,
                       learning_starts=10, train_every=4, gradient_steps=3)
    assert epsilon_at(config, 0) == 1.0
    assert epsilon_at(config, 50) == pytest.approx(0.55)
    assert epsilon_at(config, 1000) == pytest.approx(0.1)
    learner = Learner(3, 1, config)
    learner.buffer.add_batch(Transitions(np.zeros((1, 3), np.float32), np.zeros(1, np.int64),
                                         np.zeros(1, np.int64), np.zeros(1, np.float32),
                                         np.zeros((1, 3), np.float32), np.zeros(1, np.int64),
                                         np.zeros(1, np.float32)))
    learner.env_steps = 9
    assert learner.updates_due() == 0
    learner.env_steps = 10
    assert learner.updates_due() == 3
    learner.env_steps = 21  # rounds at 10, 14, 18
    assert learner.updates_due() == 9


def test_greedy_act_does_not_consume_randomness():
    learner = Learner(3, 2, DQNConfig())
    state = learner.rng.bit_generator.state
    learner.act(np.zeros((4, 3), np.float32), np.zeros(4, np.int64), greedy=True)
    assert learner.rng.bit_generator.state == state


def test_config_flags_have_docstring_help_and_round_trip():
    helps = field_help(DQNConfig)
    assert set(helps) == set(DQNConfig().to_dict())
    assert 'Adam' in helps['learning_rate']
    parser = argparse.ArgumentParser()
    add_arguments(parser, DQNConfig)
    args = parser.parse_args(['--learning-rate', '0.01', '--no-double-dqn',
                              '--gradient-steps', '4'])
    config = from_arguments(DQNConfig, args)
    assert config.learning_rate == 0.01 and config.double_dqn is False
    assert config.gradient_steps == 4
    assert DQNConfig.from_dict(config.to_dict()) == config


def test_bad_hyperparameters_are_named():
    with pytest.raises(ValueError, match='gamma'):
        DQNConfig(gamma=1.5).validate()
    with pytest.raises(ValueError, match='unknown DQN hyperparameter.*lr'):
        DQNConfig.from_dict({'lr': 0.1})


@pytest.mark.parametrize(
    'fused_adam, advantage_learning, idle_penalty, idle_tolerance, bounded, with_prior',
    [(True, 0.0, 0.0, 0.0, False, False), (False, 0.0, 0.0, 0.0, False, False),
     (True, 0.8, 0.0, 0.0, False, False), (True, 0.2, 0.05, 0.0, False, False),
     (True, 0.2, 0.05, 0.01, False, False), (True, 0.2, 0.05, 0.0, True, False),
     (True, 0.2, 0.05, 0.0, True, True)])
def test_numpy_update_matches_the_torch_update_and_shares_the_state(fused_adam,
                                                                   advantage_learning,
                                                                   idle_penalty,
                                                                   idle_tolerance, bounded,
                                                                   with_prior):
    """The learner's fast numpy path is the torch update, clipping, Adam and Polyak step
    (Adam as torch's fused kernel on the flat buffers, or the numpy fallback), with and
    without the advantage-learning target and the idle penalty (a third of each batch
    changed nothing; with a tolerance, a sixth changed by noise below it), and with the
    bootstrapped value clipped to per-DFA-state return bounds (tight enough to bind), and
    with a value prior added to the Q-values (crm_agent.map_prior)."""
    import copy

    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    config = DQNConfig(hidden=8, max_grad_norm=0.5, tau=0.1, learning_rate=1e-2, gamma=0.9,
                       advantage_learning=advantage_learning, idle_penalty=idle_penalty,
                       idle_tolerance=idle_tolerance)
    ref = GatedExpertQNetwork(6, 4, 5, 8)
    ref_target = copy.deepcopy(ref)
    net, net_target = copy.deepcopy(ref), copy.deepcopy(ref)
    ref_optim = torch.optim.Adam(ref.parameters(), lr=config.learning_rate)
    optim = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    fast = NumpyDQN(net, net_target, optim, config)
    bounds = None
    if bounded:
        low, high = np.array([-0.3, -0.1, -0.2, 0.0], np.float32), np.array(
            [0.1, 0.2, 0.05, 0.0], np.float32)
        fast.bounds = (low, high)
        bounds = (torch.from_numpy(low), torch.from_numpy(high))
    if not fused_adam:
        fast._fused = None
    for _ in range(6):
        size = 40
        batch = Transitions(rng.standard_normal((size, 6), dtype=np.float32),
                            rng.integers(0, 3, size), rng.integers(0, 5, size),
                            rng.standard_normal(size, dtype=np.float32),
                            rng.standard_normal((size, 6), dtype=np.float32),
                            rng.integers(0, 4, size), (rng.random(size) < 0.3).astype(np.float32))
        idle = np.arange(size) % 3 == 0
        batch.next_obs[idle] = batch.obs[idle]
        batch.next_dfa_state[idle] = batch.dfa_state[idle]
        if idle_tolerance:
            noisy = np.arange(size) % 6 == 0
            batch.next_obs[noisy] += rng.uniform(-0.5, 0.5, (int(noisy.sum()), 6)).astype(
                np.float32) * idle_tolerance
        prior = ((rng.uniform(0, 0.5, size).astype(np.float32),
                  rng.uniform(0, 0.5, size).astype(np.float32)) if with_prior else None)
        want = update(ref, ref_target, ref_optim,
                      Batch(*(torch.from_numpy(np.asarray(a)) for a in batch)), config, bounds,
                      None if prior is None else tuple(torch.from_numpy(p) for p in prior))
        update_target(ref, ref_target, config.tau)
        got = fast.update(batch, prior)
        fast.update_target(config.tau)
        assert got.td_loss == pytest.approx(want.td_loss, rel=1e-5)
    assert torch.equal(net.w1[:, 3], ref.w1[:, 3])  # state 3 is never a current state
    for a, b in zip(list(net.parameters()) + list(net_target.parameters()),
                    list(ref.parameters()) + list(ref_target.parameters())):
        torch.testing.assert_close(a.detach(), b.detach(), rtol=1e-5, atol=1e-6)
    # Adam's state as torch sees it (what a checkpoint stores) is the fast path's state.
    ours, theirs = optim.state_dict()['state'], ref_optim.state_dict()['state']
    for a, b in zip(ours.values(), theirs.values()):
        assert float(a['step']) == float(b['step']) == 6.0
        torch.testing.assert_close(a['exp_avg'], b['exp_avg'], rtol=1e-4, atol=1e-7)
    q = fast.q_values(np.ones((3, 6), np.float32), np.array([0, 2, 3]))
    with torch.no_grad():
        want_q = net(torch.ones(3, 6), torch.tensor([0, 2, 3])).numpy()
    np.testing.assert_allclose(q, want_q, rtol=1e-5, atol=1e-6)


def test_a_value_prior_is_learned_around_not_over():
    """With a prior the network learns Q - prior: trained on the chain to convergence, network
    plus prior gives the chain's values whatever the prior, and the target of a transition
    bootstraps from the next state's value with its prior."""
    config = DQNConfig(hidden=32, gamma=GAMMA, learning_rate=3e-3, tau=0.1, policy_tau=1.0,
                       batch_size=20, advantage_learning=0.0, idle_penalty=0.0)
    data = all_chain_transitions()
    prior_of = np.array([0.9, -0.4, 0.7, 0.1, 0.0], np.float32)   # far from the values
    position_of = lambda obs: obs.argmax(1)                       # noqa: E731
    learner = Learner(CHAIN, 1, config, seed=0)
    table = object()     # what the learner's cache checks: the same object, the same values
    learner.prior = type('Prior', (), {'values': lambda self, obs, u: prior_of[
        position_of(obs)], 'table': lambda self: table})()
    learner.buffer.add_batch(data)
    learner.train(3000)            # the learner's own path: its prior on every sampled batch
    q = learner.q_values(one_hot(np.arange(CHAIN - 1)), np.zeros(CHAIN - 1, np.int64))
    want = GAMMA ** np.arange(CHAIN - 2, -1, -1)       # 1 step from the goal: 1, then gamma..
    np.testing.assert_allclose(q[:, RIGHT], want, atol=0.03)
    raw = learner.fast.q_values(one_hot(np.arange(CHAIN - 1)), np.zeros(CHAIN - 1, np.int64))
    np.testing.assert_allclose(raw[:, RIGHT], want - prior_of[:CHAIN - 1], atol=0.03)
    # The target: reward + gamma * (max next network value + next prior).
    batch = batch_of([0.25, 1.0], [0.0, 1.0])
    zero = lambda obs, u: torch.zeros(obs.shape[0], 5)              # noqa: E731
    got = td_target(zero, zero, batch, config, None, torch.tensor([0.5, 0.5]))
    torch.testing.assert_close(got, torch.tensor([0.25 + GAMMA * 0.5, 1.0]))


def test_learning_rate_decays_linearly_on_the_env_step_schedule():
    config = DQNConfig(learning_rate=1e-3, learning_rate_end=1e-4, learning_rate_decay_steps=100,
                       learning_starts=0, batch_size=4)
    assert learning_rate_at(config, 0) == pytest.approx(1e-3)
    assert learning_rate_at(config, 50) == pytest.approx(5.5e-4)
    assert learning_rate_at(config, 10_000) == pytest.approx(1e-4)
    assert learning_rate_at(DQNConfig(learning_rate_decay_steps=0), 10_000) == 1e-3
    learner = Learner(3, 1, config)
    ones = Transitions(np.ones((2, 3), np.float32), np.zeros(2, np.int64), np.zeros(2, np.int64),
                       np.ones(2, np.float32), np.ones((2, 3), np.float32), np.zeros(2, np.int64),
                       np.zeros(2, np.float32))
    learner.observe(ones, env_steps=50)
    assert learner.optimizer.param_groups[0]['lr'] == pytest.approx(5.5e-4)
    with pytest.raises(ValueError, match='learning_rate_end'):
        DQNConfig(learning_rate_end=0.0).validate()


def test_advantage_learning_lowers_the_target_of_non_greedy_actions_by_alpha_times_the_gap():
    """Advantage learning (Bellemare et al. 2016): target = r + gamma Q'(s', a*) -
    alpha (max_b Q'(s, b) - Q'(s, a)); the greedy action's target is the plain one."""

    torch.manual_seed(1)
    net = GatedExpertQNetwork(3, 2, 5, 4)
    obs, nxt = torch.randn(5, 3), torch.randn(5, 3)
    u = torch.tensor([0, 1, 0, 1, 0])
    with torch.no_grad():
        here = net(obs, u)
    greedy = here.argmax(dim=1)
    actions = torch.tensor([int(greedy[0]), (int(greedy[1]) + 1) % 5, (int(greedy[2]) + 2) % 5,
                            int(greedy[3]), (int(greedy[4]) + 4) % 5])
    batch = Batch(obs, u, actions, torch.full((5,), -0.01), nxt, u, torch.zeros(5))
    plain = td_target(net, net, batch, DQNConfig(advantage_learning=0.0))
    gapped = td_target(net, net, batch, DQNConfig(advantage_learning=0.9))
    gap = here.max(dim=1).values - here.gather(1, actions[:, None]).squeeze(1)
    torch.testing.assert_close(gapped, plain - 0.9 * gap)
    assert gapped[0] == plain[0] and gapped[3] == plain[3]
    assert bool((gapped[[1, 2, 4]] < plain[[1, 2, 4]]).all())
    with pytest.raises(ValueError, match='advantage_learning'):
        DQNConfig(advantage_learning=1.0).validate()


def test_idle_penalty_lowers_only_the_targets_of_experiences_that_changed_nothing():
    """An experience whose next features and DFA state equal the current ones (NOP at rest)
    gets its target lowered by the penalty; a move, or a DFA change at the same pose, does not."""

    torch.manual_seed(2)
    net = GatedExpertQNetwork(6, 3, 5, 4)
    obs = torch.randn(4, 6)
    nxt = obs.clone()
    nxt[1, 0] += 0.05                            # moved a little
    u = torch.tensor([0, 1, 1, 2])
    next_u = torch.tensor([0, 1, 2, 2])          # row 2: same pose, the DFA advanced
    batch = Batch(obs, u, torch.tensor([4, 1, 3, 4]), torch.zeros(4), nxt, next_u,
                  torch.zeros(4))
    plain = td_target(net, net, batch, DQNConfig(idle_penalty=0.0))
    penalised = td_target(net, net, batch, DQNConfig(idle_penalty=0.05))
    torch.testing.assert_close(penalised - plain, torch.tensor([-0.05, 0.0, 0.0, -0.05]))
    with pytest.raises(ValueError, match='idle_penalty'):
        DQNConfig(idle_penalty=-0.1).validate()


def test_idle_tolerance_counts_odometry_noise_below_it_as_idle():
    """A real robot at rest reports slightly different features every step: with a
    tolerance the penalty still fires for changes up to it, and not for a real move."""

    torch.manual_seed(3)
    net = GatedExpertQNetwork(6, 2, 5, 4)
    obs = torch.randn(3, 6)
    nxt = obs.clone()
    nxt[0] += 0.004                              # noise at rest
    nxt[1, 0] += 0.05                            # a move
    u = torch.tensor([0, 0, 1])
    batch = Batch(obs, u, torch.tensor([4, 1, 4]), torch.zeros(3), nxt, u, torch.zeros(3))
    plain = td_target(net, net, batch, DQNConfig(idle_penalty=0.0))
    exact = td_target(net, net, batch, DQNConfig(idle_penalty=0.05))
    tolerant = td_target(net, net, batch, DQNConfig(idle_penalty=0.05, idle_tolerance=0.01))
    torch.testing.assert_close(exact - plain, torch.tensor([0.0, 0.0, -0.05]))
    torch.testing.assert_close(tolerant - plain, torch.tensor([-0.05, 0.0, -0.05]))
    with pytest.raises(ValueError, match='idle_tolerance'):
        DQNConfig(idle_tolerance=-0.01).validate()
