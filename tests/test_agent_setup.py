"""crm_agent.agent_setup.build_agent with a checkpoint: fine-tuning from one without its replay
buffer is warned about (it starts from an empty buffer and can forget the policy); with the
buffer, or only driving, nothing is said."""

from __future__ import annotations

import numpy as np
import torch

from automaton_monitor.task import Task
from crm_agent.agent_options import AgentOptions
from crm_agent.agent_setup import build_agent
from crm_agent.checkpoint import load_checkpoint, save_checkpoint
from crm_agent.crm import crm_from_rows
from crm_agent.dqn import DQNConfig
from crm_agent.learner import Learner
from sapientino_contract.dfa_step import decode_dfa_step, encode_dfa_step
from sapientino_contract.features import OBS_DIM, Extent

torch.set_num_threads(1)
TASK = Task.from_task_string('blue,green')
DESCRIPTION = TASK.to_description()
EXTENT = Extent(7, 5)


def checkpoint(tmp_path, with_buffer: bool):
    learner = Learner(OBS_DIM, TASK.n_states, DQNConfig(), seed=0)
    table = np.array([[1, 0.5, 0, 0], [1, -0.01, 0, 0], [2, 0.0, 1, 1]], dtype=np.float64)
    record = decode_dfa_step(encode_dfa_step(1, 1, 0, 1, 0.5, False, False, table), 3)
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    learner.store(crm_from_rows(obs, 2, obs, record, np.array([0, 1]), True), env_steps=1)
    path = tmp_path / f'{"with" if with_buffer else "without"}.pt'
    save_checkpoint(path, learner, DESCRIPTION, EXTENT, include_buffer=with_buffer)
    return load_checkpoint(path)


def warnings(tmp_path, mode: str, with_buffer: bool) -> list[str]:
    loaded = checkpoint(tmp_path, with_buffer)
    o = AgentOptions(mode=mode, checkpoint=str(loaded.path))
    run = build_agent(o, DQNConfig(), DESCRIPTION, EXTENT, loaded, None, {})
    return [text for level, text in run.notes if level == 'warning' and 'replay buffer' in text]


def test_fine_tuning_from_a_checkpoint_without_its_buffer_is_warned_about(tmp_path):
    [text] = warnings(tmp_path, 'train', with_buffer=False)
    assert 'without.pt holds no replay buffer' in text and '--save-buffer' in text
    assert warnings(tmp_path, 'train', with_buffer=True) == []
    assert warnings(tmp_path, 'eval', with_buffer=False) == []


def test_the_shield_comes_with_the_lookahead_and_the_live_walls(tmp_path):
    """A checkpoint of a task with a failure state attaches a shield through its own map model
    when loaded; the agent replaces it by one through the reconciled model (the live map's
    walls) where it looks ahead (lockstep), and drops it where it acts plainly greedy (real
    time without realtime_lookahead)."""
    from crm_agent.agent_setup import attach_agent_lookahead
    from crm_agent.lookahead import MapModel
    task = Task.from_task_string('G(!yellow) & F blue')
    learner = Learner(OBS_DIM, task.n_states, DQNConfig(), seed=0)
    stored = MapModel(np.zeros((EXTENT.height, EXTENT.width), dtype=bool))
    path = tmp_path / 'never.pt'
    save_checkpoint(path, learner, task.to_description(), EXTENT, map_model=stored)
    loaded = load_checkpoint(path)
    assert loaded.learner.shield is not None and loaded.learner.shield.model is loaded.map_model
    live = np.zeros((EXTENT.height, EXTENT.width), dtype=bool)
    live[2, 3] = True
    model, _ = attach_agent_lookahead(loaded.learner, AgentOptions(lockstep=True), task,
                                      EXTENT, loaded, live)
    assert loaded.learner.shield is not None and loaded.learner.shield.model is model
    assert model.walls[2, 3]
    attach_agent_lookahead(loaded.learner, AgentOptions(lockstep=False), task, EXTENT, loaded,
                           live)
    assert loaded.learner.shield is None and loaded.learner.lookahead is None


def test_the_prior_per_action_comes_through_the_live_walls_in_every_mode(tmp_path):
    """A checkpoint trained with ``prior_actions``: the agent gives it a prior per action over
    the reconciled model (the live map's walls) and the agent's own dynamics, in lockstep and in
    real time alike (the value prior is part of the Q-values the network was trained with)."""
    from crm_agent.action_prior import ActionPrior
    from crm_agent.agent_setup import attach_agent_lookahead
    from crm_agent.lookahead import MapModel
    task = Task.from_task_string('G(!yellow) & F blue')
    learner = Learner(OBS_DIM, task.n_states, DQNConfig(prior_actions=True), seed=0)
    stored = MapModel(np.zeros((EXTENT.height, EXTENT.width), dtype=bool))
    path = tmp_path / 'per_action.pt'
    save_checkpoint(path, learner, task.to_description(), EXTENT, map_model=stored)
    live = np.zeros((EXTENT.height, EXTENT.width), dtype=bool)
    live[2, 3] = True
    for lockstep in (True, False):
        loaded = load_checkpoint(path)
        options = AgentOptions(lockstep=lockstep)
        model, _ = attach_agent_lookahead(loaded.learner, options, task, EXTENT, loaded, live)
        prior = loaded.learner.prior
        assert isinstance(prior, ActionPrior) and prior.model is model and model.walls[2, 3]
        assert prior.dyn == options.dynamics
        obs = np.zeros((2, OBS_DIM), dtype=np.float32)
        assert loaded.learner.q_values(obs, np.zeros(2, np.int64)).shape == (2, 5)


def test_the_value_ceiling_comes_through_the_live_walls_in_every_mode(tmp_path):
    """A checkpoint trained with ``value_ceiling``: the agent, which goes on training from it,
    clips its targets to the ceiling through the reconciled model (the live map's walls) in
    lockstep and in real time alike; a checkpoint without the option gets none."""
    from crm_agent.agent_setup import attach_agent_lookahead
    from crm_agent.lookahead import MapModel
    from crm_agent.value_ceiling import ValueCeiling
    task = Task.from_task_string('G(!yellow) & F blue')
    live = np.zeros((EXTENT.height, EXTENT.width), dtype=bool)
    live[2, 3] = True
    for ceiling in (True, False):
        learner = Learner(OBS_DIM, task.n_states, DQNConfig(value_ceiling=ceiling), seed=0)
        stored = MapModel(np.zeros((EXTENT.height, EXTENT.width), dtype=bool))
        path = tmp_path / f'ceiling_{ceiling}.pt'
        save_checkpoint(path, learner, task.to_description(), EXTENT, map_model=stored)
        for lockstep in (True, False):
            loaded = load_checkpoint(path)
            model, _ = attach_agent_lookahead(loaded.learner, AgentOptions(lockstep=lockstep),
                                              task, EXTENT, loaded, live)
            if not ceiling:
                assert loaded.learner.ceiling is None
                continue
            assert isinstance(loaded.learner.ceiling, ValueCeiling)
            assert loaded.learner.ceiling.model is model and model.walls[2, 3]
