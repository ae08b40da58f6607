"""Datasheet error models of the sonde's sensors: IMU triads, magnetometer, barometer, thermometer.

Measurement model of a triad (accelerometer, gyroscope, magnetometer), per output sample k
at the output data rate ``odr_hz`` (dt = 1/odr_hz), with ``x`` the true input resolved in
the sensor (body) frame::

    y = Q( sat( (I + S + S_T (T - T_cal) + M) @ x + k2 * x**2
                + b_on + b_in(t) + b_rw(t) + b_T (T - T_cal) + n_w ) )

``S``      diag scale-factor error, drawn once per power-up, N(0, scale_factor_sigma) per axis.
``S_T``    diag scale-factor temperature coefficient (1/K), N(0, sf_tempco_per_k) per axis.
``M``      misalignment / cross-coupling: zero diagonal, each off-diagonal element
           N(0, misalignment_sigma_rad) (small-angle; a cross-axis sensitivity in % is used
           as the same dimensionless number where the datasheet gives that instead).
``k2``     quadratic nonlinearity, per axis ``N(0, 1) * nonlinearity_fs / full_scale``, so
           that the deviation at full scale is ``nonlinearity_fs * full_scale`` (1 sigma).
``b_on``   turn-on bias, drawn once per power-up, N(0, turn_on_bias_sigma) per axis.
``b_in``   bias instability: stationary first-order Gauss-Markov (sigma, tau), exact
           discretisation ``b[k] = phi b[k-1] + sigma sqrt(1 - phi^2) w[k]``,
           ``phi = exp(-dt/tau)``, initial state drawn from N(0, sigma^2).
``b_rw``   bias random walk (rate random walk density K, unit/s/sqrt(Hz)):
           ``b[k] = b[k-1] + K sqrt(dt) w[k]``, starting at 0 at power-up.
``b_T``    bias temperature coefficient (unit/K), N(0, bias_tempco_per_k) per axis.
``n_w``    white noise, root-PSD ``N`` (``noise_density``): per-sample sigma ``N sqrt(odr_hz)``.
``sat``    clip to +/- full_scale;  ``Q``  round to the nearest multiple of ``lsb``
           (``lsb = 0`` means no quantisation, ``full_scale = inf`` no saturation).

Noise convention. ``N`` is the value whose Allan deviation is ``ADEV(tau) = N / sqrt(tau)``
(i.e. the angle/velocity random walk coefficient, ARW[deg/sqrt(h)] = 60 * N[deg/s/sqrt(Hz)]).
This is how the vendors used here quote "noise density" (ADXL345: "Figure 52 [Allan
deviation] shows that the noise density is 290 ug/sqrt(Hz)", with 0.75 LSB * 3.9 mg = 2.9 mg
per 100 Hz sample = 290 ug * sqrt(100)). A strictly one-sided PSD would be sqrt(2) larger;
the per-sample sigma ``N sqrt(odr)`` reproduces the random walk of the *integrated* output,
which is what navigation sees; the per-sample rms of a real part also depends on its filter.

Datasheet "typical +/-X" values are taken as 1 sigma; guaranteed min/max limits +/-X (with no
typical value) as 3 sigma. Temperature coefficients quoted as "+/-" are drawn per axis with
that sigma (unknown sign). ``T_cal`` is 298.15 K (25 degC, the datasheet reference) unless
the model is constructed with another ``t_cal_k``; ``temp_k=None`` omits the temperature terms.

Calibration (explicit, never defaulted): ``"none"`` keeps every error; ``"ground_calibrated"``
removes the constant errors ``b_on``, ``S`` and ``M`` (the paper's "constant errors are
removed by ground calibration" [Ye]) and keeps ``b_in``, ``b_rw``, ``n_w``, the temperature
terms (a one-temperature calibration cannot see them), ``k2`` and ``Q``/``sat``;
``"factory"`` leaves the residuals of a manufacturer's per-unit calibration (tumble test
for accelerometer bias and scale, rate table for gyro scale, a hard/soft-iron fit for the
magnetometer): ``b_on``, ``S`` and ``M`` drawn with the residual sigmas of
:data:`FACTORY_RESIDUALS` (:func:`residual_spec`), everything else as ``"none"``. The
constant-error sigmas a calibration leaves, :func:`residual_spec` /
:func:`residual_suite`, are what the estimators take as priors.

Scalar sensors (pressure, temperature)::

    y = Q( sat( x + b_on + b_T (T - T_cal) + n ) ),   n ~ N(0, noise_sigma) per sample.

Simplifications (each makes the sensor look better than it is, except where noted): no
g-sensitivity of the gyros, no vibration rectification, no hysteresis, no thermal transients,
a single Gauss-Markov term stands in for the flicker floor of the Allan curve (it matches the
datasheet minimum and is lower on either side; ``bias_instability="flicker"`` draws a flicker
floor instead, to test the estimators against this one), no bias random walk unless a
datasheet gives one, the sensor's internal filter and group delay are not modelled.

Sampling. The truth must arrive at ``odr_hz``; ``measure(..., truth_rate_hz=R)`` with ``R`` an
integer multiple ``m`` of ``odr_hz`` block-averages each run of ``m`` truth samples (an ideal
integrate-and-dump anti-alias filter) and returns ``N // m`` samples. Successive ``measure``
calls continue the same power-up (the Gauss-Markov and random-walk states carry over); build a
new model for a new power-up.

Preset values carry a tag in their comment: ``[DS]`` read from the datasheet text in this
session; ``[DS*]`` datasheet value as recalled, not re-read here (verify against the cited
revision before relying on it); ``[ASSUMED]`` the datasheet gives nothing: an engineering
assumption stated as such. Only the IMU differs between the presets (magnetometer,
barometer and thermometer are the same parts), so that presets compare IMU grades.

References: [IEEE952], [ElSheimy2008], [Groves] ch. 4.4, and the datasheets cited per preset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from inswind import InswindError
from inswind.models.allan import (
    GM_ADEV_PEAK_FACTOR,
    GM_TAU_PEAK_FACTOR,
    flicker_gm_bank,
    gauss_markov_from_bias_instability,
)

Calibration = Literal["none", "ground_calibrated", "factory"]
CALIBRATIONS: tuple[str, ...] = get_args(Calibration)
#: how the simulator draws the in-run bias: the datasheet's one Gauss-Markov term, or a
#: flicker floor (:func:`inswind.models.allan.flicker_gm_bank`) of the same Allan minimum
BiasInstabilityModel = Literal["gauss_markov", "flicker"]
BIAS_INSTABILITY_MODELS: tuple[str, ...] = get_args(BiasInstabilityModel)
#: the flicker bank's longest correlation time (s): its Allan floor stays flat to ~2 h
FLICKER_TAU_MAX_S = 16 * 3600.0

# --- unit conversions (SI inside) ---------------------------------------------------------
G0_MPS2 = 9.80665                        #: standard gravity, m/s^2 (datasheet "g")
MG_MPS2 = 1e-3 * G0_MPS2                 #: 1 mg in m/s^2
UG_MPS2 = 1e-6 * G0_MPS2                 #: 1 ug in m/s^2
DEG_RAD = math.pi / 180.0                #: 1 deg (or deg/s) in rad (rad/s)
DEG_PER_H_RAD_S = DEG_RAD / 3600.0       #: 1 deg/h in rad/s
DEG_PER_SQRT_H = DEG_RAD / 60.0          #: 1 deg/sqrt(h) in rad/sqrt(s) (= rad/s/sqrt(Hz))
M_PER_S_PER_SQRT_H = 1.0 / 60.0          #: 1 m/s/sqrt(h) in m/s^2/sqrt(Hz)
GAUSS_T = 1e-4                           #: 1 gauss in tesla
HPA_PA = 100.0                           #: 1 hPa (mbar) in Pa
T_CAL_K = 298.15                         #: datasheet reference temperature, 25 degC


class SensorModelError(InswindError, ValueError):
    """A sensor specification or a measure() call that the model cannot honour."""


def arw_deg_per_sqrt_h(spec: TriadSpec) -> float:
    """Angle random walk of a gyro spec in deg/sqrt(h) (= 60 x density in deg/s/sqrt(Hz))."""
    return spec.noise_density / DEG_PER_SQRT_H


def vrw_m_per_s_per_sqrt_h(spec: TriadSpec) -> float:
    """Velocity random walk of an accelerometer spec in m/s/sqrt(h)."""
    return spec.noise_density / M_PER_S_PER_SQRT_H


def density_ug_per_sqrt_hz(spec: TriadSpec) -> float:
    """Accelerometer noise density in ug/sqrt(Hz)."""
    return spec.noise_density / UG_MPS2


def bias_instability_peak(spec: TriadSpec) -> float:
    """Peak Allan deviation of the spec's Gauss-Markov bias (= the datasheet BI it maps)."""
    return spec.bias_instability_sigma * GM_ADEV_PEAK_FACTOR


def bias_instability_deg_per_h(spec: TriadSpec) -> float:
    """Gyro in-run bias stability (Allan minimum the GM model reproduces), deg/h."""
    return bias_instability_peak(spec) / DEG_PER_H_RAD_S


def per_sample_sigma(spec: TriadSpec) -> float:
    """White-noise sigma of one output sample, ``noise_density * sqrt(odr_hz)`` (x/y axes)."""
    return spec.noise_density * math.sqrt(spec.odr_hz)


def _gm(bi: float, tau_min_s: float) -> tuple[float, float]:
    return gauss_markov_from_bias_instability(bi, tau_min_s)


# --- specifications ------------------------------------------------------------------------
@dataclass(frozen=True)
class TriadSpec:
    """Error specification of a three-axis sensor, SI units (module docstring for the model).

    Attributes
    ----------
    name : part and setting, e.g. ``"L3G4200D +/-500 dps"``.
    full_scale : saturation limit, unit of the input (m/s^2, rad/s or T); ``inf`` = none.
    lsb : output resolution (same unit); 0 = no quantisation.
    noise_density : white-noise root-PSD N (unit/sqrt(Hz)); ADEV(tau) = N/sqrt(tau).
    turn_on_bias_sigma : 1-sigma turn-on (power-up) bias.
    bias_instability_sigma, bias_tau_s : Gauss-Markov bias sigma and correlation time (s).
    bias_rw_density : rate random walk K (unit/s/sqrt(Hz)).
    scale_factor_sigma : 1-sigma scale-factor error (fraction).
    misalignment_sigma_rad : 1-sigma of each off-diagonal coupling element (rad, small-angle).
    nonlinearity_fs : 1-sigma nonlinearity at full scale, fraction of full scale.
    bias_tempco_per_k : 1-sigma bias temperature coefficient (unit/K).
    sf_tempco_per_k : 1-sigma scale-factor temperature coefficient (fraction/K).
    odr_hz : output data rate (Hz).
    source : datasheet(s) the numbers come from.
    noise_density_axes, turn_on_bias_sigma_axes : optional per-axis (x, y, z) overrides of the
        two scalar fields (e.g. ADXL345 z-axis noise 430 vs 290 ug/sqrt(Hz)); the scalar
        fields then hold the x/y value.
    """

    name: str
    full_scale: float
    lsb: float
    noise_density: float
    turn_on_bias_sigma: float
    bias_instability_sigma: float
    bias_tau_s: float
    bias_rw_density: float = 0.0
    scale_factor_sigma: float = 0.0
    misalignment_sigma_rad: float = 0.0
    nonlinearity_fs: float = 0.0
    bias_tempco_per_k: float = 0.0
    sf_tempco_per_k: float = 0.0
    odr_hz: float = 100.0
    source: str = "..."
    noise_density_axes: tuple[float, float, float] | None = None
    turn_on_bias_sigma_axes: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        nonneg = ("lsb", "noise_density", "turn_on_bias_sigma", "bias_instability_sigma",
                  "bias_rw_density", "scale_factor_sigma", "misalignment_sigma_rad",
                  "nonlinearity_fs", "bias_tempco_per_k", "sf_tempco_per_k")
        for k in nonneg:
            v = getattr(self, k)
            if not (v >= 0.0 and math.isfinite(v)):
                raise SensorModelError(f"{self.name}: {k} must be finite and >= 0, got {v}")
        if not self.full_scale > 0.0:
            raise SensorModelError(f"{self.name}: full_scale must be > 0")
        if not (self.odr_hz > 0.0 and math.isfinite(self.odr_hz)):
            raise SensorModelError(f"{self.name}: odr_hz must be > 0")
        if self.bias_instability_sigma > 0.0 and not self.bias_tau_s > 0.0:
            raise SensorModelError(f"{self.name}: bias_tau_s must be > 0 with a GM bias")
        for k in ("noise_density_axes", "turn_on_bias_sigma_axes"):
            v = getattr(self, k)
            if v is not None and (len(v) != 3 or min(v) < 0.0):
                raise SensorModelError(f"{self.name}: {k} must be 3 values >= 0")

    def noise_density_xyz(self) -> NDArray[np.float64]:
        """Per-axis white-noise density, shape (3,)."""
        v = self.noise_density_axes
        return np.array(v if v is not None else (self.noise_density,) * 3, dtype=float)

    def turn_on_bias_sigma_xyz(self) -> NDArray[np.float64]:
        """Per-axis turn-on bias sigma, shape (3,)."""
        v = self.turn_on_bias_sigma_axes
        return np.array(v if v is not None else (self.turn_on_bias_sigma,) * 3, dtype=float)

    # -- the datasheet as noise: the one mapping the simulator's estimators use (factor
    #    graph, raw INS covariance, bound)
    def white_psd_xyz(self) -> NDArray[np.float64]:
        """Per-axis white-noise PSD of the output, ``N^2 + lsb^2 / (12 odr)``
        (unit^2/Hz), shape (3,): the datasheet density and the output quantisation, white
        at the output rate (uniform rounding error of variance ``lsb^2 / 12`` per sample,
        [Widrow])."""
        return self.noise_density_xyz() ** 2 + self.lsb**2 / (12.0 * self.odr_hz)

    def white_density_xyz(self) -> NDArray[np.float64]:
        """Per-axis white-noise density incl. quantisation, ``sqrt(white_psd_xyz())``
        (unit/sqrt(Hz)), shape (3,)."""
        return np.sqrt(self.white_psd_xyz())

    def sample_sigma_xyz(self) -> NDArray[np.float64]:
        """Per-axis 1-sigma white noise of one output sample, ``sqrt(N^2 odr + lsb^2 / 12)``
        (unit), shape (3,): the density over the output bandwidth plus quantisation."""
        return np.sqrt(self.noise_density_xyz() ** 2 * self.odr_hz + self.lsb**2 / 12.0)

    def gm_drive_psd(self) -> float:
        """PSD of the white noise driving the first-order Gauss-Markov bias,
        ``2 sigma_GM^2 / tau`` (unit^2/s^2/Hz; 0 without a Gauss-Markov term): the
        stationary variance ``sigma_GM^2`` of ``db/dt = -b / tau + w`` ([IEEE952],
        Annex C)."""
        if self.bias_instability_sigma <= 0.0:
            return 0.0
        return 2.0 * self.bias_instability_sigma**2 / self.bias_tau_s


@dataclass(frozen=True)
class ScalarSpec:
    """Error specification of a scalar sensor (pressure in Pa, temperature in K).

    ``full_scale_min``/``full_scale_max`` bound the output (saturation), ``lsb`` is the output
    resolution (0 = none), ``noise_sigma`` the white noise of one sample, ``turn_on_bias_sigma``
    the 1-sigma offset of one unit, ``bias_tempco_per_k`` the 1-sigma offset temperature
    coefficient (unit/K, against the sensor temperature passed to ``measure``).
    """

    name: str
    full_scale_min: float
    full_scale_max: float
    lsb: float
    noise_sigma: float
    turn_on_bias_sigma: float
    bias_tempco_per_k: float = 0.0
    source: str = "..."

    def __post_init__(self) -> None:
        if not self.full_scale_max > self.full_scale_min:
            raise SensorModelError(f"{self.name}: full_scale_max must exceed full_scale_min")
        for k in ("lsb", "noise_sigma", "turn_on_bias_sigma", "bias_tempco_per_k"):
            v = getattr(self, k)
            if not (v >= 0.0 and math.isfinite(v)):
                raise SensorModelError(f"{self.name}: {k} must be finite and >= 0, got {v}")

    def sample_sigma(self) -> float:
        """1-sigma white noise of one output sample incl. quantisation,
        ``sqrt(noise_sigma^2 + lsb^2 / 12)`` (unit)."""
        return math.sqrt(self.noise_sigma**2 + self.lsb**2 / 12.0)


@dataclass(frozen=True)
class SensorSuite:
    """The sonde's sensor set: one preset of :data:`PRESETS` (or :data:`PAPER_IMPLIED`)."""

    name: str
    accel: TriadSpec
    gyro: TriadSpec
    mag: TriadSpec
    baro: ScalarSpec
    temp: ScalarSpec
    description: str
    source: str


# --- error models --------------------------------------------------------------------------
def _readonly(a: ArrayLike) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class TriadConstantErrors:
    """The errors drawn once per power-up (read-only arrays, SI units).

    ``bias`` (3,), ``scale_factor`` (3,) fraction, ``misalignment`` (3, 3) zero diagonal,
    ``k2`` (3,) 1/unit, ``bias_tempco`` (3,) unit/K, ``sf_tempco`` (3,) 1/K,
    ``gm_initial`` (3,) Gauss-Markov state at power-up.
    """

    bias: NDArray[np.float64]
    scale_factor: NDArray[np.float64]
    misalignment: NDArray[np.float64]
    k2: NDArray[np.float64]
    bias_tempco: NDArray[np.float64]
    sf_tempco: NDArray[np.float64]
    gm_initial: NDArray[np.float64]

    @property
    def matrix(self) -> NDArray[np.float64]:
        """``I + S + M`` (3, 3): the linear part of the model at T = T_cal."""
        return np.eye(3) + np.diag(self.scale_factor) + self.misalignment


def _check_calibration(calibration: str) -> None:
    if calibration not in CALIBRATIONS:
        raise SensorModelError(f"calibration must be one of {CALIBRATIONS}, got {calibration!r}")


def _decimation(odr_hz: float, truth_rate_hz: float | None) -> int:
    if truth_rate_hz is None:
        return 1
    ratio = truth_rate_hz / odr_hz
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
        raise SensorModelError(
            f"truth rate {truth_rate_hz} Hz is not an integer multiple of odr {odr_hz} Hz")
    return m


def _block_mean(a: NDArray[np.float64], m: int) -> NDArray[np.float64]:
    if m == 1:
        return a
    n = a.shape[0]
    if n % m:
        raise SensorModelError(f"{n} truth samples do not split into blocks of {m}")
    return a.reshape(n // m, m, *a.shape[1:]).mean(axis=1)


def _quantise_saturate(y: NDArray[np.float64], lo: float, hi: float,
                       lsb: float) -> NDArray[np.float64]:
    np.clip(y, lo, hi, out=y)
    if lsb > 0.0:
        np.round(y / lsb, out=y)
        y *= lsb
    return y


class TriadErrorModel:
    """One powered-up triad: constant errors drawn at construction, ``measure`` adds the rest.

    Parameters
    ----------
    spec : TriadSpec
    calibration : {"none", "ground_calibrated", "factory"}, keyword-only, required.
    rng : numpy.random.Generator, keyword-only; draws the constant errors and the initial
        Gauss-Markov state.
    t_cal_k : float, keyword-only
        Temperature (K) at which the temperature terms vanish (default 298.15 K, datasheet
        reference; a ground calibration would use the launch-site temperature).
    bias_instability : {"gauss_markov", "flicker"}, keyword-only
        The in-run bias: the one Gauss-Markov term of the spec (default; the module's
        stated simplification), or a flicker floor with the same Allan minimum that stays
        flat out to hours (:func:`~inswind.models.allan.flicker_gm_bank`, correlation
        times up to ``FLICKER_TAU_MAX_S`` or 16 x the Allan minimum's time). The flicker
        bank draws from its own stream (spawned from ``rng``), so every other draw is the
        same with either model: an A/B of the bias model alone. It exists to test the
        estimators against the simplification, never to make them look better: its bias
        wanders further over a flight than the single term's.
    """

    def __init__(self, spec: TriadSpec, *, calibration: Calibration,
                 rng: np.random.Generator, t_cal_k: float = T_CAL_K,
                 bias_instability: BiasInstabilityModel = "gauss_markov") -> None:
        _check_calibration(calibration)
        if bias_instability not in BIAS_INSTABILITY_MODELS:
            raise SensorModelError(f"bias_instability {bias_instability!r}: use one of "
                                   f"{', '.join(BIAS_INSTABILITY_MODELS)}")
        self.spec = spec
        self.calibration: Calibration = calibration
        self.t_cal_k = float(t_cal_k)
        # draw everything whatever the calibration, so every option consumes the same
        # stream; the constant errors with the sigmas the calibration leaves
        res = residual_spec(spec, calibration)
        bias = rng.standard_normal(3) * res.turn_on_bias_sigma_xyz()
        sf = rng.standard_normal(3) * res.scale_factor_sigma
        mis = rng.standard_normal((3, 3)) * res.misalignment_sigma_rad
        np.fill_diagonal(mis, 0.0)
        fs = spec.full_scale
        k2 = (rng.standard_normal(3) * spec.nonlinearity_fs / fs if math.isfinite(fs)
              else np.zeros(3))
        b_tc = rng.standard_normal(3) * spec.bias_tempco_per_k
        sf_tc = rng.standard_normal(3) * spec.sf_tempco_per_k
        gm0 = rng.standard_normal(3) * spec.bias_instability_sigma
        self._const = TriadConstantErrors(
            bias=_readonly(bias), scale_factor=_readonly(sf), misalignment=_readonly(mis),
            k2=_readonly(k2), bias_tempco=_readonly(b_tc), sf_tempco=_readonly(sf_tc),
            gm_initial=_readonly(gm0))
        self._gm_state = gm0.copy()
        self._rw_state = np.zeros(3)
        dt = 1.0 / spec.odr_hz
        self._phi = math.exp(-dt / spec.bias_tau_s) if spec.bias_instability_sigma > 0 else 0.0
        self._gm_drive = spec.bias_instability_sigma * math.sqrt(1.0 - self._phi**2)
        self._rw_step = spec.bias_rw_density * math.sqrt(dt)
        self._white = spec.noise_density_xyz() * math.sqrt(spec.odr_hz)
        self._flicker: tuple[np.random.Generator, NDArray[np.float64], NDArray[np.float64],
                             NDArray[np.float64]] | None = None
        if bias_instability == "flicker" and spec.bias_instability_sigma > 0.0:
            tau_min = GM_TAU_PEAK_FACTOR * spec.bias_tau_s
            tau_c, sig = flicker_gm_bank(GM_ADEV_PEAK_FACTOR * spec.bias_instability_sigma,
                                         tau_min, max(FLICKER_TAU_MAX_S, 16.0 * tau_min))
            frng = rng.spawn(1)[0]
            phi = np.exp(-dt / tau_c)
            state = frng.standard_normal((len(tau_c), 3)) * sig
            self._flicker = (frng, phi, sig * np.sqrt(1.0 - phi**2), state)

    @property
    def constant_errors(self) -> TriadConstantErrors:
        """The power-up draws (read-only); zeros for bias/S/M when ground calibrated."""
        return self._const

    def measure(self, x_true: ArrayLike, temp_k: ArrayLike | None,
                rng: np.random.Generator, *,
                truth_rate_hz: float | None = None) -> NDArray[np.float64]:
        """Measured outputs for a block of true inputs (vectorised; continues the power-up).

        Parameters
        ----------
        x_true : array_like, shape (N, 3)
            True input in the sensor frame (body frame ``b``): ``f_b`` m/s^2,
            ``omega_ib_b`` rad/s or ``b_b`` T, at ``odr_hz`` (or at ``truth_rate_hz``).
        temp_k : array_like, shape (N,), or None
            Sensor temperature (K); None omits the temperature terms.
        rng : numpy.random.Generator
            Draws the white noise, Gauss-Markov and random-walk increments.
        truth_rate_hz : float, optional
            Rate of ``x_true`` if it is an integer multiple m of ``odr_hz``: the truth is
            block-averaged over m samples first and N // m outputs are returned.

        Returns
        -------
        ndarray, shape (N // m, 3)
            Sensor output, same unit as ``x_true``, quantised to ``lsb``.
        """
        spec = self.spec
        x = np.asarray(x_true, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise SensorModelError(f"x_true must have shape (N, 3), got {x.shape}")
        m = _decimation(spec.odr_hz, truth_rate_hz)
        x = _block_mean(x, m)
        n = x.shape[0]
        c = self._const
        y = x @ c.matrix.T
        y += c.bias
        if np.any(c.k2):
            y += c.k2 * x * x
        if temp_k is not None:
            t = np.asarray(temp_k, dtype=float)
            if t.shape != (n * m,):
                raise SensorModelError(f"temp_k must have shape ({n * m},), got {t.shape}")
            dT = _block_mean(t, m) - self.t_cal_k
            y += dT[:, None] * (c.bias_tempco + c.sf_tempco * x)
        if n == 0:
            return y
        w = rng.standard_normal((n, 3))
        y += w * self._white
        if self._gm_drive > 0.0:
            drive = rng.standard_normal((n, 3)) * self._gm_drive  # drawn with either model
            if self._flicker is None:
                b_gm, _ = lfilter([1.0], [1.0, -self._phi], drive, axis=0,
                                  zi=(self._phi * self._gm_state)[None, :])
                self._gm_state = b_gm[-1].copy()
                y += b_gm
        if self._flicker is not None:
            frng, phi, drive_sigma, state = self._flicker
            for j in range(len(phi)):
                d = frng.standard_normal((n, 3)) * drive_sigma[j]
                b_j, _ = lfilter([1.0], [1.0, -phi[j]], d, axis=0,
                                 zi=(phi[j] * state[j])[None, :])
                state[j] = b_j[-1]
                y += b_j
        if self._rw_step > 0.0:
            b_rw = np.cumsum(rng.standard_normal((n, 3)) * self._rw_step, axis=0)
            b_rw += self._rw_state
            self._rw_state = b_rw[-1].copy()
            y += b_rw
        return _quantise_saturate(y, -spec.full_scale, spec.full_scale, spec.lsb)


@dataclass(frozen=True)
class ScalarConstantErrors:
    """Power-up draws of a scalar sensor: ``bias`` and ``bias_tempco`` (floats, SI)."""

    bias: float
    bias_tempco: float


class ScalarErrorModel:
    """One powered-up scalar sensor (pressure or temperature); see module docstring.

    Parameters
    ----------
    spec : ScalarSpec
    calibration : {"none", "ground_calibrated", "factory"}, keyword-only, required;
        ``"ground_calibrated"`` removes the turn-on offset (a radiosonde ground check),
        ``"factory"`` leaves the datasheet's offset (the datasheet accuracy of a
        factory-trimmed pressure sensor is already what its calibration leaves).
    rng : numpy.random.Generator, keyword-only.
    t_cal_k : float, keyword-only; temperature (K) at which the tempco term vanishes.
    """

    def __init__(self, spec: ScalarSpec, *, calibration: Calibration,
                 rng: np.random.Generator, t_cal_k: float = T_CAL_K) -> None:
        _check_calibration(calibration)
        self.spec = spec
        self.calibration: Calibration = calibration
        self.t_cal_k = float(t_cal_k)
        bias = float(rng.standard_normal() * residual_scalar_spec(spec, calibration
                                                                  ).turn_on_bias_sigma)
        tc = float(rng.standard_normal() * spec.bias_tempco_per_k)
        self._const = ScalarConstantErrors(bias=bias, bias_tempco=tc)

    @property
    def constant_errors(self) -> ScalarConstantErrors:
        """The power-up draws (frozen)."""
        return self._const

    def measure(self, x_true: ArrayLike, temp_k: ArrayLike | None,
                rng: np.random.Generator) -> NDArray[np.float64]:
        """Measured values, shape (N,), for true values ``x_true`` (N,) (Pa or K).

        ``temp_k`` (N,) is the sensor temperature for the tempco term (None omits it).
        """
        x = np.asarray(x_true, dtype=float)
        if x.ndim != 1:
            raise SensorModelError(f"x_true must have shape (N,), got {x.shape}")
        c = self._const
        y = x + c.bias
        if temp_k is not None:
            t = np.asarray(temp_k, dtype=float)
            if t.shape != x.shape:
                raise SensorModelError(f"temp_k must have shape {x.shape}, got {t.shape}")
            y = y + c.bias_tempco * (t - self.t_cal_k)
        y = y + rng.standard_normal(x.shape) * self.spec.noise_sigma
        return _quantise_saturate(y, self.spec.full_scale_min, self.spec.full_scale_max,
                                  self.spec.lsb)


@dataclass(frozen=True)
class SuiteErrorModel:
    """All five sensors of one suite powered up together (convenience)."""

    accel: TriadErrorModel
    gyro: TriadErrorModel
    mag: TriadErrorModel
    baro: ScalarErrorModel
    temp: ScalarErrorModel

    @classmethod
    def power_up(cls, suite: SensorSuite, *, calibration: Calibration,
                 rng: np.random.Generator, t_cal_k: float = T_CAL_K) -> SuiteErrorModel:
        """Draw every sensor's constant errors (in the order accel, gyro, mag, baro, temp)."""
        kw = dict(calibration=calibration, rng=rng, t_cal_k=t_cal_k)
        return cls(accel=TriadErrorModel(suite.accel, **kw),  # type: ignore[arg-type]
                   gyro=TriadErrorModel(suite.gyro, **kw),  # type: ignore[arg-type]
                   mag=TriadErrorModel(suite.mag, **kw),  # type: ignore[arg-type]
                   baro=ScalarErrorModel(suite.baro, **kw),  # type: ignore[arg-type]
                   temp=ScalarErrorModel(suite.temp, **kw))  # type: ignore[arg-type]


# =========================================================================================
# Presets
# =========================================================================================

# ---- the paper's parts [Ye] Table I --------------------------------------------------------
# Analog Devices ADXL345 data sheet Rev. E, Table 1 and "Noise performance" section.
# Setting per [Ye]: +/-4 g, fixed 10-bit resolution, 100 Hz ODR (normal power).
_ADXL345_BI, _ADXL345_TAU = _gm(100.0 * UG_MPS2, 100.0)
ADXL345_4G_10BIT = TriadSpec(
    name="ADXL345 +/-4 g 10-bit, 100 Hz",
    full_scale=4.0 * G0_MPS2,              # [DS] +/-4 g range (codes -512..511 at 128 LSB/g)
    lsb=G0_MPS2 / 128.0,                   # [DS] 128 LSB/g typ (115..141) at +/-4 g 10-bit
    # [DS] "noise density is 290 ug/sqrt(Hz) for the x-axis and y-axis and 430 ug/sqrt(Hz)
    # for the z-axis" (from the Allan deviation, Fig. 52); = Table 1's 0.75 / 1.1 LSB rms at
    # 100 Hz, LSBs of 3.9 mg (the noise row is for "+/-2 g 10-bit or full resolution").
    # At the paper's 7.8 mg LSB the same noise is 0.37 LSB: the paper's "0.75 LSB" = 5.9 mg
    # is twice the datasheet noise (see PAPER_IMPLIED).
    noise_density=290.0 * UG_MPS2,
    noise_density_axes=(290.0 * UG_MPS2, 290.0 * UG_MPS2, 430.0 * UG_MPS2),
    # [DS*] 0 g output x, y: -150..+150 mg; z: -250..+250 mg (min/max -> 3 sigma)
    turn_on_bias_sigma=50.0 * MG_MPS2,
    turn_on_bias_sigma_axes=(50.0 * MG_MPS2, 50.0 * MG_MPS2, 250.0 / 3.0 * MG_MPS2),
    # [DS] "absolute resolution of approximately 100 ug" = Allan floor (Fig. 52);
    # [ASSUMED] floor at tau = 100 s. GM: sigma = 100 ug / 0.6174, T = 100 s / 1.8926.
    bias_instability_sigma=_ADXL345_BI, bias_tau_s=_ADXL345_TAU,
    scale_factor_sigma=0.01,               # [DS*] sensitivity deviation from ideal +/-1 %
    misalignment_sigma_rad=0.01,           # [DS*] cross-axis sensitivity +/-1 % (alignment 0.1 deg)
    nonlinearity_fs=0.005,                 # [DS*] nonlinearity +/-0.5 % FS
    bias_tempco_per_k=0.4 * MG_MPS2,       # [DS*] 0 g offset vs temperature (x, y) ~0.4 mg/degC
    sf_tempco_per_k=1e-4,                  # [DS*] sensitivity change vs temperature 0.01 %/degC
    odr_hz=100.0,                          # [DS] noise spec at 100 Hz ODR (below 100 Hz the
                                           # per-sample noise in LSB stays the same: use 100 Hz)
    source="Analog Devices ADXL345 data sheet Rev. E, Table 1; Noise Performance section, Fig. 52",
)

# STMicroelectronics L3G4200D data sheet, Doc ID 17116 Rev 3 (Dec 2010), Table 4.
# Setting per [Ye]: +/-500 dps. The datasheet sensitivity at 500 dps is 17.50 mdps/digit
# (8.75 at 250 dps, 70 at 2000 dps); the paper's 12.5 mdps/digit matches no L3G4200D setting.
_L3G_BI, _L3G_TAU = _gm(0.01 * DEG_RAD, 100.0)
L3G4200D_500DPS = TriadSpec(
    name="L3G4200D +/-500 dps, 100 Hz",
    full_scale=500.0 * DEG_RAD,            # [DS*] FS = 500 dps
    lsb=17.5e-3 * DEG_RAD,                 # [DS*] So = 17.50 mdps/digit at FS 500
    noise_density=0.03 * DEG_RAD,          # [DS*] Rn = 0.03 dps/sqrt(Hz) (ARW 1.8 deg/sqrt(h))
    turn_on_bias_sigma=15.0 * DEG_RAD,     # [DS*] DVoff zero-rate level +/-15 dps typ at FS 500
    # [ASSUMED] not in the datasheet: in-run stability 0.01 dps (36 deg/h) at tau 100 s,
    # the order published for consumer MEMS gyros of that generation.
    bias_instability_sigma=_L3G_BI, bias_tau_s=_L3G_TAU,
    scale_factor_sigma=0.01,               # [ASSUMED] sensitivity tolerance not given: 1 %
    misalignment_sigma_rad=0.01,           # [ASSUMED] cross-axis not given: 1 % (as ADXL345)
    nonlinearity_fs=0.002,                 # [DS*] NL 0.2 % FS
    bias_tempco_per_k=0.03 * DEG_RAD,      # [DS*] OffDr +/-0.03 dps/degC
    sf_tempco_per_k=0.02 / 125.0,          # [DS*] SoDr +/-2 % over -40..+85 degC (linearised)
    odr_hz=100.0,                          # [DS*] ODR 100/200/400/800 Hz
    source="STMicroelectronics L3G4200D data sheet, Doc ID 17116 Rev 3, Table 4",
)

# Honeywell HMC5883L data sheet (Form #900405 Rev E), Tables 1 and 9 (Configuration B gains).
# Gain 1090 LSB/gauss (default; recommended field range +/-1.3 Ga), output -2048..2047.
HMC5883L_1P3GA = TriadSpec(
    name="HMC5883L gain 1090 LSB/Ga, single-measurement mode at 10 Hz",
    full_scale=2047.0 / 1090.0 * GAUSS_T,  # [DS] output saturates at 2047 counts
    lsb=GAUSS_T / 1090.0,                  # [DS] 0.92 mG/LSb digital resolution
    # [DS] noise floor 2 milli-gauss (std dev of 100 samples, no averaging): per-sample sigma
    # at the 10 Hz the sonde triggers; density = 2 mG / sqrt(10 Hz).
    noise_density=2e-3 * GAUSS_T / math.sqrt(10.0),
    turn_on_bias_sigma=0.0,                # datasheet gives no offset (the ASIC's set/reset
                                           # offset cancellation); the sonde's hard iron is a
                                           # platform effect for the scenario, not the sensor
    bias_instability_sigma=0.0, bias_tau_s=1.0,
    scale_factor_sigma=0.02,               # [ASSUMED] gain tolerance not given: 2 %
    misalignment_sigma_rad=0.002,          # [DS*] cross-axis sensitivity +/-0.2 % FS/gauss
    nonlinearity_fs=0.001,                 # [DS*] linearity 0.1 % FS (+/-2 gauss input range)
    # [DS*] sensitivity tempco -0.3 %/degC *uncompensated*; the datasheet's self-test
    # compensation removes it and no residual is given: not modelled (a simplification).
    sf_tempco_per_k=0.0,
    odr_hz=10.0,                           # [DS*] single-measurement mode up to 160 Hz
    source="Honeywell HMC5883L data sheet Form #900405 Rev E, Table 1, Table 9",
)

# TE Connectivity (MEAS) MS5611-01BA03 data sheet, "Technical data / Sensor performances".
MS5611_OSR4096 = ScalarSpec(
    name="MS5611-01BA03 OSR 4096",
    full_scale_min=10.0 * HPA_PA,          # [DS] range 10..1200 mbar
    full_scale_max=1200.0 * HPA_PA,
    lsb=1.0,                               # [DS] compensated output P in 0.01 mbar units
    noise_sigma=0.012 * HPA_PA,            # [DS] resolution RMS 0.012 mbar at OSR 4096
    turn_on_bias_sigma=1.5 * HPA_PA / 3.0,  # [DS] accuracy 25 degC, 750 mbar: -1.5..+1.5 mbar
    # [DS] error band -20..+85 degC, 450..1100 mbar: +/-2.5 mbar (after one-point autozero).
    # Linearised over the 45 K from 25 to -20 degC as a 3-sigma bound: 250 Pa / 3 / 45 K.
    # Below 450 mbar the datasheet gives no accuracy (a sounding goes to ~10 mbar).
    bias_tempco_per_k=2.5 * HPA_PA / 3.0 / 45.0,
    source="TE Connectivity MS5611-01BA03 data sheet, Sensor performances (VDD = 3 V)",
)

# Vaisala RS41-SG temperature sensor (data sheet B211321EN). [DS*] values as recalled: range
# -90..+60 degC, resolution 0.01 degC, combined uncertainty in sounding 0.3 degC (k = 2) ->
# 0.15 K (1 sigma) offset, reproducibility in sounding 0.2 degC (k = 2, twin-sonde
# differences) -> 0.2 / 2 / sqrt(2) = 0.07 K per sonde, used as white noise (conservative:
# part of it is slowly varying). Laboratory noise < 0.06 degC (Rosoldi et al., AMT preprint).
RS41_TEMPERATURE = ScalarSpec(
    name="RS41-like air temperature sensor",
    full_scale_min=183.15, full_scale_max=333.15,
    lsb=0.01, noise_sigma=0.07, turn_on_bias_sigma=0.15,
    source="Vaisala RS41-SG data sheet B211321EN, Temperature (values recalled, [DS*])",
)

# ---- consumer: Bosch BMI088 (physics note: 0.84 deg/sqrt(h) = 60 x 0.014 dps/sqrt(Hz)) --------
# Bosch Sensortec BMI088 data sheet BST-BMI088-DS001 (rev 1.4+), Table 1 (accelerometer) and
# Table 2 (gyroscope); values [DS*]. Settings: accel +/-6 g, gyro +/-500 dps, 100 Hz.
_BMI_A_BI, _BMI_A_TAU = _gm(40.0 * UG_MPS2, 100.0)
_BMI_G_BI, _BMI_G_TAU = _gm(2.0 * DEG_PER_H_RAD_S, 100.0)
BMI088_ACCEL_6G = TriadSpec(
    name="BMI088 accelerometer +/-6 g, 100 Hz",
    full_scale=6.0 * G0_MPS2,              # [DS*] ranges 3/6/12/24 g
    lsb=G0_MPS2 / 5460.0,                  # [DS*] 5460 LSB/g at +/-6 g (16 bit)
    noise_density=175.0 * UG_MPS2,         # [DS*] output noise density 175 ug/sqrt(Hz)
    turn_on_bias_sigma=20.0 * MG_MPS2,     # [DS*] zero-g offset +/-20 mg typ
    # [ASSUMED] no in-run stability in the datasheet: 40 ug Allan floor at 100 s
    bias_instability_sigma=_BMI_A_BI, bias_tau_s=_BMI_A_TAU,
    scale_factor_sigma=0.005,              # [ASSUMED] sensitivity tolerance 0.5 %
    misalignment_sigma_rad=0.005,          # [DS*] cross-axis sensitivity 0.5 %
    nonlinearity_fs=0.005,                 # [DS*] nonlinearity 0.5 % FS
    bias_tempco_per_k=0.2 * MG_MPS2,       # [DS*] offset temperature drift 0.2 mg/K
    sf_tempco_per_k=2e-5,                  # [DS*] sensitivity temperature drift 0.002 %/K
    odr_hz=100.0,
    source="Bosch Sensortec BMI088 data sheet BST-BMI088-DS001, Table 1 (accelerometer)",
)
BMI088_GYRO_500DPS = TriadSpec(
    name="BMI088 gyroscope +/-500 dps, 100 Hz",
    full_scale=500.0 * DEG_RAD,            # [DS*] ranges 125..2000 dps
    lsb=DEG_RAD / 65.536,                  # [DS*] 65.536 LSB/(deg/s) at +/-500 dps
    noise_density=0.014 * DEG_RAD,         # [DS*] rate noise density 0.014 dps/sqrt(Hz)
    turn_on_bias_sigma=1.0 * DEG_RAD,      # [DS*] zero-rate offset +/-1 dps
    # [DS*] bias stability 2 deg/h (Bosch product information, not Table 2);
    # [ASSUMED] Allan minimum at 100 s
    bias_instability_sigma=_BMI_G_BI, bias_tau_s=_BMI_G_TAU,
    scale_factor_sigma=0.01,               # [DS*] sensitivity tolerance +/-1 %
    misalignment_sigma_rad=0.01,           # [DS*] cross-axis sensitivity +/-1 %
    nonlinearity_fs=0.0005,                # [DS*] nonlinearity 0.05 % FS
    bias_tempco_per_k=0.015 * DEG_RAD,     # [DS*] zero-rate offset change 0.015 dps/K
    sf_tempco_per_k=3e-4,                  # [DS*] sensitivity change 0.03 %/K
    odr_hz=100.0,
    source="Bosch Sensortec BMI088 data sheet BST-BMI088-DS001, Table 2 (gyroscope)",
)

# ---- industrial: Analog Devices ADIS16470 ---------------------------------------------------
# ADIS16470 data sheet (Rev. C), Table 1. Front-page numbers [DS*]: gyro +/-2000 dps, in-run
# bias stability 8 deg/h, ARW 0.34 deg/sqrt(h); accel +/-40 g, in-run bias stability 13 ug,
# VRW 0.037 m/s/sqrt(h). The physics note's "industrial" row assumed 0.2 deg/sqrt(h): this
# part is 1.7x noisier in ARW. 32-bit outputs (OUT + LOW registers) make Q negligible.
_ADIS_A_BI, _ADIS_A_TAU = _gm(13.0 * UG_MPS2, 50.0)
_ADIS_G_BI, _ADIS_G_TAU = _gm(8.0 * DEG_PER_H_RAD_S, 50.0)
ADIS16470_ACCEL = TriadSpec(
    name="ADIS16470 accelerometer +/-40 g (32-bit), 100 Hz",
    full_scale=40.0 * G0_MPS2,             # [DS*]
    lsb=1.25 * MG_MPS2 / 65536.0,          # [DS*] 1.25 mg/LSB (16-bit) / 2^16 for 32-bit
    noise_density=0.037 * M_PER_S_PER_SQRT_H,  # [DS*] VRW 0.037 m/s/sqrt(h)
    turn_on_bias_sigma=3.0 * MG_MPS2,      # [ASSUMED] bias repeatability of this class: 3 mg
    bias_instability_sigma=_ADIS_A_BI, bias_tau_s=_ADIS_A_TAU,  # [DS*] 13 ug; [ASSUMED] 50 s
    scale_factor_sigma=0.001,              # [DS*] factory-calibrated sensitivity ~0.1 %
    misalignment_sigma_rad=0.05 * DEG_RAD,  # [DS*] axis-to-axis misalignment ~0.05 deg
    nonlinearity_fs=0.001,                 # [DS*] ~0.1 % FS (best-fit straight line)
    bias_tempco_per_k=0.05 * MG_MPS2,      # [ASSUMED] 0.05 mg/K residual after compensation
    odr_hz=100.0,                          # decimated from 2 kHz internally
    source="Analog Devices ADIS16470 data sheet Rev. C, Table 1 (values [DS*])",
)
ADIS16470_GYRO = TriadSpec(
    name="ADIS16470 gyroscope +/-2000 dps (32-bit), 100 Hz",
    full_scale=2000.0 * DEG_RAD,           # [DS*]
    lsb=0.1 * DEG_RAD / 65536.0,           # [DS*] 0.1 dps/LSB (16-bit) / 2^16 for 32-bit
    noise_density=0.34 * DEG_PER_SQRT_H,   # [DS*] ARW 0.34 deg/sqrt(h)
    turn_on_bias_sigma=0.2 * DEG_RAD,      # [DS*] initial bias error ~+/-0.2 dps (1 sigma)
    bias_instability_sigma=_ADIS_G_BI, bias_tau_s=_ADIS_G_TAU,  # [DS*] 8 deg/h; [ASSUMED] 50 s
    scale_factor_sigma=0.001,              # [DS*] factory-calibrated sensitivity ~0.1 %
    misalignment_sigma_rad=0.05 * DEG_RAD,  # [DS*] ~0.05 deg
    nonlinearity_fs=0.001,                 # [DS*] ~0.1 % FS
    bias_tempco_per_k=0.007 * DEG_RAD,     # [DS*] ~0.007 dps/degC (1 sigma)
    odr_hz=100.0,
    source="Analog Devices ADIS16470 data sheet Rev. C, Table 1 (values [DS*])",
)

# ---- tactical: Honeywell HG4930 (physics note: 0.04 deg/sqrt(h)) -----------------------------
# Honeywell HG4930 MEMS IMU data sheet (N61-1523-000-000), performance table [DS*]:
# gyro ARW <= 0.04 deg/sqrt(h), in-run bias stability 0.25 deg/h (1 sigma), bias repeatability
# 7 deg/h (1 sigma), range +/-200 deg/s; accel VRW <= 0.06 m/s/sqrt(h), in-run stability
# 0.025 mg, repeatability 1.7 mg, range +/-20 g. Output quantisation is far below the noise:
# not modelled (lsb = 0). Temperature terms are compensated inside the IMU: not modelled.
_HG49_A_BI, _HG49_A_TAU = _gm(0.025 * MG_MPS2, 300.0)
_HG49_G_BI, _HG49_G_TAU = _gm(0.25 * DEG_PER_H_RAD_S, 300.0)
HG4930_ACCEL = TriadSpec(
    name="HG4930 accelerometer, 100 Hz guidance output",
    full_scale=20.0 * G0_MPS2, lsb=0.0,
    noise_density=0.06 * M_PER_S_PER_SQRT_H,
    turn_on_bias_sigma=1.7 * MG_MPS2,
    bias_instability_sigma=_HG49_A_BI, bias_tau_s=_HG49_A_TAU,  # [ASSUMED] Allan min at 300 s
    scale_factor_sigma=1000e-6,            # [DS*] scale-factor accuracy ~1000 ppm
    misalignment_sigma_rad=0.0,            # compensated in the IMU; residual not given
    odr_hz=100.0,
    source="Honeywell HG4930 MEMS IMU data sheet N61-1523-000-000 (values [DS*])",
)
HG4930_GYRO = TriadSpec(
    name="HG4930 gyroscope, 100 Hz guidance output",
    full_scale=200.0 * DEG_RAD, lsb=0.0,
    noise_density=0.04 * DEG_PER_SQRT_H,
    turn_on_bias_sigma=7.0 * DEG_PER_H_RAD_S,
    bias_instability_sigma=_HG49_G_BI, bias_tau_s=_HG49_G_TAU,  # [ASSUMED] Allan min at 300 s
    scale_factor_sigma=500e-6,             # [DS*] scale-factor accuracy ~500 ppm
    misalignment_sigma_rad=0.0,
    odr_hz=100.0,
    source="Honeywell HG4930 MEMS IMU data sheet N61-1523-000-000 (values [DS*])",
)

# ---- navigation: Honeywell HG9900 (physics note: 0.002 deg/sqrt(h)) --------------------------
# Honeywell HG9900 IMU brochure N61-1638-000-000 as quoted (all 1 sigma) by IS4S NavToolkit
# `hg9900_model` [DS, secondary]: gyro bias 0.0035 deg/h, ARW 0.002 deg/sqrt(h), scale factor
# 5 ppm; accel bias 25 ug, scale factor 100 ppm; no VRW listed. The single "bias" figure is
# used both as turn-on bias and as in-run stability ([ASSUMED] Allan minimum at 3600 s).
_HG99_A_BI, _HG99_A_TAU = _gm(25.0 * UG_MPS2, 3600.0)
_HG99_G_BI, _HG99_G_TAU = _gm(0.0035 * DEG_PER_H_RAD_S, 3600.0)
HG9900_ACCEL = TriadSpec(
    name="HG9900 accelerometer, 100 Hz",
    full_scale=30.0 * G0_MPS2, lsb=0.0,    # [DS*] range ~+/-30 g (irrelevant on a sonde)
    noise_density=10.0 * UG_MPS2,          # [ASSUMED] VRW not listed: 10 ug/sqrt(Hz) (Q-Flex class)
    turn_on_bias_sigma=25.0 * UG_MPS2,
    bias_instability_sigma=_HG99_A_BI, bias_tau_s=_HG99_A_TAU,
    scale_factor_sigma=100e-6,
    odr_hz=100.0,
    source="Honeywell HG9900 brochure N61-1638-000-000 via NavToolkit hg9900_model",
)
HG9900_GYRO = TriadSpec(
    name="HG9900 gyroscope (RLG), 100 Hz",
    full_scale=400.0 * DEG_RAD, lsb=0.0,   # [DS*] range ~+/-400 deg/s
    noise_density=0.002 * DEG_PER_SQRT_H,
    turn_on_bias_sigma=0.0035 * DEG_PER_H_RAD_S,
    bias_instability_sigma=_HG99_G_BI, bias_tau_s=_HG99_G_TAU,
    scale_factor_sigma=5e-6,
    odr_hz=100.0,
    source="Honeywell HG9900 brochure N61-1638-000-000 via NavToolkit hg9900_model",
)

_COMMON_SOURCES = ("HMC5883L Form #900405 Rev E; MS5611-01BA03 data sheet; "
                   "Vaisala RS41-SG data sheet B211321EN")


def _suite(name: str, accel: TriadSpec, gyro: TriadSpec, description: str) -> SensorSuite:
    return SensorSuite(name=name, accel=accel, gyro=gyro, mag=HMC5883L_1P3GA,
                       baro=MS5611_OSR4096, temp=RS41_TEMPERATURE, description=description,
                       source=f"{accel.source}; {gyro.source}; {_COMMON_SOURCES}")


# ---- what a manufacturer's per-unit calibration leaves ("factory") ----------------------
# Per part (TriadSpec.name): the constant-error sigmas after the factory's calibration of
# that unit, applied by residual_spec(spec, "factory"). A part absent from the table keeps
# its datasheet values: for the factory-calibrated IMUs (ADIS16470, HG4930, HG9900) the
# datasheet's bias repeatability, scale-factor accuracy and misalignment are already the
# residuals of the manufacturer's calibration (their datasheets quote post-calibration
# performance). The turn-on bias of a calibrated unit is its run-to-run repeatability: a
# calibration removes the unit's fixed offset, not the change from one power-up to the next.
FACTORY_RESIDUALS: dict[str, dict[str, object]] = {
    ADXL345_4G_10BIT.name: dict(
        # [ASSUMED] six-position tumble test: offset to the run-to-run repeatability of
        # this class of MEMS accelerometer, ~5 mg (1 sigma); no repeatability in the
        # datasheet; the z axis the same after calibration
        turn_on_bias_sigma=5.0 * MG_MPS2, turn_on_bias_sigma_axes=None,
        # [ASSUMED] tumble-test sensitivity and cross-axis residuals: 0.1 %, 1 mrad
        # (limited by the 10-bit output: 1 LSB = 0.8 % of g, averaged over many samples)
        scale_factor_sigma=1e-3, misalignment_sigma_rad=1e-3),
    L3G4200D_500DPS.name: dict(
        # [ASSUMED] zero-rate level after calibration: the power-up repeatability,
        # 0.5 dps (the +/-15 dps datasheet spread is mostly a fixed per-unit offset)
        turn_on_bias_sigma=0.5 * DEG_RAD,
        # [ASSUMED] rate-table residuals: sensitivity 0.1 %, cross-axis 1 mrad
        scale_factor_sigma=1e-3, misalignment_sigma_rad=1e-3),
    BMI088_ACCEL_6G.name: dict(
        # [ASSUMED] tumble test: offset to the power-up repeatability, 2 mg; sensitivity
        # and cross-axis residuals 0.05 %, 0.5 mrad
        turn_on_bias_sigma=2.0 * MG_MPS2, scale_factor_sigma=5e-4,
        misalignment_sigma_rad=5e-4),
    BMI088_GYRO_500DPS.name: dict(
        # [ASSUMED] zero-rate offset after calibration: power-up repeatability 0.05 dps;
        # rate-table residuals: sensitivity 0.05 %, cross-axis 0.5 mrad
        turn_on_bias_sigma=0.05 * DEG_RAD, scale_factor_sigma=5e-4,
        misalignment_sigma_rad=5e-4),
    HMC5883L_1P3GA.name: dict(
        # [ASSUMED] hard/soft-iron (ellipsoid) fit of the mounted magnetometer: residual
        # gain 0.2 % and non-orthogonality 1 mrad (the fit's quality with the 2 mG
        # noise and the 0.92 mG LSB over a field of ~500 mG)
        scale_factor_sigma=2e-3, misalignment_sigma_rad=1e-3),
}


def residual_spec(spec: TriadSpec, calibration: Calibration) -> TriadSpec:
    """The triad's constant-error sigmas after ``calibration`` (the rest unchanged).

    ``"none"``: the datasheet; ``"ground_calibrated"``: no turn-on bias, scale factor or
    misalignment; ``"factory"``: :data:`FACTORY_RESIDUALS` for the part (its datasheet
    values when it has no entry).
    """
    _check_calibration(calibration)
    if calibration == "none":
        return spec
    if calibration == "ground_calibrated":
        return replace(spec, turn_on_bias_sigma=0.0, turn_on_bias_sigma_axes=None,
                       scale_factor_sigma=0.0, misalignment_sigma_rad=0.0)
    return replace(spec, **FACTORY_RESIDUALS.get(spec.name, {}))  # type: ignore[arg-type]


def residual_scalar_spec(spec: ScalarSpec, calibration: Calibration) -> ScalarSpec:
    """A scalar sensor's offset sigma after ``calibration``: removed by
    ``"ground_calibrated"`` (a radiosonde ground check), the datasheet's otherwise."""
    _check_calibration(calibration)
    return replace(spec, turn_on_bias_sigma=0.0) if calibration == "ground_calibrated" else spec


def residual_suite(suite: SensorSuite, calibration: Calibration) -> SensorSuite:
    """Every sensor of ``suite`` through :func:`residual_spec` /
    :func:`residual_scalar_spec`: the constant-error sigmas the calibration leaves."""
    return replace(suite, accel=residual_spec(suite.accel, calibration),
                   gyro=residual_spec(suite.gyro, calibration),
                   mag=residual_spec(suite.mag, calibration),
                   baro=residual_scalar_spec(suite.baro, calibration),
                   temp=residual_scalar_spec(suite.temp, calibration))


#: The five datasheet presets, keyed by grade. Only the IMU differs between them.
PRESETS: dict[str, SensorSuite] = {
    "paper": _suite("paper", ADXL345_4G_10BIT, L3G4200D_500DPS,
                    "the paper's parts [Ye] Table I: ADXL345 (+/-4 g, 10 bit) and L3G4200D "
                    "(+/-500 dps) at 100 Hz, HMC5883L, MS5611 barometer, RS41-like thermometer"),
    "consumer": _suite("consumer", BMI088_ACCEL_6G, BMI088_GYRO_500DPS,
                       "consumer MEMS: Bosch BMI088 (gyro ARW 0.84 deg/sqrt(h))"),
    "industrial": _suite("industrial", ADIS16470_ACCEL, ADIS16470_GYRO,
                         "industrial MEMS: Analog Devices ADIS16470 (ARW 0.34 deg/sqrt(h))"),
    "tactical": _suite("tactical", HG4930_ACCEL, HG4930_GYRO,
                       "tactical MEMS: Honeywell HG4930 (ARW 0.04 deg/sqrt(h))"),
    "navigation": _suite("navigation", HG9900_ACCEL, HG9900_GYRO,
                         "navigation grade: Honeywell HG9900 RLG IMU (ARW 0.002 deg/sqrt(h))"),
}

# ---- the paper's *implied* error budget (not a real sensor) ---------------------------------
# [Ye]'s Table II follows from accelerometer white noise alone with a perfect attitude:
# 0.75 LSB at 1/128 g = 5.86 mg rms per 10 Hz sample. Expressed as a density that gives that
# sigma for a 10 Hz sample: N = 5.86 mg / sqrt(10 Hz) = 1.85 mg/sqrt(Hz). The spec runs at
# 100 Hz like the others (per-sample sigma 18.5 mg; means of 10 samples have 5.86 mg).
# Everything else is error-free: no bias, scale factor, misalignment, quantisation or
# saturation; gyro, magnetometer, barometer and thermometer perfect.
PAPER_IMPLIED_ACCEL_SIGMA_10HZ = 0.75 * G0_MPS2 / 128.0


def _perfect_triad(name: str) -> TriadSpec:
    return TriadSpec(name=name, full_scale=math.inf, lsb=0.0, noise_density=0.0,
                     turn_on_bias_sigma=0.0, bias_instability_sigma=0.0, bias_tau_s=1.0,
                     odr_hz=100.0, source="error-free (the paper's implied assumption)")


def _perfect_scalar(name: str) -> ScalarSpec:
    return ScalarSpec(name=name, full_scale_min=-math.inf, full_scale_max=math.inf, lsb=0.0,
                      noise_sigma=0.0, turn_on_bias_sigma=0.0,
                      source="error-free (the paper's implied assumption)")


PAPER_IMPLIED = SensorSuite(
    name="paper_implied",
    accel=replace(_perfect_triad("paper-implied accelerometer (white noise only)"),
                  noise_density=PAPER_IMPLIED_ACCEL_SIGMA_10HZ / math.sqrt(10.0),
                  source="[Ye] Table I: ADXL345 0.75 LSB x 7.8 mg at 10 Hz (paper's reading)"),
    gyro=_perfect_triad("error-free gyroscope"),
    mag=_perfect_triad("error-free magnetometer"),
    baro=_perfect_scalar("error-free barometer"),
    temp=_perfect_scalar("error-free thermometer"),
    description=("the paper's implied error budget, NOT a real sensor: accelerometer white "
                 "noise 5.9 mg per 10 Hz sample only, every other sensor and error perfect"),
    source="[Ye] Table I/II; inswind physics-limits note",
)

#: Error-free sensors: for consistency tests (noise-free sensors must give truth winds).
IDEAL = SensorSuite(
    name="ideal",
    accel=_perfect_triad("error-free accelerometer"),
    gyro=_perfect_triad("error-free gyroscope"),
    mag=_perfect_triad("error-free magnetometer"),
    baro=_perfect_scalar("error-free barometer"),
    temp=_perfect_scalar("error-free thermometer"),
    description="error-free sensors, NOT a real sensor: for tests of the estimators' algebra",
    source="none (tests)",
)

#: Every named suite: the five presets plus "paper_implied" and "ideal".
ALL_SUITES: dict[str, SensorSuite] = {**PRESETS, "paper_implied": PAPER_IMPLIED, "ideal": IDEAL}


def get_suite(name: str) -> SensorSuite:
    """The suite called ``name`` (a :data:`PRESETS` key or ``"paper_implied"``)."""
    try:
        return ALL_SUITES[name]
    except KeyError:
        raise SensorModelError(
            f"unknown sensor suite {name!r}; known: {', '.join(ALL_SUITES)}") from None


__all__ = [
    "ALL_SUITES", "CALIBRATIONS", "FACTORY_RESIDUALS", "IDEAL", "PAPER_IMPLIED", "PRESETS",
    "T_CAL_K", "Calibration",
    "ScalarConstantErrors", "ScalarErrorModel", "ScalarSpec", "SensorModelError",
    "SensorSuite", "SuiteErrorModel", "TriadConstantErrors", "TriadErrorModel", "TriadSpec",
    "arw_deg_per_sqrt_h", "bias_instability_deg_per_h", "bias_instability_peak",
    "density_ug_per_sqrt_hz", "get_suite", "per_sample_sigma", "residual_scalar_spec",
    "residual_spec", "residual_suite", "vrw_m_per_s_per_sqrt_h",
]
