"""What the environment observes: the odometry features plus the DFA state (no ROS here).

The six odometry features are those of the project's agent (docs/crm_agent.md: position scaled
to the map, cos/sin of the heading, velocity components over the top speed), computed from
``odom`` only; then a one-hot of the DFA state. Every entry lies in [-1, 1] for a robot inside
the map. Written here from the contract (docs/interfaces.md), not imported from the agent, so
the environment runs with no agent installed; a test checks both give the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Odometry features before the DFA one-hot.
N_ODOMETRY_FEATURES = 6


@dataclass(frozen=True)
class Extent:
    """The area the robot moves in: ``width`` x ``height`` cells (= m), top speed ``v_max``."""

    width: int
    height: int
    v_max: float = 0.4

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f'map extent must be at least 1 x 1 cells, got '
                             f'{self.width} x {self.height}')
        if not self.v_max > 0:
            raise ValueError(f'v_max must be positive, got {self.v_max}')


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rad, in (-pi, pi]) of a pose quaternion (rotation about z, REP-103)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def observation(x_ros: float, y_ros: float, yaw: float, v: float, dfa_state: int,
                n_states: int, extent: Extent) -> np.ndarray:
    """float32 ``[6 + n_states]``: odometry features (metres, rad, m/s) then the one-hot."""
    obs = np.zeros(N_ODOMETRY_FEATURES + n_states, dtype=np.float32)
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    obs[:N_ODOMETRY_FEATURES] = (
        x_ros / max(extent.width - 1, 1) * 2.0 - 1.0,
        y_ros / max(extent.height - 1, 1) * 2.0 - 1.0,
        cos_yaw, sin_yaw, v * cos_yaw / extent.v_max, v * sin_yaw / extent.v_max)
    if not 0 <= dfa_state < n_states:
        raise ValueError(f'DFA state {dfa_state} outside 0..{n_states - 1}')
    obs[N_ODOMETRY_FEATURES + dfa_state] = 1.0
    # float rounding may step a hair outside [-1, 1] on a map border
    return np.clip(obs, -1.0, 1.0)
