"""The measurement registry and the built-in measurement factors, with adaptive noise.

A measurement factory turns one keyframe's frame into measurement records
(:class:`~inswind.estimators.fgo.records.MeasurementRecord`: a factor and how to re-make
it); factories are registered by name (:func:`register_measurement`) and the config's
``measurements`` tuple chooses which run. Built in: ``baro`` (pressure height),
``mag`` (magnetometer against the model field), ``gnss_velocity``, ``gnss_position`` and
``tracking`` (radio-theodolite angles and radar range). :class:`AdaptiveNoise` is the
running robust scale of a sensor's whitened residuals that rescales its new factors.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.fgo import factors as fac
from inswind.estimators.fgo.keys import FIELD_ERROR_KEY, HARD_IRON_KEY, MAG_AXIS_ERROR_KEY
from inswind.estimators.fgo.mag_block import MagnetometerParams
from inswind.estimators.fgo.noise import SensorNoise
from inswind.estimators.fgo.records import Keyframe, MeasurementRecord
from inswind.models import atmosphere, earth
from inswind.models.field_cache import FieldCache, field_gradient
from inswind.models.sensors import residual_suite

if TYPE_CHECKING:
    from inswind.estimators.fgo.config import FactorGraphConfig

__all__ = ["MeasurementContext", "MeasurementFactory", "MEASUREMENT_FACTORIES",
           "register_measurement", "AdaptiveNoise", "mean_magnetometer",
           "field_error_magnitude_only", "mag_axis_error_sigmas", "estimates_field_error",
           "estimates_mag_axis_error"]

FloatArray = NDArray[np.float64]


@dataclass
class MeasurementContext:
    """What a measurement factory may use (never truth)."""

    config: FactorGraphConfig
    noise: SensorNoise
    origin: fac.TangentOrigin
    keyframe: Keyframe
    frame: TelemetryFrame
    p_t_est: FloatArray
    h_meas_m: float
    p0_pa: float
    field: FieldCache
    scale: Callable[[str], float]

    @property
    def robust(self) -> fac.RobustKernel:
        return self.config.noise.robust_kernel


MeasurementFactory = Callable[[MeasurementContext], list[MeasurementRecord]]
MEASUREMENT_FACTORIES: dict[str, MeasurementFactory] = {}


def register_measurement(name: str) -> Callable[[MeasurementFactory], MeasurementFactory]:
    """Decorator: register a measurement-factor factory under ``name``."""

    def deco(fn: MeasurementFactory) -> MeasurementFactory:
        MEASUREMENT_FACTORIES[name] = fn
        return fn

    return deco


class AdaptiveNoise:
    """Running robust scale of one sensor's whitened residuals.

    ``scale = clip(1.4826 * median(|r|), lo, hi)`` over the last ``window`` residual
    components (the MAD estimate of a zero-mean Gaussian's sigma, [Huber]), 1 until
    ``min_samples`` are in. New factors of that sensor get ``sigma = scale * nominal``.
    """

    def __init__(self, window: int, min_samples: int, bounds: tuple[float, float]) -> None:
        self._r: deque[float] = deque(maxlen=window)
        self._min = min_samples
        self._lo, self._hi = bounds
        self._scale: float | None = None  # the last median, until the next add

    def add(self, whitened: FloatArray) -> None:
        for r in np.abs(np.atleast_1d(whitened)).tolist():
            if math.isfinite(r):
                self._r.append(r)
                self._scale = None

    @property
    def n(self) -> int:
        return len(self._r)

    @property
    def scale(self) -> float:
        if len(self._r) < self._min:
            return 1.0
        if self._scale is None:
            s = 1.4826 * float(np.median(np.fromiter(self._r, dtype=float)))
            self._scale = min(max(s, self._lo), self._hi)
        return self._scale


@register_measurement("baro")
def _baro_factory(ctx: MeasurementContext) -> list[MeasurementRecord]:
    kf, cfg = ctx.keyframe, ctx.config
    temp = kf.temp_k if kf.temp_k is not None and math.isfinite(kf.temp_k) else float(
        atmosphere.temperature_k(atmosphere.geopotential_from_pressure(kf.p_pa)))
    sigma = fac.pressure_height_sigma_m(
        kf.p_pa, temp, ctx.p0_pa, ctx.h_meas_m - ctx.origin.h0_m, ctx.noise.baro_sigma_pa,
        ctx.noise.baro_bias_sigma_pa, cfg.noise.baro_model_floor_m, cfg.noise.baro_model_frac)
    h_meas = ctx.h_meas_m
    origin, key, robust = ctx.origin, kf.x, cfg.noise.robust_kernel

    if cfg.graph.baro_factor == "exact":
        def make(scale: float, p_t: FloatArray) -> gtsam.NoiseModelFactor:
            return fac.make_pressure_height_factor(key, h_meas, sigma * scale, origin, robust)

        s = ctx.scale("baro")
        return [MeasurementRecord("baro", kf.index, make(s, ctx.p_t_est), np.array([sigma]),
                                  make, s)]
    def make_lin(scale: float, p_t: FloatArray) -> gtsam.NoiseModelFactor:
        return fac.make_linearised_pressure_height_factor(key, h_meas, sigma * scale,
                                                          origin, p_t, robust)[0]

    s = ctx.scale("baro")
    rec = MeasurementRecord("baro", kf.index, make_lin(s, ctx.p_t_est), np.array([sigma]),
                            make_lin, s, project=fac.linearised_pressure_height_row)
    return [rec]


def mean_magnetometer(frame: TelemetryFrame) -> tuple[FloatArray, FloatArray, int]:
    """The frame's magnetometer reading in the body frame at ``t_ns`` (T).

    Sample ``i`` of ``mag_b_ut`` is taken at the end of increment ``n - len + i``. Each
    is de-rotated to the body frame at the end of the frame with the later increments
    (``C_{b_end b_j} = (Exp(dtheta_{j+1}) ... Exp(dtheta_{n-1}))^T``; the Earth's rotation
    in 1 s, 7e-5 rad, is ignored) and averaged::

        m_mean = C_bt b_t + M b_hi,    M = mean_j C_{b_end b_j}

    Returns ``(m_mean_b_t, M, n_samples)``; a frame with one sample gives it and I.
    """
    mags = np.asarray(frame.mag_b_ut, dtype=float) * 1e-6
    if len(mags) == 1:
        return mags[-1], np.eye(3), 1
    dth = np.asarray(frame.imu.dtheta_b_rad, dtype=float)
    n = len(dth)
    first = n - len(mags)
    k = len(mags)
    # C_{b_i b_end} for i = k-1 .. 0 (I first), built backwards from the frame end; the
    # sums below add the terms in that order, as a running sum would, and the products
    # C^T m use C^T as a transposed view (the BLAS path of one C.T @ m)
    C_s = np.empty((k, 3, 3))
    C_s[0] = np.eye(3)
    C = C_s[0]
    expmap = gtsam.Rot3.Expmap
    for r, i in enumerate(range(k - 2, -1, -1), start=1):
        C = expmap(dth[first + i + 1]).matrix() @ C
        C_s[r] = C
    terms = np.matmul(C_s[1:].transpose(0, 2, 1), mags[k - 2::-1, :, None])[:, :, 0]
    acc_m = np.concatenate([mags[-1:], terms]).sum(axis=0)
    acc_M = np.ascontiguousarray(C_s.sum(axis=0).T)  # row-major, as a running sum
    return acc_m / k, acc_M / k, k


def estimates_field_error(cfg: FactorGraphConfig) -> bool:
    """Whether the graph carries the model-field error variable (``graph.
    estimate_field_error`` with the magnetometer among ``measurements``)."""
    return cfg.graph.estimate_field_error and "mag" in cfg.measurements


def field_error_magnitude_only(cfg: FactorGraphConfig, noise: SensorNoise) -> bool:
    """Whether the field-error prior is along the launch-site field only
    (:class:`FactorGraphConfig`, ``graph.estimate_field_error``).

    The 3-D prior is there to let the model field's direction stand in for the
    spin-averaged effect of the magnetometer's body-fixed scale-factor and misalignment
    errors. Where what the calibration leaves of them at the field
    (``noise.mag_axis_error_t``, from :func:`~inswind.models.sensors.residual_spec`) is
    below the model field's own uncertainty ``noise.field_model_sigma_t``, there is no such
    effect to absorb and the free direction only adds the rotation of the field that the
    magnetometer factor cannot tell from a rotation of the sonde: magnitude only. That
    holds for ``ground_calibrated`` (no axis errors) and for ``factory`` (HMC5883L: 0.2 %
    and 1 mrad, 0.11 uT at 50 uT against 0.15 uT); ``none`` (2 % gain tolerance, 1 uT)
    keeps the 3-D prior.
    """
    return noise.mag_axis_error_t < cfg.noise.field_model_sigma_t


def estimates_mag_axis_error(cfg: FactorGraphConfig) -> bool:
    """Whether the graph carries the magnetometer's body-fixed axis-error variable ``S``
    (``graph.estimate_mag_axis_error``, the magnetometer among ``measurements``, and a
    calibration other than ``ground_calibrated``, which leaves no axis errors)."""
    return (cfg.graph.estimate_mag_axis_error and cfg.calibration != "ground_calibrated"
            and "mag" in cfg.measurements)


def mag_axis_error_sigmas(cfg: FactorGraphConfig) -> FloatArray:
    """Prior 1-sigma of the Vector9 ``S`` (row-major): the magnetometer's residual
    scale-factor sigma after the calibration on the diagonal, its misalignment sigma (rad)
    off it."""
    mag = residual_suite(cfg.suite(), cfg.calibration).mag
    sig = np.full((3, 3), max(mag.misalignment_sigma_rad, 1e-6))
    np.fill_diagonal(sig, max(mag.scale_factor_sigma, 1e-6))
    return sig.reshape(9)


@register_measurement("mag")
def _mag_factory(ctx: MeasurementContext) -> list[MeasurementRecord]:
    cfg, noise, kf = ctx.config, ctx.noise, ctx.keyframe
    m_b, M, n = mean_magnetometer(ctx.frame)
    ax = MAG_AXIS_ERROR_KEY if estimates_mag_axis_error(cfg) else None
    axis_white = 0.0 if ax is not None else noise.mag_axis_error_t
    sigma = math.sqrt(noise.mag_sample_sigma_t**2 / n + axis_white**2
                      + cfg.noise.mag_disturbance_t**2)
    hi = HARD_IRON_KEY if cfg.graph.estimate_hard_iron else None
    fe = FIELD_ERROR_KEY if estimates_field_error(cfg) else None
    key, robust, field_ = kf.x, cfg.noise.robust_kernel, ctx.field
    grad = cfg.graph.mag_field_gradient
    # the last (position, field, gradient): the batch asks for params (each solver and the
    # marginals) at the position its last make used, and the gradient is 6 field lookups
    memo: list[Any] = [None, None, None]

    def field_at(p_t: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        p = tuple(float(c) for c in p_t)
        if memo[0] != p:
            memo[0], memo[1] = p, field_.b_t(p_t)
            memo[2] = field_gradient(field_, p_t) if grad else None
        return memo[1], memo[2]

    def make(scale: float, p_t: FloatArray) -> gtsam.NoiseModelFactor:
        b_t, G = field_at(p_t)
        return fac.make_magnetometer_factor(key, m_b, b_t, sigma * scale,
                                            hard_iron_key=hi, M_hi=M, field_error_key=fe,
                                            robust=robust, axis_error_key=ax,
                                            field_gradient_t=G,
                                            p0_t=p_t if grad else None)

    def params(scale: float, p_t: FloatArray) -> MagnetometerParams:
        b_t, G = field_at(p_t)
        return MagnetometerParams(key, m_b, b_t, sigma * scale, M, hi, fe, robust, G,
                                  np.asarray(p_t, dtype=float) if grad else None)

    s = ctx.scale("mag")
    p0 = np.asarray(ctx.p_t_est, dtype=float)
    return [MeasurementRecord("mag", kf.index, make(s, p0), np.full(3, sigma), make, s,
                              p_t=p0, mag_params=None if ax is not None else params)]


@register_measurement("gnss_velocity")
def _gnss_velocity_factory(ctx: MeasurementContext) -> list[MeasurementRecord]:
    g = ctx.frame.gnss
    if g is None:
        return []
    o = ctx.origin
    C = earth.C_tn(math.radians(g.lat_deg), math.radians(g.lon_deg), o.lat0_rad, o.lon0_rad)
    v_t = np.asarray(C @ np.asarray(g.v_enu_mps, dtype=float))
    sig = np.full(3, g.sigma_vel_mps)
    f = gtsam.PriorFactorVector(ctx.keyframe.v, v_t, gtsam.noiseModel.Diagonal.Sigmas(sig))
    return [MeasurementRecord("gnss_velocity", ctx.keyframe.index, f, sig)]


@register_measurement("gnss_position")
def _gnss_position_factory(ctx: MeasurementContext) -> list[MeasurementRecord]:
    g = ctx.frame.gnss
    if g is None:
        return []
    o = ctx.origin
    lat, lon = math.radians(g.lat_deg), math.radians(g.lon_deg)
    p_t = np.asarray(earth.tangent_from_geodetic(lat, lon, g.h_m, o.lat0_rad, o.lon0_rad,
                                                 o.h0_m))
    C = np.asarray(earth.C_tn(lat, lon, o.lat0_rad, o.lon0_rad))
    cov = C @ np.diag([g.sigma_h_pos_m**2, g.sigma_h_pos_m**2, g.sigma_v_pos_m**2]) @ C.T
    f = gtsam.GPSFactor(ctx.keyframe.x, p_t, gtsam.noiseModel.Gaussian.Covariance(cov))
    sig = np.sqrt(np.diag(cov))
    return [MeasurementRecord("gnss_position", ctx.keyframe.index, f, sig)]


@register_measurement("tracking")
def _tracking_factory(ctx: MeasurementContext) -> list[MeasurementRecord]:
    """Radio-theodolite angles (and radar range) from the station at the launch site.

    The range that scales the angle noise: the measured one; else the pressure height
    above the station over ``sin(el)`` (el >= 5 deg, where that is well conditioned);
    else the distance of the predicted position (:func:`fac.make_tracking_factor`).
    """
    tr = ctx.frame.tracking
    if tr is None:
        return []
    az, el = math.radians(tr.az_deg), math.radians(tr.el_deg)
    z_m = ctx.h_meas_m - ctx.origin.h0_m
    if el >= math.radians(5.0) and z_m > 0.0:
        r_est = z_m / math.sin(el)
    else:
        r_est = float(np.linalg.norm(ctx.p_t_est))
    f, U, sig = fac.make_tracking_factor(
        ctx.keyframe.x, az, el, math.radians(tr.sigma_angle_deg), r_est, tr.range_m,
        tr.sigma_range_m, ctx.config.noise.robust_kernel)
    return [MeasurementRecord("tracking", ctx.keyframe.index, f, sig, project=lambda _f: U)]
