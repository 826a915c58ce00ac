"""crm_agent.learner: greedy actions follow a Polyak average of the online weights
(DQNConfig.policy_tau), kept in checkpoints; policy_tau = 1 acts with the online weights."""

import json

import numpy as np
import pytest
import torch

from crm_agent.checkpoint import load_checkpoint, save_checkpoint
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.replay_buffer import Transitions
from sapientino_contract.features import Extent

torch.set_num_threads(1)

DESCRIPTION = {'format': 'sapientino-dfa/1', 'n_states': 2, 'initial': 0, 'accepting': [1],
               'failure': [], 'propositions': ['blue']}


def filled_learner(policy_tau: float, seed: int = 3) -> Learner:
    config = DQNConfig(hidden=8, batch_size=16, learning_starts=0, buffer_size=200,
                       gradient_steps=1, policy_tau=policy_tau)
    learner = Learner(3, 2, config, seed=seed)
    rng = np.random.default_rng(seed)
    size = 64
    learner.buffer.add_batch(Transitions(
        rng.standard_normal((size, 3), dtype=np.float32), rng.integers(0, 2, size),
        rng.integers(0, 5, size), rng.random(size, dtype=np.float32),
        rng.standard_normal((size, 3), dtype=np.float32), rng.integers(0, 2, size),
        np.zeros(size, np.float32)))
    return learner


def parameters(net) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in net.parameters()]


def use_torch_path(learner: Learner) -> None:
    """The path of a learner on an accelerator (no numpy twin), here on the CPU."""
    learner.fast = None
    learner._policy_flat = learner._policy_views = None


@pytest.mark.parametrize('path', ['numpy', 'torch'])
def test_policy_network_is_the_polyak_average_of_the_online_weights(path):
    tau = 0.1
    learner = filled_learner(tau)
    if path == 'torch':
        use_torch_path(learner)
    expected = parameters(learner.q_net)  # the policy starts as a copy of the online weights
    for _ in range(12):
        learner.train(1)
        expected = [e + tau * (q - e) for e, q in zip(expected, parameters(learner.q_net))]
    got = parameters(learner.policy_net)
    for e, g in zip(expected, got):
        np.testing.assert_allclose(g, e, rtol=1e-5, atol=1e-6)
    # ... and it is not the online network: it lags it.
    assert any(not np.allclose(g, q) for g, q in zip(got, parameters(learner.q_net)))


def test_greedy_actions_follow_the_policy_network_and_training_actions_the_online_one():
    learner = filled_learner(0.01)
    with torch.no_grad():
        learner.q_net.b_head[...] = torch.tensor([0.0, 9.0, 0.0, 0.0, 0.0])
        learner.policy_net.b_head[...] = torch.tensor([0.0, 0.0, 0.0, 9.0, 0.0])
    learner.env_steps = learner.config.epsilon_decay_steps  # epsilon at its end, 0 below
    learner.config.epsilon_end = 0.0
    obs = np.zeros((4, 3), np.float32)
    u = np.array([0, 1, 0, 1])
    assert np.all(learner.act(obs, u, greedy=True) == 3)
    assert np.all(learner.act(obs, u) == 1)


def test_policy_tau_one_is_the_online_network():
    learner = filled_learner(1.0)
    assert learner.policy_net is learner.q_net
    learner.train(3)
    obs = np.random.default_rng(0).standard_normal((5, 3)).astype(np.float32)
    u = np.array([0, 1, 1, 0, 1])
    np.testing.assert_array_equal(learner.policy_values(obs, u), learner.q_values(obs, u))


def test_checkpoints_keep_the_policy_network(tmp_path):
    learner = filled_learner(0.05)
    learner.train(20)
    path = save_checkpoint(tmp_path / 'a.pt', learner, DESCRIPTION, Extent(5, 4), 'm', {})
    loaded = load_checkpoint(path).learner
    for a, b in zip(parameters(learner.policy_net), parameters(loaded.policy_net)):
        np.testing.assert_array_equal(a, b)
    obs = np.random.default_rng(1).standard_normal((6, 3)).astype(np.float32)
    u = np.array([0, 1, 0, 1, 0, 1])
    np.testing.assert_array_equal(loaded.act(obs, u, greedy=True),
                                  learner.act(obs, u, greedy=True))
    # Training goes on averaging from the stored average, exactly as without the save.
    learner.train(5)
    loaded.train(5)
    for a, b in zip(parameters(learner.policy_net), parameters(loaded.policy_net)):
        np.testing.assert_array_equal(a, b)


def test_a_checkpoint_from_before_averaging_acts_with_its_online_weights():
    learner = filled_learner(0.05)
    learner.train(20)
    state = learner.state_dict()
    del state['policy_net']
    stored = json.loads(state['config'])
    del stored['policy_tau']
    state['config'] = json.dumps(stored)
    old = Learner.from_state_dict(state)
    assert old.config.policy_tau == 1.0 and old.policy_net is old.q_net
    # A new configuration over such a checkpoint starts its average at the online weights.
    fresh = Learner.from_state_dict(state, config=DQNConfig.from_dict({
        **stored, 'policy_tau': 0.05}))
    for a, b in zip(parameters(fresh.policy_net), parameters(learner.q_net)):
        np.testing.assert_array_equal(a, b)


def test_policy_tau_out_of_range_is_named():
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match='policy_tau'):
            DQNConfig(policy_tau=bad).validate()
