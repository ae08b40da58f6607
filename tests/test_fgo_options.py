"""What the factor graph's non-default options change, shown on the graph the builder makes
(no solve): each test pins the option's effect with a closed form or by the factors made."""

from __future__ import annotations

import dataclasses
import math

import gtsam
import numpy as np
import pytest
from test_fgo import synthetic_flight

from inswind.estimators.fgo import (
    FIELD_ERROR_KEY,
    HARD_IRON_KEY,
    FactorGraphConfig,
    GraphBuilder,
    GraphConfig,
    GraphIncrement,
    LiveConfig,
    NoiseConfig,
    PrelaunchConfig,
    X,
)
from inswind.estimators.fgo.live import FixedLagEngine


@pytest.fixture(scope="module")
def frames():  # type: ignore[no-untyped-def]
    return synthetic_flight(static_s=40, ascent_s=20)[0]


def _build(frames, **sections) -> tuple[GraphBuilder, list[GraphIncrement]]:  # type: ignore[no-untyped-def]
    b = GraphBuilder(FactorGraphConfig(calibration="ground_calibrated",
                                       sensor_suite="navigation", **sections))
    incs = [inc for f in frames if (inc := b.push(f)) is not None]
    return b, incs


def _records(incs: list[GraphIncrement], kind: str):  # type: ignore[no-untyped-def]
    return [r for inc in incs for r in inc.records if r.kind == kind]


def _factors(incs: list[GraphIncrement], cls: type) -> int:
    return sum(1 for inc in incs for i in range(inc.factors.size())
               if isinstance(inc.factors.at(i), cls))


def test_magnetic_constants_can_be_left_out(frames) -> None:  # type: ignore[no-untyped-def]
    b, incs = _build(frames)
    keys = set(b.global_keys())
    assert {HARD_IRON_KEY, FIELD_ERROR_KEY} <= keys
    assert {HARD_IRON_KEY, FIELD_ERROR_KEY} <= set(_records(incs, "mag")[0].factor.keys())
    b2, incs2 = _build(frames, graph=GraphConfig(estimate_hard_iron=False,
                                                 estimate_field_error=False))
    assert not {HARD_IRON_KEY, FIELD_ERROR_KEY} & set(b2.global_keys())
    mag = _records(incs2, "mag")[0]
    assert list(mag.factor.keys()) == [mag.factor.keys()[0]]  # the pose alone


def test_field_gradient_option_gives_the_factor_the_position_jacobian(frames) -> None:  # type: ignore[no-untyped-def]
    p = np.array([2000.0, -1000.0, 300.0])
    on = _records(_build(frames)[1], "mag")[0].mag_params(1.0, p)
    off = _records(_build(frames, graph=GraphConfig(mag_field_gradient=False))[1],
                   "mag")[0].mag_params(1.0, p)
    assert off.field_gradient_t is None and off.p0_t is None
    G = on.field_gradient_t
    assert G is not None
    # mostly the local level turning with position: |b| / R ~ 8 nT/km (R = 6371 km)
    b = float(np.linalg.norm(on.b_t_t))
    assert 0.3 * b / 6.371e6 < np.abs(G).max() < 3.0 * b / 6.371e6


def test_exact_pressure_factor_holds_away_from_its_linearisation_point(frames) -> None:  # type: ignore[no-untyped-def]
    b, incs = _build(frames)
    be, incs_e = _build(frames, graph=GraphConfig(baro_factor="exact"))
    lin, ex = _records(incs, "baro")[-1], _records(incs_e, "baro")[-1]
    assert lin.project is not None and ex.project is None
    assert b.origin is not None
    o = b.origin
    kf = lin.keyframe
    last = [inc for inc in incs if inc.keyframe is not None][-1]
    assert last.keyframe is not None and last.keyframe.index == kf
    h_meas = last.keyframe.h_meas_m
    p0 = np.asarray(last.values.atPose3(X(kf)).translation())  # where the factor was made
    # 30 km east of it along the tangent plane the ellipsoid lies d^2 / (2 R) ~ 70 m
    # lower, so the height grows by as much: the exact factor sees it, the linearised one
    # (the height along the ellipsoid normal at p0) does not
    p = p0 + np.array([30e3, 0.0, 0.0])
    v = gtsam.Values()
    v.insert(X(kf), gtsam.Pose3(gtsam.Rot3(), p))
    h_true = o.geodetic(p)[2]
    sigma = float(ex.nominal_sigma[0])
    assert float(ex.whitened_residual(v)[0]) * sigma == pytest.approx(h_true - h_meas, abs=1e-3)
    drop = h_true - o.geodetic(p0)[2]
    assert drop == pytest.approx(30e3**2 / (2 * 6.371e6), rel=0.05)
    assert abs(float(lin.whitened_residual(v)[0]) * sigma - (h_true - h_meas)) > 0.9 * abs(drop)


@pytest.mark.parametrize("kernel, weight", [
    ("huber", 1.345 / 10.0),                      # k / |r| beyond the threshold
    ("cauchy", 1.0 / (1.0 + (10.0 / 2.385) ** 2)),  # 1 / (1 + (r / k)^2)
])
def test_robust_kernel_option_sets_the_m_estimator(frames, kernel: str, weight: float) -> None:  # type: ignore[no-untyped-def]
    _, incs = _build(frames, noise=NoiseConfig(robust_kernel=kernel))  # type: ignore[arg-type]
    nm = _records(incs, "baro")[0].factor.noiseModel()
    assert isinstance(nm, gtsam.noiseModel.Robust)
    assert nm.robust().weight(10.0) == pytest.approx(weight, rel=1e-9)
    _, plain = _build(frames, noise=NoiseConfig(robust_kernel=None))
    assert not isinstance(_records(plain, "baro")[0].factor.noiseModel(),
                          gtsam.noiseModel.Robust)


def test_adaptive_noise_off_keeps_the_nominal_sigma(frames) -> None:  # type: ignore[no-untyped-def]
    on, _ = _build(frames[:3])
    off, _ = _build(frames[:3], noise=NoiseConfig(adaptive=False))
    for b in (on, off):
        for _ in range(40):
            b.observe_residual("baro", np.array([3.0]))  # 3 sigma, every time
    # the MAD scale of |r| = 3: 1.4826 * 3 = 4.45, inside the bounds (1, 5)
    assert on.scale("baro") == pytest.approx(1.4826 * 3.0)
    assert off.scale("baro") == 1.0


def test_prelaunch_zero_rate_option(frames) -> None:  # type: ignore[no-untyped-def]
    _, incs = _build(frames)
    _, incs_off = _build(frames, prelaunch=PrelaunchConfig(zero_rate=False))
    # static sonde: zero rotation between pre-launch keyframes and a zero-rate bias prior
    assert _factors(incs, gtsam.BetweenFactorPose3) > 0
    assert _factors(incs, gtsam.PriorFactorConstantBias) == 1
    assert _factors(incs_off, gtsam.BetweenFactorPose3) == 0
    assert _factors(incs_off, gtsam.PriorFactorConstantBias) == 0


def test_marginalisation_blocks(frames) -> None:  # type: ignore[no-untyped-def]
    cfg = FactorGraphConfig(calibration="ground_calibrated", sensor_suite="navigation")
    every = FixedLagEngine(dataclasses.replace(cfg, live=LiveConfig(marginalize_every_s=0.0)),
                           GraphBuilder(cfg))
    assert every._block(123.4) == 123.4  # noqa: SLF001 (every keyframe on its own)
    eng = FixedLagEngine(cfg, GraphBuilder(cfg))
    stamps = {eng._block(t) for t in np.arange(100.0, 160.0, 1.0)}  # noqa: SLF001
    assert len(stamps) in (6, 7)  # 60 s in 10 s blocks (a per-sonde phase shifts them)
    assert all(math.isclose((s - eng._block(0.0)) % 10.0, 0.0, abs_tol=1e-6)  # noqa: SLF001
               or math.isclose((s - eng._block(0.0)) % 10.0, 10.0, abs_tol=1e-6)
               for s in stamps)


def test_wgs84_geopotential_option_converts_with_normal_gravity(frames) -> None:  # type: ignore[no-untyped-def]
    us, _ = _build(frames[:3])
    wg, _ = _build(frames[:3], graph=GraphConfig(geopotential_model="wgs84"))
    assert us.origin is not None and wg.origin is not None
    p_t = np.zeros(3)
    z0_us, z0_wg = us.z0_geop_m, wg.z0_geop_m  # the station's geopotential height
    dz = 20000.0
    # both return the station's ellipsoidal height at the station's geopotential
    assert us.h_meas(z0_us, p_t) == pytest.approx(us.origin.h0_m, abs=1e-6)
    assert wg.h_meas(z0_wg, p_t) == pytest.approx(wg.origin.h0_m, abs=1e-6)
    # 20 km' above it: WGS-84 normal gravity at the station latitude (Somigliana, below
    # g0 = 9.80665 m/s^2 equatorward of 45.5 deg) makes the same geopotential step longer
    lat = wg.origin.lat0_rad
    s2 = math.sin(lat) ** 2
    gamma0 = 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2)
    step_us = us.h_meas(z0_us + dz, p_t) - us.origin.h0_m
    step_wg = wg.h_meas(z0_wg + dz, p_t) - wg.origin.h0_m
    # ussa76: Z = r0 H / (r0 - H) from the station up; wgs84: H g0 / gamma0 to first order
    # (the free-air decrease of gravity adds ~ dz^2 / R, the same in both to 5e-4)
    assert step_wg / step_us == pytest.approx(9.80665 / gamma0, rel=5e-4)


def test_keyframe_rate_sets_the_spacing_after_launch() -> None:
    frames = synthetic_flight(static_s=40, ascent_s=60)[0]
    spacing = {}
    for rate in (1.0, 0.5):
        _, incs = _build(frames, graph=GraphConfig(keyframe_rate_hz=rate))
        t = [inc.keyframe.t_ns * 1e-9 for inc in incs if inc.keyframe is not None]
        spacing[rate] = float(np.median(np.diff(t[-10:])))
    assert spacing[1.0] == pytest.approx(1.0, abs=1e-6)
    assert spacing[0.5] == pytest.approx(2.0, abs=1e-6)


def test_batch_refresh_passes_bound_the_re_evaluations(frames) -> None:  # type: ignore[no-untyped-def]
    """``batch.refresh_passes`` is the most re-evaluations of gravity and the model field
    at the solution (each followed by a re-solve); ``refresh_min_shift_m`` = 0 makes every
    allowed one happen."""
    from inswind.estimators.fgo import BatchConfig, FactorGraphEstimator

    done = {}
    for passes in (0, 1, 2):
        est = FactorGraphEstimator(FactorGraphConfig(
            calibration="ground_calibrated", sensor_suite="navigation", mode="batch",
            batch=BatchConfig(refresh_passes=passes, refresh_min_shift_m=0.0)))
        for f in frames:
            est.push(f)
        done[passes] = est.finish().diagnostics["batch_refreshes"]
    assert done == {0: 0, 1: 1, 2: 2}
