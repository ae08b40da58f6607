"""Datasheet to graph noise: the sensor noise and priors the factor graph uses.

:meth:`SensorNoise.from_suite` maps a datasheet suite (:mod:`inswind.models.sensors`) and
what the calibration leaves of it (:func:`inswind.models.sensors.residual_suite`) to white
noise PSDs, bias processes and the priors of the constant errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from inswind.models.sensors import Calibration, SensorSuite, residual_suite

__all__ = ["axis_error_mask", "SensorNoise"]

FloatArray = NDArray[np.float64]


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
          With ``FactorGraphConfig.graph.bias_gauss_markov`` a triad whose driving noise is the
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
