"""Many magnetometer factors linearised at once (numpy), for the whole-flight batch solve.

The batch graph holds one magnetometer factor per keyframe
(:func:`inswind.estimators.fgo.factors.magnetometer_error`), each a GTSAM ``CustomFactor``
whose every evaluation is a Python call (~15 us with GTSAM's own overhead; 3600 of them
were ~65 ms of each 100 ms whole-flight linearisation). :class:`MagnetometerBlock`
evaluates them all with array operations and builds the same whitened Gaussian factors
GTSAM would; :class:`SplitGraph` joins the block to the rest of the graph behind the two
calls the Levenberg-Marquardt driver makes, ``linearize(values)`` and ``error(values)``.

The model, per factor ``i`` with pose ``C_tb,i`` (t from body), the flight constants
hard iron ``b_hi`` (body) and field error ``db_t`` (t), model field ``b_t,i``, reading
``m_b,i``, hard-iron map ``M_i`` and isotropic sigma ``sigma_i`` (tesla)::

    e_i = C_tb,i^T (b_t,i + db_t) + M_i b_hi - m_b,i
    d e_i / d pose = [skew(C_tb,i^T (b_t,i + db_t)), 0]   (3 x 6, GTSAM's Pose3 tangent)
    d e_i / d b_hi = M_i,     d e_i / d db_t = C_tb,i^T

Whitening as GTSAM's ``NoiseModelFactor::linearize`` with a ``Robust`` noise model: the
rows are divided by ``sigma_i``, then multiplied by ``sqrt(w(r_i))`` with ``r_i =
|e_i| / sigma_i`` and the kernel's weight ``w`` (Huber ``min(1, k / r)``, Cauchy
``k^2 / (k^2 + r^2)``); the error term is the kernel's loss ``rho(r_i)`` (Gaussian
``r^2 / 2``, Huber ``k r - k^2 / 2`` beyond ``k``, Cauchy ``k^2 / 2 log(1 + r^2 /
k^2)``). Tested against GTSAM's own linearisation of the custom factors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.estimators.fgo.factors import RobustKernel

__all__ = ["MagnetometerBlock", "MagnetometerParams", "SplitGraph"]

FloatArray = NDArray[np.float64]
_HUBER_K = 1.345   # as make_noise
_CAUCHY_K = 2.385


@dataclass(frozen=True)
class MagnetometerParams:
    """One magnetometer factor's measurement, as :func:`~inswind.estimators.fgo.factors.
    make_magnetometer_factor` was given it (without the axis-error variable)."""

    pose_key: int
    m_b_t: FloatArray
    b_t_t: FloatArray
    sigma_t: float
    M_hi: FloatArray
    hard_iron_key: int | None
    field_error_key: int | None
    robust: RobustKernel
    field_gradient_t: FloatArray | None = None
    p0_t: FloatArray | None = None


class MagnetometerBlock:
    """Factors of :class:`MagnetometerParams` sharing their flight-constant keys."""

    def __init__(self, params: Sequence[MagnetometerParams]) -> None:
        if not params:
            raise ValueError("MagnetometerBlock needs at least one factor")
        p0 = params[0]
        for p in params:
            if (p.hard_iron_key, p.field_error_key, p.robust) != (
                    p0.hard_iron_key, p0.field_error_key, p0.robust):
                raise ValueError("MagnetometerBlock: factors must share keys and kernel")
        self.pose_keys = [int(p.pose_key) for p in params]
        self.hi = p0.hard_iron_key
        self.fe = p0.field_error_key
        self.robust = p0.robust
        self.m_b = np.array([p.m_b_t for p in params], dtype=float)
        self.b_t = np.array([p.b_t_t for p in params], dtype=float)
        self.sigma = np.array([p.sigma_t for p in params], dtype=float)
        self.M = np.array([p.M_hi for p in params], dtype=float)
        # the model field's position Jacobian (make_magnetometer_factor's field_gradient_t):
        # zero where a factor has none
        self.G = np.array([np.zeros((3, 3)) if p.field_gradient_t is None
                           else p.field_gradient_t for p in params], dtype=float)
        self.p0 = np.array([np.zeros(3) if p.p0_t is None else p.p0_t for p in params],
                           dtype=float)
        self._has_G = any(p.field_gradient_t is not None for p in params)
        self._unit = gtsam.noiseModel.Unit.Create(3)
        self._rows: NDArray[np.intp] | None = None  # the factors' rows among the poses
        self._row_keys = np.zeros(0, dtype=np.uint64)

    def __len__(self) -> int:
        return len(self.pose_keys)

    def _poses(self, values: gtsam.Values) -> tuple[FloatArray, FloatArray]:
        """The factors' rotations ``C_tb`` (n, 3, 3) and positions (n, 3) in ``values``,
        from one ``utilities.extractPose3`` call (every pose, rows ``[R row-major, p]``
        in key order) instead of a pose per factor; the rows of the factors' keys are
        found once per set of pose keys."""
        keys = np.array(gtsam.utilities.allPose3s(values).keys(), dtype=np.uint64)
        if self._rows is None or not np.array_equal(keys, self._row_keys):
            where = {int(k): i for i, k in enumerate(keys.tolist())}
            self._rows = np.array([where[k] for k in self.pose_keys], dtype=np.intp)
            self._row_keys = keys
        M = gtsam.utilities.extractPose3(values)[self._rows]
        return M[:, :9].reshape(-1, 3, 3), M[:, 9:12]

    def _residuals(self, values: gtsam.Values) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Rotations ``C_tb`` (n, 3, 3), predicted body field ``m`` (n, 3), errors (n, 3)."""
        R, p = self._poses(values)
        b = self.b_t
        if self._has_G:
            b = b + np.einsum("nij,nj->ni", self.G, p - self.p0)
        if self.fe is not None:
            b = b + np.asarray(values.atVector(self.fe), dtype=float)
        m = np.einsum("nji,nj->ni", R, b)
        e = m - self.m_b
        if self.hi is not None:
            e = e + self.M @ np.asarray(values.atVector(self.hi), dtype=float)
        return R, m, e

    def _kernel(self, r: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per-factor loss ``rho(r)`` and weight ``w(r)`` of the whitened norm ``r``."""
        if self.robust is None:
            return 0.5 * r * r, np.ones_like(r)
        if self.robust == "huber":
            k = _HUBER_K
            inside = r <= k
            loss = np.where(inside, 0.5 * r * r, k * r - 0.5 * k * k)
            w = np.where(inside, 1.0, k / np.maximum(r, 1e-300))
            return loss, w
        if self.robust == "cauchy":
            k2 = _CAUCHY_K**2
            return 0.5 * k2 * np.log1p(r * r / k2), k2 / (k2 + r * r)
        raise ValueError(f"unknown robust kernel {self.robust!r}")

    def residuals(self, values: gtsam.Values) -> FloatArray:
        """Unwhitened errors ``e_i`` (n, 3), tesla (each factor's ``unwhitenedError``)."""
        return self._residuals(values)[2]

    def error(self, values: gtsam.Values) -> float:
        """Sum of the factors' errors (GTSAM's ``NoiseModelFactor::error``)."""
        _, _, e = self._residuals(values)
        r = np.linalg.norm(e, axis=1) / self.sigma
        return float(self._kernel(r)[0].sum())

    def linearize_into(self, lin: gtsam.GaussianFactorGraph, values: gtsam.Values) -> None:
        """Append the whitened Jacobian factors at ``values`` to ``lin``."""
        R, m, e = self._residuals(values)
        r = np.linalg.norm(e, axis=1) / self.sigma
        s = np.sqrt(self._kernel(r)[1]) / self.sigma  # row scale: whitening x sqrt(weight)
        n = len(self)
        A_x = np.zeros((n, 3, 6))
        A_x[:, 0, 1], A_x[:, 0, 2] = -m[:, 2], m[:, 1]
        A_x[:, 1, 0], A_x[:, 1, 2] = m[:, 2], -m[:, 0]
        A_x[:, 2, 0], A_x[:, 2, 1] = -m[:, 1], m[:, 0]
        if self._has_G:  # position block C_tb^T G C_tb (Pose3 moves p by C_tb dp_b)
            A_x[:, :, 3:] = np.einsum("nji,njk,nkl->nil", R, self.G, R)
        A_x *= s[:, None, None]
        rhs = -e * s[:, None]
        A_h = self.M * s[:, None, None] if self.hi is not None else None
        A_f = np.transpose(R, (0, 2, 1)) * s[:, None, None] if self.fe is not None else None
        unit = self._unit
        hi, fe = self.hi, self.fe
        for i, k in enumerate(self.pose_keys):
            if hi is not None and fe is not None:
                f = gtsam.JacobianFactor(k, A_x[i], hi, A_h[i], fe, A_f[i], rhs[i], unit)  # type: ignore[index]
            elif hi is not None:
                f = gtsam.JacobianFactor(k, A_x[i], hi, A_h[i], rhs[i], unit)  # type: ignore[index]
            elif fe is not None:
                f = gtsam.JacobianFactor(k, A_x[i], fe, A_f[i], rhs[i], unit)  # type: ignore[index]
            else:
                f = gtsam.JacobianFactor(k, A_x[i], rhs[i], unit)
            lin.add(f)


class SplitGraph:
    """A nonlinear graph ``rest`` plus a :class:`MagnetometerBlock`, behind the
    ``linearize`` / ``error`` calls of :func:`inswind.estimators.fgo.solver.
    levenberg_marquardt.solve_levenberg_marquardt` (same system as the graph holding the
    block's factors)."""

    def __init__(self, rest: gtsam.NonlinearFactorGraph, block: MagnetometerBlock) -> None:
        self.rest = rest
        self.block = block

    def linearize(self, values: gtsam.Values) -> gtsam.GaussianFactorGraph:
        lin = self.rest.linearize(values)
        self.block.linearize_into(lin, values)
        return lin

    def error(self, values: gtsam.Values) -> float:
        return float(self.rest.error(values)) + self.block.error(values)
