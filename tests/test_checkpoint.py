"""crm_agent.checkpoint: weights-only round trip that resumes training exactly."""

import numpy as np
import pytest
import torch

from crm_agent.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from crm_agent.replay_buffer import Transitions
from sapientino_contract.features import Extent

torch.set_num_threads(1)

DESCRIPTION = {'format': 'sapientino-dfa/1', 'n_states': 3, 'initial': 0, 'accepting': [2],
               'failure': [], 'propositions': ['blue', 'green']}
CONFIG = DQNConfig(hidden=16, batch_size=16, learning_starts=20, epsilon_decay_steps=300,
                   buffer_size=500, tau=0.1, gradient_steps=2)


def run(learner: Learner, positions: np.ndarray, steps: int) -> np.ndarray:
    """A deterministic 3-state toy world on a ring of 7 cells; returns the new positions."""
    for _ in range(steps):
        obs = np.stack([np.cos(positions), np.sin(positions)], axis=1).astype(np.float32)
        u = positions % 3
        action = learner.act(obs, u)
        nxt = (positions + action - 2) % 7
        next_obs = np.stack([np.cos(nxt), np.sin(nxt)], axis=1).astype(np.float32)
        terminal = (nxt == 0).astype(np.float32)
        learner.observe(Transitions(obs, u, action, terminal, next_obs, nxt % 3, terminal),
                        env_steps=len(positions))
        positions = nxt
    return positions


def assert_same_learner(a: Learner, b: Learner) -> None:
    for (name, pa), pb in zip(a.q_net.state_dict().items(), b.q_net.state_dict().values()):
        assert torch.equal(pa, pb), name
    for pa, pb in zip(a.target_net.parameters(), b.target_net.parameters()):
        assert torch.equal(pa, pb)
    assert a.policy_net is not a.q_net  # the default averages: the resume must carry it
    for pa, pb in zip(a.policy_net.parameters(), b.policy_net.parameters()):
        assert torch.equal(pa, pb)
    assert (a.env_steps, a.updates, a.episodes) == (b.env_steps, b.updates, b.episodes)
    for x, y in zip(a.buffer.transitions(), b.buffer.transitions()):
        np.testing.assert_array_equal(x, y)


def test_resume_is_identical_to_an_uninterrupted_run(tmp_path):
    start = np.arange(4)
    straight = Learner(2, 3, CONFIG, seed=7)
    run(straight, run(straight, start, 60), 60)

    first = Learner(2, 3, CONFIG, seed=7)
    positions = run(first, start, 60)
    first.episodes = straight.episodes
    path = save_checkpoint(tmp_path / 'ckpt.pt', first, DESCRIPTION, Extent(9, 4), 'map2_easy',
                           {'note': 'test'})
    torch.manual_seed(12345)  # disturb global RNG state: the checkpoint must restore it
    resumed = load_checkpoint(path)
    assert resumed.dfa_description == DESCRIPTION
    assert resumed.extent == Extent(9, 4) and resumed.map_name == 'map2_easy'
    assert resumed.metadata == {'note': 'test'}
    assert resumed.learner.config == CONFIG
    run(resumed.learner, positions, 60)
    assert_same_learner(straight, resumed.learner)
    assert straight.updates > 100  # it did train


def test_checkpoint_without_buffer_is_for_evaluation(tmp_path):
    learner = Learner(2, 3, CONFIG, seed=1)
    run(learner, np.arange(2), 30)
    path = save_checkpoint(tmp_path / 'eval.pt', learner, DESCRIPTION, Extent(9, 4),
                           include_buffer=False)
    loaded = load_checkpoint(path).learner
    assert len(loaded.buffer) == 0
    obs = np.random.default_rng(0).normal(size=(5, 2)).astype(np.float32)
    u = np.array([0, 1, 2, 0, 1])
    np.testing.assert_array_equal(loaded.q_values(obs, u), learner.q_values(obs, u))


def test_file_is_weights_only_loadable(tmp_path):
    path = save_checkpoint(tmp_path / 'c.pt', Learner(2, 3, CONFIG), DESCRIPTION, Extent(9, 4))
    payload = torch.load(path, weights_only=True)
    assert payload['format'] == 'crm_agent-checkpoint/1'


def test_bad_files_give_clear_errors(tmp_path):
    with pytest.raises(CheckpointError, match='no such file'):
        load_checkpoint(tmp_path / 'missing.pt')
    junk = tmp_path / 'junk.pt'
    junk.write_bytes(b'not a torch file')
    with pytest.raises(CheckpointError, match='junk.pt: cannot be read'):
        load_checkpoint(junk)
    other = tmp_path / 'other.pt'
    torch.save({'format': 'something-else'}, other)
    with pytest.raises(CheckpointError, match="not a crm_agent-checkpoint/1 file"):
        load_checkpoint(other)


def test_the_dynamics_are_saved_and_an_old_checkpoint_loads_with_the_defaults(tmp_path):
    from automaton_monitor.task import Task
    from crm_agent.lookahead import MapModel
    from sapientino_contract.dynamics import DEFAULT_DYNAMICS, Dynamics

    task = Task.from_task_string('blue,green')
    learner = Learner(6, task.n_states, DQNConfig(hidden=4, lookahead=1), seed=0)
    model = MapModel(np.zeros((4, 9), dtype=bool))
    other = Dynamics(turn_deg=45.0, accel=0.2, v_max=0.6, dt=0.5)
    path = save_checkpoint(tmp_path / 'other.pt', learner, task.to_description(),
                           Extent(9, 4, 0.6), map_model=model, dynamics=other)
    loaded = load_checkpoint(path)
    assert loaded.dynamics == other and loaded.learner.lookahead.dyn == other
    # A checkpoint written before the field existed: the contract's defaults.
    payload = torch.load(path, weights_only=True)
    del payload['dynamics']
    torch.save(payload, tmp_path / 'old.pt')
    old = load_checkpoint(tmp_path / 'old.pt')
    assert old.dynamics == DEFAULT_DYNAMICS and old.learner.lookahead.dyn == DEFAULT_DYNAMICS
    payload['dynamics'] = '{"turn_deg": -1}'
    torch.save(payload, tmp_path / 'bad.pt')
    with pytest.raises(CheckpointError, match='bad.pt.*turn_deg'):
        load_checkpoint(tmp_path / 'bad.pt')
