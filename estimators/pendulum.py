"""Pendulum-corrected winds at 1 s: the balloon's velocity from the sonde's, the gyros and the line.

The sonde hangs on a line of length ``L`` below the balloon; the balloon, not the sonde,
follows the air. With ``u_n`` the unit vector along the segment the sonde hangs from
(from the sonde up), the sonde sits at ``r_s = r_b - L u_n`` and so ([CIMO8] Part I
ch. 13 on pendulum motion; rigid-body kinematics, [Groves] eq. 2.111)::

    v_balloon_n = v_sonde_n + L du_n/dt,   du_n/dt = C_nb (omega_nb_b x u_b)        (1)

where ``u_b`` is the line direction in the body frame (constant: the sonde is rigidly
attached to its line's end) and ``omega_nb_b`` the body rate relative to the local level
frame. This module estimates each term from the telemetry only:

* ``omega_nb_b``: the gyro increments minus a running body-frame mean (exponential,
  time constant ``rate_mean_tau_s``, started from the static pre-launch bias). In the
  body frame the swing's angular velocity has (almost) no mean: it is a horizontal
  oscillation seen from a spinning body; a gyro bias, its drift, the misalignment times
  the spin and the Earth rate are constant or slow there. The spin itself is about
  ``u_b`` and drops out of (1). The price is the swing's own small mean body rate
  (option ``remove_rate_mean``).
* ``C_nb``: an explicit complementary filter [Mahony2008] on the gyro increments, whose
  tilt follows the specific-force direction towards the local vertical with time constant
  ``attitude_tau_s`` and whose heading follows the magnetometer's horizontal direction
  towards the model field (WMM at the station, [WMM2025]) with ``heading_tau_s``, with
  an integral (gyro-bias) term; initialised by the static coarse alignment before launch.
  The swing tilts the line by a few degrees at the pendulum period, much faster than
  ``attitude_tau_s``, so the specific-force reference averages it out; the spin turns
  body-fixed magnetometer errors into a heading error at the spin period, which
  ``heading_tau_s`` averages out.
* ``u_b``: the direction of the running body-frame mean of the specific force after
  launch (a plain mean over the first ``line_axis_tau_s``, exponential after). The only
  non-gravitational force on a sonde hanging in still air is the line's tension, along
  ``u_b``; the forcing by the balloon's wake and the sonde's own drag is horizontal and
  rotates in the spinning body frame, so it averages out. This keeps (1) right when the
  sonde's axis is a few degrees off its line (an off-centre suspension point): ``u_b``
  is not assumed to be the body z axis (option ``estimate_line_axis``).
* The heading that rotates the body-frame swing into ENU: what the attitude filter
  gives, rotated by ``arg g`` of a sliding fit of the predicted swing onto the swing the
  velocity source itself shows (:class:`SwingGainFit`, option
  ``calibrate_from_velocity``). Wind structure at the pendulum's own frequency drives
  the swing resonantly and leaks into that fit (docs/pendulum.md measures the cost).
* ``L``: the line length the ground station tied (configuration, not estimated). On a
  flexible line (a knot or the line's mass bending it) (1) holds for the lower segment
  only; using the whole length for it is right for the slow mode of the line, in which
  both segments swing together, and wrong for the faster bending mode: the residual is
  reported on simulated flexible lines (docs/pendulum.md). Option ``swing_lowpass_hz``
  (``pendulum_gnss``) low-passes the predicted swing to remove the bending mode's share.

From the balloon to the air (``pendulum_gnss``, option ``balloon_lag_tau_s``): the
balloon follows the air through its linearised drag, ``dv_b/dt = (W - v_b) / tau`` with
``tau = m_eff V / F`` (effective mass, ascent rate, free lift;
:func:`inswind.models.balloon.balloon_drag_time_constant_s`), which at 5 m/s halves the
power of 41 m wind structure. The 1-s series ``v_b`` is passed through a zero-phase
low-passed inverse of that lag, ``W = f * (v_b + tau dv_b/dt)`` (:func:`lag_inverse_taps`,
cut-off ``lag_lowpass_hz``, published ``lag_half_s`` late, :class:`LagInverter`). The
low-pass bounds the receiver noise that the derivative would amplify: at 0.2 Hz the white
noise comes out at 0.81 of its input, the swing-model error (at the pendulum frequency)
at 1.25.

Two velocity sources:

``PendulumGnssEstimator`` (``pendulum_gnss``)
    ``v_sonde_n`` is the GNSS receiver's velocity at the frame's time; the swing term is
    evaluated at the same instant (the rate extrapolated half an increment from the last
    two increments, second order). Height of the published wind: the balloon's, the GNSS
    height plus ``L u_n,U``.
``PendulumInsEstimator`` (``pendulum_ins``)
    ``v_sonde_n`` is the frame-mean velocity of an INS-only strapdown mechanization
    (:class:`~inswind.estimators.strapdown.Strapdown`, coarse alignment and static gyro
    bias before launch, as the raw INS does); the swing term is averaged over the same
    increments. Its height is the pressure height plus ``L``. The INS's own velocity
    drift is not corrected: that is the raw INS's error budget, not the swing's.

Uncertainty of each 1-s wind (per component, independent)::

    sigma^2 = sigma_v^2 + (L sigma_rate)^2 + (rel^2 + sigma_psi^2) |v_swing|^2 / 2
              + sigma_air^2

and, through the lag inversion, ``sum_j a_j^2 sigma_v,j^2 + |G(f_swing)|^2 sigma_swing^2
+ sigma_air^2`` (:class:`LagInverter`; ``sigma_swing^2`` the two swing terms above)

with ``sigma_v`` the velocity source's (the receiver's reported velocity accuracy, or
``ins_velocity_sigma_mps``), ``sigma_rate`` the gyro noise over one increment
(``rate_sigma_rps``), ``rel`` the relative error of the line model
(``line_model_rel_sigma``: a flexible line, the axis estimate), ``sigma_psi`` the heading
error (rad) and ``sigma_air`` the published wind's departure from the air
(``balloon_air_sigma_mps``: the balloon's drag lag behind small-scale wind, or, after the
inversion, the structure above its cut-off and the lag model's own error). These are stated,
configurable assumptions; docs/pendulum.md reports how they cover the simulated errors.

Simplifications (each written here, none flatters the estimate): the IMU is at the line's
end (lever arm of centimetres ignored); the line is straight and of the configured
length from release on (no unwinder paying it out); the GNSS antenna is at the IMU; the
balloon's response to the air is the linearised first-order drag with the configured
``tau`` (no wake-induced motion of its own, no pull of the line's tension; the cost of a
``tau`` off by 25 % is measured in docs/pendulum.md).

References: [CIMO8]; [Groves]; [Mahony2008]; [WMM2025]; [Faber2023] (the operational
low-pass this replaces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np
from numpy.typing import NDArray

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.base import FlightProfile, LayerWind
from inswind.estimators.heights import FrameHeight
from inswind.estimators.launch import LaunchConfig, LaunchDetector
from inswind.estimators.layers import (
    LayerConfig,
    quality_from_sigmas,
    speed_direction_sigmas,
    wind_speed_direction,
)
from inswind.estimators.strapdown import Strapdown, coarse_alignment, static_gyro_bias
from inswind.models import earth, geomagnetic
from inswind.models.balloon import DEFAULT_DRAG_TAU_S

__all__ = [
    "PendulumConfig",
    "BalloonWind",
    "SwingTracker",
    "SwingGainFit",
    "PendulumGnssEstimator",
    "PendulumInsEstimator",
    "centred_moving_average",
    "swing_lowpass_taps",
    "lag_inverse_taps",
    "taps_response",
    "LagInverter",
    "resolution_from_gains",
]

FloatArray = NDArray[np.float64]
_NS = 1_000_000_000


@dataclass(frozen=True)
class PendulumConfig:
    """Line geometry, filter time constants and error assumptions of the swing correction.

    Attributes
    ----------
    line_length_m : float
        Suspension line length L (m), as rigged (balloon to sonde).
    attitude_tau_s : float
        Time constant (s) with which the attitude filter's tilt follows the specific-force
        reference.
    heading_tau_s : float
        Time constant (s) with which its heading follows the magnetometer. Long, so that
        body-fixed magnetometer errors (hard and soft iron), which the spin turns into a
        heading error oscillating at the spin period, average out.
    gyro_bias_tau_s : float
        Time constant (s) of the filter's integral (gyro-bias) term; the bias starts from
        the static pre-launch estimate.
    calibrate_from_velocity : bool
        Fit, in a sliding exponential window, the complex gain ``g`` (a rotation about
        the vertical and a scale) that maps the predicted swing onto the swing seen in the
        velocity source (both high-passed), and publish ``v + g s_pred``. It absorbs the
        attitude filter's heading error and, to first order, a line that is not the
        rigid line of length L. Off: ``g = 1``.
    calibration_tau_s : float
        Time constant (s) of that fit's window.
    calibrate_scale : bool
        Keep the fitted scale ``|g|``; off, only the rotation ``arg g`` is used.
    highpass_tau_s : float
        Time constant (s) of the high-pass (minus an exponential mean) applied to both
        series before the fit.
    swing_lowpass_hz : float
        ``pendulum_gnss`` only: low-pass the predicted swing (at the 10 Hz increments)
        with a zero-phase windowed-sinc filter of this cut-off (Hz) before it is removed;
        0 (default) off. For a flexible line: its bending mode (2-3 s) turns the sonde's
        segment without moving the sonde as a rigid line would; the swing itself (11-16 s)
        passes. The cost: above the cut-off the correction no longer adds back the
        balloon motion the sonde does not follow, so wind structure with periods below
        ``1/swing_lowpass_hz`` is lost, and the winds are published
        ``swing_lowpass_half_s`` late.
    swing_lowpass_half_s : float
        Half-length (s) of that filter's (Blackman) window.
    balloon_lag_tau_s : float
        ``pendulum_gnss`` only: the balloon's horizontal drag response time ``tau`` (s);
        0 turns the step off. The swing-corrected series (the balloon's velocity) is
        passed through :func:`lag_inverse_taps`, a zero-phase low-pass of the inverse of
        the first-order drag lag ``dv_b/dt = (W - v_b) / tau``, so that the published
        wind is the air's, ``W = v_b + tau dv_b/dt``, up to ``lag_lowpass_hz``, published
        ``lag_half_s`` late. ``tau`` is the rig's:
        :func:`inswind.models.balloon.balloon_drag_time_constant_s` of its balloon mass,
        payload, free lift and ascent rate; the default is the standard rig's (200 g
        balloon, 0.12 kg payload, 0.3 kg free lift, 5 m/s: 1.32 s).
    lag_lowpass_hz : float
        Cut-off (Hz) of that filter's windowed-sinc low-pass: it bounds the receiver
        noise that the derivative amplifies, and sets the shortest resolved period.
    lag_half_s : float
        Half-length (s) of that filter's (Blackman) window, and the publication delay.
    line_axis_tau_s : float
        Time constant (s) of the body-frame mean of the specific force giving ``u_b``.
    estimate_line_axis : bool
        Estimate ``u_b`` from the specific force (default); off, ``u_b`` is the body z axis
        (exact only for a sonde hanging with its axis along the line).
    rate_mean_tau_s : float
        Time constant (s) of the body-frame mean rate removed from the gyros.
    remove_rate_mean : bool
        Remove that running mean (default): robust to every body-fixed gyro error (bias
        drift, misalignment times the spin) at the cost of the swing's own small mean
        body rate (the spin about the vertical seen from a tilted body, ~2e-3 rad/s, or
        0.04-0.06 m/s on 30 m). Off: remove the attitude filter's gyro-bias estimate only.
    rate_sigma_rps : float
        1-sigma gyro rate noise over one increment (rad/s) for the uncertainty.
    heading_sigma_rad : float
        1-sigma heading error of the attitude filter (rad) for the uncertainty.
    line_model_rel_sigma : float
        Relative error of the swing term from the line model (flexible line, axis).
    balloon_air_sigma_mps : float
        1-sigma difference of the balloon's velocity from the air's at 1 s (m/s).
    ins_velocity_sigma_mps : float
        1-sigma of the INS-only velocity per component (m/s), for ``pendulum_ins``.
    launch : LaunchConfig
        Launch detection from the pressure height.
    layer : LayerConfig
        Supplies the good / usable sigma thresholds of the published quality.
    """

    line_length_m: float = 30.0
    attitude_tau_s: float = 30.0
    heading_tau_s: float = 100.0
    gyro_bias_tau_s: float = 300.0
    calibrate_from_velocity: bool = True
    calibration_tau_s: float = 60.0
    calibrate_scale: bool = False
    highpass_tau_s: float = 30.0
    swing_lowpass_hz: float = 0.0
    swing_lowpass_half_s: float = 15.0
    balloon_lag_tau_s: float = DEFAULT_DRAG_TAU_S
    lag_lowpass_hz: float = 0.2
    lag_half_s: float = 15.0
    line_axis_tau_s: float = 120.0
    estimate_line_axis: bool = True
    rate_mean_tau_s: float = 120.0
    remove_rate_mean: bool = True
    rate_sigma_rps: float = 2e-3
    heading_sigma_rad: float = math.radians(3.0)
    line_model_rel_sigma: float = 0.1
    balloon_air_sigma_mps: float = 0.1
    ins_velocity_sigma_mps: float = 1.0
    launch: LaunchConfig = field(default_factory=LaunchConfig)
    layer: LayerConfig = field(default_factory=LayerConfig)

    def __post_init__(self) -> None:
        pos = (self.line_length_m, self.attitude_tau_s, self.line_axis_tau_s,
               self.rate_mean_tau_s, self.heading_tau_s, self.gyro_bias_tau_s,
               self.calibration_tau_s, self.highpass_tau_s)
        if not all(math.isfinite(x) and x > 0.0 for x in pos):
            raise ValueError("line length and time constants must be positive")
        nonneg = (self.rate_sigma_rps, self.heading_sigma_rad, self.line_model_rel_sigma,
                  self.balloon_air_sigma_mps, self.ins_velocity_sigma_mps)
        if not all(math.isfinite(x) and x >= 0.0 for x in nonneg):
            raise ValueError("sigmas must be finite and >= 0")
        if not (math.isfinite(self.swing_lowpass_hz) and self.swing_lowpass_hz >= 0.0
                and self.swing_lowpass_half_s >= 1.0):
            raise ValueError("swing_lowpass_hz >= 0 and swing_lowpass_half_s >= 1 s")
        if not (math.isfinite(self.balloon_lag_tau_s) and self.balloon_lag_tau_s >= 0.0
                and math.isfinite(self.lag_lowpass_hz) and 0.0 < self.lag_lowpass_hz < 0.5
                and math.isfinite(self.lag_half_s) and self.lag_half_s >= 2.0):
            raise ValueError("balloon_lag_tau_s >= 0, 0 < lag_lowpass_hz < 0.5 Hz "
                             "(the 1-s series' Nyquist) and lag_half_s >= 2 s")


@dataclass(frozen=True)
class BalloonWind:
    """One 1-s pendulum-corrected wind: the balloon's horizontal velocity (the air's).

    ``h_m``: the balloon's height (m; GNSS ellipsoidal height for ``pendulum_gnss``,
    geopotential pressure height for ``pendulum_ins``). ``swing_*``: the removed swing
    velocity of the sonde relative to the balloon (ENU, m/s). ``sonde_*``: the velocity
    source's horizontal velocity (m/s).
    """

    t_ns: int
    h_m: float
    u_mps: float
    v_mps: float
    sigma_u_mps: float
    sigma_v_mps: float
    swing_e_mps: float
    swing_n_mps: float
    sonde_u_mps: float
    sonde_v_mps: float


def _rodrigues(phi: FloatArray) -> FloatArray:
    """Rotation matrix of a small rotation vector (Rodrigues' formula, rad)."""
    a = math.sqrt(float(phi @ phi))
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if a < 1e-8:
        return np.eye(3) + K + 0.5 * (K @ K)
    return np.eye(3) + (math.sin(a) / a) * K + ((1.0 - math.cos(a)) / (a * a)) * (K @ K)


def _unit(x: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(x))
    return x / n if n > 0.0 else x


class SwingTracker:
    """Attitude, line axis and swing velocity from the IMU and magnetometer increments.

    Feed every frame with :meth:`push` (after :meth:`align` once, on the static data
    before launch). After each frame: :attr:`swing_end_n` (ENU swing velocity ``L du/dt``
    at the frame's time), :attr:`swing_mean_n` (its mean over the frame's increments),
    :attr:`C_nb`, :attr:`u_b`, :attr:`swing_sigma_mps`.
    """

    def __init__(self, config: PendulumConfig) -> None:
        self.config = config
        self.C_nb = np.eye(3)
        self._b_n_unit = np.array([0.0, 1.0, 0.0])
        self._lat = 0.0
        self._f_mean_b = np.array([0.0, 0.0, 9.8])
        self.u_b = np.array([0.0, 0.0, 1.0])
        self._w_mean_b: FloatArray | None = None
        self._w_prev_b: FloatArray | None = None
        self.swing_end_n = np.zeros(3)
        self.swing_mean_n = np.zeros(3)
        self.in_flight = False
        self.gyro_bias_b = np.zeros(3)
        self._n_axis = 0
        self.keep_increments = False  # keep the per-increment swing (for a delayed filter)
        self.inc_swing: list[FloatArray] = []   # per-increment swing L du/dt (ENU), in flight

    def align(self, f_b_mean: FloatArray, m_b_mean: FloatArray, lat_rad: float,
              lon_rad: float, h_m: float, t_ns: int,
              w_b_mean: FloatArray | None = None) -> FloatArray:
        """Static coarse alignment; returns ``C_nb``. Field and declination from WMM.

        ``w_b_mean``: the mean gyro rate over the same static window (rad/s), for the
        starting gyro bias (mean rate minus the Earth rate).
        """
        self._lat = lat_rad
        try:
            fld = geomagnetic.geomagnetic_field(lat_rad, lon_rad, h_m,
                                                geomagnetic.decimal_year_from_unix_ns(t_ns))
            decl = fld.declination_rad
            self._b_n_unit = _unit(np.asarray(fld.b_n_t, dtype=np.float64))
        except geomagnetic.GeomagModelRangeError:
            decl = 0.0
            self._b_n_unit = np.array([0.0, 0.5, -0.866])
        self.C_nb = coarse_alignment(f_b_mean, m_b_mean, decl)
        if w_b_mean is not None:
            self.gyro_bias_b = static_gyro_bias(w_b_mean, self.C_nb, lat_rad)
        return self.C_nb

    @property
    def swing_sigma_mps(self) -> float:
        """1-sigma per component of the swing term (m/s), from the config's assumptions.

        ``hypot(L sigma_rate, sqrt(rel^2 + sigma_psi^2) |s| / sqrt 2)``: a scale error
        ``rel`` and a rotation ``sigma_psi`` of the swing ``s`` are independent and
        perpendicular (``(rel + i psi) s`` in complex ENU), so they add in quadrature,
        and the error vector of a swing whose direction turns over the flight puts half
        its variance on each component.
        """
        c = self.config
        sw = float(np.hypot(self.swing_end_n[0], self.swing_end_n[1]))
        return math.hypot(c.line_length_m * c.rate_sigma_rps,
                          math.hypot(c.line_model_rel_sigma, c.heading_sigma_rad)
                          * sw / math.sqrt(2.0))

    def push(self, frame: TelemetryFrame) -> None:
        """Advance over one frame's increments (and magnetometer samples)."""
        c = self.config
        dth = np.asarray(frame.imu.dtheta_b_rad, dtype=np.float64)
        dv = np.asarray(frame.imu.dv_b_mps, dtype=np.float64)
        mag = np.asarray(frame.mag_b_ut, dtype=np.float64) if frame.mag_b_ut else None
        dt = float(frame.imu.dt_s)
        w_ie_n = earth.omega_ie_n(self._lat)
        k_att = dt / c.attitude_tau_s
        r_head = c.attitude_tau_s / c.heading_tau_s
        k_bias = dt / (c.attitude_tau_s * c.gyro_bias_tau_s)
        a_rate = dt / c.rate_mean_tau_s
        a_axis = dt / c.line_axis_tau_s
        L = c.line_length_m
        swing_sum = np.zeros(3)
        n = dth.shape[0]
        for i in range(n):
            w_raw = dth[i] / dt - self.C_nb.T @ w_ie_n
            w_b = w_raw - self.gyro_bias_b
            f_b = (dv[i] - 0.5 * np.cross(dth[i], dv[i])) / dt
            # complementary correction: specific force -> up, field -> model (yaw only)
            up_b = self.C_nb.T @ np.array([0.0, 0.0, 1.0])
            e = np.cross(_unit(f_b), up_b)
            if mag is not None and i < mag.shape[0]:
                e_m = np.cross(_unit(mag[i]), self.C_nb.T @ self._b_n_unit)
                e = e + r_head * float(e_m @ up_b) * up_b
            self.C_nb = self.C_nb @ _rodrigues(w_b * dt + k_att * e)
            self.gyro_bias_b = self.gyro_bias_b - k_bias * e
            if self.in_flight:
                if self._w_mean_b is None:
                    # start from the static bias: the swing's own rates have no mean, and
                    # a start at a rate sampled mid-swing would decay only over tau
                    self._w_mean_b = self.gyro_bias_b.copy()
                self._w_mean_b += a_rate * (w_raw - self._w_mean_b)
                if c.estimate_line_axis:
                    # running mean until tau's worth of samples, exponential after
                    self._n_axis += 1
                    self._f_mean_b += max(a_axis, 1.0 / self._n_axis) * (f_b - self._f_mean_b)
                    self.u_b = _unit(self._f_mean_b)
                w_ac = w_raw - (self._w_mean_b if c.remove_rate_mean else self.gyro_bias_b)
                s_inc = L * (self.C_nb @ np.cross(w_ac, self.u_b))
                swing_sum += s_inc
                if self.keep_increments:
                    self.inc_swing.append(s_inc)
                if i == n - 1:
                    # rate at the frame's end: half an increment beyond the last centre
                    w_end = w_ac if self._w_prev_b is None else 1.5 * w_ac - 0.5 * self._w_prev_b
                    self.swing_end_n = L * (self.C_nb @ np.cross(w_end, self.u_b))
                self._w_prev_b = w_ac
        self.swing_mean_n = swing_sum / max(n, 1)

    def start_flight(self) -> None:
        """From now on the sonde hangs on its line: track the axis and the swing."""
        self.in_flight = True


class SwingGainFit:
    """Complex gain ``g`` with ``v_hp = -g s_hp`` over an exponential window.

    Horizontal vectors as complex numbers ``E + i N``; ``v`` is the velocity source,
    ``s`` the predicted swing term ``L du/dt`` (1); ``_hp`` is minus an exponential mean
    of time constant ``highpass_tau_s``. Weighted least squares::

        g = -<v_hp conj(s_hp)> / <|s_hp|^2>

    with ``<.>`` exponential means of time constant ``calibration_tau_s``, started from
    the prior ``g = 1`` with the weight of ``prior_var_m2ps2`` (m^2/s^2). ``arg g`` is a
    rotation about the vertical (heading error), ``|g|`` a scale (effective line length
    over L). Wind structure at the swing's own frequencies leaks into the fit in
    proportion to its power over the swing's. A gap in the samples of a window's length
    (``calibration_tau_s``, e.g. a GNSS outage) leaves nothing of the window: the fit
    starts again from the prior.
    """

    def __init__(self, highpass_tau_s: float, calibration_tau_s: float,
                 prior_var_m2ps2: float = 0.5) -> None:
        self._tau_hp = highpass_tau_s
        self._tau_fit = calibration_tau_s
        self._prior = prior_var_m2ps2
        self._m_v: complex | None = None
        self._m_s = 0j
        self._A = complex(-prior_var_m2ps2)
        self._B = prior_var_m2ps2
        self.g = 1.0 + 0j

    def update(self, v: complex, s: complex, dt_s: float) -> complex:
        """Add one sample; return the current gain."""
        if dt_s >= self._tau_fit:
            self._m_v = None
            self._A, self._B = complex(-self._prior), self._prior
            self.g = -self._A / self._B
        if self._m_v is None:
            # the first sample (of the flight, or after a gap) only starts the means
            self._m_v, self._m_s = v, s
            return self.g
        a = min(1.0, dt_s / self._tau_hp)
        self._m_v += a * (v - self._m_v)
        self._m_s += a * (s - self._m_s)
        vh = v - self._m_v
        sh = s - self._m_s
        b = min(1.0, dt_s / self._tau_fit)
        self._A += b * (vh * sh.conjugate() - self._A)
        self._B += b * (abs(sh) ** 2 - self._B)
        self.g = -self._A / self._B
        return self.g


def _frame_means(frames: list[TelemetryFrame]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean specific force (m/s^2), rate (rad/s) and field (T) over static frames (body)."""
    sdv = np.zeros(3)
    sdth = np.zeros(3)
    T = 0.0
    mags: list[tuple[float, float, float]] = []
    for f in frames:
        dv = np.asarray(f.imu.dv_b_mps, dtype=np.float64)
        dth = np.asarray(f.imu.dtheta_b_rad, dtype=np.float64)
        sdv += np.sum(dv - 0.5 * np.cross(dth, dv), axis=0)
        sdth += np.sum(dth, axis=0)
        T += len(f.imu.dv_b_mps) * f.imu.dt_s
        mags += f.mag_b_ut
    m = (np.mean(np.asarray(mags, dtype=np.float64), axis=0) * 1e-6 if mags
         else np.array([0.0, 2e-5, -4e-5]))
    return sdv / T, sdth / T, m


class _PendulumBase:
    """Shared streaming machinery: heights, launch, alignment, 1-s winds as LayerWinds."""

    name = "pendulum"
    _ALIGN_S = 30.0

    def __init__(self, config: PendulumConfig | None = None) -> None:
        self.config = config or PendulumConfig()
        self.tracker = SwingTracker(self.config)
        self._detector = LaunchDetector(self.config.launch)
        self._height = FrameHeight()
        self._pre: list[TelemetryFrame] = []
        self._aligned = False
        self._last_t_ns: int | None = None
        self._launch_t_ns: int | None = None
        self._station_id = ""
        self._sonde_id = ""
        self.samples: list[BalloonWind] = []
        self.gain = SwingGainFit(self.config.highpass_tau_s, self.config.calibration_tau_s)
        self._t_prev_ns: int | None = None
        self._layers: list[LayerWind] = []
        self._finished: FlightProfile | None = None
        self._diag: dict[str, float | int | str | None] = {"status": "pre-launch",
                                                          "frames_seen": 0}

    # -- StreamingWindEstimator ------------------------------------------------------------
    def push(self, frame: TelemetryFrame) -> list[LayerWind]:
        """Consume one frame (strictly increasing ``t_ns``); return its 1-s wind, if any."""
        if self._finished is not None:
            raise RuntimeError("push after finish")
        if self._last_t_ns is not None and frame.t_ns <= self._last_t_ns:
            return []
        self._last_t_ns = frame.t_ns
        self._diag["frames_seen"] = int(self._diag["frames_seen"] or 0) + 1
        if self._height.z0_geop_m is None:
            self._station_id, self._sonde_id = frame.station_id, frame.sonde_id
        z = self._height.update(frame)
        if not self._aligned:
            self._pre.append(frame)
            t_keep = frame.t_ns - int(self._ALIGN_S * _NS)
            self._pre = [f for f in self._pre if f.t_ns >= t_keep]
            t_l = self._detector.update(frame.t_ns, z)
            if t_l is None:
                return []
            self._launch_t_ns = t_l
            self._align([f for f in self._pre if f.t_ns <= t_l - 2 * _NS] or self._pre[:1])
            self._aligned = True
            self.tracker.start_flight()
            self._diag["status"] = "ascent"
            self._diag["launch_t_ns"] = t_l
            return []
        self.tracker.push(frame)
        return self._record(self._ready(frame, z))

    def _record(self, ready: list[tuple[TelemetryFrame, float, BalloonWind]]
                ) -> list[LayerWind]:
        out = []
        for fr, z, w in ready:
            self.samples.append(w)
            lw = self._layer(fr, z, w)
            self._layers.append(lw)
            out.append(lw)
        return out

    def _ready(self, frame: TelemetryFrame, z_m: float
               ) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        """The winds that can be published after this frame (default: this frame's)."""
        w = self._publish(frame, z_m)
        return [] if w is None else [(frame, z_m, w)]

    def _flush(self) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        """Winds held back for a delayed filter, published at the end of the flight."""
        return []

    def snapshot(self) -> FlightProfile:
        """The 1-s winds so far."""
        if self._finished is not None:
            return self._finished
        return self._profile(False)

    def finish(self) -> FlightProfile:
        """The final profile: every published 1-s wind (idempotent)."""
        if self._finished is None:
            self._record(self._flush())
            self._finished = self._profile(True)
        return self._finished

    # -- internals ---------------------------------------------------------------------------
    def _align(self, frames: list[TelemetryFrame]) -> None:
        f_b, w_b, m_b = _frame_means(frames)
        st = frames[-1].station
        lat, lon = math.radians(st.lat_deg), math.radians(st.lon_deg)
        C0 = self.tracker.align(f_b, m_b, lat, lon, st.h_m, frames[-1].t_ns, w_b)
        # replay the held frames after the alignment window through the attitude filter
        self._after_align(frames, C0, w_b, lat, lon, st.h_m)
        t_end = frames[-1].t_ns
        for f in self._pre:
            if f.t_ns > t_end:
                if self._launch_t_ns is not None and f.t_ns > self._launch_t_ns:
                    self.tracker.start_flight()
                self.tracker.push(f)
                self._catch_up(f)

    def _after_align(self, frames: list[TelemetryFrame], C0: FloatArray, w_b: FloatArray,
                     lat: float, lon: float, h: float) -> None:
        """Hook for the INS variant (start the mechanization)."""

    def _catch_up(self, frame: TelemetryFrame) -> None:
        """Hook for the INS variant (mechanize a held frame)."""

    def _publish(self, frame: TelemetryFrame, z_m: float) -> BalloonWind | None:
        raise NotImplementedError

    def _corrected(self, t_ns: int, v_n: FloatArray, s_n: FloatArray) -> FloatArray:
        """``v + g s`` (horizontal, m/s) with the fitted or unit gain; updates the fit."""
        dt_s = 1.0 if self._t_prev_ns is None else (t_ns - self._t_prev_ns) / _NS
        self._t_prev_ns = t_ns
        s = complex(s_n[0], s_n[1])
        if self.config.calibrate_from_velocity:
            g = self.gain.update(complex(v_n[0], v_n[1]), s, dt_s)
            if not self.config.calibrate_scale and g != 0:
                g = g / abs(g)
        else:
            g = 1.0 + 0j
        gs = g * s
        self._diag["swing_gain_abs"] = abs(g)
        self._diag["swing_gain_arg_deg"] = math.degrees(math.atan2(g.imag, g.real))
        return np.array([v_n[0] + gs.real, v_n[1] + gs.imag])

    def _layer(self, frame: TelemetryFrame, z_m: float, w: BalloonWind) -> LayerWind:
        cov = np.diag([w.sigma_u_mps**2, w.sigma_v_mps**2])
        spd, d = wind_speed_direction(w.u_mps, w.v_mps)
        s_spd, s_dir = speed_direction_sigmas(w.u_mps, w.v_mps, cov)
        zb = z_m + self.config.line_length_m
        return LayerWind(
            estimator=self.name, kind="height", index=len(self._layers), z_bottom_m=zb,
            z_top_m=zb, p_bottom_pa=frame.p_pa, p_top_pa=frame.p_pa,
            t_start_ns=frame.t_ns - int(round(len(frame.imu.dtheta_b_rad) * frame.imu.dt_s
                                              * _NS)),
            t_end_ns=frame.t_ns, n_samples=1, u_mps=w.u_mps, v_mps=w.v_mps, speed_mps=spd,
            dir_deg=d, sigma_u_mps=w.sigma_u_mps, sigma_v_mps=w.sigma_v_mps,
            sigma_speed_mps=s_spd, sigma_dir_deg=s_dir,
            quality=quality_from_sigmas(w.sigma_u_mps, w.sigma_v_mps, self.config.layer))

    def _profile(self, finished: bool) -> FlightProfile:
        diag = dict(self._diag)
        diag["n_winds"] = len(self._layers)
        diag["line_axis_tilt_deg"] = math.degrees(math.acos(min(1.0, float(
            self.tracker.u_b[2]))))
        return FlightProfile(station_id=self._station_id, sonde_id=self._sonde_id,
                             estimator=self.name, finished=finished,
                             launch_t_ns=self._launch_t_ns, layers=list(self._layers),
                             levels=[], diagnostics=diag)


def swing_lowpass_taps(cutoff_hz: float, half_s: float, dt_s: float) -> FloatArray:
    """Zero-phase windowed-sinc low-pass taps for samples centred half a step off ``t``.

    Taps at ``t_k = (k + 1/2) dt`` for ``k = -N .. N-1`` (``N = round(half_s / dt)``):
    ``h_k = 2 f_c dt sinc(2 f_c t_k) w(t_k)``, ``w`` the Blackman window over
    ``[-half_s, half_s]``, normalised to unit sum (unit gain at 0 Hz). Symmetric, so the
    filtered value at ``t`` has no delay.
    """
    n = max(1, int(round(half_s / dt_s)))
    t = (np.arange(-n, n) + 0.5) * dt_s
    x = np.pi * t / half_s
    w = 0.42 + 0.5 * np.cos(x) + 0.08 * np.cos(2.0 * x)
    h = 2.0 * cutoff_hz * dt_s * np.sinc(2.0 * cutoff_hz * t) * w
    return np.asarray(h / h.sum(), dtype=np.float64)


def lag_inverse_taps(tau_s: float, cutoff_hz: float, half_s: float,
                     dt_s: float = 1.0) -> FloatArray:
    """Taps of a zero-phase low-passed inverse of a first-order lag, on a uniform series.

    The balloon follows the air through its drag lag ``dv_b/dt = (W - v_b) / tau``, so
    ``W = v_b + tau dv_b/dt``. With ``f`` a low-pass kernel, the filter
    ``y = f * (x + tau dx/dt) = (f - tau f') * x`` (integration by parts) is applied as::

        y(t) = sum_j a_j x(t + t_j),   t_j = j dt,   j = -N .. N,   N = round(half_s / dt)
        a_j  = f(t_j) / sum f  +  tau d_j / sum(d_j t_j),   d_j = -f'(t_j)

    ``f(t) = 2 f_c sinc(2 f_c t) w(t)``, ``w`` the Blackman window over
    ``[-half_s, half_s]`` and ``f'`` its exact derivative. The normalisation makes
    ``sum a_j = 1`` (unit gain at 0 Hz) and ``sum a_j t_j = tau`` (a ramp comes out
    ``tau`` ahead, as ``x + tau dx/dt``), exactly. Frequency response
    ``sum a_j exp(i w t_j) = F(w) (1 + i w tau)``, ``F`` the low-pass's, so that applied
    to a lagged series ``x = W / (1 + i w tau)`` it returns ``F(w) W``. ``tau_s = 0``
    gives the low-pass alone.
    """
    n = max(1, int(round(half_s / dt_s)))
    t = np.arange(-n, n + 1) * dt_s
    T = n * dt_s
    x = np.pi * t / T
    w = 0.42 + 0.5 * np.cos(x) + 0.08 * np.cos(2.0 * x)
    dw = -(np.pi / T) * (0.5 * np.sin(x) + 0.16 * np.sin(2.0 * x))
    u = 2.0 * cutoff_hz * t
    sinc = np.sinc(u)
    with np.errstate(invalid="ignore", divide="ignore"):
        dsinc_du = np.where(u == 0.0, 0.0, (np.cos(np.pi * u) - sinc) / np.where(u == 0.0, 1.0, u))
    f = 2.0 * cutoff_hz * sinc * w
    df = 2.0 * cutoff_hz * (2.0 * cutoff_hz * dsinc_du * w + sinc * dw)
    a = f / f.sum()
    if tau_s > 0.0:
        d = -df
        a = a + tau_s * d / float(np.sum(d * t))
    return np.asarray(a, dtype=np.float64)


def taps_response(taps: FloatArray, dt_s: float, freq_hz: float) -> complex:
    """``sum_j a_j exp(2 pi i f t_j)`` of centred taps (``t_j = j dt``, ``j = -N..N``)."""
    n = taps.size // 2
    t = np.arange(-n, n + 1) * dt_s
    return complex(np.sum(taps * np.exp(2j * np.pi * freq_hz * t)))


class LagInverter:
    """Streaming :func:`lag_inverse_taps` on the 1-s winds, ``N dt`` late.

    ``push`` one ``(t_ns, item, u, v, sigma_white, sigma_swing)`` per wind in time order;
    it returns ``(item, u_air, v_air, sigma)`` for every wind whose window is complete.
    A wind whose ``2N + 1`` neighbours are not all on the uniform grid (a missing fix, a
    gap) is returned unfiltered with its own sigma: the balloon's velocity, not the
    air's. Uncertainty of a filtered wind (per component)::

        sigma^2 = sum_j a_j^2 sigma_white,j^2 + |G(f_swing)|^2 sigma_swing^2 + sigma_air^2

    the white receiver noise through the taps, the swing-model error (narrow-band at the
    pendulum frequency) through the filter's gain there, and the stated departure from
    the air (``sigma_air``: structure above the cut-off, the lag model's own error).
    """

    def __init__(self, taps: FloatArray, dt_s: float, swing_hz: float,
                 sigma_air_mps: float) -> None:
        self.taps = taps
        self._n = taps.size // 2
        self._dt_ns = int(round(dt_s * _NS))
        self._g_swing = abs(taps_response(taps, dt_s, swing_hz))
        self._sig_air = sigma_air_mps
        self._buf: list[tuple[int, object, float, float, float, float]] = []
        self._next = 0  # index into _buf of the next wind to emit
        self.n_filtered = 0
        self.n_unfiltered = 0

    def push(self, t_ns: int, item: object, u: float, v: float, sigma_white: float,
             sigma_swing: float) -> list[tuple[object, float, float, float]]:
        self._buf.append((t_ns, item, u, v, sigma_white, sigma_swing))
        out = []
        tol = self._dt_ns // 4
        while self._next < len(self._buf) and (
                t_ns >= self._buf[self._next][0] + self._n * self._dt_ns - tol):
            out.append(self._emit(self._next))
            self._next += 1
        # drop what no later window needs
        t_keep = (self._buf[self._next][0] if self._next < len(self._buf) else t_ns) \
            - self._n * self._dt_ns - tol
        k = 0
        while k < self._next and self._buf[k][0] < t_keep:
            k += 1
        if k:
            del self._buf[:k]
            self._next -= k
        return out

    def flush(self) -> list[tuple[object, float, float, float]]:
        out = [self._emit(k) for k in range(self._next, len(self._buf))]
        self._next = len(self._buf)
        return out

    def _emit(self, c: int) -> tuple[object, float, float, float]:
        t_c, item, u, v, s_w, s_s = self._buf[c]
        tol = self._dt_ns // 4
        lo = c - self._n
        hi = c + self._n + 1
        if lo >= 0 and hi <= len(self._buf) and all(
                abs(self._buf[lo + j][0] - t_c - (j - self._n) * self._dt_ns) <= tol
                for j in range(2 * self._n + 1)):
            win = self._buf[lo:hi]
            uv = np.array([[w[2], w[3]] for w in win])
            sw = np.array([w[4] for w in win])
            y = self.taps @ uv
            sig = math.sqrt(float(np.sum(self.taps**2 * sw**2))
                            + (self._g_swing * s_s) ** 2 + self._sig_air**2)
            self.n_filtered += 1
            return item, float(y[0]), float(y[1]), sig
        self.n_unfiltered += 1
        return item, u, v, math.sqrt(s_w**2 + s_s**2 + self._sig_air**2)


class PendulumGnssEstimator(_PendulumBase):
    """GNSS velocity minus the estimated swing, at 1 s (see the module docstring)."""

    name = "pendulum_gnss"

    def __init__(self, config: PendulumConfig | None = None) -> None:
        super().__init__(config)
        self._pending: list[tuple[TelemetryFrame, float, int, float]] = []
        self._taps: FloatArray | None = None
        self.tracker.keep_increments = self.config.swing_lowpass_hz > 0.0
        c = self.config
        self._sig_parts: dict[int, tuple[float, float]] = {}
        self.lag: LagInverter | None = None
        if c.balloon_lag_tau_s > 0.0:
            # the pendulum frequency sqrt(g / L) / 2 pi with standard gravity (9.80665 m/s^2)
            swing_hz = math.sqrt(9.80665 / c.line_length_m) / (2.0 * math.pi)
            self.lag = LagInverter(
                lag_inverse_taps(c.balloon_lag_tau_s, c.lag_lowpass_hz, c.lag_half_s, 1.0),
                1.0, swing_hz, c.balloon_air_sigma_mps)

    def _publish(self, frame: TelemetryFrame, z_m: float) -> BalloonWind | None:
        return self._wind(frame, self.tracker.swing_end_n,
                          float((self.tracker.C_nb @ self.tracker.u_b)[2]))

    def _wind(self, frame: TelemetryFrame, swing_n: FloatArray, line_up: float
              ) -> BalloonWind | None:
        fix = frame.gnss
        if fix is None or fix.v_enu_mps is None:
            return None
        if getattr(fix, "fix_type", "3d") in ("none", "no_fix"):
            return None
        c = self.config
        tr = self.tracker
        v = np.asarray(fix.v_enu_mps, dtype=np.float64)
        vb = self._corrected(frame.t_ns, v, swing_n)
        sig_v = float(fix.sigma_vel_mps) if fix.sigma_vel_mps is not None else 0.5
        s = math.sqrt(sig_v**2 + tr.swing_sigma_mps**2 + c.balloon_air_sigma_mps**2)
        if self.lag is not None:
            self._sig_parts[frame.t_ns] = (sig_v, tr.swing_sigma_mps)
        return BalloonWind(
            t_ns=frame.t_ns, h_m=float(fix.h_m) + c.line_length_m * line_up,
            u_mps=float(vb[0]), v_mps=float(vb[1]), sigma_u_mps=s, sigma_v_mps=s,
            swing_e_mps=float(swing_n[0]), swing_n_mps=float(swing_n[1]),
            sonde_u_mps=float(v[0]), sonde_v_mps=float(v[1]))

    def _ready(self, frame: TelemetryFrame, z_m: float
               ) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        return self._through_lag(self._ready_balloon(frame, z_m))

    def _flush(self) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        out = self._through_lag(self._flush_balloon())
        if self.lag is not None:
            out += self._lag_out(self.lag.flush())
        return out

    def _through_lag(self, ready: list[tuple[TelemetryFrame, float, BalloonWind]]
                     ) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        """The balloon's winds through the lag inversion, if configured (else as they are)."""
        if self.lag is None:
            return ready
        out = []
        for fr, z, w in ready:
            sig_v, sig_s = self._sig_parts.pop(w.t_ns)
            out += self._lag_out(self.lag.push(w.t_ns, (fr, z, w), w.u_mps, w.v_mps,
                                               sig_v, sig_s))
        return out

    def _lag_out(self, done: list[tuple[object, float, float, float]]
                 ) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        out = []
        for item, u, v, sig in done:
            fr, z, w = cast("tuple[TelemetryFrame, float, BalloonWind]", item)
            out.append((fr, z, replace(w, u_mps=u, v_mps=v, sigma_u_mps=sig,
                                       sigma_v_mps=sig)))
        if self.lag is not None:
            self._diag["lag_filtered"] = self.lag.n_filtered
            self._diag["lag_unfiltered"] = self.lag.n_unfiltered
        return out

    def _ready_balloon(self, frame: TelemetryFrame, z_m: float
                       ) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        """The balloon's winds that can be published after this frame."""
        c = self.config
        if c.swing_lowpass_hz <= 0.0:
            return super()._ready(frame, z_m)
        tr = self.tracker
        if self._taps is None:
            self._taps = swing_lowpass_taps(c.swing_lowpass_hz, c.swing_lowpass_half_s,
                                            float(frame.imu.dt_s))
        # hold the frame until the increments after it cover the filter's right half
        self._pending.append((frame, z_m, len(tr.inc_swing),
                              float((tr.C_nb @ tr.u_b)[2])))
        half = self._taps.size // 2
        out = []
        while self._pending and self._pending[0][2] + half <= len(tr.inc_swing):
            out += self._emit_pending()
        # the per-increment history older than any pending window is not needed again
        keep_from = (self._pending[0][2] if self._pending else len(tr.inc_swing)) - half
        if keep_from > 4 * half:
            drop = keep_from - half
            del tr.inc_swing[:drop]
            self._pending = [(f, z, b - drop, u) for f, z, b, u in self._pending]
        return out

    def _emit_pending(self) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        assert self._taps is not None
        frame, z_m, b, line_up = self._pending.pop(0)
        hist = self.tracker.inc_swing
        half = self._taps.size // 2
        lo, hi = max(0, b - half), min(len(hist), b + half)
        if hi <= lo:
            return []
        taps = self._taps[half - (b - lo): half + (hi - b)]
        s = np.einsum("k,kj->j", taps / taps.sum(), np.asarray(hist[lo:hi]))
        w = self._wind(frame, s, line_up)
        return [] if w is None else [(frame, z_m, w)]

    def _flush_balloon(self) -> list[tuple[TelemetryFrame, float, BalloonWind]]:
        out = []
        while self._pending:
            out += self._emit_pending()
        return out


class PendulumInsEstimator(_PendulumBase):
    """INS-only: the strapdown velocity (frame mean) minus the frame-mean swing."""

    name = "pendulum_ins"

    def __init__(self, config: PendulumConfig | None = None) -> None:
        super().__init__(config)
        self._ins: Strapdown | None = None
        self._b_g = (0.0, 0.0, 0.0)
        self._v_mean = np.zeros(3)

    def _after_align(self, frames: list[TelemetryFrame], C0: FloatArray, w_b: FloatArray,
                     lat: float, lon: float, h: float) -> None:
        self._b_g = tuple(float(x) for x in static_gyro_bias(w_b, C0, lat))  # type: ignore[assignment]
        self._ins = Strapdown(C0, np.zeros(3), lat, lon, h, t_s=0.0)

    def _catch_up(self, frame: TelemetryFrame) -> None:
        self._mechanize(frame)

    def _mechanize(self, frame: TelemetryFrame) -> None:
        assert self._ins is not None
        sums = self._ins.propagate(frame.imu.dtheta_b_rad, frame.imu.dv_b_mps,
                                   frame.imu.dt_s, sums=True, gyro_bias_b=self._b_g)
        assert sums is not None
        self._v_mean = np.asarray(sums.v_mean_n, dtype=np.float64)

    def _publish(self, frame: TelemetryFrame, z_m: float) -> BalloonWind | None:
        c = self.config
        tr = self.tracker
        self._mechanize(frame)
        vb = self._corrected(frame.t_ns, self._v_mean, tr.swing_mean_n)
        s = math.sqrt(c.ins_velocity_sigma_mps**2 + tr.swing_sigma_mps**2
                      + c.balloon_air_sigma_mps**2)
        return BalloonWind(
            t_ns=frame.t_ns, h_m=z_m + c.line_length_m, u_mps=float(vb[0]),
            v_mps=float(vb[1]), sigma_u_mps=s, sigma_v_mps=s,
            swing_e_mps=float(tr.swing_mean_n[0]), swing_n_mps=float(tr.swing_mean_n[1]),
            sonde_u_mps=float(self._v_mean[0]), sonde_v_mps=float(self._v_mean[1]))


# --------------------------------------------------------------------------------------
# Measurement helpers: the operational low-pass and the effective vertical resolution
# --------------------------------------------------------------------------------------
def centred_moving_average(t_s: FloatArray, y: FloatArray, window_s: float) -> FloatArray:
    """Centred boxcar mean of ``y`` over ``|t - t_i| <= window_s / 2`` (samples in ``t_s``).

    The operational GNSS low-pass of the ``gnss_lowpass`` baseline at 1 s. For a
    sinusoid of period ``P`` on a uniform grid its gain is the Dirichlet kernel, the
    continuous limit ``|sin(pi T / P) / (pi T / P)|`` with ``T = window_s`` (first zero
    at ``P = T``). ``y`` is ``(N,)`` or ``(N, c)``; NaN samples are left out of the means.
    """
    t = np.asarray(t_s, dtype=np.float64)
    Y = np.asarray(y, dtype=np.float64)
    one = Y.ndim == 1
    Y = Y.reshape(t.size, -1)
    ok = np.all(np.isfinite(Y), axis=1)
    Z = np.where(ok[:, None], Y, 0.0)
    cs = np.vstack([np.zeros((1, Z.shape[1])), np.cumsum(Z, axis=0)])
    cn = np.concatenate([[0], np.cumsum(ok)])
    lo = np.searchsorted(t, t - 0.5 * window_s - 1e-9, side="left")
    hi = np.searchsorted(t, t + 0.5 * window_s + 1e-9, side="right")
    n = (cn[hi] - cn[lo]).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (cs[hi] - cs[lo]) / n[:, None]
    out[n == 0] = np.nan
    return out[:, 0] if one else out


def resolution_from_gains(wavelengths_m: FloatArray, gains: FloatArray,
                          db: float = 3.0) -> float:
    """Shortest wavelength (m) from which on the gain stays within ``db`` of unity.

    ``gains`` are ``|H|`` at ``wavelengths_m``; the crossing of ``10^(-db/20)`` below the
    shortest wavelength whose gain, and every longer one's, is inside the band is
    interpolated linearly in log-wavelength. Returns ``inf`` if even the longest is
    outside, and the shortest wavelength if all are inside.
    """
    lam = np.asarray(wavelengths_m, dtype=np.float64)
    g = np.asarray(gains, dtype=np.float64)
    order = np.argsort(lam)[::-1]  # longest first
    lam, g = lam[order], g[order]
    thr = 10.0 ** (-db / 20.0)
    inside = (g >= thr) & (g <= 1.0 / thr)
    if not inside[0]:
        return math.inf
    k = int(np.argmin(inside)) if not np.all(inside) else lam.size
    if k == lam.size:
        return float(lam[-1])
    # crossing between lam[k-1] (inside) and lam[k] (outside)
    g_edge = thr if g[k] < thr else 1.0 / thr
    x0, x1 = math.log(lam[k - 1]), math.log(lam[k])
    f = (g[k - 1] - g_edge) / (g[k - 1] - g[k])
    return float(math.exp(x0 + f * (x1 - x0)))
