"""The odometry features now live in the contract: :mod:`sapientino_contract.features`.

This name stays only for ``lockstep.py`` (being reworked on another branch); import
:mod:`sapientino_contract.features` instead, and delete this module once ``lockstep.py`` does.
"""

from sapientino_contract.features import (OBS_DIM, Extent, map_state_features,  # noqa: F401
                                          odometry_features, odometry_features_batch,
                                          pose_from_features, yaw_from_quaternion)
