"""The pose a command predicts, for a control tick that finds no newer odometry (no ROS here).

A robot whose odometry is slower than the control rate (a 10 Hz driver under 20 Hz commands)
leaves every other tick with the measurement the previous tick already acted on. Acting on it
again repeats the decision for a robot that has moved since: a turn is applied twice, a goal
cell overshot. :class:`OdometryPredictor` steps the last acted-on pose through the contract's
dynamics with the action sent (the map's walls when the agent has them, else the map extent's
borders), so the tick acts on where the robot should be now; the next real measurement
replaces the prediction. ``agent_node`` uses it in real time with ``odom_predict:=true`` (the
default); the agent's odometry timeout still stops a robot whose odometry stopped.
"""

from __future__ import annotations

import numpy as np

from crm_agent.lockstep import Odometry
from crm_agent.lookahead import snapped_pose
from crm_agent.model_sim import walls_grid
from sapientino_contract.dynamics import Dynamics, RobotState, step, to_ros
from sapientino_contract.features import Extent, odometry_features


class OdometryPredictor:
    """One step of the contract's dynamics from a pose given as features.

    ``walls``: bool ``[rows, cols]`` in map coordinates (row 0 on top), the extent's size;
    None: no walls known, only the borders stop the robot.
    """

    def __init__(self, extent: Extent, dyn: Dynamics, walls: np.ndarray | None = None) -> None:
        rows, cols = extent.height, extent.width
        if walls is None:
            walls = np.zeros((rows, cols), dtype=bool)
        walls = np.asarray(walls, dtype=bool)
        if walls.shape != (rows, cols):
            raise ValueError(f'walls of shape {walls.shape} for a {cols} x {rows} map extent')
        self.grid = walls_grid(walls)
        self.extent, self.dyn = extent, dyn

    def predict(self, odometry: Odometry, action: int) -> Odometry:
        """The odometry one step of ``action`` after ``odometry`` (same stamp: a prediction
        is not a measurement)."""
        x, y, theta, v = (float(a[0]) for a in snapped_pose(odometry.features, self.extent,
                                                            self.dyn))
        state, _ = step(self.grid, self.dyn, RobotState(x, y, theta, v), action)
        x_ros, y_ros, yaw = to_ros(self.grid, state)
        return Odometry(odometry_features(x_ros, y_ros, yaw, state.v, self.extent),
                        float(state.v), odometry.stamp_ns)
