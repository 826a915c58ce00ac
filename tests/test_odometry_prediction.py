"""crm_agent.odometry_prediction: the pose a command predicts when the odometry is late."""

import numpy as np
import pytest

from crm_agent.lockstep import Odometry
from crm_agent.odometry_prediction import OdometryPredictor
from crm_agent.realtime import Drive, RealtimeAgent
from sapientino_contract.dynamics import Action, Dynamics, RobotState, step, to_ros
from sapientino_contract.features import Extent, odometry_features
from sapientino_contract.maps import load_map

EXTENT = Extent(8, 5)
DYN = Dynamics()


def measured(state: RobotState, grid, stamp=1) -> Odometry:
    x, y, yaw = to_ros(grid, state)
    return Odometry(odometry_features(x, y, yaw, state.v, EXTENT), state.v, stamp)


def test_a_prediction_is_the_contract_step_through_the_walls():
    grid = load_map('map2_hard')
    extent = Extent(grid.cols, grid.rows)
    predictor = OdometryPredictor(extent, DYN, grid.blocked_grid)
    states = [RobotState(2.0, 2.0, 90.0, 0.2), RobotState(2.3, 1.0, 0.0, 0.4),
              RobotState(0.0, 4.0, 180.0, 0.3)]
    for state in states:
        for action in Action:
            x, y, yaw = to_ros(grid, state)
            before = Odometry(odometry_features(x, y, yaw, state.v, extent), state.v, 7)
            after, _ = step(grid, DYN, state, action)
            x, y, yaw = to_ros(grid, after)
            predicted = predictor.predict(before, int(action))
            np.testing.assert_allclose(
                predicted.features, odometry_features(x, y, yaw, after.v, extent), atol=1e-5)
            assert predicted.v == pytest.approx(after.v) and predicted.stamp_ns == 7


def test_a_wall_stops_the_predicted_robot():
    walls = np.zeros((EXTENT.height, EXTENT.width), dtype=bool)
    walls[2, 3] = True                     # the cell east of (2, 2)
    grid = OdometryPredictor(EXTENT, DYN, walls).grid
    start = measured(RobotState(2.3, 2.0, 0.0, 0.4), grid)
    blocked = OdometryPredictor(EXTENT, DYN, walls).predict(start, int(Action.FORWARD))
    free = OdometryPredictor(EXTENT, DYN).predict(start, int(Action.FORWARD))
    assert blocked.v == 0.0 and blocked.features[0] == pytest.approx(start.features[0])
    assert free.v == pytest.approx(0.4) and free.features[0] > start.features[0]


def test_walls_of_another_size_are_refused():
    with pytest.raises(ValueError, match='walls of shape'):
        OdometryPredictor(EXTENT, DYN, np.zeros((3, 3), dtype=bool))


def test_a_tick_without_newer_odometry_acts_on_the_predicted_pose():
    """Odometry at half the control rate: the second tick finds the measurement the first
    one acted on; it acts where FORWARD took the robot, and the next measurement wins."""
    grid = OdometryPredictor(EXTENT, DYN).grid
    seen = []

    def policy(features, u):
        seen.append(features.copy())
        return int(Action.FORWARD)

    predictor = OdometryPredictor(EXTENT, DYN)
    agent = RealtimeAgent(('a',), policy, 1, 10, initial_state=0, accepting=[1], failure=[],
                          predict=predictor.predict)
    agent.begin('a')
    agent.monitor_reset_done('a')
    agent.robot_reset_done('a')
    first = measured(RobotState(2.0, 2.0, 0.0, 0.1), grid, stamp=1)
    agent.on_odometry('a', first, 0.0)
    agent.on_dfa_state('a', 0)
    assert agent.control('a', 0.05, 0.5) == Drive(int(Action.FORWARD), pytest.approx(0.1))
    drive = agent.control('a', 0.10, 0.5)          # no newer odometry: predicted
    expected = predictor.predict(first, int(Action.FORWARD))
    np.testing.assert_allclose(seen[1], expected.features)
    assert drive.v_last == pytest.approx(0.2) and agent.predicted == 1
    later = measured(RobotState(2.5, 2.0, 0.0, 0.3), grid, stamp=2)
    agent.on_odometry('a', later, 0.12)
    agent.control('a', 0.15, 0.5)                   # a new measurement: no prediction
    np.testing.assert_allclose(seen[2], later.features)
    assert agent.predicted == 1


def test_without_a_predictor_the_old_pose_is_acted_on_again():
    grid = OdometryPredictor(EXTENT, DYN).grid
    seen = []
    agent = RealtimeAgent(('a',), lambda f, u: seen.append(f.copy()) or 2, 1, 10,
                          initial_state=0, accepting=[1], failure=[])
    agent.begin('a')
    agent.monitor_reset_done('a')
    agent.robot_reset_done('a')
    first = measured(RobotState(2.0, 2.0, 0.0, 0.1), grid)
    agent.on_odometry('a', first, 0.0)
    agent.on_dfa_state('a', 0)
    agent.control('a', 0.05, 0.5)
    agent.control('a', 0.10, 0.5)
    np.testing.assert_array_equal(seen[0], seen[1])
    assert agent.predicted == 0
