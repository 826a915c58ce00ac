"""Discrete action -> Twist numbers, per docs/interfaces.md (no ROS types here).

The network chooses one of five discrete actions; the robot-facing contract is a Twist. The
conversion uses the last odometry speed so that FORWARD/BACKWARD are speed increments, exactly
as in the discrete simulator step (the simulator clips the speed to its range).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from sapientino_contract.dynamics import DEFAULT_DYNAMICS, Action

N_ACTIONS = len(Action)


class TwistCommand(NamedTuple):
    """The two Twist fields the robot uses: ``linear.x`` (m/s) and ``angular.z`` (rad/s)."""

    linear_x: float
    angular_z: float


def action_to_twist(action: int, v_last: float, turn_deg: float = DEFAULT_DYNAMICS.turn_deg,
                    accel: float = DEFAULT_DYNAMICS.accel,
                    dt: float = DEFAULT_DYNAMICS.dt) -> TwistCommand:
    """Twist for ``action`` given the last odometry speed ``v_last`` (m/s).

    ``turn_deg`` is the heading change of one LEFT/RIGHT step (degrees), ``accel`` the speed
    change of one FORWARD/BACKWARD step (m/s), ``dt`` the step length (s).
    """
    action = Action(int(action))
    angular_z = 0.0
    if action == Action.LEFT:
        angular_z = math.radians(turn_deg) / dt
    elif action == Action.RIGHT:
        angular_z = -math.radians(turn_deg) / dt
    linear_x = float(v_last)
    if action == Action.FORWARD:
        linear_x = v_last + accel
    elif action == Action.BACKWARD:
        linear_x = v_last - accel
    return TwistCommand(float(linear_x), float(angular_z))
