"""The viewer's derived channels and the agent's per-step inputs read their fields straight from
CDR bytes: the same numbers as rclpy's own serialisation of the same messages, whatever the
string and label lengths; bytes that are not such a message are a ValueError."""

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from std_msgs.msg import (Float32MultiArray, Float64MultiArray, Int32, MultiArrayDimension,
                             String)

from crm_agent.agent_setup import odometry_from_cdr, odometry_from_message
from sapientino_contract.cdr_fields import (float_array, int32_data, odometry_fields,
                                          odometry_position_speed, string_data,
                                          twist_linear_x_angular_z)
from sapientino_contract.dfa_step import decode_dfa_step, dfa_step_from_cdr, encode_dfa_step
from sapientino_contract.features import Extent


@pytest.mark.parametrize('frame_id, child', [('odom', 'base_link'), ('', ''), ('abc', 'x' * 13)])
def test_odometry_position_and_speed(frame_id, child):
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = frame_id, child
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = 1.5, -2.25, 9.0
    msg.pose.covariance = [float(i) for i in range(36)]
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = 0.3, 7.0
    assert odometry_position_speed(serialize_message(msg)) == (1.5, -2.25, 0.3)


@pytest.mark.parametrize('frame_id, child', [('odom', 'base_link'), ('', ''), ('robot7/odom', 'b')])
def test_the_agent_reads_odometry_from_cdr_as_from_the_message(frame_id, child):
    rng = np.random.default_rng(len(frame_id) + len(child))
    extent = Extent(9, 4, 0.4)
    for _ in range(20):
        msg = Odometry()
        msg.header.frame_id, msg.child_frame_id = frame_id, child
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(rng.integers(0, 2**31)), 999_999_999
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        p.x, p.y, p.z = rng.uniform(-1, 9, 3)
        q.x, q.y, q.z, q.w = rng.normal(size=4)
        msg.twist.twist.linear.x = float(rng.uniform(0, 0.4))
        data = serialize_message(msg)
        stamp, pose, v = odometry_fields(data)
        assert stamp == msg.header.stamp.sec * 10**9 + 999_999_999
        assert pose == (p.x, p.y, p.z, q.x, q.y, q.z, q.w) and v == msg.twist.twist.linear.x
        from_cdr, from_msg = odometry_from_cdr(data, extent), odometry_from_message(msg, extent)
        np.testing.assert_array_equal(from_cdr.features, from_msg.features)
        assert (from_cdr.v, from_cdr.stamp_ns) == (from_msg.v, from_msg.stamp_ns)
    msg.pose.pose.position.x = float('nan')
    with pytest.raises(ValueError, match='non-finite'):
        odometry_from_cdr(serialize_message(msg), extent)
    with pytest.raises(ValueError, match='not an Odometry'):
        odometry_from_cdr(serialize_message(msg)[:60], extent)
    with pytest.raises(ValueError, match='extent'):
        odometry_from_cdr(data, None)


def test_the_agent_reads_dfa_steps_from_cdr():
    table = np.array([[1, -0.01, 0, 0], [2, 1.0, 1, 1], [2, 0.0, 1, 1]], dtype=np.float64)
    msg = Float64MultiArray()
    msg.layout.data_offset = 7
    msg.layout.dim = [MultiArrayDimension(label='dfa_state', size=3, stride=4)]
    msg.data = encode_dfa_step(3, 17, 0, 1, -0.01, False, False, table)
    from_cdr = dfa_step_from_cdr(serialize_message(msg), 3)
    from_msg = decode_dfa_step(msg.data, 3, 7)
    assert from_cdr[:7] == from_msg[:7] == (3, 17, 0, 1, -0.01, False, False)
    np.testing.assert_array_equal(from_cdr.table, table)
    with pytest.raises(ValueError, match='not a number array'):
        float_array(serialize_message(msg)[:8])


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
