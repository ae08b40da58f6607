"""The IMU's own temperature in the telemetry and the bias temperature coefficients in the
factor graph: contract, simulator, factor against numerical derivatives, the builder's
use of the temperature, and a noise-free bias chain recovering a temperature coefficient.
"""

from __future__ import annotations

import dataclasses
import math

import gtsam
import msgspec
import numpy as np
import pytest

from inswind.contract.telemetry import FrameRejected, decode_frame, encode_frame, validate_frame
from inswind.estimators.fgo import (
    IMU_AXIS_KEY,
    IMU_TEMPCO_KEY,
    FactorGraphConfig,
    GraphBuilder,
    SensorNoise,
)
from inswind.estimators.fgo import factors as fac
from inswind.models import atmosphere
from inswind.models.sensors import DEG_RAD, MG_MPS2, get_suite
from inswind.scenarios.simulate import (
    imu_temperature_spec,
    internal_temperature_k,
    simulate_scenario,
)

B = gtsam.symbol_shorthand.B


@pytest.fixture(scope="module")
def flight():
    return simulate_scenario("table2_30mps_090", 3, sensor_preset="consumer",
                             calibration="none", duration_s=200, keep_trajectory=True)


# --- contract --------------------------------------------------------------------------------
def test_sensor_temp_k_is_optional_and_validated(flight) -> None:
    f = flight.frames[0]
    assert validate_frame(decode_frame(encode_frame(f))).sensor_temp_k == f.sensor_temp_k
    assert validate_frame(msgspec.structs.replace(f, sensor_temp_k=None)).sensor_temp_k is None
    for bad, reason in ((float("nan"), "non_finite"), (149.0, "implausible"),
                        (351.0, "implausible")):
        with pytest.raises(FrameRejected) as exc:
            validate_frame(msgspec.structs.replace(f, sensor_temp_k=bad))
        assert exc.value.reason == reason


# --- simulator --------------------------------------------------------------------------------
def test_frames_carry_the_internal_temperature_quantised(flight) -> None:
    """The reading is the internal temperature the sensors see (the lag model) plus one
    offset, the white noise and the BMI088's 0.125 K quantisation."""
    traj = flight.trajectory
    t_air = atmosphere.temperature_k(atmosphere.geometric_to_geopotential(traj.h_m))
    t_int = internal_temperature_k(traj.t_s, t_air)
    idx = np.array([int(round((f.t_ns - flight.frames[0].t_ns) / 1e7)) for f in flight.frames])
    idx = idx + (len(traj.t_s) - 1 - idx[-1])
    read = np.array([f.sensor_temp_k for f in flight.frames])
    lsb = imu_temperature_spec("consumer").lsb
    assert lsb == 0.125
    np.testing.assert_allclose(read / lsb, np.round(read / lsb), atol=1e-9)
    d = read - t_int[idx]
    off = float(np.median(d))
    assert abs(off) < 4.0 * 2.0                       # the 2 K offset sigma, 4 sigma
    assert np.abs(d - off).max() <= lsb / 2 + 5 * 0.05 + 1e-9
    assert t_int[idx].max() - t_int[idx].min() > 0.1  # it does move after launch


# --- the factor -------------------------------------------------------------------------------
def _tempco_factor(d_t: float, prev: bool = True):
    rng = np.random.default_rng(7)
    acc_idx, gyro_idx = np.array([0, 4, 8]), np.array([0, 4, 8])
    sig = np.concatenate([np.full(3, 1e-3), np.full(3, 1e-5)])
    scale_ax = np.full(6, 1e-3)
    scale_tc = np.array([0.2 * MG_MPS2, 0.2 * MG_MPS2, 0.015 * DEG_RAD])
    f = fac.make_bias_evolution_factor(
        B(0) if prev else None, B(1), rng.normal(size=3), rng.normal(size=3) * 0.3, sig,
        IMU_AXIS_KEY, acc_idx, gyro_idx, scale_ax, tempco_key=IMU_TEMPCO_KEY, d_temp_k=d_t,
        acc_tc_idx=np.array([0, 2]), gyro_tc_idx=np.array([2]), tempco_scale=scale_tc)
    v = gtsam.Values()
    v.insert(B(1), gtsam.imuBias.ConstantBias(rng.normal(size=3) * 1e-2, rng.normal(size=3) * 1e-4))
    if prev:
        v.insert(B(0), gtsam.imuBias.ConstantBias(rng.normal(size=3) * 1e-2,
                                                  rng.normal(size=3) * 1e-4))
    v.insert(IMU_AXIS_KEY, rng.normal(size=6))
    v.insert(IMU_TEMPCO_KEY, rng.normal(size=3))
    return f, v, sig, scale_tc


def test_tempco_factor_error_is_the_bias_model() -> None:
    """e = (B_1 - B_0 - K dx - k_T dT) / sigma, written out independently."""
    d_t = -0.37
    f, v, sig, scale_tc = _tempco_factor(d_t)
    rng = np.random.default_rng(7)  # the draws of _tempco_factor: df, dw first
    df, dw = rng.normal(size=3), rng.normal(size=3) * 0.3
    k = v.atVector(IMU_AXIS_KEY) * 1e-3                 # diagonal entries 0, 4, 8
    k_dx = np.concatenate([k[:3] * df, k[3:] * dw])
    kt = v.atVector(IMU_TEMPCO_KEY) * scale_tc          # acc x, acc z, gyro z
    k_t6 = np.array([kt[0], 0.0, kt[1], 0.0, 0.0, kt[2]])
    d_b = v.atConstantBias(B(1)).vector() - v.atConstantBias(B(0)).vector()
    expected = (d_b - k_dx - k_t6 * d_t) / sig
    np.testing.assert_allclose(f.whitenedError(v), expected, rtol=1e-10, atol=1e-10)
    # with dT = 0 it is the axis-error factor of today's model
    f0, _, _, _ = _tempco_factor(0.0)
    axis_only = fac.make_bias_evolution_factor(
        B(0), B(1), df, dw, sig, IMU_AXIS_KEY, np.array([0, 4, 8]), np.array([0, 4, 8]),
        np.full(6, 1e-3))
    v_ax = gtsam.Values(v)
    v_ax.erase(IMU_TEMPCO_KEY)
    assert f0.error(v) == pytest.approx(axis_only.error(v_ax), rel=1e-12)


@pytest.mark.parametrize("prev", [True, False])
def test_tempco_factor_jacobians_match_numerical_derivatives(prev: bool) -> None:
    f, v, _, _ = _tempco_factor(0.8, prev)
    gf = f.linearize(v)
    A_an = gf.jacobian()[0]
    keys = list(gf.keys())
    cols, h = [], 1e-6
    for key in keys:
        dim = 6 if gtsam.Symbol(key).chr() == ord("b") else len(v.atVector(key))
        for i in range(dim):
            d = np.zeros(dim)
            d[i] = h
            vp, vm = gtsam.Values(v), gtsam.Values(v)
            if dim == 6 and gtsam.Symbol(key).chr() == ord("b"):
                b0 = v.atConstantBias(key)
                vp.update(key, b0.retract(d))
                vm.update(key, b0.retract(-d))
            else:
                vp.update(key, v.atVector(key) + d)
                vm.update(key, v.atVector(key) - d)
            cols.append((f.whitenedError(vp) - f.whitenedError(vm)) / (2 * h))
    np.testing.assert_allclose(A_an, np.column_stack(cols), rtol=1e-6, atol=1e-6)


# --- the builder ------------------------------------------------------------------------------
def _bias_factors(frames, suite: str = "consumer"):
    b = GraphBuilder(FactorGraphConfig(sensor_suite=suite, calibration="none"))
    out = []
    for fr in frames:
        inc = b.push(fr)
        if inc is None:
            continue
        g = inc.graph()
        for i in range(g.size()):
            fk = g.at(i)
            if fk is not None and any(gtsam.Symbol(k).chr() == ord("b") for k in fk.keys()) \
                    and not isinstance(fk, gtsam.ImuFactor):
                out.append(fk)
    return b, out


def test_builder_uses_the_temperature_only_when_the_frames_carry_it(flight) -> None:
    b, fs = _bias_factors(flight.frames)
    assert b.tempco_on and IMU_TEMPCO_KEY in b.global_keys()
    with_t = [f for f in fs if IMU_TEMPCO_KEY in f.keys()]
    assert len(with_t) >= len(fs) - 2  # every bias-evolution factor but the first prior
    b2, fs2 = _bias_factors([msgspec.structs.replace(f, sensor_temp_k=None)
                             for f in flight.frames])
    assert not b2.tempco_on and IMU_TEMPCO_KEY not in b2.global_keys()
    assert all(IMU_TEMPCO_KEY not in f.keys() for f in fs2) and len(fs2) == len(fs)
    # a preset without temperature coefficients (HG4930) never gets the variable
    b3 = GraphBuilder(FactorGraphConfig(sensor_suite="tactical", calibration="none"))
    b3.push(flight.frames[0])
    assert IMU_TEMPCO_KEY not in b3.global_keys()


def test_builder_priors_and_random_walk_from_the_datasheet() -> None:
    """BMI088: 0.2 mg/K accelerometer, 0.015 dps/K gyro; without the temperature share
    the random walk is the Gauss-Markov driving noise plus the rate random walk only."""
    suite = get_suite("consumer")
    n = SensorNoise.from_suite(suite, "none")
    np.testing.assert_allclose(n.acc_tempco_sigma, 0.2 * MG_MPS2)
    np.testing.assert_allclose(n.gyro_tempco_sigma, 0.015 * math.pi / 180.0)
    np.testing.assert_allclose(n.gyro_bias_rw_tempco_psd,
                               (0.015 * math.pi / 180 * 0.0325) ** 2 * 300.0)
    g = suite.gyro
    base = g.bias_rw_density**2 + (2 * g.bias_instability_sigma**2 / g.bias_tau_s
                                   if g.bias_instability_sigma > 0 else 0.0)
    np.testing.assert_allclose(n.gyro_bias_rw_psd - n.gyro_bias_rw_tempco_psd, base,
                               rtol=1e-9)
    # calibration does not remove them
    n_cal = SensorNoise.from_suite(suite, "ground_calibrated")
    np.testing.assert_array_equal(n_cal.gyro_tempco_sigma, n.gyro_tempco_sigma)
    assert dataclasses.is_dataclass(n)


def test_noise_free_bias_chain_recovers_the_temperature_coefficient() -> None:
    """A bias chain over an hour's 25 K fall of the sensor temperature, the effective bias
    observed without noise at every keyframe (what the IMU factors give a noise-free
    flight): the graph recovers the true coefficients, and without the term it cannot
    (its random walk leaves the observed bias path unexplained, cost >> 1)."""
    n_k = 360
    t_k = 308.0 - 25.0 * (1.0 - np.exp(-np.arange(n_k) * 10.0 / 1500.0))
    kt_true = np.array([3e-3, -2e-3, 1e-3, 2e-6, -1e-6, 3e-6])  # m/s^2/K, rad/s/K
    b0 = np.array([0.05, -0.02, 0.01, 1e-3, -2e-3, 5e-4])
    scale = np.array([2e-3, 2e-3, 2e-3, 2.6e-6, 2.6e-6, 2.6e-6])
    sig_rw = np.array([1e-5] * 3 + [1e-8] * 3)
    obs = gtsam.noiseModel.Isotropic.Sigma(6, 1e-7)

    def solve(with_tc: bool):
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for k in range(n_k):
            b_true = b0 + kt_true * (t_k[k] - t_k[0])
            g.add(gtsam.PriorFactorConstantBias(
                B(k), gtsam.imuBias.ConstantBias(b_true[:3], b_true[3:]), obs))
            v.insert(B(k), gtsam.imuBias.ConstantBias())
            if k:
                g.add(fac.make_bias_evolution_factor(
                    B(k - 1), B(k), np.zeros(3), np.zeros(3), sig_rw, None,
                    np.array([], int), np.array([], int),
                    tempco_key=IMU_TEMPCO_KEY if with_tc else None,
                    d_temp_k=float(t_k[k] - t_k[k - 1]), acc_tc_idx=np.arange(3),
                    gyro_tc_idx=np.arange(3), tempco_scale=scale))
        if with_tc:
            v.insert(IMU_TEMPCO_KEY, np.zeros(6))
            g.add(gtsam.PriorFactorVector(IMU_TEMPCO_KEY, np.zeros(6),
                                          gtsam.noiseModel.Unit.Create(6)))
        r = gtsam.LevenbergMarquardtOptimizer(g, v).optimize()
        return g.error(r), r

    err, r = solve(True)
    np.testing.assert_allclose(r.atVector(IMU_TEMPCO_KEY) * scale, kt_true, rtol=1e-4)
    assert err - 0.5 * float(np.sum((kt_true / scale) ** 2)) < 1e-3  # only its prior's cost
    err_without, _ = solve(False)
    assert err_without > 1e3


@pytest.mark.parametrize("mode", ["fixed_lag", "batch"])
def test_both_engines_run_with_the_temperature_variable(flight, mode: str) -> None:
    """The live and batch engines carry the new flight constant (its own key character in
    iSAM2's relinearisation thresholds) without a smoother fallback."""
    from inswind.estimators.fgo import FactorGraphEstimator

    est = FactorGraphEstimator(FactorGraphConfig(sensor_suite="consumer", calibration="none",
                                                 mode=mode))  # type: ignore[arg-type]
    for fr in flight.frames:
        est.push(fr)
    prof = est.finish()
    assert est.builder.tempco_on
    assert prof.layers and all(math.isfinite(lw.u_mps) and math.isfinite(lw.sigma_u_mps)
                               for lw in prof.layers)
    assert not est.diagnostics.get("smoother_fallbacks")
