"""The graph builder's fast paths give the plain computation's numbers, bit for bit.

* :meth:`GraphBuilder._feed_block` (a frame's IMU increments in one call) against one
  :meth:`GraphBuilder._feed` per increment: on a 5-minute tactical factory flight every
  keyframe's preintegrated vector and covariance, initial values and factor errors equal.
* :func:`~inswind.models.field_cache.field_gradient` from plain floats against the
  central differences of ``FieldCache.b_t`` at ``p +- d`` as numpy arrays (signed zeros
  included).
* :func:`~inswind.estimators.fgo.measurements.mean_magnetometer` against the loop it
  binds, and against the closed form for a constant rate about the body z axis.
* The bias-evolution factor with held zero-bias values (``zero_bias``) against the one
  that inserts them.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.fgo import FactorGraphConfig
from inswind.estimators.fgo import factors as fac
from inswind.estimators.fgo.builder import GraphBuilder
from inswind.estimators.fgo.measurements import mean_magnetometer
from inswind.models.field_cache import FieldCache, field_gradient
from inswind.scenarios.simulate import simulate_scenario


@pytest.fixture(scope="module")
def frames() -> list[TelemetryFrame]:
    flight = simulate_scenario("table2_30mps_090", 5, duration_s=300.0,
                               sensor_preset="tactical", calibration="factory")
    return list(flight.frames)


def _plain_block(self: GraphBuilder, acc: np.ndarray, omega: np.ndarray, dt: float) -> None:
    for j in range(len(acc)):
        self._feed(acc[j], omega[j], dt)


def _keyframe_numbers(inc) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    kf = inc.keyframe
    pim = inc.imu[0].preintegratedMeasurements()
    v = inc.values
    out = [np.asarray(pim.preintegrated()), np.asarray(pim.preintMeasCov()),
           np.asarray(pim.deltaRij().matrix()), np.asarray(pim.deltaVij()),
           v.atPose3(kf.x).matrix(), np.asarray(v.atVector(kf.v)),
           np.asarray(v.atConstantBias(kf.b).vector())]
    return out


def test_feed_block_equals_per_increment_feed(frames: list[TelemetryFrame],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = FactorGraphConfig(sensor_suite="tactical", calibration="factory", mode="batch")
    fast, plain = GraphBuilder(cfg), GraphBuilder(cfg)
    monkeypatch.setattr(plain, "_feed_block", _plain_block.__get__(plain))
    values = gtsam.Values()
    n_kf = 0
    for frame in frames:
        a, b = fast.push(frame), plain.push(frame)
        assert (a is None) == (b is None)
        if a is None:
            continue
        assert b is not None
        values.insert(a.values)
        ga, gb = a.graph(), b.graph()
        assert ga.size() == gb.size()
        if a.keyframe is None or a.imu is None:
            continue
        n_kf += 1
        for x, y in zip(_keyframe_numbers(a), _keyframe_numbers(b), strict=True):
            np.testing.assert_array_equal(x, y)
        # factors whose keys are all known: errors equal bit for bit
        for i in range(ga.size()):
            fa, fb = ga.at(i), gb.at(i)
            if all(values.exists(k) for k in fa.keys()):
                assert fa.error(values) == fb.error(values)
    assert n_kf > 250
    assert plain.diagnostics == fast.diagnostics


def _plain_gradient(field: FieldCache, p: np.ndarray, step_m: float = 5000.0) -> np.ndarray:
    G = np.empty((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = step_m
        G[:, i] = (field.b_t(p + d) - field.b_t(p - d)) / (2.0 * step_m)
    return G


@pytest.mark.parametrize("model", ["wmm", "launch_site"])
def test_field_gradient_equals_array_differences(model: str) -> None:
    origin = fac.TangentOrigin.from_geodetic(math.radians(52.2), math.radians(14.1), 98.0)
    field = FieldCache(origin, 2026.5, model=model)
    rng = np.random.default_rng(3)
    points = [np.zeros(3), np.array([-0.0, 0.0, -0.0]), np.array([5000.0, -5000.0, 0.0])]
    points += list(rng.normal(0.0, 40_000.0, (200, 3)))
    points += [np.array([2.0e6, 0.0, 1.0e4])]  # beyond the lattice: direct evaluations
    for p in points:
        np.testing.assert_array_equal(field_gradient(field, p), _plain_gradient(field, p))
    # and it is the field's gradient: ~|b| / R of local-level rotation, a few 1e-12 T/m
    G = field_gradient(field, np.array([1000.0, 2000.0, 8000.0]))
    assert 1e-12 < np.abs(G).max() < 1e-10


def _plain_mean_magnetometer(frame: TelemetryFrame) -> tuple[np.ndarray, np.ndarray, int]:
    mags = np.asarray(frame.mag_b_ut, dtype=float) * 1e-6
    dth = np.asarray(frame.imu.dtheta_b_rad, dtype=float)
    first = len(dth) - len(mags)
    C = np.eye(3)
    acc_m, acc_M = mags[-1].copy(), np.eye(3)
    for i in range(len(mags) - 2, -1, -1):
        C = gtsam.Rot3.Expmap(dth[first + i + 1]).matrix() @ C
        acc_m += C.T @ mags[i]
        acc_M += C.T
    return acc_m / len(mags), acc_M / len(mags), len(mags)


def test_mean_magnetometer_equals_plain_loop(frames: list[TelemetryFrame]) -> None:
    for frame in frames[::7]:
        m, M, n = mean_magnetometer(frame)
        m0, M0, n0 = _plain_mean_magnetometer(frame)
        np.testing.assert_array_equal(m, m0)
        np.testing.assert_array_equal(M, M0)
        assert n == n0 > 1


def test_mean_magnetometer_constant_spin_closed_form(frames: list[TelemetryFrame]) -> None:
    """Spin ``w`` about body z, field ``b`` fixed in t: the sample taken ``k`` steps
    before the frame end, de-rotated, is ``b`` seen at the end, so the mean is that
    sample's value (independent of the code's loop)."""
    import msgspec

    frame = frames[50]
    n = len(frame.imu.dtheta_b_rad)
    dt = frame.imu.dt_s
    w = 0.3  # rad/s about z
    b_end = np.array([18.0, 0.0, -45.0])  # uT in the end body frame
    dth = [[0.0, 0.0, w * dt]] * n
    k = len(frame.mag_b_ut)
    mags = []
    for i in range(k):  # sample i at the end of increment n - k + i: (k - 1 - i) steps early
        a = w * dt * (k - 1 - i)  # the body was rotated by -a about z relative to the end
        c, s = math.cos(a), math.sin(a)
        mags.append([c * b_end[0] - s * b_end[1], s * b_end[0] + c * b_end[1], b_end[2]])
    imu = msgspec.structs.replace(frame.imu, dtheta_b_rad=dth)
    f2 = msgspec.structs.replace(frame, imu=imu, mag_b_ut=mags)
    m, _, _ = mean_magnetometer(f2)
    np.testing.assert_allclose(m, b_end * 1e-6, rtol=0.0, atol=1e-15)


def test_bias_factor_with_held_zero_bias_values() -> None:
    from gtsam.symbol_shorthand import B

    rng = np.random.default_rng(5)
    acc_idx, gyro_idx = np.array([0, 4, 8]), np.array([0, 1, 4, 8])
    axis_key = gtsam.symbol("k", 0)
    args = dict(axis_key=axis_key, acc_idx=acc_idx, gyro_idx=gyro_idx,
                axis_scale=np.full(7, 1e-3), phi=np.full(6, 0.99),
                turn_on_scale=np.full(6, 0.01))
    zero = gtsam.Values()
    zero.insert(B(2), constant_bias=gtsam.imuBias.ConstantBias())
    zero.insert(B(1), constant_bias=gtsam.imuBias.ConstantBias())
    df, dw, sig = rng.normal(size=3), rng.normal(size=3), np.full(6, 1e-3)
    f0 = fac.make_bias_evolution_factor(B(1), B(2), df, dw, sig, **args)
    f1 = fac.make_bias_evolution_factor(B(1), B(2), df, dw, sig, zero_bias=zero, **args)
    vals = gtsam.Values()
    for key in (B(1), B(2)):
        vals.insert(key, constant_bias=gtsam.imuBias.ConstantBias(rng.normal(size=3),
                                                                   rng.normal(size=3)))
    vals.insert(axis_key, vector=rng.normal(size=13))
    assert f0.error(vals) == f1.error(vals) > 0.0
    l0, l1 = f0.linearize(vals), f1.linearize(vals)
    np.testing.assert_array_equal(l0.jacobian()[0], l1.jacobian()[0])
    np.testing.assert_array_equal(l0.jacobian()[1], l1.jacobian()[1])


def test_feed_block_near_pi_takes_the_plain_steps(frames: list[TelemetryFrame]) -> None:
    """A spin of 3.5 rad/s carries the interval's rotation past 3 rad within the block:
    the block falls back to :meth:`GraphBuilder._feed`'s steps (Euler near pi)."""
    cfg = FactorGraphConfig(sensor_suite="tactical", calibration="factory", mode="batch")
    fast, plain = GraphBuilder(cfg), GraphBuilder(cfg)
    fast.push(frames[0])
    plain.push(frames[0])
    dt = 0.01
    t = np.arange(100) * dt
    acc = np.column_stack([0.1 * np.sin(t), np.zeros(100), np.full(100, 9.81)])
    omega = np.column_stack([0.02 * np.cos(t), np.zeros(100), np.full(100, 3.5)])
    fast._feed_block(acc, omega, dt)
    _plain_block(plain, acc, omega, dt)
    assert fast.diagnostics["rotation_steps_uncorrected"] == plain.diagnostics[
        "rotation_steps_uncorrected"] > 0
    np.testing.assert_array_equal(fast._theta, plain._theta)
    assert fast._pim is not None and plain._pim is not None
    np.testing.assert_array_equal(fast._pim.preintegrated(), plain._pim.preintegrated())
    # a slow block (well inside 3 rad) takes the stacked path: the same numbers too
    fast2, plain2 = GraphBuilder(cfg), GraphBuilder(cfg)
    fast2.push(frames[0])
    plain2.push(frames[0])
    fast2._feed_block(acc, omega * 0.1, dt)
    _plain_block(plain2, acc, omega * 0.1, dt)
    assert "rotation_steps_uncorrected" not in fast2.diagnostics
    np.testing.assert_array_equal(fast2._pim.preintegrated(), plain2._pim.preintegrated())
    np.testing.assert_array_equal(fast2._R_acc.matrix(), plain2._R_acc.matrix())
