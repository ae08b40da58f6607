"""Custom GTSAM factors of the inswind factor graph: pressure height, magnetometer, wind prior.

Every factor is a small error function ``error(measurement..., this, values, jacobians)``
with the measurement bound by :func:`functools.partial` and the Jacobians filled only when
GTSAM asks for them (``jacobians is not None``), wrapped in a ``gtsam.CustomFactor``
(the pattern of gtsam ``python/gtsam/examples/CustomFactorExample.py``). Each is tested
against numerical derivatives in ``tests/test_factors.py``.

Frames and GTSAM names
----------------------
The graph's navigation frame is the Earth-fixed tangent frame ``t`` (ENU at the launch
site, see :mod:`inswind`). A GTSAM ``Pose3`` key holds ``(C_tb, p_t)``: GTSAM calls the
rotation ``nRb`` and the translation ``n_t_b``; we translate names only here. GTSAM's
``Pose3`` tangent vector is ``xi = [delta_phi_b, delta_p_b]`` (rotation first) with the
right-perturbation retraction ``C_tb' = C_tb Exp(delta_phi_b)``, ``p_t' = p_t + C_tb
delta_p_b`` to first order, so a function ``f(p_t)`` has the pose Jacobian
``[0, df/dp_t C_tb]`` and ``g(C_tb^T b_t)`` has ``[dg/dm skew(C_tb^T b_t), 0]``.

Models (``z = h(x) + v``)
-------------------------
Pressure height (:func:`pressure_height_error`)::

    h_meas = h(p, T)         ellipsoidal height from the hypsometric equation (builder.py)
    e      = h_ell(p_t) - h_meas,      v ~ N(0, sigma_h^2)

``h_ell(p_t)`` is the exact WGS-84 ellipsoidal height of the tangent-frame point ``p_t``
(ECEF through the launch-site origin, then Bowring's geodetic latitude), *not* ``z_t``:
over a horizontal drift ``d`` the tangent plane rises above the ellipsoid by about
``d^2 / (2 R)`` (785 m at 100 km). Its gradient is exact: the ellipsoidal height grows
along the ellipsoid normal ``u``, so ``dh/dp_t = u_t^T`` (the local up resolved in ``t``).

Magnetometer (:func:`magnetometer_error`)::

    m_b = C_tb^T (b_t + db_t) + M b_hi + v,     e = C_tb^T (b_t + db_t) + M b_hi - m_b

with ``b_t`` the geomagnetic model field (tesla) resolved in ``t`` at the estimated
position, ``db_t`` an optional constant error of the model field (a variable with a prior
of the model's stated uncertainty: a declination error is a *bias*, which white noise
per keyframe would wrongly average away), ``b_hi`` an optional constant hard-iron bias in
the body frame (a variable) and ``M`` the mean body rotation that the averaging of the
frame's samples applied to it (identity for one sample; see ``builder.py``). The field
direction constrains only 2 of the 3 attitude angles: a rotation about ``b_t`` leaves
``C_tb^T b_t`` unchanged; the third comes from gravity through the IMU factors (tilt) and
their combination over a spinning flight.

Wind prior (:func:`gauss_markov_velocity_error`, optional, off by default)::

    v_h(k+1) = phi v_h(k) + w,   phi = exp(-dt / tau),   w ~ N(0, sigma^2 (1 - phi^2) I_2)

a first-order Gauss-Markov model of the horizontal velocity in ``t``: climatology, not a
measurement.

References: [WGS84] TR8350.2; [Bowring] B. R. Bowring, "Transformation from spatial to
geographical coordinates", Survey Review 23(181), 1976; [Groves] 2013 eq. 2.112;
[Dellaert] F. Dellaert & M. Kaess, "Factor graphs for robot perception", Found. Trends
Robotics 6(1-2), 2017.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Literal

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.models import atmosphere, earth

__all__ = [
    "TangentOrigin",
    "ellipsoidal_height_t",
    "pressure_height_error",
    "magnetometer_error",
    "gauss_markov_velocity_error",
    "GeopotentialModel",
    "ellipsoidal_height_from_geopotential",
    "geopotential_from_ellipsoidal_height",
    "pressure_height_sigma_m",
    "make_noise",
    "make_pressure_height_factor",
    "make_linearised_pressure_height_factor",
    "linearised_pressure_height_row",
    "make_tracking_factor",
    "make_magnetometer_factor",
    "make_gauss_markov_velocity_factor",
    "axis_error_jacobian",
    "make_bias_evolution_factor",
    "tempco_jacobian",
    "skew3",
]

FloatArray = NDArray[np.float64]
RobustKernel = Literal["huber", "cauchy"] | None

_A = earth.WGS84_A_M
_B = earth.WGS84_B_M
_E2 = earth.WGS84_E2
_EP2 = (_A * _A - _B * _B) / (_B * _B)


@dataclass(frozen=True)
class TangentOrigin:
    """The launch-site origin of the tangent frame ``t`` with its ECEF data precomputed.

    Attributes
    ----------
    lat0_rad, lon0_rad, h0_m : float
        WGS-84 geodetic latitude, longitude (rad) and ellipsoidal height (m) of the origin.
    r0_e : ndarray (3,)
        ECEF position of the origin (m).
    C_et : ndarray (3, 3)
        Rotation projecting ``t`` into ECEF (columns east, north, up at the origin).
    """

    lat0_rad: float
    lon0_rad: float
    h0_m: float
    r0_e: FloatArray = field(repr=False, compare=False)
    C_et: FloatArray = field(repr=False, compare=False)

    def __post_init__(self) -> None:
        # plain-float copies for the per-linearisation scalar code (_height_t)
        r0 = np.asarray(self.r0_e, dtype=float).tolist()
        C = np.asarray(self.C_et, dtype=float).tolist()
        object.__setattr__(self, "_floats", (*r0, *C[0], *C[1], *C[2]))

    @classmethod
    def from_geodetic(cls, lat0_rad: float, lon0_rad: float, h0_m: float) -> TangentOrigin:
        r0 = earth.geodetic_to_ecef(lat0_rad, lon0_rad, h0_m)
        C = earth.C_en(lat0_rad, lon0_rad)
        return cls(float(lat0_rad), float(lon0_rad), float(h0_m), np.asarray(r0), np.asarray(C))

    def geodetic(self, p_t: FloatArray) -> tuple[float, float, float]:
        """(lat_rad, lon_rad, h_m) of a tangent-frame point (same as ``ellipsoidal_height_t``)."""
        lat, lon, h, _ = _geodetic_fast(self.r0_e + self.C_et @ np.asarray(p_t, dtype=float))
        return lat, lon, h


def _geodetic_fast(r_e: FloatArray) -> tuple[float, float, float, FloatArray]:
    """Geodetic lat, lon (rad), height (m) and up unit vector (ECEF) of an ECEF point.

    Bowring's (1976) single-step latitude, then the stable height form
    ``h = p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2 lat)``. Scalar ``math`` code (a
    factor calls it once per linearisation); it agrees with
    :func:`inswind.models.earth.ecef_to_geodetic` to < 1 mm below 100 km height
    (``tests/test_factors.py``).
    """
    x, y, z = float(r_e[0]), float(r_e[1]), float(r_e[2])
    p = math.hypot(x, y)
    th = math.atan2(z * _A, p * _B)
    st, ct = math.sin(th), math.cos(th)
    lat = math.atan2(z + _EP2 * _B * st**3, p - _E2 * _A * ct**3)
    lon = math.atan2(y, x)
    sl, cl = math.sin(lat), math.cos(lat)
    h = p * cl + z * sl - _A * math.sqrt(1.0 - _E2 * sl * sl)
    up_e = np.array([cl * math.cos(lon), cl * math.sin(lon), sl])
    return lat, lon, h, up_e


def _height_t(origin: TangentOrigin, px: float, py: float, pz: float, grad: bool
              ) -> tuple[float, tuple[float, float, float] | None]:
    """Ellipsoidal height of a tangent-frame point and (if ``grad``) ``dh/dp_t`` as floats.

    The same arithmetic as :func:`ellipsoidal_height_t` (``r_e = r0_e + C_et p_t``,
    :func:`_geodetic_fast`, ``C_et^T u_e``) in scalar ``math`` code: the factors call it
    once per evaluation, where numpy's small-array overhead dominated.
    """
    k: tuple[float, ...] = origin._floats  # type: ignore[attr-defined]
    r0x, r0y, r0z, c00, c01, c02, c10, c11, c12, c20, c21, c22 = k
    x = r0x + (c00 * px + c01 * py + c02 * pz)
    y = r0y + (c10 * px + c11 * py + c12 * pz)
    z = r0z + (c20 * px + c21 * py + c22 * pz)
    p = math.hypot(x, y)
    th = math.atan2(z * _A, p * _B)
    st, ct = math.sin(th), math.cos(th)
    lat = math.atan2(z + _EP2 * _B * st**3, p - _E2 * _A * ct**3)
    sl, cl = math.sin(lat), math.cos(lat)
    h = p * cl + z * sl - _A * math.sqrt(1.0 - _E2 * sl * sl)
    if not grad:
        return h, None
    lon = math.atan2(y, x)
    ux, uy, uz = cl * math.cos(lon), cl * math.sin(lon), sl
    return h, (c00 * ux + c10 * uy + c20 * uz, c01 * ux + c11 * uy + c21 * uz,
               c02 * ux + c12 * uy + c22 * uz)


def ellipsoidal_height_t(p_t: FloatArray, origin: TangentOrigin) -> tuple[float, FloatArray]:
    """WGS-84 ellipsoidal height (m) of a tangent-frame point and its gradient in ``t``.

    Parameters
    ----------
    p_t : ndarray (3,)
        Position in the tangent frame (m).
    origin : TangentOrigin

    Returns
    -------
    h_m : float
        Ellipsoidal height (m).
    dh_dp_t : ndarray (3,)
        ``dh/dp_t = C_et^T u_e``: the ellipsoid normal at the point resolved in ``t``.
    """
    r_e = origin.r0_e + origin.C_et @ np.asarray(p_t, dtype=float)
    _, _, h, up_e = _geodetic_fast(r_e)
    return h, origin.C_et.T @ up_e


def skew3(v: FloatArray) -> FloatArray:
    """Cross-product matrix ``skew(a) @ b = a x b`` of one 3-vector."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# --- pressure height: geopotential <-> ellipsoidal height ---------------------------------
GeopotentialModel = Literal["ussa76", "wgs84"]


def _wgs84_potential_coeffs(lat_rad: float) -> tuple[float, float, float]:
    """``gamma_0(phi)``, ``c1``, ``c2`` of ``gamma(phi, h) = gamma_0 (1 - c1 h + c2 h^2)``."""
    s2 = math.sin(lat_rad) ** 2
    gamma0 = float(earth.normal_gravity(lat_rad, 0.0))
    m = earth.OMEGA_IE_RPS**2 * _A**2 * _B / earth.WGS84_GM
    c1 = 2.0 / _A * (1.0 + earth.WGS84_F + m - 2.0 * earth.WGS84_F * s2)
    c2 = 3.0 / _A**2
    return gamma0, c1, c2


def geopotential_from_ellipsoidal_height(
    h_m: float, lat_rad: float, model: GeopotentialModel = "ussa76"
) -> float:
    """Geopotential height (m') of an ellipsoidal height.

    ``ussa76``: ``H = r0 Z / (r0 + Z)`` with ``Z = h`` ([USSA76] eq. 18; the geoid
    undulation and the latitude dependence of gravity are neglected, as the standard does).
    ``wgs84``: ``H = (1/g0) int_0^h gamma(phi, h') dh' = gamma_0/g0 (h - c1 h^2/2 + c2 h^3/3)``
    with [WGS84] normal gravity (eq. 4-3 expansion, as :func:`earth.normal_gravity`).
    """
    if model == "ussa76":
        return float(atmosphere.geometric_to_geopotential(h_m))
    if model == "wgs84":
        g0, c1, c2 = _wgs84_potential_coeffs(lat_rad)
        return g0 / atmosphere.G0 * (h_m - 0.5 * c1 * h_m**2 + c2 * h_m**3 / 3.0)
    raise ValueError(f"unknown geopotential model {model!r}")


def ellipsoidal_height_from_geopotential(
    z_geop_m: float, lat_rad: float, model: GeopotentialModel = "ussa76"
) -> float:
    """Ellipsoidal height (m) of a geopotential height (m'): inverse of
    :func:`geopotential_from_ellipsoidal_height` (closed form for ``ussa76``, Newton for
    ``wgs84``, converged to < 1 micrometre).

    At 32 deg N the two models differ by 0.12 % of the height (normal gravity 9.7946 vs
    g0 = 9.80665 m/s^2): 36 m at 30 km. The simulator's atmosphere follows USSA76, hence
    the default.
    """
    if model == "ussa76":
        return float(atmosphere.geopotential_to_geometric(z_geop_m))
    if model == "wgs84":
        g0, c1, c2 = _wgs84_potential_coeffs(lat_rad)
        target = z_geop_m * atmosphere.G0 / g0
        h = target
        for _ in range(8):
            f = h - 0.5 * c1 * h * h + c2 * h**3 / 3.0 - target
            h -= f / (1.0 - c1 * h + c2 * h * h)
            if abs(f) < 1e-7:
                break
        return h
    raise ValueError(f"unknown geopotential model {model!r}")


def pressure_height_sigma_m(
    p_pa: float,
    temp_k: float,
    p0_pa: float,
    dh_m: float,
    sigma_p_pa: float,
    sigma_bias_pa: float,
    model_floor_m: float,
    model_frac: float,
) -> float:
    """1-sigma (m) of a hypsometric height measured from the station.

    ``dz/dp = -R T / (g p)`` maps pressure errors to height ([WMO-No.8] ch. 12)::

        sigma_h^2 = (R T / (g0 p))^2 sigma_p^2                    white sensor noise
                  + (R T / g0)^2 sigma_b^2 (1/p - 1/p0)^2         offset (the station's
                                                                  own reading cancels it
                                                                  at the ground)
                  + (floor + frac |dh|)^2                          hypsometric model error

    The offset term is a *bias*, treated here as white per keyframe (the graph has no
    pressure-offset state): it only de-weights the barometer where the offset matters
    (at 10 hPa a 0.5 hPa offset is ~300 m). ``frac`` covers temperature-sensor errors and
    the neglected humidity (virtual temperature, up to 0.6 % in the humid troposphere).
    """
    k = atmosphere.R_AIR * temp_k / atmosphere.G0
    white = k / p_pa * sigma_p_pa
    bias = k * sigma_bias_pa * abs(1.0 / p_pa - 1.0 / p0_pa)
    model = model_floor_m + model_frac * abs(dh_m)
    return math.sqrt(white * white + bias * bias + model * model)


# --- error functions ---------------------------------------------------------------------
def pressure_height_error(
    h_meas_m: float,
    origin: TangentOrigin,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[FloatArray] | None,
) -> FloatArray:
    """Error ``h_ell(p_t) - h_meas`` (m, shape (1,)) of the pose key ``this.keys()[0]``.

    Jacobian (1 x 6) w.r.t. the Pose3 tangent ``[dphi_b, dp_b]``: ``[0, u_t^T C_tb]``.
    """
    pose = values.atPose3(this.keys()[0])
    px, py, pz = pose.translation().tolist()
    if jacobians is None:  # error only: no gradient
        h, _ = _height_t(origin, px, py, pz, False)
        return np.array([h - h_meas_m])
    h, g = _height_t(origin, px, py, pz, True)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = pose.rotation().matrix().tolist()
    gx, gy, gz = g  # type: ignore[misc]
    jacobians[0] = np.array([[0.0, 0.0, 0.0, gx * r00 + gy * r10 + gz * r20,
                              gx * r01 + gy * r11 + gz * r21, gx * r02 + gy * r12 + gz * r22]])
    return np.array([h - h_meas_m])


def magnetometer_error(
    m_b_t: FloatArray,
    b_t_t: FloatArray,
    M_hi: FloatArray,
    has_hard_iron: bool,
    has_field_error: bool,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[FloatArray] | None,
    has_axis_error: bool = False,
) -> FloatArray:
    """Error ``(I + S) C_tb^T (b_t + db_t) + M b_hi - m_b`` (tesla, shape (3,)).

    Keys: ``[pose, (hard_iron), (field_error), (axis_error)]``: ``hard_iron`` a Vector3 in
    the body frame, ``field_error`` ``db_t`` a Vector3 in ``t`` (the field model's error),
    ``axis_error`` ``S`` a Vector9 (row-major 3 x 3: scale-factor errors on the diagonal,
    misalignment / soft iron off it, body frame), each present when its flag is set
    (``S = 0`` otherwise).

    Jacobians, with ``m = C_tb^T (b_t + db_t)``: pose ``[(I + S) skew(m), 0]`` (3 x 6,
    from ``Exp(dphi)^T m = m - dphi x m``); hard iron ``M``; field error
    ``(I + S) C_tb^T``; axis error ``d e_i / d S_ij = m_j`` (3 x 9). With the field's
    position gradient (:func:`make_magnetometer_factor`, ``field_gradient_t``) ``b_t`` is
    ``b_t + G (p_t - p_0)`` and the pose Jacobian's position block ``(I + S) C_tb^T G
    C_tb``.
    """
    keys = [int(k) for k in this.keys()]
    i_fe = 1 + int(has_hard_iron)
    i_ax = i_fe + int(has_field_error)
    return _magnetometer_eval(
        keys[0], keys[1] if has_hard_iron else None, keys[i_fe] if has_field_error else None,
        keys[i_ax] if has_axis_error else None, tuple(np.asarray(m_b_t, dtype=float).tolist()),
        tuple(np.asarray(b_t_t, dtype=float).tolist()), np.asarray(M_hi, dtype=float),
        this, values, jacobians)


def _magnetometer_eval(
    k_pose: int,
    k_hi: int | None,
    k_fe: int | None,
    k_ax: int | None,
    m_b: tuple[float, float, float],
    b_t: tuple[float, float, float],
    M_hi: FloatArray,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[FloatArray] | None,
    G_t: FloatArray | None = None,
    p0_t: FloatArray | None = None,
) -> FloatArray:
    """:func:`magnetometer_error` with its keys and measurement bound in advance (the
    factor's callback): scalar float code, since numpy's small-array overhead and the
    per-call key lookups dominated this per-evaluation cost.

    ``G_t`` (3 x 3, T/m, ``d b_t / d p_t`` at ``p0_t``; :func:`make_magnetometer_factor`):
    the model field taken as ``b_t + G_t (p_t - p0_t)`` at the pose's position, with its
    position Jacobian ``A C_tb^T G_t C_tb`` (GTSAM's Pose3 moves the position by ``C_tb
    dp_b``)."""
    pose = values.atPose3(k_pose)
    C_tb = pose.rotation().matrix()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = C_tb.tolist()
    bx, by, bz = b_t
    if G_t is not None and p0_t is not None:
        gx, gy, gz = (G_t @ (np.asarray(pose.translation()) - p0_t)).tolist()
        bx, by, bz = bx + gx, by + gy, bz + gz
    if k_fe is not None:
        dx, dy, dz = values.atVector(k_fe).tolist()
        bx, by, bz = bx + dx, by + dy, bz + dz
    m0 = r00 * bx + r10 * by + r20 * bz  # m_pred = C_tb^T b_t
    m1 = r01 * bx + r11 * by + r21 * bz
    m2 = r02 * bx + r12 * by + r22 * bz
    A = None
    if k_ax is not None:
        A = np.eye(3) + np.asarray(values.atVector(k_ax)).reshape(3, 3)
        n0, n1, n2 = (A @ np.array([m0, m1, m2])).tolist()
    else:
        n0, n1, n2 = m0, m1, m2
    mx, my, mz = m_b
    e0, e1, e2 = n0 - mx, n1 - my, n2 - mz
    if k_hi is not None:
        hx, hy, hz = values.atVector(k_hi).tolist()
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = M_hi.tolist()
        e0 = e0 + (a00 * hx + a01 * hy + a02 * hz)
        e1 = e1 + (a10 * hx + a11 * hy + a12 * hz)
        e2 = e2 + (a20 * hx + a21 * hy + a22 * hz)
    if jacobians is not None:
        if A is None:  # [skew(m_pred), 0]
            jacobians[0] = np.array([[0.0, -m2, m1, 0.0, 0.0, 0.0],
                                     [m2, 0.0, -m0, 0.0, 0.0, 0.0],
                                     [-m1, m0, 0.0, 0.0, 0.0, 0.0]])
        else:
            sk = np.array([[0.0, -m2, m1], [m2, 0.0, -m0], [-m1, m0, 0.0]])
            J = np.zeros((3, 6))
            J[:, :3] = A @ sk
            jacobians[0] = J
        if G_t is not None and p0_t is not None:
            Jp = C_tb.T @ G_t @ C_tb
            jacobians[0][:, 3:] = Jp if A is None else A @ Jp
        i = 1
        if k_hi is not None:
            jacobians[i] = M_hi
            i += 1
        if k_fe is not None:
            jacobians[i] = (A @ C_tb.T) if A is not None else C_tb.T.copy()
            i += 1
        if k_ax is not None:
            mrow = np.array([m0, m1, m2])
            Js = np.zeros((3, 9))
            for r in range(3):
                Js[r, 3 * r:3 * r + 3] = mrow
            jacobians[i] = Js
    return np.array([e0, e1, e2])


def gauss_markov_velocity_error(
    phi: float,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[FloatArray] | None,
) -> FloatArray:
    """Error ``S (v_t(k+1) - phi v_t(k))`` (m/s, shape (2,)), ``S`` selects east/north."""
    k0, k1 = this.keys()
    v0 = values.atVector(k0)
    v1 = values.atVector(k1)
    if jacobians is not None:
        S = np.zeros((2, 3))
        S[0, 0] = S[1, 1] = 1.0
        jacobians[0] = -phi * S
        jacobians[1] = S
    return np.array([v1[0] - phi * v0[0], v1[1] - phi * v0[1]])


# --- constructors --------------------------------------------------------------------------
def make_noise(
    sigmas: FloatArray | float, robust: RobustKernel = None, k: float | None = None
) -> gtsam.noiseModel.Base:
    """Diagonal Gaussian noise (1-sigma per row), optionally wrapped in a robust kernel.

    ``huber`` uses k = 1.345 and ``cauchy`` k = 2.385 by default (95 % efficiency at the
    Gaussian; [Huber], [Zhang97]).
    """
    base = gtsam.noiseModel.Diagonal.Sigmas(np.atleast_1d(np.asarray(sigmas, dtype=float)))
    if robust is None:
        return base
    est: gtsam.noiseModel.mEstimator.Base
    if robust == "huber":
        est = gtsam.noiseModel.mEstimator.Huber.Create(1.345 if k is None else k)
    elif robust == "cauchy":
        est = gtsam.noiseModel.mEstimator.Cauchy.Create(2.385 if k is None else k)
    else:
        raise ValueError(f"unknown robust kernel {robust!r}")
    return gtsam.noiseModel.Robust.Create(est, base)


def make_pressure_height_factor(
    pose_key: int,
    h_meas_m: float,
    sigma_m: float,
    origin: TangentOrigin,
    robust: RobustKernel = None,
) -> gtsam.CustomFactor:
    """CustomFactor for :func:`pressure_height_error` on one Pose3 key."""
    return gtsam.CustomFactor(
        make_noise(sigma_m, robust), [pose_key],
        partial(pressure_height_error, float(h_meas_m), origin),
    )


def make_linearised_pressure_height_factor(
    pose_key: int,
    h_meas_m: float,
    sigma_m: float,
    origin: TangentOrigin,
    p_lin_t: FloatArray,
    robust: RobustKernel = None,
) -> tuple[gtsam.NoiseModelFactor, FloatArray]:
    """The pressure-height factor as a native GTSAM factor, exact at ``p_lin_t``.

    The ellipsoidal height is linearised about ``p_lin_t`` (tangent frame, m)::

        h_ell(p_t) ~ h_ell(p*) + u*^T (p_t - p*),    u* = dh/dp_t at p* (unit normal)
        e = u*^T (p_t - q),    q = p* + u* (h_meas - h_ell(p*))

    realised as ``gtsam.GPSFactor(pose, q)`` (error ``p_t - q``, 3 rows) with the rank-1
    square-root information ``R = [u*^T / sigma; 0; 0]``, so the whitened error is the
    scalar ``u*^T (p_t - q) / sigma`` and the robust kernel sees just that. The factor
    lives in C++: no Python call per linearisation (the custom factor's callbacks were
    about a quarter of a one-hour batch solve).

    Approximation (stated): the height surface is curved, ``h_ell`` departs from its
    tangent plane by ``|dp_h|^2 / (2 R_E)`` for a horizontal shift ``dp_h`` of the
    estimate from ``p*``: 0.08 m at 1 km, 7.8 m at 10 km. The graph makes each factor at
    the predicted position and the batch solver re-makes it at its solution when
    positions moved more than ``batch.refresh_min_shift_m`` (200 m: 3 mm).

    Returns the factor and the 1 x 3 row ``u*^T`` that turns its 3-row unwhitened error
    into the scalar height residual (m).
    """
    p_lin = np.asarray(p_lin_t, dtype=float)
    h_lin, u_t = ellipsoidal_height_t(p_lin, origin)
    u_t = u_t / float(np.linalg.norm(u_t))
    q_t = p_lin + u_t * (float(h_meas_m) - h_lin)
    R = np.zeros((3, 3))
    R[0] = u_t / float(sigma_m)  # upper triangular: one full first row
    base = gtsam.noiseModel.Gaussian.SqrtInformation(R, False)
    noise: gtsam.noiseModel.Base = base
    if robust is not None:
        noise = gtsam.noiseModel.Robust.Create(make_noise(1.0, robust).robust(),  # type: ignore[attr-defined]  # Robust
                                               base)
    return gtsam.GPSFactor(pose_key, gtsam.Point3(*q_t), noise), u_t.reshape(1, 3)


def linearised_pressure_height_row(factor: gtsam.NoiseModelFactor) -> FloatArray:
    """The row ``u*^T`` (1 x 3) of a :func:`make_linearised_pressure_height_factor`
    factor, read back from its square-root information (first row ``u*^T / sigma``)."""
    nm = factor.noiseModel()
    base = nm.noise() if isinstance(nm, gtsam.noiseModel.Robust) else nm
    r0 = np.asarray(base.R())[0]  # type: ignore[attr-defined]  # a Gaussian model
    return (r0 / float(np.linalg.norm(r0))).reshape(1, 3)


def make_tracking_factor(
    pose_key: int,
    az_rad: float,
    el_rad: float,
    sigma_angle_rad: float,
    range_est_m: float,
    range_meas_m: float | None = None,
    sigma_range_m: float | None = None,
    robust: RobustKernel = None,
) -> tuple[gtsam.NoiseModelFactor, FloatArray, FloatArray]:
    """Ground tracking (radio theodolite angles, optionally radar range) as a native factor.

    The antenna is at the origin of ``t`` (the launch site); azimuth clockwise from
    north, elevation above the tangent plane (the simulator's and a theodolite's
    convention, :class:`inswind.contract.telemetry.Tracking`). With the measured line
    of sight ``d = (cos el sin az, cos el cos az, sin el)`` and the unit vectors of
    increasing azimuth and elevation ``e_az = (cos az, -sin az, 0)``,
    ``e_el = (-sin el sin az, -sin el cos az, cos el)``::

        e_az^T p_t = v_az,   v_az ~ N(0, (r cos(el) sigma)^2)    (azimuth error x r cos el)
        e_el^T p_t = v_el,   v_el ~ N(0, (r sigma)^2)            (elevation error x r)
        d^T p_t - r_meas = v_r,   v_r ~ N(0, sigma_r^2)          (radar, when measured)

    i.e. the sonde's displacement off the measured ray, scaled to angles at range ``r``
    (the measured range, else ``range_est_m``: the graph uses the pressure height over
    ``sin(el)``). Linear in ``p_t`` (no linearisation error for a fixed ``r``), realised as
    ``gtsam.GPSFactor(pose, q)`` with ``q = r_meas d`` (or 0) and the square-root
    information rows above. ``cos(el)`` is floored at 0.01 near the zenith.

    Returns the factor, its unit rows (k x 3) and their nominal sigmas (k,).
    """
    sa, ca, se, ce = math.sin(az_rad), math.cos(az_rad), math.sin(el_rad), math.cos(el_rad)
    d = np.array([ce * sa, ce * ca, se])
    e_az = np.array([ca, -sa, 0.0])
    e_el = np.array([-se * sa, -se * ca, ce])
    r = float(range_meas_m) if range_meas_m is not None else float(range_est_m)
    r = max(r, 1.0)
    rows = [e_az, e_el]
    sig = [r * max(ce, 0.01) * sigma_angle_rad, r * sigma_angle_rad]
    q = np.zeros(3)
    if range_meas_m is not None:
        if sigma_range_m is None or not sigma_range_m > 0.0:
            raise ValueError("a measured range needs sigma_range_m > 0")
        rows.append(d)
        sig.append(float(sigma_range_m))
        q = float(range_meas_m) * d
    U = np.array(rows)
    sigmas = np.array(sig)
    R = np.zeros((3, 3))
    R[: len(rows)] = U / sigmas[:, None]
    # SqrtInformation wants an upper-triangular R; an orthogonal rotation of the rows
    # leaves R^T R (the information) unchanged: use R's QR factor
    R_ut = np.linalg.qr(R, mode="r")
    base = gtsam.noiseModel.Gaussian.SqrtInformation(R_ut, False)
    noise: gtsam.noiseModel.Base = base
    if robust is not None:
        noise = gtsam.noiseModel.Robust.Create(make_noise(1.0, robust).robust(),  # type: ignore[attr-defined]  # Robust
                                               base)
    return gtsam.GPSFactor(pose_key, gtsam.Point3(*q), noise), U, sigmas


def make_magnetometer_factor(
    pose_key: int,
    m_b_t: FloatArray,
    b_t_t: FloatArray,
    sigma_t: float,
    hard_iron_key: int | None = None,
    M_hi: FloatArray | None = None,
    field_error_key: int | None = None,
    robust: RobustKernel = None,
    axis_error_key: int | None = None,
    field_gradient_t: FloatArray | None = None,
    p0_t: FloatArray | None = None,
) -> gtsam.CustomFactor:
    """CustomFactor for :func:`magnetometer_error` (isotropic ``sigma_t`` tesla per axis).

    ``field_gradient_t`` (3 x 3, T/m) with ``p0_t`` (m): ``b_t_t`` is the model field at
    ``p0_t`` and the factor uses ``b_t_t + field_gradient_t (p_t - p0_t)`` at the pose's
    position ``p_t``, with that position Jacobian (``_magnetometer_eval``); None: the
    field is ``b_t_t`` wherever the pose is (position Jacobian zero)."""
    keys = [pose_key]
    if hard_iron_key is not None:
        keys.append(hard_iron_key)
    if field_error_key is not None:
        keys.append(field_error_key)
    if axis_error_key is not None:
        keys.append(axis_error_key)
    M = np.array(np.eye(3) if M_hi is None else M_hi, dtype=float)  # own copy: handed out
    return gtsam.CustomFactor(                                     # as the hard-iron Jacobian
        make_noise(np.full(3, sigma_t), robust), keys,
        partial(_magnetometer_eval, int(pose_key), hard_iron_key, field_error_key,
                axis_error_key, tuple(np.asarray(m_b_t, dtype=float).tolist()),
                tuple(np.asarray(b_t_t, dtype=float).tolist()), M,
                G_t=None if field_gradient_t is None else np.array(field_gradient_t, dtype=float),
                p0_t=None if p0_t is None else np.array(p0_t, dtype=float)),
    )


def make_gauss_markov_velocity_factor(
    v_key0: int, v_key1: int, dt_s: float, sigma_mps: float, tau_s: float
) -> gtsam.CustomFactor:
    """CustomFactor for :func:`gauss_markov_velocity_error` over ``dt_s`` seconds."""
    phi = math.exp(-dt_s / tau_s)
    sigma_w = sigma_mps * math.sqrt(max(1.0 - phi * phi, 1e-12))
    return gtsam.CustomFactor(
        make_noise(np.full(2, sigma_w)), [v_key0, v_key1],
        partial(gauss_markov_velocity_error, phi),
    )


def axis_error_jacobian(x_b: FloatArray, idx: NDArray[np.integer[Any]]) -> FloatArray:
    """``d(K x)/dk`` (3, len(idx)) for the row-major entries ``idx`` of a 3 x 3 matrix
    ``K``: ``(K x)_i = sum_j K_ij x_j``, so entry ``3 i + j`` has ``x_j`` in row ``i``."""
    # np.kron(I_3, x^T) as one outer product (the same products, without kron's overhead)
    full = np.multiply.outer(np.eye(3), np.asarray(x_b, dtype=float)).reshape(3, 9)
    return full[:, np.asarray(idx, dtype=int)]


def make_bias_evolution_factor(
    bias_key_prev: int | None, bias_key: int, df_b: FloatArray, dw_b: FloatArray,
    sigmas: FloatArray, axis_key: int | None, acc_idx: NDArray[np.integer[Any]],
    gyro_idx: NDArray[np.integer[Any]], axis_scale: FloatArray | None = None,
    tempco_key: int | None = None, d_temp_k: float | FloatArray = 0.0,
    acc_tc_idx: NDArray[np.integer[Any]] | None = None,
    gyro_tc_idx: NDArray[np.integer[Any]] | None = None, tempco_scale: FloatArray | None = None,
    phi: FloatArray | None = None, turn_on_scale: FloatArray | None = None,
    zero_bias: gtsam.Values | None = None,
    sf_tc_idx: tuple[NDArray[np.integer[Any]], NDArray[np.integer[Any]]] | None = None,
    sf_temp: FloatArray | None = None,
) -> gtsam.NonlinearFactor:
    """The IMU's effective-bias evolution with its axis errors, a linear factor.

    With a triad measuring ``(I + K) x + b``, the bias seen over an interval of mean
    input ``x_bar`` is ``b + K x_bar``; between consecutive intervals::

        e = B_k - B_{k-1} - [K_a df; K_g dw],     e ~ N(0, diag(sigmas^2))

    (``df``, ``dw`` the changes of the mean measured specific force and rate; ``B`` the
    6-vector ``imuBias.ConstantBias`` [acc, gyro]; the variable ``axis_key`` holds the
    entries ``acc_idx`` of the accelerometer's row-major 3 x 3 axis-error matrix ``K_a``,
    then the entries ``gyro_idx`` of the gyro's ``K_g``, :func:`axis_error_jacobian`,
    each divided by ``axis_scale`` (its prior sigma: a dimensionless variable of unit
    prior, whose damped normal equations stay well conditioned; the rate-bias random walk
    of a tactical gyro, 2e-7 rad/s per second, against a 5e-4 scale factor would put
    1e12 beside the damping's 1e-7 in Cholesky's pivots)).
    With ``bias_key_prev`` None it is the prior ``B_0 - [K_a f_0; K_g w_0] ~ N(0,
    diag(sigmas^2))`` (``df``, ``dw`` = ``f_0``, ``w_0``). The error is linear in every
    variable (bias and vectors add in their tangent spaces), so a ``JacobianFactor`` at
    zero inside a ``LinearContainerFactor`` is exact and evaluated natively. Without an
    axis-error key it is a ``BetweenFactorConstantBias`` (or a
    ``PriorFactorConstantBias``).

    With ``tempco_key`` the bias also follows the IMU's own temperature ``T`` (the
    telemetry's ``sensor_temp_k``): the effective bias is ``b + K x_bar + k_T (T_bar -
    T_ref)``, so the factor becomes::

        e = B_k - B_{k-1} - [K_a df; K_g dw] - [k_Ta; k_Tg] dT

    with ``dT`` (``d_temp_k``, K) the change of the interval-mean sensor temperature; the
    variable holds the per-axis bias temperature coefficients ``k_Ta`` (m/s^2/K) of the
    accelerometer axes ``acc_tc_idx`` then ``k_Tg`` (rad/s/K) of the gyro axes
    ``gyro_tc_idx``, each divided by ``tempco_scale`` (its prior sigma, as for the axis
    errors). In the prior form ``dT`` is ``T_0 - T_ref``. With four keys (more than the
    ``JacobianFactor`` constructors of the python wrapper take) it is a ``CustomFactor``
    with the constant Jacobians (:func:`bias_evolution_tempco_error`).

    With ``sf_tc_idx`` (accelerometer axes, gyro axes) the triads' scale factors also
    follow the temperature, ``(I + K + diag(s_T) (T - T_ref)) x`` (the simulator's
    :class:`~inswind.models.sensors.TriadErrorModel` term ``dT sf_tempco x``): the
    effective bias gains ``diag(s_T) x_bar (T_bar - T_ref)`` and the factor ``-
    diag(s_T) sf_temp`` with ``sf_temp`` (6,) ``= x_bar_k (T_bar_k - T_ref) - phi
    x_bar_{k-1} (T_bar_{k-1} - T_ref)`` per bias component (the caller's, with ``phi``
    1 for a random walk); ``tempco_key``'s vector holds those ``s_T`` after the bias
    coefficients, each divided by its entry of ``tempco_scale``.

    With ``turn_on_scale`` (6,) the in-run bias is a first-order Gauss-Markov process
    around the constant turn-on bias ``c`` (6, [acc, gyro]): ``axis_key``'s vector holds
    ``c`` divided by ``turn_on_scale`` after the axis-error entries, ``g = B - K x_bar -
    k_T (T_bar - T_ref) - c`` is the in-run part and ``g_k = Phi g_{k-1} + w`` with
    ``Phi = diag(phi)`` (``exp(-dt / tau)`` per bias component, 1: a random walk), so::

        e = B_k - Phi B_{k-1} - [K_a df; K_g dw] - [k_Ta; k_Tg] dT - (I - Phi) c

    where the caller passes ``df = f_bar_k - phi_a f_bar_{k-1}``, ``dw`` likewise and
    ``d_temp_k`` (6,) ``= (T_bar_k - T_ref) - phi (T_bar_{k-1} - T_ref)`` per bias
    component; the prior form is ``B_0 - [K_a f_0; K_g w_0] - c`` with the in-run sigma.
    ``phi`` and the sigma of ``w`` (the caller's) are the exact discretisation of the
    first-order Gauss-Markov process the sensor models draw
    (:class:`~inswind.models.sensors.TriadErrorModel`).

    ``zero_bias``, optional: a ``Values`` holding the zero ``ConstantBias`` at
    ``bias_key`` (and ``bias_key_prev``), the linearisation point of the bias keys of
    the ``LinearContainerFactor``, merged into it instead of inserted (a ``ConstantBias``
    insert from Python costs ~20 us in pybind's overload resolution, a merge ~1 us).
    """
    sig = np.asarray(sigmas, dtype=float)
    if turn_on_scale is not None and axis_key is None:
        raise ValueError("turn_on_scale needs axis_key (the turn-on bias is part of it)")
    if (axis_key is None and tempco_key is None and phi is not None
            and np.any(np.asarray(phi) != 1.0)):
        raise ValueError("a Gauss-Markov decay (phi < 1) needs axis_key (its turn-on bias)")
    if axis_key is None and tempco_key is None:
        noise = gtsam.noiseModel.Diagonal.Sigmas(sig)
        zero = gtsam.imuBias.ConstantBias()
        if bias_key_prev is None:
            return gtsam.PriorFactorConstantBias(bias_key, zero, noise)
        return gtsam.BetweenFactorConstantBias(bias_key_prev, bias_key, zero, noise)
    na, ng = len(acc_idx), len(gyro_idx)
    no = 6 if turn_on_scale is not None else 0
    ph = np.ones(6) if phi is None else np.asarray(phi, dtype=float)
    A_k = np.zeros((6, na + ng + no))
    if axis_key is not None:
        A_k[:3, :na] = -axis_error_jacobian(df_b, acc_idx)
        A_k[3:, na:na + ng] = -axis_error_jacobian(dw_b, gyro_idx)
        if axis_scale is not None:
            A_k[:, :na + ng] *= np.asarray(axis_scale, dtype=float)[None, :]
        if turn_on_scale is not None:
            decay = np.ones(6) if bias_key_prev is None else 1.0 - ph
            A_k[:, na + ng:] = -np.diag(decay * np.asarray(turn_on_scale, dtype=float))
    w = (1.0 / sig)[:, None]  # whitened here: a unit noise model on the linear factor
    W_prev = -w * np.diag(ph)
    if tempco_key is not None:
        A_t = -np.broadcast_to(np.asarray(d_temp_k, dtype=float), (6,))[:, None] * \
            tempco_jacobian(acc_tc_idx, gyro_tc_idx)
        if sf_tc_idx is not None:
            x_t = np.zeros(6) if sf_temp is None else np.asarray(sf_temp, dtype=float)
            A_t = np.concatenate([A_t, -x_t[:, None] * tempco_jacobian(*sf_tc_idx)], axis=1)
        if tempco_scale is not None:
            A_t = A_t * np.asarray(tempco_scale, dtype=float)[None, :]
        return _bias_evolution_tempco_factor(bias_key_prev, bias_key, axis_key, w * A_k,
                                             tempco_key, w * A_t, w[:, 0], ph)
    assert axis_key is not None
    lin = gtsam.Values()
    if zero_bias is not None:
        lin.insert(zero_bias)
    else:
        # inserts by keyword (pybind matches the overload by its argument name: a
        # ConstantBias by position costs ~3x as much)
        lin.insert(bias_key, constant_bias=gtsam.imuBias.ConstantBias())
        if bias_key_prev is not None:
            lin.insert(bias_key_prev, constant_bias=gtsam.imuBias.ConstantBias())
    lin.insert(axis_key, vector=np.zeros(na + ng + no))
    unit = gtsam.noiseModel.Unit.Create(6)
    if bias_key_prev is None:
        jf = gtsam.JacobianFactor(bias_key, w * np.eye(6), axis_key, w * A_k, np.zeros(6),
                                  unit)
    else:
        jf = gtsam.JacobianFactor(bias_key, w * np.eye(6), bias_key_prev, W_prev,
                                  axis_key, w * A_k, np.zeros(6), unit)
    return gtsam.LinearContainerFactor(jf, lin)


def bias_evolution_tempco_error(
    has_prev: bool, has_axis: bool, W: FloatArray, A_k: FloatArray, A_t: FloatArray,
    this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list[FloatArray] | None,
    phi: FloatArray | None = None,
) -> FloatArray:
    """Whitened error ``W (B_k - Phi B_{k-1}) + A_k k + A_t t`` (``Phi = diag(phi)``,
    identity by default) of
    :func:`make_bias_evolution_factor` with the temperature-coefficient variable ``t``
    (keys ``[B_k, (B_{k-1}), (k), t]``; ``W`` the (6,) whitening, ``A_k``, ``A_t`` already
    whitened and scaled). Linear, so the Jacobians are the constant blocks."""
    keys = this.keys()
    e = W * values.atConstantBias(keys[0]).vector()
    i = 1
    blocks = [np.diag(W)]
    if has_prev:
        Wp = W if phi is None else W * phi
        e = e - Wp * values.atConstantBias(keys[i]).vector()
        blocks.append(-np.diag(Wp))
        i += 1
    if has_axis:
        e = e + A_k @ values.atVector(keys[i])
        blocks.append(A_k)
        i += 1
    e = e + A_t @ values.atVector(keys[i])
    blocks.append(A_t)
    if jacobians is not None:
        for n, b in enumerate(blocks):
            jacobians[n] = b
    return e


def _bias_evolution_tempco_factor(
    bias_key_prev: int | None, bias_key: int, axis_key: int | None, A_k: FloatArray,
    tempco_key: int, A_t: FloatArray, W: FloatArray, phi: FloatArray | None = None,
) -> gtsam.NonlinearFactor:
    keys = [bias_key]
    if bias_key_prev is not None:
        keys.append(bias_key_prev)
    if axis_key is not None:
        keys.append(axis_key)
    keys.append(tempco_key)
    return gtsam.CustomFactor(
        gtsam.noiseModel.Unit.Create(6), keys,
        partial(bias_evolution_tempco_error, bias_key_prev is not None, axis_key is not None,
                np.asarray(W, dtype=float), np.ascontiguousarray(A_k),
                np.ascontiguousarray(A_t), phi=None if phi is None else
                np.asarray(phi, dtype=float)))


def tempco_jacobian(acc_tc_idx: NDArray[np.integer[Any]] | None,
                    gyro_tc_idx: NDArray[np.integer[Any]] | None) -> FloatArray:
    """``d(k_T dT)/dk / dT`` (6, n): the selection of the bias components [acc xyz, gyro
    xyz] whose temperature coefficient is a variable (``acc_tc_idx`` then ``gyro_tc_idx``,
    axis indices 0..2)."""
    ia = np.asarray(acc_tc_idx if acc_tc_idx is not None else [], dtype=int)
    ig = np.asarray(gyro_tc_idx if gyro_tc_idx is not None else [], dtype=int)
    rows = np.concatenate([ia, ig + 3])
    out = np.zeros((6, rows.size))
    out[rows, np.arange(rows.size)] = 1.0
    return out
