"""Factor-graph construction for the ``fgo`` estimator: one builder for live and batch.

:class:`GraphBuilder` turns telemetry frames, in time order, into *increments* of a GTSAM
factor graph (new factors, initial values of the new variables and their timestamps).
The live estimator feeds them to a fixed-lag smoother, the batch estimator appends them
to one graph for the whole flight; both use this module unchanged
(:mod:`inswind.estimators.fgo`).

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
the gyro, whose datasheet sigma is non-zero, each divided by that sigma).

Factors
-------
* ``ImuFactor`` between consecutive keyframes ``k-1, k`` with the bias ``B(k)``. The
  frame's ten increments are integrated as ``measuredAcc = dv_b / dt`` and
  ``measuredOmega = dtheta_b / dt`` (GTSAM integrates the velocity with the rotation at
  the *start* of each step, matching the increments' resolution in the body frame at the
  start of the increment). Noise and bias random walk come from the datasheet suite
  (:class:`SensorNoise`), never from truth.
* **Bias evolution with the axis errors** (:func:`~inswind.estimators.factors.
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
  *Approximation (stated):* gravity is evaluated at the estimate and its Jacobian with
  respect to position is ignored. That Jacobian is the Schuler coupling, ``g/R`` =
  1.54e-6 s^-2 per metre of horizontal position error: a 1 km position error tilts gravity
  by 0.16 mrad, i.e. 1.5 mm/s^2, which integrates to 0.9 m/s over 10 minutes if the
  position error persisted that long. The batch solver re-evaluates gravity at its
  solution and solves again (``batch_refresh_passes``), which removes it to first order;
  the live smoother evaluates it at the latest smoothed estimate. The centrifugal term is
  inside normal gravity, so GTSAM's second-order Coriolis option stays off.
* **Pressure height** (:func:`~inswind.estimators.factors.pressure_height_error`): the
  hypsometric height from the station (measured temperature; standard atmosphere where
  it is missing), converted from geopotential to ellipsoidal height, against the exact
  ellipsoidal height of ``p_t``. Sigma from :func:`~inswind.estimators.factors.
  pressure_height_sigma_m` with the suite's barometer noise and offset.
* **Magnetometer** (:func:`~inswind.estimators.factors.magnetometer_error`): the frame's
  samples de-rotated to the keyframe's body frame with the gyro increments and averaged,
  against the WMM field at the estimated position, linearised
  there in position (``mag_field_gradient``: ``b_t + G (p_t - p_0)``, ``G = d b_t / d p_t``
  the local level's rotation with position plus the field's own gradient); optional
  hard-iron and field-model-error variables. It constrains 2 of 3 attitude DOF.
* Pre-launch: zero-velocity priors, a position prior at the station and optionally a
  zero-rotation between keyframes (the simulator's pre-launch is static), applied only
  ``prelaunch_guard_s`` after the keyframe, and dropped for keyframes after the launch time
  that the :class:`~inswind.estimators.launch.LaunchDetector` finds in the pressure
  heights (data, never truth). Pre-launch keyframes are sparser (``prelaunch_keyframe_s``).
* Optional wind prior (``wind_prior``, off by default): a first-order Gauss-Markov model of
  the horizontal velocity between post-launch keyframes: climatology, not a measurement.
* GNSS velocity and position factors when a frame carries a fix; ground-tracking angles
  (and radar range) when it carries a ``tracking`` block.

Extensibility: measurement factors are made by functions registered by name
(:func:`register_measurement`, :data:`MEASUREMENT_FACTORIES`); the config's
``measurements`` tuple chooses which run; ``tracking`` (radio-theodolite angles and
radar range, :func:`~inswind.estimators.factors.make_tracking_factor`) joined that way.

Adaptive noise ("adaptive" in the paper's sense): robust kernels on barometer and
magnetometer (``robust_kernel``) and a running robust scale of the whitened residuals per
sensor (:class:`AdaptiveNoise`) that rescales those sensors' sigmas within stated bounds.
"""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators import factors as fac
from inswind.estimators.launch import LaunchConfig, LaunchDetector
from inswind.estimators.layers import LayerConfig
from inswind.estimators.mag_block import MagnetometerParams
from inswind.models import atmosphere, earth, geomagnetic
from inswind.models.attitude import C_nb_from_euler, compass_psi, level_alignment
from inswind.models.sensors import (
    CALIBRATIONS,
    Calibration,
    SensorSuite,
    get_suite,
    residual_suite,
)

__all__ = [
    "X",
    "V",
    "B",
    "HARD_IRON_KEY",
    "FIELD_ERROR_KEY",
    "MAG_AXIS_ERROR_KEY",
    "IMU_AXIS_KEY",
    "IMU_TEMPCO_KEY",
    "axis_error_mask",
    "SensorNoise",
    "FactorGraphConfig",
    "Keyframe",
    "MeasurementRecord",
    "MeasurementContext",
    "GraphIncrement",
    "MEASUREMENT_FACTORIES",
    "register_measurement",
    "AdaptiveNoise",
    "FieldCache",
    "field_gradient",
    "GraphBuilder",
]

FloatArray = NDArray[np.float64]
_NS = 1_000_000_000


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


# --- sensor noise from the datasheet suite -------------------------------------------------
def axis_error_mask(scale_factor_sigma: float, misalignment_sigma_rad: float) -> FloatArray:
    """Prior 1-sigma of a triad's 3 x 3 axis-error matrix ``K = S + M`` (row-major, 9):
    the scale-factor sigma on the diagonal, the misalignment sigma off it (0: not a
    variable)."""
    sig = np.full((3, 3), float(misalignment_sigma_rad))
    np.fill_diagonal(sig, float(scale_factor_sigma))
    return sig.reshape(9)


@dataclass(frozen=True)
class SensorNoise:
    """Noise and priors of the sensors as the graph models it (SI, per axis where (3,)).

    Attributes
    ----------
    acc_psd, gyro_psd : ndarray (3,)
        White-noise PSD (density squared) of accelerometer ((m/s^2)^2/Hz) and gyro
        ((rad/s)^2/Hz), including output quantisation (``lsb^2 / 12`` per sample).
    acc_bias_rw_psd, gyro_bias_rw_psd : ndarray (3,)
        PSD of the bias random walk between keyframes (the bias-evolution factors).
    acc_bias_sigma, gyro_bias_sigma : ndarray (3,)
        1-sigma of the bias at power-up (prior on the first keyframe's bias).
    acc_axis_sigma, gyro_axis_sigma : ndarray (9,)
        Prior 1-sigma of the triads' axis-error matrices ``K = S + M`` (row-major; the
        scale-factor sigma on the diagonal, misalignment off it), variables of the graph
        (``IMU_AXIS_KEY``) where non-zero.
    mag_sample_sigma_t : float
        Per-sample magnetometer white noise (T).
    mag_axis_error_t : float
        Scale-factor / misalignment error of the magnetometer at the local field (T) when
        it is not a variable, treated as white (a simplification: it is body-fixed).
    baro_sigma_pa, baro_bias_sigma_pa : float
        Pressure white noise (incl. quantisation) and offset 1-sigma (Pa).
    acc_tempco_sigma, gyro_tempco_sigma : ndarray (3,)
        Datasheet 1-sigma of the bias temperature coefficients (m/s^2/K, rad/s/K), the
        priors of ``IMU_TEMPCO_KEY`` where non-zero (no calibration removes them).
    acc_bias_rw_tempco_psd, gyro_bias_rw_tempco_psd : ndarray (3,)
        The share of ``*_bias_rw_psd`` that stands for the temperature drift; the graph
        removes it when the temperature coefficients are variables.
    acc_gm_sigma, gyro_gm_sigma : ndarray (3,)
        Stationary 1-sigma of the datasheet's first-order Gauss-Markov in-run bias.
    acc_gm_tau_s, gyro_gm_tau_s : float
        Its correlation time (s; 0: no Gauss-Markov term).
    acc_bias_rw_other_psd, gyro_bias_rw_other_psd : ndarray (3,)
        The share of ``*_bias_rw_psd`` that is neither Gauss-Markov nor temperature drift
        (the datasheet's rate random walk): with it the bias is kept a random walk.
    acc_turn_on_sigma, gyro_turn_on_sigma : ndarray (3,)
        1-sigma of the bias's constant part at power-up: the calibration's residual
        turn-on bias with the temperature offset on the ground,
        ``sqrt(b_on^2 + (tempco * dT_ground)^2)`` (``*_bias_sigma`` adds the in-run
        sigma to it).
    """

    acc_psd: FloatArray
    gyro_psd: FloatArray
    acc_bias_rw_psd: FloatArray
    gyro_bias_rw_psd: FloatArray
    acc_bias_sigma: FloatArray
    gyro_bias_sigma: FloatArray
    acc_axis_sigma: FloatArray
    gyro_axis_sigma: FloatArray
    mag_sample_sigma_t: float
    mag_axis_error_t: float
    baro_sigma_pa: float
    baro_bias_sigma_pa: float
    acc_tempco_sigma: FloatArray = field(default_factory=lambda: np.zeros(3))
    gyro_tempco_sigma: FloatArray = field(default_factory=lambda: np.zeros(3))
    acc_bias_rw_tempco_psd: FloatArray = field(default_factory=lambda: np.zeros(3))
    gyro_bias_rw_tempco_psd: FloatArray = field(default_factory=lambda: np.zeros(3))
    acc_gm_sigma: FloatArray = field(default_factory=lambda: np.zeros(3))
    gyro_gm_sigma: FloatArray = field(default_factory=lambda: np.zeros(3))
    acc_gm_tau_s: float = 0.0
    gyro_gm_tau_s: float = 0.0
    acc_bias_rw_other_psd: FloatArray = field(default_factory=lambda: np.zeros(3))
    gyro_bias_rw_other_psd: FloatArray = field(default_factory=lambda: np.zeros(3))
    acc_turn_on_sigma: FloatArray = field(default_factory=lambda: np.zeros(3))
    gyro_turn_on_sigma: FloatArray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_suite(
        cls,
        suite: SensorSuite,
        calibration: Calibration,
        internal_temp_rate_k_per_s: float = 0.0325,
        drift_horizon_s: float = 300.0,
        ground_temp_offset_k: float = 15.0,
        internal_temp_change_k: float = 30.0,
        field_t: float = 50e-6,
    ) -> SensorNoise:
        """Map datasheet values (:mod:`inswind.models.sensors`) and the calibration
        residuals (:func:`inswind.models.sensors.residual_spec`) to the graph's noise.

        * White noise: ``N^2 + lsb^2 / (12 odr)`` per axis (quantisation of each output
          sample is white at the output rate).
        * Bias random walk PSD: ``2 sigma_GM^2 / tau`` (the driving noise of the
          datasheet's first-order Gauss-Markov bias instability) ``+ K^2`` (rate random
          walk) ``+ (tempco * dT/dt)^2 * T_h``: the bias temperature coefficient with the
          sensor temperature falling at ``internal_temp_rate_k_per_s`` (assumed: the
          tropospheric lapse rate 6.5 K/km at the nominal 5 m/s ascent, 0.0325 K/s; an
          upper bound for an IMU inside the housing), expressed as the random walk that
          reaches the same drift ``tempco * dT/dt * T_h`` over ``drift_horizon_s`` (300 s,
          the time scale over which pressure and magnetometer re-observe the biases; a
          random walk matched at one hour would be far too loose at one minute). When the
          frames carry the sensor temperature the coefficients are variables instead, with
          ``bias_tempco_per_k`` as prior, and this share is dropped.
          With ``FactorGraphConfig.bias_gauss_markov`` a triad whose driving noise is the
          Gauss-Markov term alone (no rate random walk, the temperature share removed by
          the temperature-coefficient variable or zero) keeps the datasheet's process
          instead: ``acc_gm_sigma``/``acc_gm_tau_s`` (:class:`GraphBuilder`).
        * Bias at power-up: ``sqrt(b_on^2 + sigma_GM^2 + (tempco * dT_ground)^2)`` with
          ``b_on`` the calibration's residual turn-on bias; ``dT_ground`` =
          ``ground_temp_offset_k`` between the datasheet 25 degC and the sonde's internal
          temperature on the ground (assumed).
        * Scale factor and misalignment (the calibration's residuals): variables of the
          graph, a 3 x 3 matrix per triad with these sigmas as prior (``acc_axis_sigma``,
          ``gyro_axis_sigma``); see :class:`GraphBuilder` for how they enter.
        * Magnetometer: per-sample ``N sqrt(odr)`` with quantisation; the residual
          scale-factor and misalignment sigmas times the field magnitude ``field_t``
          (used as white noise when the axis-error variable is off).
        * Barometer: ``noise_sigma`` with quantisation; the residual offset combined with
          ``tempco * internal_temp_change_k``.
        """
        res = residual_suite(suite, calibration)

        def triad(spec, cal_spec):  # type: ignore[no-untyped-def]
            white = spec.white_psd_xyz()
            rw = np.full(3, spec.bias_rw_density**2) + spec.gm_drive_psd()
            rw_tc = np.full(3, (spec.bias_tempco_per_k * internal_temp_rate_k_per_s) ** 2
                            * drift_horizon_s)
            rw += rw_tc
            on = cal_spec.turn_on_bias_sigma_xyz()
            b0_sq = (on**2 + spec.bias_instability_sigma**2
                     + (spec.bias_tempco_per_k * ground_temp_offset_k) ** 2)
            axis = axis_error_mask(cal_spec.scale_factor_sigma, cal_spec.misalignment_sigma_rad)
            tc = np.full(3, spec.bias_tempco_per_k)
            gm = (np.full(3, spec.bias_instability_sigma), spec.bias_tau_s
                  if spec.bias_instability_sigma > 0.0 else 0.0,
                  np.full(3, spec.bias_rw_density**2),
                  np.maximum(np.sqrt(on**2 + (spec.bias_tempco_per_k * ground_temp_offset_k)
                                     ** 2), 1e-9))
            return (white, np.maximum(rw, 1e-16), np.maximum(np.sqrt(b0_sq), 1e-9), axis,
                    tc, rw_tc), gm

        (a_w, a_rw, a_b, a_ax, a_tc, a_rwtc), a_gm = triad(suite.accel, res.accel)
        (g_w, g_rw, g_b, g_ax, g_tc, g_rwtc), g_gm = triad(suite.gyro, res.gyro)
        mag = suite.mag
        mag_sample = float(mag.sample_sigma_xyz().max())
        mag_axis = math.hypot(res.mag.scale_factor_sigma, res.mag.misalignment_sigma_rad
                              ) * field_t
        baro = suite.baro
        baro_sigma = baro.sample_sigma()
        baro_bias = math.hypot(res.baro.turn_on_bias_sigma,
                               baro.bias_tempco_per_k * internal_temp_change_k)
        # floors keep an error-free datasheet (e.g. "paper_implied") numerically usable
        return cls(np.maximum(a_w, 1e-5**2), np.maximum(g_w, 1e-8**2), a_rw, g_rw, a_b, g_b,
                   a_ax, g_ax, max(mag_sample, 1e-9), mag_axis, max(baro_sigma, 1e-2),
                   baro_bias, a_tc, g_tc, a_rwtc, g_rwtc,
                   acc_gm_sigma=a_gm[0], gyro_gm_sigma=g_gm[0], acc_gm_tau_s=a_gm[1],
                   gyro_gm_tau_s=g_gm[1], acc_bias_rw_other_psd=a_gm[2],
                   gyro_bias_rw_other_psd=g_gm[2], acc_turn_on_sigma=a_gm[3],
                   gyro_turn_on_sigma=g_gm[3])


# --- configuration -------------------------------------------------------------------------
@dataclass(frozen=True)
class FactorGraphConfig:
    """Configuration of the factor-graph estimator (graph building and solving).

    Attributes
    ----------
    calibration : {"none", "ground_calibrated", "factory"}
        What the ground station knows about the sonde's calibration (required): the
        constant-error priors are the residuals it leaves
        (:func:`inswind.models.sensors.residual_suite`).
    sensor_suite : str or SensorSuite
        Datasheet suite (:func:`inswind.models.sensors.get_suite` name or a suite).
    mode : {"fixed_lag", "batch"}
        Live fixed-lag smoothing or full-flight batch (replay).
    keyframe_rate_hz : float
        Keyframes per second after launch (<= the 1 Hz frame rate).
    prelaunch_keyframe_s : float
        Keyframe spacing before launch (s).
    lag_s : float
        Fixed-lag smoother window (s).
    marginalize_every_s : float
        Fixed-lag: keys leave the window in blocks of this many seconds (the smoother sees
        keyframe times rounded down to the block), so the window spans ``lag_s`` to
        ``lag_s + marginalize_every_s``. Marginalising the oldest keyframe makes iSAM2
        re-eliminate the whole chain from that leaf to the newest keys (cost proportional
        to the lag); doing it once a block instead of once a keyframe divides that cost
        by the keyframes per block. 0 marginalises every keyframe.
    robust_kernel : {"huber", "cauchy"} or None
        M-estimator on barometer and magnetometer factors.
    adaptive_noise : bool
        Rescale barometer/magnetometer sigmas by the running robust scale of their
        whitened residuals, within ``adaptive_bounds``.
    adaptive_window, adaptive_min_samples : int
        Residuals kept per sensor / needed before rescaling.
    adaptive_bounds : (float, float)
        Limits of the scale factor on the nominal sigma. The default never shrinks a
        sigma below the datasheet value (measured: letting it shrink to 0.5 on the
        simulator's cleaner-than-nominal data made layer winds slightly worse).
    wind_prior : bool
        Gauss-Markov prior on horizontal velocity after launch (climatology, reported).
    wind_prior_sigma_mps, wind_prior_tau_s : float
        Its stationary sigma and correlation time (physics note: 10 m/s, 600 s).
    measurements : tuple of str
        Names in :data:`MEASUREMENT_FACTORIES` to use when a frame carries the data.
    estimate_hard_iron : bool
        Add the body-frame magnetometer offset as a variable.
    hard_iron_sigma_t : float
        Its prior 1-sigma (T): the sonde's platform hard iron (assumed 1 uT; the HMC5883L
        datasheet gives no offset).
    estimate_mag_axis_error : bool
        Without ground calibration, estimate the magnetometer's scale-factor and
        misalignment errors as a flight-constant 3 x 3 matrix (prior: the residual
        sigmas the calibration leaves) instead of folding them into white noise per
        keyframe (they are body-fixed, so white noise lets many keyframes average them
        away). The spin modulates them, which makes them observable, and with them the
        tilt the magnetometer carries: that is what separates the accelerometer bias
        from the tilt the static alignment absorbed it into. Measured
        (``benchmarks/fgo_bound_check.py``, calibration ``none``, ``table2_30mps_090``,
        seeds 1-2, live, RMS per-component error at 300 / 600 / 1800 / 3600 s):
        industrial parts 10.4 / 22.4 / 138 / 1627 m/s without, 4.3 / 5.7 / 22.8 / 206
        m/s with; tactical parts 2.3 / 3.1 / 4.4 / 31.5 m/s without, 3.0 / 5.7 / 14.4 /
        99.9 m/s with (the last with a reported sigma of 8.8 m/s: late in the flight the
        live smoother runs away with the variable, a flight constant in the fixed-lag
        window as the field-error direction is, ``estimate_field_error``; open). Off by
        default for its cost: a Python factor on a 9-dimensional constant that joins
        every clique of the window (``benchmarks/estimators.py``, tactical hour,
        fixed-lag: per frame median 1.9 -> 5.9 ms, p99 15 -> 75 ms on a loaded machine;
        the batch's live pass pays the same).
    estimate_field_error : bool
        Add the constant error of the model field as a variable ``db_t`` (Vector3 in
        ``t``). Where the calibration leaves the magnetometer axis errors smaller at the
        field than ``field_model_sigma_t`` (``ground_calibrated``, ``factory``;
        :func:`field_error_magnitude_only`) its prior is
        ``field_model_sigma_t`` along the launch-site model field and ``1e-2`` of that
        across it (the magnitude only): a direction error of the model field is a
        rotation of the field, which the magnetometer factor cannot tell from a rotation
        of the sonde (only the attitude's other observations separate them); as a free
        3-vector it let the fixed-lag smoother, which keeps the constant in its window for
        the whole flight and folds every keyframe's information into it at shifting
        linearisation points, carry it steadily off (error-free simulated flight,
        launch-site field model: -210 nT after 1600 s, the wind 1.2 m/s rms off); left
        out, WMM's declination uncertainty (~0.3 deg) is a heading bias the reported
        sigmas do not include (a simplification). Otherwise (``none``) the prior
        is ``field_model_sigma_t`` per axis: the direction then also stands in for the
        spin-averaged effect of the magnetometer's body-fixed scale-factor and
        misalignment errors (a change of the apparent inclination) when those are not a
        variable (``estimate_mag_axis_error``); measured on ``tac`` (900 s, live), 3-D
        prior against magnitude-only: 2.0 / 3.6 against 7.6 / 12.7 m/s RMS
        per-component error at 300 / 600 s.
    mag_field_gradient : bool
        Give the magnetometer factor the model field's position Jacobian: the field at
        the pose is ``b_t(p_0) + G (p_t - p_0)`` with ``G = d b_t / d p_t`` at the position
        ``p_0`` where the factor is made (:func:`field_gradient`: central differences
        over 5 km; mostly the rotation of the local level with position, ``|b| / R`` ~ 8
        nT/km, plus the field's own gradient of a few nT/km). Off, the field is taken as
        ``b_t(p_0)`` wherever the pose is: a horizontal position error ``dp`` then reads
        as a rotation of the field by ``dp / R``, which the factor can only explain by
        turning the sonde by as much: the position error becomes an attitude error, and
        the live fixed-lag smoother ran away late in the flight
        (docs/live-smoother.md: tactical ``factory`` seed 2, the newest keyframe's
        velocity 82 m/s off at 3590 s after launch without it, 3.3 m/s with it). The
        batch's vectorised magnetometer block carries the same Jacobian
        (:class:`~inswind.estimators.mag_block.MagnetometerParams`).
    field_model_sigma_t : float
        Its prior 1-sigma along the field (T); WMM2025 uncertainty is ~100-160 nT per
        component.
    mag_disturbance_t : float
        White 1-sigma per keyframe and axis for the sonde's own fields (T, assumed).
    field_model : {"wmm", "launch_site"}
        ``wmm``: WMM2025 at the estimated position (real flights). ``launch_site``: the
        launch-site WMM field held constant in the local-level frame at the sonde,
        ``b_t = C_tn(p_t) b_n(origin)`` -- the simplification of a simulator that does not
        vary the field along the path (over 10 km of ascent the real field changes by
        ~200 nT, a 4 mrad tilt if ignored).
    baro_model_floor_m, baro_model_frac : float
        Hypsometric model error: floor (m) plus fraction of the height above the station.
    baro_factor : {"linearised", "exact"}
        ``linearised``: the native GTSAM form of the pressure-height factor, exact at the
        position where it is made (:func:`~inswind.estimators.factors.
        make_linearised_pressure_height_factor`); ``exact``: the Python custom factor with
        the exact ellipsoidal height at every evaluation (the reference).
    geopotential_model : {"ussa76", "wgs84"}
        Geopotential -> ellipsoidal height conversion of the pressure height.
    zero_velocity_sigma_mps, prelaunch_position_sigma_m : float
        Pre-launch priors.
    prelaunch_zero_rate : bool
        Zero rotation between pre-launch keyframes (a static sonde), and a zero-rate
        update of the gyro bias from the first frame.
    zero_rate_sigma_rps : float
        Its 1-sigma as a rate (rad/s).
    prelaunch_guard_s : float
        Pre-launch priors wait this long (must exceed the launch detection delay).
    launch_margin_s : float
        Pre-launch priors are dropped for keyframes later than the detected (back-dated)
        launch time minus this margin (the back-dating is uncertain by a few seconds).
    initial_tilt_sigma_rad, initial_heading_sigma_rad : float
        Prior on the first attitude from level alignment and compass.
    initial_velocity_sigma_mps : float
        Prior on the first velocity.
    keep_samples : bool
        Keep every final per-keyframe wind in ``FactorGraphEstimator.samples`` (tests,
        plots); the registry (replay, evaluation, service) turns it off so that memory
        stays flat over a long flight (~180 B per keyframe otherwise).
    layer, launch : LayerConfig, LaunchConfig
    covariance_keys_per_layer : int
        Velocity keys spread through a layer for its mean covariance.
    covariance_spread_frames : int
        Fixed-lag: the frames over which a provisional layer's joint marginal is spread
        (``ConsistentMarginals.start``): the layer enters the provisional profile this
        many frames after the frame that closed it, or up to two more (a frame that
        marginalises or folds, the heaviest of the others, is skipped; at the
        contract's 1 Hz, seconds), with
        its covariance at the estimate of the closing frame; each step pays about a
        ``1 / covariance_spread_frames`` share (~12 ms in all on the tactical flight).
        ``0``: the whole joint marginal in the closing frame, the layer published there.
    relinearize_threshold : float
        ISAM2 relinearisation threshold (fixed-lag) of the rotation (rad), the biases
        (m/s^2, rad/s) and the magnetic globals.
    relinearize_skip : int
        ISAM2 checks for relinearisation every this many updates (GTSAM's default 10).
        Measured on a 2-hour paper-parts flight: with 1 the update cost grew from 1.5 to
        6.5 ms median after the first hour (large corrections relinearise the window at
        every update); with 10 it stays at 1.5 ms; winds: navigation-grade hour 2.9 ->
        2.7 m/s, tactical 900 s unchanged, paper parts 900 s 127 -> 147 m/s mean error.
    relinearize_position_m, relinearize_velocity_mps : float
        ISAM2 relinearisation thresholds of position and velocity. The graph is linear in
        them but for the rotation: the preintegrated IMU residuals are
        ``C_tb,i^T (p_j - p_i - v_i dt - g dt^2/2) - dp`` and ``C_tb,i^T (v_j - v_i - g dt)
        - dv``, whose position and velocity Jacobians depend on rotations only; the
        pressure-height gradient (the ellipsoid normal) turns by 0.16 mrad per km of
        horizontal shift; gravity and the model field are evaluated at the estimate
        outside the factors. Relinearising on a position or velocity change therefore buys
        nothing, and with thresholds of 0.05 m and 0.05 m/s it relinearised the whole
        window at every update (measured: 8.3 ms -> 1.5 ms median per keyframe, and winds
        no worse, README "Numbers").
    bias_gauss_markov : bool
        Model the IMU's in-run bias as the datasheet's first-order Gauss-Markov process
        (``B_k - c = phi (B_{k-1} - c) + w``, ``phi = exp(-dt / tau)``, ``w`` of variance
        ``sigma_GM^2 (1 - phi^2)``) around a flight-constant turn-on bias ``c`` (six more
        entries of ``IMU_AXIS_KEY``, prior :attr:`SensorNoise.acc_turn_on_sigma`), for
        each triad whose bias drive is the Gauss-Markov term alone. Off: a random walk of
        the same driving PSD ``2 sigma_GM^2 / tau``, whose spread grows without bound
        (after one hour ``sqrt(2 * 3600 / tau)`` times ``sigma_GM``: 6.7 for the tactical
        HG4930, tau 159 s; 16.5 for the industrial ADIS16470, tau 26 s) where the
        simulated and the real bias stay within ``sigma_GM``.
    batch_max_iterations : int
        Levenberg-Marquardt iterations per batch solve. From the live smoother's
        estimates the first iterations remove the joins between its marginalisation
        blocks and the rest creep along the weakly observed directions: measured (tactical
        parts, calibration ``none``, ``table2_30mps_090`` seed 1, 900 s), 8 against 30
        iterations changed the RMS per-component error at 300 / 600 / 840 s by 0.01 /
        0.02 / 0.19 m/s (1.69 / 2.96 / 4.13 against 1.68 / 2.94 / 3.94) at ~40 % less
        time.
    batch_refresh_passes : int
        At most this many batch re-solves after re-evaluating gravity and the model field
        at the solution (skipped when no position moved more than
        ``batch_refresh_min_shift_m`` since those were evaluated).
    batch_refresh_min_shift_m : float
        Position change (m) that makes a refresh worth its solve (200 m tilts gravity by
        31 urad, 0.3 mm/s^2).
    batch_velocity_tol_mps : float or None
        The whole-flight solve also stops once an accepted step at the damping floor
        moves no velocity by more than this (m/s); None: error decrease only.
    """

    calibration: Calibration
    sensor_suite: str | SensorSuite = "paper"
    mode: Literal["fixed_lag", "batch"] = "fixed_lag"
    keyframe_rate_hz: float = 1.0
    prelaunch_keyframe_s: float = 5.0
    lag_s: float = 60.0
    marginalize_every_s: float = 10.0
    robust_kernel: Literal["huber", "cauchy"] | None = "huber"
    adaptive_noise: bool = True
    adaptive_window: int = 120
    adaptive_min_samples: int = 30
    adaptive_bounds: tuple[float, float] = (1.0, 5.0)
    wind_prior: bool = False
    wind_prior_sigma_mps: float = 10.0
    wind_prior_tau_s: float = 600.0
    measurements: tuple[str, ...] = ("baro", "mag", "gnss_velocity", "gnss_position",
                                     "tracking")
    estimate_hard_iron: bool = True
    hard_iron_sigma_t: float = 1e-6
    estimate_mag_axis_error: bool = False
    estimate_field_error: bool = True
    mag_field_gradient: bool = True
    field_model_sigma_t: float = 150e-9
    mag_disturbance_t: float = 100e-9
    field_model: Literal["wmm", "launch_site"] = "wmm"
    baro_model_floor_m: float = 1.0
    baro_model_frac: float = 2e-3
    baro_factor: Literal["linearised", "exact"] = "linearised"
    geopotential_model: fac.GeopotentialModel = "ussa76"
    zero_velocity_sigma_mps: float = 0.02
    prelaunch_position_sigma_m: float = 3.0
    prelaunch_zero_rate: bool = True
    zero_rate_sigma_rps: float = 2e-4
    prelaunch_guard_s: float = 30.0
    launch_margin_s: float = 5.0
    initial_tilt_sigma_rad: float = 0.05
    initial_heading_sigma_rad: float = 0.5
    initial_velocity_sigma_mps: float = 0.5
    keep_samples: bool = True
    layer: LayerConfig = field(default_factory=LayerConfig)
    launch: LaunchConfig = field(default_factory=LaunchConfig)
    covariance_keys_per_layer: int = 5
    covariance_spread_frames: int = 6
    relinearize_threshold: float = 0.05
    relinearize_skip: int = 10
    relinearize_position_m: float = 1000.0
    relinearize_velocity_mps: float = 100.0
    bias_gauss_markov: bool = True
    batch_max_iterations: int = 10
    batch_refresh_passes: int = 1
    batch_refresh_min_shift_m: float = 200.0
    batch_velocity_tol_mps: float | None = 0.25

    def __post_init__(self) -> None:
        if self.calibration not in CALIBRATIONS:
            raise ValueError(f"calibration must be one of {CALIBRATIONS}, "
                             f"got {self.calibration!r}")
        if self.mode not in ("fixed_lag", "batch"):
            raise ValueError(f"mode must be 'fixed_lag' or 'batch', got {self.mode!r}")
        if not 0.0 < self.keyframe_rate_hz <= 1.0:
            raise ValueError("keyframe_rate_hz must be in (0, 1] (frames are 1 Hz)")
        if not self.prelaunch_keyframe_s >= 1.0:
            raise ValueError("prelaunch_keyframe_s must be >= 1 s")
        if self.marginalize_every_s < 0.0:
            raise ValueError("marginalize_every_s must be >= 0")
        if self.mode == "fixed_lag" and not (self.lag_s - self.marginalize_every_s
                                             >= self.prelaunch_guard_s + 10.0):
            raise ValueError("lag_s - marginalize_every_s must exceed prelaunch_guard_s "
                             "+ 10 s (pre-launch priors "
                             "are added to keys still in the window)")
        lo, hi = self.adaptive_bounds
        if not 0.0 < lo <= 1.0 <= hi:
            raise ValueError("adaptive_bounds must satisfy 0 < lo <= 1 <= hi")
        unknown = [m for m in self.measurements if m not in MEASUREMENT_FACTORIES]
        if unknown:
            raise ValueError(f"unknown measurements {unknown}; known: "
                             f"{sorted(MEASUREMENT_FACTORIES)}")
        if self.covariance_keys_per_layer < 1:
            raise ValueError("covariance_keys_per_layer must be >= 1")
        if not 0 <= self.covariance_spread_frames <= 8:
            raise ValueError("covariance_spread_frames must be in [0, 8] (a layer is "
                             "published within 10 frames of closing)")
        if self.baro_factor not in ("linearised", "exact"):
            raise ValueError(f"baro_factor must be 'linearised' or 'exact', got "
                             f"{self.baro_factor!r}")
        if self.field_model not in ("wmm", "launch_site"):
            raise ValueError(f"field_model must be 'wmm' or 'launch_site', got "
                             f"{self.field_model!r}")

    def suite(self) -> SensorSuite:
        s = self.sensor_suite
        return get_suite(s) if isinstance(s, str) else s


# --- records --------------------------------------------------------------------------------
@dataclass
class Keyframe:
    """One keyframe: its keys, time and the frame's pressure data.

    ``t_s`` is seconds since the first frame (the smoother's timestamps); ``z_geop_m`` the
    hypsometric geopotential height (layers), ``h_meas_m`` the ellipsoidal pressure height
    (factor), ``prelaunch`` whether it was made before the launch was detected.
    """

    index: int
    t_ns: int
    t_s: float
    p_pa: float
    temp_k: float | None
    z_geop_m: float
    prelaunch: bool
    h_meas_m: float = math.nan

    @property
    def x(self) -> int:
        return X(self.index)

    @property
    def v(self) -> int:
        return V(self.index)

    @property
    def b(self) -> int:
        return B(self.index)


@dataclass
class MeasurementRecord:
    """A measurement factor and how to re-make it (new sigma scale / new position).

    ``make(scale, p_t)`` returns the factor with sigma ``scale * nominal`` and any
    position-dependent model (field, gravity-free) evaluated at ``p_t``; ``nominal_sigma``
    is the per-row sigma the adaptive scale refers to; ``p_t`` is the position the current
    ``factor`` was made at (None: made by no ``make``).

    ``mag_params(scale, p_t)``: a magnetometer factor's measurement as
    :class:`~inswind.estimators.mag_block.MagnetometerParams` (None: not a magnetometer
    factor, or one with the axis-error variable): the whole-flight batch solve
    linearises all of them as one block (:mod:`inswind.estimators.mag_block`).
    """

    kind: str
    keyframe: int
    factor: gtsam.NoiseModelFactor
    nominal_sigma: FloatArray
    make: Callable[[float, FloatArray], gtsam.NoiseModelFactor] | None = None
    scale: float = 1.0
    project: Callable[[gtsam.NoiseModelFactor], FloatArray] | None = None
    p_t: FloatArray | None = None
    mag_params: Callable[[float, FloatArray], MagnetometerParams] | None = None

    def whitened_residual(self, values: gtsam.Values) -> FloatArray:
        """Unwhitened error at ``values`` divided by the nominal sigma (dimensionless).

        ``project(factor)``, when set, is the matrix taking the factor's unwhitened error to the
        measurement residual (the linearised pressure-height factor's 3-row error to its
        height residual, :func:`~inswind.estimators.factors.
        make_linearised_pressure_height_factor`).
        """
        e = np.asarray(self.factor.unwhitenedError(values))
        if self.project is not None:
            e = self.project(self.factor) @ e
        return e / self.nominal_sigma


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
        return self.config.robust_kernel


MeasurementFactory = Callable[[MeasurementContext], list[MeasurementRecord]]
MEASUREMENT_FACTORIES: dict[str, MeasurementFactory] = {}


def register_measurement(name: str) -> Callable[[MeasurementFactory], MeasurementFactory]:
    """Decorator: register a measurement-factor factory under ``name``."""

    def deco(fn: MeasurementFactory) -> MeasurementFactory:
        MEASUREMENT_FACTORIES[name] = fn
        return fn

    return deco


@dataclass
class GraphIncrement:
    """What one frame added to the graph.

    ``factors`` holds every new factor *except* the measurement factors, which come with
    their :class:`MeasurementRecord` in ``records`` (so a batch solver can replace them);
    :meth:`graph` joins both. ``imu`` is the new keyframe's ``ImuFactor`` and its
    per-interval parameters (shared with the factor: mutating ``n_gravity`` changes it).
    """

    factors: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    timestamps: dict[int, float]
    keyframe: Keyframe | None = None
    records: list[MeasurementRecord] = field(default_factory=list)
    imu: tuple[gtsam.ImuFactor, gtsam.PreintegrationParams] | None = None
    launch_t_ns: int | None = None

    def graph(self) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph(self.factors)
        for r in self.records:
            g.add(r.factor)
        return g


# --- adaptive noise ------------------------------------------------------------------------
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


class FieldCache:
    """WMM field in ``t``, trilinearly interpolated on a lattice.

    ``b_t(p_t)`` interpolates :func:`inswind.models.geomagnetic.field_t` evaluated at the
    eight lattice nodes around ``p_t``; nodes are ``cell_h_m`` (5 km) apart horizontally
    and ``cell_v_m`` (5 km) vertically, each evaluated once and kept in a least-recently
    used cache of at most ``max_nodes`` (1024 nodes, ~0.4 MB), the corners of the last
    ``max_nodes / 8`` cells used kept stacked beside them (~0.1 MB).

    Accuracy: the main field is smooth on these scales (WMM's shortest wavelength, degree
    12, is ~3000 km; for a dipole the second derivative is ``~12 B / r^2`` radially, so
    ``12 B dz^2 / (8 r^2)`` ~ 0.2 nT at 5 km). Measured against direct evaluation over
    +-150 km and 0-35 km: at most 0.04-0.05 nT with 5 km horizontal cells whether the
    vertical spacing is 1, 2 or 5 km (0.2 nT with 10 km horizontal cells, where the
    tangent frame's own curvature adds to the field's); the test asserts < 0.1 nT. Cost:
    a diverged live estimate moving ~1-2 km per keyframe (and, thousands of km out, its
    tangent-frame z by ~0.5 km) needed up to 4-8 new nodes per keyframe with 1 km
    vertical cells (measured: the 8-sonde 2-hour service run fell 8-23 s behind after
    ~50 minutes), and still ~7 with 5 km cells once the estimate raced through the
    Earth at 5-10 km per keyframe. Beyond ``lattice_m`` (1000 km, far outside any real
    sounding) from the launch site in any tangent coordinate the field is therefore
    evaluated directly, one WMM call per request and nothing cached, which is what the
    earlier 100 m nearest-node cache cost there too.

    The interpolant is continuous: the earlier nearest-node cache (100 m
    cells, error up to ~2 nT, jumping at cell boundaries) had to stay that fine because
    the quantisation error is not a constant offset like the model's own error: with 1 km
    nearest-node cells (~15 nT) a navigation-grade noise-free flight drifted by 0.08 m/s
    in 8 minutes through the tilt that the changing error imposed.

    No position is clamped: a diverging INS estimate can put the sonde thousands of km
    away (measured: an uncalibrated paper-part sonde's live estimate 2700 km out after two
    hours), and the field is evaluated there. Clamping the evaluation to 500 km from the
    launch site was tried and reverted: the batch's choice between its two
    initialisations relies on that field mismatch to reject a diverged one
    (table2_30mps_090 seed 3, paper parts: with the clamp the identity initialisation
    won, 636 instead of 161 m/s mean layer error). Memory is bounded by the LRU (the
    earlier cache, keyed by 100 m cells and cleared only at 20000 entries, grew by one
    entry per keyframe on such a flight: +2.2 MB per 2-hour session).

    With ``model="launch_site"`` the field is the launch-site WMM vector held constant in
    the local-level frame at the sonde, ``C_tn(p_t) b_n(origin)`` (see
    ``FactorGraphConfig.field_model``); it is evaluated directly (no lattice).
    """

    def __init__(self, origin: fac.TangentOrigin, decimal_year: float,
                 cell_h_m: float = 5000.0, cell_v_m: float = 5000.0,
                 max_nodes: int = 1024, model: str = "wmm",
                 lattice_m: float = 1_000_000.0) -> None:
        self._o = origin
        self._year = decimal_year
        self._cell = (float(cell_h_m), float(cell_h_m), float(cell_v_m))
        self._nodes: OrderedDict[tuple[int, int, int], FloatArray] = OrderedDict()
        self._max = max(8, int(max_nodes))
        # the eight corners of recently used cells, stacked (8, 3): one lookup and one
        # product per evaluation instead of eight node lookups (the batch evaluates the
        # field ~7000 times per initialisation pass)
        self._cells: OrderedDict[tuple[int, int, int], FloatArray] = OrderedDict()
        self._max_cells = max(1, self._max // 8)
        self._model = model
        self._lattice_m = float(lattice_m)
        self.evaluations = 0
        self._b_n0 = np.asarray(geomagnetic.geomagnetic_field(
            origin.lat0_rad, origin.lon0_rad, origin.h0_m, decimal_year).b_n_t, dtype=float)

    def __len__(self) -> int:
        """Lattice nodes held (at most ``max_nodes``)."""
        return len(self._nodes)

    def _node(self, key: tuple[int, int, int]) -> FloatArray:
        b = self._nodes.get(key)
        if b is not None:
            self._nodes.move_to_end(key)
            return b
        o = self._o
        centre = np.array([key[i] * self._cell[i] for i in range(3)])
        b = np.asarray(geomagnetic.field_t(centre, o.lat0_rad, o.lon0_rad, o.h0_m,
                                           self._year), dtype=float)
        self.evaluations += 1
        self._nodes[key] = b
        if len(self._nodes) > self._max:
            self._nodes.popitem(last=False)
        return b

    def b_t(self, p_t: FloatArray) -> FloatArray:
        """Field (tesla, resolved in ``t``) at the tangent-frame position ``p_t`` (m)."""
        p = np.asarray(p_t, dtype=float)
        if self._model == "launch_site":
            lat, lon, _ = self._o.geodetic(p)
            return np.asarray(earth.C_tn(lat, lon, self._o.lat0_rad, self._o.lon0_rad)
                              ) @ self._b_n0
        if max(abs(float(c)) for c in p) > self._lattice_m:  # diverged: one direct call
            self.evaluations += 1
            o = self._o
            return np.asarray(geomagnetic.field_t(p, o.lat0_rad, o.lon0_rad, o.h0_m,
                                                  self._year), dtype=float)
        x, y, z = p.tolist()
        qx, qy, qz = x / self._cell[0], y / self._cell[1], z / self._cell[2]
        ix, iy, iz = math.floor(qx), math.floor(qy), math.floor(qz)
        fx, fy, fz = qx - ix, qy - iy, qz - iz
        cell = self._cells.get((ix, iy, iz))
        if cell is None:
            cell = np.array([self._node((ix + dx, iy + dy, iz + dz))
                             for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)])
            self._cells[(ix, iy, iz)] = cell
            if len(self._cells) > self._max_cells:
                self._cells.popitem(last=False)
        else:
            self._cells.move_to_end((ix, iy, iz))
        gx, gy, gz = 1.0 - fx, 1.0 - fy, 1.0 - fz
        w = np.array([gx * gy * gz, gx * gy * fz, gx * fy * gz, gx * fy * fz,
                      fx * gy * gz, fx * gy * fz, fx * fy * gz, fx * fy * fz])
        return w @ cell  # type: ignore[no-any-return]


# --- built-in measurement factories --------------------------------------------------------
@register_measurement("baro")
def _baro_factory(ctx: MeasurementContext) -> list[MeasurementRecord]:
    kf, cfg = ctx.keyframe, ctx.config
    temp = kf.temp_k if kf.temp_k is not None and math.isfinite(kf.temp_k) else float(
        atmosphere.temperature_k(atmosphere.geopotential_from_pressure(kf.p_pa)))
    sigma = fac.pressure_height_sigma_m(
        kf.p_pa, temp, ctx.p0_pa, ctx.h_meas_m - ctx.origin.h0_m, ctx.noise.baro_sigma_pa,
        ctx.noise.baro_bias_sigma_pa, cfg.baro_model_floor_m, cfg.baro_model_frac)
    h_meas = ctx.h_meas_m
    origin, key, robust = ctx.origin, kf.x, cfg.robust_kernel

    if cfg.baro_factor == "exact":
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


def mean_magnetometer(frame: TelemetryFrame, average: bool) -> tuple[FloatArray, FloatArray, int]:
    """The frame's magnetometer reading in the body frame at ``t_ns`` (T).

    Sample ``i`` of ``mag_b_ut`` is taken at the end of increment ``n - len + i``. Each
    is de-rotated to the body frame at the end of the frame with the later increments
    (``C_{b_end b_j} = (Exp(dtheta_{j+1}) ... Exp(dtheta_{n-1}))^T``; the Earth's rotation
    in 1 s, 7e-5 rad, is ignored) and averaged::

        m_mean = C_bt b_t + M b_hi,    M = mean_j C_{b_end b_j}

    Returns ``(m_mean_b_t, M, n_samples)``; with ``average=False`` the last sample and I.
    """
    mags = np.asarray(frame.mag_b_ut, dtype=float) * 1e-6
    if not average or len(mags) == 1:
        return mags[-1], np.eye(3), 1
    dth = np.asarray(frame.imu.dtheta_b_rad, dtype=float)
    n = len(dth)
    first = n - len(mags)
    C = np.eye(3)  # C_{b_j b_end}, built backwards from the frame end
    acc_m = mags[-1].copy()
    acc_M = np.eye(3)
    for i in range(len(mags) - 2, -1, -1):
        j = first + i
        C = gtsam.Rot3.Expmap(dth[j + 1]).matrix() @ C
        acc_m += C.T @ mags[i]
        acc_M += C.T
    k = len(mags)
    return acc_m / k, acc_M / k, k


def _estimates_field_error(cfg: FactorGraphConfig) -> bool:
    return cfg.estimate_field_error and "mag" in cfg.measurements


def field_error_magnitude_only(cfg: FactorGraphConfig, noise: SensorNoise) -> bool:
    """Whether the field-error prior is along the launch-site field only
    (:class:`FactorGraphConfig`, ``estimate_field_error``).

    The 3-D prior is there to let the model field's direction stand in for the
    spin-averaged effect of the magnetometer's body-fixed scale-factor and misalignment
    errors. Where what the calibration leaves of them at the field
    (``noise.mag_axis_error_t``, from :func:`~inswind.models.sensors.residual_spec`) is
    below the model field's own uncertainty ``field_model_sigma_t``, there is no such
    effect to absorb and the free direction only adds the rotation of the field that the
    magnetometer factor cannot tell from a rotation of the sonde: magnitude only. That
    holds for ``ground_calibrated`` (no axis errors) and for ``factory`` (HMC5883L: 0.2 %
    and 1 mrad, 0.11 uT at 50 uT against 0.15 uT); ``none`` (2 % gain tolerance, 1 uT)
    keeps the 3-D prior.
    """
    return noise.mag_axis_error_t < cfg.field_model_sigma_t


def _estimates_mag_axis_error(cfg: FactorGraphConfig) -> bool:
    return (cfg.estimate_mag_axis_error and cfg.calibration != "ground_calibrated"
            and "mag" in cfg.measurements)


def mag_axis_error_sigmas(cfg: FactorGraphConfig) -> FloatArray:
    """Prior 1-sigma of the Vector9 ``S`` (row-major): the magnetometer's residual
    scale-factor sigma after the calibration on the diagonal, its misalignment sigma (rad)
    off it."""
    mag = residual_suite(cfg.suite(), cfg.calibration).mag
    sig = np.full((3, 3), max(mag.misalignment_sigma_rad, 1e-6))
    np.fill_diagonal(sig, max(mag.scale_factor_sigma, 1e-6))
    return sig.reshape(9)


def field_gradient(field: FieldCache, p_t: FloatArray, step_m: float = 5000.0) -> FloatArray:
    """``d b_t / d p_t`` (3 x 3, T/m) of the model field at ``p_t``: central differences
    over ``+-step_m`` along each ``t`` axis (one lattice cell of :class:`FieldCache`, over
    which its interpolant is linear per cell; the main field's curvature is ~0.2 nT over
    5 km). It holds both the rotation of the local level with position (``|b| / R``, ~8
    nT/km) and the field's own spatial gradient (a few nT/km)."""
    p = np.asarray(p_t, dtype=float)
    G = np.empty((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = step_m
        G[:, i] = (field.b_t(p + d) - field.b_t(p - d)) / (2.0 * step_m)
    return G


@register_measurement("mag")
def _mag_factory(ctx: MeasurementContext) -> list[MeasurementRecord]:
    cfg, noise, kf = ctx.config, ctx.noise, ctx.keyframe
    m_b, M, n = mean_magnetometer(ctx.frame, True)
    ax = MAG_AXIS_ERROR_KEY if _estimates_mag_axis_error(cfg) else None
    axis_white = 0.0 if ax is not None else noise.mag_axis_error_t
    sigma = math.sqrt(noise.mag_sample_sigma_t**2 / n + axis_white**2
                      + cfg.mag_disturbance_t**2)
    hi = HARD_IRON_KEY if cfg.estimate_hard_iron else None
    fe = FIELD_ERROR_KEY if _estimates_field_error(cfg) else None
    key, robust, field_ = kf.x, cfg.robust_kernel, ctx.field
    memo: list[Any] = [None, None]  # the last (position, field): params follows make

    def field_at(p_t: FloatArray) -> FloatArray:
        p = tuple(float(c) for c in p_t)
        if memo[0] != p:
            memo[0], memo[1] = p, field_.b_t(p_t)
        return memo[1]  # type: ignore[no-any-return]

    grad = cfg.mag_field_gradient

    def make(scale: float, p_t: FloatArray) -> gtsam.NoiseModelFactor:
        b_t = field_at(p_t)
        return fac.make_magnetometer_factor(key, m_b, b_t, sigma * scale,
                                            hard_iron_key=hi, M_hi=M, field_error_key=fe,
                                            robust=robust, axis_error_key=ax,
                                            field_gradient_t=(field_gradient(field_, p_t)
                                                              if grad else None),
                                            p0_t=p_t if grad else None)

    def params(scale: float, p_t: FloatArray) -> MagnetometerParams:
        return MagnetometerParams(key, m_b, field_at(p_t), sigma * scale, M, hi, fe, robust,
                                  field_gradient(field_, p_t) if grad else None,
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
        tr.sigma_range_m, ctx.config.robust_kernel)
    return [MeasurementRecord("tracking", ctx.keyframe.index, f, sig, project=lambda _f: U)]


# --- the builder ---------------------------------------------------------------------------
_GAMMA_K = float(earth.normal_gravity(0.5 * math.pi, 0.0)) * math.sqrt(1.0 - earth.WGS84_E2) / (
    earth.GAMMA_E_MPS2) - 1.0
_GAMMA_M = earth.OMEGA_IE_RPS**2 * earth.WGS84_A_M**2 * earth.WGS84_B_M / earth.WGS84_GM


def _normal_gravity_scalar(lat: float, h: float) -> float:
    """:func:`earth.normal_gravity` ([WGS84] eqs. 4-1, 4-3) with plain floats."""
    s2 = math.sin(lat) ** 2
    a, f = earth.WGS84_A_M, earth.WGS84_F
    g0 = earth.GAMMA_E_MPS2 * (1.0 + _GAMMA_K * s2) / math.sqrt(1.0 - earth.WGS84_E2 * s2)
    return g0 * (1.0 - 2.0 / a * (1.0 + f + _GAMMA_M - 2.0 * f * s2) * h + 3.0 * h * h / a**2)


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
        self.noise = SensorNoise.from_suite(config.suite(), config.calibration)
        self.launch = LaunchDetector(config.launch)
        self.launch_t_ns: int | None = None
        self.origin: fac.TangentOrigin | None = None
        self.field: FieldCache | None = None
        self.adaptive = {k: AdaptiveNoise(config.adaptive_window, config.adaptive_min_samples,
                                          config.adaptive_bounds) for k in ("baro", "mag")}
        self.diagnostics: dict[str, float | int | str | None] = {
            "gaps": 0, "gap_s": 0.0, "prelaunch_priors": 0, "prelaunch_priors_dropped": 0,
            "prelaunch_priors_after_launch": 0, "wind_prior_factors": 0,
            "wind_prior": (f"climatology Gauss-Markov sigma {config.wind_prior_sigma_mps:g} m/s "
                           f"tau {config.wind_prior_tau_s:g} s (not a measurement)"
                           if config.wind_prior else "off"),
            "field_model": config.field_model,
        }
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
        self._gamma = _normal_gravity_scalar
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
        self._tempco_on: bool | None = None
        self._sum_temp_k = 0.0
        self._n_temp = 0
        self._mean_temp_prev = 0.0
        self._temp0_k = 0.0
        # Gauss-Markov in-run bias around a turn-on bias held in IMU_AXIS_KEY
        # (FactorGraphConfig.bias_gauss_markov)
        self.gm_on = bool(config.bias_gauss_markov and (self.noise.acc_gm_tau_s > 0.0
                                                        or self.noise.gyro_gm_tau_s > 0.0))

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
        if not self.cfg.adaptive_noise or kind not in self.adaptive:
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
        spacing = (1.0 / self.cfg.keyframe_rate_hz if self.launch_t_ns is not None
                   else self.cfg.prelaunch_keyframe_s)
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
        if self.cfg.estimate_hard_iron and "mag" in self.cfg.measurements:
            keys.append(HARD_IRON_KEY)
        if _estimates_field_error(self.cfg):
            keys.append(FIELD_ERROR_KEY)
        if _estimates_mag_axis_error(self.cfg):
            keys.append(MAG_AXIS_ERROR_KEY)
        if self.imu_constant_size():
            keys.append(IMU_AXIS_KEY)
        if self._tempco_on is not False and self.acc_tc_idx.size + self.gyro_tc_idx.size:
            keys.append(IMU_TEMPCO_KEY)  # before the first frame: possible
        return keys

    @property
    def tempco_on(self) -> bool:
        """Whether the bias temperature coefficients are variables (the first frame
        carried ``sensor_temp_k`` and the datasheet gives a coefficient)."""
        return bool(self._tempco_on) and bool(self.acc_tc_idx.size + self.gyro_tc_idx.size)

    def global_sigmas(self, key: int) -> FloatArray:
        """Prior 1-sigma of the flight constant ``key`` (its dimension)."""
        cfg = self.cfg
        if key == MAG_AXIS_ERROR_KEY:
            return mag_axis_error_sigmas(cfg)
        if key == IMU_AXIS_KEY:  # held divided by its prior sigma (bias_factor)
            return np.ones(self.imu_constant_size())
        if key == IMU_TEMPCO_KEY:  # likewise
            return np.ones(self.acc_tc_idx.size + self.gyro_tc_idx.size)
        return np.full(3, cfg.hard_iron_sigma_t if key == HARD_IRON_KEY
                       else cfg.field_model_sigma_t)

    def bias_factor(self, key_prev: int | None, key: int, f_prev_b: FloatArray,
                    w_prev_b: FloatArray, f_b: FloatArray, w_b: FloatArray,
                    sigmas: FloatArray, d_temp_k: float | FloatArray = 0.0,
                    phi: FloatArray | None = None) -> gtsam.NonlinearFactor:
        """The linear factor ``B(key) - Phi B(key_prev) - K (x_bar - phi x_bar_prev) - k_T
        dT - (I - Phi) c = w``, ``w ~ N(0, diag(sigmas^2))`` (``Phi = diag(phi)``, identity
        for a random walk; ``c`` the turn-on bias, only with :attr:`gm_on`; ``key_prev``
        None: a prior ``B(key) - K x_bar - c`` at ``T = T_0``; the ``k_T`` term only with
        :attr:`tempco_on`, ``d_temp_k`` per bias component; :func:`~inswind.estimators.
        factors.make_bias_evolution_factor`)."""
        tc = self.tempco_on and key_prev is not None
        ph = np.ones(6) if phi is None else np.asarray(phi, dtype=float)
        return fac.make_bias_evolution_factor(
            key_prev, key, np.asarray(f_b) - ph[0] * np.asarray(f_prev_b),
            np.asarray(w_b) - ph[3] * np.asarray(w_prev_b), sigmas,
            IMU_AXIS_KEY if self.imu_constant_size() else None,
            self.acc_axis_idx, self.gyro_axis_idx, self.imu_axis_sigma(),
            tempco_key=IMU_TEMPCO_KEY if tc else None, d_temp_k=d_temp_k,
            acc_tc_idx=self.acc_tc_idx, gyro_tc_idx=self.gyro_tc_idx,
            tempco_scale=self.imu_tempco_sigma(), phi=ph,
            turn_on_scale=self.turn_on_sigma() if self.gm_on else None)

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
        n = self.noise
        out = np.ones(6)
        if not self.gm_on:
            return out
        for sl, tau, other, tc in ((slice(0, 3), n.acc_gm_tau_s, n.acc_bias_rw_other_psd,
                                    n.acc_bias_rw_tempco_psd),
                                   (slice(3, 6), n.gyro_gm_tau_s, n.gyro_bias_rw_other_psd,
                                    n.gyro_bias_rw_tempco_psd)):
            pure = not np.any(other > 0.0) and (self.tempco_on or not np.any(tc > 0.0))
            if tau > 0.0 and pure:
                out[sl] = math.exp(-dt_s / tau)
        return out

    def imu_tempco_sigma(self) -> FloatArray:
        """Prior 1-sigma of the entries of ``IMU_TEMPCO_KEY`` in physical units
        (m/s^2/K for the accelerometer axes, then rad/s/K): the variable is ``k_T``
        divided by it."""
        return np.concatenate([self.noise.acc_tempco_sigma[self.acc_tc_idx],
                               self.noise.gyro_tempco_sigma[self.gyro_tc_idx]])

    def imu_axis_sigma(self) -> FloatArray:
        """Prior 1-sigma of the entries of ``IMU_AXIS_KEY`` in physical units: the variable
        is ``K`` divided by it, entry by entry (:func:`~inswind.estimators.factors.
        make_bias_evolution_factor`)."""
        return np.concatenate([self.noise.acc_axis_sigma[self.acc_axis_idx],
                               self.noise.gyro_axis_sigma[self.gyro_axis_idx]])

    def make_imu_params(self, g_t: FloatArray) -> gtsam.PreintegrationParams:
        """Per-interval preintegration parameters: Z-up, gravity ``g_t``, Earth rate in t."""
        n = self.noise
        p = gtsam.PreintegrationParams.MakeSharedU(float(np.linalg.norm(g_t)))
        p.n_gravity = np.asarray(g_t, dtype=float)
        p.setOmegaCoriolis(self._omega_ie_t)
        p.setAccelerometerCovariance(np.diag(n.acc_psd))
        p.setGyroscopeCovariance(np.diag(n.gyro_psd))
        p.setIntegrationCovariance(np.eye(3) * 1e-10)
        return p

    def gravity_t(self, p_t: FloatArray) -> FloatArray:
        """Normal gravity at ``p_t`` resolved in ``t`` (m/s^2), as :func:`earth.gravity_t`
        (``C_tn(lat, lon) [0, 0, -gamma(lat, h)]``) with plain-float geodesy (the batch
        evaluates it ~10^4 times per flight; agreement tested to 1e-10 m/s^2)."""
        o = self.origin
        assert o is not None
        lat, lon, h = o.geodetic(np.asarray(p_t, dtype=float))
        gamma = float(earth.normal_gravity(lat, h)) if self._gamma is None else self._gamma(
            lat, h)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        up_e = np.array([cl * co, cl * so, sl])
        return -gamma * (o.C_et.T @ up_e)

    def h_meas(self, z_geop_m: float, p_t: FloatArray) -> float:
        """Ellipsoidal pressure height (m) of a hypsometric geopotential height."""
        o = self.origin
        assert o is not None
        model = self.cfg.geopotential_model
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
        st = frame.station
        lat0, lon0 = math.radians(st.lat_deg), math.radians(st.lon_deg)
        self.origin = fac.TangentOrigin.from_geodetic(lat0, lon0, st.h_m)
        self._omega_ie_t = np.asarray(earth.omega_ie_n(lat0), dtype=float)
        year = geomagnetic.decimal_year_from_unix_ns(frame.t_ns)
        self.field = FieldCache(self.origin, year, model=cfg.field_model)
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
        m_b, _, _ = mean_magnetometer(frame, True)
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
        inc.values.insert(kf.x, pose)
        inc.values.insert(kf.v, np.zeros(3))
        inc.values.insert(kf.b, bias_init)
        # priors: attitude (tilt, heading in t resolved in body), position, velocity, bias
        cov_rot_t = np.diag([cfg.initial_tilt_sigma_rad**2, cfg.initial_tilt_sigma_rad**2,
                             cfg.initial_heading_sigma_rad**2])
        cov_pos_t = np.eye(3) * cfg.prelaunch_position_sigma_m**2
        cov6 = np.zeros((6, 6))
        cov6[:3, :3] = C_tb.T @ cov_rot_t @ C_tb
        cov6[3:, 3:] = C_tb.T @ cov_pos_t @ C_tb
        inc.factors.add(gtsam.PriorFactorPose3(kf.x, pose, gtsam.noiseModel.Gaussian.Covariance(
            cov6)))
        inc.factors.add(gtsam.PriorFactorVector(kf.v, np.zeros(3), gtsam.noiseModel.Isotropic.
                                                Sigma(3, cfg.initial_velocity_sigma_mps)))
        bsig = np.concatenate([self.noise.acc_bias_sigma, self.noise.gyro_bias_sigma])
        if self.gm_on:  # the turn-on bias is its own variable: the in-run sigma remains
            bsig = np.maximum(np.concatenate([self.noise.acc_gm_sigma,
                                              self.noise.gyro_gm_sigma]), 1e-9)
        self._mean_f_prev = f_b
        self._mean_w_prev = self._last_omega
        inc.factors.add(self.bias_factor(None, kf.b, np.zeros(3), np.zeros(3), f_b,
                                         self._last_omega, bsig))
        if cfg.prelaunch_zero_rate:
            # zero-rate update on the first frame (a static sonde at power-on): its mean rate
            # minus the Earth rate is the gyro bias, to sigma sqrt(N^2 / T + (W d_psi)^2)
            # (white noise over the frame, Earth rate through the heading prior). Without it
            # a large turn-on bias (L3G4200D: 15 deg/s) leaves the attitude free by radians
            # until the delayed pre-launch priors arrive, and the smoother diverges.
            zr = np.sqrt(self.noise.gyro_psd / T + (earth.OMEGA_IE_RPS
                                                    * cfg.initial_heading_sigma_rad) ** 2)
            inc.factors.add(gtsam.PriorFactorConstantBias(
                kf.b, bias_init, gtsam.noiseModel.Diagonal.Sigmas(
                    np.concatenate([np.full(3, 1e3), zr]))))
        for key in self.global_keys():
            sigs = self.global_sigmas(key)
            inc.values.insert(key, np.zeros(len(sigs)))
            if key == FIELD_ERROR_KEY and field_error_magnitude_only(cfg, self.noise):
                # along the field only (FactorGraphConfig.estimate_field_error)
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
        spacing = (1.0 / self.cfg.keyframe_rate_hz if self.launch_t_ns is not None
                   else self.cfg.prelaunch_keyframe_s)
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
        if float(np.linalg.norm(th_new)) < 3.0:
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
        dv = np.asarray(imu.dv_b_mps, dtype=float) / dt
        dth = np.asarray(imu.dtheta_b_rad, dtype=float) / dt
        for j in range(n):
            self._feed(dv[j], dth[j], dt)
        self._sum_dv += np.asarray(imu.dv_b_mps, dtype=float).sum(axis=0)
        self._sum_dth += np.asarray(imu.dtheta_b_rad, dtype=float).sum(axis=0)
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
        n = self.noise
        rw_psd = np.concatenate([n.acc_bias_rw_psd, n.gyro_bias_rw_psd])
        dt_kf = max(kf.t_s - prev.t_s, 1e-3)
        phi = self.gm_phi(dt_kf)
        d_temp_k: float | FloatArray = 0.0
        if self.tempco_on:
            tc_psd = np.concatenate([n.acc_bias_rw_tempco_psd, n.gyro_bias_rw_tempco_psd])
            rw_psd = np.maximum(rw_psd - tc_psd, 1e-16)
            # a keyframe interval without a temperature reading keeps the previous mean
            t_bar = (self._sum_temp_k / self._n_temp if self._n_temp
                     else self._mean_temp_prev)
            d_temp_k = (t_bar - self._temp0_k) - phi * (self._mean_temp_prev - self._temp0_k)
            self._mean_temp_prev = t_bar
        rw = np.sqrt(rw_psd * dt_kf)
        gm = phi < 1.0
        if gm.any():  # exact discretisation: sigma_GM^2 (1 - phi^2)
            gm_sig = np.concatenate([n.acc_gm_sigma, n.gyro_gm_sigma])
            rw[gm] = np.maximum(gm_sig[gm] * np.sqrt(1.0 - phi[gm] ** 2),
                                math.sqrt(1e-16 * dt_kf))
        inc.factors.add(self.bias_factor(prev.b, kf.b, self._mean_f_prev, self._mean_w_prev,
                                         f_bar, w_bar, rw, d_temp_k, phi))
        self._mean_f_prev, self._mean_w_prev = f_bar, w_bar
        assert self._params is not None
        inc.imu = (imu_factor, self._params)
        nav = pim.predict(self._nav, self._bias)
        pose = nav.pose()
        vel = np.asarray(nav.velocity())
        h_meas = self.h_meas(z, np.asarray(pose.translation()))
        kf.h_meas_m = h_meas
        inc.values.insert(kf.x, pose)
        inc.values.insert(kf.v, vel)
        inc.values.insert(kf.b, self._bias)
        self._nav = gtsam.NavState(pose, vel)
        self._measurements(inc, frame, kf, np.asarray(pose.translation()), h_meas)
        if kf.prelaunch:
            self._pending.append(_Pending(kf, prev))
        elif (self.cfg.wind_prior and self.launch_t_ns is not None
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
            kf.v, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, cfg.zero_velocity_sigma_mps)))
        if kf.index > 0:
            inc.factors.add(gtsam.GPSFactor(kf.x, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(
                3, cfg.prelaunch_position_sigma_m)))
        if cfg.prelaunch_zero_rate and p.prev is not None:
            dt = kf.t_s - p.prev.t_s
            sig = np.concatenate([np.full(3, cfg.zero_rate_sigma_rps * dt), np.full(3, 1.0)])
            inc.factors.add(gtsam.BetweenFactorPose3(p.prev.x, kf.x, gtsam.Pose3(),
                                                     gtsam.noiseModel.Diagonal.Sigmas(sig)))
        n = self.diagnostics
        n["prelaunch_priors"] = int(n["prelaunch_priors"] or 0) + 1

    def _release_due(self, inc: GraphIncrement, t_ns: int) -> None:
        guard_ns = int(self.cfg.prelaunch_guard_s * _NS)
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
        margin_ns = int(self.cfg.launch_margin_s * _NS)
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
                   and self._end_ns - kf.t_ns >= int(self.cfg.prelaunch_guard_s * _NS))
        d["prelaunch_priors_after_launch"] = late
        for kf in self._recent:
            if kf.t_ns >= t_l:
                kf.prelaunch = False
        if self.cfg.wind_prior:
            post = [kf for kf in self._recent if kf.t_ns >= t_l]
            for a, b in zip(post[:-1], post[1:], strict=False):
                self._add_wind_prior(inc, a, b)

    def _add_wind_prior(self, inc: GraphIncrement, a: Keyframe, b: Keyframe) -> None:
        cfg = self.cfg
        inc.factors.add(fac.make_gauss_markov_velocity_factor(
            a.v, b.v, b.t_s - a.t_s, cfg.wind_prior_sigma_mps, cfg.wind_prior_tau_s))
        d = self.diagnostics
        d["wind_prior_factors"] = int(d["wind_prior_factors"] or 0) + 1
