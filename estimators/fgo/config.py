"""Configuration of the factor-graph estimator."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from inswind.estimators.fgo import factors as fac
from inswind.estimators.fgo.measurements import MEASUREMENT_FACTORIES
from inswind.estimators.launch import LaunchConfig
from inswind.estimators.layers import LayerConfig
from inswind.models.sensors import CALIBRATIONS, Calibration, SensorSuite, get_suite

__all__ = ["FactorGraphConfig"]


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
        (:class:`~inswind.estimators.fgo.mag_block.MagnetometerParams`).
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
        position where it is made (:func:`~inswind.estimators.fgo.factors.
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
        if self.baro_factor not in ("linearised", "exact"):
            raise ValueError(f"baro_factor must be 'linearised' or 'exact', got "
                             f"{self.baro_factor!r}")
        if self.field_model not in ("wmm", "launch_site"):
            raise ValueError(f"field_model must be 'wmm' or 'launch_site', got "
                             f"{self.field_model!r}")

    def suite(self) -> SensorSuite:
        s = self.sensor_suite
        return get_suite(s) if isinstance(s, str) else s
