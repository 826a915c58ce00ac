"""The map the robot is really on wins: the ``map`` topic's walls over a checkpoint's map model
(crm_agent.agent_setup.reconcile_map_model), with two seed maps of one size and task."""

import numpy as np

from automaton_monitor.task import Task
from crm_agent.agent_setup import reconcile_map_model
from crm_agent.lookahead import UNSEEN, MapModel
from sapientino_contract.maps import load_map

TASK = Task.from_task_string('blue,green')


def test_the_map_topics_walls_win_and_colours_are_kept_only_where_walls_agree():
    easy, hard = load_map('map2_easy'), load_map('map2_hard')
    assert easy.blocked_grid.shape == hard.blocked_grid.shape
    stored = MapModel.from_grid(easy, TASK)          # a checkpoint trained on map2_easy
    walls = np.asarray(hard.blocked_grid, dtype=bool)  # the robot is on map2_hard
    model, source, note = reconcile_map_model(stored, walls, walls.shape)
    differ = stored.walls != walls
    assert differ.sum() == 2                          # map2_hard's two wall cells
    np.testing.assert_array_equal(model.walls, walls)
    assert source == "the map topic's walls"
    assert (model.symbols[differ] == UNSEEN).all()
    np.testing.assert_array_equal(model.symbols[~differ], stored.symbols[~differ])
    level, text = note
    assert level == 'warning' and 'differ' in text and '2 cells' in text
    assert '(col 4, row 2)' in text and '(col 4, row 3)' in text


def test_agreeing_walls_keep_the_checkpoints_model_and_no_map_keeps_it_too():
    easy = load_map('map2_easy')
    stored = MapModel.from_grid(easy, TASK)
    walls = np.asarray(easy.blocked_grid, dtype=bool)
    model, _, note = reconcile_map_model(stored, walls, walls.shape)
    assert model is stored and note is None
    model, source, note = reconcile_map_model(stored, None, walls.shape)
    assert model is stored and source == "the checkpoint's map model" and note is None


def test_a_map_of_another_size_replaces_the_checkpoints_model_silently():
    stored = MapModel.from_grid(load_map('map2_easy'), TASK)
    walls = np.asarray(load_map('map1_easy').blocked_grid, dtype=bool)
    model, source, note = reconcile_map_model(stored, walls, walls.shape)
    np.testing.assert_array_equal(model.walls, walls)
    assert (model.symbols == UNSEEN).all() and note is None
