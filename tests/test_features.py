"""sapientino_contract.features and crm_agent.twist: odometry features, action -> Twist."""

import math

import numpy as np
import pytest

from crm_agent.twist import Action, action_to_twist
from sapientino_contract.features import (OBS_DIM, Extent, odometry_features,
                                          odometry_features_batch)


def test_features_scale_corners_to_unit_box():
    extent = Extent(width=9, height=4, v_max=0.4)
    low = odometry_features(0.0, 0.0, 0.0, 0.0, extent)
    high = odometry_features(8.0, 3.0, math.pi / 2, 0.4, extent)
    assert low.dtype == np.float32 and low.shape == (OBS_DIM,)
    np.testing.assert_allclose(low, [-1, -1, 1, 0, 0, 0], atol=1e-7)
    np.testing.assert_allclose(high, [1, 1, 0, 1, 0, 1], atol=1e-7)


def test_velocity_components_follow_heading():
    extent = Extent(5, 5)
    f = odometry_features(2.0, 2.0, math.radians(150), 0.2, extent)
    assert f[0] == pytest.approx(0.0) and f[1] == pytest.approx(0.0)
    assert f[4] == pytest.approx(0.5 * math.cos(math.radians(150)), abs=1e-6)
    assert f[5] == pytest.approx(0.5 * math.sin(math.radians(150)), abs=1e-6)


def test_batch_matches_single():
    extent = Extent(11, 6)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 10, 7), rng.uniform(0, 5, 7)
    yaw, v = rng.uniform(-math.pi, math.pi, 7), rng.uniform(0, 0.4, 7)
    batch = odometry_features_batch(x, y, yaw, v, extent)
    assert batch.shape == (7, OBS_DIM)
    for i in range(7):
        np.testing.assert_array_equal(batch[i], odometry_features(x[i], y[i], yaw[i], v[i],
                                                                   extent))


def test_extent_rejects_bad_sizes_and_round_trips():
    with pytest.raises(ValueError, match='extent'):
        Extent(0, 4)
    with pytest.raises(ValueError, match='v_max'):
        Extent(3, 4, v_max=0.0)
    assert Extent.from_dict(Extent(9, 4, 0.5).to_dict()) == Extent(9, 4, 0.5)


def test_one_cell_map_does_not_divide_by_zero():
    assert np.all(np.isfinite(odometry_features(0.0, 0.0, 0.0, 0.0, Extent(1, 1))))


@pytest.mark.parametrize('action,expected', [
    (Action.LEFT, (0.3, math.radians(30))), (Action.RIGHT, (0.3, -math.radians(30))),
    (Action.FORWARD, (0.4, 0.0)), (Action.BACKWARD, (0.2, 0.0)), (Action.NOP, (0.3, 0.0))])
def test_action_to_twist(action, expected):
    twist = action_to_twist(action, v_last=0.3)
    assert twist.linear_x == pytest.approx(expected[0])
    assert twist.angular_z == pytest.approx(expected[1])


def test_twist_uses_dt_and_turn():
    assert action_to_twist(Action.LEFT, 0.0, turn_deg=45.0, dt=0.5).angular_z == pytest.approx(
        math.radians(45) / 0.5)


def test_action_numbering_matches_simulator():
    dynamics = pytest.importorskip('sapientino_contract.dynamics')
    assert {a.name: int(a) for a in Action} == {a.name: int(a) for a in dynamics.Action}


def test_pose_from_features_inverts_map_state_features():
    from sapientino_contract.features import map_state_features, pose_from_features

    extent = Extent(14, 7, 0.4)
    x = np.array([0.0, 3.25, 13.0, 6.5])
    y = np.array([6.0, 2.0, 0.0, 3.49])
    theta = np.array([0.0, 90.0, 210.0, 330.0])
    v = np.array([0.0, 0.1, 0.4, 0.3])
    back = pose_from_features(map_state_features(x, y, theta, v, extent), extent)
    for got, want in zip(back, (x, y, theta, v)):
        np.testing.assert_allclose(got, want, atol=2e-5)
