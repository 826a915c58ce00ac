"""crm_agent.replay_buffer: preallocated ring buffer with typed batches."""

import numpy as np
import pytest
import torch

from crm_agent.replay_buffer import Batch, ReplayBuffer, Transitions


def make(k, start=0, obs_dim=3):
    ids = np.arange(start, start + k)
    return Transitions(
        obs=np.repeat(ids[:, None], obs_dim, axis=1).astype(np.float32),
        dfa_state=ids % 3, action=ids % 5, reward=ids.astype(np.float32),
        next_obs=np.repeat(ids[:, None] + 0.5, obs_dim, axis=1).astype(np.float32),
        next_dfa_state=(ids + 1) % 3, terminal=(ids % 2).astype(np.float32))


def test_add_and_sample_typed_batch():
    buffer = ReplayBuffer(10, 3)
    buffer.add_batch(make(4))
    batch = buffer.sample(8, np.random.default_rng(0))
    assert isinstance(batch, Batch)
    assert batch.obs.shape == (8, 3) and batch.obs.dtype == torch.float32
    assert batch.action.dtype == torch.int64 and batch.dfa_state.dtype == torch.int64
    # Rows stay consistent: every field of one sample comes from the same experience.
    ids = batch.reward.long()
    assert torch.all(ids < 4)
    assert torch.equal(batch.obs[:, 0].long(), ids)
    assert torch.equal(batch.next_dfa_state, (ids + 1) % 3)
    assert torch.equal(batch.terminal, (ids % 2).float())


def test_ring_overwrites_oldest():
    buffer = ReplayBuffer(5, 3)
    buffer.add_batch(make(3))
    buffer.add_batch(make(4, start=3))
    assert len(buffer) == 5 and buffer.added == 7
    np.testing.assert_array_equal(buffer.transitions().reward, [2, 3, 4, 5, 6])
    buffer.add_batch(make(12, start=7))  # more than the capacity at once
    np.testing.assert_array_equal(buffer.transitions().reward, [14, 15, 16, 17, 18])


def test_state_dict_round_trip():
    buffer = ReplayBuffer(6, 3)
    buffer.add_batch(make(8))
    other = ReplayBuffer(6, 3)
    other.load_state_dict(buffer.state_dict())
    for a, b in zip(buffer.transitions(), other.transitions()):
        np.testing.assert_array_equal(a, b)
    assert other.position == buffer.position and other.added == 8
    s1 = buffer.sample(5, np.random.default_rng(3))
    s2 = other.sample(5, np.random.default_rng(3))
    assert all(torch.equal(x, y) for x, y in zip(s1, s2))


def test_errors_name_the_problem():
    buffer = ReplayBuffer(4, 3)
    with pytest.raises(ValueError, match='empty'):
        buffer.sample(2, np.random.default_rng(0))
    with pytest.raises(ValueError, match='obs of shape'):
        buffer.add_batch(make(2, obs_dim=4))
    with pytest.raises(ValueError, match='capacity'):
        ReplayBuffer(0, 3)
