"""Greedy evaluation counts the episodes that ended in a failure state of the task."""

import numpy as np

from automaton_monitor.task import Task
from sapientino_train.evaluation import evaluate
from crm_agent.twist import Action
from sapientino_contract.maps import parse_map

# Every uncoloured cell (the evaluation starts) is next to yellow; blue is out of reach of a
# robot that only drives straight.
YELLOW_ROOM = parse_map('|yyyyyyb|\n'
                        '|yyyyyyy|\n'
                        '|yy   yy|\n'
                        '|yyyyyyy|\n', source='yellow_room')


def constant(action):
    return lambda obs, u: np.full(obs.shape[0], int(action), dtype=np.int64)


def test_driving_into_the_forbidden_colour_is_counted():
    task = Task.from_task_string('G(!yellow) & F blue')
    result = evaluate(constant(Action.FORWARD), YELLOW_ROOM, task, n_random=20, max_steps=100)
    assert result.episodes == 21
    assert result.failures == 21 and result.failure_rate == 1.0
    assert result.success_rate == 0.0
    row = result.to_dict()
    assert row['failures'] == 21 and row['failure_rate'] == 1.0


def test_standing_still_and_tasks_without_failure_states_count_none():
    never = Task.from_task_string('G(!yellow) & F blue')
    still = evaluate(constant(Action.NOP), YELLOW_ROOM, never, n_random=20, max_steps=50)
    assert still.failures == 0 and still.success_rate == 0.0  # the time limit is no failure
    plain = evaluate(constant(Action.FORWARD), YELLOW_ROOM, Task.from_task_string('blue'),
                     n_random=20, max_steps=100)
    assert plain.failures == 0 and plain.failure_rate == 0.0
