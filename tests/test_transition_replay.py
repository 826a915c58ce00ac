"""The alignment proof the agent tests share (tests/transition_replay.py), on a made-up stream:
it accepts the rows an agent would store, also for an episode whose head the bag missed, and
rejects rows that are not the robot's steps."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from automaton_monitor.task import Task
from crm_agent.lockstep import TRANSITION_FIELDS
from transition_replay import check_against_stream

MAX_STEPS = 40


def stream(n: int, seed: int = 0) -> list[tuple[np.ndarray, str]]:
    """``n`` steps: distinct odometry features and colour events."""
    rng = np.random.default_rng(seed)
    colours = rng.choice(['', '', '', 'blue', 'red', 'green'], size=n)
    return [(rng.normal(size=6).astype(np.float32), str(c)) for c in colours]


def rows_of(task: Task, steps, start: int, length: int, decision: int) -> list[dict]:
    """What ``transitions.csv`` holds for an episode whose odometry #0 is ``steps[start]``:
    the agent's columns and number format (crm_agent.lockstep), read back as a test reads
    the file."""
    rows, u = [], task.step(task.initial, steps[start][1] or None).u_next
    for k in range(1, length + 1):
        result = task.step(u, steps[start + k][1] or None)
        rows.append({'robot': '', 'monitor_episode': 1, 'step': k, 'dfa_state': u, 'action': 1,
                     'reward': result.reward, 'next_dfa_state': result.u_next,
                     'terminal': result.terminal, 'success': result.success,
                     'obs': ' '.join(f'{v:.9g}' for v in steps[start + k - 1][0]),
                     'next_obs': ' '.join(f'{v:.9g}' for v in steps[start + k][0]),
                     'stored': decision})
        u = result.u_next
        if result.terminal:
            break
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=TRANSITION_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    return list(csv.DictReader(io.StringIO(text.getvalue())))


@pytest.fixture
def task():
    return Task.from_task_string('blue,red,green')


def test_rows_that_are_windows_of_the_stream_replay(task):
    steps = stream(60)
    rows = rows_of(task, steps, 0, 10, 3) + rows_of(task, steps, 20, 8, 3)
    assert check_against_stream(task, rows, steps, 3, MAX_STEPS) == (2, 0)


def test_an_episode_whose_head_the_bag_missed_replays_when_allowed(task):
    steps = stream(60, seed=1)
    rows = rows_of(task, steps, 5, 12, 3)
    assert len(rows) > 4
    # The bag holds the episode from its odometry #3 on: its first three steps are missing.
    missing_head = steps[:5] + steps[8:]
    assert check_against_stream(task, rows, missing_head, 3, MAX_STEPS, lost_heads=1) == (1, 1)
    with pytest.raises(AssertionError, match='matches no run of recorded odometry'):
        check_against_stream(task, rows, missing_head, 3, MAX_STEPS, lost_heads=0)


def test_a_row_that_is_not_the_robots_step_is_rejected(task):
    steps = stream(60, seed=2)
    rows = rows_of(task, steps, 0, 10, 3)
    wrong = [dict(r) for r in rows]
    wrong[4]['reward'] = '123.0'
    with pytest.raises(AssertionError):
        check_against_stream(task, wrong, steps, 3, MAX_STEPS)
    # The same defect behind a lost head is found too.
    missing_head = steps[3:]
    with pytest.raises(AssertionError):
        check_against_stream(task, wrong, missing_head, 3, MAX_STEPS, lost_heads=1)
    wrong = [dict(r) for r in rows]
    wrong[6]['next_dfa_state'] = str(int(wrong[6]['next_dfa_state']) + 1)
    with pytest.raises(AssertionError):
        check_against_stream(task, wrong, missing_head, 3, MAX_STEPS, lost_heads=1)
