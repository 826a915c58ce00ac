"""The viewer reads the fields of its derived channels straight from CDR bytes: the same numbers
as rclpy's own serialisation of the same messages, whatever the string and label lengths."""

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from std_msgs.msg import (Float32MultiArray, Float64MultiArray, Int32, MultiArrayDimension,
                             String)

from sapientino_viewer.cdr_fields import (float_array, int32_data, odometry_position_speed,
                                          string_data, twist_linear_x_angular_z)


@pytest.mark.parametrize('frame_id, child', [('odom', 'base_link'), ('', ''), ('abc', 'x' * 13)])
def test_odometry_position_and_speed(frame_id, child):
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = frame_id, child
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = 1.5, -2.25, 9.0
    msg.pose.covariance = [float(i) for i in range(36)]
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = 0.3, 7.0
    assert odometry_position_speed(serialize_message(msg)) == (1.5, -2.25, 0.3)


@pytest.mark.parametrize('msg_type, dtype', [(Float64MultiArray, 'f8'), (Float32MultiArray, 'f4')])
@pytest.mark.parametrize('labels', [[], ['dfa_state', 'u_next,reward,terminal,success'], ['a']])
@pytest.mark.parametrize('n', [0, 1, 19])
def test_float_arrays_with_any_layout(msg_type, dtype, labels, n):
    msg = msg_type()
    msg.layout.dim = [MultiArrayDimension(label=label, size=i + 2, stride=3) for i, label
                      in enumerate(labels)]
    msg.layout.data_offset = 7
    msg.data = [0.5 * i - 3.0 for i in range(n)]
    offset, values = float_array(serialize_message(msg), dtype)
    assert offset == 7
    np.testing.assert_array_equal(values, np.array(msg.data, dtype=dtype))


def test_int32_and_bad_input():
    assert int32_data(serialize_message(Int32(data=-42))) == -42
    with pytest.raises(ValueError, match='not a plain CDR message'):
        int32_data(b'\x07\x07\x00\x00\x01\x00\x00\x00')
    truncated = serialize_message(Float64MultiArray(data=[1.0, 2.0]))[:-8]
    with pytest.raises(ValueError, match='does not fit'):
        float_array(truncated)


@pytest.mark.parametrize('text', ['', 'blue', '{"formula": "blue,green", "n": 3}'])
def test_strings_and_twists(text):
    assert string_data(serialize_message(String(data=text))) == text
    twist = Twist()
    twist.linear.x, twist.linear.y, twist.angular.x, twist.angular.z = 0.3, 1.0, 2.0, -0.52
    assert twist_linear_x_angular_z(serialize_message(twist)) == (0.3, -0.52)
