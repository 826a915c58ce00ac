"""crm_agent.latched_inputs and agent_setup's start-up options: the task and map agent_node
keeps, and its parameters, without ROS."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from automaton_monitor.shaping import RewardSettings
from automaton_monitor.task import Task
from crm_agent.agent_options import ConfigError
from crm_agent.agent_setup import initial_extent, options_from_parameters
from crm_agent.checkpoint import save_checkpoint
from crm_agent.dqn import DQNConfig
from crm_agent.latched_inputs import LatchedInputs
from crm_agent.learner import Learner
from crm_agent.peer_return import Announcement
from sapientino_contract.dynamics import Dynamics
from sapientino_contract.features import OBS_DIM, Extent

torch.set_num_threads(1)


def description(task: str = 'blue,green', **reward) -> str:
    return json.dumps(Task.from_task_string(task, RewardSettings(**reward)).to_description())


def test_the_first_task_wins_and_another_robots_other_task_is_an_error():
    inputs = LatchedInputs(None, 0.4, gamma=0.99)
    assert inputs.on_description('robot1', description()) == ([], None)
    assert inputs.description == json.loads(description())
    notes, announcement = inputs.on_description('robot2', description('red,green,blue'))
    assert announcement is None and notes[0][0] == 'error'
    assert 'robot2/dfa/description describes a different task' in notes[0][1]
    assert inputs.description == json.loads(description())


def test_a_task_heard_again_is_a_peer_that_came_back_or_changed():
    inputs = LatchedInputs(None, 0.4, gamma=0.99)
    inputs.on_description('', description())
    assert inputs.on_description('', description()).announcement is Announcement.SAME
    assert inputs.on_description('', description('red,green,blue')).announcement is (
        Announcement.CHANGED)


def test_an_unusable_task_and_a_shaping_gamma_that_differs_are_told():
    inputs = LatchedInputs(None, 0.4, gamma=0.9)
    notes, _ = inputs.on_description('r', '{"n_states": 2}')
    assert notes[0][0] == 'error' and notes[0][1].startswith('r/dfa/description: unusable')
    assert inputs.description is None
    notes, _ = inputs.on_description('r', description(shaping='potential', gamma=0.99))
    assert notes[0][0] == 'warning' and 'gamma 0.99' in notes[0][1]


def test_the_first_map_gives_extent_and_walls_later_ones_are_checked():
    inputs = LatchedInputs(None, 0.3, gamma=0.99)
    cells = [0] * 12
    cells[5] = 100
    assert inputs.on_map('a', 4, 3, 1.0, cells) == ([], None)
    assert inputs.extent == Extent(4, 3, 0.3) and inputs.map_seen
    assert inputs.map_walls is not None and inputs.map_walls.sum() == 1
    notes, announcement = inputs.on_map('b', 5, 3, 0.5, [0] * 15)
    assert announcement is None and [level for level, _ in notes] == ['warning', 'warning']
    assert 'resolution is 0.5 m' in notes[0][1] and 'b/map is 5 x 3 cells' in notes[1][1]
    assert inputs.extent == Extent(4, 3, 0.3)
    assert inputs.on_map('a', 4, 3, 1.0, cells).announcement is Announcement.SAME
    assert inputs.on_map('a', 4, 3, 1.0, [0] * 12).announcement is Announcement.CHANGED


def test_a_map_without_cells_or_size_gives_no_walls_or_an_error():
    inputs = LatchedInputs(Extent(9, 4), 0.4, gamma=0.99)
    assert inputs.on_map('', 9, 4, 1.0, []) == ([], None)
    assert inputs.map_seen and inputs.map_walls is None and inputs.extent == Extent(9, 4)
    notes, _ = LatchedInputs(None, 0.4, 0.99).on_map('x', 0, 4, 1.0, [])
    assert notes[0][0] == 'error' and notes[0][1].startswith('x/map: map extent')


class Declared:
    """A node's parameter declaration: defaults unless overridden."""

    def __init__(self, **overrides) -> None:
        self.overrides, self.tables = overrides, []

    def __call__(self, table: dict) -> dict:
        self.tables.append(table)
        return {name: self.overrides.get(name, default) for name, (default, _) in table.items()}


def test_options_default_to_the_checkpoints_dynamics(tmp_path):
    task = Task.from_task_string('blue,green', RewardSettings())
    learner = Learner(OBS_DIM, task.n_states, DQNConfig(), seed=1)
    path = save_checkpoint(tmp_path / 'c.pt', learner, task.to_description(), Extent(9, 4, 0.5),
                           dynamics=Dynamics(turn_deg=45.0, v_max=0.5))
    declare = Declared(checkpoint=str(path), gamma=0.95)
    options, config, checkpoint = options_from_parameters(declare)
    assert list(declare.tables[0]) == ['checkpoint']
    assert options.turn_deg == 45.0 and options.v_max == 0.5 and config.gamma == 0.95
    assert checkpoint.path == path and initial_extent(options, checkpoint) == Extent(9, 4, 0.5)
    options, _, _ = options_from_parameters(Declared(checkpoint=str(path), turn_deg=15.0))
    assert options.turn_deg == 15.0


def test_options_errors_name_the_parameter(tmp_path):
    with pytest.raises(ConfigError, match="parameter 'checkpoint'"):
        options_from_parameters(Declared(checkpoint=str(tmp_path / 'missing.pt')))
    with pytest.raises(ConfigError, match='gamma'):
        options_from_parameters(Declared(gamma=1.5))
    options, _, checkpoint = options_from_parameters(Declared(map_width=7, map_height=3))
    assert checkpoint is None and initial_extent(options, None) == Extent(7, 3, options.v_max)
    assert initial_extent(options_from_parameters(Declared())[0], None) is None
