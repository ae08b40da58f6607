"""The graph builder: telemetry frames in, graph increments out (live and batch alike).

:class:`GraphBuilder` turns telemetry frames, in time order, into *increments* of a GTSAM
factor graph (new factors, initial values of the new variables and their timestamps).
The live engine (:mod:`inswind.estimators.fgo.live`) feeds them to a fixed-lag smoother,
the batch engine (:mod:`inswind.estimators.fgo.batch`) appends them to one graph for the
whole flight; both use this module unchanged.

Variables (per keyframe ``k``; GTSAM names at the boundary only)
-----------------------------------------------------------------
``X(k)``  Pose3 ``(C_tb, p_t)`` (GTSAM ``nRb``, ``n_t_b``) in the Earth-fixed tangent frame
          ``t`` (ENU at the launch site, see :mod:`inswind`),
``V(k)``  velocity ``v_t`` (m/s, resolved in ``t``, relative to the Earth),
``B(k)``  IMU bias ``imuBias.ConstantBias(acc, gyro)`` (body frame) in the interval that
          *ends* at keyframe ``k`` (``B(0)``: at the first frame), including the axis
          errors' share (below),
and optional flight-constant variables: ``HARD_IRON_KEY`` (body-frame magnetometer
offset, T), ``FIELD_ERROR_KEY`` (error of the geomagnetic model field in ``t``, T),
``MAG_AXIS_ERROR_KEY`` (the magnetometer's 3 x 3 scale-factor / misalignment error, a
Vector9, when a calibration leaves one) and ``IMU_AXIS_KEY`` (the entries of the
accelerometer's, then the gyro's scale-factor / misalignment matrix ``K = S + M`` whose
residual sigma after the calibration is non-zero, one vector, each entry divided by its
prior sigma) and, when the frames carry the IMU's own temperature (``sensor_temp_k``),
``IMU_TEMPCO_KEY`` (the per-axis bias temperature coefficients of the accelerometer, then
the gyro, then their per-axis scale-factor temperature coefficients, each where its
datasheet sigma is non-zero and divided by that sigma).

Factors
-------
* ``ImuFactor`` between consecutive keyframes ``k-1, k`` with the bias ``B(k)``. The
  frame's ten increments are integrated as ``measuredAcc = dv_b / dt`` and
  ``measuredOmega = dtheta_b / dt`` (GTSAM integrates the velocity with the rotation at
  the *start* of each step, matching the increments' resolution in the body frame at the
  start of the increment). Noise and bias random walk come from the datasheet suite
  (:class:`SensorNoise`), never from truth.
* **Bias evolution with the axis errors** (:func:`~inswind.estimators.fgo.factors.
  make_bias_evolution_factor`, linear, native). A triad measures ``(I + K) x + b``; over
  one interval ``K x`` acts as the extra bias ``K x_bar`` (``x_bar`` the interval's mean
  measured rate or specific force; the variation of ``x`` inside the 1 s interval is
  neglected, second order in ``K``). ``B(k)`` is that effective bias, so
  ``B(k) - B(k-1) = K (x_bar_k - x_bar_{k-1}) + w``, ``w`` the bias random walk over the
  interval: the spin starting at launch (0.3 rad/s) turns a gyro scale factor into a step
  of the z rate bias that the graph explains by ``K`` instead of by a bias jump, and the
  pendulum's varying specific force observes the accelerometer's. The first bias's prior
  is on ``B(0) - K x_bar_0`` (the turn-on bias). With ``sensor_temp_k`` in the frames
  the effective bias is ``b + K x_bar + k_T (T_bar - T_0)`` (``T_bar`` the interval's
  mean sensor temperature, ``T_0`` the first frame's), so the factor gains
  ``k_T (T_bar_k - T_bar_{k-1})`` and the bias random walk drops the share that stands
  for the temperature drift (:class:`SensorNoise`). Simplifications: the scale-factor
  temperature coefficient stays out (second order: ``S_T dT x``, at most ~3e-4/K x 25 K
  x 0.3 rad/s for the BMI088 gyro, is left to the random walk it never was removed
  from); the sensor temperature is taken as the temperature of every axis, and its
  quantisation is not modelled (a 0.125 K step of ``T`` makes a ``k_T`` 0.125 K step of
  the modelled bias where the true bias changes smoothly).
* **Gravity and Earth rate in ``t``.** Each keyframe interval has its *own*
  ``PreintegrationCombinedParams`` (GTSAM's Z-up factory ``MakeSharedU``) with
  ``n_gravity = gravity_t(p_t)``, the WGS-84 normal gravity at the current estimate of the
  interval's mid position resolved in ``t``, and ``omegaCoriolis = omega_ie_t``
  (``= omega_ie_n(lat0)``, constant because ``t`` is Earth-fixed). GTSAM's constant-gravity
  preintegration with one gravity vector would be wrong by the tilt of the tangent plane,
  ~0.9 deg per 100 km of drift, i.e. 0.15 m/s^2 of horizontal gravity.
  Gravity's Jacobian with respect to position is the Schuler coupling, ``g/R`` =
  1.54e-6 s^-2 per metre of horizontal position error: a 1 km position error tilts gravity
  by 0.16 mrad, i.e. 1.5 mm/s^2, which integrates to 0.9 m/s over 10 minutes if the
  position error persisted that long. The batch evaluates these factors with gravity at
  its current estimate and that Jacobian (``graph.imu_gravity_gradient``,
  :mod:`~inswind.estimators.fgo.imu_gravity`). *Approximation (stated):* the live
  smoother evaluates gravity at the latest smoothed estimate and ignores the Jacobian
  (its window is 1-2 % of the 84-minute Schuler period). The centrifugal term is
  inside normal gravity, so GTSAM's second-order Coriolis option stays off.
* **Pressure height** (:func:`~inswind.estimators.fgo.factors.pressure_height_error`): the
  hypsometric height from the station (measured temperature; standard atmosphere where
  it is missing), converted from geopotential to ellipsoidal height, against the exact
  ellipsoidal height of ``p_t``. Sigma from :func:`~inswind.estimators.fgo.factors.
  pressure_height_sigma_m` with the suite's barometer noise and offset.
* **Magnetometer** (:func:`~inswind.estimators.fgo.factors.magnetometer_error`): the frame's
  samples de-rotated to the keyframe's body frame with the gyro increments and averaged,
  against the WMM field at the estimated position, linearised
  there in position (``graph.mag_field_gradient``: ``b_t + G (p_t - p_0)``, ``G = d b_t / d p_t``
  the local level's rotation with position plus the field's own gradient); optional
  hard-iron and field-model-error variables. It constrains 2 of 3 attitude DOF.
* Pre-launch: zero-velocity priors, a position prior at the station and optionally a
  zero-rotation between keyframes (the simulator's pre-launch is static), applied only
  ``prelaunch.guard_s`` after the keyframe, and dropped for keyframes after the launch time
  that the :class:`~inswind.estimators.launch.LaunchDetector` finds in the pressure
  heights (data, never truth). Pre-launch keyframes are sparser (``prelaunch.keyframe_s``).
* Optional wind prior (``graph.wind_prior``, off by default): a first-order Gauss-Markov model of
  the horizontal velocity between post-launch keyframes: climatology, not a measurement.
* GNSS velocity and position factors when a frame carries a fix; ground-tracking angles
  (and radar range) when it carries a ``tracking`` block.

Extensibility: measurement factors are made by functions registered by name
(:mod:`inswind.estimators.fgo.measurements`); the config's
``measurements`` tuple chooses which run; ``tracking`` (radio-theodolite angles and
radar range, :func:`~inswind.estimators.fgo.factors.make_tracking_factor`) joined that way.

Adaptive noise ("adaptive" in the paper's sense): robust kernels on barometer and
magnetometer (``noise.robust_kernel``) and a running robust scale of the whitened residuals per
sensor (:class:`~inswind.estimators.fgo.measurements.AdaptiveNoise`) that rescales those
sensors' sigmas within stated bounds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.fgo import factors as fac
from inswind.estimators.fgo.config import FactorGraphConfig
from inswind.estimators.fgo.keys import (
    FIELD_ERROR_KEY,
    HARD_IRON_KEY,
    IMU_AXIS_KEY,
    IMU_TEMPCO_KEY,
    MAG_AXIS_ERROR_KEY,
)
from inswind.estimators.fgo.measurements import (
    MEASUREMENT_FACTORIES,
    AdaptiveNoise,
    MeasurementContext,
    estimates_field_error,
    estimates_mag_axis_error,
    field_error_magnitude_only,
    mag_axis_error_sigmas,
    mean_magnetometer,
)
from inswind.estimators.fgo.noise import SensorNoise
from inswind.estimators.fgo.records import GraphIncrement, Keyframe
from inswind.estimators.launch import LaunchDetector
from inswind.models import atmosphere, earth, geodesy, geomagnetic
from inswind.models.attitude import C_nb_from_euler, compass_psi, level_alignment
from inswind.models.field_cache import FieldCache

__all__ = ["GraphBuilder"]

FloatArray = NDArray[np.float64]
_NS = 1_000_000_000


@dataclass
class _Pending:
    kf: Keyframe
    prev: Keyframe | None


class GraphBuilder:
    """Frames in, graph increments out (see the module docstring).

    Parameters
    ----------
    config : FactorGraphConfig
        Initial values of a new keyframe: the IMU prediction from the latest estimate
        (the smoother's, fed back by :meth:`set_latest`).

    Notes
    -----
    Feed back estimates with :meth:`set_latest` after each solve (live mode). The builder
    keeps O(1) state plus a bounded deque of recent keyframes.
    """

    def __init__(self, config: FactorGraphConfig) -> None:
        self.cfg = config
        self.noise = SensorNoise.from_suite(config.suite(), config.calibration,
                                            bias_model=config.graph.bias_model)
        self.launch = LaunchDetector(config.launch)
        self.launch_t_ns: int | None = None
        self.origin: fac.TangentOrigin | None = None
        self.field: FieldCache | None = None
        nc = config.noise
        self.adaptive = {k: AdaptiveNoise(nc.adaptive_window, nc.adaptive_min_samples,
                                          nc.adaptive_bounds) for k in ("baro", "mag")}
        self.diagnostics: dict[str, float | int | str | None] = {
            "gaps": 0, "gap_s": 0.0, "prelaunch_priors": 0, "prelaunch_priors_dropped": 0,
            "prelaunch_priors_after_launch": 0, "wind_prior_factors": 0,
            "wind_prior": (f"climatology Gauss-Markov sigma "
                           f"{config.graph.wind_prior_sigma_mps:g} m/s "
                           f"tau {config.graph.wind_prior_tau_s:g} s (not a measurement)"
                           if config.graph.wind_prior else "off"),
            "field_model": config.graph.field_model,
        }
        # the sonde's ids from its first frame (the engines' per-sonde phase)
        self.station_id = ""
        self.sonde_id = ""
        self._t0_ns = 0
        self._hyps: atmosphere.HypsometricHeight | None = None
        self._p0_pa = 0.0
        self._z0_geop = 0.0
        self._omega_ie_t = np.zeros(3)
        self._k = -1
        self._last_kf: Keyframe | None = None
        self._recent: deque[Keyframe] = deque(maxlen=400)
        self._pending: list[_Pending] = []
        self._pim: gtsam.PreintegratedImuMeasurements | None = None
        self._params: gtsam.PreintegrationParams | None = None
        self._end_ns = 0  # end time of the last integrated IMU increment
        self._last_acc = np.zeros(3)
        self._last_omega = np.zeros(3)
        # latest estimate (or prediction) of the newest keyframe
        self._nav: gtsam.NavState | None = None
        self._bias = gtsam.imuBias.ConstantBias()
        self._bias_g = np.zeros(3)
        self._R_acc = gtsam.Rot3()
        self._theta = np.zeros(3)
        # IMU axis errors: the entries of K = S + M that are variables, and the interval
        # means (measured rate, specific force) their bias-evolution factors use
        self.acc_axis_idx = np.flatnonzero(self.noise.acc_axis_sigma > 0.0)
        self.gyro_axis_idx = np.flatnonzero(self.noise.gyro_axis_sigma > 0.0)
        self._sum_dv = np.zeros(3)
        self._sum_dth = np.zeros(3)
        self._sum_t = 0.0
        self._mean_f_prev = np.zeros(3)
        self._mean_w_prev = np.zeros(3)
        # bias temperature coefficients: the axes that are variables, whether the frames
        # carry the sensor temperature (None until the first frame), the interval's sum
        # of sensor temperatures and the previous interval's mean (K)
        self.acc_tc_idx = np.flatnonzero(self.noise.acc_tempco_sigma > 0.0)
        self.gyro_tc_idx = np.flatnonzero(self.noise.gyro_tempco_sigma > 0.0)
        # scale-factor temperature coefficients (datasheet sigma, per axis; no calibration
        # removes them): variables beside the bias coefficients, the same key
        suite = self.cfg.suite()
        self.acc_sftc_sigma = np.full(3, float(suite.accel.sf_tempco_per_k))
        self.gyro_sftc_sigma = np.full(3, float(suite.gyro.sf_tempco_per_k))
        self.acc_sftc_idx = np.flatnonzero(self.acc_sftc_sigma > 0.0)
        self.gyro_sftc_idx = np.flatnonzero(self.gyro_sftc_sigma > 0.0)
        self._tempco_on: bool | None = None
        # gm_phi's decaying bias components per tempco_on (constants of the noise model)
        self._gm_decaying: dict[bool, list[tuple[slice, float]]] = {}
        self._sum_temp_k = 0.0
        self._n_temp = 0
        self._mean_temp_prev = 0.0
        self._temp0_k = 0.0
        # Gauss-Markov in-run bias around a turn-on bias held in IMU_AXIS_KEY
        # (FactorGraphConfig.graph.bias_model)
        self.gm_on = bool(config.graph.bias_model != "random_walk"
                          and (self.noise.acc_gm_tau_s > 0.0 or self.noise.gyro_gm_tau_s > 0.0))
        # constants of the noise model used per keyframe (the preintegration's white-noise
        # covariances, the bias random walk's PSD and the Gauss-Markov sigma [acc, gyro])
        n = self.noise
        self._acc_cov = np.diag(n.acc_psd)
        self._gyro_cov = np.diag(n.gyro_psd)
        self._int_cov = np.eye(3) * 1e-10
        self._rw_psd = np.concatenate([n.acc_bias_rw_psd, n.gyro_bias_rw_psd])
        self._rw_tc_psd = np.concatenate([n.acc_bias_rw_tempco_psd, n.gyro_bias_rw_tempco_psd])
        self._gm_sig = np.concatenate([n.acc_gm_sigma, n.gyro_gm_sigma])
        self._zero_bias: dict[int, gtsam.Values] = {}
        # (imu_constant_size, imu_axis_sigma, imu_tempco_sigma, turn_on_sigma or None)
        self._scales: tuple[int, FloatArray, FloatArray, FloatArray | None] | None = None

    # -- public --------------------------------------------------------------------------
    @property
    def t0_ns(self) -> int:
        return self._t0_ns

    @property
    def p0_pa(self) -> float:
        return self._p0_pa

    @property
    def z0_geop_m(self) -> float:
        return self._z0_geop

    @property
    def last_keyframe(self) -> Keyframe | None:
        return self._last_kf

    def t_s(self, t_ns: int) -> float:
        return (t_ns - self._t0_ns) / _NS

    def set_latest(self, k: int, pose: gtsam.Pose3, vel: FloatArray,
                   bias: gtsam.imuBias.ConstantBias) -> None:
        """Feed back the estimate of keyframe ``k`` (used if ``k`` is the newest)."""
        if k == self._k:
            self._nav = gtsam.NavState(pose, np.asarray(vel, dtype=float))
            self._bias = bias

    def observe_residual(self, kind: str, whitened: FloatArray) -> None:
        """Feed a settled whitened residual of sensor ``kind`` to its adaptive scale."""
        a = self.adaptive.get(kind)
        if a is not None:
            a.add(whitened)

    def scale(self, kind: str) -> float:
        """Current sigma scale of sensor ``kind`` (1 without adaptive noise)."""
        if not self.cfg.noise.adaptive or kind not in self.adaptive:
            return 1.0
        return self.adaptive[kind].scale

    def push(self, frame: TelemetryFrame) -> GraphIncrement | None:
        """Consume one frame (strictly increasing ``t_ns``); return what it added."""
        if self.origin is None:
            return self._first(frame)
        z = self._hyps.update(frame.p_pa, frame.temp_k)  # type: ignore[union-attr]
        launch_now = None
        if self.launch_t_ns is None:
            t_l = self.launch.update(frame.t_ns, z)
            if t_l is not None:
                self.launch_t_ns = t_l
                launch_now = t_l
        inc: GraphIncrement | None = None
        if launch_now is not None:
            inc = self._empty()
            inc.launch_t_ns = launch_now
            self._on_launch(inc)
        self._integrate(frame)
        assert self._last_kf is not None
        dt_kf = (frame.t_ns - self._last_kf.t_ns) / _NS
        spacing = (1.0 / self.cfg.graph.keyframe_rate_hz if self.launch_t_ns is not None
                   else self.cfg.prelaunch.keyframe_s)
        if dt_kf >= spacing - 0.5 or frame.end_of_flight:
            inc = self._keyframe(frame, z, inc)
        elif inc is not None:
            self._stamp(inc, None)
        return inc

    def flush_pending(self) -> GraphIncrement:
        """Release every pending pre-launch prior (end of flight without launch)."""
        inc = self._empty()
        for p in self._pending:
            self._add_prelaunch_priors(inc, p)
        self._pending = []
        return inc

    def global_keys(self) -> list[int]:
        keys = []
        if self.cfg.graph.estimate_hard_iron and "mag" in self.cfg.measurements:
            keys.append(HARD_IRON_KEY)
        if estimates_field_error(self.cfg):
            keys.append(FIELD_ERROR_KEY)
        if estimates_mag_axis_error(self.cfg):
            keys.append(MAG_AXIS_ERROR_KEY)
        if self.imu_constant_size():
            keys.append(IMU_AXIS_KEY)
        if self._tempco_on is not False and self.tempco_size():
            keys.append(IMU_TEMPCO_KEY)  # before the first frame: possible
        return keys

    @property
    def tempco_on(self) -> bool:
        """Whether the bias temperature coefficients are variables (the first frame
        carried ``sensor_temp_k`` and the datasheet gives a coefficient)."""
        return bool(self._tempco_on) and bool(self.tempco_size())

    def tempco_size(self) -> int:
        """Length of ``IMU_TEMPCO_KEY``: the bias temperature coefficients of the
        accelerometer and gyro axes, then their scale-factor temperature coefficients,
        each where its datasheet sigma is non-zero."""
        return int(self.acc_tc_idx.size + self.gyro_tc_idx.size + self.acc_sftc_idx.size
                   + self.gyro_sftc_idx.size)

    def global_sigmas(self, key: int) -> FloatArray:
        """Prior 1-sigma of the flight constant ``key`` (its dimension)."""
        cfg = self.cfg
        if key == MAG_AXIS_ERROR_KEY:
            return mag_axis_error_sigmas(cfg)
        if key == IMU_AXIS_KEY:  # held divided by its prior sigma (bias_factor)
            return np.ones(self.imu_constant_size())
        if key == IMU_TEMPCO_KEY:  # likewise
            return np.ones(self.tempco_size())
        return np.full(3, cfg.noise.hard_iron_sigma_t if key == HARD_IRON_KEY
                       else cfg.noise.field_model_sigma_t)

    def bias_factor(self, key_prev: int | None, key: int, f_prev_b: FloatArray,
                    w_prev_b: FloatArray, f_b: FloatArray, w_b: FloatArray,
                    sigmas: FloatArray, d_temp_k: float | FloatArray = 0.0,
                    phi: FloatArray | None = None,
                    sf_temp: FloatArray | None = None) -> gtsam.NonlinearFactor:
        """The linear factor ``B(key) - Phi B(key_prev) - K (x_bar - phi x_bar_prev) - k_T
        dT - (I - Phi) c = w``, ``w ~ N(0, diag(sigmas^2))`` (``Phi = diag(phi)``, identity
        for a random walk; ``c`` the turn-on bias, only with :attr:`gm_on`; ``key_prev``
        None: a prior ``B(key) - K x_bar - c`` at ``T = T_0``; the ``k_T`` term only with
        :attr:`tempco_on`, ``d_temp_k`` per bias component; with the scale-factor
        temperature coefficients ``S_T`` also ``- S_T sf_temp``, ``sf_temp`` (6,) ``=
        x_bar (T_bar - T_ref) - phi x_bar_prev (T_bar_prev - T_ref)`` per component;
        :func:`~inswind.estimators.factors.make_bias_evolution_factor`)."""
        tc = self.tempco_on and key_prev is not None
        ph = np.ones(6) if phi is None else np.asarray(phi, dtype=float)
        if self._scales is None:  # constants of the noise model: once
            self._scales = (self.imu_constant_size(), self.imu_axis_sigma(),
                            self.imu_tempco_sigma(),
                            self.turn_on_sigma() if self.gm_on else None)
        n_const, axis_sigma, tempco_sigma, turn_on = self._scales
        zero = None
        if n_const and not tc:  # the LinearContainerFactor's bias keys
            zero = gtsam.Values()
            zero.insert(self._zero_bias_at(key))
            if key_prev is not None:
                zero.insert(self._zero_bias_at(key_prev))
        return fac.make_bias_evolution_factor(
            key_prev, key, np.asarray(f_b) - ph[0] * np.asarray(f_prev_b),
            np.asarray(w_b) - ph[3] * np.asarray(w_prev_b), sigmas,
            IMU_AXIS_KEY if n_const else None,
            self.acc_axis_idx, self.gyro_axis_idx, axis_sigma,
            tempco_key=IMU_TEMPCO_KEY if tc else None, d_temp_k=d_temp_k,
            acc_tc_idx=self.acc_tc_idx, gyro_tc_idx=self.gyro_tc_idx,
            tempco_scale=tempco_sigma, phi=ph,
            sf_tc_idx=(self.acc_sftc_idx, self.gyro_sftc_idx) if tc else None,
            sf_temp=sf_temp, turn_on_scale=turn_on, zero_bias=zero)

    def _zero_bias_at(self, key: int) -> gtsam.Values:
        """A ``Values`` holding only the zero ``ConstantBias`` at ``key``, kept for the
        keys of the last bias factor (each bias key is in two consecutive factors)."""
        v = self._zero_bias.get(key)
        if v is None:
            v = gtsam.Values()
            v.insert(key, constant_bias=gtsam.imuBias.ConstantBias())
            self._zero_bias = {k: x for k, x in self._zero_bias.items() if k != key}
            self._zero_bias[key] = v
            while len(self._zero_bias) > 2:
                self._zero_bias.pop(next(iter(self._zero_bias)))
        return v

    def imu_constant_size(self) -> int:
        """Length of ``IMU_AXIS_KEY``: the axis-error entries, then (with :attr:`gm_on`)
        the six turn-on bias components [acc, gyro]."""
        return int(self.acc_axis_idx.size + self.gyro_axis_idx.size) + (6 if self.gm_on
                                                                        else 0)

    def turn_on_sigma(self) -> FloatArray:
        """Prior 1-sigma (6,) of the turn-on bias entries of ``IMU_AXIS_KEY`` (m/s^2, then
        rad/s), :attr:`SensorNoise.acc_turn_on_sigma`."""
        return np.concatenate([self.noise.acc_turn_on_sigma, self.noise.gyro_turn_on_sigma])

    def gm_phi(self, dt_s: float) -> FloatArray:
        """Per bias component [acc, gyro] the Gauss-Markov decay ``exp(-dt / tau)`` over
        ``dt_s``, or 1 (a random walk) where the triad's bias drive is not the
        Gauss-Markov term alone: a rate random walk, or the temperature share when the
        temperature coefficients are not variables."""
        out = np.ones(6)
        if not self.gm_on:
            return out
        tempco = self.tempco_on
        decaying = self._gm_decaying.get(tempco)
        if decaying is None:  # constants of the noise model (and of tempco_on): once
            n = self.noise
            decaying = []
            for sl, tau, other, tc in ((slice(0, 3), n.acc_gm_tau_s, n.acc_bias_rw_other_psd,
                                        n.acc_bias_rw_tempco_psd),
                                       (slice(3, 6), n.gyro_gm_tau_s,
                                        n.gyro_bias_rw_other_psd, n.gyro_bias_rw_tempco_psd)):
                pure = not np.any(other > 0.0) and (tempco or not np.any(tc > 0.0))
                if tau > 0.0 and pure:
                    decaying.append((sl, float(tau)))
            self._gm_decaying[tempco] = decaying
        for sl, tau in decaying:
            out[sl] = math.exp(-dt_s / tau)
        return out

    def imu_tempco_sigma(self) -> FloatArray:
        """Prior 1-sigma of the entries of ``IMU_TEMPCO_KEY`` in physical units
        (m/s^2/K for the accelerometer axes, then rad/s/K): the variable is ``k_T``
        divided by it."""
        return np.concatenate([self.noise.acc_tempco_sigma[self.acc_tc_idx],
                               self.noise.gyro_tempco_sigma[self.gyro_tc_idx],
                               self.acc_sftc_sigma[self.acc_sftc_idx],
                               self.gyro_sftc_sigma[self.gyro_sftc_idx]])

    def imu_axis_sigma(self) -> FloatArray:
        """Prior 1-sigma of the entries of ``IMU_AXIS_KEY`` in physical units: the variable
        is ``K`` divided by it, entry by entry (:func:`~inswind.estimators.fgo.factors.
        make_bias_evolution_factor`)."""
        return np.concatenate([self.noise.acc_axis_sigma[self.acc_axis_idx],
                               self.noise.gyro_axis_sigma[self.gyro_axis_idx]])

    def make_imu_params(self, g_t: FloatArray) -> gtsam.PreintegrationParams:
        """Per-interval preintegration parameters: Z-up, gravity ``g_t``, Earth rate in t."""
        p = gtsam.PreintegrationParams.MakeSharedU(float(np.linalg.norm(g_t)))
        p.n_gravity = np.asarray(g_t, dtype=float)
        p.setOmegaCoriolis(self._omega_ie_t)
        p.setAccelerometerCovariance(self._acc_cov)
        p.setGyroscopeCovariance(self._gyro_cov)
        p.setIntegrationCovariance(self._int_cov)
        return p

    def gravity_t(self, p_t: FloatArray) -> FloatArray:
        """Normal gravity at ``p_t`` resolved in ``t`` (m/s^2), as :func:`earth.gravity_t`
        (``C_tn(lat, lon) [0, 0, -gamma(lat, h)]``) with plain-float geodesy (the batch
        evaluates it ~10^4 times per flight; agreement tested to 1e-10 m/s^2)."""
        o = self.origin
        assert o is not None
        lat, lon, h = o.geodetic(np.asarray(p_t, dtype=float))
        return geodesy.gravity_t_scalar(o.C_et, lat, lon, h)

    def h_meas(self, z_geop_m: float, p_t: FloatArray) -> float:
        """Ellipsoidal pressure height (m) of a hypsometric geopotential height."""
        o = self.origin
        assert o is not None
        model = self.cfg.graph.geopotential_model
        if model == "ussa76":
            return fac.ellipsoidal_height_from_geopotential(z_geop_m, o.lat0_rad, "ussa76")
        lat, _, _ = o.geodetic(p_t)
        z0 = fac.geopotential_from_ellipsoidal_height(o.h0_m, lat, "wgs84")
        return fac.ellipsoidal_height_from_geopotential(z0 + (z_geop_m - self._z0_geop), lat,
                                                        "wgs84")

    # -- internals -----------------------------------------------------------------------
    def _empty(self) -> GraphIncrement:
        return GraphIncrement(gtsam.NonlinearFactorGraph(), gtsam.Values(), {})

    def _first(self, frame: TelemetryFrame) -> GraphIncrement:
        cfg = self.cfg
        self.station_id, self.sonde_id = frame.station_id, frame.sonde_id
        st = frame.station
        lat0, lon0 = math.radians(st.lat_deg), math.radians(st.lon_deg)
        self.origin = fac.TangentOrigin.from_geodetic(lat0, lon0, st.h_m)
        self._omega_ie_t = np.asarray(earth.omega_ie_n(lat0), dtype=float)
        year = geomagnetic.decimal_year_from_unix_ns(frame.t_ns)
        self.field = FieldCache(self.origin, year, model=cfg.graph.field_model)
        self._t0_ns = frame.t_ns
        self._p0_pa = frame.p_pa
        # Station height (ellipsoidal) taken as geometric height above MSL for the
        # geopotential reference (geoid undulation neglected: it shifts layer labels only).
        self._z0_geop = float(atmosphere.geometric_to_geopotential(st.h_m))
        self._hyps = atmosphere.HypsometricHeight(frame.p_pa, self._z0_geop, frame.temp_k)
        self.launch.update(frame.t_ns, self._z0_geop)
        self._end_ns = frame.t_ns
        self._tempco_on = frame.sensor_temp_k is not None
        self._mean_temp_prev = float(frame.sensor_temp_k or 0.0)  # T_0, the reference
        self._temp0_k = self._mean_temp_prev

        # alignment from the first frame (static): level + compass, gyro bias guess
        imu = frame.imu
        dv = np.asarray(imu.dv_b_mps, dtype=float)
        dth = np.asarray(imu.dtheta_b_rad, dtype=float)
        T = len(dv) * imu.dt_s
        f_b = dv.sum(axis=0) / T
        theta, gamma = level_alignment(f_b)
        b0 = geomagnetic.geomagnetic_field(lat0, lon0, st.h_m, year)
        m_b, _, _ = mean_magnetometer(frame)
        psi = compass_psi(m_b, theta, gamma, b0.declination_rad)
        C_tb = np.asarray(C_nb_from_euler(psi, theta, gamma))
        self._last_acc = f_b
        self._last_omega = dth.sum(axis=0) / T
        gyro_bias0 = self._last_omega - C_tb.T @ self._omega_ie_t  # static assumption
        gyro_bias0 = np.clip(gyro_bias0, -4.0 * self.noise.gyro_bias_sigma,
                             4.0 * self.noise.gyro_bias_sigma)

        kf = self._new_keyframe(frame, self._z0_geop, prelaunch=True)
        inc = self._empty()
        inc.keyframe = kf
        pose = gtsam.Pose3(gtsam.Rot3(C_tb), np.zeros(3))
        bias_init = gtsam.imuBias.ConstantBias(np.zeros(3), gyro_bias0)
        inc.values.insert(kf.x, pose3=pose)
        inc.values.insert(kf.v, vector=np.zeros(3))
        inc.values.insert(kf.b, constant_bias=bias_init)
        # priors: attitude (tilt, heading in t resolved in body), position, velocity, bias
        pre = cfg.prelaunch
        cov_rot_t = np.diag([pre.initial_tilt_sigma_rad**2, pre.initial_tilt_sigma_rad**2,
                             pre.initial_heading_sigma_rad**2])
        cov_pos_t = np.eye(3) * cfg.prelaunch.position_sigma_m**2
        cov6 = np.zeros((6, 6))
        cov6[:3, :3] = C_tb.T @ cov_rot_t @ C_tb
        cov6[3:, 3:] = C_tb.T @ cov_pos_t @ C_tb
        inc.factors.add(gtsam.PriorFactorPose3(kf.x, pose, gtsam.noiseModel.Gaussian.Covariance(
            cov6)))
        inc.factors.add(gtsam.PriorFactorVector(kf.v, np.zeros(3), gtsam.noiseModel.Isotropic.
                                                Sigma(3, cfg.prelaunch.initial_velocity_sigma_mps)))
        bsig = np.concatenate([self.noise.acc_bias_sigma, self.noise.gyro_bias_sigma])
        if self.gm_on:  # the turn-on bias is its own variable: the in-run sigma remains
            bsig = np.maximum(np.concatenate([self.noise.acc_gm_sigma,
                                              self.noise.gyro_gm_sigma]), 1e-9)
        self._mean_f_prev = f_b
        self._mean_w_prev = self._last_omega
        inc.factors.add(self.bias_factor(None, kf.b, np.zeros(3), np.zeros(3), f_b,
                                         self._last_omega, bsig))
        if cfg.prelaunch.zero_rate:
            # zero-rate update on the first frame (a static sonde at power-on): its mean rate
            # minus the Earth rate is the gyro bias, to sigma sqrt(N^2 / T + (W d_psi)^2)
            # (white noise over the frame, Earth rate through the heading prior). Without it
            # a large turn-on bias (L3G4200D: 15 deg/s) leaves the attitude free by radians
            # until the delayed pre-launch priors arrive, and the smoother diverges.
            zr = np.sqrt(self.noise.gyro_psd / T + (earth.OMEGA_IE_RPS
                                                    * cfg.prelaunch.initial_heading_sigma_rad) ** 2)
            inc.factors.add(gtsam.PriorFactorConstantBias(
                kf.b, bias_init, gtsam.noiseModel.Diagonal.Sigmas(
                    np.concatenate([np.full(3, 1e3), zr]))))
        for key in self.global_keys():
            sigs = self.global_sigmas(key)
            inc.values.insert(key, np.zeros(len(sigs)))
            if key == FIELD_ERROR_KEY and field_error_magnitude_only(cfg, self.noise):
                # along the field only (FactorGraphConfig.graph.estimate_field_error)
                u = b0.b_n_t / np.linalg.norm(b0.b_n_t)  # n = t at the origin
                cov = (np.outer(u, u) * (1.0 - 1e-4) + np.eye(3) * 1e-4) * sigs[0] ** 2
                # smart=False: GTSAM's default tests the off-diagonal entries against an
                # absolute 1e-9 and, with entries of order (150 nT)^2, would keep only
                # the diagonal (an axis-aligned prior, not one along the field)
                noise = gtsam.noiseModel.Gaussian.Covariance(cov, False)
            else:
                noise = gtsam.noiseModel.Diagonal.Sigmas(sigs)
            inc.factors.add(gtsam.PriorFactorVector(key, np.zeros(len(sigs)), noise))
        self._nav = gtsam.NavState(pose, np.zeros(3))
        self._bias = bias_init
        self._start_interval()
        self._measurements(inc, frame, kf, np.zeros(3))
        self._pending.append(_Pending(kf, None))
        self._stamp(inc, kf)
        return inc

    def _new_keyframe(self, frame: TelemetryFrame, z: float, prelaunch: bool) -> Keyframe:
        self._k += 1
        kf = Keyframe(self._k, frame.t_ns, self.t_s(frame.t_ns), frame.p_pa, frame.temp_k, z,
                      prelaunch)
        self._last_kf = kf
        self._recent.append(kf)
        return kf

    def _start_interval(self) -> None:
        assert self._nav is not None
        p_t = np.asarray(self._nav.position())
        v_t = np.asarray(self._nav.velocity())
        spacing = (1.0 / self.cfg.graph.keyframe_rate_hz if self.launch_t_ns is not None
                   else self.cfg.prelaunch.keyframe_s)
        self._params = self.make_imu_params(self.gravity_t(p_t + 0.5 * spacing * v_t))
        self._pim = gtsam.PreintegratedImuMeasurements(self._params, self._bias)
        self._sum_dv = np.zeros(3)
        self._sum_dth = np.zeros(3)
        self._sum_t = 0.0
        self._sum_temp_k = 0.0
        self._n_temp = 0
        self._bias_g = np.asarray(self._bias.gyroscope())
        self._R_acc = gtsam.Rot3()
        self._theta = np.zeros(3)

    def _feed(self, acc: FloatArray, omega: FloatArray, dt: float) -> None:
        """Integrate one step with the rotation made exact (see :meth:`_integrate`)."""
        assert self._pim is not None
        b_g = self._bias_g
        w = omega - b_g
        R_new = self._R_acc.compose(gtsam.Rot3.Expmap(w * dt))
        th_new = np.asarray(gtsam.Rot3.Logmap(R_new))
        if math.sqrt(th_new.dot(th_new)) < 3.0:  # |theta'| (np.linalg.norm's sum, cheaper)
            w_eff = gtsam.Rot3.ExpmapDerivative(self._theta) @ (th_new - self._theta) / dt
            self._theta = th_new
        else:  # near pi the log is ambiguous: plain Euler step (never on a sonde at 1 Hz)
            w_eff = w
            self.diagnostics["rotation_steps_uncorrected"] = int(
                self.diagnostics.get("rotation_steps_uncorrected") or 0) + 1
            self._theta = self._theta + np.asarray(
                np.linalg.solve(gtsam.Rot3.ExpmapDerivative(self._theta), w)) * dt
        self._R_acc = R_new
        self._pim.integrateMeasurement(acc, w_eff + b_g, dt)

    def _feed_block(self, acc: FloatArray, omega: FloatArray, dt: float) -> None:
        """:meth:`_feed` for each row of ``acc``, ``omega`` (n, 3), with the same
        arithmetic, element by element: ``(omega - b_g) dt``, ``J_r(theta) (theta' -
        theta) / dt`` (a stacked product) and ``omega_eff + b_g`` are taken for the block
        at once, after the rotation chain (which does not depend on the
        preintegration), then the ``n`` ``integrateMeasurement`` calls. A block whose
        ``|theta'|`` comes within 2e-3 rad of :meth:`_feed`'s switch to the Euler step
        (3 rad) runs :meth:`_feed`'s loop instead."""
        pim = self._pim
        assert pim is not None
        n = len(acc)
        b_g = self._bias_g
        w = omega - b_g
        w_dt = w * dt
        expmap, logmap = gtsam.Rot3.Expmap, gtsam.Rot3.Logmap
        R = self._R_acc
        th = np.empty((n + 1, 3))
        th[0] = self._theta
        for j in range(n):
            R = R.compose(expmap(w_dt[j]))
            th[j + 1] = logmap(R)
        if bool(((th[1:] * th[1:]).sum(axis=1) < 2.998**2).all()):
            dexp = gtsam.Rot3.ExpmapDerivative
            # J_r as GTSAM returns it, column-major: the stacked product then takes the
            # same BLAS path as J_r @ d on one matrix (a row-major copy differs by an ulp)
            J = np.array([dexp(t).T for t in th[:n]]).transpose(0, 2, 1)
            w_eff = np.matmul(J, (th[1:] - th[:n])[:, :, None])[:, :, 0] / dt
            self._R_acc = R
            self._theta = th[n].copy()
            w_eff += b_g
            integrate = pim.integrateMeasurement
            for j in range(n):
                integrate(acc[j], w_eff[j], dt)
            return
        for j in range(n):
            self._feed(acc[j], omega[j], dt)

    def _integrate(self, frame: TelemetryFrame) -> None:
        """Add the frame's increments to the open interval's preintegration.

        GTSAM 4.3's (tangent-space) preintegration advances the rotation by one Euler step
        ``theta += dexp^-1(theta) omega dt``; for a spinning sonde that accumulates 0.9 mrad
        over 5 s at 0.3 rad/s (measured against the exact composition of the increments).
        Each step is therefore fed the rate ``omega_eff = J_r(theta) (theta' - theta)/dt``
        with ``theta' = Log(Exp(theta) Exp(omega dt))``, which makes GTSAM's rotation equal
        the exact product of the increments (``J_r`` = ``Rot3.ExpmapDerivative``); the
        velocity still uses the rotation at the start of each increment, as the increments
        are defined.
        """
        imu = frame.imu
        dt = imu.dt_s
        n = len(imu.dv_b_mps)
        start_ns = frame.t_ns - int(round(n * dt * _NS))
        assert self._pim is not None and self._params is not None
        gap_s = (start_ns - self._end_ns) / _NS
        if gap_s > 0.5 * dt:
            # telemetry gap: coast with the last frame's mean rate and specific force, with
            # the white noise inflated to 1 m/s^2 and 0.1 rad/s per sqrt(Hz) over the gap
            self.diagnostics["gaps"] = int(self.diagnostics["gaps"] or 0) + 1
            self.diagnostics["gap_s"] = float(self.diagnostics["gap_s"] or 0.0) + gap_s
            acc_cov = self._params.getAccelerometerCovariance()
            gyr_cov = self._params.getGyroscopeCovariance()
            self._params.setAccelerometerCovariance(np.eye(3) * 1.0)
            self._params.setGyroscopeCovariance(np.eye(3) * 0.01)
            steps = max(1, int(math.ceil(gap_s / dt)))
            for _ in range(steps):
                self._feed(self._last_acc, self._last_omega, gap_s / steps)
            self._sum_dv += self._last_acc * gap_s
            self._sum_dth += self._last_omega * gap_s
            self._sum_t += gap_s
            self._params.setAccelerometerCovariance(acc_cov)
            self._params.setGyroscopeCovariance(gyr_cov)
        dv_b = np.asarray(imu.dv_b_mps, dtype=float)
        dth_b = np.asarray(imu.dtheta_b_rad, dtype=float)
        dv = dv_b / dt
        dth = dth_b / dt
        self._feed_block(dv, dth, dt)
        self._sum_dv += dv_b.sum(axis=0)
        self._sum_dth += dth_b.sum(axis=0)
        self._sum_t += n * dt
        self._last_acc = dv.mean(axis=0)
        self._last_omega = dth.mean(axis=0)
        self._end_ns = frame.t_ns
        if frame.sensor_temp_k is not None:
            self._sum_temp_k += frame.sensor_temp_k
            self._n_temp += 1

    def _keyframe(self, frame: TelemetryFrame, z: float,
                  inc: GraphIncrement | None = None) -> GraphIncrement:
        assert self._pim is not None and self._nav is not None and self._last_kf is not None
        prev = self._last_kf
        kf = self._new_keyframe(frame, z, prelaunch=self.launch_t_ns is None)
        if inc is None:
            inc = self._empty()
        inc.keyframe = kf
        pim = self._pim
        imu_factor = gtsam.ImuFactor(prev.x, prev.v, kf.x, kf.v, kf.b, pim)
        inc.factors.add(imu_factor)
        dt_int = max(self._sum_t, 1e-9)
        f_bar, w_bar = self._sum_dv / dt_int, self._sum_dth / dt_int
        rw_psd = self._rw_psd
        dt_kf = max(kf.t_s - prev.t_s, 1e-3)
        phi = self.gm_phi(dt_kf)
        d_temp_k: float | FloatArray = 0.0
        sf_temp: FloatArray | None = None
        if self.tempco_on:
            rw_psd = np.maximum(rw_psd - self._rw_tc_psd, 1e-16)
            # a keyframe interval without a temperature reading keeps the previous mean
            t_bar = (self._sum_temp_k / self._n_temp if self._n_temp
                     else self._mean_temp_prev)
            d_temp_k = (t_bar - self._temp0_k) - phi * (self._mean_temp_prev - self._temp0_k)
            # the scale-factor coefficients' regressor: the interval's mean input times its
            # temperature change (the bias term S_T x_bar (T_bar - T_ref))
            sf_temp = (np.concatenate([f_bar, w_bar]) * (t_bar - self._temp0_k)
                       - phi * np.concatenate([self._mean_f_prev, self._mean_w_prev])
                       * (self._mean_temp_prev - self._temp0_k))
            self._mean_temp_prev = t_bar
        rw = np.sqrt(rw_psd * dt_kf)
        gm = phi < 1.0
        if gm.any():  # exact discretisation: sigma_GM^2 (1 - phi^2)
            rw[gm] = np.maximum(self._gm_sig[gm] * np.sqrt(1.0 - phi[gm] ** 2),
                                math.sqrt(1e-16 * dt_kf))
        inc.factors.add(self.bias_factor(prev.b, kf.b, self._mean_f_prev, self._mean_w_prev,
                                         f_bar, w_bar, rw, d_temp_k, phi, sf_temp))
        self._mean_f_prev, self._mean_w_prev = f_bar, w_bar
        assert self._params is not None
        inc.imu = (imu_factor, self._params)
        nav = pim.predict(self._nav, self._bias)
        pose = nav.pose()
        vel = np.asarray(nav.velocity())
        h_meas = self.h_meas(z, np.asarray(pose.translation()))
        kf.h_meas_m = h_meas
        # by keyword: pybind then skips the overloads of other argument names at once
        # (a ConstantBias by position: ~120 us, it tries 43 overloads before its own)
        inc.values.insert(kf.x, pose3=pose)
        inc.values.insert(kf.v, vector=vel)
        inc.values.insert(kf.b, constant_bias=self._bias)
        self._nav = gtsam.NavState(pose, vel)
        self._measurements(inc, frame, kf, np.asarray(pose.translation()), h_meas)
        if kf.prelaunch:
            self._pending.append(_Pending(kf, prev))
        elif (self.cfg.graph.wind_prior and self.launch_t_ns is not None
              and prev.t_ns >= self.launch_t_ns):
            self._add_wind_prior(inc, prev, kf)
        self._release_due(inc, frame.t_ns)
        self._stamp(inc, kf)
        self._start_interval()
        return inc

    def _measurements(self, inc: GraphIncrement, frame: TelemetryFrame, kf: Keyframe,
                      p_t: FloatArray, h_meas: float | None = None) -> None:
        assert self.origin is not None and self.field is not None
        if h_meas is None:
            h_meas = self.h_meas(kf.z_geop_m, p_t)
            kf.h_meas_m = h_meas
        # GNSS integrity (spoofed / degraded / no-fix GNSS screened out before its factors)
        from inswind.estimators.gnss_integrity import screen_gnss
        frame = screen_gnss(self, frame, kf, p_t, h_meas)
        ctx = MeasurementContext(self.cfg, self.noise, self.origin, kf, frame, p_t, h_meas,
                                 self._p0_pa, self.field, self.scale)
        for name in self.cfg.measurements:
            inc.records.extend(MEASUREMENT_FACTORIES[name](ctx))

    def _stamp(self, inc: GraphIncrement, kf: Keyframe | None) -> None:
        t = self.t_s(self._end_ns) if kf is None else kf.t_s
        if kf is not None:
            for key in (kf.x, kf.v, kf.b):
                inc.timestamps[key] = kf.t_s
        for key in self.global_keys():
            inc.timestamps[key] = t

    def _add_prelaunch_priors(self, inc: GraphIncrement, p: _Pending) -> None:
        cfg = self.cfg
        kf = p.kf
        inc.factors.add(gtsam.PriorFactorVector(
            kf.v, np.zeros(3),
            gtsam.noiseModel.Isotropic.Sigma(3, cfg.prelaunch.zero_velocity_sigma_mps)))
        if kf.index > 0:
            inc.factors.add(gtsam.GPSFactor(kf.x, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(
                3, cfg.prelaunch.position_sigma_m)))
        if cfg.prelaunch.zero_rate and p.prev is not None:
            dt = kf.t_s - p.prev.t_s
            sig = np.concatenate([np.full(3, cfg.prelaunch.zero_rate_sigma_rps * dt),
                                  np.full(3, 1.0)])
            inc.factors.add(gtsam.BetweenFactorPose3(p.prev.x, kf.x, gtsam.Pose3(),
                                                     gtsam.noiseModel.Diagonal.Sigmas(sig)))
        n = self.diagnostics
        n["prelaunch_priors"] = int(n["prelaunch_priors"] or 0) + 1

    def _release_due(self, inc: GraphIncrement, t_ns: int) -> None:
        guard_ns = int(self.cfg.prelaunch.guard_s * _NS)
        keep: list[_Pending] = []
        for p in self._pending:
            if t_ns - p.kf.t_ns >= guard_ns:
                self._add_prelaunch_priors(inc, p)
            else:
                keep.append(p)
        self._pending = keep

    def _on_launch(self, inc: GraphIncrement) -> None:
        assert self.launch_t_ns is not None
        t_l = self.launch_t_ns
        margin_ns = int(self.cfg.prelaunch.launch_margin_s * _NS)
        keep: list[_Pending] = []
        dropped = 0
        for p in self._pending:
            if p.kf.t_ns < t_l - margin_ns:
                keep.append(p)
            else:
                dropped += 1
        for p in keep:
            self._add_prelaunch_priors(inc, p)
        self._pending = []
        d = self.diagnostics
        d["prelaunch_priors_dropped"] = dropped
        # priors already released for keyframes after the (back-dated) launch: counted
        late = sum(1 for kf in self._recent if kf.t_ns >= t_l - margin_ns and kf.prelaunch
                   and self._end_ns - kf.t_ns >= int(self.cfg.prelaunch.guard_s * _NS))
        d["prelaunch_priors_after_launch"] = late
        for kf in self._recent:
            if kf.t_ns >= t_l:
                kf.prelaunch = False
        if self.cfg.graph.wind_prior:
            post = [kf for kf in self._recent if kf.t_ns >= t_l]
            for a, b in zip(post[:-1], post[1:], strict=False):
                self._add_wind_prior(inc, a, b)

    def _add_wind_prior(self, inc: GraphIncrement, a: Keyframe, b: Keyframe) -> None:
        cfg = self.cfg
        inc.factors.add(fac.make_gauss_markov_velocity_factor(
            a.v, b.v, b.t_s - a.t_s, cfg.graph.wind_prior_sigma_mps, cfg.graph.wind_prior_tau_s))
        d = self.diagnostics
        d["wind_prior_factors"] = int(d["wind_prior_factors"] or 0) + 1
