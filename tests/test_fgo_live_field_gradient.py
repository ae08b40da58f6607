"""The magnetometer factor's position Jacobian (``FactorGraphConfig.graph.mag_field_gradient``,
docs/live-smoother.md).

The model field is evaluated at the estimated position; without its position Jacobian a
position error shows up in the magnetometer residual as a rotation of the field, which
the graph can only explain by rotating the sonde. Pinned here: the gradient against the
closed form of the local level's rotation with position (the transport-rate formula
``omega_en = [-dN / R_M, dE / R_N, dE tan(lat) / R_N]``, [Groves2013] eq. 5.44 per unit
displacement), the factor's Jacobians against central differences, and the mechanism on
a one-pose problem.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from inswind.estimators.fgo import factors as fac
from inswind.models import earth
from inswind.models.field_cache import FieldCache, field_gradient

LAT0, LON0, H0 = math.radians(32.0), math.radians(118.8), 10.0
ORIGIN = fac.TangentOrigin.from_geodetic(LAT0, LON0, H0)
YEAR = 2026.0


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def test_gradient_of_launch_site_field_is_the_local_level_rotation() -> None:
    """``b_t = C_tn(p) b_n`` with ``b_n`` fixed: moving by ``dp`` (east, north, up at the
    origin) turns ``n`` by ``omega(dp) = [-dN / R_M, dE / R_N, dE tan(lat) / R_N]``, so
    ``G dp = omega(dp) x b``; a vertical move turns nothing."""
    cache = FieldCache(ORIGIN, YEAR, model="launch_site")
    b = cache.b_t(np.zeros(3))
    R_M, R_N = (float(r) for r in earth.radii_of_curvature(LAT0))
    G = field_gradient(cache, np.zeros(3))
    expect = np.stack([
        _skew(np.array([0.0, 1.0 / (R_N + H0), math.tan(LAT0) / (R_N + H0)])) @ b,
        _skew(np.array([-1.0 / (R_M + H0), 0.0, 0.0])) @ b,
        np.zeros(3),
    ], axis=1)
    # |b| / R = 50 uT / 6371 km ~ 7.9 pT/m; curvature over the +-5 km step ~1e-3 relative
    np.testing.assert_allclose(G, expect, atol=2e-3 * np.abs(expect).max())
    assert np.abs(expect).max() == pytest.approx(np.linalg.norm(b) / R_M, rel=0.5)


def test_gradient_of_wmm_field_adds_the_spatial_gradient() -> None:
    """WMM: the local-level rotation plus the field's own gradient, a few nT/km at
    mid-latitudes (dipole: ``3 |b| / r`` radially, ~24 nT/km; horizontally ~|b| / r)."""
    cache = FieldCache(ORIGIN, YEAR)
    G = field_gradient(cache, np.zeros(3))
    rot = field_gradient(FieldCache(ORIGIN, YEAR, model="launch_site"), np.zeros(3))
    own = (G - rot) * 1e9 * 1e3  # nT/km
    assert 1.0 < np.abs(own[:, 2]).max() < 40.0
    assert np.abs(own[:, :2]).max() < 20.0


@pytest.mark.parametrize("axis", [False, True])
def test_magnetometer_factor_position_jacobian_matches_differences(axis: bool) -> None:
    rng = np.random.default_rng(21)
    b0 = np.array([-3.6e-6, 32.8e-6, -37.9e-6])
    G = rng.normal(0.0, 8e-12, (3, 3))
    p0 = np.array([2e3, -5e3, 8e3])
    R = gtsam.Rot3.Ypr(0.7, 0.2, -0.1)
    M = gtsam.Rot3.Expmap(np.array([0.0, 0.0, 0.15])).matrix()
    kw = {"axis_error_key": 4} if axis else {}
    f = fac.make_magnetometer_factor(1, np.array([1e-6, 2e-6, -40e-6]), b0, 1e-7,
                                     hard_iron_key=2, M_hi=M, field_error_key=3,
                                     field_gradient_t=G, p0_t=p0, **kw)
    v = gtsam.Values()
    v.insert(1, gtsam.Pose3(R, p0 + np.array([30e3, -20e3, 1e3])))
    v.insert(2, rng.normal(0, 1e-6, 3))
    v.insert(3, rng.normal(0, 1e-7, 3))
    if axis:
        v.insert(4, rng.normal(0, 0.01, 9))

    def fn(vals: gtsam.Values) -> np.ndarray:
        return np.asarray(f.unwhitenedError(vals))

    # the field at the pose: b0 + G (p - p0); with S = 0 the error is C^T (b + db) + M h - m
    if not axis:
        p = np.asarray(v.atPose3(1).translation())
        e = (R.matrix().T @ (b0 + G @ (p - p0) + v.atVector(3)) + M @ v.atVector(2)
             - np.array([1e-6, 2e-6, -40e-6]))
        np.testing.assert_allclose(fn(v), e, atol=1e-15)
    lin = f.linearize(v)
    A = np.asarray(lin.jacobian()[0]) * 1e-7  # whitened by 1 / sigma
    H_pose = A[:, :6]
    cols = []
    for i in range(6):
        d = np.zeros(6)
        d[i] = 1e-6 if i < 3 else 1.0
        vp, vm = gtsam.Values(v), gtsam.Values(v)
        vp.update(1, v.atPose3(1).retract(d))
        vm.update(1, v.atPose3(1).retract(-d))
        cols.append((fn(vp) - fn(vm)) / (2.0 * d[i]))
    Hn = np.stack(cols, axis=1)
    np.testing.assert_allclose(H_pose[:, :3], Hn[:, :3], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(H_pose[:, 3:], Hn[:, 3:], rtol=1e-6, atol=1e-17)
    assert np.abs(H_pose[:, 3:]).max() > 1e-12  # the position block is there


def test_position_error_moves_the_position_not_the_attitude() -> None:
    """One pose: attitude known to 1 mrad (the gyros), position only to 50 km (an INS
    after an hour), both priors at the truth's attitude and 30 km north of its position;
    the reading is the field at the truth. Without the position Jacobian the factor sees
    the field at the prior's position, rotated by ~30 km / R = 4.7 mrad, and turns the
    attitude; with it, the same residual moves the position."""
    cache = FieldCache(ORIGIN, YEAR, model="launch_site")
    p_true = np.array([0.0, 0.0, 10e3])
    R_true = gtsam.Rot3.Ypr(0.4, 0.05, -0.03)
    m_b = R_true.matrix().T @ cache.b_t(p_true)
    p_prior = p_true + np.array([0.0, 30e3, 0.0])
    sigma = 2e-9  # many keyframes' worth of readings

    def solve(gradient: bool) -> tuple[float, float]:
        graph = gtsam.NonlinearFactorGraph()
        cov = np.diag([1e-3] * 3 + [50e3] * 3) ** 2
        graph.add(gtsam.PriorFactorPose3(1, gtsam.Pose3(R_true, p_prior),
                                         gtsam.noiseModel.Gaussian.Covariance(cov)))
        graph.add(fac.make_magnetometer_factor(
            1, m_b, cache.b_t(p_prior), sigma,
            field_gradient_t=field_gradient(cache, p_prior) if gradient else None,
            p0_t=p_prior if gradient else None))
        v = gtsam.Values()
        v.insert(1, gtsam.Pose3(R_true, p_prior))
        out = gtsam.LevenbergMarquardtOptimizer(graph, v).optimize().atPose3(1)
        att = float(np.linalg.norm(gtsam.Rot3.Logmap(out.rotation().between(R_true))))
        return att, float(np.linalg.norm(np.asarray(out.translation()) - p_true))

    att0, pos0 = solve(False)
    att1, pos1 = solve(True)
    tilt = 30e3 / 6.35e6
    assert att0 > 0.8 * tilt  # the attitude takes the field's rotation
    assert pos0 == pytest.approx(30e3, rel=1e-3)  # the position cannot move
    assert att1 < 0.1 * att0
    assert pos1 < 0.2 * 30e3


@pytest.mark.parametrize("robust", [None, "huber"])
def test_magnetometer_block_with_gradient_equals_gtsam_linearisation(robust) -> None:
    """The batch's vectorised block (``estimators/fgo/mag_block.py``) with the field gradient
    against GTSAM's linearisation of the same custom factors: residuals, error, whitened
    Jacobian and right-hand side."""
    from inswind.estimators.fgo.mag_block import MagnetometerBlock, MagnetometerParams, SplitGraph

    rng = np.random.default_rng(5)
    v = gtsam.Values()
    v.insert(900, rng.normal(0.0, 1e-6, 3))
    v.insert(901, rng.normal(0.0, 1e-7, 3))
    g = gtsam.NonlinearFactorGraph()
    params = []
    for k in range(30):
        p0 = rng.normal(0.0, 20e3, 3)
        v.insert(k, gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0.0, 1.0, 3)),
                                p0 + rng.normal(0.0, 10e3, 3)))
        m_b, b_t = rng.normal(0.0, 3e-5, 3), rng.normal(0.0, 3e-5, 3)
        G = rng.normal(0.0, 8e-12, (3, 3))
        M = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
        sigma = 1e-6 * (1.0 + rng.random())
        g.add(fac.make_magnetometer_factor(k, m_b, b_t, sigma, hard_iron_key=900, M_hi=M,
                                           field_error_key=901, robust=robust,
                                           field_gradient_t=G, p0_t=p0))
        params.append(MagnetometerParams(k, m_b, b_t, sigma, M, 900, 901, robust, G, p0))
    split = SplitGraph(gtsam.NonlinearFactorGraph(), MagnetometerBlock(params))
    e_gtsam = np.array([np.asarray(g.at(i).unwhitenedError(v)) for i in range(g.size())])
    np.testing.assert_allclose(split.block.residuals(v), e_gtsam, rtol=1e-12, atol=1e-20)
    assert split.error(v) == pytest.approx(g.error(v), rel=1e-12)
    A1, b1 = g.linearize(v).jacobian()
    A2, b2 = split.linearize(v).jacobian()
    np.testing.assert_allclose(A2, A1, rtol=0, atol=1e-12 * np.abs(A1).max())
    np.testing.assert_allclose(b2, b1, rtol=0, atol=1e-12 * np.abs(b1).max())
