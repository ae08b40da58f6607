"""Error-state linear model of the sonde's strapdown INS along a known trajectory.

The model is the local-level (ENU) psi-angle error model of [Groves] section 14.2
(eqs. 14.63-14.72 written for ENU), driven by the *true* specific force, body rate and
attitude of a simulated flight, with every sensor error term of the datasheet presets
(:mod:`inswind.models.sensors`) that is linear in an unknown parameter as a state. Errors
are ``estimate - truth`` for the navigation states and the *uncorrected* sensor error for
the sensor states, so a gyro reads ``omega + G_g(omega) s_g + n_g`` and::

    psi'  = -[omega_in x] psi - F_w dv + C_nb G_g(omega_ib_b) s_g + C_nb n_g
    dv'   = -[f_n x] psi - [(2 omega_ie + omega_en) x] dv + dg(dp) + C_nb G_a(f_b) s_a + C_nb n_a
    dp'   = dv                                     (E, N, U metres)

``C_nb_est = (I + [psi x]) C_nb``; ``F_w`` is the Jacobian of the transport rate
``omega_en`` in ``v``; ``dg = (0, 0, 2 g/R dp_U)`` the vertical normal-gravity gradient
(with ``psi`` the attitude error against the true frame the horizontal gravity error is
carried by ``F_w``: together they give the Schuler frequency ``sqrt(g/R)``). The
sensor-error regressor of one triad with true input ``x`` (body) and internal-temperature
change ``dT`` is ``G(x) = [I | I | diag(x) | M(x) | diag(x^2) | I dT |
diag(x) dT]`` for its states

=========  ===  =====================================================================
block      n    model (sensors.py term)
=========  ===  =====================================================================
``bon``    3    turn-on bias ``b_on`` (random constant) plus bias random walk ``b_rw``
``bgm``    3    in-run bias ``b_in``: first-order Gauss-Markov (sigma, tau)
``sf``     3    scale-factor error ``S`` (random constant)
``mis``    6    misalignment ``M`` (off-diagonal elements (01, 02, 10, 12, 20, 21))
``k2``     3    quadratic nonlinearity ``k2 x^2`` (random constant, 1/unit)
``btc``    3    bias temperature coefficient ``b_T`` (only with the internal temperature)
``sftc``   3    scale-factor temperature coefficient ``S_T`` (idem)
=========  ===  =====================================================================

for the gyroscope (``g_*``), the accelerometer (``a_*``) and, with magnetometer aiding,
the magnetometer (``m_*``: its ``bon`` is the hard iron, ``sf`` + ``mis`` the soft-iron and
axis errors). A block is a state only if its prior or driving noise is non-zero (the
presets and the calibration decide). Further states: ``fld`` (3) the field model's error
in ENU (random constant, tesla), ``baro_b`` the pressure-sensor offset (Pa), ``baro_tc``
its temperature coefficient (Pa/K, with the internal temperature), ``gnss_p`` (3) the GNSS
receiver's Gauss-Markov position error, and with a wind prior ``wind`` (2, Gauss-Markov
deviation from climatology) and ``swing`` (4: the pendulum offset and velocity, E and N,
a damped oscillator).

Measurements: before release (static) a zero-velocity update and a zero-rate update (the
step-mean gyro output minus the Earth rate: ``G_g s_g - C_bn [omega_ie x] psi``, noise
``N_g^2 / T``; its correlation with the attitude noise is ignored, which discards
information and so errs on the conservative side); with ``baro`` the pressure height
``dp_U + (b_p + dT k_p + n_p) / (rho g)`` (the standard atmosphere is the truth of the
simulator, so the atmosphere model has no error here); with ``mag`` every magnetometer
sample ``-C_bn [b_n x] psi + G_m(b_b) s_m + C_bn dB + n_m``; GNSS velocity ``dv + n`` and
position ``dp + e_gm + n``; theodolite azimuth and elevation and radar range from the
launch site, linearised in ``dp`` (the tangent frame at the site is taken parallel to the
local ENU: under 1 deg of rotation at 100 km); and, with a wind prior, the identity
``v_hat_h - w_clim = dv_h + wind + swing_v`` as a near-noise-free pseudo-measurement (the
sonde moves with the air plus its swing).

The wind error reported is the horizontal velocity error ``dv_E, dv_N``: a layer wind is
the sonde's velocity averaged over the layer, which removes the swing, and the sonde is
taken to move with the air (no sonde-minus-air lag). With a wind prior the wind state's
error is reported instead (the smoother then has to separate the swing from the wind).

Discretisation. One step is ``step_s`` (1 s by default); the fastest motions whose
modulation of the errors matters are the spin (20 s period) and the swing (about 11 s), so
1 s is 11-20 steps per period, and within a step ``F`` uses the trapezoid mean over the
trajectory samples (10 Hz) of the products ``C_nb G(x)``, ``C_nb f_b`` and
``C_nb N^2 C_nb^T``: a body-fixed error is averaged over the spin exactly as it is
integrated in reality. ``Phi`` and ``Qd`` from :func:`~.linear.discretise`.

What the model cannot represent: quantisation is added as white noise of ``lsb^2/12`` per
sample (a coarse quantiser with little noise, such as the paper's 10-bit accelerometer,
is not white); saturation; the temperature terms when the internal temperature is not
measured (the telemetry does not carry it: the terms are then left out, so the bound is
optimistic for a sonde without a thermostat; for such a sonde the bound with the
temperature known, ``Aiding(internal_temperature=True)``, is the valid lower bound, since
an estimator without the temperature knows less); errors that are not linear in a parameter
(the linearisation of the attitude: beyond a few degrees of attitude error the figures are
an order of magnitude, not a bound); g-sensitivity, vibration rectification, hysteresis
and thermal transients (not in the presets either); the sonde lagging the air; the
correlation of the GNSS position error with the velocity; the Earth-rate and transport
terms' dependence on the position error.

References: [Groves] ch. 3.4, 14.2; [RTS1965]; [VanLoan1978]; the sensor models of
:mod:`inswind.models.sensors`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from inswind.estimators.bound.linear import Measurement, discretise
from inswind.models import earth
from inswind.models.sensors import ScalarSpec, SensorSuite, TriadSpec

FloatArray = NDArray[np.float64]

__all__ = ["Aiding", "BoundConfig", "BoundSamples", "ErrorBudget", "GnssAiding", "InsErrorModel",
           "ScalarBudget", "TrackingAiding", "TriadBudget", "WindPrior", "MIS_PAIRS"]

#: the (row, column) of the misalignment elements, in state order
MIS_PAIRS = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))


class BoundModelError(ValueError):
    """Input the covariance analysis cannot honour (a clear message, nothing lost)."""


# --- error budget: the presets' datasheet terms -------------------------------------------
@dataclass(frozen=True)
class TriadBudget:
    """1-sigma error terms of one triad, SI (see :class:`~inswind.models.sensors.TriadSpec`).

    ``white`` (3,) noise density incl. quantisation ``lsb / sqrt(12 odr)`` (unit/sqrt(Hz));
    ``turn_on`` (3,); ``rw`` rate random walk density; ``gm_sigma``/``gm_tau_s``;
    ``sf``; ``mis``; ``k2`` = ``nonlinearity_fs / full_scale`` (1/unit); ``bias_tempco``
    (unit/K); ``sf_tempco`` (1/K).
    """

    white: FloatArray
    turn_on: FloatArray
    rw: float = 0.0
    gm_sigma: float = 0.0
    gm_tau_s: float = 1.0
    sf: float = 0.0
    mis: float = 0.0
    k2: float = 0.0
    bias_tempco: float = 0.0
    sf_tempco: float = 0.0

    @classmethod
    def from_spec(cls, spec: TriadSpec, *, constants_removed: bool) -> TriadBudget:
        """The spec's terms; ``constants_removed`` zeroes ``b_on``, ``S`` and ``M``."""
        white = spec.white_density_xyz()
        k2 = (spec.nonlinearity_fs / spec.full_scale if math.isfinite(spec.full_scale)
              else 0.0)
        return cls(
            white=white,
            turn_on=np.zeros(3) if constants_removed else spec.turn_on_bias_sigma_xyz(),
            rw=spec.bias_rw_density, gm_sigma=spec.bias_instability_sigma,
            gm_tau_s=spec.bias_tau_s,
            sf=0.0 if constants_removed else spec.scale_factor_sigma,
            mis=0.0 if constants_removed else spec.misalignment_sigma_rad,
            k2=k2, bias_tempco=spec.bias_tempco_per_k, sf_tempco=spec.sf_tempco_per_k)


@dataclass(frozen=True)
class ScalarBudget:
    """Pressure sensor: ``noise`` per sample incl. quantisation (Pa), ``bias`` (Pa),
    ``tempco`` (Pa/K)."""

    noise: float
    bias: float
    tempco: float

    @classmethod
    def from_spec(cls, spec: ScalarSpec, *, constants_removed: bool) -> ScalarBudget:
        """The spec's terms; ``constants_removed`` zeroes the turn-on offset."""
        return cls(noise=spec.sample_sigma(),
                   bias=0.0 if constants_removed else spec.turn_on_bias_sigma,
                   tempco=spec.bias_tempco_per_k)


@dataclass(frozen=True)
class ErrorBudget:
    """The error budget of the gyro, accelerometer, magnetometer and barometer."""

    gyro: TriadBudget
    accel: TriadBudget
    mag: TriadBudget
    baro: ScalarBudget

    @classmethod
    def from_suite(cls, suite: SensorSuite, calibration: str) -> ErrorBudget:
        """Budget of a suite under a calibration of :mod:`inswind.models.sensors`.

        The constant-error sigmas a calibration leaves come from the sensor models'
        ``residual_suite`` (``"none"``: the datasheet; ``"ground_calibrated"``: no turn-on
        bias, scale factor, misalignment or pressure offset; ``"factory"``: the per-unit
        calibration residuals of ``FACTORY_RESIDUALS``), so the bound and the simulator
        read the same numbers.
        """
        from inswind.models import sensors

        known = tuple(getattr(sensors, "CALIBRATIONS", ()))
        if calibration not in known:
            raise BoundModelError(f"unknown calibration {calibration!r}; known: "
                                  f"{', '.join(known)}")
        residual = getattr(sensors, "residual_suite", None)
        if residual is None:  # sensor models without per-calibration residuals
            rm = calibration == "ground_calibrated"
            return cls(gyro=TriadBudget.from_spec(suite.gyro, constants_removed=rm),
                       accel=TriadBudget.from_spec(suite.accel, constants_removed=rm),
                       mag=TriadBudget.from_spec(suite.mag, constants_removed=rm),
                       baro=ScalarBudget.from_spec(suite.baro, constants_removed=rm))
        cal = residual(suite, calibration)
        return cls(gyro=TriadBudget.from_spec(cal.gyro, constants_removed=False),
                   accel=TriadBudget.from_spec(cal.accel, constants_removed=False),
                   mag=TriadBudget.from_spec(cal.mag, constants_removed=False),
                   baro=ScalarBudget.from_spec(cal.baro, constants_removed=False))


# --- measurement sets -----------------------------------------------------------------------
@dataclass(frozen=True)
class GnssAiding:
    """GNSS velocity (white, per axis) and position (Gauss-Markov + white) at every step.

    ``outages_s``: (start, end) intervals in s after release without fixes.
    """

    velocity: bool = True
    position: bool = True
    vel_sigma_mps: float = 0.1
    pos_gm_sigma_m: tuple[float, float, float] = (2.5, 2.5, 5.0)
    pos_gm_tau_s: float = 300.0
    pos_white_m: float = 0.5
    outages_s: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class TrackingAiding:
    """Ground tracking from the launch site: azimuth/elevation (rad) and optional range (m)."""

    angle_sigma_rad: float = math.radians(0.1)
    range_sigma_m: float | None = None
    min_range_m: float = 50.0


@dataclass(frozen=True)
class WindPrior:
    """Climatological wind prior: Gauss-Markov (sigma, tau) per horizontal component.

    ``swing_*``: the pendulum as a damped oscillator (per-axis velocity rms, period,
    damping ratio); ``tie_sigma_mps`` the noise of the pseudo-measurement that ties
    velocity, wind and swing (a regulariser, not a sensor).
    """

    sigma_mps: float = 10.0
    tau_s: float = 600.0
    swing_rms_mps: float = 1.5 / math.sqrt(2.0)
    swing_period_s: float = 11.0
    swing_damping: float = 0.05
    tie_sigma_mps: float = 0.01


@dataclass(frozen=True)
class Aiding:
    """The measurement set (``internal_temperature``: the estimator knows ``dT``)."""

    baro: bool = True
    mag: bool = True
    gnss: GnssAiding | None = None
    tracking: TrackingAiding | None = None
    wind_prior: WindPrior | None = None
    internal_temperature: bool = False


@dataclass(frozen=True)
class BoundConfig:
    """Discretisation, alignment and the priors that are not sensor terms.

    ``step_s`` the filter step (a multiple of the sample interval); ``frame_rate_hz`` the
    rate of the telemetry frames, which carry the pressure, GNSS and tracking (and at which
    the zero-velocity update is applied): a step with several frames uses their mean, a
    step with none skips them; ``mag_rate_hz`` the magnetometer samples used per second;
    ``zupt_sigma_mps`` the zero-velocity update before release; ``zaru`` the zero-rate
    update before release; ``tilt0_sigma_rad``, ``heading0_sigma_rad``, ``v0_sigma_mps``,
    ``p0_sigma_m`` the prior at power-on;
    ``field_error_sigma_t`` the field model's error per ENU axis (0: the simulator's field
    is the model's); ``platform_hard_iron_sigma_t`` hard iron of the sonde itself, added to
    the sensor's offset (0: the simulator has none); ``vertical_coupling`` False drops the
    two paths by which horizontal errors reach the vertical channel, ``-(f_n x psi)_U``
    (the horizontal specific force of the swing and of the wind's accelerations times the
    tilt error) and the Coriolis/Eotvos term ``2 Omega cos(lat) dv_E``: the pressure
    height then fixes the vertical channel only, as in the project's covariance study
    (see ``docs/bound.md`` for what these paths are worth).
    """

    step_s: float = 1.0
    frame_rate_hz: float = 1.0
    mag_rate_hz: float = 10.0
    zupt_sigma_mps: float = 0.01
    zaru: bool = True
    tilt0_sigma_rad: float = math.radians(5.0)
    heading0_sigma_rad: float = math.radians(10.0)
    v0_sigma_mps: float = 0.1
    p0_sigma_m: float = 5.0
    field_error_sigma_t: float = 0.0
    platform_hard_iron_sigma_t: float = 0.0
    vertical_coupling: bool = True


# --- the trajectory, sampled ---------------------------------------------------------------
@dataclass(frozen=True)
class BoundSamples:
    """True trajectory at a uniform sample rate (from power-on), the model's only input.

    ``t_s`` (N,) s; ``t_launch_s``; ``C_nb`` (N, 3, 3); ``f_b``, ``omega_ib_b`` (N, 3)
    true specific force (m/s^2) and inertial rate (rad/s), body; ``lat_rad``, ``h_m``
    (N,); ``v_n`` (N, 3) ENU m/s; ``b_n_t`` (N, 3) field ENU (T); ``rho_g`` (N,) air
    density times gravity (Pa/m, the pressure gradient); ``dtemp_k`` (N,) internal
    temperature minus its value at calibration (K); ``r_site_t`` (N, 3) ENU position
    relative to the launch site (m, tangent frame at the site).
    """

    t_s: FloatArray
    t_launch_s: float
    C_nb: FloatArray
    f_b: FloatArray
    omega_ib_b: FloatArray
    lat_rad: FloatArray
    h_m: FloatArray
    v_n: FloatArray
    b_n_t: FloatArray
    rho_g: FloatArray
    dtemp_k: FloatArray
    r_site_t: FloatArray

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        if n < 3:
            raise BoundModelError("need at least 3 samples")
        dt = np.diff(self.t_s)
        if not np.allclose(dt, dt[0], rtol=1e-6, atol=1e-9):
            raise BoundModelError("samples must be uniform in time")
        for name, shape in (("C_nb", (n, 3, 3)), ("f_b", (n, 3)), ("omega_ib_b", (n, 3)),
                            ("lat_rad", (n,)), ("h_m", (n,)), ("v_n", (n, 3)),
                            ("b_n_t", (n, 3)), ("rho_g", (n,)), ("dtemp_k", (n,)),
                            ("r_site_t", (n, 3))):
            if getattr(self, name).shape != shape:
                raise BoundModelError(f"{name} must have shape {shape}, "
                                      f"got {getattr(self, name).shape}")

    @property
    def dt_s(self) -> float:
        """Sample interval (s)."""
        return float(self.t_s[1] - self.t_s[0])


def _skew3(v: FloatArray) -> FloatArray:
    """``[v x]`` (3, 3) of one vector."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _skew(v: FloatArray) -> FloatArray:
    """``[v x]`` for v (..., 3) -> (..., 3, 3)."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


# --- state layout -----------------------------------------------------------------------------
@dataclass
class _Layout:
    names: list[str] = field(default_factory=list)
    slices: dict[str, slice] = field(default_factory=dict)
    p0: list[float] = field(default_factory=list)
    qc: list[float] = field(default_factory=list)
    decay: list[float] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.p0)

    def add(self, name: str, p0_var: FloatArray, qc: FloatArray | float | None = None,
            decay: float = 0.0) -> None:
        p0_var = np.atleast_1d(np.asarray(p0_var, dtype=float))
        m = p0_var.shape[0]
        a = self.n
        self.slices[name] = slice(a, a + m)
        self.names.append(name)
        self.p0.extend(p0_var.tolist())
        self.qc.extend((np.zeros(m) if qc is None else np.broadcast_to(qc, (m,))).tolist())
        self.decay.extend([decay] * m)


_TRIAD_BLOCKS = ("bon", "bgm", "sf", "mis", "k2", "btc", "sftc")


def _triad_blocks(b: TriadBudget, temperature: bool, extra_bias_var: float = 0.0
                  ) -> list[tuple[str, FloatArray, float, float]]:
    """(block, prior variances, qc, decay) of the triad's non-empty blocks."""
    out: list[tuple[str, FloatArray, float, float]] = []
    bon = b.turn_on ** 2 + extra_bias_var
    if np.any(bon > 0) or b.rw > 0:
        out.append(("bon", bon, b.rw ** 2, 0.0))
    if b.gm_sigma > 0:
        out.append(("bgm", np.full(3, b.gm_sigma ** 2), 2 * b.gm_sigma ** 2 / b.gm_tau_s,
                    1.0 / b.gm_tau_s))
    if b.sf > 0:
        out.append(("sf", np.full(3, b.sf ** 2), 0.0, 0.0))
    if b.mis > 0:
        out.append(("mis", np.full(6, b.mis ** 2), 0.0, 0.0))
    if b.k2 > 0:
        out.append(("k2", np.full(3, b.k2 ** 2), 0.0, 0.0))
    if temperature and b.bias_tempco > 0:
        out.append(("btc", np.full(3, b.bias_tempco ** 2), 0.0, 0.0))
    if temperature and b.sf_tempco > 0:
        out.append(("sftc", np.full(3, b.sf_tempco ** 2), 0.0, 0.0))
    return out


def _regressor(blocks: list[str], x: FloatArray, dT: FloatArray) -> FloatArray:
    """``G(x)`` (N, 3, p): body error per unit of the triad's states, for inputs x (N, 3)."""
    n = x.shape[0]
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    parts = []
    for blk in blocks:
        if blk in ("bon", "bgm"):
            parts.append(eye)
        elif blk == "sf":
            parts.append(eye * x[:, None, :])
        elif blk == "mis":
            m = np.zeros((n, 3, 6))
            for c, (i, j) in enumerate(MIS_PAIRS):
                m[:, i, c] = x[:, j]
            parts.append(m)
        elif blk == "k2":
            parts.append(eye * (x * x)[:, None, :])
        elif blk == "btc":
            parts.append(eye * dT[:, None, None])
        elif blk == "sftc":
            parts.append(eye * (x * dT[:, None])[:, None, :])
    return np.concatenate(parts, axis=2) if parts else np.zeros((n, 3, 0))


class InsErrorModel:
    """The INS error-state model along ``samples`` (a :class:`~.linear.CovarianceModel`).

    Parameters
    ----------
    samples : BoundSamples
    budget : ErrorBudget
    aiding : Aiding
    config : BoundConfig

    Attributes
    ----------
    step_times_s : (K,) time of each step (s, trajectory axis; step 0 is power-on).
    layout names / slices: :attr:`slices` maps block names (``psi``, ``dv``, ``g_sf``, ...)
    to state slices.
    """

    def __init__(self, samples: BoundSamples, budget: ErrorBudget, aiding: Aiding,
                 config: BoundConfig | None = None) -> None:
        cfg = config or BoundConfig()
        self.cfg, self.aiding, self.budget = cfg, aiding, budget
        s = samples
        m = cfg.step_s / s.dt_s
        self._m = int(round(m))
        if self._m < 1 or abs(m - self._m) > 1e-6:
            raise BoundModelError(f"step_s {cfg.step_s} is not a multiple of the sample "
                                  f"interval {s.dt_s}")
        K = (s.t_s.shape[0] - 1) // self._m + 1
        self.n_steps = K
        idx = np.arange(K) * self._m
        self.step_times_s = s.t_s[idx]
        self._idx = idx
        self.t_launch_s = float(s.t_launch_s)
        self.launched = self.step_times_s > self.t_launch_s + 1e-9
        temp = aiding.internal_temperature

        L = _Layout()
        L.add("psi", np.array([cfg.tilt0_sigma_rad, cfg.tilt0_sigma_rad,
                               cfg.heading0_sigma_rad]) ** 2)
        L.add("dv", np.full(3, cfg.v0_sigma_mps ** 2))
        L.add("dp", np.full(3, cfg.p0_sigma_m ** 2))
        self._triads: dict[str, list[str]] = {}
        triads = [("g", budget.gyro, 0.0), ("a", budget.accel, 0.0)]
        if aiding.mag:
            triads.append(("m", budget.mag, cfg.platform_hard_iron_sigma_t ** 2))
        for prefix, tb, extra in triads:
            blocks = _triad_blocks(tb, temp, extra)
            self._triads[prefix] = [b for b, *_ in blocks]
            for blk, p0, qc, dec in blocks:
                L.add(f"{prefix}_{blk}", p0, qc, dec)
        if aiding.mag and cfg.field_error_sigma_t > 0:
            L.add("fld", np.full(3, cfg.field_error_sigma_t ** 2))
        if aiding.baro and budget.baro.bias > 0:
            L.add("baro_b", np.array([budget.baro.bias ** 2]))
        if aiding.baro and temp and budget.baro.tempco > 0:
            L.add("baro_tc", np.array([budget.baro.tempco ** 2]))
        g = aiding.gnss
        if g is not None and g.position:
            sig = np.asarray(g.pos_gm_sigma_m, dtype=float)
            L.add("gnss_p", sig ** 2, 2 * sig ** 2 / g.pos_gm_tau_s, 1.0 / g.pos_gm_tau_s)
        wp = aiding.wind_prior
        if wp is not None:
            L.add("wind", np.full(2, wp.sigma_mps ** 2), 2 * wp.sigma_mps ** 2 / wp.tau_s,
                  1.0 / wp.tau_s)
            w0 = 2 * math.pi / wp.swing_period_s
            L.add("swing", np.array([(wp.swing_rms_mps / w0) ** 2] * 2
                                    + [wp.swing_rms_mps ** 2] * 2))
        self.layout = L
        self.slices = L.slices
        self.n_states = L.n
        self.P0 = np.diag(np.array(L.p0))
        self._qc = np.array(L.qc)
        self._decay = np.array(L.decay)
        # scale: prior sigma, or the sigma the driving noise reaches in an hour
        sc = np.sqrt(np.maximum(np.array(L.p0), self._qc * 3600.0))
        sc[L.slices["psi"]] = 1e-3
        sc[L.slices["dv"]] = 1.0
        sc[L.slices["dp"]] = 1.0
        sc[sc <= 0] = 1.0
        self.scale = sc
        self._precompute(s)

    # --- per-sample and per-step quantities -----------------------------------------------
    def _step_mean(self, a: FloatArray) -> FloatArray:
        """Trapezoid mean over each step of per-sample values a (N, ...) -> (K - 1, ...)."""
        m = self._m
        K = self.n_steps
        n_used = (K - 1) * m + 1
        a = a[:n_used]
        w_inner = a[:-1].reshape(K - 1, m, *a.shape[1:]).sum(axis=1)
        ends = a[m::m]
        starts = a[:-1:m]
        return (w_inner - 0.5 * starts + 0.5 * ends) / m

    def _precompute(self, s: BoundSamples) -> None:
        C = s.C_nb
        sl = self.slices
        # navigation-frame quantities per step
        f_n = np.einsum("nij,nj->ni", C, s.f_b)
        w_ie = earth.omega_ie_n(s.lat_rad)
        w_en = earth.omega_en_n(s.lat_rad, s.h_m, s.v_n)
        self._f_n = self._step_mean(f_n)
        self._w_in = self._step_mean(w_ie + w_en)
        self._w_cor = self._step_mean(2 * w_ie + w_en)
        lat = self._step_mean(s.lat_rad)
        h = self._step_mean(s.h_m)
        R_M, R_N = earth.radii_of_curvature(lat)
        self._Fw = np.zeros((len(lat), 3, 3))
        self._Fw[:, 0, 1] = -1.0 / (R_M + h)
        self._Fw[:, 1, 0] = 1.0 / (R_N + h)
        self._Fw[:, 2, 0] = np.tan(lat) / (R_N + h)
        g = earth.normal_gravity(lat, h)
        self._g_over_r = g / (np.sqrt(R_M * R_N) + h)
        # white-noise covariance in n: C diag(N^2) C^T, step mean
        Ng2 = self.budget.gyro.white ** 2
        Na2 = self.budget.accel.white ** 2
        self._Qpsi = self._step_mean(np.einsum("nij,j,nkj->nik", C, Ng2, C))
        self._Qdv = self._step_mean(np.einsum("nij,j,nkj->nik", C, Na2, C))
        # sensor-error couplings
        self._Fg = None
        self._Fa = None
        if self._triads["g"]:
            Gg = _regressor(self._triads["g"], s.omega_ib_b, s.dtemp_k)
            self._Fg = self._step_mean(np.einsum("nij,njp->nip", C, Gg))
            self._g_slice = slice(sl[f"g_{self._triads['g'][0]}"].start,
                                  sl[f"g_{self._triads['g'][-1]}"].stop)
            self._Gg_mean = self._step_mean(Gg)
        if self._triads["a"]:
            Ga = _regressor(self._triads["a"], s.f_b, s.dtemp_k)
            self._Fa = self._step_mean(np.einsum("nij,njp->nip", C, Ga))
            self._a_slice = slice(sl[f"a_{self._triads['a'][0]}"].start,
                                  sl[f"a_{self._triads['a'][-1]}"].stop)
        self._C_bn_step = np.swapaxes(self._step_mean(C), 1, 2)
        self._w_ie_step = self._step_mean(w_ie)
        # measurement quantities at the steps
        idx = self._idx
        self._rho_g = s.rho_g[idx]
        self._dT = s.dtemp_k[idx]
        self._r_site = s.r_site_t[idx]
        # magnetometer samples: those in (t_{k-1}, t_k] at mag_rate_hz
        self._mag = None
        if self.aiding.mag:
            stride = max(1, int(round(1.0 / (self.cfg.mag_rate_hz * s.dt_s))))
            C_bn = np.swapaxes(C, 1, 2)
            b_b = np.einsum("nij,nj->ni", C_bn, s.b_n_t)
            H_psi = -np.einsum("nij,njk->nik", C_bn, _skew(s.b_n_t))
            G_m = _regressor(self._triads.get("m", []), b_b, s.dtemp_k)
            self._mag = (stride, H_psi, G_m, C_bn)
            mb = self.budget.mag.white * math.sqrt(self.cfg.mag_rate_hz)
            self._mag_var = mb ** 2

    # --- CovarianceModel interface -----------------------------------------------------------
    def transition(self, k: int) -> tuple[FloatArray, FloatArray]:
        """``(Phi, Qd)`` from step k to k + 1."""
        n = self.n_states
        sl = self.slices
        F = np.zeros((n, n))
        P, V, X = sl["psi"], sl["dv"], sl["dp"]
        F[P, P] = -_skew3(self._w_in[k])
        F[P, V] = -self._Fw[k]
        F[V, P] = -_skew3(self._f_n[k])
        F[V, V] = -_skew3(self._w_cor[k])
        F[V.start + 2, X.start + 2] = 2.0 * self._g_over_r[k]
        F[X, V] = np.eye(3)
        if not self.cfg.vertical_coupling:
            F[V.start + 2, P.start:P.start + 2] = 0.0
            F[V.start + 2, V.start:V.start + 2] = 0.0
        if self._Fg is not None:
            F[P, self._g_slice] = self._Fg[k]
        if self._Fa is not None:
            F[V, self._a_slice] = self._Fa[k]
        idx = np.arange(n)
        F[idx, idx] -= self._decay
        if "swing" in sl:
            wp = self.aiding.wind_prior
            assert wp is not None
            w0 = 2 * math.pi / wp.swing_period_s
            a = sl["swing"].start
            for i in range(2):
                F[a + i, a + 2 + i] = 1.0
                F[a + 2 + i, a + i] = -w0 * w0
                F[a + 2 + i, a + 2 + i] = -2 * wp.swing_damping * w0
        Qc = np.diag(self._qc)
        Qc[P, P] = self._Qpsi[k]
        Qc[V, V] = self._Qdv[k]
        if "swing" in sl:
            wp = self.aiding.wind_prior
            assert wp is not None
            w0 = 2 * math.pi / wp.swing_period_s
            a = sl["swing"].start
            for i in range(2):
                Qc[a + 2 + i, a + 2 + i] = 4 * wp.swing_damping * w0 * wp.swing_rms_mps ** 2
        return discretise(F, Qc, self.cfg.step_s)

    def measurements(self, k: int) -> Iterator[Measurement]:
        """The measurements of step k (see the module docstring)."""
        n = self.n_states
        sl = self.slices
        T = self.cfg.step_s
        launched = bool(self.launched[k])
        if k == 0:
            return
        fr = self.cfg.frame_rate_hz
        n_frames = (math.floor(self.step_times_s[k] * fr + 1e-6)
                    - math.floor(self.step_times_s[k - 1] * fr + 1e-6))
        if not launched and n_frames:
            H = np.zeros((3, n))
            H[:, sl["dv"]] = np.eye(3)
            yield Measurement(H, np.full(3, self.cfg.zupt_sigma_mps ** 2 / n_frames))
            if self.cfg.zaru:
                H = np.zeros((3, n))
                H[:, sl["psi"]] = -self._C_bn_step[k - 1] @ _skew3(self._w_ie_step[k - 1])
                if self._Fg is not None:
                    H[:, self._g_slice] = self._Gg_mean[k - 1]
                yield Measurement(H, self.budget.gyro.white ** 2 / T)
        if self.aiding.baro and n_frames:
            H = np.zeros((1, n))
            H[0, sl["dp"].start + 2] = 1.0
            rg = self._rho_g[k]
            if "baro_b" in sl:
                H[0, sl["baro_b"]] = 1.0 / rg
            if "baro_tc" in sl:
                H[0, sl["baro_tc"]] = self._dT[k] / rg
            yield Measurement(H, np.array([(self.budget.baro.noise / rg) ** 2 / n_frames]))
        if self._mag is not None:
            stride, H_psi, G_m, C_bn = self._mag
            j = np.arange(self._idx[k - 1] + stride, self._idx[k] + 1, stride)
            mm = len(j)
            H = np.zeros((mm, 3, n))
            H[:, :, sl["psi"]] = H_psi[j]
            blocks = self._triads.get("m", [])
            if blocks:
                H[:, :, sl[f"m_{blocks[0]}"].start:sl[f"m_{blocks[-1]}"].stop] = G_m[j]
            if "fld" in sl:
                H[:, :, sl["fld"]] = C_bn[j]
            yield Measurement(H.reshape(3 * mm, n), np.tile(self._mag_var, mm))
        t_rel = self.step_times_s[k] - self.t_launch_s
        g = self.aiding.gnss
        if (g is not None and n_frames
                and not any(a <= t_rel < b for a, b in g.outages_s)):
            if g.velocity:
                H = np.zeros((3, n))
                H[:, sl["dv"]] = np.eye(3)
                yield Measurement(H, np.full(3, g.vel_sigma_mps ** 2 / n_frames))
            if g.position:
                H = np.zeros((3, n))
                H[:, sl["dp"]] = np.eye(3)
                H[:, sl["gnss_p"]] = np.eye(3)
                yield Measurement(H, np.full(3, g.pos_white_m ** 2 / n_frames))
        tr = self.aiding.tracking
        if tr is not None and launched and n_frames:
            r = self._r_site[k]
            rh2 = r[0] ** 2 + r[1] ** 2
            rr2 = rh2 + r[2] ** 2
            if rr2 > tr.min_range_m ** 2 and r[2] > 0 and rh2 > 0:
                rh = math.sqrt(rh2)
                rows = [np.array([r[1], -r[0], 0.0]) / rh2,
                        np.array([-r[0] * r[2], -r[1] * r[2], rh2]) / (rh * rr2)]
                var = [tr.angle_sigma_rad ** 2] * 2
                if tr.range_sigma_m is not None:
                    rows.append(r / math.sqrt(rr2))
                    var.append(tr.range_sigma_m ** 2)
                H = np.zeros((len(rows), n))
                H[:, sl["dp"]] = np.array(rows)
                yield Measurement(H, np.array(var) / n_frames)
        wp = self.aiding.wind_prior
        if wp is not None and launched:
            H = np.zeros((2, n))
            H[:, sl["dv"].start:sl["dv"].start + 2] = np.eye(2)
            H[:, sl["wind"]] = np.eye(2)
            a = sl["swing"].start
            H[:, a + 2:a + 4] = np.eye(2)
            yield Measurement(H, np.full(2, wp.tie_sigma_mps ** 2))

    # --- outputs -------------------------------------------------------------------------------
    def wind_indices(self) -> NDArray[np.intp]:
        """State indices of the reported wind error (E, N)."""
        if "wind" in self.slices:
            a = self.slices["wind"].start
        else:
            a = self.slices["dv"].start
        return np.array([a, a + 1], dtype=np.intp)
