"""The balloon's drag lag inverted: closed-form responses and a noise-free recovery.

Independent numbers: the first-order lag's exact steady-state response to a sinusoid,
``W / (1 + i w tau)``, and its ramp response ``t - tau``; the variance of white noise
through a linear filter, ``sigma^2 sum a_j^2``; the configured wave field of a simulated
flight (the air the balloon lags behind).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from inswind.estimators.pendulum import (
    LagInverter,
    PendulumConfig,
    PendulumGnssEstimator,
    lag_inverse_taps,
    taps_response,
)
from inswind.models.balloon import DEFAULT_DRAG_TAU_S
from inswind.models.wind import SinusoidWindField, WaveComponent
from inswind.scenarios.catalog import get_scenario
from inswind.scenarios.simulate import make_wind_field, simulate_scenario

TAU = DEFAULT_DRAG_TAU_S
_NS = 1_000_000_000


def test_taps_moments_are_exact() -> None:
    a = lag_inverse_taps(TAU, 0.2, 15.0)
    t = np.arange(-15, 16, dtype=float)
    assert a.size == 31
    assert a.sum() == pytest.approx(1.0, abs=1e-12)          # unit gain at 0 Hz
    assert float(a @ t) == pytest.approx(TAU, abs=1e-12)     # a ramp comes out tau ahead
    # the low-pass alone: even taps, no delay
    a0 = lag_inverse_taps(0.0, 0.2, 15.0)
    np.testing.assert_allclose(a0, a0[::-1], atol=1e-15)


@pytest.mark.parametrize("period_s", [8.0, 10.0, 20.0, 60.0])
def test_response_inverts_a_first_order_lag(period_s: float) -> None:
    """On the lag's output ``1 / (1 + i w tau)`` the filter returns the input within 1 %."""
    f = 1.0 / period_s
    lag = 1.0 / (1.0 + 2j * math.pi * f * TAU)
    G = taps_response(lag_inverse_taps(TAU, 0.2, 15.0), 1.0, f)
    assert abs(G * lag - 1.0) < 0.01


def test_response_stops_above_the_cutoff() -> None:
    G = taps_response(lag_inverse_taps(TAU, 0.2, 15.0), 1.0, 0.35)
    assert abs(G) < 0.01


def test_streaming_recovers_the_air_behind_an_exact_lag() -> None:
    """Air = three sinusoids; balloon = the lag's exact steady state; the filter recovers
    the air to 1 % of its amplitude and publishes every wind, 15 s late."""
    t = np.arange(0.0, 600.0)
    periods = np.array([10.0, 20.0, 60.0])
    w = 2 * np.pi / periods
    ph = np.array([0.3, 1.7, -2.0])
    air = np.sum(np.cos(w * t[:, None] + ph), axis=1)
    H = 1.0 / (1.0 + 1j * w * TAU)
    balloon = np.sum(np.abs(H) * np.cos(w * t[:, None] + ph + np.angle(H)), axis=1)
    inv = LagInverter(lag_inverse_taps(TAU, 0.2, 15.0), 1.0, 1 / 11.0, 0.0)
    out = []
    for k, tk in enumerate(t):
        got = inv.push(int(tk * _NS), k, float(balloon[k]), -float(balloon[k]), 0.1, 0.0)
        if k < 15:
            assert got == []
        out += got
    n_live = len(out)
    out += inv.flush()
    assert n_live == t.size - 15 and len(out) == t.size
    assert [o[0] for o in out] == list(range(t.size))
    inner = slice(15, -15)
    u = np.array([o[1] for o in out])
    v = np.array([o[2] for o in out])
    assert np.max(np.abs(u[inner] - air[inner])) < 0.03          # 1 % of the 3 m/s sum
    np.testing.assert_allclose(v[inner], -u[inner], atol=1e-12)
    assert np.max(np.abs(balloon[inner] - air[inner])) > 0.5     # the lag was there
    # the edges are published as the balloon's velocity
    np.testing.assert_allclose(u[:15], balloon[:15])
    assert inv.n_filtered == t.size - 30 and inv.n_unfiltered == 30


def test_sigma_is_the_white_noise_through_the_taps() -> None:
    rng = np.random.default_rng(11)
    a = lag_inverse_taps(TAU, 0.2, 15.0)
    inv = LagInverter(a, 1.0, 1 / 11.0, 0.0)
    x = 0.1 * rng.standard_normal((20000, 2))
    out = []
    for k in range(x.shape[0]):
        out += inv.push(k * _NS, k, float(x[k, 0]), float(x[k, 1]), 0.1, 0.0)
    y = np.array([[o[1], o[2]] for o in out])[15:]   # the first 15 have no full window
    sig = np.array([o[3] for o in out])
    np.testing.assert_allclose(sig[:15], 0.1, rtol=1e-12)
    sig = sig[15:]
    want = 0.1 * math.sqrt(float(np.sum(a**2)))
    np.testing.assert_allclose(sig, want, rtol=1e-12)
    assert float(np.std(y)) == pytest.approx(want, rel=0.05)
    assert want < 0.1     # the low-pass removes more white noise than the derivative adds
    # the swing-model error enters through the filter's gain at the pendulum frequency
    inv2 = LagInverter(a, 1.0, 1 / 11.0, 0.05)
    out2 = []
    for k in range(40):
        out2 += inv2.push(k * _NS, k, 0.0, 0.0, 0.0, 0.2)
    g = abs(taps_response(a, 1.0, 1 / 11.0))
    assert abs(1.0 + 2j * math.pi * TAU / 11.0) == pytest.approx(g, rel=0.01)
    assert out2[20][3] == pytest.approx(math.hypot(g * 0.2, 0.05), rel=1e-12)


def test_a_gap_leaves_the_winds_around_it_unfiltered() -> None:
    inv = LagInverter(lag_inverse_taps(TAU, 0.2, 5.0), 1.0, 1 / 11.0, 0.0)
    out = []
    for k in range(60):
        if k == 30:
            continue
        out += inv.push(k * _NS, k, 1.0, 2.0, 0.1, 0.0)
    out += inv.flush()
    assert [o[0] for o in out] == [k for k in range(60) if k != 30]
    # centres 5..54 have full windows but those within 5 s of the gap: 50 - 1 - 10
    assert inv.n_filtered == 39
    # a constant passes unchanged either way
    np.testing.assert_allclose([o[1] for o in out], 1.0, atol=1e-12)


def test_estimator_recovers_the_air_on_a_noise_free_flight() -> None:
    """Ideal sensors, waves of 40-100 m: the published wind follows the air, not the
    lagging balloon (the lag is 0.4-0.7 m/s of the 1.5 m/s wave amplitude here)."""
    spec = get_scenario("calm_short")
    base = make_wind_field(spec, np.random.default_rng([3, 7]))
    field = SinusoidWindField(base, [WaveComponent(40.0, 1.0, 0.5, 0.1, 1.0),
                                     WaveComponent(100.0, 0.5, 1.0, 2.0, -1.0)])
    f = simulate_scenario("calm_short", 3, gnss=True, duration_s=300.0,
                          sensor_preset="ideal", keep_trajectory=True, wind_field=field)
    tr = f.trajectory
    assert tr is not None
    res = {}
    for tau in (0.0, TAU):
        est = PendulumGnssEstimator(PendulumConfig(line_length_m=30.0, balloon_lag_tau_s=tau))
        for fr in f.frames:
            est.push(fr)
        est.finish()
        t0 = f.frames[0].t_ns
        spf = int(round(f.frames[0].imu.dt_s * len(f.frames[0].imu.dtheta_b_rad) / tr.dt_s))
        idx = np.array([int(round((s.t_ns - t0) / (tr.dt_s * 1e9))) + spf
                        for s in est.samples])
        keep = (tr.t_s[idx] > tr.t_launch_s + 60.0) & (tr.t_s[idx] < tr.t_s[-1] - 20.0)
        idx = idx[keep]
        pub = np.array([[s.u_mps, s.v_mps] for s, k in zip(est.samples, keep, strict=True)
                        if k])
        air = np.asarray(field.uv_mps(tr.balloon_h_m[idx]))
        res[tau] = (float(np.sqrt(np.mean(np.sum((pub - air) ** 2, axis=1)))),
                    float(np.sqrt(np.mean(np.sum((tr.balloon_v_n[idx, :2] - air) ** 2,
                                                 axis=1)))))
    err_plain, lag_err = res[0.0]
    err_inv, _ = res[TAU]
    assert lag_err > 0.4                      # the balloon lags the 40 m wave visibly
    assert err_plain > 0.8 * lag_err          # the swing correction alone keeps that lag
    assert err_inv < 0.4 * lag_err            # the inversion removes most of it


def test_config_rejects_bad_lag_values() -> None:
    with pytest.raises(ValueError):
        PendulumConfig(balloon_lag_tau_s=-1.0)
    with pytest.raises(ValueError):
        PendulumConfig(lag_lowpass_hz=0.5)
    with pytest.raises(ValueError):
        PendulumConfig(lag_half_s=1.0)


def test_swing_sigma_is_the_per_component_rms_of_a_scale_and_rotation_error() -> None:
    """Monte Carlo of ``(rel + i psi) s`` with ``rel ~ N(0, 0.1)``, ``psi ~ N(0, 3 deg)``
    and the swing's direction uniform: its rms per component is the tracker's sigma."""
    from inswind.estimators.pendulum import SwingTracker

    cfg = PendulumConfig(line_length_m=30.0, rate_sigma_rps=0.0)
    tr = SwingTracker(cfg)
    tr.swing_end_n = np.array([1.2, -0.9, 0.0])           # |s| = 1.5 m/s
    rng = np.random.default_rng(5)
    n = 200_000
    s = 1.5 * np.exp(1j * rng.uniform(-np.pi, np.pi, n))
    e = (0.1 * rng.standard_normal(n) + 1j * math.radians(3.0) * rng.standard_normal(n)) * s
    rms_component = math.sqrt(0.5 * float(np.mean(np.abs(e) ** 2)))
    assert tr.swing_sigma_mps == pytest.approx(rms_component, rel=0.01)
    assert float(np.std(e.real)) == pytest.approx(rms_component, rel=0.01)


def test_gain_fit_restarts_from_the_prior_after_a_long_gap() -> None:
    """A sample 10 minutes after the last (a GNSS outage) restarts the fit at g = 1."""
    from inswind.estimators.pendulum import SwingGainFit

    fit = SwingGainFit(highpass_tau_s=30.0, calibration_tau_s=60.0)
    g_true = np.exp(1j * math.radians(30.0))
    for k in range(600):
        s = 1.5 * np.exp(2j * np.pi * k / 11.0)
        fit.update(complex(-g_true * s), complex(s), 1.0)
    assert abs(fit.g - g_true) < 0.05
    g = fit.update(complex(-g_true * 1.5), 1.5 + 0j, 600.0)
    assert g == 1.0 + 0j
