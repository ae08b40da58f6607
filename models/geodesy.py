"""Plain-float WGS-84 geodesy for per-keyframe code paths.

:mod:`inswind.models.earth` is vectorised over numpy arrays; a factor graph evaluates
the same quantities for one point at a time, ~10^4 times per flight, where the array
machinery costs more than the arithmetic. These functions compute the same equations
with ``math`` scalars (agreement with :mod:`inswind.models.earth` is tested to
1e-12 / 1e-10 m/s^2). Frames and conventions as in :mod:`inswind` (ENU ``n``,
Earth-fixed ENU tangent frame ``t`` at the launch site, ECEF ``e``; ``C_et`` projects
``t`` into ECEF). Angles in rad, lengths in m.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from inswind.models import earth

__all__ = ["C_tn_scalar", "en_rows", "normal_gravity_scalar", "gravity_t_scalar"]

FloatArray = NDArray[np.float64]

_GAMMA_K = float(earth.normal_gravity(0.5 * math.pi, 0.0)) * math.sqrt(1.0 - earth.WGS84_E2) / (
    earth.GAMMA_E_MPS2) - 1.0
_GAMMA_M = earth.OMEGA_IE_RPS**2 * earth.WGS84_A_M**2 * earth.WGS84_B_M / earth.WGS84_GM


def C_tn_scalar(C_et: FloatArray, lat_rad: float, lon_rad: float) -> FloatArray:
    """``C_tn = C_et^T C_en(lat, lon)`` (3x3) with plain floats (:func:`earth.C_tn`)."""
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    so, co = math.sin(lon_rad), math.cos(lon_rad)
    C_en = np.array([[-so, -sl * co, cl * co], [co, -sl * so, cl * so], [0.0, cl, sl]])
    return C_et.T @ C_en  # type: ignore[no-any-return]


def en_rows(C_et: FloatArray, lat_rad: float, lon_rad: float) -> FloatArray:
    """The east and north rows (2x3) of ``C_tn^T``: ``v_n[:2] = en_rows @ v_t``."""
    return C_tn_scalar(C_et, lat_rad, lon_rad).T[:2, :]


def normal_gravity_scalar(lat_rad: float, h_m: float) -> float:
    """:func:`earth.normal_gravity` ([WGS84] eqs. 4-1, 4-3) with plain floats (m/s^2)."""
    s2 = math.sin(lat_rad) ** 2
    a, f = earth.WGS84_A_M, earth.WGS84_F
    g0 = earth.GAMMA_E_MPS2 * (1.0 + _GAMMA_K * s2) / math.sqrt(1.0 - earth.WGS84_E2 * s2)
    return g0 * (1.0 - 2.0 / a * (1.0 + f + _GAMMA_M - 2.0 * f * s2) * h_m
                 + 3.0 * h_m * h_m / a**2)


def gravity_t_scalar(C_et: FloatArray, lat_rad: float, lon_rad: float, h_m: float
                     ) -> FloatArray:
    """Normal gravity at the geodetic point resolved in ``t`` (m/s^2, (3,)):
    ``-gamma(lat, h) C_et^T u_e`` with ``u_e`` the ellipsoid normal in ECEF
    (:func:`earth.gravity_t`)."""
    gamma = normal_gravity_scalar(lat_rad, h_m)
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    so, co = math.sin(lon_rad), math.cos(lon_rad)
    up_e = np.array([cl * co, cl * so, sl])
    return -gamma * (C_et.T @ up_e)  # type: ignore[no-any-return]
