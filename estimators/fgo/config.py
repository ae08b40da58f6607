"""Configuration of the factor-graph estimator, in small frozen sections.

:class:`FactorGraphConfig` holds what identifies a run (calibration, sensor suite, mode,
measurements) and one section per concern:

=============  ===================================================================
``noise``      :class:`NoiseConfig`: model errors, priors, robust and adaptive noise
``graph``      :class:`GraphConfig`: which variables and models the graph holds
``prelaunch``  :class:`PrelaunchConfig`: the static sonde on the ground
``live``       :class:`LiveConfig`: the fixed-lag smoother
``batch``      :class:`BatchConfig`: the whole-flight solve
``layer``      :class:`~inswind.estimators.layers.LayerConfig`: layers and quality
``launch``     :class:`~inswind.estimators.launch.LaunchConfig`: launch detection
=============  ===================================================================

Each section validates its own fields (``__post_init__``); the checks that span sections
are in :class:`FactorGraphConfig`. :func:`replace_path` changes one option by its dotted
path (``"live.lag_s"``), the form the benchmarks' ``--set`` options take. Why the defaults
are what they are, with the commands that measured them:
docs/decisions/0014-fgo-package-and-config.md.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from inswind.estimators.fgo import factors as fac
from inswind.estimators.fgo.measurements import MEASUREMENT_FACTORIES
from inswind.estimators.fgo.noise import BIAS_MODELS, BiasModel
from inswind.estimators.launch import LaunchConfig
from inswind.estimators.layers import LayerConfig
from inswind.models.sensors import CALIBRATIONS, Calibration, SensorSuite, get_suite

__all__ = ["NoiseConfig", "GraphConfig", "PrelaunchConfig", "LiveConfig", "BatchConfig",
           "FactorGraphConfig", "replace_path", "apply_overrides"]


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class NoiseConfig:
    """Model errors and priors beyond the datasheet, and how residuals rescale the noise.

    Attributes
    ----------
    robust_kernel : {"huber", "cauchy"} or None
        M-estimator on the barometer, magnetometer and tracking factors.
    adaptive : bool
        Rescale barometer and magnetometer sigmas by the running robust scale of their
        whitened residuals (:class:`~inswind.estimators.fgo.measurements.AdaptiveNoise`),
        within ``adaptive_bounds``.
    adaptive_window, adaptive_min_samples : int
        Residual components kept per sensor / needed before rescaling.
    adaptive_bounds : (float, float)
        Limits of the scale on the nominal sigma, ``0 < lo <= 1 <= hi``. The default
        never shrinks a sigma below the datasheet value: the simulator's data are
        cleaner than nominal, and a sigma shrunk to them makes the graph overconfident.
    hard_iron_sigma_t : float
        Prior 1-sigma of the body-frame magnetometer offset (T): the sonde's platform hard
        iron (assumed 1 uT; the HMC5883L datasheet gives no offset).
    field_model_sigma_t : float
        Prior 1-sigma of the model field's error (T) along the field; WMM2025's
        uncertainty is ~100-160 nT per component.
    mag_disturbance_t : float
        White 1-sigma per keyframe and axis for the sonde's own fields (T, assumed).
    baro_model_floor_m, baro_model_frac : float
        Hypsometric model error: floor (m) plus this fraction of the height above the
        station.
    """

    robust_kernel: Literal["huber", "cauchy"] | None = "huber"
    adaptive: bool = True
    adaptive_window: int = 120
    adaptive_min_samples: int = 30
    adaptive_bounds: tuple[float, float] = (1.0, 5.0)
    hard_iron_sigma_t: float = 1e-6
    field_model_sigma_t: float = 150e-9
    mag_disturbance_t: float = 100e-9
    baro_model_floor_m: float = 1.0
    baro_model_frac: float = 2e-3

    def __post_init__(self) -> None:
        if self.robust_kernel not in ("huber", "cauchy", None):
            raise ValueError(f"robust_kernel must be 'huber', 'cauchy' or None, got "
                             f"{self.robust_kernel!r}")
        lo, hi = self.adaptive_bounds
        if not 0.0 < lo <= 1.0 <= hi:
            raise ValueError("adaptive_bounds must satisfy 0 < lo <= 1 <= hi")
        if self.adaptive_window < 1 or self.adaptive_min_samples < 1:
            raise ValueError("adaptive_window and adaptive_min_samples must be >= 1")
        for name in ("hard_iron_sigma_t", "field_model_sigma_t", "mag_disturbance_t",
                     "baro_model_floor_m"):
            _positive(name, getattr(self, name))
        if not self.baro_model_frac >= 0.0:
            raise ValueError("baro_model_frac must be >= 0")


@dataclass(frozen=True)
class GraphConfig:
    """Which variables and models the graph holds (:mod:`inswind.estimators.fgo.builder`).

    Attributes
    ----------
    keyframe_rate_hz : float
        Keyframes per second after launch (<= the 1 Hz frame rate).
    estimate_hard_iron : bool
        The body-frame magnetometer offset as a flight-constant variable.
    estimate_mag_axis_error : bool
        Without ground calibration, the magnetometer's scale-factor and misalignment
        errors as a flight-constant 3 x 3 matrix (prior: the residual sigmas the
        calibration leaves) instead of white noise per keyframe. They are body-fixed, so
        white noise lets many keyframes average them away; the spin modulates them, which
        makes them observable, and with them the tilt the magnetometer carries. Off by
        default for its cost: a Python factor on a 9-dimensional constant joins every
        clique of the live window.
    estimate_field_error : bool
        The constant error of the model field as a variable ``db_t`` (Vector3 in ``t``).
        Where the calibration leaves the magnetometer axis errors smaller at the field
        than ``NoiseConfig.field_model_sigma_t`` (``ground_calibrated``, ``factory``;
        :func:`~inswind.estimators.fgo.measurements.field_error_magnitude_only`) its
        prior is that sigma along the launch-site model field and ``1e-2`` of it across
        (the magnitude only): a direction error of the model field is a rotation of the
        field, which the magnetometer factor cannot tell from a rotation of the sonde,
        and a free direction lets the fixed-lag smoother, which keeps the constant in its
        window for the whole flight, carry it off. Left out, WMM's declination
        uncertainty (~0.3 deg) is a heading bias the reported sigmas do not include (a
        simplification). With calibration ``none`` the prior is the sigma per axis: the
        direction then also stands in for the spin-averaged effect of the
        magnetometer's body-fixed axis errors when those are not a variable.
    mag_field_gradient : bool
        Give the magnetometer factor the model field's position Jacobian: the field at
        the pose is ``b_t(p_0) + G (p_t - p_0)`` with ``G = d b_t / d p_t`` at the position
        ``p_0`` where the factor is made (:func:`~inswind.models.field_cache.
        field_gradient`: mostly the rotation of the local level with position, ``|b| / R``
        ~ 8 nT/km, plus the field's own gradient). Without it a horizontal position error
        ``dp`` reads as a rotation of the field by ``dp / R``, which the factor can only
        explain by turning the sonde by as much (docs/live-smoother.md). The batch's
        vectorised magnetometer block carries the same Jacobian.
    imu_gravity_gradient : bool
        In the batch, the IMU factors evaluate gravity at the current estimate of each
        interval's mid position with its position Jacobian
        (:mod:`~inswind.estimators.fgo.imu_gravity`): a horizontal position error ``dp``
        tilts gravity by ``dp / R``, the Schuler feedback ``g / R`` that bounds an INS's
        horizontal errors over the 84-minute Schuler period. Without it gravity is a
        constant of each interval between refreshes and the horizontal channel has no
        such feedback: a navigation-grade hour then reports ~3x the bound's sigma
        (docs/fgo-error-model.md, "Navigation grade against its bound"). The live
        fixed-lag smoother keeps gravity at the estimate (its window is 1-2 % of the
        Schuler period).
    field_model : {"wmm", "launch_site"}
        ``wmm``: WMM2025 at the estimated position (real flights). ``launch_site``: the
        launch-site WMM field held constant in the local-level frame at the sonde,
        ``b_t = C_tn(p_t) b_n(origin)``, the simplification of a simulator that does not
        vary the field along the path.
    baro_factor : {"linearised", "exact"}
        ``linearised``: the native GTSAM form of the pressure-height factor, exact at the
        position where it is made (:func:`~inswind.estimators.fgo.factors.
        make_linearised_pressure_height_factor`); ``exact``: the Python custom factor with
        the exact ellipsoidal height at every evaluation (the reference).
    geopotential_model : {"ussa76", "wgs84"}
        Geopotential -> ellipsoidal height conversion of the pressure height.
    bias_model : {"gauss_markov", "random_walk", "flicker_envelope"}
        The IMU's in-run bias. ``"gauss_markov"`` (default) and ``"flicker_envelope"``:
        a first-order Gauss-Markov process (``B_k - c = phi (B_{k-1} - c) + w``, ``phi =
        exp(-dt / tau)``, ``w`` of variance ``sigma^2 (1 - phi^2)``) around a
        flight-constant turn-on bias ``c`` (six more entries of ``IMU_AXIS_KEY``, prior
        :attr:`~inswind.estimators.fgo.noise.SensorNoise.acc_turn_on_sigma`), for each
        triad whose bias drive is the Gauss-Markov term alone; ``(sigma, tau)`` from
        :func:`~inswind.estimators.fgo.noise.in_run_bias_gm`.
        ``"gauss_markov"`` is the datasheet's single term (the simulator's default bias),
        whose Allan deviation falls below the datasheet bias instability beyond
        ``1.9 tau``; under a flicker floor that keeps wandering there (the simulator's
        ``bias_instability="flicker"``) the live smoother is overconfident mid-flight
        with tactical parts (docs/live-smoother.md). ``"flicker_envelope"`` keeps the
        datasheet drive and lengthens the correlation time until the Allan deviation
        stays at or above the bias instability out to a flight (2 h): honest under that
        flicker floor with tactical parts, but with industrial parts under the
        single-term bias the live smoother's coverage falls (docs/fgo-error-model.md,
        "A bias model for a flicker floor"). ``"random_walk"``: a random walk of the same
        driving PSD ``2 sigma_GM^2 / tau``, whose spread grows without bound (after one
        hour ``sqrt(2 * 3600 / tau)`` times ``sigma_GM``: 6.7 for the tactical HG4930, tau
        159 s; 16.5 for the industrial ADIS16470, tau 26 s).
    wind_prior : bool
        Gauss-Markov prior on the horizontal velocity between post-launch keyframes
        (climatology, not a measurement; reported in the diagnostics).
    wind_prior_sigma_mps, wind_prior_tau_s : float
        Its stationary sigma and correlation time (physics note: 10 m/s, 600 s).
    covariance_keys_per_layer : int
        Velocity keys spread through a layer for its mean covariance.
    """

    keyframe_rate_hz: float = 1.0
    estimate_hard_iron: bool = True
    estimate_mag_axis_error: bool = False
    estimate_field_error: bool = True
    mag_field_gradient: bool = True
    imu_gravity_gradient: bool = True
    field_model: Literal["wmm", "launch_site"] = "wmm"
    baro_factor: Literal["linearised", "exact"] = "linearised"
    geopotential_model: fac.GeopotentialModel = "ussa76"
    bias_model: BiasModel = "gauss_markov"
    wind_prior: bool = False
    wind_prior_sigma_mps: float = 10.0
    wind_prior_tau_s: float = 600.0
    covariance_keys_per_layer: int = 5

    def __post_init__(self) -> None:
        if not 0.0 < self.keyframe_rate_hz <= 1.0:
            raise ValueError("keyframe_rate_hz must be in (0, 1] (frames are 1 Hz)")
        if not isinstance(self.imu_gravity_gradient, bool):
            raise ValueError(f"imu_gravity_gradient must be a bool, got "
                             f"{self.imu_gravity_gradient!r}")
        if self.field_model not in ("wmm", "launch_site"):
            raise ValueError(f"field_model must be 'wmm' or 'launch_site', got "
                             f"{self.field_model!r}")
        if self.baro_factor not in ("linearised", "exact"):
            raise ValueError(f"baro_factor must be 'linearised' or 'exact', got "
                             f"{self.baro_factor!r}")
        if self.geopotential_model not in ("ussa76", "wgs84"):
            raise ValueError(f"geopotential_model must be 'ussa76' or 'wgs84', got "
                             f"{self.geopotential_model!r}")
        if self.bias_model not in BIAS_MODELS:
            raise ValueError(f"bias_model must be one of {BIAS_MODELS}, got "
                             f"{self.bias_model!r}")
        _positive("wind_prior_sigma_mps", self.wind_prior_sigma_mps)
        _positive("wind_prior_tau_s", self.wind_prior_tau_s)
        if self.covariance_keys_per_layer < 1:
            raise ValueError("covariance_keys_per_layer must be >= 1")


@dataclass(frozen=True)
class PrelaunchConfig:
    """The sonde on the ground before launch: keyframes, priors and the first attitude.

    Attributes
    ----------
    keyframe_s : float
        Keyframe spacing before launch (s, >= 1).
    zero_velocity_sigma_mps, position_sigma_m : float
        Pre-launch priors: zero velocity, and the position at the station.
    zero_rate : bool
        Zero rotation between pre-launch keyframes (a static sonde), and a zero-rate
        update of the gyro bias from the first frame.
    zero_rate_sigma_rps : float
        Its 1-sigma as a rate (rad/s).
    guard_s : float
        Pre-launch priors wait this long (must exceed the launch detection delay).
    launch_margin_s : float
        Pre-launch priors are dropped for keyframes later than the detected (back-dated)
        launch time minus this margin (the back-dating is uncertain by a few seconds).
    initial_tilt_sigma_rad, initial_heading_sigma_rad : float
        Prior on the first attitude from level alignment and compass.
    initial_velocity_sigma_mps : float
        Prior on the first velocity.
    """

    keyframe_s: float = 5.0
    zero_velocity_sigma_mps: float = 0.02
    position_sigma_m: float = 3.0
    zero_rate: bool = True
    zero_rate_sigma_rps: float = 2e-4
    guard_s: float = 30.0
    launch_margin_s: float = 5.0
    initial_tilt_sigma_rad: float = 0.05
    initial_heading_sigma_rad: float = 0.5
    initial_velocity_sigma_mps: float = 0.5

    def __post_init__(self) -> None:
        if not self.keyframe_s >= 1.0:
            raise ValueError("prelaunch keyframe_s must be >= 1 s")
        for name in ("zero_velocity_sigma_mps", "position_sigma_m", "zero_rate_sigma_rps",
                     "initial_tilt_sigma_rad", "initial_heading_sigma_rad",
                     "initial_velocity_sigma_mps"):
            _positive(name, getattr(self, name))
        if self.guard_s < 0.0 or self.launch_margin_s < 0.0:
            raise ValueError("guard_s and launch_margin_s must be >= 0")


@dataclass(frozen=True)
class LiveConfig:
    """The fixed-lag smoother (:class:`~inswind.estimators.fgo.live.FixedLagEngine`).

    Attributes
    ----------
    lag_s : float
        Smoother window (s).
    marginalize_every_s : float
        Keys leave the window in blocks of this many seconds (the smoother sees keyframe
        times rounded down to the block), so the window spans ``lag_s`` to ``lag_s +
        marginalize_every_s``. Marginalising the oldest keyframe makes iSAM2
        re-eliminate the whole chain from that leaf to the newest keys (cost proportional
        to the lag); doing it once a block divides that cost by the keyframes per block.
        0 marginalises every keyframe.
    relinearize_threshold : float
        ISAM2 relinearisation threshold of the rotation (rad), the biases (m/s^2, rad/s)
        and the flight constants.
    relinearize_skip : int
        ISAM2 checks for relinearisation every this many updates (GTSAM's default 10):
        checking at every update relinearises the window after each large correction,
        and the update cost grows with the flight.
    relinearize_position_m, relinearize_velocity_mps : float
        ISAM2 relinearisation thresholds of position and velocity, large on purpose. The
        graph is linear in them but for the rotation: the preintegrated IMU residuals are
        ``C_tb,i^T (p_j - p_i - v_i dt - g dt^2/2) - dp`` and ``C_tb,i^T (v_j - v_i - g dt)
        - dv``, whose position and velocity Jacobians depend on rotations only; the
        pressure-height gradient (the ellipsoid normal) turns by 0.16 mrad per km of
        horizontal shift; gravity and the model field are evaluated at the estimate
        outside the factors. Relinearising on a position or velocity change buys nothing
        and costs a relinearisation of the whole window.
    covariance_spread_frames : int
        The frames over which a provisional layer's joint marginal is spread
        (:meth:`~inswind.estimators.fgo.solver.marginals.ConsistentMarginals.start`): the
        layer enters the provisional profile this many frames after the frame that
        closed it, or up to two more (a frame that marginalises or folds, the heaviest of
        the others, is skipped; at the contract's 1 Hz, seconds), with its covariance at
        the estimate of the closing frame; each step pays about a
        ``1 / covariance_spread_frames`` share (~15 ms in all on the tactical flight:
        docs/live-smoother.md).
        ``0``: the whole joint marginal in the closing frame, the layer published there.
    """

    lag_s: float = 60.0
    marginalize_every_s: float = 10.0
    relinearize_threshold: float = 0.05
    relinearize_skip: int = 10
    relinearize_position_m: float = 1000.0
    relinearize_velocity_mps: float = 100.0
    covariance_spread_frames: int = 6

    def __post_init__(self) -> None:
        _positive("lag_s", self.lag_s)
        if self.marginalize_every_s < 0.0:
            raise ValueError("marginalize_every_s must be >= 0")
        for name in ("relinearize_threshold", "relinearize_position_m",
                     "relinearize_velocity_mps"):
            _positive(name, getattr(self, name))
        if self.relinearize_skip < 1:
            raise ValueError("relinearize_skip must be >= 1")
        if not 0 <= self.covariance_spread_frames <= 8:
            raise ValueError("covariance_spread_frames must be in [0, 8] (a layer is "
                             "published within 10 frames of closing)")


@dataclass(frozen=True)
class BatchConfig:
    """The whole-flight solve (:class:`~inswind.estimators.fgo.batch.BatchEngine`).

    Attributes
    ----------
    max_iterations : int
        Levenberg-Marquardt iterations per solve. From the live smoother's estimates the
        first iterations remove the joins between its marginalisation blocks; the rest
        creep along the weakly observed directions.
    refresh_passes : int
        At most this many re-solves after re-evaluating gravity and the model field at
        the solution (skipped when no position moved more than ``refresh_min_shift_m``
        since those were evaluated). The ``"fixed"`` schedule has two refresh points, so
        more than 2 acts only with ``refresh_schedule="converge"``.
    refresh_min_shift_m : float
        Position change (m) that makes a refresh worth its solve (200 m tilts gravity by
        31 urad, 0.3 mm/s^2).
    velocity_tol_mps : float or None
        The solve also stops once an accepted step at the damping floor moves no velocity
        by more than this (m/s); None: error decrease only.
    refresh_schedule : {"fixed", "converge"}
        ``"fixed"``: a refresh after the first 3 iterations and one after the main solve
        (then 5 more iterations), each only while ``refresh_passes`` allows.
        ``"converge"``: the first refresh as in ``"fixed"``, then, after each solve,
        refresh and solve again (``max_iterations``, stopping on the error decrease only,
        not on ``velocity_tol_mps``) while some position moved more than
        ``refresh_min_shift_m`` since the factors were made, up to ``refresh_passes``
        refreshes in all; the diagnostics' ``batch_refresh_settled`` (1 or 0) says whether the
        solution's factors were made within that distance of it. For flights whose
        positions move kilometres in the solve (a long GNSS outage, INS-only).
    """

    max_iterations: int = 10
    refresh_passes: int = 1
    refresh_min_shift_m: float = 200.0
    velocity_tol_mps: float | None = 0.25
    refresh_schedule: Literal["fixed", "converge"] = "fixed"

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError("max_iterations must be >= 1")
        if self.refresh_passes < 0:
            raise ValueError("refresh_passes must be >= 0")
        if not self.refresh_min_shift_m >= 0.0:
            raise ValueError("refresh_min_shift_m must be >= 0")
        if self.velocity_tol_mps is not None:
            _positive("velocity_tol_mps", self.velocity_tol_mps)
        if self.refresh_schedule not in ("fixed", "converge"):
            raise ValueError(f"refresh_schedule must be 'fixed' or 'converge', "
                             f"not {self.refresh_schedule!r}")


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
        Live fixed-lag smoothing or whole-flight batch (replay).
    measurements : tuple of str
        Names in :data:`~inswind.estimators.fgo.measurements.MEASUREMENT_FACTORIES` to use
        when a frame carries the data.
    keep_samples : bool
        Keep every final per-keyframe wind in ``FactorGraphEstimator.samples`` (tests,
        plots); the registry (replay, evaluation, service) turns it off so that memory
        stays flat over a long flight (~180 B per keyframe otherwise).
    noise, graph, prelaunch, live, batch : the sections above
    layer, launch : LayerConfig, LaunchConfig
    """

    calibration: Calibration
    sensor_suite: str | SensorSuite = "paper"
    mode: Literal["fixed_lag", "batch"] = "fixed_lag"
    measurements: tuple[str, ...] = ("baro", "mag", "gnss_velocity", "gnss_position",
                                     "tracking")
    keep_samples: bool = True
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    prelaunch: PrelaunchConfig = field(default_factory=PrelaunchConfig)
    live: LiveConfig = field(default_factory=LiveConfig)
    batch: BatchConfig = field(default_factory=BatchConfig)
    layer: LayerConfig = field(default_factory=LayerConfig)
    launch: LaunchConfig = field(default_factory=LaunchConfig)

    def __post_init__(self) -> None:
        if self.calibration not in CALIBRATIONS:
            raise ValueError(f"calibration must be one of {CALIBRATIONS}, "
                             f"got {self.calibration!r}")
        if self.mode not in ("fixed_lag", "batch"):
            raise ValueError(f"mode must be 'fixed_lag' or 'batch', got {self.mode!r}")
        unknown = [m for m in self.measurements if m not in MEASUREMENT_FACTORIES]
        if unknown:
            raise ValueError(f"unknown measurements {unknown}; known: "
                             f"{sorted(MEASUREMENT_FACTORIES)}")
        for name, cls in (("noise", NoiseConfig), ("graph", GraphConfig),
                          ("prelaunch", PrelaunchConfig), ("live", LiveConfig),
                          ("batch", BatchConfig), ("layer", LayerConfig),
                          ("launch", LaunchConfig)):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"{name} must be a {cls.__name__}, got "
                                f"{type(getattr(self, name)).__name__}")
        # both modes: the batch is initialised by a pass of the live smoother
        if not (self.live.lag_s - self.live.marginalize_every_s
                >= self.prelaunch.guard_s + 10.0):
            raise ValueError("live.lag_s - live.marginalize_every_s must exceed "
                             "prelaunch.guard_s + 10 s (pre-launch priors are added to keys "
                             "still in the window; the batch is initialised by the live "
                             "smoother, so this holds in both modes)")

    def suite(self) -> SensorSuite:
        s = self.sensor_suite
        return get_suite(s) if isinstance(s, str) else s


def replace_path(obj: Any, path: str, value: Any) -> Any:
    """A copy of the frozen dataclass ``obj`` with the field at the dotted ``path``
    (``"live.lag_s"``, ``"layer.live_guard.enabled"``) set to ``value``; every section on
    the way is re-made, so its ``__post_init__`` validates the new value. A list becomes
    a tuple (JSON has no tuples). Raises ``KeyError`` for a name that is not a field."""
    head, _, rest = path.partition(".")
    names = {f.name for f in dataclasses.fields(obj)}
    if head not in names:
        raise KeyError(f"{type(obj).__name__} has no field {head!r}; fields: "
                       f"{', '.join(sorted(names))}")
    if rest:
        return dataclasses.replace(obj, **{head: replace_path(getattr(obj, head), rest,
                                                              value)})
    return dataclasses.replace(obj, **{head: tuple(value) if isinstance(value, list)
                                       else value})


def apply_overrides(cfg: FactorGraphConfig, overrides: Mapping[str, Any]) -> FactorGraphConfig:
    """``cfg`` with every ``{dotted path: value}`` of ``overrides`` applied in order
    (:func:`replace_path`)."""
    for path, value in overrides.items():
        cfg = replace_path(cfg, path, value)
    return cfg
