"""Robot dynamics against hand-computed steps (sapientino_contract.dynamics)."""

import math

import numpy as np
import pytest

from sapientino_contract.dynamics import (Action, Dynamics, RobotState, command_from_twist, from_ros,
                                     heading_cos_sin, initial_state, start_event, step,
                                     step_command, to_ros)
from sapientino_contract.maps import SEED_MAPS, load_map, parse_map

OPEN = parse_map('|     |\n|     |\n|     |\n', initial_cell=(2, 1))       # 5 x 3, no walls
WALLED = parse_map('|     |\n|  #  |\n|     |\n')                         # wall at (2, 1)
DYN = Dynamics()


def run(grid, state, actions, dyn=DYN):
    events = []
    for action in actions:
        state, event = step(grid, dyn, state, action)
        events.append(event)
    return state, events


def test_action_order():
    assert [a.name for a in Action] == ['LEFT', 'FORWARD', 'RIGHT', 'BACKWARD', 'NOP']
    assert [int(a) for a in Action] == [0, 1, 2, 3, 4]


def test_turns_keep_theta_in_0_360_and_do_not_move():
    start = initial_state(OPEN)
    assert (start.x, start.y, start.theta_deg, start.v) == (2.0, 1.0, 90.0, 0.0)
    state, _ = step(OPEN, DYN, start, Action.LEFT)
    assert state == RobotState(2.0, 1.0, 120.0, 0.0)
    state, _ = run(OPEN, start, [Action.RIGHT] * 3)
    assert state.theta_deg == 0.0
    state, _ = step(OPEN, DYN, state, Action.RIGHT)
    assert state.theta_deg == 330.0
    state, _ = run(OPEN, start, [Action.LEFT] * 12)
    assert state.theta_deg == 90.0
    for k in range(1, 30):
        s, _ = run(OPEN, start, [Action.RIGHT] * k)
        assert 0.0 <= s.theta_deg < 360.0
        assert s.theta_deg == (90 - 30 * k) % 360


def test_speed_is_clipped_to_0_and_v_max_and_movement_uses_new_heading():
    state = RobotState(0.0, 1.0, 0.0, 0.0)                                  # heading +x
    speeds = []
    for action in [Action.FORWARD] * 5 + [Action.BACKWARD] * 6:
        state, _ = step(OPEN, DYN, state, action)
        speeds.append(state.v)
    assert speeds[:5] == [0.1, 0.2, 0.3, 0.4, 0.4]
    assert speeds[5:] == pytest.approx([0.3, 0.2, 0.1, 0.0, 0.0, 0.0], abs=1e-12)
    assert speeds[-3:] == [0.0, 0.0, 0.0]
    # x: 0.1 + 0.2 + 0.3 + 0.4 = 1.0, clipped to the border (x = 4) on the next 0.4 steps
    state, _ = run(OPEN, RobotState(0.0, 1.0, 0.0, 0.0), [Action.FORWARD] * 4)
    assert state.x == pytest.approx(1.0, abs=1e-12)
    assert state.y == pytest.approx(1.0, abs=1e-12)
    # the turn applies before the move: LEFT at speed 0.4 heading 0 moves along 30 degrees
    state, _ = step(OPEN, DYN, RobotState(1.0, 1.0, 0.0, 0.4), Action.LEFT)
    assert state.theta_deg == 30.0 and state.v == 0.4
    assert state.x == pytest.approx(1.0 + 0.4 * math.cos(math.radians(30)), abs=1e-12)
    assert state.y == pytest.approx(1.0 - 0.4 * math.sin(math.radians(30)), abs=1e-12)


def test_heading_90_moves_towards_row_0():
    state, _ = step(OPEN, DYN, initial_state(OPEN), Action.FORWARD)
    assert state.y == pytest.approx(0.9, abs=1e-12)
    assert state.x == pytest.approx(2.0, abs=1e-12)


def test_wall_cell_stops_the_robot_where_it_was():
    start = RobotState(2.0, 2.0, 90.0, 0.0)
    s1, _ = step(WALLED, DYN, start, Action.FORWARD)                        # y 1.9, row 2
    s2, _ = step(WALLED, DYN, s1, Action.FORWARD)                           # y 1.7, row 2
    assert s2.y == pytest.approx(1.7, abs=1e-12) and s2.v == 0.2
    s3, event = step(WALLED, DYN, s2, Action.FORWARD)                       # y 1.4: wall row 1
    assert (s3.x, s3.y, s3.v, event) == (s2.x, s2.y, 0.0, None)
    assert s3.theta_deg == 90.0


def test_border_clamps_onto_the_boundary_and_outside_cell_stays():
    dyn = Dynamics(v_max=1.0)
    # candidate x = -0.4 is in cell 0: put on the boundary x = 0 with v = 0
    state, _ = step_command(OPEN, dyn, RobotState(0.2, 1.0, 180.0, 0.0), 0.0, 0.6)
    assert state.x == 0.0 and state.v == 0.0
    assert state.y == pytest.approx(1.0, abs=1e-12)
    # candidate x = -0.6 is in cell -1, outside the grid: the robot stays at 0.2
    state, _ = step_command(OPEN, dyn, RobotState(0.2, 1.0, 180.0, 0.0), 0.0, 0.8)
    assert state.x == 0.2 and state.v == 0.0
    # top border: row 0 at heading 90
    state, _ = step(OPEN, DYN, RobotState(2.0, 0.0, 90.0, 0.3), Action.NOP)
    assert state.y == 0.0 and state.v == 0.0
    # right and bottom borders
    state, _ = step(OPEN, DYN, RobotState(3.9, 1.95, 0.0, 0.4), Action.RIGHT)   # heading 330
    assert (state.x, state.y, state.v) == (4.0, 2.0, 0.0)


def test_half_cells_round_to_even():
    assert RobotState(0.5, 1.5).cell == (0, 2)
    assert RobotState(1.5, 2.5).cell == (2, 2)
    assert RobotState(2.5, 0.5).cell == (2, 0)
    assert RobotState(-0.5, 3.5).cell == (0, 4)
    # y = 1.5 lies in row 2, so the wall in row 1 does not stop the robot there
    dyn = Dynamics(v_max=0.5)
    s1, _ = step_command(WALLED, dyn, RobotState(2.0, 2.0, 90.0, 0.0), 0.0, 0.5)
    assert (s1.y, s1.v) == (1.5, 0.5)
    s2, _ = step_command(WALLED, dyn, s1, 0.0, 0.5)                        # y 1.0: the wall
    assert (s2.y, s2.v) == (1.5, 0.0)


def test_colour_events_on_entering_a_coloured_cell_only():
    grid = parse_map('|b    |\n|     |\n|g   r|\n', initial_cell=(0, 1))
    state, events = run(grid, initial_state(grid), [Action.FORWARD] * 5)
    # y: 0.9, 0.7, 0.4 (row 0: blue), 0.0 (border), 0.0
    assert events == [None, None, 'blue', None, None]
    assert state.y == 0.0 and state.v == 0.0
    # half a cell towards x = -0.5 ... from x = 1: heading 180, speed 0.5
    dyn = Dynamics(v_max=0.5)
    s, e1 = step_command(grid, dyn, RobotState(1.0, 2.0, 180.0, 0.0), 0.0, 0.5)
    assert (s.x, e1) == (0.5, 'green')                                     # 0.5 -> cell 0
    s, e2 = step_command(grid, dyn, RobotState(2.0, 2.0, 180.0, 0.0), 0.0, 0.5)
    assert (s.x, e2) == (1.5, None)                                        # 1.5 -> cell 2
    # staying inside a coloured cell fires nothing; leaving and re-entering fires again
    s = RobotState(4.0, 2.0, 180.0, 0.0)
    assert start_event(grid, s) == 'red'
    # x: 3.9 3.7 3.4 (left red) | 3.2 3.1 3.1 (stopped) | turn to 0 | 3.2 3.4 3.7 (red again)
    s, events = run(grid, s, [Action.FORWARD] * 3 + [Action.BACKWARD] * 3 + [Action.LEFT] * 6
                    + [Action.FORWARD] * 3)
    assert s.x == pytest.approx(3.7, abs=1e-12)
    assert events == [None] * 14 + ['red']
    assert start_event(grid, RobotState(2.0, 1.0)) is None


def test_ros_conversion():
    grid = load_map('map1_easy')                                            # 4 rows
    assert to_ros(grid, RobotState(2.0, 2.0, 90.0)) == (2.0, 1.0, pytest.approx(math.pi / 2))
    assert to_ros(grid, RobotState(0.0, 0.0, 180.0))[2] == pytest.approx(math.pi)
    assert to_ros(grid, RobotState(0.0, 3.0, 270.0))[1:] == (0.0, pytest.approx(-math.pi / 2))
    assert to_ros(grid, RobotState(0.0, 0.0, 330.0))[2] == pytest.approx(-math.pi / 6)
    for theta in range(0, 360, 30):
        yaw = to_ros(grid, RobotState(1.0, 2.0, float(theta)))[2]
        assert -math.pi < yaw <= math.pi
        back = from_ros(grid, 1.0, 1.0, yaw)
        assert back.y == 2.0 and back.theta_deg == pytest.approx(theta, abs=1e-9)


@pytest.mark.parametrize('kwargs, name', [
    ({'turn_deg': 0}, 'turn_deg'), ({'turn_deg': 400}, 'turn_deg'),
    ({'accel': float('nan')}, 'accel'), ({'accel': -0.1}, 'accel'),
    ({'v_min': -1}, 'v_min'), ({'v_max': 0.0, 'v_min': 0.1}, 'v_max'),
    ({'dt': 0}, 'dt'), ({'dt': float('inf')}, 'dt'), ({'v_max': 'fast'}, 'v_max'),
])
def test_invalid_dynamics_are_refused_naming_the_constant(kwargs, name):
    with pytest.raises(ValueError, match=name):
        Dynamics(**kwargs)


@pytest.mark.parametrize('dt', [1.0, 0.5])
def test_twist_path_reproduces_the_discrete_path_exactly(dt):
    """The agent's Twist conversion (docs/interfaces.md) lands on the same floats."""
    dyn = Dynamics(dt=dt)
    rng = np.random.default_rng(3)
    for name in SEED_MAPS:
        grid = load_map(name)
        a = b = initial_state(grid)
        for action in rng.integers(0, 5, 400):
            action = Action(int(action))
            a, ea = step(grid, dyn, a, action)
            angular_z = {Action.LEFT: 1.0, Action.RIGHT: -1.0}.get(action, 0.0) \
                * math.radians(dyn.turn_deg) / dyn.dt
            linear_x = b.v + {Action.FORWARD: dyn.accel, Action.BACKWARD: -dyn.accel}.get(
                action, 0.0)
            b, eb = step_command(grid, dyn, b, *command_from_twist(dyn, linear_x, angular_z))
            assert (a, ea) == (b, eb)


# Along each border, the heading that runs along it: (start state on the border, heading).
# OPEN is 5 x 3: columns 0..4, rows 0..2. Row 0 is the top border (y = 0), column 0 the left.
BORDER_RUNS = [
    ('top, west', RobotState(3.0, 0.0, 180.0, 0.1), (-1, 0)),
    ('top, east', RobotState(1.0, 0.0, 0.0, 0.1), (1, 0)),
    ('bottom, west', RobotState(3.0, 2.0, 180.0, 0.1), (-1, 0)),
    ('bottom, east', RobotState(1.0, 2.0, 0.0, 0.1), (1, 0)),
    ('left, south', RobotState(0.0, 0.5, 270.0, 0.1), (0, 1)),
    ('left, north', RobotState(0.0, 1.5, 90.0, 0.1), (0, -1)),
    ('right, south', RobotState(4.0, 0.5, 270.0, 0.1), (0, 1)),
    ('right, north', RobotState(4.0, 1.5, 90.0, 0.1), (0, -1)),
]


@pytest.mark.parametrize('name,start,direction', BORDER_RUNS, ids=[r[0] for r in BORDER_RUNS])
@pytest.mark.parametrize('path', ['action', 'twist'])
def test_a_robot_moving_along_a_border_keeps_its_speed(name, start, direction, path):
    """Headings that are multiples of 90 degrees move exactly along an axis: sin(180 deg) =
    1.2e-16 in floats must not count as crossing row 0 (nor cos(270 deg) column 0)."""
    state = start
    for _ in range(3):
        if path == 'action':
            state, _ = step(OPEN, DYN, state, Action.NOP)
        else:
            state, _ = step_command(OPEN, DYN, state, *command_from_twist(DYN, state.v, 0.0))
        assert state.v == 0.1
    dx, dy = direction
    assert state.theta_deg == start.theta_deg
    assert state.x == pytest.approx(start.x + 0.3 * dx, abs=1e-12)
    assert state.y == pytest.approx(start.y + 0.3 * dy, abs=1e-12)
    # Exactly on the border line, not a residue off it.
    assert (state.x, state.y)[0 if dx == 0 else 1] == (start.x, start.y)[0 if dx == 0 else 1]


def test_issue_reproduction_west_along_row_0_of_map2_easy():
    grid = load_map('map2_easy')
    state, _ = step(grid, DYN, RobotState(2.0, 0.0, 180.0, 0.1), Action.FORWARD)
    assert state == RobotState(1.8, 0.0, 180.0, 0.2)
    state, _ = step(grid, DYN, state, Action.NOP)
    assert (state.x, state.y, state.v) == (pytest.approx(1.6), 0.0, 0.2)


@pytest.mark.parametrize('theta,expected', [(0.0, (1.0, 0.0)), (90.0, (0.0, 1.0)),
                                            (180.0, (-1.0, 0.0)), (270.0, (0.0, -1.0))])
def test_axis_headings_have_exact_cos_and_sin(theta, expected):
    assert heading_cos_sin(theta) == expected
    cos, sin = heading_cos_sin(theta + 30.0)
    rad = math.radians(theta + 30.0)
    assert (cos, sin) == (math.cos(rad), math.sin(rad))


def test_crossing_the_border_still_clamps_and_stops():
    state, _ = step(OPEN, DYN, RobotState(0.05, 1.0, 180.0, 0.1), Action.NOP)
    assert state == RobotState(0.0, 1.0, 180.0, 0.0)
