"""Linearised error covariance of an unaided strapdown INS, propagated at frame rate.

The raw INS publishes its wind with this covariance: no measurement ever corrects it, so
it only grows. The model is the standard local-level (ENU) error-state model of
[Groves] section 14.2 (eqs. 14.63-14.72, written here for ENU), with
``C_nb_est = (I + [psi x]) C_nb`` and every error ``delta = estimate - truth``::

    psi'   = -[omega_in x] psi - F_w dv + C_nb (b_g + b_gm + E_g omega_b + k_g dT) + w_g
    dv'    = -[f_n x] psi - [(2 omega_ie + omega_en) x] dv + (2 g / R) dh e_U
             + C_nb (b_a + b_am + k_a dT) + w_a
    dp'    = dv                                    (E, N, U metres)
    b_a', b_g'   = w_rw (random walk, density K; random constants when K = 0)
    b_am', b_gm' = -b_m / tau + w_m               (Gauss-Markov, q = 2 sigma^2 / tau)
    E_g' = 0, k_a' = 0, k_g' = 0                  (random constants)

with ``F_w dv`` the transport-rate error (``omega_en`` is linear in ``v``), ``E_g`` the
gyro scale-factor and misalignment matrix (9 states), ``k_a``, ``k_g`` the bias
temperature coefficients and ``dT`` the temperature change since alignment (the frame's
air temperature is the sensor-temperature proxy, as in the simulator). 36 states::

    psi 0:3 | dv 3:6 | dp 6:9 | b_a 9:12 | b_am 12:15 | b_g 15:18 | b_gm 18:21 |
    E_g 21:30 (row-major) | k_a 30:33 | k_g 33:36

Discretisation per frame of length ``T`` (1 s): ``F`` is built from the frame means
``C_bar = sum C_nb dt / T``, ``f_n = sum dv_sf_n / T`` and ``omega_b = sum alpha / T``
(:class:`~inswind.estimators.strapdown.FrameSums`), so a spinning sonde's body-fixed
errors are averaged over the spin as they are in reality; ``Phi = I + F T + (F T)^2/2 +
(F T)^3/6``; ``Q_d = (Phi Q_c Phi^T + Q_c) T / 2`` ([Groves] eq. 3.46 family).

Initial covariance (static coarse alignment, then zero velocity at the start of the
mechanization) is the image of independent sources under the alignment equations:

* tilt: the level alignment makes ``C_nb_est f_b_meas`` vertical, so with the
  accelerometer error ``e_a = b_a + b_am + n_avg`` (body) the tilt errors are
  ``psi_N = -(C e_a)_E / g`` and ``psi_E = (C e_a)_N / g`` (fully correlated with the
  bias: the initial horizontal velocity-error rate is zero, [Groves] 14.2.5);
* heading: the tilt-compensated compass makes the horizontal direction of
  ``C_nb_est m_b`` match the model field, hence
  ``psi_U = [m_U (m_N psi_N + m_E psi_E) + m_N (C e_m)_E - m_E (C e_m)_N] / B_h^2 + dD``
  (``m`` the model field ENU, ``B_h`` its horizontal part, ``e_m`` the magnetometer error,
  ``dD`` the declination-model error);
* gyro bias: with the zero-rate update (static mean rate minus Earth rate) the constant
  state is ``b_g = -b_gm(0) - n_avg`` so that the total bias error at the start is the
  averaged noise only and grows as the Gauss-Markov part decorrelates; without it,
  ``b_g`` has the turn-on sigma.

Simplifications (stated): accelerometer scale factor and misalignment are folded into
the constant bias (``sigma_x,y += M g``, ``sigma_z += S g``: on a hanging sonde ``f_b`` is
about ``[0, 0, g]`` and constant in the body); nonlinearity, scale-factor temperature
coefficients, g-sensitivity and vibration are not modelled; quantisation is added to the
white noise as ``lsb / sqrt(12)`` per sample; the Earth-rate error of the zero-rate
update (``|omega_ie| * tilt``) and ``v x delta omega_en`` are neglected; the wind equals the
sonde's horizontal velocity (no pendulum or sonde-lag term in the covariance). Attitude
sigmas saturate at ``pi / sqrt(3)`` (see :class:`InsCovariance`): beyond that the
linearisation is meaningless, and the published sigmas (far into "unusable") are an
order-of-magnitude statement, not a precise bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from inswind.estimators.strapdown import FrameSums
from inswind.models import earth
from inswind.models.sensors import Calibration, SensorSuite, residual_suite

__all__ = ["InsErrorSpec", "InsCovariance", "N_STATES", "initial_covariance"]

FloatArray = NDArray[np.float64]

N_STATES = 36
PSI, VEL, POS = slice(0, 3), slice(3, 6), slice(6, 9)
BA, BAM, BG, BGM = slice(9, 12), slice(12, 15), slice(15, 18), slice(18, 21)
EG, KA, KG = slice(21, 30), slice(30, 33), slice(33, 36)


@dataclass(frozen=True)
class InsErrorSpec:
    """Nominal (datasheet) 1-sigma error budget of the IMU and magnetometer, SI, per axis.

    Build it with :meth:`from_suite`: the constant-error sigmas are those the calibration
    leaves (:func:`inswind.models.sensors.residual_suite`, the same residuals the factor
    graph's priors and the simulator use: ``"ground_calibrated"`` removes the turn-on
    biases, scale factors and misalignments, ``"factory"`` leaves the per-unit
    calibration's residuals).
    """

    accel_white: FloatArray        # m/s^2/sqrt(Hz), (3,)
    accel_bias: FloatArray         # m/s^2, (3,) constant (turn-on + folded S, M)
    accel_gm_sigma: float          # m/s^2
    accel_gm_tau_s: float
    accel_rw: float                # m/s^2/s/sqrt(Hz)
    accel_tempco: float            # m/s^2/K
    gyro_white: FloatArray         # rad/s/sqrt(Hz), (3,)
    gyro_bias: FloatArray          # rad/s, (3,)
    gyro_gm_sigma: float
    gyro_gm_tau_s: float
    gyro_rw: float
    gyro_tempco: float             # rad/s/K
    gyro_sf: float                 # fraction
    gyro_mis: float                # rad
    mag_white: FloatArray          # T/sqrt(Hz), (3,)
    mag_bias: float                # T (turn-on)
    mag_sf: float
    mag_mis: float

    @classmethod
    def from_suite(cls, suite: SensorSuite, calibration: Calibration) -> InsErrorSpec:
        res = residual_suite(suite, calibration)
        a, g, m = res.accel, res.gyro, res.mag
        g0 = 9.80665
        fold = np.array([a.misalignment_sigma_rad * g0, a.misalignment_sigma_rad * g0,
                         a.scale_factor_sigma * g0])
        a_bias = np.sqrt(a.turn_on_bias_sigma_xyz() ** 2 + fold**2)
        return cls(
            accel_white=a.white_density_xyz(), accel_bias=a_bias,
            accel_gm_sigma=a.bias_instability_sigma, accel_gm_tau_s=a.bias_tau_s,
            accel_rw=a.bias_rw_density, accel_tempco=a.bias_tempco_per_k,
            gyro_white=g.white_density_xyz(),
            gyro_bias=g.turn_on_bias_sigma_xyz().copy(),
            gyro_gm_sigma=g.bias_instability_sigma, gyro_gm_tau_s=g.bias_tau_s,
            gyro_rw=g.bias_rw_density, gyro_tempco=g.bias_tempco_per_k,
            gyro_sf=g.scale_factor_sigma, gyro_mis=g.misalignment_sigma_rad,
            mag_white=m.white_density_xyz(), mag_bias=m.turn_on_bias_sigma,
            mag_sf=m.scale_factor_sigma, mag_mis=m.misalignment_sigma_rad,
        )


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def initial_covariance(
    spec: InsErrorSpec,
    C_nb: FloatArray,
    g_mps2: float,
    b_n_t: FloatArray,
    align_s: float,
    estimate_gyro_bias: bool,
    declination_sigma_rad: float,
    mag_hard_iron_sigma_t: float = 0.0,
    v0_sigma_mps: float = 0.1,
    p0_sigma_h_m: float = 5.0,
    p0_sigma_v_m: float = 5.0,
    heading_known: bool = True,
) -> FloatArray:
    """Covariance (36, 36) of the error state right after static coarse alignment.

    Parameters
    ----------
    spec : InsErrorSpec
    C_nb : (3, 3) aligned attitude.
    g_mps2 : gravity magnitude at the site.
    b_n_t : (3,) model geomagnetic field, ENU (T).
    align_s : length of the static averaging window (s).
    estimate_gyro_bias : whether the static mean rate was removed (zero-rate update).
    declination_sigma_rad : 1-sigma of the model declination.
    mag_hard_iron_sigma_t : platform hard-iron residual (T), added to the sensor's.
    v0_sigma_mps, p0_sigma_h_m, p0_sigma_v_m : start velocity and position sigmas.
    heading_known : False when no declination is available (heading sigma pi).

    Returns
    -------
    P0 : ndarray (36, 36)
    """
    C = np.asarray(C_nb, dtype=np.float64)
    T = max(float(align_s), 1e-3)
    # sources: independent, unit-variance after scaling by sig
    cols: list[FloatArray] = []
    sig: list[float] = []

    def src(vec: FloatArray, s: float) -> None:
        cols.append(vec)
        sig.append(s)

    m = np.asarray(b_n_t, dtype=np.float64)
    Bh2 = max(m[0] ** 2 + m[1] ** 2, 1e-18)

    def tilt_heading(e_b: FloatArray) -> FloatArray:
        """psi (3,) from an accelerometer error e_b (body) through alignment."""
        ce = C @ e_b
        psi_N = -ce[0] / g_mps2
        psi_E = ce[1] / g_mps2
        psi_U = m[2] * (m[1] * psi_N + m[0] * psi_E) / Bh2
        return np.array([psi_E, psi_N, psi_U])

    def heading_from_mag(e_m: FloatArray) -> float:
        ce = C @ e_m
        return (m[1] * ce[0] - m[0] * ce[1]) / Bh2

    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        # accelerometer constant bias: state and tilt
        x = np.zeros(N_STATES)
        x[BA] = e
        x[PSI] = tilt_heading(e)
        src(x, float(spec.accel_bias[i]))
        # accelerometer Gauss-Markov bias at alignment
        x = np.zeros(N_STATES)
        x[BAM] = e
        x[PSI] = tilt_heading(e)
        src(x, spec.accel_gm_sigma)
        # averaged accelerometer white noise: tilt only
        x = np.zeros(N_STATES)
        x[PSI] = tilt_heading(e)
        src(x, float(spec.accel_white[i]) / math.sqrt(T))
        # gyro
        if estimate_gyro_bias:
            x = np.zeros(N_STATES)
            x[BGM] = e
            x[BG] = -e
            src(x, spec.gyro_gm_sigma)
            x = np.zeros(N_STATES)
            x[BG] = -e
            src(x, float(spec.gyro_white[i]) / math.sqrt(T))
        else:
            x = np.zeros(N_STATES)
            x[BG] = e
            src(x, float(spec.gyro_bias[i]))
            x = np.zeros(N_STATES)
            x[BGM] = e
            src(x, spec.gyro_gm_sigma)
        # magnetometer: hard iron (sensor turn-on + platform), scale/misalignment, noise
        F = math.sqrt(float(m @ m))
        s_m = math.sqrt(spec.mag_bias**2 + mag_hard_iron_sigma_t**2
                        + (spec.mag_sf * F) ** 2 + (spec.mag_mis * F) ** 2
                        + (float(spec.mag_white[i]) / math.sqrt(T)) ** 2)
        x = np.zeros(N_STATES)
        x[2] = heading_from_mag(e)
        src(x, s_m)
        # velocity, position, temperature coefficients
        for sl, s in ((VEL, v0_sigma_mps), (POS, p0_sigma_h_m if i < 2 else p0_sigma_v_m),
                      (KA, spec.accel_tempco), (KG, spec.gyro_tempco)):
            x = np.zeros(N_STATES)
            x[sl.start + i] = 1.0
            src(x, s)
    # declination (heading) error
    x = np.zeros(N_STATES)
    x[2] = 1.0
    src(x, declination_sigma_rad if heading_known else math.pi)
    # gyro scale factor / misalignment matrix
    for i in range(3):
        for j in range(3):
            x = np.zeros(N_STATES)
            x[EG.start + 3 * i + j] = 1.0
            src(x, spec.gyro_sf if i == j else spec.gyro_mis)
    J = np.array(cols).T * np.array(sig)
    P0 = J @ J.T
    return 0.5 * (P0 + P0.T)


class InsCovariance:
    """Frame-rate propagation of the error covariance (see module docstring).

    Parameters
    ----------
    spec : InsErrorSpec
    P0 : (36, 36) initial covariance (:func:`initial_covariance`).
    psi_sigma_cap_rad : float
        Saturation of each attitude-error sigma (default ``pi / sqrt(3)``, the sigma of an
        angle uniform on ``[-pi, pi]``: the attitude is then simply unknown). The linear
        model lets a heading sigma grow to tens of radians, and its Earth-rate coupling
        ``omega_ie x psi`` then drives the tilt and velocity sigmas far beyond anything a
        real (bounded) angle error can do. When a sigma exceeds the cap its row and column
        are scaled by ``cap / sigma`` (``P <- D P D``, still positive semi-definite).
    """

    def __init__(self, spec: InsErrorSpec, P0: FloatArray,
                 psi_sigma_cap_rad: float = math.pi / math.sqrt(3.0)) -> None:
        self.spec = spec
        self.P = np.array(P0, dtype=np.float64)
        self.psi_sigma_cap_rad = float(psi_sigma_cap_rad)
        self._F = np.zeros((N_STATES, N_STATES))
        self._Qc = np.zeros((N_STATES, N_STATES))
        self._I = np.eye(N_STATES)
        s = spec
        if s.accel_gm_sigma > 0:
            self._F[BAM, BAM] = -np.eye(3) / s.accel_gm_tau_s
        if s.gyro_gm_sigma > 0:
            self._F[BGM, BGM] = -np.eye(3) / s.gyro_gm_tau_s
        self._F[POS, VEL] = np.eye(3)
        q = np.zeros(N_STATES)
        q[BA] = s.accel_rw**2
        q[BG] = s.gyro_rw**2
        if s.accel_gm_sigma > 0:
            q[BAM] = 2.0 * s.accel_gm_sigma**2 / s.accel_gm_tau_s
        if s.gyro_gm_sigma > 0:
            q[BGM] = 2.0 * s.gyro_gm_sigma**2 / s.gyro_gm_tau_s
        self._Qc[np.diag_indices(N_STATES)] = q
        self._qg = s.gyro_white**2
        self._qa = s.accel_white**2

    def cov_v_en(self) -> FloatArray:
        """Covariance (2, 2) of the horizontal velocity error (east, north), m^2/s^2."""
        return self.P[3:5, 3:5].copy()

    def sigma(self, sl: slice) -> FloatArray:
        return np.sqrt(np.maximum(np.diag(self.P)[sl], 0.0))

    def propagate(
        self,
        sums: FrameSums,
        C_nb_end: FloatArray,
        lat_rad: float,
        h_m: float,
        v_n: FloatArray,
        dT_k: float,
    ) -> None:
        """Advance ``P`` over one block of increments (typically one 1 s frame).

        Parameters
        ----------
        sums : FrameSums of the block (from ``Strapdown.propagate(..., sums=True)``).
        C_nb_end : (3, 3) attitude at the end of the block (rotates the white noise).
        lat_rad, h_m : position (for Earth rate, transport rate and ``2 g / R``).
        v_n : (3,) velocity (transport rate and Coriolis), m/s.
        dT_k : temperature change since alignment (K) for the tempco states.
        """
        T = sums.T_s
        if T <= 0.0:
            return
        F = self._F
        Cb = sums.A / T
        f_n = sums.dv_sf_n / T
        w_b = sums.dtheta_sum_b / T
        R_M, R_N = (float(r) + h_m for r in earth.radii_of_curvature(lat_rad))
        tl = math.tan(lat_rad)
        w_ie = np.array([0.0, earth.OMEGA_IE_RPS * math.cos(lat_rad),
                         earth.OMEGA_IE_RPS * math.sin(lat_rad)])
        w_en = np.array([-v_n[1] / R_M, v_n[0] / R_N, v_n[0] * tl / R_N])
        Fw = np.array([[0.0, -1.0 / R_M, 0.0], [1.0 / R_N, 0.0, 0.0], [tl / R_N, 0.0, 0.0]])
        F[PSI, PSI] = -_skew(w_ie + w_en)
        F[PSI, VEL] = -Fw
        F[PSI, BG] = Cb
        F[PSI, BGM] = Cb
        F[PSI, EG] = np.einsum("ai,j->aij", Cb, w_b).reshape(3, 9)
        F[PSI, KG] = Cb * dT_k
        F[VEL, PSI] = -_skew(f_n)
        F[VEL, VEL] = -_skew(2.0 * w_ie + w_en)
        g = float(earth.normal_gravity(lat_rad, h_m))
        F[5, 8] = 2.0 * g / math.sqrt(R_M * R_N)
        F[VEL, BA] = Cb
        F[VEL, BAM] = Cb
        F[VEL, KA] = Cb * dT_k
        FT = F * T
        FT2 = FT @ FT
        Phi = self._I + FT + 0.5 * FT2 + (FT2 @ FT) / 6.0
        Qc = self._Qc
        C = np.asarray(C_nb_end, dtype=np.float64)
        Qc[PSI, PSI] = (C * self._qg) @ C.T
        Qc[VEL, VEL] = (C * self._qa) @ C.T
        PQ = Phi @ Qc
        Qd = 0.5 * (PQ @ Phi.T + Qc) * T
        P = Phi @ self.P @ Phi.T + Qd
        P = 0.5 * (P + P.T)
        cap2 = self.psi_sigma_cap_rad**2
        for i in range(3):
            if P[i, i] > cap2:
                d = math.sqrt(cap2 / P[i, i])
                P[i, :] *= d
                P[:, i] *= d
        self.P = P

    def inflate_gap(self, gap_s: float, sigma_acc_mps2: float, sigma_rate_rps: float) -> None:
        """Add the uncertainty of a telemetry gap (no increments for ``gap_s`` seconds).

        While coasting, the velocity misses the sonde's real accelerations and the
        attitude its real rotation; both enter as white-noise-like random walks:
        ``var(v) += (sigma_acc gap)^2``, ``var(psi) += (sigma_rate gap)^2`` per axis.
        """
        d = np.zeros(N_STATES)
        d[VEL] = (sigma_acc_mps2 * gap_s) ** 2
        d[PSI] = (sigma_rate_rps * gap_s) ** 2
        self.P[np.diag_indices(N_STATES)] += d
