"""Datasheet to graph noise: the sensor noise and priors the factor graph uses.

:meth:`SensorNoise.from_suite` maps a datasheet suite (:mod:`inswind.models.sensors`) and
what the calibration leaves of it (:func:`inswind.models.sensors.residual_suite`) to white
noise PSDs, bias processes and the priors of the constant errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from inswind.models.allan import GM_ADEV_PEAK_FACTOR, gauss_markov_adev
from inswind.models.sensors import Calibration, SensorSuite, TriadSpec, residual_suite

__all__ = ["axis_error_mask", "SensorNoise", "in_run_bias_gm", "BiasModel", "BIAS_MODELS",
           "BIAS_FLICKER_HORIZON_S"]

FloatArray = NDArray[np.float64]


def axis_error_mask(scale_factor_sigma: float, misalignment_sigma_rad: float) -> FloatArray:
    """Prior 1-sigma of a triad's 3 x 3 axis-error matrix ``K = S + M`` (row-major, 9):
    the scale-factor sigma on the diagonal, the misalignment sigma off it (0: not a
    variable)."""
    sig = np.full((3, 3), float(misalignment_sigma_rad))
    np.fill_diagonal(sig, float(scale_factor_sigma))
    return sig.reshape(9)


BiasModel = Literal["gauss_markov", "random_walk", "flicker_envelope"]
BIAS_MODELS: tuple[str, ...] = ("gauss_markov", "random_walk", "flicker_envelope")
#: Averaging time (s) up to which the ``flicker_envelope`` bias keeps the datasheet bias
#: instability: a radiosonde's ascent to burst (about 30-35 km at 5 m/s, under 2 h).
BIAS_FLICKER_HORIZON_S = 7200.0


def in_run_bias_gm(spec: TriadSpec, bias_model: BiasModel = "gauss_markov",
                   horizon_s: float = BIAS_FLICKER_HORIZON_S) -> tuple[float, float]:
    """Stationary 1-sigma and correlation time (unit of the triad, s) of the first-order
    Gauss-Markov in-run bias the graph models (``FactorGraphConfig.graph.bias_model``).

    ``"gauss_markov"`` and ``"random_walk"``: the datasheet's term, ``sigma_GM =
    bias_instability_sigma``, ``tau = bias_tau_s`` (a Gauss-Markov process whose Allan
    deviation peaks at the datasheet bias instability ``B = 0.6174 sigma_GM`` at
    ``tau_min = 1.8926 tau`` and falls as ``sqrt(2 tau / t)`` beyond it, [IEEE952] Annex C).

    ``"flicker_envelope"``: a real sensor's Allan deviation stays near ``B`` from
    ``tau_min`` out to hours (flicker noise, a flat floor), where the single term has
    fallen (tactical HG4930 at 1 h: 0.46 B). The graph's term keeps the datasheet's
    driving PSD ``q = 2 sigma_GM^2 / tau`` (so the bias moves as fast as the datasheet says
    over seconds to minutes) and lengthens the correlation time to the ``T'`` at which its
    Allan deviation reaches the floor at ``horizon_s``::

        ADEV_GM(horizon_s; sigma', T') = B,   sigma'^2 = q T' / 2,

    solved by bisection in ``log T'``. Its spectrum ``q / ((2 pi f)^2 + 1 / T'^2)`` is at or
    above the datasheet term's at every frequency (``T' >= tau``, the same ``q``), so its
    Allan deviation and variance growth are never below the datasheet term's (a linear
    estimator built on it is conservative under the single term), and its Allan
    deviation, unimodal in ``t``, is at or above ``B`` on all of ``[tau_min,
    horizon_s]``: it envelopes the flat floor.
    A random walk alone reaches ``B`` at ``horizon_s`` with ``K = B sqrt(3 / horizon_s)``
    and stays below ``B`` before; the random walk of the datasheet drive instead exceeds
    ``B`` from ``t = 3 B^2 / q`` on and ends ``sqrt(q horizon_s / 3) / B`` above it (8.9 for
    the HG4930 at 2 h). ``T' = tau`` where the datasheet term already reaches ``B`` at
    ``horizon_s``; ``(0, 0)`` without a Gauss-Markov term.
    """
    sigma, tau = float(spec.bias_instability_sigma), float(spec.bias_tau_s)
    if sigma <= 0.0:
        return 0.0, 0.0
    if bias_model != "flicker_envelope":
        return sigma, tau
    if not horizon_s > 0.0:
        raise ValueError(f"horizon_s must be > 0, got {horizon_s}")
    floor, q = GM_ADEV_PEAK_FACTOR * sigma, 2.0 * sigma**2 / tau

    def adev(t_c: float) -> float:
        return float(gauss_markov_adev(horizon_s, math.sqrt(q * t_c / 2.0), t_c))

    if adev(tau) >= floor:
        return sigma, tau
    # the random-walk limit sqrt(q h / 3) exceeds B for h > 0.572 tau, so a root exists
    lo, hi = math.log(tau), math.log(tau)
    while adev(math.exp(hi)) < floor:
        hi += math.log(4.0)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if adev(math.exp(mid)) < floor else (lo, mid)
    t_c = math.exp(hi)
    return math.sqrt(q * t_c / 2.0), t_c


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
        Stationary 1-sigma of the first-order Gauss-Markov in-run bias the graph models
        (:func:`in_run_bias_gm`: the datasheet's term, or its flicker envelope).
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
        bias_model: BiasModel = "gauss_markov",
        bias_flicker_horizon_s: float = BIAS_FLICKER_HORIZON_S,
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
          Unless ``FactorGraphConfig.graph.bias_model`` is ``"random_walk"``, a triad whose
          driving noise is the Gauss-Markov term alone (no rate random walk, the
          temperature share removed by the temperature-coefficient variable or zero) keeps
          a Gauss-Markov process instead: ``acc_gm_sigma``/``acc_gm_tau_s``
          (:func:`in_run_bias_gm` with ``bias_model`` and ``bias_flicker_horizon_s``;
          the same drive ``2 sigma_GM^2 / tau`` with either, :class:`GraphBuilder`).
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
            gm_sigma, gm_tau = in_run_bias_gm(spec, bias_model, bias_flicker_horizon_s)
            b0_sq = (on**2 + gm_sigma**2
                     + (spec.bias_tempco_per_k * ground_temp_offset_k) ** 2)
            axis = axis_error_mask(cal_spec.scale_factor_sigma, cal_spec.misalignment_sigma_rad)
            tc = np.full(3, spec.bias_tempco_per_k)
            gm = (np.full(3, gm_sigma), gm_tau,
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
