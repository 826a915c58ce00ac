"""One robot's input messages, as raw CDR bytes, into its :class:`RobotView` (no ROS here).

What the viewer node does with every message of a derived channel's inputs, and what
:mod:`sapientino_viewer.snapshot` does with a bag's: the fields are read straight from the CDR
bytes (:mod:`sapientino_contract.cdr_fields`), the wire formats decoded by the contract's
decoders (``dfa/step``, ``agent/q_values``).
"""

from __future__ import annotations

import json
import struct

from sapientino_contract.dfa_step import dfa_step_from_cdr
from sapientino_contract.q_values import decode_q_values

from sapientino_contract.cdr_fields import (float_array, int32_data, odometry_position_speed,
                                          string_data, twist_linear_x_angular_z)
from sapientino_viewer.robot_view import RobotView

#: The inputs, relative to a robot's namespace, and their types.
ROBOT_INPUTS = {'odom': 'nav_msgs/msg/Odometry', 'dfa/step': 'std_msgs/msg/Float64MultiArray',
                'dfa/description': 'std_msgs/msg/String', 'dfa/state': 'std_msgs/msg/Int32',
                'cmd_vel': 'geometry_msgs/msg/Twist',
                'agent/q_values': 'std_msgs/msg/Float32MultiArray'}
#: What a malformed message raises here.
INPUT_ERRORS = (ValueError, KeyError, TypeError, struct.error)


def feed(view: RobotView, name: str, data: bytes, v_last: float | None = None) -> None:
    """Give ``view`` the input ``name`` (a key of :data:`ROBOT_INPUTS`); ``v_last``: the
    odometry speed when a ``cmd_vel`` was sent (default: the latest). Raises one of
    :data:`INPUT_ERRORS` for a malformed message."""
    if name == 'odom':
        view.on_odometry(*odometry_position_speed(data))
    elif name == 'dfa/step':
        view.on_step(dfa_step_from_cdr(data))
    elif name == 'dfa/state':
        view.on_dfa_state(int32_data(data))
    elif name == 'agent/q_values':
        data_offset, values = float_array(data, 'f4')
        view.on_q_values(decode_q_values(values, data_offset))
    elif name == 'cmd_vel':
        view.on_cmd_vel(*twist_linear_x_angular_z(data), v_last)
    elif name == 'dfa/description':
        view.on_description(json.loads(string_data(data)))
    else:
        raise KeyError(f'not an input of the derived channels: {name!r}')
