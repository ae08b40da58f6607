"""The batch factor graph through a GNSS outage: its solve reaches the optimum.

Bridging an outage from the live smoother's estimates moves the outage's horizontal
positions by hundreds of metres while the attitudes move by mrad. Applied along GTSAM's
``Pose3.Expmap`` such a step adds ``R (w x v) / 2`` to each translation, which differs
from keyframe to keyframe by far more than the IMU factors allow; the solver then damps
every step short and stops with metres per second of error left along the outage's
weakly observed direction (docs/aided.md, "Consumer parts through an outage:
consistency"). The solver applies its steps with the decoupled retraction
``(R Exp(w), t + R v)`` (:func:`~inswind.estimators.fgo.solver.levenberg_marquardt.
decoupled_pose_step`).

The second cause on consumer parts is a datasheet term the graph lacked: the gyro's
scale-factor temperature coefficient (BMI088: 0.03 %/K), which the simulator applies
and the bound models; with the sonde's spin and the internal temperature falling 10-20 K
through an outage it is a bias change the bias coefficients cannot follow. It is a
variable of the graph wherever the datasheet gives one.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from inswind.estimators.fgo.solver.levenberg_marquardt import (
    LevenbergMarquardt,
    decoupled_pose_step,
)


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """exp([w x]) by Rodrigues' formula (independent of GTSAM)."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3) + _skew(w)
    K = _skew(w / th)
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * K @ K


@pytest.mark.parametrize("w_scale", [1e-9, 1e-5, 1e-3, 0.3, 2.0])
def test_decoupled_step_retracts_to_rotation_and_plain_translation(w_scale: float) -> None:
    """``Pose3.retract`` of the rewritten step is ``(R exp([w x]), t + R v)``: the rotation
    by Rodrigues' formula, the translation moved by the step's own ``v`` in the pose's
    frame, for rotations from 1e-9 to 2 rad (the series branch and the closed form)."""
    rng = np.random.default_rng(3)
    xi = np.concatenate([rng.normal(size=(6, 3)) * w_scale, rng.normal(size=(6, 3)) * 400.0],
                        axis=1)
    fixed = decoupled_pose_step(xi)
    np.testing.assert_array_equal(fixed[:, :3], xi[:, :3])
    for i in range(xi.shape[0]):
        R = _rodrigues(rng.normal(size=3))
        t = rng.normal(size=3) * 1e4
        q = gtsam.Pose3(gtsam.Rot3(R), t).retract(fixed[i])
        np.testing.assert_allclose(q.rotation().matrix(), R @ _rodrigues(xi[i, :3]),
                                   atol=1e-12)
        np.testing.assert_allclose(q.translation(), t + R @ xi[i, 3:], rtol=0, atol=1e-8)


def test_large_step_lands_where_the_linear_model_says() -> None:
    """One pose, a position fix 2 km from it and a rotation prior 0.2 rad from it: the
    position residual is linear in the translation, so one undamped step lands on the
    fix. With the decoupled retraction the solver's first iteration does (to 1 mm); the
    same step along ``Pose3.Expmap`` misses by about ``|w| |v| / 2`` = 200 m."""
    key = gtsam.symbol("x", 0)
    R0 = gtsam.Rot3()
    w_true = np.array([0.0, 0.0, 0.2])
    fix = np.array([2000.0, 0.0, 0.0])
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.GPSFactor(key, fix, gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    # rotation prior (translation free): sigma 1e-4 rad, 1e7 m
    graph.add(gtsam.PriorFactorPose3(
        key, gtsam.Pose3(gtsam.Rot3.Expmap(w_true), np.zeros(3)),
        gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-4] * 3 + [1e7] * 3))))
    start = gtsam.Values()
    start.insert(key, gtsam.Pose3(R0, np.zeros(3)))
    lm = LevenbergMarquardt(graph, lambda_initial=1e-12, lambda_min=1e-12)
    out, info = lm.run(start, 1)
    np.testing.assert_allclose(out.atPose3(key).translation(), fix, atol=1e-3)
    np.testing.assert_allclose(gtsam.Rot3.Logmap(out.atPose3(key).rotation()), w_true,
                               atol=1e-6)
    assert info["error"] < 1e-6
    # the raw step along Expmap, for comparison
    delta = graph.linearize(start).optimize()
    miss = np.linalg.norm(start.retract(delta).atPose3(key).translation() - fix)
    assert 150.0 < miss < 250.0


def test_scale_factor_temperature_term_of_the_bias_factor() -> None:
    """A gyro whose scale factor follows the temperature, ``(1 + s_T dT) w``, reads the
    extra bias ``s_T w dT``. The bias-evolution factor with the scale-factor coefficients
    is zero where the effective biases of two intervals differ by exactly that (Gauss-
    Markov decay ``phi``), and its error grows by ``s_T``'s change times the regressor
    ``w_k dT_k - phi w_{k-1} dT_{k-1}`` otherwise; its Jacobians equal central
    differences."""
    from inswind.estimators.fgo.factors import make_bias_evolution_factor

    kb0, kb1, kt = gtsam.symbol("b", 0), gtsam.symbol("b", 1), gtsam.symbol("c", 0)
    w_prev, w_k = np.array([0.05, -0.02, 0.31]), np.array([0.04, 0.01, 0.29])  # rad/s
    dT_prev, dT_k = -9.0, -9.5  # K from the reference
    phi = np.full(6, 0.99)
    s_T = np.array([2e-4, -1e-4, 3e-4])  # 1/K
    sig_sf = np.full(3, 3e-4)
    sig_w = np.full(6, 1e-6)
    sf_temp = np.concatenate([np.zeros(3), w_k * dT_k - phi[3:] * w_prev * dT_prev])
    f = make_bias_evolution_factor(
        kb0, kb1, np.zeros(3), w_k - phi[3] * w_prev, sig_w, None, np.zeros(0, int),
        np.zeros(0, int), tempco_key=kt, d_temp_k=0.0, acc_tc_idx=np.zeros(0, int),
        gyro_tc_idx=np.zeros(0, int), tempco_scale=sig_sf, phi=phi,
        sf_tc_idx=(np.zeros(0, int), np.arange(3)), sf_temp=sf_temp)
    b_prev = np.concatenate([np.zeros(3), s_T * w_prev * dT_prev])
    b_k = np.concatenate([np.zeros(3), s_T * w_k * dT_k])  # in-run part zero
    vals = gtsam.Values()
    vals.insert(kb0, gtsam.imuBias.ConstantBias(b_prev[:3], b_prev[3:]))
    vals.insert(kb1, gtsam.imuBias.ConstantBias(b_k[:3], b_k[3:]))
    vals.insert(kt, s_T / sig_sf)
    assert f.error(vals) < 1e-20
    # s_T off by d: the whitened residual is d * regressor / sigma
    d = np.array([1e-5, 0.0, -2e-5])
    vals.update(kt, (s_T + d) / sig_sf)
    r = d * sf_temp[3:] / sig_w[3:]
    np.testing.assert_allclose(f.error(vals), 0.5 * float(r @ r), rtol=1e-9)
    # Jacobians against central differences of the (unit-noise, whitened) error
    A, _ = f.linearize(vals).jacobian()
    cols = []
    for key in f.keys():
        key = int(key)
        n = 3 if key == kt else 6
        step = 1e-3 if key == kt else 1e-9
        for j in range(n):
            out = []
            for sgn in (1.0, -1.0):
                v2 = gtsam.Values(vals)
                if key == kt:
                    x = vals.atVector(kt).copy()
                    x[j] += sgn * step
                    v2.update(kt, x)
                else:
                    x = vals.atConstantBias(key).vector().copy()
                    x[j] += sgn * step
                    v2.update(key, gtsam.imuBias.ConstantBias(x[:3], x[3:]))
                out.append(np.asarray(f.unwhitenedError(v2)))
            cols.append((out[0] - out[1]) / (2.0 * step))
    J = np.column_stack(cols)
    np.testing.assert_allclose(A, J, rtol=1e-6, atol=1e-6 * np.abs(J).max())


@pytest.mark.parametrize("preset, gyro_sftc, acc_sftc", [
    ("consumer", 3e-4, 2e-5),   # BMI088 data sheet: 0.03 %/K gyro, 0.002 %/K accelerometer
    ("tactical", 0.0, 0.0),     # the HG4930 preset gives no scale-factor coefficient
])
def test_scale_factor_temperature_coefficients_are_variables(
        preset: str, gyro_sftc: float, acc_sftc: float) -> None:
    """Where the datasheet gives a scale-factor temperature coefficient, the graph holds
    one per axis (after the bias coefficients, in ``IMU_TEMPCO_KEY``) with the datasheet
    value as its prior sigma, whatever the calibration (none removes it)."""
    from inswind.estimators.fgo import FactorGraphConfig, GraphBuilder

    for cal in ("none", "factory"):
        b = GraphBuilder(FactorGraphConfig(sensor_suite=preset, calibration=cal))
        n_bias = b.acc_tc_idx.size + b.gyro_tc_idx.size
        sig = b.imu_tempco_sigma()
        n_sf = (3 if acc_sftc else 0) + (3 if gyro_sftc else 0)
        assert b.tempco_size() == sig.size == n_bias + n_sf
        np.testing.assert_allclose(sig[n_bias:], [acc_sftc] * (3 if acc_sftc else 0)
                                   + [gyro_sftc] * (3 if gyro_sftc else 0), rtol=1e-12)
