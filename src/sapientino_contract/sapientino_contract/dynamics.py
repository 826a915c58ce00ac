"""Sapientino robot dynamics (continuous mode), the contract of the design brief.

No ROS here. One step from state (x, y, theta_deg, v) with a command (dtheta_deg, v_cmd):

1. ``theta' = (theta + round9(dtheta_deg)) mod 360`` (kept in [0, 360));
2. ``v' = clip(round12(v_cmd), v_min, v_max)``;
3. candidate ``x* = x + v' dt cos(theta')``, ``y* = y - v' dt sin(theta')`` (90 deg = row 0);
   at headings that are multiples of 90 degrees cos and sin are exactly 0 or +-1
   (:func:`heading_cos_sin`), so the motion is exactly along an axis;
4. **wall / outside**: if the cell of the candidate (cell index = coordinate rounded, halves to
   even) is a wall or lies outside the grid, the robot stays at (x, y) and ``v' = 0``;
5. **border**: otherwise, if the candidate lies outside ``[0, cols-1] x [0, rows-1]``, each
   coordinate is clamped onto that box and ``v' = 0``. The clamped point is always in the same
   cell as the candidate (a coordinate in [-0.5, 0) rounds to cell 0), so the border rule never
   moves the robot into a different cell than the one step 4 accepted;
6. **colour event**: the colour name of the new cell when the robot's cell changed and the new
   cell is coloured, else None.

A discrete :class:`Action` is the command ``dtheta = +turn_deg`` (LEFT), ``-turn_deg`` (RIGHT),
``v_cmd = v + accel`` (FORWARD), ``v - accel`` (BACKWARD), ``v`` (NOP); :func:`step` goes
through :func:`step_command`, and so does a Twist (:func:`command_from_twist`).

Why the rounding (round9/round12): a Twist carries ``angular.z = radians(turn_deg) / dt`` and
``linear.x = v + accel`` as float64; ``degrees(radians(30))`` is 29.999999999999996. Rounding the
turn to 1e-9 degree and the speed to 1e-12 m/s makes the ROS path land on exactly the same
floats as the discrete path. Both roundings are ``rint(value * 10**k) / 10**k`` so that numpy
(:mod:`sapientino_contract.vector_sim`) reproduces them bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum

from sapientino_contract.maps import GridMap

#: Degrees -> radians; one constant shared with the vectorised stepper (bit-identical results).
DEG2RAD = math.pi / 180.0
TURN_DECIMALS = 9
SPEED_DECIMALS = 12
_TURN_SCALE = 10.0 ** TURN_DECIMALS
_SPEED_SCALE = 10.0 ** SPEED_DECIMALS


class Action(IntEnum):
    """The five discrete actions, in the order of the gymnasium ``Discrete(5)`` space."""

    LEFT = 0
    FORWARD = 1
    RIGHT = 2
    BACKWARD = 3
    NOP = 4


@dataclass(frozen=True)
class Dynamics:
    """Dynamics constants. Units: degrees, cells (= m), steps (one step = ``dt`` seconds)."""

    turn_deg: float = 30.0
    """Heading change of LEFT / RIGHT, degrees, in (0, 360]."""
    accel: float = 0.1
    """Speed change of FORWARD / BACKWARD, m/s per step, > 0."""
    v_min: float = 0.0
    """Lowest speed, m/s, >= 0."""
    v_max: float = 0.4
    """Highest speed, m/s, >= v_min."""
    dt: float = 1.0
    """Duration of one step, s, > 0 (displacement per step = v * dt)."""

    def __post_init__(self) -> None:
        for name in ('turn_deg', 'accel', 'v_min', 'v_max', 'dt'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f'{name} must be a number, got {value!r}')
            if not math.isfinite(value):
                raise ValueError(f'{name} must be finite, got {value!r}')
            object.__setattr__(self, name, float(value))
        if not 0.0 < self.turn_deg <= 360.0:
            raise ValueError(f'turn_deg must be in (0, 360], got {self.turn_deg}')
        if self.accel <= 0.0:
            raise ValueError(f'accel must be > 0, got {self.accel}')
        if self.v_min < 0.0:
            raise ValueError(f'v_min must be >= 0, got {self.v_min}')
        if self.v_max < self.v_min:
            raise ValueError(f'v_max must be >= v_min ({self.v_min}), got {self.v_max}')
        if self.dt <= 0.0:
            raise ValueError(f'dt must be > 0, got {self.dt}')

    def to_dict(self) -> dict:
        """The constants as plain numbers (stored in checkpoints)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict) -> Dynamics:
        """Constants stored by :meth:`to_dict`; a missing one is the default (ValueError on an
        unknown name or a bad value)."""
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f'unknown dynamics constant(s): {", ".join(unknown)}')
        return cls(**data)


#: The contract's dynamics (turn 30 degrees, acceleration 0.1 m/s per step, speed in [0, 0.4]
#: m/s, step 1 s): the one place these numbers are written; every default elsewhere reads them.
DEFAULT_DYNAMICS = Dynamics()


@dataclass(frozen=True, slots=True)
class RobotState:
    """Robot state in map coordinates: column x, row y (cells), heading degrees, speed m/s."""

    x: float
    y: float
    theta_deg: float = 90.0
    v: float = 0.0

    @property
    def cell(self) -> tuple[int, int]:
        """The cell (column, row) containing the centre: coordinates rounded, halves to even."""
        return round(self.x), round(self.y)


def initial_state(grid: GridMap, theta_deg: float = 90.0) -> RobotState:
    """The robot at rest on the map's initial cell centre."""
    col, row = grid.initial_cell
    return RobotState(float(col), float(row), wrap_degrees(theta_deg), 0.0)


def wrap_degrees(theta_deg: float) -> float:
    """Heading into [0, 360). ``-1e-20 % 360`` is 360.0 in floats, hence the second test."""
    theta = theta_deg % 360.0
    return 0.0 if theta >= 360.0 else theta


#: cos and sin of the four axis headings 0, 90, 180, 270 degrees, exactly.
_AXIS_COS_SIN = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def heading_cos_sin(theta_deg: float) -> tuple[float, float]:
    """cos and sin of a heading in degrees, exact at the multiples of 90 degrees.

    ``math.sin(pi)`` is 1.2e-16, not 0: a robot moving west along row 0 would get a candidate
    ``y`` of -1.2e-17, which the border rule takes for a crossing (clamp, speed 0). The
    original environment keeps moving there, and so does the contract: at 0, 90, 180 and 270
    degrees the motion is exactly along an axis.
    """
    quarter, rest = divmod(theta_deg, 90.0)
    if rest == 0.0:
        return _AXIS_COS_SIN[int(quarter) % 4]
    rad = theta_deg * DEG2RAD
    return math.cos(rad), math.sin(rad)


def round_turn(dtheta_deg: float) -> float:
    """The turn rounded to 1e-9 degree (``rint`` semantics, as numpy)."""
    return round(dtheta_deg * _TURN_SCALE) / _TURN_SCALE


def round_speed(v: float) -> float:
    """The speed rounded to 1e-12 m/s (``rint`` semantics, as numpy)."""
    return round(v * _SPEED_SCALE) / _SPEED_SCALE


def step_command(grid: GridMap, dyn: Dynamics, state: RobotState, dtheta_deg: float,
                 v_cmd: float) -> tuple[RobotState, str | None]:
    """One step with a continuous command: turn ``dtheta_deg`` degrees, then speed ``v_cmd`` m/s.

    Returns the new state and the colour event (colour name or None). Inputs must be finite
    (the node rejects non-finite commands before calling this).
    """
    theta = wrap_degrees(state.theta_deg + round_turn(dtheta_deg))
    v = min(max(round_speed(v_cmd), dyn.v_min), dyn.v_max)
    cos, sin = heading_cos_sin(theta)
    dist = v * dyn.dt
    x = state.x + dist * cos
    y = state.y - dist * sin
    col, row = round(x), round(y)
    if grid.is_blocked(col, row):
        return RobotState(state.x, state.y, theta, 0.0), None
    x_max, y_max = grid.cols - 1.0, grid.rows - 1.0
    if x < 0.0 or x > x_max or y < 0.0 or y > y_max:
        x = min(max(x, 0.0), x_max)
        y = min(max(y, 0.0), y_max)
        v = 0.0
    new = RobotState(x, y, theta, v)
    if (col, row) == (round(state.x), round(state.y)):
        return new, None
    return new, grid.colour_at(col, row)


def action_command(dyn: Dynamics, state: RobotState, action: Action | int) -> tuple[float, float]:
    """The (dtheta_deg, v_cmd) command of a discrete action."""
    action = Action(action)
    if action == Action.LEFT:
        return dyn.turn_deg, state.v
    if action == Action.RIGHT:
        return -dyn.turn_deg, state.v
    if action == Action.FORWARD:
        return 0.0, state.v + dyn.accel
    if action == Action.BACKWARD:
        return 0.0, state.v - dyn.accel
    return 0.0, state.v


def step(grid: GridMap, dyn: Dynamics, state: RobotState,
         action: Action | int) -> tuple[RobotState, str | None]:
    """One step with a discrete action; see the module docstring for the rules."""
    dtheta, v_cmd = action_command(dyn, state, action)
    return step_command(grid, dyn, state, dtheta, v_cmd)


def start_event(grid: GridMap, state: RobotState) -> str | None:
    """The colour event at episode start: the colour of the start cell, or None."""
    return grid.colour_at(round(state.x), round(state.y))


def command_from_twist(dyn: Dynamics, linear_x: float, angular_z: float) -> tuple[float, float]:
    """Twist (m/s, rad/s) -> (dtheta_deg, v_cmd) per docs/interfaces.md.

    The turn is ``degrees(angular_z * dt)``; ``step_command`` rounds it to 1e-9 degree and the
    speed to 1e-12 m/s before clipping.
    """
    return math.degrees(angular_z * dyn.dt), linear_x


def to_ros(grid: GridMap, state: RobotState) -> tuple[float, float, float]:
    """Map state -> REP-103 pose in frame ``odom``: (x_ros m, y_ros m, yaw rad in (-pi, pi])."""
    yaw = state.theta_deg * DEG2RAD
    if yaw > math.pi:
        yaw -= 2.0 * math.pi
    return state.x, (grid.rows - 1) - state.y, yaw


def from_ros(grid: GridMap, x_ros: float, y_ros: float, yaw_rad: float,
             v: float = 0.0) -> RobotState:
    """REP-103 pose (m, m, rad) -> map state (column, row, heading in [0, 360), speed)."""
    return RobotState(x_ros, (grid.rows - 1) - y_ros, wrap_degrees(math.degrees(yaw_rad)), v)
