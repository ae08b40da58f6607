"""The IMU factors with gravity's position dependence (the Schuler coupling), for the batch.

Each keyframe interval's ``ImuFactor`` integrates a constant gravity ``g_0 = g_t(p_bar_0)``,
the normal gravity resolved in the tangent frame ``t`` at the builder's (or the last
refresh's) estimate of the interval's mid position (:class:`~inswind.estimators.fgo.
builder.GraphBuilder`). With ``g_0`` a constant, the horizontal position has no path back
into the velocity: a position error does not tilt gravity, the horizontal channel has no
Schuler feedback and an accelerometer-bias or tilt error grows the velocity error as
``g dtheta t`` instead of oscillating with the Schuler period ``2 pi sqrt(R / g)`` (84 min)
at ``g dtheta / omega_s`` ([Groves] section 14.2.4, the ``g / R`` terms). Over a one-hour
flight that is up to ~5x the velocity error of the coupled model; the linear-covariance
bound (:mod:`inswind.estimators.bound`) has the coupling through its transport-rate term.

:class:`ImuGravityBlock` evaluates the same factors with ``g = g_t(p_bar)`` at the current
mid position ``p_bar = p_i + v_i dt / 2`` (the point :meth:`~inswind.estimators.fgo.batch.
BatchEngine._refresh` uses) and adds its Jacobian. Gravity enters GTSAM's prediction
additively, ``p_pred = ... + g dt^2 / 2``, ``v_pred = ... + g dt``, and the residual
``(R_pred^T (p_j - p_pred), R_pred^T (v_j - v_pred))`` is linear in ``p_pred, v_pred``,
so with ``dg = g_t(p_bar) - g_0`` the residual is exactly::

    e(g) = e(g_0) + E dg,        E = de / dg = D_p dt^2 / 2 + D_v dt,

``D_p = de / dp_pred``, ``D_v = de / dv_pred``. Both follow from GTSAM's own (whitened)
Jacobians of the native factor: ``p_i`` enters ``p_pred`` with the identity, so the pose-i
translation block is ``A_ti = D_p C_tb,i`` (Pose3 moves ``p`` by ``C_tb dp_b``), and the
velocity-i block is ``A_vi = D_p (I dt - W dt^2) + D_v (I - 2 W dt)`` with ``W =
[omega_ie x]`` (GTSAM's first-order Coriolis terms), so
``D_v = (A_vi - D_p (I dt - W dt^2)) (I - 2 W dt)^-1``. With ``G = d g_t / d p_t`` (central
differences, 10 m, at the block's construction; it changes by under 1e-3 of itself over
10 km) the whitened linear factor becomes::

    A_ti += E G C_tb,i,   A_vi += E G dt / 2,   b -= E dg

and the error ``|e(g_0) + E dg|^2 / 2``. The block evaluates it with ``g_0`` set to
``g_t(p_bar)`` itself (``dg = 0``), so only ``A`` changes. :class:`BlockGraph` joins the
block (and the magnetometer block) to the rest of the graph behind ``linearize`` / ``error``.

Simplification: the gravity gradient's own variation within an interval, and gravity's
Jacobian in ``v_i`` beyond the mid point's ``dt / 2`` (both below 1e-9 of ``g``).

References: [Groves] ch. 14.2; GTSAM ``PreintegrationBase::computeErrorAndJacobians``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.models import earth

__all__ = ["ImuGravityBlock", "BlockGraph", "FactorBlock", "gravity_gradient_t"]

FloatArray = NDArray[np.float64]
_GRAD_STEP_M = 10.0


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def gravity_gradient_t(p_t: FloatArray, lat0_rad: float, lon0_rad: float, h0_m: float,
                       step_m: float = _GRAD_STEP_M) -> FloatArray:
    """``d g_t / d p_t`` (n, 3, 3), s^-2, at tangent-frame points ``p_t`` (n, 3) by
    central differences of :func:`inswind.models.earth.gravity_t` (horizontal entries
    ``-g / R`` = -1.54e-6 s^-2, vertical ``+2 g / R``)."""
    p = np.atleast_2d(np.asarray(p_t, dtype=float))
    out = np.empty((p.shape[0], 3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = step_m
        gp = earth.gravity_t(p + d, lat0_rad, lon0_rad, h0_m)
        gm = earth.gravity_t(p - d, lat0_rad, lon0_rad, h0_m)
        out[:, :, j] = (gp - gm) / (2.0 * step_m)
    return out


class ImuGravityBlock:
    """``ImuFactor`` s (keys ``x_i, v_i, x_j, v_j, b_j``) with gravity at the current mid
    position and its position Jacobian (module docstring).

    Each evaluation first sets every factor's ``PreintegrationParams.n_gravity`` (its own
    object, shared with the factor) to ``g_t(p_bar)`` at the values it is given, so
    GTSAM's native error and linearisation are those of ``g(p_bar)`` (``dg = 0``), and
    then adds ``E G`` to the linearisation. The params are left at the last values
    evaluated (what :meth:`~inswind.estimators.fgo.batch.BatchEngine._refresh` sets).

    Parameters
    ----------
    factors : the native factors.
    params : each factor's ``PreintegrationParams`` (the object it was made with).
    dt_s : (n,) keyframe interval (s), the ``dt`` of ``p_bar = p_i + v_i dt / 2``.
    origin : (lat0_rad, lon0_rad, h0_m) of the tangent frame.
    omega_ie_t : Earth rate in ``t`` (rad/s), the factors' ``omegaCoriolis``.
    values : the estimate at which ``G`` is evaluated.
    """

    def __init__(self, factors: Sequence[gtsam.ImuFactor],
                 params: Sequence[gtsam.PreintegrationParams], dt_s: Sequence[float],
                 origin: tuple[float, float, float], omega_ie_t: FloatArray,
                 values: gtsam.Values) -> None:
        if not factors or len(params) != len(factors) or len(dt_s) != len(factors):
            raise ValueError("ImuGravityBlock needs factors with one params and dt each")
        self.graph = gtsam.NonlinearFactorGraph()
        for f in factors:
            self.graph.add(f)
        self.params = list(params)
        self.keys = np.array([[int(k) for k in f.keys()] for f in factors], dtype=np.int64)
        self.dt = np.asarray(dt_s, dtype=float)
        self.origin = origin
        v_chr = {int(k) >> 56 for k in self.keys[:, 1]}
        if len(v_keys_chr := v_chr) != 1:
            raise ValueError("ImuGravityBlock: the velocity keys must share one symbol")
        self._v_chr = np.uint64(v_keys_chr.pop())
        W = _skew(np.asarray(omega_ie_t, dtype=float))
        eye = np.eye(3)
        dt = self.dt[:, None, None]
        self._dp_dvi = eye * dt - W * dt**2                       # d p_pred / d v_i
        self._dv_dvi_inv = np.linalg.inv(eye - 2.0 * W * dt)      # (d v_pred / d v_i)^-1
        _, p_bar = self._state(values)
        self.G = gravity_gradient_t(p_bar, *origin)

    def __len__(self) -> int:
        return len(self.keys)

    def _state(self, values: gtsam.Values) -> tuple[FloatArray, FloatArray]:
        """Rotations ``C_tb,i`` (n, 3, 3) and mid positions ``p_bar`` (n, 3), read with
        GTSAM's bulk extractors (rows in key order; one call instead of one per key)."""
        poses = gtsam.utilities.allPose3s(values)
        pose_keys = np.array(poses.keys(), dtype=np.uint64)
        rows = gtsam.utilities.extractPose3(poses)                 # (m, 12): R row-major, t
        ip = np.searchsorted(pose_keys, self.keys[:, 0].astype(np.uint64))
        chr_v = self._v_chr
        all_keys = np.array(values.keys(), dtype=np.uint64)
        v_keys = all_keys[(all_keys >> np.uint64(56)) == chr_v]
        vecs = gtsam.utilities.extractVectors(values, chr(int(chr_v)))
        iv = np.searchsorted(v_keys, self.keys[:, 1].astype(np.uint64))
        if not (np.array_equal(pose_keys[ip], self.keys[:, 0].astype(np.uint64))
                and np.array_equal(v_keys[iv], self.keys[:, 1].astype(np.uint64))):
            raise KeyError("ImuGravityBlock: a pose or velocity key is missing")
        R = rows[ip, :9].reshape(-1, 3, 3)
        return R, rows[ip, 9:12] + 0.5 * self.dt[:, None] * vecs[iv]

    def _set_gravity(self, values: gtsam.Values) -> FloatArray:
        """Every factor's gravity at its mid position in ``values``; the rotations."""
        R, p_bar = self._state(values)
        g = earth.gravity_t(p_bar, *self.origin)
        for prm, g_i in zip(self.params, g, strict=True):
            prm.n_gravity = g_i
        return R

    def error(self, values: gtsam.Values) -> float:
        """Sum of the factors' errors with gravity at their mid positions."""
        self._set_gravity(values)
        return float(self.graph.error(values))

    def linearize_into(self, lin: gtsam.GaussianFactorGraph, values: gtsam.Values) -> None:
        """Append the coupled whitened Jacobian factors at ``values`` to ``lin``."""
        R = self._set_gravity(values)
        native = self.graph.linearize(values)
        # native.at gives the GaussianFactor base: copied as the JacobianFactor it is
        # (~10 us each), whose getA / getb are writable views
        jfs = [gtsam.JacobianFactor(native.at(i)) for i in range(len(self))]
        A = np.array([f.getA()[:, 3:9] for f in jfs])      # (n, 9, 6): x_i trans, v_i
        A_ti, A_vi = A[:, :, 0:3], A[:, :, 3:6]
        D_p = A_ti @ np.transpose(R, (0, 2, 1))            # A_ti C_tb^T
        D_v = (A_vi - D_p @ self._dp_dvi) @ self._dv_dvi_inv
        dt = self.dt[:, None, None]
        EG = (D_p * (0.5 * dt**2) + D_v * dt) @ self.G
        dA = np.concatenate([EG @ R, EG * (0.5 * dt)], axis=2)
        for f, d in zip(jfs, dA, strict=True):
            f.getA()[:, 3:9] += d
            lin.add(f)


class FactorBlock(Protocol):
    """Factors evaluated together: :class:`ImuGravityBlock`, :class:`~inswind.estimators.
    fgo.mag_block.MagnetometerBlock`."""

    def linearize_into(self, lin: gtsam.GaussianFactorGraph, values: gtsam.Values
                       ) -> None: ...

    def error(self, values: gtsam.Values) -> float: ...


class BlockGraph:
    """A nonlinear graph ``rest`` plus vectorised blocks (each with ``linearize_into`` and
    ``error``), behind the ``linearize`` / ``error`` calls of the batch solver and the
    marginals."""

    def __init__(self, rest: gtsam.NonlinearFactorGraph, blocks: Sequence[FactorBlock]
                 ) -> None:
        self.rest = rest
        self.blocks = list(blocks)

    def linearize(self, values: gtsam.Values) -> gtsam.GaussianFactorGraph:
        lin = self.rest.linearize(values)
        for blk in self.blocks:
            blk.linearize_into(lin, values)
        return lin

    def error(self, values: gtsam.Values) -> float:
        return float(self.rest.error(values)) + sum(
            float(blk.error(values)) for blk in self.blocks)
