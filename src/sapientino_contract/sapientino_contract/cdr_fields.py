"""The few numbers a node needs of a message, read straight from its CDR bytes (no ROS here).

The viewer's derived channels need only a position, a speed, an integer or a number array;
the agent needs a pose, a speed and a stamp of every ``odom`` and the numbers of every
``dfa/step``. Building a full rclpy message (an ``Odometry`` is 15 Python objects and two
36-number covariance arrays, about 100 us) for each of them was most of the viewer's own CPU
with a client watching and a tenth of the agent's per-step work; these readers take the fields
at their CDR offsets instead (XCDR1 plain encapsulation, either byte order, as ROS 2
middlewares write it). Tests compare them with ``rclpy.serialization.serialize_message`` of
the same messages. A message too short for its fields raises ValueError.
"""

from __future__ import annotations

import struct

import numpy as np

#: Encapsulation header (2 bytes kind, 2 bytes options); offsets below count from its end.
ENCAPSULATION = 4
#: Doubles between ``pose.pose.position.x`` and ``twist.twist.linear.x`` in an Odometry:
#: position 3, orientation 4, pose covariance 36.
_ODOM_TWIST_AFTER_POSITION = (3 + 4 + 36) * 8


def _order(data: bytes) -> str:
    if len(data) < ENCAPSULATION or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError(f'not a plain CDR message (encapsulation {bytes(data[:2]).hex()})')
    return '<' if data[1] == 1 else '>'


def _align(offset: int, size: int) -> int:
    return offset + (-offset % size)


def _skip_string(data: bytes, order: str, offset: int) -> int:
    """The offset after a CDR string at ``offset`` (a uint32 length with the NUL, the bytes)."""
    offset = _align(offset, 4)
    (length,) = struct.unpack_from(order + 'I', data, ENCAPSULATION + offset)
    return offset + 4 + length


def odometry_fields(data: bytes) -> tuple[int, tuple[float, ...], float]:
    """``(header.stamp in ns, pose.pose (x, y, z, qx, qy, qz, qw), twist.twist.linear.x)`` of a
    nav_msgs/Odometry."""
    order = _order(data)
    try:
        sec, nanosec = struct.unpack_from(order + 'iI', data, ENCAPSULATION)
        offset = _skip_string(data, order, 8)          # header.frame_id
        offset = _skip_string(data, order, offset)     # child_frame_id
        position = ENCAPSULATION + _align(offset, 8)
        pose = struct.unpack_from(order + '7d', data, position)
        (v,) = struct.unpack_from(order + 'd', data, position + _ODOM_TWIST_AFTER_POSITION)
    except struct.error as error:
        raise ValueError(f'not an Odometry of {len(data)} bytes: {error}') from None
    return sec * 1_000_000_000 + nanosec, pose, v


def odometry_position_speed(data: bytes) -> tuple[float, float, float]:
    """``pose.pose.position.x``, ``.y`` (m) and ``twist.twist.linear.x`` (m/s) of a
    nav_msgs/Odometry."""
    _, (x, y, *_), v = odometry_fields(data)
    return x, y, v


def int32_data(data: bytes) -> int:
    """``data`` of a std_msgs/Int32."""
    return struct.unpack_from(_order(data) + 'i', data, ENCAPSULATION)[0]


def float_array(data: bytes, dtype: str = 'f8') -> tuple[int, np.ndarray]:
    """``(layout.data_offset, data)`` of a std_msgs/Float64MultiArray (``dtype`` ``'f8'``) or
    Float32MultiArray (``'f4'``)."""
    order = _order(data)
    try:
        (n_dims,) = struct.unpack_from(order + 'I', data, ENCAPSULATION)
        offset = 4
        for _ in range(n_dims):                        # label, size, stride
            offset = _align(_skip_string(data, order, offset), 4) + 8
        offset = _align(offset, 4)
        data_offset, length = struct.unpack_from(order + 'II', data, ENCAPSULATION + offset)
    except struct.error as error:
        raise ValueError(f'not a number array of {len(data)} bytes: {error}') from None
    size = np.dtype(dtype).itemsize
    start = ENCAPSULATION + _align(offset + 8, size)
    if start + length * size > len(data):
        raise ValueError(f'a {length}-number array does not fit in {len(data)} bytes')
    values = np.frombuffer(data, dtype=np.dtype(dtype).newbyteorder(order), count=length,
                           offset=start)
    return data_offset, values


def string_data(data: bytes) -> str:
    """``data`` of a std_msgs/String."""
    order = _order(data)
    (length,) = struct.unpack_from(order + 'I', data, ENCAPSULATION)
    if length < 1 or ENCAPSULATION + 4 + length > len(data):
        raise ValueError(f'a {length}-byte string does not fit in {len(data)} bytes')
    return bytes(data[ENCAPSULATION + 4:ENCAPSULATION + 3 + length]).decode()


def twist_linear_x_angular_z(data: bytes) -> tuple[float, float]:
    """``linear.x`` (m/s) and ``angular.z`` (rad/s) of a geometry_msgs/Twist."""
    order = _order(data)
    (linear_x,) = struct.unpack_from(order + 'd', data, ENCAPSULATION)
    (angular_z,) = struct.unpack_from(order + 'd', data, ENCAPSULATION + 40)
    return linear_x, angular_z
