"""crm_agent.network: the gated-expert Q-network."""

import numpy as np
import pytest
import torch

from crm_agent.network import GatedExpertQNetwork

torch.set_num_threads(1)


def test_output_shape_and_state_dependence():
    torch.manual_seed(0)
    net = GatedExpertQNetwork(obs_dim=6, n_dfa_states=4, n_actions=5, hidden=16)
    obs = torch.randn(3, 6)
    q0 = net(obs, torch.zeros(3, dtype=torch.long))
    q2 = net(obs, torch.full((3,), 2))
    assert q0.shape == (3, 5)
    assert not torch.allclose(q0, q2)  # different experts answer


def test_matches_masked_full_mlp():
    """The per-state weights compute exactly the seed's block-masked MLP."""
    torch.manual_seed(1)
    n, d, h, a = 3, 6, 8, 5
    net = GatedExpertQNetwork(d, n, a, h)
    obs = torch.randn(10, d)
    u = torch.randint(0, n, (10,))
    # Build the equivalent full layers: [d, n*h], block-diagonal [n*h, n*h], head [n*h, a].
    w1 = torch.cat([net.expert(s)['w1'] for s in range(n)], dim=1)
    b1 = net.b1.reshape(n * h)
    w2 = torch.block_diag(*[net.expert(s)['w2'] for s in range(n)])
    b2 = net.b2.reshape(n * h)
    w3 = torch.cat([net.expert(s)['w_head'] for s in range(n)], dim=0)
    mask = torch.nn.functional.one_hot(u, n).float().repeat_interleave(h, dim=1)
    h1 = torch.relu(obs @ w1 + b1) * mask
    h2 = torch.relu(h1 @ w2 + b2) * mask
    expected = h2 @ w3 + net.b_head
    torch.testing.assert_close(net(obs, u), expected, rtol=1e-5, atol=1e-6)


def test_inactive_expert_blocks_get_zero_gradient():
    torch.manual_seed(2)
    net = GatedExpertQNetwork(6, 4, 5, 16)
    obs = torch.randn(32, 6)
    u = torch.tensor([1, 3] * 16)
    net(obs, u).pow(2).sum().backward()
    grads = {name: getattr(net, name).grad for name in ('w1', 'b1', 'w2', 'b2', 'w_head')}
    # The same views expert() gives of the parameters, taken of the gradients.
    expert_grad = {s: {'w1': grads['w1'][:, s], 'b1': grads['b1'][s], 'w2': grads['w2'][:, s],
                       'b2': grads['b2'][s], 'w_head': grads['w_head'][:, s]} for s in range(4)}
    for name in grads:
        for state in (0, 2):
            assert torch.count_nonzero(expert_grad[state][name]) == 0, f'{name}[{state}]'
        for state in (1, 3):
            assert torch.count_nonzero(expert_grad[state][name]) > 0, f'{name}[{state}]'
    assert torch.count_nonzero(net.b_head.grad) > 0  # shared bias


def test_bad_sizes_raise():
    with pytest.raises(ValueError, match='n_dfa_states=0'):
        GatedExpertQNetwork(6, 0)


def test_parameter_count_scales_with_states():
    small = sum(p.numel() for p in GatedExpertQNetwork(6, 2, hidden=64).parameters())
    big = sum(p.numel() for p in GatedExpertQNetwork(6, 4, hidden=64).parameters())
    per_state = 6 * 64 + 64 + 64 * 64 + 64 + 64 * 5
    assert big - small == 2 * per_state
    assert np.isclose(small, 2 * per_state + 5)
