"""GTSAM keys of the factor graph's variables.

Per keyframe ``k``: ``X(k)`` the pose ``(C_tb, p_t)`` in the tangent frame ``t``, ``V(k)``
the velocity ``v_t`` (m/s), ``B(k)`` the IMU bias of the interval that ends at ``k``;
and the flight constants, one key each (see :mod:`inswind.estimators.fgo.builder`).
"""

from __future__ import annotations

import gtsam

__all__ = ["X", "V", "B", "HARD_IRON_KEY", "FIELD_ERROR_KEY", "MAG_AXIS_ERROR_KEY",
           "IMU_AXIS_KEY", "IMU_TEMPCO_KEY"]


def X(k: int) -> int:
    """Pose key of keyframe ``k``."""
    return int(gtsam.symbol("x", k))


def V(k: int) -> int:
    """Velocity key of keyframe ``k``."""
    return int(gtsam.symbol("v", k))


def B(k: int) -> int:
    """IMU-bias key of keyframe ``k``."""
    return int(gtsam.symbol("b", k))


HARD_IRON_KEY: int = int(gtsam.symbol("h", 0))
IMU_AXIS_KEY: int = int(gtsam.symbol("g", 0))
IMU_TEMPCO_KEY: int = int(gtsam.symbol("c", 0))
FIELD_ERROR_KEY: int = int(gtsam.symbol("f", 0))
MAG_AXIS_ERROR_KEY: int = int(gtsam.symbol("s", 0))
