"""What the environment observes: the agent's odometry features plus the DFA state (no ROS).

The six odometry features are the contract's (:mod:`sapientino_contract.features`, the very
function the agent and the trainers call: position scaled to the map, cos/sin of the heading,
velocity components over the top speed), computed from ``odom`` only; then a one-hot of the
DFA state. Every entry lies in [-1, 1] for a robot inside the map.
"""

from __future__ import annotations

import numpy as np

from sapientino_contract.features import OBS_DIM, Extent, odometry_features

#: Odometry features before the DFA one-hot.
N_ODOMETRY_FEATURES = OBS_DIM


def observation(x_ros: float, y_ros: float, yaw: float, v: float, dfa_state: int,
                n_states: int, extent: Extent) -> np.ndarray:
    """float32 ``[6 + n_states]``: odometry features (metres, rad, m/s) then the one-hot."""
    if not 0 <= dfa_state < n_states:
        raise ValueError(f'DFA state {dfa_state} outside 0..{n_states - 1}')
    obs = np.zeros(N_ODOMETRY_FEATURES + n_states, dtype=np.float32)
    obs[:N_ODOMETRY_FEATURES] = odometry_features(x_ros, y_ros, yaw, v, extent)
    obs[N_ODOMETRY_FEATURES + dfa_state] = 1.0
    # float rounding may step a hair outside [-1, 1] on a map border
    return np.clip(obs, -1.0, 1.0)
