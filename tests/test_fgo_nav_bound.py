"""The batch IMU factors with gravity's position dependence (the Schuler coupling).

The coupled factor (:mod:`inswind.estimators.fgo.imu_gravity`) is checked against the
native ``ImuFactor`` re-made with gravity re-evaluated at the mid position (its error and
its numerical derivatives), and its position-to-velocity coupling against the closed form
``g / R`` of a Schuler pendulum.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from inswind.estimators.fgo.config import FactorGraphConfig, GraphConfig
from inswind.estimators.fgo.imu_gravity import BlockGraph, ImuGravityBlock, gravity_gradient_t
from inswind.models import earth

LAT0, LON0, H0 = math.radians(32.0), math.radians(118.8), 10.0
OMEGA_T = np.asarray(earth.omega_ie_n(LAT0), dtype=float)
DT = 1.0


def _pim(g_t: np.ndarray, rng: np.random.Generator
         ) -> tuple[gtsam.PreintegratedImuMeasurements, gtsam.PreintegrationParams]:
    p = gtsam.PreintegrationParams.MakeSharedU(float(np.linalg.norm(g_t)))
    p.n_gravity = np.asarray(g_t, dtype=float)
    p.setOmegaCoriolis(OMEGA_T)
    p.setAccelerometerCovariance(np.eye(3) * (1e-4) ** 2)
    p.setGyroscopeCovariance(np.eye(3) * (1e-6) ** 2)
    p.setIntegrationCovariance(np.eye(3) * 1e-10)
    pim = gtsam.PreintegratedImuMeasurements(p, gtsam.imuBias.ConstantBias())
    acc = np.array([0.3, -0.2, 9.79])
    for _ in range(100):
        pim.integrateMeasurement(acc + rng.normal(0, 0.05, 3),
                                 np.array([0.0, 0.0, 0.3]) + rng.normal(0, 1e-3, 3), DT / 100)
    return pim, p


def _case(rng: np.random.Generator, shift_m: np.ndarray):
    """Keys, a factor made with gravity at p_bar_0, its values moved by ``shift_m``."""
    p_i0 = np.array([20e3, -15e3, 9e3])
    v_i = np.array([25.0, 3.0, 5.0])
    p_bar0 = p_i0 + 0.5 * DT * v_i
    g0 = earth.gravity_t(p_bar0, LAT0, LON0, H0)
    pim, prm = _pim(g0, rng)
    keys = [gtsam.symbol("x", 0), gtsam.symbol("v", 0), gtsam.symbol("x", 1),
            gtsam.symbol("v", 1), gtsam.symbol("b", 1)]
    f = gtsam.ImuFactor(*keys, pim)
    R_i = gtsam.Rot3.Ypr(0.4, 0.01, -0.02)
    vals = gtsam.Values()
    p_i = p_i0 + shift_m
    vals.insert(keys[0], gtsam.Pose3(R_i, p_i))
    vals.insert(keys[1], v_i)
    vals.insert(keys[2], gtsam.Pose3(R_i.compose(gtsam.Rot3.Rz(0.3)),
                                     p_i + v_i * DT + np.array([0.1, -0.2, 0.05])))
    vals.insert(keys[3], v_i + np.array([0.2, 0.1, -0.05]))
    vals.insert(keys[4], gtsam.imuBias.ConstantBias(np.array([1e-3, 0, 0]),
                                                    np.array([0, 1e-5, 0])))
    return keys, f, pim, prm, vals


def _remade_error(pim_from: gtsam.PreintegratedImuMeasurements, keys, vals, rng_seed: int
                  ) -> float:
    """The native factor re-made with gravity at the current mid position."""
    p_i = np.asarray(vals.atPose3(keys[0]).translation())
    v_i = vals.atVector(keys[1])
    g = earth.gravity_t(p_i + 0.5 * DT * v_i, LAT0, LON0, H0)
    f = gtsam.ImuFactor(*keys, _pim(g, np.random.default_rng(rng_seed))[0])
    return float(f.error(vals))


@pytest.mark.parametrize("shift", [[0.0, 0.0, 0.0], [3000.0, -2000.0, 150.0]])
def test_coupled_error_equals_the_factor_remade_with_gravity_at_the_mid_position(shift):
    keys, f, pim, prm, vals = _case(np.random.default_rng(3), np.array(shift))
    native = float(f.error(vals))  # before the block sets the factor's gravity
    blk = ImuGravityBlock([f], [prm], [DT], (LAT0, LON0, H0), OMEGA_T, vals)
    ref = _remade_error(pim, keys, vals, 3)
    assert blk.error(vals) == pytest.approx(ref, rel=1e-6, abs=1e-9)
    if shift[0]:  # 3 km moves gravity by ~5 mm/s^2: the native factor is far off
        assert abs(native - ref) > 100 * abs(blk.error(vals) - ref)


def test_coupled_jacobian_matches_numerical_derivatives_of_the_remade_factor():
    keys, f, pim, prm, vals = _case(np.random.default_rng(5), np.array([2000.0, 1000.0, 0.0]))
    blk = ImuGravityBlock([f], [prm], [DT], (LAT0, LON0, H0), OMEGA_T, vals)
    lin = gtsam.GaussianFactorGraph()
    blk.linearize_into(lin, vals)
    A, b = lin.at(0).jacobian()
    # directional derivatives of the re-made factor's error against the linearisation's
    dims = [6, 3, 6, 3, 6]
    offs = np.cumsum([0] + dims)
    rng = np.random.default_rng(7)
    for _ in range(4):
        d = rng.normal(size=24) * np.concatenate([[1e-4] * 3, [0.5] * 3, [0.05] * 3,
                                                  [1e-4] * 3, [0.5] * 3, [0.05] * 3,
                                                  [1e-5] * 6])
        def moved(s: float, d: np.ndarray = d) -> gtsam.Values:
            out = gtsam.Values()
            for j, k in enumerate(keys):
                dj = s * d[offs[j]:offs[j + 1]]
                if j in (0, 2):
                    out.insert(k, vals.atPose3(k).retract(dj))
                elif j in (1, 3):
                    out.insert(k, vals.atVector(k) + dj)
                else:
                    out.insert(k, vals.atConstantBias(k).retract(dj))
            return out
        h = 1.0
        num = (_remade_error(pim, keys, moved(h), 5) - _remade_error(pim, keys, moved(-h), 5)
               ) / (2 * h)
        lin_grad = float((A @ d) @ (-b))  # d/ds 0.5 |A s d - b|^2 at s = 0
        assert lin_grad == pytest.approx(num, rel=2e-3, abs=1e-6)


def test_horizontal_position_error_pulls_the_velocity_as_a_schuler_pendulum():
    """A horizontal position error dp tilts gravity by dp / R: the coupled factor's
    velocity residual changes by (g / R) dp dt, the Schuler frequency squared
    (omega_s^2 = g / R = 1.54e-6 s^-2 at 32 deg N, period 84.4 min); the native factor
    has no such term."""
    G = gravity_gradient_t(np.zeros((1, 3)), LAT0, LON0, H0)[0]
    g, R = 9.7946, 6.371e6
    assert G[0, 0] == pytest.approx(-g / R, rel=5e-3)
    assert G[1, 1] == pytest.approx(-g / R, rel=5e-3)
    assert G[2, 2] == pytest.approx(2 * g / R, rel=1e-2)
    assert 2 * math.pi / math.sqrt(-G[0, 0]) / 60 == pytest.approx(84.4, abs=0.5)
    keys, f, pim, prm, vals = _case(np.random.default_rng(1), np.zeros(3))
    blk = ImuGravityBlock([f], [prm], [DT], (LAT0, LON0, H0), OMEGA_T, vals)
    lin = gtsam.GaussianFactorGraph()
    blk.linearize_into(lin, vals)
    A_c = lin.at(0).jacobian()[0]
    A_n = f.linearize(vals).jacobian()[0]
    # unwhitened with the native factor's whitening (the same rows): per metre of east
    # position of pose i, the velocity rows move as a change of the predicted velocity
    # by G[:, 0] dt, i.e. as -(d e / d v_j) G[:, 0] dt (convention-free), of size
    # (g / R) dt; the native factor's own Jacobian has none of it
    Rw = np.linalg.cholesky(np.linalg.inv(pim.preintMeasCov())).T
    dA = np.linalg.solve(Rw, A_c - A_n)
    A_vj = np.linalg.solve(Rw, A_n)[:, 15:18]
    R_i = vals.atPose3(keys[0]).rotation().matrix()
    de_dp_east = dA[:, 3:6] @ R_i.T[:, 0]
    expect = -A_vj @ G[:, 0] * DT
    np.testing.assert_allclose(de_dp_east[6:9], expect[6:9], rtol=0, atol=0.01 * g / R)
    assert np.linalg.norm(de_dp_east[6:9]) == pytest.approx(g / R * DT, rel=0.01)


def test_block_graph_sums_its_parts():
    keys, f, pim, prm, vals = _case(np.random.default_rng(2), np.array([500.0, 0.0, 0.0]))
    blk = ImuGravityBlock([f], [prm], [DT], (LAT0, LON0, H0), OMEGA_T, vals)
    rest = gtsam.NonlinearFactorGraph()
    rest.add(gtsam.PriorFactorVector(keys[1], np.zeros(3),
                                     gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    bg = BlockGraph(rest, [blk])
    assert bg.error(vals) == pytest.approx(float(rest.error(vals)) + blk.error(vals))
    assert bg.linearize(vals).size() == 2


def test_gravity_gradient_option_is_on_by_default_and_validated():
    assert GraphConfig().imu_gravity_gradient is True
    cfg = FactorGraphConfig(calibration="factory",
                            graph=GraphConfig(imu_gravity_gradient=False))
    assert cfg.graph.imu_gravity_gradient is False
    with pytest.raises(ValueError):
        GraphConfig(imu_gravity_gradient="yes")  # type: ignore[arg-type]


def _static_ins_velocity_sigma(t_end_s: float, coupled: bool, step_s: float = 10.0
                               ) -> float:
    """East velocity 1-sigma after ``t_end_s`` of a static, perfectly aligned INS whose only
    error is an unknown accelerometer bias (prior ``SIGMA_B``), from the IMU factors alone,
    without the Earth's rotation (its Coriolis terms would couple the unstable vertical
    channel into the horizontal one) and without a height measurement."""
    from inswind.estimators.fgo.solver.marginals import QrMarginals

    g_t = earth.gravity_t(np.zeros(3), LAT0, LON0, H0)

    def params() -> gtsam.PreintegrationParams:  # one per interval, as the builder's
        p = gtsam.PreintegrationParams.MakeSharedU(float(np.linalg.norm(g_t)))
        p.n_gravity = g_t
        p.setOmegaCoriolis(np.zeros(3))
        p.setAccelerometerCovariance(np.eye(3) * 1e-12)
        p.setGyroscopeCovariance(np.eye(3) * 1e-18)
        p.setIntegrationCovariance(np.eye(3) * 1e-12)
        return p

    n = int(round(t_end_s / step_s))
    X, V = (lambda i: gtsam.symbol("x", i)), (lambda i: gtsam.symbol("v", i))
    B = gtsam.symbol("c", 0)
    graph, vals, imus, prms = gtsam.NonlinearFactorGraph(), gtsam.Values(), [], []
    for i in range(n + 1):
        vals.insert(X(i), gtsam.Pose3())
        vals.insert(V(i), np.zeros(3))
    vals.insert(B, gtsam.imuBias.ConstantBias())
    graph.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(
        6, 1e-7)))
    graph.add(gtsam.PriorFactorVector(V(0), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(
        3, 1e-7)))
    graph.add(gtsam.PriorFactorConstantBias(B, gtsam.imuBias.ConstantBias(),
                                            gtsam.noiseModel.Diagonal.Sigmas(np.array(
                                                [SIGMA_B] * 3 + [1e-12] * 3))))
    for i in range(n):
        prms.append(params())
        pim = gtsam.PreintegratedImuMeasurements(prms[-1], gtsam.imuBias.ConstantBias())
        for _ in range(10):  # at rest: the specific force is -g
            pim.integrateMeasurement(-g_t, np.zeros(3), step_s / 10)
        f = gtsam.ImuFactor(X(i), V(i), X(i + 1), V(i + 1), B, pim)
        imus.append(f)
        if not coupled:
            graph.add(f)
    system: object = graph
    if coupled:
        blk = ImuGravityBlock(imus, prms, [step_s] * n, (LAT0, LON0, H0), np.zeros(3),
                              vals)
        system = BlockGraph(graph, [blk])
    marg = QrMarginals(system, vals)  # type: ignore[arg-type]
    return float(math.sqrt(marg.joint([V(n)])[0, 0]))


SIGMA_B = 1e-4  # m/s^2, about 10 ug


def test_accelerometer_bias_error_oscillates_with_the_schuler_period():
    """A horizontal accelerometer bias ``b`` gives the velocity error ``(b / omega_s)
    sin(omega_s t)`` with the Schuler feedback ([Groves] 14.2.4; ``omega_s^2 = g / R``)
    and ``b t`` without it: at a quarter period 0.081 against 0.127 m/s for 10 ug, at half
    a period back to zero against 0.25 m/s."""
    w_s = math.sqrt(9.7946 / 6.371e6)
    quarter, half = 0.5 * math.pi / w_s, math.pi / w_s
    assert _static_ins_velocity_sigma(quarter, coupled=False) == pytest.approx(
        SIGMA_B * quarter, rel=0.02)
    assert _static_ins_velocity_sigma(quarter, coupled=True) == pytest.approx(
        SIGMA_B / w_s, rel=0.03)
    assert _static_ins_velocity_sigma(half, coupled=True) < 0.03 * SIGMA_B * half
