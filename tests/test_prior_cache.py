"""The map prior of the buffer's experiences, computed once per experience (crm_agent.prior_cache)."""

import numpy as np
import pytest

from automaton_monitor.task import Task
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead
from crm_agent.map_prior import MapPrior
from crm_agent.prior_cache import PriorCache, batch_prior
from crm_agent.replay_buffer import ReplayBuffer, Transitions
from sapientino_contract.features import OBS_DIM, Extent
from sapientino_contract.maps import parse_map

MAP = parse_map('|         |\n|r   #    |\n|    yyyyb|\n|         |\n|         |\n')
NEVER = 'G(!yellow) & F(blue & X F red)'
EXTENT = Extent(MAP.cols, MAP.rows)


@pytest.fixture(scope='module')
def task():
    return Task.from_task_string(NEVER)


def experiences(rng, n, n_states):
    return Transitions(
        obs=rng.uniform(-1, 1, (n, OBS_DIM)).astype(np.float32),
        dfa_state=rng.integers(0, n_states, n), action=rng.integers(0, 5, n),
        reward=np.zeros(n, np.float32),
        next_obs=rng.uniform(-1, 1, (n, OBS_DIM)).astype(np.float32),
        next_dfa_state=rng.integers(0, n_states, n), terminal=np.zeros(n, np.float32))


def filled(task, seed: int, capacity: int, stored: int, colours_seen: bool = True):
    """A prior (colours seen or not), a buffer of ``capacity`` holding ``stored`` random
    experiences, and an empty cache for it."""
    rng = np.random.default_rng(seed)
    model = MapModel.from_grid(MAP, task) if colours_seen else MapModel.from_grid(MAP)
    prior = MapPrior(model, task.next_state, task.reward, task.terminal, EXTENT, 0.99)
    buffer = ReplayBuffer(capacity, OBS_DIM)
    buffer.add_batch(experiences(rng, stored, task.n_states))
    return rng, model, prior, buffer, PriorCache(capacity)


def test_cached_values_are_the_priors_own_and_computed_once_per_experience(task):
    rng, _, prior, buffer, cache = filled(task, 0, 64, 50)
    for _ in range(20):
        index = buffer.sample_index(32, rng)
        batch = buffer.take(index)
        of_obs, of_next = cache.values(prior, buffer, index)
        # bit for bit what the prior gives for the batch: training is unchanged
        np.testing.assert_array_equal(of_obs, prior.values(batch.obs, batch.dfa_state))
        np.testing.assert_array_equal(of_next, prior.values(batch.next_obs,
                                                            batch.next_dfa_state))
    assert cache.computed <= 50                 # each stored experience at most once
    assert cache.computed > 40                  # 640 draws of 50 slots touch nearly all


def test_an_overwritten_slot_and_a_new_plan_are_computed_again(task):
    rng, model, prior, buffer, cache = filled(task, 1, 8, 8, colours_seen=False)
    index = np.arange(8)
    cache.values(prior, buffer, index)
    # the ring wraps: slots 0-2 hold new experiences, and only they are computed again
    buffer.add_batch(experiences(rng, 3, task.n_states))
    computed = cache.computed
    cache.values(prior, buffer, index)
    assert cache.computed == computed + 3
    # the colours are seen: the plan is solved again and every cached value is replaced
    batch = buffer.take(index)
    unseen = cache.values(prior, buffer, index)[0].copy()
    model.symbols[...] = np.maximum(MapModel.from_grid(MAP, task).symbols, 0)
    model.version += 1
    of_obs, _ = cache.values(prior, buffer, index)
    assert cache.computed == computed + 3 + 8
    np.testing.assert_array_equal(of_obs, prior.values(batch.obs, batch.dfa_state))
    assert (of_obs != unseen).any()


def test_a_reloaded_buffer_is_not_taken_for_the_old_one(task):
    rng, _, prior, buffer, cache = filled(task, 2, 8, 8)
    index = np.arange(8)
    cache.values(prior, buffer, index)
    other = ReplayBuffer(8, OBS_DIM)
    other.add_batch(experiences(rng, 8, task.n_states))
    buffer.load_state_dict(other.state_dict())
    batch = buffer.take(index)
    of_obs, of_next = cache.values(prior, buffer, index)
    np.testing.assert_array_equal(of_obs, prior.values(batch.obs, batch.dfa_state))
    np.testing.assert_array_equal(of_next, prior.values(batch.next_obs,
                                                        batch.next_dfa_state))


@pytest.mark.parametrize('device_path', ['numpy', 'torch'])
def test_the_learner_trains_the_same_with_the_cache(task, device_path):
    """Two learners, same seed: one with the cache, one computing every batch's prior
    afresh; same weights after training."""
    rng = np.random.default_rng(3)
    data = experiences(rng, 300, task.n_states)
    config = DQNConfig(hidden=8, learning_starts=0, batch_size=32, map_prior=1.0)

    def trained(cached: bool):
        learner = Learner(OBS_DIM, task.n_states, config, seed=0)
        if device_path == 'torch':     # what a CUDA learner runs
            learner.fast, learner._policy_flat = None, None
        attach_lookahead(learner, MapModel.from_grid(MAP, task), task, EXTENT)
        if not cached:
            learner._batch_prior = lambda index: batch_prior(learner.prior,
                                                             learner.buffer.take(index))
        learner.store(data, 300)
        learner.train(40)
        return learner.q_values(data.obs[:20], data.dfa_state[:20])

    np.testing.assert_array_equal(trained(True), trained(False))
