"""Teaching the map model from the monitor's records (crm_agent.map_learning), in real time."""

import numpy as np

from automaton_monitor.task import Task
from crm_agent.lookahead import NO_EVENT, UNSEEN, MapModel
from crm_agent.map_learning import MapLearning
from sapientino_contract.features import Extent, map_state_features

EXTENT = Extent(9, 4, 0.4)


def table(task, event):
    return np.array([[r.u_next, r.reward, r.terminal, r.success]
                     for r in task.counterfactual(event)], dtype=np.float64)


def at(x, y):
    return map_state_features(np.array([x]), np.array([y]), np.zeros(1), np.zeros(1),
                              EXTENT)[0]


def learning(realtime):
    task = Task.from_task_string('blue,green')
    model = MapModel(np.zeros((4, 9), dtype=bool))
    decision = np.flatnonzero(~task.is_terminal_state)
    return task, model, MapLearning(model, EXTENT, (task.next_state, task.reward), decision,
                                    realtime=realtime)


def test_a_colour_record_a_tick_late_marks_the_cell_the_robot_is_in():
    """Real time: the robot crossed into blue's cell (3, 1) at one tick, blue's record came
    with the next one, in the same cell; a tick without an event never erases blue."""
    task, model, teach = learning(realtime=True)
    blue = task.symbol_index('blue')
    teach.learn(at(2.4, 1.0), at(2.7, 1.0), table(task, ''))     # crossed, no record yet
    assert model.symbols[1, 3] == NO_EVENT
    teach.learn(at(2.7, 1.0), at(3.0, 1.0), table(task, 'blue'))  # same cell, blue's record
    assert model.symbols[1, 3] == blue
    teach.learn(at(3.0, 1.0), at(3.6, 1.0), table(task, ''))      # on into (4, 1), empty
    teach.learn(at(3.6, 1.0), at(2.6, 1.0), table(task, ''))      # back in, no event
    assert model.symbols[1, 3] == blue
    assert model.symbols[1, 4] == NO_EVENT and (model.symbols == UNSEEN).sum() == 34


def test_in_lockstep_a_record_belongs_to_its_step():
    """Lockstep: only a step into another cell teaches, and what it gave is what the cell
    gives (an empty entry overwrites, since every step's record is that step's)."""
    task, model, teach = learning(realtime=False)
    blue = task.symbol_index('blue')
    teach.learn(at(2.7, 1.0), at(3.0, 1.0), table(task, 'blue'))  # no crossing: nothing
    assert (model.symbols == UNSEEN).all()
    teach.learn(at(2.4, 1.0), at(2.7, 1.0), table(task, 'blue'))
    assert model.symbols[1, 3] == blue
    teach.learn(at(3.6, 1.0), at(2.6, 1.0), table(task, ''))
    assert model.symbols[1, 3] == NO_EVENT
