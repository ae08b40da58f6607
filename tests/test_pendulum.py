"""Pendulum-corrected 1-s winds: known swings recovered, the low-pass's closed-form response.

Independent numbers: the truth trajectory's own swing (sonde minus balloon velocity,
exact by construction of the simulator, tests/test_truth_consistency.py), the configured
axis tilt, and the Dirichlet kernel ``sin(pi N f) / (N sin(pi f))`` of an N-sample
centred moving average.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from inswind.estimators.pendulum import (
    PendulumConfig,
    PendulumGnssEstimator,
    PendulumInsEstimator,
    SwingGainFit,
    centred_moving_average,
    resolution_from_gains,
    swing_lowpass_taps,
)
from inswind.models.wind import fit_height_sinusoids
from inswind.scenarios.simulate import SimulatedFlight, simulate_scenario

SKIP_S = 60.0  # the line axis and the gain fit settle over the first minute
# the swing correction compared with the true balloon: publish the balloon's velocity (the
# lag inversion that turns it into the air's is tests/test_pendulum_lag.py's)
BALLOON = {"balloon_lag_tau_s": 0.0}


def _flight(seed: int, **flight: object) -> SimulatedFlight:
    return simulate_scenario("calm_short", seed, gnss=True, duration_s=300.0,
                             sensor_preset="ideal", keep_trajectory=True,
                             flight_options=dict(flight) or None)


def _run(f: SimulatedFlight, est: PendulumGnssEstimator | PendulumInsEstimator
         ) -> dict[str, np.ndarray]:
    for fr in f.frames:
        est.push(fr)
    tr = f.trajectory
    assert tr is not None
    t0 = f.frames[0].t_ns
    spf = int(round(f.frames[0].imu.dt_s * len(f.frames[0].imu.dtheta_b_rad) / tr.dt_s))
    idx = np.array([int(round((s.t_ns - t0) / (tr.dt_s * 1e9))) + spf for s in est.samples])
    keep = tr.t_s[idx] > tr.t_launch_s + SKIP_S
    idx = idx[keep]
    S = [s for s, k in zip(est.samples, keep, strict=True) if k]
    swing_true = tr.v_n[idx, :2] - tr.balloon_v_n[idx, :2]
    # frame means of the truth (the INS variant publishes frame means)
    frame = np.array([np.arange(i - spf + 1, i + 1) for i in idx])
    return {
        "pub": np.array([[s.u_mps, s.v_mps] for s in S]),
        "swing_est": -np.array([[s.swing_e_mps, s.swing_n_mps] for s in S]),
        "swing_true": swing_true,
        "balloon": tr.balloon_v_n[idx, :2],
        "balloon_mean": tr.balloon_v_n[frame, :2].mean(axis=1),
        "sigma": np.array([s.sigma_u_mps for s in S]),
    }


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x**2, axis=1))))


# --- the operational low-pass and the resolution measurement --------------------------------
def test_lowpass_response_measured_on_sinusoids_is_the_closed_form() -> None:
    w, T = 5.0, 60.0
    t = np.arange(0.0, 7200.0)
    h = 100.0 + w * t
    lams = np.array([120.0, 200.0, 300.0, 450.0, 600.0, 800.0, 1200.0, 2000.0])
    rng = np.random.default_rng(3)
    ph = rng.uniform(-np.pi, np.pi, lams.size)
    y = np.sum(np.cos(2 * np.pi * h[:, None] / lams + ph), axis=1)
    lp = centred_moving_average(t, y, T)
    inner = slice(int(T), -int(T))
    A = fit_height_sinusoids(h[inner], lp[inner], lams)
    N = int(T) + 1                      # samples in the window (|t - t_i| <= T/2)
    f = w / lams                        # cycles per sample
    dirichlet = np.abs(np.sin(np.pi * N * f) / (N * np.sin(np.pi * f)))
    np.testing.assert_allclose(np.abs(A), dirichlet, rtol=0, atol=2e-3)
    # phase: a centred filter delays nothing (sign of the kernel aside)
    sgn = np.sign(np.sin(np.pi * N * f) / np.sin(np.pi * f))
    np.testing.assert_allclose(np.angle(A * sgn * np.exp(-1j * ph)), 0.0, atol=1e-2)
    # 3 dB wavelength of a 60 s boxcar at 5 m/s: w T / 0.44295 = 677 m (sinc(x) = 1/sqrt 2)
    dense = np.geomspace(150.0, 3000.0, 60)
    g = np.abs(np.sin(np.pi * N * w / dense) / (N * np.sin(np.pi * w / dense)))
    assert resolution_from_gains(dense, g) == pytest.approx(w * T / 0.44295, rel=0.02)


def test_resolution_from_gains_edges() -> None:
    lam = np.array([25.0, 50.0, 100.0, 200.0])
    assert resolution_from_gains(lam, [1.0, 1.0, 1.0, 1.0]) == 25.0
    assert resolution_from_gains(lam, [0.1, 0.1, 0.1, 0.5]) == math.inf
    # crossing of 0.7079 halfway (in log) between 50 (gain 0.8) and 25 (0.6159)
    r = resolution_from_gains(lam, [0.8 - 2 * 0.0921, 0.8, 0.9, 1.0])
    assert r == pytest.approx(math.sqrt(25.0 * 50.0), rel=1e-3)


def test_gain_fit_recovers_a_rotation() -> None:
    """v_hp = -g s_hp with a known g (rotation 20 deg, scale 0.9) plus unrelated noise."""
    rng = np.random.default_rng(4)
    g_true = 0.9 * np.exp(1j * math.radians(20.0))
    fit = SwingGainFit(highpass_tau_s=30.0, calibration_tau_s=60.0)
    t = np.arange(2000.0)
    s = 1.5 * np.exp(1j * 2 * np.pi * t / 11.0) * (1 + 0.2 * np.sin(t / 50.0))
    v = 10.0 + 3j - g_true * s + 0.1 * (rng.standard_normal(t.size)
                                       + 1j * rng.standard_normal(t.size))
    for vk, sk in zip(v, s, strict=True):
        g = fit.update(complex(vk), complex(sk), 1.0)
    assert abs(g - g_true) < 0.03


# --- known swings on noise-free flights --------------------------------------------------------
def test_gnss_correction_recovers_the_swing_noise_free() -> None:
    f = _flight(2)
    r = _run(f, PendulumGnssEstimator(PendulumConfig(line_length_m=30.0, **BALLOON)))
    swing = rms(r["swing_true"])
    assert swing > 1.0                                       # there is a swing to remove
    assert rms(r["swing_est"] - r["swing_true"]) < 0.1 * swing  # and it is recovered
    # without removing the body-frame mean rate (exact for error-free gyros) it is closer
    r_b = _run(f, PendulumGnssEstimator(PendulumConfig(line_length_m=30.0, **BALLOON,
                                                       remove_rate_mean=False)))
    assert rms(r_b["swing_est"] - r_b["swing_true"]) < 0.06 * swing
    # what is published is the balloon's velocity within the receiver's noise (0.1 m/s per
    # axis), not the sonde's
    assert rms(r["pub"] - r["balloon"]) < 0.2
    assert rms(r["pub"] - r["balloon"]) < 0.15 * rms(r["swing_true"])
    assert np.all(r["sigma"] > 0.1)


def test_ins_only_correction_noise_free() -> None:
    f = _flight(2)
    r = _run(f, PendulumInsEstimator(PendulumConfig(line_length_m=30.0)))
    assert rms(r["pub"] - r["balloon_mean"]) < 0.1


def test_axis_off_the_line_is_estimated() -> None:
    tilt = math.radians(4.0)
    f = _flight(5, sonde_axis_tilt_rad=tilt, sonde_axis_tilt_azimuth_rad=1.0)
    est = PendulumGnssEstimator(PendulumConfig(line_length_m=30.0))
    r = _run(f, est)
    u_b = est.tracker.u_b
    assert math.acos(u_b[2]) == pytest.approx(tilt, abs=math.radians(0.3))
    assert math.atan2(u_b[1], u_b[0]) == pytest.approx(1.0, abs=0.1)
    err_est = rms(r["swing_est"] - r["swing_true"])
    assert err_est < 0.1 * rms(r["swing_true"])
    # assuming the body z axis is the line (the rigid-sonde assumption) does worse
    # (measured: 0.087 against 0.217 m/s)
    r_z = _run(f, PendulumGnssEstimator(PendulumConfig(line_length_m=30.0,
                                                       estimate_line_axis=False)))
    assert rms(r_z["swing_est"] - r_z["swing_true"]) > 2.0 * err_est


def test_flexible_line_residual_is_bounded() -> None:
    """A double pendulum (20 g knot mid-line): the rigid-line model leaves a residual.

    Measured: 0.41 m/s left of a 1.33 m/s swing (the line's bending mode, period 2.5 s,
    turns the sonde's segment without moving the sonde as the rigid line would).
    """
    f = _flight(6, knot_mass_kg=0.02, knot_fraction=0.5)
    r = _run(f, PendulumGnssEstimator(PendulumConfig(line_length_m=30.0, **BALLOON)))
    before = rms(r["swing_true"])
    after = rms(r["pub"] - r["balloon"])
    assert after < 0.35 * before


def test_swing_lowpass_for_a_flexible_line() -> None:
    """Low-passing the predicted swing (0.25 Hz) removes the line's bending-mode error.

    Measured: 0.41 -> 0.18 m/s left of a 1.35 m/s swing on the 20 g-knot line; the rigid
    line pays 0.15 -> 0.16 m/s.
    """
    taps = swing_lowpass_taps(0.25, 15.0, 0.1)
    t = (np.arange(taps.size) - taps.size // 2 + 0.5) * 0.1
    gain = [abs(np.sum(taps * np.exp(-2j * np.pi * f * t))) for f in (0.09, 0.4)]
    assert gain[0] > 0.999 and gain[1] < 1e-3   # passes an 11 s swing, stops a 2.5 s mode
    f = _flight(6, knot_mass_kg=0.02, knot_fraction=0.5)
    est_plain = PendulumGnssEstimator(PendulumConfig(line_length_m=30.0, **BALLOON))
    plain = _run(f, est_plain)
    est = PendulumGnssEstimator(PendulumConfig(line_length_m=30.0, swing_lowpass_hz=0.25,
                                               **BALLOON))
    lp = _run(f, est)
    err_plain = rms(plain["pub"] - plain["balloon"])
    err_lp = rms(lp["pub"] - lp["balloon"])
    assert err_lp < 0.6 * err_plain
    assert err_lp < 0.2 * rms(lp["swing_true"])
    # the winds are published late, and all of them by the end of the flight
    n_live = len(est.samples)
    est.finish()
    assert len(est.samples) - n_live == pytest.approx(15, abs=1)   # the window's half
    assert len(est.samples) == len(est_plain.samples)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError):
        PendulumConfig(line_length_m=0.0)
    with pytest.raises(ValueError):
        PendulumConfig(rate_sigma_rps=-1.0)
