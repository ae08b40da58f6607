"""Layer winds: average streaming wind samples over height layers and WMO pressure levels.

Both estimators (raw INS and factor graph) feed time-ordered wind samples
``(t_ns, z_m, p_pa, u_mps, v_mps, cov_uv)`` into a :class:`LayerBuilder`; it returns the
layers each sample completes as :class:`~inswind.estimators.base.LayerWind` messages.

Model
-----
Height layers. Layer ``k`` covers geopotential heights
``[z_launch + k*thickness, z_launch + (k+1)*thickness)``. The builder keeps **one** open
layer: a sample whose height lies above the open layer's top completes it (the "layer
wind" of [Ye]: the mean of the horizontal wind samples taken while the sonde crossed the
layer) and opens the layer that holds the sample. Layers jumped over without any sample
are not emitted (nothing was measured there). A sample below the open layer (a small dip
of a noisy pressure height, or a sonde pulled down by a downdraught) is counted in the
open layer; a sample more than ``descent_tolerance_m`` below the highest height seen so
far is treated as descent (after burst) and dropped: the product is the ascent profile.
Samples below ``z_launch`` count in layer 0.

Layer wind ``(u, v)`` is the plain mean of the samples (the estimators sample at a
constant rate, so this equals the time average). Its covariance is, by default, the
**average** of the sample covariances, not the average divided by ``n``: INS errors are
strongly correlated over a layer's ~60 s, so averaging does not shrink them (a
conservative choice). An estimator that knows the joint covariance of its samples passes
``layer_covariance(t_start_ns, t_end_ns) -> (2, 2)`` to replace it. If any sample of a
layer has no covariance, the layer has none (``sigma_* = None``, quality ``uncertain``).

Pressure levels. For each WMO standard level ``p_L`` below the launch pressure, the
height ``z_L`` where the sonde crossed ``p_L`` is interpolated linearly in ``ln p``
between the two samples that straddle it (hypsometric: ``z`` is linear in ``ln p`` for
an isothermal slab). The level wind averages the samples with
``|z - z_L| <= level_half_thickness_m``; it completes when a sample exceeds
``z_L + level_half_thickness_m``. Levels above the last sample are flushed at flight end
with the samples seen so far.

Speed and direction. ``speed = hypot(u, v)``, direction the meteorological
from-direction ``dir = atan2(-u, -v)`` clockwise from north in [0, 360). First-order
propagation of ``P = cov(u, v)``::

    sigma_speed^2 = J_s P J_s^T,  J_s = [u, v] / speed
    sigma_dir^2   = J_d P J_d^T,  J_d = [v, -u] / speed^2     (rad)

``sigma_dir`` is capped at 180 deg; at zero speed ``sigma_speed`` is the square root of
the largest eigenvalue of ``P`` and ``sigma_dir = 180`` deg.

Quality. ``good`` if both component sigmas are ``<= good_sigma_mps``; ``unusable`` if
either exceeds ``usable_sigma_mps`` or the estimator flags the layer (``layer_flag``,
:class:`LiveGuardConfig`); otherwise ``uncertain``.

References: [Ye] ("layer wind"); [CIMO8] ch. 13 (upper-wind averaging); standard
isobaric surfaces of the TEMP code [WMO306].
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from inswind.estimators.base import LayerKind, LayerWind, Quality
from inswind.models.balloon import FlightConfig
from inswind.models.wind import speed_dir_from_uv

__all__ = [
    "WMO_STANDARD_LEVELS_PA",
    "LayerConfig",
    "LayerBuilder",
    "LiveGuardConfig",
    "SondeAirModel",
    "sonde_air_variance",
    "boundary_layer_offset_mps",
    "launch_lag_integral_s",
    "launch_transient_variance",
    "wind_speed_direction",
    "speed_direction_sigmas",
    "quality_from_sigmas",
]

WMO_STANDARD_LEVELS_PA: tuple[float, ...] = (
    100000.0, 92500.0, 85000.0, 70000.0, 50000.0, 40000.0, 30000.0, 25000.0,
    20000.0, 15000.0, 10000.0, 7000.0, 5000.0, 3000.0, 2000.0, 1000.0,
)
"""WMO standard isobaric surfaces (Pa), [WMO306] (TEMP code, Part A and C)."""

LayerCovariance = Callable[[int, int], np.ndarray]
LayerFlag = Callable[[int, int], bool]

# Bound on the samples kept for level windows (a sonde floating for hours at 10 Hz).
_RECENT_MAX = 50_000


@dataclass(frozen=True)
class SondeAirModel:
    """How far a layer-mean sonde velocity departs from the layer-mean air (the wind).

    The balloon drifts with the air at its own height ``h + L`` (``L`` the suspension
    line; the sonde hangs below), lagging it by its drag response time ``tau``
    (:func:`inswind.models.balloon.balloon_drag_time_constant_s`): ``v_b ~ W(h + L) -
    tau w W'`` for an ascent rate ``w`` and shear ``W' = dW/dz``. ``tau = m_eff w / F``
    grows with the ascent rate: ``tau = drag_tau_s w / drag_ref_ascent_mps``
    (``drag_tau_s`` is the value at the reference rate, 1.3 s at 5 m/s). The sonde's mean
    velocity is the balloon's, so over a layer, per horizontal component::

        sonde - air = (L - tau w) W'_layer          W'_layer = (W(top) - W(bottom)) / dz

    a bias within the layer, random from layer to layer with the rms ``shear_rms_per_s``
    of ``W'_layer``. On top of it, the swing (speed rms ``s``, period
    ``2 pi sqrt(L / g0)``, angular frequency ``omega``) leaves a residual in a mean over
    ``T`` seconds; for a sinusoid of random phase its variance is ``(s / (omega T))^2
    2 sin^2(omega T / 2)`` per component, taken at its average over the period scatter,
    ``(s / (omega T))^2``, and never more than the swing's own per-component variance
    ``s^2 / 2`` (a layer of one sample holds the whole swing). Hence per component::

        var = ((L - tau(w) w) shear_rms)^2 + (s^2 / 2) min(1, 2 / (omega T)^2)

    with ``w`` and ``T`` the layer's own ascent rate (height span of its samples over their
    time span) and duration. Values: ``L`` = 30 m
    and ``s`` = 1.5 m/s (the flight model's defaults, :class:`inswind.models.balloon.
    FlightConfig`), ``tau`` 1.3 s; ``shear_rms_per_s`` = 0.015 s^-1: the rms of 300 m
    layer differences per component from the Lindenberg GRUAN RS41 1 s product
    [GRUAN-GDP-LIN] (0.009 u, 0.020 v, surface to 30 km; the UWyo significant-level
    soundings of tests/data/soundings give 0.007-0.008, smoothed by their coarse levels;
    ``tests/test_layers.py`` recomputes both). A 300 m layer at 5 m/s: sigma 0.35 m/s
    from the offset, 0.04 m/s from the swing.

    Adaptive shear: ``shear_rms_per_s`` is the prior; the layer builder updates it with
    the flight's own height layers (:class:`_ShearTracker`): each pair of consecutive
    layers whose 1-sigma is at most ``good_sigma_mps`` contributes ``d^2 - n`` per
    component (``d`` their difference over their height separation, ``n`` its noise
    variance from their covariances, floored at 0), the last ``shear_window_layers``
    pairs averaged with the prior weighted as ``shear_prior_layers`` pairs. Only a
    well-measured flight (tracking, GNSS) moves it; an INS-only flight keeps the prior.
    Biases of this estimate (stated, not corrected): differences of consecutive layer
    *means* carry less variance than the end-to-end differences that set the offset
    (about 2/3 for a random-walk profile); the noise subtraction treats the two layers'
    errors as independent, which removes too much when they are positively correlated
    (the factor graph's are); the floor at 0 pushes the other way.

    Boundary layer (``boundary_layer_m`` > 0): near the ground friction slows the wind,
    and the wind speed follows the power law ``|W|(z) ~ z^alpha`` up to the top of the
    surface boundary layer [Stull88] (sec. 9.7.5), so the shear along the wind is
    systematic, ``d|W|/dz = alpha |W| / z``, not a random draw of rms
    ``shear_rms_per_s``: at ``z`` = 150 m above the launch in a 25 m/s layer wind it is
    0.033 s^-1, twice the random prior. A layer whose mid height ``z_mid`` (above the
    launch) lies inside the boundary layer gets the offset along the wind direction
    ``W_hat``::

        b_bl = (L - tau(w) w) alpha |W| / max(z_mid, L)        (m/s, along W_hat)

    with ``|W|`` the layer's own mean wind speed (the sonde's speed over the layer; the
    sonde is carried at the balloon's faster wind ``L`` above it, so this is the
    direction of its error). ``alpha`` = 0.2 (neutral to slightly stable profile over
    land; 1/7 over open flat terrain, up to ~0.4 in a stable night-time layer) and a
    depth of 1000 m are assumptions of the right order, not a measurement of the day.
    The simulator's random wind field has the same profile
    (:class:`inswind.models.wind.RandomWindConfig`), so on simulated flights the term
    has the right size by construction; a real day's profile (a stable night, terrain,
    a low-level jet) can be steeper or flatter.

    Launch transient (``launch_transient``): the sonde is released at rest into the wind.
    The balloon accelerates to the air with its drag response time ``tau``; the launcher
    letting go over ``release_s`` delays it by ``release_s / 2`` on average (a symmetric
    release ramp), so the balloon's velocity deficit ``W - v_b`` integrates to
    ``|W| D(t)`` with the step-equivalent deficit (step at ``release_s / 2``, the same
    integral as any symmetric ramp into a first-order lag)::

        D(t) = min(t, h) + tau (1 - exp(-(t - h) / tau))  [t > h],   h = release_s / 2

    and the layer of samples ``t_a..t_b`` after release (``T = t_b - t_a``) carries the
    mean lag ``b_lag = |W| (D(t_b) - D(t_a)) / T`` (m/s, against ``W_hat``). The pivot's
    near-impulsive acceleration (``h + tau`` ~3 s against a swing period of 11 s) leaves
    the sonde behind the balloon and swinging about it, amplitude at most
    ``A = min(|W| / omega0, L)`` (the response of a pendulum to a pivot velocity step,
    bounded by the line), decaying as ``exp(-zeta omega0 t)`` (``zeta`` the swing's damping
    ratio). The layer mean of the swing velocity is the change of the sonde's offset
    from the balloon over the layer divided by ``T``; with the swing's phase at either
    end unknown (the release time is estimated, the ramp's shape is unknown) its variance
    is taken as::

        var_swing = A^2 (exp(-2 zeta omega0 t_a) + exp(-2 zeta omega0 t_b)) / (2 T^2)

    Both act along the wind. The release time is estimated from the builder's first
    sample: ``t_release = t_first - max(z_first - z_launch, 0) / drag_ref_ascent_mps``
    (the estimators feed samples from their launch detection on; the first sample's
    height above the launch, climbed at the nominal ascent rate, dates the release).
    For a 300 m layer flown from 4 s to 64 s after release in a 25 m/s wind this is
    0.08 m/s of lag and a swing sigma of 0.33 m/s; the next 60 s layer keeps 0.06 m/s of
    swing, the third 0.01 m/s.

    Together the layer covariance gets ``var I + (b_bl^2 + b_lag^2 + var_swing) W_hat
    W_hat^T``: each bias, whose size is known only to its order, counted as a 1-sigma
    error along the wind.

    Stated simplifications: the shear estimate is a running rms over a few km, not each
    layer's own; the line is taken straight below the balloon; ``L`` and ``s`` belong to
    the sounding system and must be set for it; the boundary layer has no directional
    veer (Ekman turning) and a fixed exponent; the launch transient uses the layer-mean
    wind for the surface wind the balloon is released into (larger: conservative) and a
    pendulum amplitude bound, not the nonlinear large-angle swing.
    """

    # the sounding system's defaults are the flight model's (one source for both)
    line_length_m: float = FlightConfig.line_length_m
    drag_tau_s: float = FlightConfig.drag_tau_s
    drag_ref_ascent_mps: float = FlightConfig.ascent_rate_mps
    shear_rms_per_s: float = 0.015
    swing_speed_rms_mps: float = FlightConfig.pendulum_speed_rms_mps
    shear_window_layers: int = 10
    shear_prior_layers: float = 2.0
    swing_damping_ratio: float = FlightConfig.pendulum_damping_ratio
    boundary_layer_m: float = 1000.0
    boundary_layer_exponent: float = 0.2
    launch_transient: bool = True
    release_s: float = FlightConfig.release_s

    def __post_init__(self) -> None:
        if not (self.line_length_m > 0.0 and self.drag_tau_s >= 0.0
                and self.drag_ref_ascent_mps > 0.0
                and self.shear_rms_per_s >= 0.0 and self.swing_speed_rms_mps >= 0.0
                and self.shear_window_layers >= 0 and self.shear_prior_layers > 0.0
                and 0.0 <= self.swing_damping_ratio < 1.0 and self.boundary_layer_m >= 0.0
                and self.boundary_layer_exponent >= 0.0 and self.release_s >= 0.0):
            raise ValueError("SondeAirModel: need line_length_m > 0, "
                             "shear_prior_layers > 0, swing_damping_ratio < 1 "
                             "and the rest >= 0")


class _ShearTracker:
    """Running per-component rms of the layer-to-layer wind shear (1/s), see
    :class:`SondeAirModel` (internal to :class:`LayerBuilder`)."""

    def __init__(self, model: SondeAirModel, good_sigma_mps: float) -> None:
        self._m = model
        self._good_var = good_sigma_mps**2
        self._prev: tuple[float, float, np.ndarray, float] | None = None
        self._sq: deque[float] = deque(maxlen=max(2 * model.shear_window_layers, 1))

    def update(self, u: float, v: float, P: np.ndarray, z_mid_m: float) -> None:
        """Feed one completed height layer (mean wind, its covariance, mid height)."""
        prev, self._prev = self._prev, (u, v, P, z_mid_m)
        if prev is None or self._m.shear_window_layers == 0:
            return
        u0, v0, P0, z0 = prev
        dz = z_mid_m - z0
        var = (float(P0[0, 0]), float(P0[1, 1]), float(P[0, 0]), float(P[1, 1]))
        if not (dz > 0.0 and all(math.isfinite(x) and x <= self._good_var for x in var)
                and math.isfinite(u - u0) and math.isfinite(v - v0)):
            return  # a non-finite layer must not poison the window (nor max(nan, 0))
        for i, d in ((0, u - u0), (1, v - v0)):
            self._sq.append(max((d * d - (P[i, i] + P0[i, i])) / (dz * dz), 0.0))

    @property
    def rms_per_s(self) -> float:
        w = 2.0 * self._m.shear_prior_layers  # component samples
        return math.sqrt((w * self._m.shear_rms_per_s**2 + sum(self._sq))
                         / (w + len(self._sq)))


def sonde_air_variance(model: SondeAirModel, ascent_mps: float, duration_s: float,
                       shear_rms_per_s: float | None = None) -> float:
    """Per-component variance (m^2/s^2) of layer-mean sonde minus layer-mean air
    (:class:`SondeAirModel`) for a layer flown at ``ascent_mps`` in ``duration_s`` (the
    layer builder takes both from the layer's samples), with the model's shear rms or
    ``shear_rms_per_s``."""
    T = max(float(duration_s), 1.0)
    w = abs(float(ascent_mps))
    shear = model.shear_rms_per_s if shear_rms_per_s is None else float(shear_rms_per_s)
    tau = model.drag_tau_s * w / model.drag_ref_ascent_mps
    offset = (model.line_length_m - tau * w) * shear
    omega = math.sqrt(9.80665 / model.line_length_m)
    swing_var = 0.5 * model.swing_speed_rms_mps**2 * min(1.0, 2.0 / (omega * T) ** 2)
    return offset * offset + swing_var


def _drag_tau_s(model: SondeAirModel, ascent_mps: float) -> float:
    """``tau(w) = drag_tau_s w / drag_ref_ascent_mps`` (s), :class:`SondeAirModel`."""
    return model.drag_tau_s * abs(float(ascent_mps)) / model.drag_ref_ascent_mps


def boundary_layer_offset_mps(model: SondeAirModel, speed_mps: float, ascent_mps: float,
                              z_mid_agl_m: float) -> float:
    """Sonde-minus-air offset along the wind in the surface boundary layer (m/s).

    ``(L - tau(w) w) alpha |W| / max(z_mid, L)`` for ``0 <= z_mid < boundary_layer_m``
    (``z_mid`` the layer's mid height above the launch, m), else 0
    (:class:`SondeAirModel`, power-law profile [Stull88]).
    """
    z = float(z_mid_agl_m)
    if not (model.boundary_layer_m > 0.0 and z < model.boundary_layer_m
            and math.isfinite(speed_mps)):
        return 0.0
    w = abs(float(ascent_mps))
    lever = max(model.line_length_m - _drag_tau_s(model, w) * w, 0.0)
    return lever * model.boundary_layer_exponent * abs(float(speed_mps)) / max(
        z, model.line_length_m)


def launch_lag_integral_s(t_s: float, release_s: float, tau_s: float) -> float:
    """``D(t)`` (s): the balloon's velocity deficit after release, integrated and divided
    by the wind speed, for a release ramp of ``release_s`` into a first-order drag lag
    ``tau_s`` (step-equivalent at ``release_s / 2``, :class:`SondeAirModel`)."""
    t = max(float(t_s), 0.0)
    h = 0.5 * float(release_s)
    if t <= h:
        return t
    if tau_s <= 0.0:
        return h
    return h + tau_s * (1.0 - math.exp(-(t - h) / tau_s))


def launch_transient_variance(model: SondeAirModel, speed_mps: float, ascent_mps: float,
                              t_start_s: float, t_end_s: float) -> float:
    """Variance (m^2/s^2) along the wind of a layer's mean sonde velocity from the launch
    transient: ``b_lag^2 + var_swing`` (:class:`SondeAirModel`) for samples from
    ``t_start_s`` to ``t_end_s`` after release and the layer's mean wind speed."""
    if not model.launch_transient or not math.isfinite(speed_mps):
        return 0.0
    ta, tb = max(float(t_start_s), 0.0), max(float(t_end_s), 0.0)
    T = max(tb - ta, 1.0)
    W = abs(float(speed_mps))
    w = abs(float(ascent_mps)) if ascent_mps > 0.0 else model.drag_ref_ascent_mps
    tau = _drag_tau_s(model, w)
    lag = W * (launch_lag_integral_s(tb, model.release_s, tau)
               - launch_lag_integral_s(ta, model.release_s, tau)) / T
    omega0 = math.sqrt(9.80665 / model.line_length_m)
    k = model.swing_damping_ratio * omega0
    A = min(W / omega0, model.line_length_m)
    swing = A * A * (math.exp(-2.0 * k * ta) + math.exp(-2.0 * k * tb)) / (2.0 * T * T)
    return lag * lag + swing


@dataclass(frozen=True)
class LiveGuardConfig:
    """Consistency guard of a live (fixed-lag) estimator's layers (docs/live-smoother.md).

    The flight constants (hard iron, field-model error, IMU and magnetometer axis errors,
    temperature coefficients) are constants: under the estimator's own linear-Gaussian
    model the change of their filtered estimate between an earlier time ``t_r`` and now,
    ``d = g(t) - g(t_r)``, has covariance ``P(t_r) - P(t)`` (``P``: their marginal
    covariance): a constant whose marginal no longer shrinks must not move. Each
    constant ``c`` is tested apart, ``D_c^2 = d_c^T (P_r - P + slack P_r)_c^+ d_c``
    against the chi-square quantile at ``1 - false_alarm / n_constants`` (its rank the
    degrees of freedom). A smoother that keeps folding information into a constant at
    shifting linearisation points moves it further than that. When a test fails the
    layer is flagged ``unusable`` and so is every later layer of the flight, and its
    covariance gets ``(K d)(K d)^T`` (``K = P_wg P_gg^-1``, the wind's regression on the
    constants in the same joint marginal) plus ``(inflation_floor_mps^2 + r^2) I``, with
    ``r = g0 theta (t - t_r) / 2`` the velocity error of a tilt error growing linearly to
    ``theta``, the field-error move across the model field over its magnitude (the
    magnetometer factor cannot tell a field-direction error from a tilt).

    Attributes
    ----------
    enabled : bool
        Run the test (fixed-lag factor graph with consistent covariances only).
    window_s : float
        ``t - t_r``: the test compares with the last state at least this old (s).
    slack : float
        The test allows ``cov(d) = P(t_r) - P(t) + slack P(t_r)``: the two marginals are
        taken at different linearisation points, so their difference is not exactly the
        information gained; 1 gives the conservative ``P(t_r)``.
    false_alarm : float
        Per-test probability of flagging a consistent estimate (chi-square tail).
    inflation_floor_mps : float
        1-sigma added to each component of a flagged layer (m/s), above
        ``LayerConfig.usable_sigma_mps``: a flagged wind is never published as usable.
    """

    enabled: bool = True
    window_s: float = 600.0
    slack: float = 0.1
    false_alarm: float = 1e-3
    inflation_floor_mps: float = 5.0

    def __post_init__(self) -> None:
        if not self.window_s > 0.0:
            raise ValueError("window_s must be > 0")
        if not self.slack > 0.0:
            raise ValueError("slack must be > 0")
        if not 0.0 < self.false_alarm < 1.0:
            raise ValueError("false_alarm must be in (0, 1)")
        if not self.inflation_floor_mps >= 0.0:
            raise ValueError("inflation_floor_mps must be >= 0")


@dataclass(frozen=True)
class LayerConfig:
    """Layer and level definitions (geopotential metres, Pa, m/s).

    Attributes
    ----------
    thickness_m : float
        Height-layer thickness (geopotential m).
    levels_pa : tuple of float
        Pressure levels (Pa) for the level winds.
    level_half_thickness_m : float
        A level wind averages the samples within +/- this height of the level.
    good_sigma_mps, usable_sigma_mps : float
        Quality thresholds on the 1-sigma of each wind component.
    descent_tolerance_m : float
        A sample this far below the highest height seen is treated as descent and dropped.
    level_max_span_s : float
        A pressure-level wind averages at most the last this-many seconds of samples in
        its window: a balloon floating at a level (it happens at the ceiling, measured
        on a 2-hour flight held at 10 hPa) would otherwise make the level window hold
        every sample of the float (~0.3 MB per 10 minutes per estimator).
    implausible_speed_mps : float or None
        A layer wind faster than this has diverged: no wind on Earth blows that fast (the
        strongest upper winds measured are ~110-120 m/s in jet cores, e.g. 118 m/s at
        ~250 hPa over the Washington area in February 2024, the second highest in records
        kept since the 1950s [NWS-LWX]), so its error is at least ``speed - 150`` m/s
        whatever its covariance says. Its covariance gets ``speed^2 I`` added, which puts
        any true wind below this speed inside the 95 % ellipse (``|error| <= 2 speed``,
        NEES <= 4 < 5.99), and its quality is then ``unusable`` (not hidden). None: off.
        Measured why it is needed: an uncalibrated paper-part sonde's live factor graph
        reached ~10 km/s with a reported 1-sigma of ~20 m/s (README "Results").
    sonde_air : SondeAirModel or None
        The sonde's departure from the air it is meant to measure, added to every layer's
        covariance (:func:`sonde_air_variance`, and along the wind
        :func:`boundary_layer_offset_mps` and :func:`launch_transient_variance`). None:
        the published sigma covers the sonde's own layer-mean velocity only.
    live_guard : LiveGuardConfig
        Consistency guard of the live factor graph's layers (unused by other estimators).
    """

    thickness_m: float = 300.0
    levels_pa: tuple[float, ...] = WMO_STANDARD_LEVELS_PA
    level_half_thickness_m: float = 150.0
    good_sigma_mps: float = 1.0
    usable_sigma_mps: float = 3.0
    descent_tolerance_m: float = 100.0
    level_max_span_s: float = 600.0
    implausible_speed_mps: float | None = 150.0
    sonde_air: SondeAirModel | None = field(default_factory=lambda: SondeAirModel())
    live_guard: LiveGuardConfig = field(default_factory=LiveGuardConfig)

    def __post_init__(self) -> None:
        if not self.thickness_m > 0.0:
            raise ValueError("thickness_m must be > 0")
        if not self.level_half_thickness_m > 0.0:
            raise ValueError("level_half_thickness_m must be > 0")
        if not 0.0 < self.good_sigma_mps <= self.usable_sigma_mps:
            raise ValueError("need 0 < good_sigma_mps <= usable_sigma_mps")
        if not self.descent_tolerance_m > 0.0:
            raise ValueError("descent_tolerance_m must be > 0")
        if not self.level_max_span_s > 0.0:
            raise ValueError("level_max_span_s must be > 0")
        if self.implausible_speed_mps is not None and not self.implausible_speed_mps > 0.0:
            raise ValueError("implausible_speed_mps must be > 0 or None")


# --- Pure helpers -----------------------------------------------------------------------
def wind_speed_direction(u_mps: float, v_mps: float) -> tuple[float, float]:
    """Speed (m/s) and meteorological from-direction (deg clockwise from north, [0, 360)).

    A scalar front for :func:`inswind.models.wind.speed_dir_from_uv` (the one
    implementation of the convention): a wind towards the west (``u < 0``) blows from
    90 deg; calm gives direction 0.
    """
    speed, direction = speed_dir_from_uv(u_mps, v_mps)
    return float(speed), float(direction)


def speed_direction_sigmas(u_mps: float, v_mps: float, cov_uv: np.ndarray) -> tuple[float, float]:
    """First-order 1-sigma of speed (m/s) and direction (deg, capped at 180).

    ``sigma_s^2 = J_s P J_s^T`` with ``J_s = [u, v]/s``; ``sigma_d^2 = J_d P J_d^T`` with
    ``J_d = [v, -u]/s^2`` (rad). At ``s = 0``: ``sigma_s = sqrt(lambda_max(P))``,
    ``sigma_d = 180``.
    """
    P = np.asarray(cov_uv, dtype=np.float64).reshape(2, 2)
    s = math.hypot(u_mps, v_mps)
    if s == 0.0:
        return math.sqrt(max(float(np.linalg.eigvalsh(P)[-1]), 0.0)), 180.0
    js = (u_mps / s, v_mps / s)
    jd = (v_mps / s**2, -u_mps / s**2)

    def quad(j: tuple[float, float]) -> float:
        return j[0] * j[0] * P[0, 0] + 2.0 * j[0] * j[1] * P[0, 1] + j[1] * j[1] * P[1, 1]

    sigma_s = math.sqrt(max(quad(js), 0.0))
    sigma_d = min(math.degrees(math.sqrt(max(quad(jd), 0.0))), 180.0)
    return sigma_s, sigma_d


def quality_from_sigmas(
    sigma_u_mps: float | None, sigma_v_mps: float | None, config: LayerConfig
) -> Quality:
    """``good`` / ``uncertain`` / ``unusable`` from the component sigmas (see module doc)."""
    if sigma_u_mps is None or sigma_v_mps is None:
        return "uncertain"
    worst = max(sigma_u_mps, sigma_v_mps)
    if not math.isfinite(worst) or worst > config.usable_sigma_mps:
        return "unusable"
    if worst <= config.good_sigma_mps:
        return "good"
    return "uncertain"


# --- Accumulators -------------------------------------------------------------------------
@dataclass
class _Acc:
    """Running sums of one layer's samples (internal)."""

    n: int = 0
    su: float = 0.0
    sv: float = 0.0
    scov: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    cov_missing: bool = False
    t_first_ns: int = 0
    t_last_ns: int = 0
    p_first_pa: float = math.nan
    p_last_pa: float = math.nan
    z_min_m: float = math.inf
    z_max_m: float = -math.inf

    def add(self, t_ns: int, p_pa: float, u: float, v: float, cov: np.ndarray | None,
            z_m: float = math.nan) -> None:
        if self.n == 0:
            self.t_first_ns = t_ns
            self.p_first_pa = p_pa
        if math.isfinite(z_m):
            self.z_min_m = min(self.z_min_m, z_m)
            self.z_max_m = max(self.z_max_m, z_m)
        self.n += 1
        self.su += u
        self.sv += v
        if cov is None:
            self.cov_missing = True
        else:
            self.scov += cov
        self.t_last_ns = t_ns
        self.p_last_pa = p_pa


@dataclass
class _Sample:
    t_ns: int
    z_m: float
    p_pa: float
    u: float
    v: float
    cov: np.ndarray | None


def _interp_lnp(z_a: float, p_a: float, z_b: float, p_b: float, z: float) -> float:
    """Pressure at height ``z`` interpolated linearly in ``ln p`` between two samples."""
    if z_b == z_a:
        return p_b
    w = (z - z_a) / (z_b - z_a)
    return math.exp(math.log(p_a) + w * (math.log(p_b) - math.log(p_a)))


class LayerBuilder:
    """Streaming height-layer and pressure-level winds for one flight and one estimator.

    Parameters
    ----------
    estimator : str
        Estimator name written into every ``LayerWind``.
    config : LayerConfig
        Layer definitions and quality thresholds.
    z_launch_m : float
        Geopotential height of the launch (m); layer 0 starts here.
    layer_covariance : callable, optional
        ``(t_start_ns, t_end_ns) -> (2, 2)`` covariance of the layer-mean ``(u, v)``;
        replaces the default average of the sample covariances.
    layer_flag : callable, optional
        ``(t_start_ns, t_end_ns) -> bool``, asked after ``layer_covariance``: True marks
        the layer ``unusable`` whatever its sigmas (an estimator's consistency test failed,
        :class:`LiveGuardConfig`).
    """

    def __init__(
        self,
        estimator: str,
        config: LayerConfig,
        z_launch_m: float,
        layer_covariance: LayerCovariance | None = None,
        layer_flag: LayerFlag | None = None,
    ) -> None:
        self._name = estimator
        self._cfg = config
        self._z0 = float(z_launch_m)
        self._layer_cov = layer_covariance
        self._layer_flag = layer_flag
        self._layers: list[LayerWind] = []
        self._levels: list[LayerWind] = []
        self._shear = (None if config.sonde_air is None
                       else _ShearTracker(config.sonde_air, config.good_sigma_mps))
        self._t_release_ns: int | None = None  # estimated from the first sample
        # height layers
        self._k_open = 0
        self._acc = _Acc()
        self._p_bottom_open = math.nan  # pressure at the open layer's bottom boundary
        self._prev: _Sample | None = None
        self._z_max = -math.inf
        self.n_samples = 0
        self.n_dropped = 0
        # pressure levels: crossing heights found, pending completion
        self._levels_todo: list[tuple[int, float]] = sorted(
            enumerate(config.levels_pa), key=lambda ip: -ip[1]
        )
        self._levels_open: list[tuple[int, float, float]] = []  # (index, p_L, z_L)
        self._recent: deque[_Sample] = deque(maxlen=_RECENT_MAX)
        self._finished = False

    # -- public ------------------------------------------------------------------------
    @property
    def z_launch_m(self) -> float:
        """Bottom of layer 0 (geopotential m)."""
        return self._z0

    @property
    def layers(self) -> list[LayerWind]:
        """Completed height layers, bottom first (a copy)."""
        return list(self._layers)

    @property
    def levels(self) -> list[LayerWind]:
        """Completed pressure-level winds, highest pressure first (a copy)."""
        return list(self._levels)

    def add(
        self,
        t_ns: int,
        z_m: float,
        p_pa: float,
        u_mps: float,
        v_mps: float,
        cov_uv: np.ndarray | None,
    ) -> list[LayerWind]:
        """Add one wind sample; return the layers and levels it completed.

        Parameters
        ----------
        t_ns : int
            Sample time (ns, non-decreasing).
        z_m : float
            Geopotential height from pressure (m).
        p_pa : float
            Pressure (Pa).
        u_mps, v_mps : float
            Wind towards east and north (m/s).
        cov_uv : ndarray (2, 2) or None
            Covariance of ``(u, v)`` (m^2/s^2).
        """
        if self._finished:
            raise RuntimeError("LayerBuilder.add after flush")
        z = float(z_m)
        p = float(p_pa)
        if not (math.isfinite(z) and math.isfinite(p) and p > 0.0):
            self.n_dropped += 1
            return []
        if z < self._z_max - self._cfg.descent_tolerance_m:
            self.n_dropped += 1
            return []
        cov = None if cov_uv is None else np.asarray(cov_uv, dtype=np.float64).reshape(2, 2)
        s = _Sample(int(t_ns), z, p, float(u_mps), float(v_mps), cov)
        if self._t_release_ns is None and self._cfg.sonde_air is not None:
            climb_s = max(z - self._z0, 0.0) / self._cfg.sonde_air.drag_ref_ascent_mps
            self._t_release_ns = s.t_ns - int(round(climb_s * 1e9))
        out: list[LayerWind] = []
        out += self._add_height(s)
        out += self._add_levels(s)
        self._prev = s
        self._z_max = max(self._z_max, z)
        self.n_samples += 1
        return out

    def flush(self) -> list[LayerWind]:
        """Close the open layer and the crossed-but-incomplete levels (flight end)."""
        if self._finished:
            return []
        self._finished = True
        out: list[LayerWind] = []
        if self._acc.n > 0:
            k = self._k_open
            out.append(self._emit_height(k, self._acc, self._p_bottom_open, self._acc.p_last_pa))
        for idx, p_level, z_level in self._levels_open:
            lw = self._emit_level(idx, p_level, z_level)
            if lw is not None:
                out.append(lw)
        self._levels_open = []
        self._recent.clear()
        return out

    # -- height layers -------------------------------------------------------------------
    def _bounds(self, k: int) -> tuple[float, float]:
        th = self._cfg.thickness_m
        return self._z0 + k * th, self._z0 + (k + 1) * th

    def _add_height(self, s: _Sample) -> list[LayerWind]:
        out: list[LayerWind] = []
        k = max(0, math.floor((s.z_m - self._z0) / self._cfg.thickness_m))
        if self.n_samples == 0:
            self._k_open = k
            self._p_bottom_open = s.p_pa if k == 0 else math.nan
        elif k > self._k_open:
            _, top = self._bounds(self._k_open)
            prev = self._prev
            assert prev is not None
            p_top = _interp_lnp(prev.z_m, prev.p_pa, s.z_m, s.p_pa, top)
            if self._acc.n > 0:
                out.append(self._emit_height(self._k_open, self._acc, self._p_bottom_open, p_top))
            bottom_new, _ = self._bounds(k)
            self._k_open = k
            self._acc = _Acc()
            self._p_bottom_open = _interp_lnp(prev.z_m, prev.p_pa, s.z_m, s.p_pa, bottom_new)
        self._acc.add(s.t_ns, s.p_pa, s.u, s.v, s.cov, s.z_m)
        return out

    def _emit_height(self, k: int, acc: _Acc, p_bottom: float, p_top: float) -> LayerWind:
        bottom, top = self._bounds(k)
        if not math.isfinite(p_bottom):
            p_bottom = acc.p_first_pa
        self._layers.append(self._make("height", k, bottom, top, p_bottom, p_top, acc, None))
        return self._layers[-1]

    # -- pressure levels -----------------------------------------------------------------
    def _add_levels(self, s: _Sample) -> list[LayerWind]:
        half = self._cfg.level_half_thickness_m
        out: list[LayerWind] = []
        self._recent.append(s)
        prev = self._prev
        # find crossings of the next levels
        while self._levels_todo:
            idx, p_level = self._levels_todo[0]
            if prev is None:
                if s.p_pa < p_level:  # launched above this level: never measured
                    self._levels_todo.pop(0)
                    continue
                break
            if s.p_pa <= p_level:
                if prev.p_pa >= p_level and prev.p_pa != s.p_pa:
                    w = (math.log(p_level) - math.log(prev.p_pa)) / (
                        math.log(s.p_pa) - math.log(prev.p_pa)
                    )
                    z_level = prev.z_m + w * (s.z_m - prev.z_m)
                else:
                    z_level = s.z_m
                self._levels_todo.pop(0)
                self._levels_open.append((idx, p_level, z_level))
                continue
            break
        # complete levels whose window this sample left
        still: list[tuple[int, float, float]] = []
        for idx, p_level, z_level in self._levels_open:
            if s.z_m > z_level + half:
                lw = self._emit_level(idx, p_level, z_level)
                if lw is not None:
                    out.append(lw)
            else:
                still.append((idx, p_level, z_level))
        self._levels_open = still
        # keep only samples that can still fall in a level window
        z_keep = max(self._z_max, s.z_m) - 2.0 * half - self._cfg.descent_tolerance_m
        t_keep = s.t_ns - int(self._cfg.level_max_span_s * 1e9)
        while self._recent and (self._recent[0].z_m < z_keep or self._recent[0].t_ns < t_keep):
            self._recent.popleft()
        return out

    def _emit_level(self, idx: int, p_level: float, z_level: float) -> LayerWind | None:
        half = self._cfg.level_half_thickness_m
        acc = _Acc()
        p_hi = -math.inf
        p_lo = math.inf
        for r in self._recent:
            if abs(r.z_m - z_level) <= half:
                acc.add(r.t_ns, r.p_pa, r.u, r.v, r.cov, r.z_m)
                p_hi = max(p_hi, r.p_pa)
                p_lo = min(p_lo, r.p_pa)
        if acc.n == 0:
            return None
        lw = self._make(
            "pressure", idx, z_level - half, z_level + half, p_hi, p_lo, acc, p_level
        )
        self._levels.append(lw)
        return lw

    # -- message -------------------------------------------------------------------------
    def _along_wind_variance(self, sa: SondeAirModel, u: float, v: float, w: float,
                             acc: _Acc) -> np.ndarray:
        """Boundary-layer offset and launch transient, ``(b_bl^2 + b_lag^2 + var_swing)
        W_hat W_hat^T`` (:class:`SondeAirModel`)."""
        speed = math.hypot(u, v)
        if not (math.isfinite(speed) and speed > 0.0):
            return np.zeros((2, 2))
        z_mid = 0.5 * (acc.z_min_m + acc.z_max_m) - self._z0
        var = boundary_layer_offset_mps(sa, speed, w, z_mid) ** 2
        if self._t_release_ns is not None:
            var += launch_transient_variance(
                sa, speed, w, (acc.t_first_ns - self._t_release_ns) / 1e9,
                (acc.t_last_ns - self._t_release_ns) / 1e9)
        e = np.array([u, v]) / speed
        return var * np.outer(e, e)

    def _make(
        self,
        kind: LayerKind,
        index: int,
        z_bottom: float,
        z_top: float,
        p_bottom: float,
        p_top: float,
        acc: _Acc,
        p_level: float | None,
    ) -> LayerWind:
        u = acc.su / acc.n
        v = acc.sv / acc.n
        speed, direction = wind_speed_direction(u, v)
        P: np.ndarray | None
        if self._layer_cov is not None:
            P = np.asarray(self._layer_cov(acc.t_first_ns, acc.t_last_ns), dtype=np.float64)
            P = P.reshape(2, 2)
        elif acc.cov_missing:
            P = None
        else:
            P = acc.scov / acc.n
        sa = self._cfg.sonde_air
        if P is not None and sa is not None and self._shear is not None:
            if kind == "height":
                self._shear.update(u, v, P, 0.5 * (z_bottom + z_top))
            T = (acc.t_last_ns - acc.t_first_ns) / 1e9
            w = (acc.z_max_m - acc.z_min_m) / T if T > 0.0 and acc.z_max_m >= acc.z_min_m \
                else 0.0
            P = P + sonde_air_variance(sa, w, T, self._shear.rms_per_s) * np.eye(2)
            P = P + self._along_wind_variance(sa, u, v, w, acc)
        limit = self._cfg.implausible_speed_mps
        if P is not None and limit is not None and speed > limit:
            P = P + speed * speed * np.eye(2)  # diverged: see LayerConfig
        if P is None:
            su = sv = ss = sd = None
        else:
            su = math.sqrt(max(float(P[0, 0]), 0.0))
            sv = math.sqrt(max(float(P[1, 1]), 0.0))
            ss, sd = speed_direction_sigmas(u, v, P)
        quality = quality_from_sigmas(su, sv, self._cfg)
        if self._layer_flag is not None and self._layer_flag(acc.t_first_ns, acc.t_last_ns):
            quality = "unusable"
        return LayerWind(
            estimator=self._name,
            kind=kind,
            index=int(index),
            z_bottom_m=float(z_bottom),
            z_top_m=float(z_top),
            p_bottom_pa=float(p_bottom),
            p_top_pa=float(p_top),
            t_start_ns=int(acc.t_first_ns),
            t_end_ns=int(acc.t_last_ns),
            n_samples=int(acc.n),
            u_mps=float(u),
            v_mps=float(v),
            speed_mps=float(speed),
            dir_deg=float(direction),
            sigma_u_mps=su,
            sigma_v_mps=sv,
            sigma_speed_mps=ss,
            sigma_dir_deg=sd,
            quality=quality,
            p_level_pa=None if p_level is None else float(p_level),
        )
