"""The reference planner: hand-computed optima on tiny maps, soundness on the seed maps.

Hand computations use the dynamics of the design brief: FORWARD from rest moves by 0.1, 0.2,
0.3, 0.4, 0.4, ... so positions after k forward steps are 0.1, 0.3, 0.6, 1.0, 1.4, 1.8, 2.2,
2.6, 3.0, 3.4, 3.8; a cell is entered when the rounded coordinate (halves to even) changes.
"""

import pytest

from automaton_monitor.task import Task
from sapientino_contract.dynamics import Action, Dynamics, RobotState
from sapientino_contract.maps import load_map, parse_map
from sapientino_sim.planner import (
    clearance_of, kinematic_lower_bound, plan, steps_to_cover, verify_plan)

F, R = Action.FORWARD, Action.RIGHT


def row_map(text: str):
    return parse_map(f'|{text}|\n', source='tiny', initial_cell=(0, 0))


def test_straight_line_from_rest_is_pure_acceleration():
    # x must exceed 1.5 (round(1.5) = 2 is the blue cell): 1.4 after 5 steps, 1.8 after 6.
    grid = row_map('  b')
    start = RobotState(0.0, 0.0, 0.0, 0.0)
    result = plan(grid, Task.from_task_string('blue'), start)
    assert result.steps == 6
    # The last step may also be a turn: speed 0.4 is kept and 0.4 cos(30) still gets past 1.5.
    assert result.actions[:5] == (F,) * 5
    assert result.lower_bound == 6
    # Turns of 30 degrees put positions off any lattice, so keys merge distinct states ...
    assert not result.exact and result.merged > 0
    # ... with only the two headings 0 and 180 every position is a multiple of 0.1: exact.
    exact = plan(grid, Task.from_task_string('blue'), start, Dynamics(turn_deg=180.0))
    assert exact.steps == 6 and exact.exact and exact.merged == 0


def test_heading_costs_turns_on_a_one_row_map():
    # Facing row 0 on a one-row map every non-horizontal move hits the border (v = 0), so the
    # robot first turns RIGHT three times (90 -> 0), then needs the 6 forward steps: 9.
    # Forward steps at 60 or 30 degrees gain only 0.05 / 0.087 and reset v: never shorter.
    grid = row_map('  b')
    start = RobotState(0.0, 0.0, 90.0, 0.0)
    task = Task.from_task_string('blue')
    result = plan(grid, task, start)
    assert result.steps == 9
    assert verify_plan(grid, task, start, result.actions)
    assert result.actions.count(R) == 3


def test_order_of_colours_along_a_line():
    # Blue at column 2 (x > 1.5, step 6), green at column 4 (x > 3.5: 3.4 after 10, 3.8 after 11).
    grid = row_map('  b g')
    start = RobotState(0.0, 0.0, 0.0, 0.0)
    assert plan(grid, Task.from_task_string('blue'), start).steps == 6
    assert plan(grid, Task.from_task_string('green'), start).steps == 11
    assert plan(grid, Task.from_task_string('blue,green'), start).steps == 11


def test_start_on_the_goal_colour_needs_no_step():
    grid = row_map('b  ')
    assert plan(grid, Task.from_task_string('blue'), RobotState(0.0, 0.0, 0.0, 0.0)).steps == 0


def test_unreachable_goal_behind_a_wall():
    grid = row_map(' #b')
    result = plan(grid, Task.from_task_string('blue'), RobotState(0.0, 0.0, 0.0, 0.0),
                  max_steps=60)
    assert result.steps is None
    assert result.actions == ()


def test_steps_to_cover_matches_the_acceleration_profile():
    dyn = Dynamics()
    assert steps_to_cover(0.0, dyn) == 0
    assert steps_to_cover(0.1, dyn) == 1
    assert steps_to_cover(0.31, dyn) == 3
    assert steps_to_cover(1.5, dyn) == 6
    assert steps_to_cover(1.5, dyn, v0=0.4) == 4  # already at top speed: 0.4 per step


@pytest.mark.parametrize('name,colours', [('map1_easy', 'blue'), ('map2_hard', 'blue,green')])
def test_seed_map_plans_are_real_trajectories_and_bounded(name, colours):
    grid = load_map(name)
    task = Task.from_task_string(colours)
    start = RobotState(float(grid.initial_cell[0]), float(grid.initial_cell[1]), 90.0, 0.0)
    result = plan(grid, task, resolution=0.1)
    assert result.steps is not None and len(result.actions) == result.steps
    assert verify_plan(grid, task, start, result.actions)
    assert kinematic_lower_bound(grid, task, start) == result.lower_bound <= result.steps
    # One step short of the plan does not reach the goal.
    assert not verify_plan(grid, task, start, result.actions[:-1])


def test_map1_easy_optimum_is_stable_across_resolutions():
    # Regression values computed at resolutions 0.1, 0.05 and 0.02 (all 16; lower bound 14).
    grid = load_map('map1_easy')
    task = Task.from_task_string('blue')
    assert plan(grid, task, resolution=0.1).steps == 16
    assert plan(grid, task, resolution=0.05).steps == 16


def test_bad_resolution_is_rejected():
    with pytest.raises(ValueError, match='resolution'):
        plan(row_map('  b'), Task.from_task_string('blue'), resolution=0.0)


def corridor_map():
    # Three rows, a wall cell above the middle row at column 2, blue at the end of the row.
    return parse_map('|  #  |\n|    b|\n|     |\n', source='corridor', initial_cell=(1, 1))


def test_clearance_of_measures_to_wall_squares_and_the_clamping_edges():
    grid = corridor_map()
    # (2, 1): 0.5 below the wall square [1.5, 2.5] x [-0.5, 0.5]; (0, 1) on the left edge;
    # (3, 1.2): 0.86 from the wall's corner but 0.8 from the bottom edge (y = 2); (3.5, 1): 0.5
    # from the right edge (x = 4).
    assert clearance_of(grid, [2.0, 0.0, 3.0, 3.5], [1.0, 1.0, 1.2, 1.0]) == pytest.approx(
        [0.5, 0.0, 0.8, 0.5])


def test_clearance_forbids_the_path_that_passes_the_wall_too_closely():
    grid, task = corridor_map(), Task.from_task_string('blue')
    start = RobotState(1.0, 1.0, 0.0, 0.0)
    # Straight along row 1 (0.5 below the wall): x must pass 3.5, 8 forward steps (the step
    # that reaches the goal is not checked: it ends the episode).
    assert plan(grid, task, start).steps == 8
    assert plan(grid, task, start, clearance=0.45).steps == 8
    # 0.55 keeps the centre below y = 1.05 past the wall: the path must bend, so it is longer,
    # and it is still a real trajectory.
    wide = plan(grid, task, start, clearance=0.55)
    assert wide.steps is not None and wide.steps > 8
    assert verify_plan(grid, task, start, wide.actions)
    with pytest.raises(ValueError, match='clearance'):
        plan(grid, task, start, clearance=-0.1)


# -- tasks whose DFA has a failure state -------------------------------------------------------

def events_along(grid, start, actions):
    """The colour events of a plan, re-simulated with the scalar dynamics."""
    from sapientino_contract.dynamics import start_event, step

    state, events = start, [start_event(grid, start)]
    for action in actions:
        state, event = step(grid, Dynamics(), state, action)
        events.append(event)
    return [e for e in events if e]


# Yellow stands between blue and green on rows 0-1; row 2 goes round it.
AROUND_YELLOW = ('|b   y   g|\n'
                 '|    y    |\n'
                 '|         |\n')
NEVER_YELLOW = 'G(!yellow) & F(blue & X F green)'


def test_never_a_colour_takes_the_way_round():
    grid = parse_map(AROUND_YELLOW, source='around', initial_cell=(0, 1))
    start = RobotState(0.0, 1.0, 90.0, 0.0)
    task = Task.from_task_string(NEVER_YELLOW)
    assert task.dfa.failure  # entering yellow ends the episode
    careless = plan(grid, Task.from_task_string('blue,green'), start, resolution=0.1)
    careful = plan(grid, task, start, resolution=0.1)
    assert 'yellow' in events_along(grid, start, careless.actions)  # straight along row 0
    assert careful.steps is not None and careful.steps > careless.steps
    assert verify_plan(grid, task, start, careful.actions)
    events = events_along(grid, start, careful.actions)
    assert 'yellow' not in events and events[-1] == 'green' and 'blue' in events
    assert careful.lower_bound <= careful.steps


def test_a_forbidden_wall_of_colour_makes_the_task_unsolvable():
    grid = parse_map(AROUND_YELLOW.replace('|         |', '|    y    |'), source='closed',
                     initial_cell=(0, 1))
    start = RobotState(0.0, 1.0, 90.0, 0.0)
    assert plan(grid, Task.from_task_string('blue,green'), start, resolution=0.1).steps
    assert plan(grid, Task.from_task_string(NEVER_YELLOW), start, resolution=0.1,
                max_steps=200).steps is None


def test_avoid_a_colour_until_another():
    # Red lies on the straight way to blue; before blue it is forbidden, after blue it is fine.
    grid = parse_map('|  r  b|\n'
                     '|      |\n', source='until', initial_cell=(0, 0))
    start = RobotState(0.0, 0.0, 0.0, 0.0)
    task = Task.from_task_string('(!red U blue) & F red')
    assert task.dfa.failure
    result = plan(grid, task, start, resolution=0.1)
    assert result.steps is not None and verify_plan(grid, task, start, result.actions)
    events = events_along(grid, start, result.actions)
    assert events.index('blue') < events.index('red') and events[-1] == 'red'
    # The plain sequence may cross red on the way (red first is harmless there): never longer.
    assert plan(grid, Task.from_task_string('blue,red'), start, resolution=0.1).steps \
        <= result.steps


def test_either_order_is_the_shorter_of_the_two_sequences():
    grid = parse_map('|g     b|\n'
                     '|       |\n'
                     '|       |\n', source='either', initial_cell=(5, 2))
    start = RobotState(5.0, 2.0, 90.0, 0.0)
    either = plan(grid, Task.from_task_string('F blue & F green'), start, resolution=0.1)
    one = plan(grid, Task.from_task_string('blue,green'), start, resolution=0.1)
    other = plan(grid, Task.from_task_string('green,blue'), start, resolution=0.1)
    assert either.steps == min(one.steps, other.steps) < max(one.steps, other.steps)
