"""The live smoother's consistency guard (inswind.estimators.fgo.LiveGuard) and the layer
flag it sets (docs/live-smoother.md).

The test statistic is pinned against closed forms: the Mahalanobis distance of a
known vector, the chi-square quantile, and the false-alarm rate of the test on an exact
linear-Gaussian problem (a constant observed in white noise, Kalman filter estimates),
where the guard's bound ``cov(g(t) - g(t_r)) = P(t_r) - P(t)`` holds exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from inswind.estimators.fgo.guard import LiveGuard, _chi2_quantile, _mahalanobis, _regression
from inswind.estimators.layers import LayerBuilder, LayerConfig, LiveGuardConfig


def test_mahalanobis_closed_form_and_scaling():
    P = np.array([[4.0, 1.0], [1.0, 2.0]])
    d = np.array([1.0, -2.0])
    # d^T P^-1 d by hand: P^-1 = [[2, -1], [-1, 4]] / 7
    expect = (2 * 1 - 2 * 1 * (-2) * 1 + 4 * 4) / 7.0
    got, rank = _mahalanobis(d, P)
    assert rank == 2
    assert got == pytest.approx(expect, rel=1e-12)
    # mixed units (tesla beside normalised): the same number after rescaling one axis
    S = np.diag([1e-7, 1.0])
    got2, _ = _mahalanobis(S @ d, S @ P @ S)
    assert got2 == pytest.approx(expect, rel=1e-9)


def test_mahalanobis_rank_deficient_uses_the_observed_subspace():
    P = np.diag([1.0, 0.0])
    d, rank = _mahalanobis(np.array([3.0, 0.0]), P)
    assert rank == 1 and d == pytest.approx(9.0)


def test_chi2_quantile_matches_tables():
    # NIST/SEMATECH e-Handbook 1.3.6.7.4 (upper critical values of chi-square)
    assert _chi2_quantile(0.95, 2) == pytest.approx(5.991, abs=1e-3)
    assert _chi2_quantile(0.999, 3) == pytest.approx(16.266, abs=1e-3)


def test_regression_is_conditional_mean_gain():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    P_gg = A @ A.T + np.eye(4)
    C_wg = rng.normal(size=(2, 4))
    K = _regression(C_wg, P_gg)
    np.testing.assert_allclose(K, C_wg @ np.linalg.inv(P_gg), rtol=1e-9, atol=1e-12)


def _kalman_run(guard: LiveGuard, rng: np.random.Generator, n: int, drift: float = 0.0
                ) -> list[bool]:
    """A 2-vector constant g ~ N(0, P0) observed each 60 s in white noise, its Kalman
    estimate fed to the guard as a layer; ``drift`` (per step) is added to the estimate
    from step n/2 on (a smoother that moves a constant without data saying so)."""
    P0 = np.diag([150e-9 ** 2, 1.0])  # tesla beside a normalised entry
    R = np.diag([300e-9 ** 2, 4.0])
    g_true = rng.multivariate_normal(np.zeros(2), P0)
    g_hat, P = np.zeros(2), P0.copy()
    C_wg = np.array([[2e7, 0.0], [0.0, 0.5]])  # m/s per T, m/s per unit
    flags = []
    for k in range(n):
        y = g_true + rng.multivariate_normal(np.zeros(2), R)
        S = P + R
        G = P @ np.linalg.inv(S)
        g_hat = g_hat + G @ (y - g_hat)
        P = (np.eye(2) - G) @ P
        shown = g_hat.copy()
        if drift and k >= n // 2:
            shown = shown + drift * (k - n // 2 + 1) * np.sqrt(np.diag(P0))
        t0 = k * 60_000_000_000
        guard.check(t0, t0 + 1, 60.0 * k, shown, P, C_wg @ P / np.sqrt(np.diag(P0)).max(),
                    np.eye(2))
        flags.append(guard.flagged(t0, t0 + 1))
    return flags


def test_false_alarm_rate_on_a_linear_gaussian_constant():
    cfg = LiveGuardConfig(window_s=600.0, false_alarm=0.01)
    rng = np.random.default_rng(12)
    n_flights, tests, first_flags = 300, 0, 0
    for _ in range(n_flights):
        g = LiveGuard(cfg)
        flags = _kalman_run(g, rng, 60)
        tests += g.tests
        first_flags += int(any(flags))
    # the per-test rate is at most false_alarm; a flight has 50 correlated tests, so the
    # union bound gives 50 * 0.01 per flight; measured (this seed): 14 of 300 flights
    assert tests == 50 * n_flights
    assert first_flags / n_flights < 0.1


def test_a_drifting_constant_is_flagged_and_stays_flagged_with_inflation():
    cfg = LiveGuardConfig(window_s=600.0, false_alarm=1e-4, inflation_floor_mps=5.0)
    g = LiveGuard(cfg)
    flags = _kalman_run(g, np.random.default_rng(5), 60, drift=0.5)
    assert not any(flags[:25])
    first = flags.index(True)
    assert all(flags[first:])
    assert g.first_flag_s is not None and g.first_flag_s >= 60.0 * 30
    # the last layer's added covariance: floor plus the regression of the drift
    add = g.results[(59 * 60_000_000_000, 59 * 60_000_000_000 + 1)][1]
    assert add[0, 0] > cfg.inflation_floor_mps ** 2
    assert g.inflation_max_mps >= math.sqrt(add[0, 0]) - 1e-9


def test_same_layer_asked_twice_gives_the_same_answer():
    g = LiveGuard(LiveGuardConfig(window_s=60.0, false_alarm=1e-3))
    P = np.eye(2)
    C = np.zeros((2, 2))
    g.check(0, 1, 0.0, np.zeros(2), P, C, np.eye(2))
    a = g.check(10, 11, 100.0, np.array([10.0, 0.0]), P, C, np.eye(2))
    b = g.check(10, 11, 100.0, np.array([10.0, 0.0]), P, C, np.eye(2))
    np.testing.assert_array_equal(a, b)
    assert g.tests == 1 and g.flagged(10, 11)


def test_layer_flag_marks_the_layer_unusable_whatever_its_sigma():
    cfg = LayerConfig(thickness_m=100.0, sonde_air=None)
    flagged = {"on": False}
    lb = LayerBuilder("fgo", cfg, 0.0, lambda t0, t1: np.eye(2) * 0.01,
                      lambda t0, t1: flagged["on"])
    out = []
    for i in range(40):
        if i == 20:
            flagged["on"] = True
        out += lb.add(i * 1_000_000_000, 10.0 * i, 1e5 - 10.0 * i, 5.0, 0.0, None)
    qual = [lw.quality for lw in out if lw.kind == "height"]
    assert qual[0] == "good" and qual[-1] == "unusable"


def test_config_validation():
    with pytest.raises(ValueError):
        LiveGuardConfig(window_s=0.0)
    with pytest.raises(ValueError):
        LiveGuardConfig(false_alarm=1.0)
    with pytest.raises(ValueError):
        LiveGuardConfig(inflation_floor_mps=-1.0)


# --- end to end: the live factor graph on a closed-form flight ------------------------------
def _run_synthetic(corrupt_at_s: float | None):
    import gtsam
    from test_fgo import synthetic_flight

    from inswind.estimators.fgo import FIELD_ERROR_KEY, FactorGraphConfig, FactorGraphEstimator

    frames, _, release_ns = synthetic_flight(static_s=120, ascent_s=600)
    cfg = FactorGraphConfig(calibration="ground_calibrated", sensor_suite="navigation",
                            mode="fixed_lag",
                            layer=LayerConfig(live_guard=LiveGuardConfig(window_s=120.0)))
    est = FactorGraphEstimator(cfg)
    done = False
    for f in frames:
        est.push(f)
        if (corrupt_at_s is not None and not done
                and f.t_ns >= release_ns + int(corrupt_at_s * 1e9)):
            # a spurious "measurement" that carries the field-error constant off by 2 uT
            # (what a smoother folding information at shifting points does slowly)
            g = gtsam.NonlinearFactorGraph()
            g.add(gtsam.PriorFactorVector(FIELD_ERROR_KEY, np.array([2e-6, 0.0, 0.0]),
                                          gtsam.noiseModel.Isotropic.Sigma(3, 1e-9)))
            est._engine.smoother.update(g, gtsam.Values(), {})
            done = True
    return est.finish(), release_ns


@pytest.fixture(scope="module")
def synthetic_guard_runs():
    return _run_synthetic(None), _run_synthetic(300.0)


def test_consistent_flight_is_not_flagged(synthetic_guard_runs):
    (prof, _), _ = synthetic_guard_runs
    d = prof.diagnostics
    assert int(d["live_guard_tests"]) >= 3
    assert d["live_guard_first_flag_s"] is None
    assert int(d["live_guard_flagged_layers"]) == 0
    assert not any(lw.quality == "unusable" for lw in prof.layers[:3])


def test_carried_off_constant_flags_later_layers_unusable(synthetic_guard_runs):
    _, (prof, release_ns) = synthetic_guard_runs
    d = prof.diagnostics
    assert d["live_guard_first_flag_s"] is not None
    late = [lw for lw in prof.layers if lw.t_start_ns > release_ns + int(420 * 1e9)]
    assert late and all(lw.quality == "unusable" for lw in late)
    floor = LiveGuardConfig().inflation_floor_mps
    assert all(min(lw.sigma_u_mps, lw.sigma_v_mps) >= floor for lw in late)
    early = [lw for lw in prof.layers if lw.t_end_ns < release_ns + int(290 * 1e9)]
    assert early and not any(lw.quality == "unusable" for lw in early)
