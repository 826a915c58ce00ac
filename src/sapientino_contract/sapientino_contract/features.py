"""Observation features from odometry only (no ROS here).

Part of the contract because every learner's observation is these numbers: the deployable
agent (``crm_agent``), the trainers (``sapientino_train``) and the gymnasium environment
(``sapientino_gym``) all compute them here, so a policy trained by one drives with another.

The agent sees the robot the way any odometry publisher reports it: position, heading and
forward speed in REP-103 coordinates (1 cell = 1 m). Nothing about colours or map contents is
hard-wired: the only map knowledge is its :class:`Extent` (width and height in cells), which
comes from the ``map`` OccupancyGrid the simulator latches, or from parameters on a real robot,
and is stored in every checkpoint.

Feature vector (float32, 6 entries, every entry in [-1, 1] for a robot inside the map):

====  =======================================  =========================================
 i    value                                    why
====  =======================================  =========================================
 0    ``x_ros / (width - 1) * 2 - 1``          position scaled so the map spans [-1, 1]
 1    ``y_ros / (height - 1) * 2 - 1``         (the centre of a cell is an integer)
 2    ``cos(yaw)``                             heading without the 2*pi wrap discontinuity
 3    ``sin(yaw)``
 4    ``v * cos(yaw) / v_max``                 velocity components, so the network sees
 5    ``v * sin(yaw) / v_max``                 where the robot will be next step
====  =======================================  =========================================
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sapientino_contract.dynamics import DEFAULT_DYNAMICS

#: Length of the vector :func:`odometry_features` returns.
OBS_DIM = 6


@dataclass(frozen=True)
class Extent:
    """Size of the area the robot moves in: the scale of the position features.

    ``width`` and ``height`` are in cells (= metres), ``v_max`` the top forward speed in m/s
    (cells per step), used to scale the velocity features.
    """

    width: int
    height: int
    v_max: float = DEFAULT_DYNAMICS.v_max

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f'map extent must be at least 1 x 1 cells, got '
                             f'{self.width} x {self.height}')
        if not self.v_max > 0:
            raise ValueError(f'v_max must be positive, got {self.v_max}')

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Extent:
        return cls(int(data['width']), int(data['height']),
                   float(data.get('v_max', DEFAULT_DYNAMICS.v_max)))


def odometry_features_batch(x_ros: np.ndarray, y_ros: np.ndarray, yaw: np.ndarray,
                            v: np.ndarray, extent: Extent) -> np.ndarray:
    """Features of many robots: arrays of shape [B] (metres, radians, m/s) -> float32 [B, 6]."""
    x_ros, y_ros, yaw, v = (np.asarray(a, dtype=np.float64) for a in (x_ros, y_ros, yaw, v))
    cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
    # max(..., 1): a map one cell wide has a single position, scaled to -1.
    features = np.stack([
        x_ros / max(extent.width - 1, 1) * 2.0 - 1.0,
        y_ros / max(extent.height - 1, 1) * 2.0 - 1.0,
        cos_yaw,
        sin_yaw,
        v * cos_yaw / extent.v_max,
        v * sin_yaw / extent.v_max,
    ], axis=-1)
    return features.astype(np.float32)


def odometry_features(x_ros: float, y_ros: float, yaw: float, v: float,
                      extent: Extent) -> np.ndarray:
    """Features of one robot (metres, radians, m/s) -> float32 [6]; see the module table."""
    return odometry_features_batch(np.array([x_ros]), np.array([y_ros]), np.array([yaw]),
                                   np.array([v]), extent)[0]


def map_state_features(x: np.ndarray, y: np.ndarray, theta_deg: np.ndarray, v: np.ndarray,
                       extent: Extent) -> np.ndarray:
    """Features from simulator map coordinates (column, row, heading degrees, m/s) -> [B, 6].

    The headless path's shortcut for what a node reads from ``odom``: ``x_ros = column``,
    ``y_ros = (height - 1) - row``, ``yaw = radians(theta_deg)`` (docs/interfaces.md).
    """
    y_ros = (extent.height - 1) - np.asarray(y, dtype=np.float64)
    return odometry_features_batch(x, y_ros, np.radians(theta_deg), v, extent)


def pose_from_features(features: np.ndarray, extent: Extent
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of :func:`map_state_features`: ``[B, 6]`` -> (column, row, heading degrees in
    [0, 360), speed) in simulator map coordinates, float64 (exact to float32 rounding)."""
    f = np.asarray(features, dtype=np.float64).reshape(-1, OBS_DIM)
    x = (f[:, 0] + 1.0) / 2.0 * max(extent.width - 1, 1)
    y_ros = (f[:, 1] + 1.0) / 2.0 * max(extent.height - 1, 1)
    theta = np.degrees(np.arctan2(f[:, 3], f[:, 2])) % 360.0
    v = np.hypot(f[:, 4], f[:, 5]) * extent.v_max
    return x, (extent.height - 1) - y_ros, theta, v


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rad, in (-pi, pi]) of a pose quaternion (rotation about z of REP-103)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
