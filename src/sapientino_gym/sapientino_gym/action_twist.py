"""The five discrete actions and the Twist each one is on ``cmd_vel`` (no ROS here).

The contract's conversion (docs/interfaces.md): ``angular.z = +-radians(turn_deg)/dt`` for LEFT
and RIGHT, ``linear.x = v_last +- accel`` for FORWARD and BACKWARD (``v_last`` from the last
odometry), else ``v_last``. The numbering is the simulator's ``Action`` (LEFT=0, FORWARD=1,
RIGHT=2, BACKWARD=3, NOP=4); a test checks it against the agent's conversion.
"""

from __future__ import annotations

import math

from sapientino_contract.dynamics import DEFAULT_DYNAMICS

ACTION_NAMES = ('LEFT', 'FORWARD', 'RIGHT', 'BACKWARD', 'NOP')
N_ACTIONS = len(ACTION_NAMES)


def action_to_twist(action: int, v_last: float, turn_deg: float = DEFAULT_DYNAMICS.turn_deg,
                    accel: float = DEFAULT_DYNAMICS.accel,
                    dt: float = DEFAULT_DYNAMICS.dt) -> tuple[float, float]:
    """``(linear.x m/s, angular.z rad/s)`` for ``action`` given the last odometry speed."""
    if not 0 <= int(action) < N_ACTIONS:
        raise ValueError(f'action {action} outside 0..{N_ACTIONS - 1}')
    name = ACTION_NAMES[int(action)]
    angular_z = {'LEFT': 1.0, 'RIGHT': -1.0}.get(name, 0.0) * math.radians(turn_deg) / dt
    linear_x = float(v_last) + {'FORWARD': accel, 'BACKWARD': -accel}.get(name, 0.0)
    return float(linear_x), float(angular_z)
