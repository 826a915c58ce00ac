"""The Task API: stateless step, counterfactual rows, numpy tables, the JSON description."""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from automaton_monitor.description import DescriptionError, from_json, to_json
from automaton_monitor.shaping import RewardSettings
from automaton_monitor.task import StepResult, Task

TASKS = ['blue', 'blue,green', 'blue,red,green', 'blue,red,yellow,green', '!green U blue',
         'G(!red) & F(blue & X F green)']
EVENTS = [None, '', 'blue', 'green', 'red', 'yellow', 'pink', 'no_such_colour']


@pytest.mark.parametrize('task_string', TASKS)
def test_counterfactual_rows_equal_step_from_each_state(task_string):
    task = Task.from_task_string(task_string)
    for event in EVENTS:
        rows = task.counterfactual(event)
        assert len(rows) == task.n_states
        for u_bar, row in enumerate(rows):
            assert isinstance(row, StepResult)
            assert row == task.step(u_bar, event)


@pytest.mark.parametrize('task_string', TASKS)
def test_tables_are_the_step_function(task_string):
    task = Task.from_task_string(task_string, RewardSettings(gamma=0.9))
    assert task.next_state.shape == (task.n_states, 1 + len(task.propositions))
    assert task.next_state.dtype == np.int64 and task.terminal.dtype == bool
    for u in range(task.n_states):
        for event in EVENTS:
            sym = task.symbol_index(event)
            result = task.step(u, event)
            assert result == (task.next_state[u, sym], task.reward[u, sym],
                              task.terminal[u, sym], task.success[u, sym])
            # The DFA's own step agrees on the next state from live states.
            if not task.is_terminal_state[u]:
                assert result.u_next == task.dfa.step(u, event)
                assert result.terminal == task.is_terminal_state[result.u_next]
                assert result.success == (result.u_next in task.dfa.accepting)
    assert not task.next_state.flags.writeable


def test_symbol_indices():
    task = Task.from_task_string('blue,red,green')
    assert task.propositions == ('blue', 'green', 'red')
    assert [task.symbol_index(e) for e in [None, '', 'blue', 'green', 'red', 'pink']] == [
        0, 0, 1, 2, 3, 0]
    names = ('blue', 'green', 'orange', 'pink', 'red', 'yellow')  # a map's colour code order
    assert task.symbol_index_for_colours(names).tolist() == [1, 2, 0, 0, 3, 0]
    assert task.symbol_index_for_colours(names).dtype == np.int64


def test_vectorised_crm_lookup_matches_counterfactual():
    """What the headless trainer does: index every u-bar at once with a colour code array."""
    task = Task.from_task_string('blue,red,yellow,green')
    names = ('blue', 'green', 'orange', 'pink', 'red', 'yellow')
    code_to_symbol = np.concatenate([[0], task.symbol_index_for_colours(names)])
    codes = np.array([-1, 0, 4, 5, 1, 3])  # -1 = no colour event
    syms = code_to_symbol[codes + 1]
    rewards = task.reward[:, syms]  # (n_states, batch)
    for j, code in enumerate(codes):
        event = None if code < 0 else names[code]
        assert [r.reward for r in task.counterfactual(event)] == rewards[:, j].tolist()


def test_terminal_rows_are_absorbing():
    task = Task.from_task_string('!green U blue')
    goal, failure = task.dfa.accepting[0], task.dfa.failure[0]
    for event in EVENTS:
        assert task.step(goal, event) == (goal, 0.0, True, True)
        assert task.step(failure, event) == (failure, 0.0, True, False)
    with pytest.raises(ValueError, match='not in'):
        task.step(task.n_states, 'blue')


@pytest.mark.parametrize('task_string', TASKS)
@pytest.mark.parametrize('settings', [RewardSettings(), RewardSettings.seed_advance(),
                                      RewardSettings(shaping='none', gamma=0.9)])
def test_description_round_trip(task_string, settings):
    task = Task.from_task_string(task_string, settings)
    description = task.to_description()
    text = to_json(description)
    rebuilt = Task.from_description(from_json(text))
    assert rebuilt.to_description() == description
    assert rebuilt.dfa == task.dfa
    assert rebuilt.reward_settings == settings
    for name in ('next_state', 'reward', 'terminal', 'success', 'potential'):
        assert np.array_equal(getattr(rebuilt, name), getattr(task, name)), name
    assert description['format'] == 'sapientino-dfa/1'
    assert description['formula'] == task_string


def test_description_fields():
    description = Task.from_task_string('!green U blue').to_description()
    assert description['formula_kind'] == 'ltlf'
    assert description['propositions'] == ['blue', 'green']
    assert description['n_states'] == 3 and description['initial'] == 0
    failure = description['failure'][0]
    assert description['distance'][failure] is None
    assert set(description['reward']) == {'step_cost', 'goal_reward', 'failure_reward', 'shaping',
                                          'gamma', 'shaping_scale', 'advance_reward'}
    assert json.loads(json.dumps(description)) == description


def test_from_description_does_not_need_flloat():
    description = to_json(Task.from_task_string('blue,green').to_description())
    script = (
        'import sys, json\n'
        "sys.modules['flloat'] = None\n"  # any import of flloat now fails
        "sys.modules['pythomata'] = None\n"
        'from automaton_monitor.task import Task\n'
        'task = Task.from_description(json.loads(sys.stdin.read()))\n'
        "print(task.step(0, 'blue').u_next, task.step(1, 'green').success)\n")
    out = subprocess.run([sys.executable, '-c', script], input=description, text=True,
                         capture_output=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['1', 'True']


def _broken(mutate):
    description = Task.from_task_string('blue,green').to_description()
    description = copy.deepcopy(description)
    mutate(description)
    return description


@pytest.mark.parametrize('mutate, field', [
    (lambda d: d.pop('transitions'), 'transitions'),
    (lambda d: d.update(format='sapientino-dfa/0'), 'format'),
    (lambda d: d.update(n_states='3'), 'n_states'),
    (lambda d: d['transitions'][0].pop('green'), 'transitions'),
    (lambda d: d['transitions'][0].update(green=9), 'transitions'),
    (lambda d: d['transitions'].__setitem__(1, [1, 2]), 'transitions[1]'),
    (lambda d: d.update(failure=[0]), 'failure'),
    (lambda d: d.update(distance=[0, 0, 0]), 'distance'),
    (lambda d: d['potential'].__setitem__(1, 0.25), 'potential'),
    (lambda d: d['reward'].update(shaping='magic'), 'reward'),
    (lambda d: d['reward'].update(gamma='high'), 'reward.gamma'),
    (lambda d: d['reward'].pop('gamma'), 'reward'),
    (lambda d: d.update(formula_kind='regex'), 'formula_kind'),
])
def test_bad_descriptions_name_the_field(mutate, field):
    with pytest.raises(DescriptionError) as caught:
        Task.from_description(_broken(mutate))
    assert caught.value.field == field
    assert repr(field) in str(caught.value)


def test_description_json_errors():
    with pytest.raises(DescriptionError, match='not JSON'):
        from_json('{"format": ')
    with pytest.raises(DescriptionError, match='JSON object'):
        Task.from_description([1, 2])
