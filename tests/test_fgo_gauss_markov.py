"""The Gauss-Markov in-run bias of the factor graph (FactorGraphConfig.graph.bias_model):
the bias-evolution factor against an independent formula and numerical derivatives, its
covariance against the closed form of a first-order Gauss-Markov process, and where the
builder applies it."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from inswind.estimators.fgo import (
    IMU_AXIS_KEY,
    IMU_TEMPCO_KEY,
    B,
    FactorGraphConfig,
    GraphBuilder,
    GraphConfig,
    SensorNoise,
)
from inswind.estimators.fgo import factors as fac
from inswind.models.sensors import get_suite


def _bias(v: np.ndarray) -> gtsam.imuBias.ConstantBias:
    return gtsam.imuBias.ConstantBias(v[:3], v[3:])


def _check_linear(f: gtsam.NonlinearFactor, values: gtsam.Values, e_expected: np.ndarray,
                  rng: np.random.Generator) -> None:
    """``f`` is 0.5 |e|^2 with the expected whitened e, and its linearisation predicts the
    error at perturbed values (a numerical-derivative check; exact for a linear error)."""
    assert f.error(values) == pytest.approx(0.5 * float(e_expected @ e_expected), rel=1e-10)
    jf = gtsam.JacobianFactor(f.linearize(values))
    A, b = jf.jacobian()
    keys = list(jf.keys())
    sizes = [values.atConstantBias(k).vector().size if chr(gtsam.Symbol(k).chr()) == "b"
             else values.atVector(k).size for k in keys]
    np.testing.assert_allclose(-b, e_expected, rtol=1e-10, atol=1e-12)
    for _ in range(3):
        delta = gtsam.VectorValues()
        d_all = []
        for k, n in zip(keys, sizes, strict=True):
            d = rng.normal(size=n) * 1e-3
            delta.insert(k, d)
            d_all.append(d)
        moved = values.retract(delta)
        lin = A @ np.concatenate(d_all) - b
        assert f.error(moved) == pytest.approx(0.5 * float(lin @ lin), rel=1e-8, abs=1e-14)
        # central differences of the error along the perturbation (the gradient A^T (A d - b))
        h = 1e-6
        plus = values.retract(_scaled(delta, keys, h))
        minus = values.retract(_scaled(delta, keys, -h))
        num = (f.error(plus) - f.error(minus)) / (2 * h)
        ana = float(-(b @ (A @ np.concatenate(d_all))))
        assert num == pytest.approx(ana, rel=1e-5, abs=1e-10)


def _scaled(delta: gtsam.VectorValues, keys: list[int], s: float) -> gtsam.VectorValues:
    out = gtsam.VectorValues()
    for k in keys:
        out.insert(k, delta.at(k) * s)
    return out


@pytest.mark.parametrize("with_tempco", [False, True])
@pytest.mark.parametrize("first", [False, True])
def test_gauss_markov_bias_factor_matches_formula_and_numerical_derivatives(
        with_tempco: bool, first: bool) -> None:
    rng = np.random.default_rng(7)
    acc_idx, gyro_idx = np.array([0, 4, 8]), np.array([0, 1, 4, 8])
    na, ng = acc_idx.size, gyro_idx.size
    axis_scale = np.concatenate([np.full(na, 1e-3), np.full(ng, 5e-4)])
    turn_on = np.array([0.017, 0.017, 0.017, 3.4e-5, 3.4e-5, 3.4e-5])
    phi = np.array([0.99, 0.99, 0.99, 0.95, 0.95, 0.95])
    sig = np.array([4e-5, 4e-5, 4e-5, 2e-7, 2e-7, 2e-7])
    df, dw = rng.normal(size=3) * 3.0, rng.normal(size=3) * 0.3
    d_temp = rng.normal(size=6) * 0.5
    tc_a, tc_g = np.array([0, 2]), np.array([1])
    tc_scale = np.array([5e-4, 5e-4, 1e-4])
    f = fac.make_bias_evolution_factor(
        None if first else B(0), B(1), df, dw, sig, IMU_AXIS_KEY, acc_idx, gyro_idx,
        axis_scale, tempco_key=IMU_TEMPCO_KEY if with_tempco else None, d_temp_k=d_temp,
        acc_tc_idx=tc_a, gyro_tc_idx=tc_g, tempco_scale=tc_scale, phi=phi,
        turn_on_scale=turn_on)
    v = gtsam.Values()
    b0, b1 = rng.normal(size=6) * 1e-3, rng.normal(size=6) * 1e-3
    k = rng.normal(size=na + ng + 6)
    t = rng.normal(size=3)
    v.insert(B(1), _bias(b1))
    if not first:
        v.insert(B(0), _bias(b0))
    v.insert(IMU_AXIS_KEY, k)
    if with_tempco:
        v.insert(IMU_TEMPCO_KEY, t)
    # independent formula: the in-run part g = B - K x - k_T dT - c decays by phi
    K_a, K_g = np.zeros(9), np.zeros(9)
    K_a[acc_idx] = k[:na] * axis_scale[:na]
    K_g[gyro_idx] = k[na:na + ng] * axis_scale[na:]
    c = k[na + ng:] * turn_on
    e = b1 - np.concatenate([K_a.reshape(3, 3) @ df, K_g.reshape(3, 3) @ dw])
    e = e - c if first else e - phi * b0 - (1.0 - phi) * c
    if with_tempco:
        kt = np.zeros(6)
        kt[tc_a] = t[:2] * tc_scale[:2]
        kt[3 + tc_g] = t[2:] * tc_scale[2:]
        e = e - kt * d_temp
    _check_linear(f, v, e / sig, rng)


def test_gauss_markov_chain_covariance_is_the_closed_form() -> None:
    """Prior ``B_0 - c ~ N(0, s^2)``, ``c ~ N(0, s_on^2)`` and N decay factors: the
    marginal covariance of the biases is ``s_on^2 + s^2 phi^|i-j|`` (the stationary
    first-order Gauss-Markov process), where a random walk of the same drive would grow
    by ``2 s^2 dt / tau`` per step."""
    s, s_on, tau, dt, n = 2e-4, 1.7e-2, 150.0, 5.0, 40
    phi = math.exp(-dt / tau)
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    empty = np.array([], dtype=int)
    scale = np.full(6, s_on)
    g.add(gtsam.PriorFactorVector(IMU_AXIS_KEY, np.zeros(6), gtsam.noiseModel.Unit.Create(6)))
    v.insert(IMU_AXIS_KEY, np.zeros(6))
    for i in range(n + 1):
        v.insert(B(i), gtsam.imuBias.ConstantBias())
        sig = np.full(6, s if i == 0 else s * math.sqrt(1.0 - phi**2))
        g.add(fac.make_bias_evolution_factor(
            None if i == 0 else B(i - 1), B(i), np.zeros(3), np.zeros(3), sig, IMU_AXIS_KEY,
            empty, empty, None, phi=np.full(6, phi), turn_on_scale=scale))
    m = gtsam.Marginals(g, v)
    for i in (0, n):
        P = m.marginalCovariance(B(i))
        assert P[0, 0] == pytest.approx(s_on**2 + s**2, rel=1e-6)  # acc x
        assert P[5, 5] == pytest.approx(s_on**2 + s**2, rel=1e-6)  # gyro z
    for i, j in ((0, n), (10, 25)):
        P = m.jointMarginalCovariance(gtsam.KeyVector([B(i), B(j)])).fullMatrix()
        expected = s_on**2 + s**2 * phi ** abs(i - j)
        assert P[0, 6] == pytest.approx(expected, rel=1e-6)   # acc x of B(i), B(j)
        assert P[5, 11] == pytest.approx(expected, rel=1e-6)  # gyro z


def test_builder_applies_gauss_markov_where_the_drive_is_gauss_markov_alone() -> None:
    tac = GraphBuilder(FactorGraphConfig(calibration="factory", sensor_suite="tactical"))
    n = SensorNoise.from_suite(get_suite("tactical"), "factory")
    assert tac.gm_on and tac.imu_constant_size() == 6 + 6   # 3 + 3 scale factors, 6 biases
    np.testing.assert_allclose(tac.gm_phi(1.0)[:3], math.exp(-1.0 / n.acc_gm_tau_s))
    np.testing.assert_allclose(tac.gm_phi(1.0)[3:], math.exp(-1.0 / n.gyro_gm_tau_s))
    # HG4930 repeatability 1.7 mg, 7 deg/h: the turn-on prior; the in-run sigma apart
    np.testing.assert_allclose(tac.turn_on_sigma()[:3], 1.7e-3 * 9.80665, rtol=1e-3)
    np.testing.assert_allclose(tac.turn_on_sigma()[3:], math.radians(7.0) / 3600.0, rtol=1e-3)
    # industrial parts with temperature coefficients: a random walk until the frames carry
    # the IMU temperature (the temperature share of the drive is not Gauss-Markov)
    ind = GraphBuilder(FactorGraphConfig(calibration="factory", sensor_suite="industrial"))
    np.testing.assert_allclose(ind.gm_phi(1.0), 1.0)
    ind._tempco_on = True  # noqa: SLF001 (the first frame's decision, set by hand)
    assert np.all(ind.gm_phi(1.0) < 1.0)
    off = GraphBuilder(FactorGraphConfig(calibration="factory", sensor_suite="tactical",
                                         graph=GraphConfig(bias_model="random_walk")))
    assert not off.gm_on and off.imu_constant_size() == 6
    np.testing.assert_allclose(off.gm_phi(1.0), 1.0)
