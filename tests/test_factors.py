"""Custom factors of the factor graph: pressure height, magnetometer, wind prior.

Physics pinned with independent numbers: the U.S. Standard Atmosphere 1976 tables
(pressure <-> geopotential/geometric height), the closed-form rise of a tangent plane
above a sphere (d^2 / 2R), the textbook 8.4 m/hPa of the hypsometric equation at sea
level, and exact rotations. Jacobians are checked against central differences on the
GTSAM manifold (retract along each tangent direction).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from inswind.contract.telemetry import SCHEMA_VERSION, ImuBlock, Station, TelemetryFrame
from inswind.estimators.fgo import factors as fac
from inswind.estimators.fgo.measurements import AdaptiveNoise, mean_magnetometer
from inswind.models import atmosphere, earth

LAT0, LON0 = math.radians(32.0), math.radians(118.8)
ORIGIN = fac.TangentOrigin.from_geodetic(LAT0, LON0, 0.0)


def _hyps_height(p_target: float, p0: float = 101325.0, z0_geop: float = 0.0,
                 n: int = 4000) -> float:
    """Hypsometric geopotential height at p_target from the station, standard temperature."""
    h = atmosphere.HypsometricHeight(p0, z0_geop, None)
    for p in np.geomspace(p0, p_target, n)[1:]:
        h.update(float(p), None)
    return h.z_geop_m


# --- pressure height -------------------------------------------------------------------------
# [USSA76] Table 4 layer bases and Table I: (pressure Pa, geometric height m, tolerance m)
USSA76_POINTS = [
    (101325.0, 0.0, 0.01),
    (22632.06, 11019.1, 0.5),      # H = 11 000 m'
    (5474.889, 20063.1, 0.5),      # H = 20 000 m'
    (1197.0, 30000.0, 2.0),        # Z = 30 km; table pressure has 5 digits (0.3 m)
]


@pytest.mark.parametrize("p_pa,z_m,tol", USSA76_POINTS)
def test_pressure_height_matches_ussa76(p_pa: float, z_m: float, tol: float) -> None:
    z_geop = _hyps_height(p_pa)
    h = fac.ellipsoidal_height_from_geopotential(z_geop, LAT0, "ussa76")
    assert h == pytest.approx(z_m, abs=tol)
    # the factor built on this measurement vanishes straight above the station at z_m
    f = fac.make_pressure_height_factor(1, h, 5.0, ORIGIN)
    v = gtsam.Values()
    v.insert(1, gtsam.Pose3(gtsam.Rot3.Ypr(0.3, 0.1, -0.2), np.array([0.0, 0.0, z_m])))
    assert float(f.unwhitenedError(v)[0]) == pytest.approx(0.0, abs=tol)


def test_pressure_height_from_elevated_station() -> None:
    # station at 1000 m (USSA76 pressure there), same standard atmosphere above
    z0 = float(atmosphere.geometric_to_geopotential(1000.0))
    p0 = float(atmosphere.pressure_pa(z0))
    z_geop = _hyps_height(22632.06, p0, z0)
    assert fac.ellipsoidal_height_from_geopotential(z_geop, LAT0) == pytest.approx(11019.1, abs=0.5)


def test_wgs84_geopotential_model_is_latitude_dependent() -> None:
    # at 32 N WGS-84 normal gravity is 9.7946 m/s^2 (Somigliana), below g0 = 9.80665:
    # the same geopotential is 0.12 % higher; at the USSA76 reference latitude 45.5425 N
    # the two agree within ~0.05 %.
    z = 20000.0
    h32 = fac.ellipsoidal_height_from_geopotential(z, math.radians(32.0), "wgs84")
    h_us = fac.ellipsoidal_height_from_geopotential(z, 0.0, "ussa76")
    assert h32 / h_us - 1.0 == pytest.approx(9.80665 / 9.7946 - 1.0, abs=2e-4)
    h45 = fac.ellipsoidal_height_from_geopotential(z, math.radians(45.5425), "wgs84")
    assert abs(h45 / h_us - 1.0) < 5e-4
    # round trip
    back = fac.geopotential_from_ellipsoidal_height(h32, math.radians(32.0), "wgs84")
    assert back == pytest.approx(z, abs=1e-6)


def test_tangent_plane_curvature_in_height() -> None:
    # a point 100 km east in the tangent plane lies d^2 / (2 R_N) above the ellipsoid
    R_N = earth.radii_of_curvature(LAT0)[1]
    h, grad = fac.ellipsoidal_height_t(np.array([100e3, 0.0, 0.0]), ORIGIN)
    assert h == pytest.approx(100e3**2 / (2.0 * R_N), rel=2e-3)  # 785 m
    # gradient = local up resolved in t, tilted by d/R towards the origin
    assert grad[0] == pytest.approx(100e3 / R_N, rel=1e-2)
    assert np.linalg.norm(grad) == pytest.approx(1.0, abs=1e-12)


def test_fast_geodetic_height_agrees_with_earth_module() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform([-400e3, -400e3, -200.0], [400e3, 400e3, 40e3], size=(300, 3))
    for p in pts:
        h, _ = fac.ellipsoidal_height_t(p, ORIGIN)
        _, _, h_ref = earth.geodetic_from_tangent(p, LAT0, LON0, 0.0)
        assert h == pytest.approx(float(h_ref), abs=1e-3)


def test_pressure_height_sigma_sea_level_textbook() -> None:
    # dz/dp = R T / (g p): 8.43 m/hPa at 1000 hPa and 288.15 K (the textbook ~8 m/hPa)
    s = fac.pressure_height_sigma_m(1e5, 288.15, 1e5, 0.0, 100.0, 0.0, 0.0, 0.0)
    assert s == pytest.approx(287.05 * 288.15 / 9.80665 / 1e5 * 100.0, rel=1e-3)
    assert s == pytest.approx(8.43, abs=0.01)
    # a pressure offset cancels at the station and grows as 1/p aloft
    assert fac.pressure_height_sigma_m(1e5, 288.15, 1e5, 0.0, 0.0, 50.0, 0.0, 0.0) == 0.0
    s_hi = fac.pressure_height_sigma_m(1000.0, 220.0, 1e5, 30e3, 0.0, 50.0, 0.0, 0.0)
    assert s_hi == pytest.approx(287.05 * 220.0 / 9.80665 * 50.0 * (1e-3 - 1e-5), rel=1e-3)


# --- Jacobians against numerical derivatives ------------------------------------------------
def _numerical_jacobian(fn, values: gtsam.Values, key: int, dim: int, eps: float = 1e-6,
                        pose_keys: tuple[int, ...] = (1, 7)):
    """Central differences of ``fn(values)`` along the tangent of ``key``."""

    def copy_with(delta: np.ndarray) -> gtsam.Values:
        out = gtsam.Values()
        for k in values.keys():
            if k in pose_keys:
                p = values.atPose3(k)
                out.insert(k, p.retract(delta) if k == key else p)
            else:
                x = values.atVector(k)
                out.insert(k, x + delta if k == key else x)
        return out

    cols = []
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = eps
        cols.append((fn(copy_with(d)) - fn(copy_with(-d))) / (2.0 * eps))
    return np.stack(cols, axis=-1)


def _analytic(factor: gtsam.CustomFactor, err_fn, values: gtsam.Values) -> list[np.ndarray]:
    H: list[np.ndarray | None] = [None] * len(factor.keys())
    err_fn(factor, values, H)
    return H  # type: ignore[return-value]


@pytest.mark.parametrize("p_t", [np.array([0.0, 0.0, 5000.0]),
                                 np.array([80e3, -40e3, 25e3])])
def test_pressure_height_jacobian(p_t: np.ndarray) -> None:
    f = fac.make_pressure_height_factor(7, 1234.0, 3.0, ORIGIN)
    v = gtsam.Values()
    v.insert(7, gtsam.Pose3(gtsam.Rot3.Ypr(1.1, -0.3, 0.4), p_t))

    def fn(vals: gtsam.Values) -> np.ndarray:
        return np.asarray(f.unwhitenedError(vals))

    H = _analytic(f, lambda t, vals, J: fac.pressure_height_error(1234.0, ORIGIN, t, vals, J), v)
    # ECEF coordinates (~6e6 m) limit the difference quotient: use a 1 m step
    Hn = _numerical_jacobian(fn, v, 7, 6, eps=1.0)
    np.testing.assert_allclose(H[0], Hn, atol=1e-7)


@pytest.mark.parametrize("p_lin", [np.array([0.0, 0.0, 5000.0]),
                                   np.array([80e3, -40e3, 25e3])])
def test_linearised_pressure_height_factor_against_exact(p_lin: np.ndarray) -> None:
    """Native (GPSFactor, rank-1 information) form: equal to the exact factor at its
    linearisation point (error and whitened Jacobian), and off by the tangent-plane sag
    ``d^2 / (2 R)`` for a horizontal shift ``d`` (WGS-84 radius of curvature ~6.37e6 m)."""
    sigma = 3.0
    exact = fac.make_pressure_height_factor(7, 1234.0, sigma, ORIGIN)
    lin, row = fac.make_linearised_pressure_height_factor(7, 1234.0, sigma, ORIGIN, p_lin)
    np.testing.assert_allclose(fac.linearised_pressure_height_row(lin), row, rtol=1e-12)
    rot = gtsam.Rot3.Ypr(1.1, -0.3, 0.4)
    v = gtsam.Values()
    v.insert(7, gtsam.Pose3(rot, p_lin))
    e_exact = float(np.asarray(exact.unwhitenedError(v))[0])
    assert float((row @ np.asarray(lin.unwhitenedError(v)))[0]) == pytest.approx(e_exact, abs=1e-6)
    assert lin.error(v) == pytest.approx(exact.error(v), rel=1e-9)
    A_exact = exact.linearize(v).jacobian()[0]
    A_lin = lin.linearize(v).jacobian()[0]
    np.testing.assert_allclose(A_lin[0], A_exact[0], atol=1e-9)
    np.testing.assert_allclose(A_lin[1:], 0.0, atol=0.0)
    # a 1 km and a 10 km horizontal shift (along the local east at p_lin)
    _, up = fac.ellipsoidal_height_t(p_lin, ORIGIN)
    east = np.cross([0.0, 0.0, 1.0], up)
    east /= np.linalg.norm(east)
    for d in (1e3, 10e3):
        w = gtsam.Values()
        w.insert(7, gtsam.Pose3(rot, p_lin + d * east))
        e_lin = float((row @ np.asarray(lin.unwhitenedError(w)))[0])
        e_ex = float(np.asarray(exact.unwhitenedError(w))[0])
        sag = d * d / (2.0 * 6.37e6)
        assert e_ex - e_lin == pytest.approx(sag, rel=0.02)


def test_linearised_pressure_height_factor_robust_kernel() -> None:
    """The Huber kernel sees the scalar whitened height residual."""
    p = np.array([1e3, 2e3, 9e3])
    lin, _ = fac.make_linearised_pressure_height_factor(7, 1234.0, 2.0, ORIGIN, p, "huber")
    h, _ = fac.ellipsoidal_height_t(p, ORIGIN)
    v = gtsam.Values()
    v.insert(7, gtsam.Pose3(gtsam.Rot3(), p))
    r = (h - 1234.0) / 2.0  # far outside k = 1.345: Huber loss k |r| - k^2 / 2
    assert lin.error(v) == pytest.approx(1.345 * abs(r) - 1.345**2 / 2.0, rel=1e-9)


def _whitened(f: gtsam.NoiseModelFactor, p_t: np.ndarray) -> float:
    v = gtsam.Values()
    v.insert(7, gtsam.Pose3(gtsam.Rot3.Ypr(0.4, 0.1, -0.2), p_t))
    return math.sqrt(2.0 * f.error(v))


def test_tracking_factor_geometry() -> None:
    """A point 3 km east, 4 km north, 5 km up: azimuth atan2(3, 4) = 36.87 deg, elevation
    45 deg, range 7071 m. On the ray the error is zero; a displacement ``delta`` across it
    whitens to ``delta / (r sigma)`` (elevation) and ``delta / (r cos(el) sigma)``
    (azimuth); with a radar, ``delta / sigma_r`` along it."""
    p = np.array([3000.0, 4000.0, 5000.0])
    r = float(np.linalg.norm(p))
    az, el = math.atan2(3.0, 4.0), math.radians(45.0)
    sig = math.radians(0.1)
    f, U, sigmas = fac.make_tracking_factor(7, az, el, sig, range_est_m=r)
    assert _whitened(f, p) == pytest.approx(0.0, abs=1e-9)
    assert _whitened(f, 2.0 * p) == pytest.approx(0.0, abs=1e-9)  # angles carry no range
    e_el = np.array([-math.sin(el) * 0.6, -math.sin(el) * 0.8, math.cos(el)])
    e_az = np.array([0.8, -0.6, 0.0])
    np.testing.assert_allclose(U, [e_az, e_el], atol=1e-12)
    for delta in (5.0, 40.0):
        assert _whitened(f, p + delta * e_el) == pytest.approx(delta / (r * sig), rel=1e-9)
        assert _whitened(f, p + delta * e_az) == pytest.approx(
            delta / (r * math.cos(el) * sig), rel=1e-9)
    assert sigmas == pytest.approx([r * math.cos(el) * sig, r * sig])
    fr, Ur, sr = fac.make_tracking_factor(7, az, el, sig, r, range_meas_m=r,
                                          sigma_range_m=20.0)
    d = p / r
    assert _whitened(fr, p) == pytest.approx(0.0, abs=1e-9)
    assert _whitened(fr, p + 30.0 * d) == pytest.approx(30.0 / 20.0, rel=1e-9)
    assert Ur.shape == (3, 3) and sr[2] == 20.0
    with pytest.raises(ValueError):
        fac.make_tracking_factor(7, az, el, sig, r, range_meas_m=r, sigma_range_m=None)


def test_magnetometer_factor_zero_at_truth_and_jacobians() -> None:
    rng = np.random.default_rng(11)
    b_t = np.array([-2.5e-6, 33.0e-6, -38.0e-6])
    R = gtsam.Rot3.Ypr(0.7, 0.2, -0.1)
    hi = np.array([0.4e-6, -0.2e-6, 0.3e-6])
    db = np.array([50e-9, -80e-9, 120e-9])
    M = gtsam.Rot3.Expmap(np.array([0.0, 0.0, 0.15])).matrix()
    m_b = R.matrix().T @ (b_t + db) + M @ hi
    f = fac.make_magnetometer_factor(1, m_b, b_t, 1e-7, hard_iron_key=2, M_hi=M,
                                     field_error_key=3)
    v = gtsam.Values()
    v.insert(1, gtsam.Pose3(R, np.array([1e3, 2e3, 3e3])))
    v.insert(2, hi)
    v.insert(3, db)
    np.testing.assert_allclose(np.asarray(f.unwhitenedError(v)), 0.0, atol=1e-15)
    # perturb away from truth, then compare Jacobians
    v2 = gtsam.Values()
    v2.insert(1, gtsam.Pose3(R.retract(rng.normal(0, 0.1, 3)), np.array([1e3, 2e3, 3e3])))
    v2.insert(2, hi + rng.normal(0, 1e-6, 3))
    v2.insert(3, db + rng.normal(0, 1e-7, 3))

    def err(t, vals, J):
        return fac.magnetometer_error(m_b, b_t, M, True, True, t, vals, J)

    H = _analytic(f, err, v2)

    def fn(vals: gtsam.Values) -> np.ndarray:
        return np.asarray(f.unwhitenedError(vals))

    for i, (key, dim) in enumerate(((1, 6), (2, 3), (3, 3))):
        Hn = _numerical_jacobian(fn, v2, key, dim, eps=1e-7 if dim == 3 else 1e-6)
        np.testing.assert_allclose(H[i], Hn, atol=1e-12, rtol=1e-5)


def test_magnetometer_axis_error_factor_and_jacobians() -> None:
    """With the 3 x 3 axis-error variable S: zero at truth, numerical Jacobians."""
    rng = np.random.default_rng(12)
    b_t = np.array([-2.5e-6, 33.0e-6, -38.0e-6])
    R = gtsam.Rot3.Ypr(0.7, 0.2, -0.1)
    hi = np.array([0.4e-6, -0.2e-6, 0.3e-6])
    db = np.array([50e-9, -80e-9, 120e-9])
    S = rng.normal(0.0, 0.01, 9)
    M = gtsam.Rot3.Expmap(np.array([0.0, 0.0, 0.15])).matrix()
    m_b = (np.eye(3) + S.reshape(3, 3)) @ R.matrix().T @ (b_t + db) + M @ hi
    f = fac.make_magnetometer_factor(1, m_b, b_t, 1e-7, hard_iron_key=2, M_hi=M,
                                     field_error_key=3, axis_error_key=4)
    v = gtsam.Values()
    v.insert(1, gtsam.Pose3(R, np.array([1e3, 2e3, 3e3])))
    v.insert(2, hi)
    v.insert(3, db)
    v.insert(4, S)
    np.testing.assert_allclose(np.asarray(f.unwhitenedError(v)), 0.0, atol=1e-15)
    v2 = gtsam.Values()
    v2.insert(1, gtsam.Pose3(R.retract(rng.normal(0, 0.1, 3)), np.array([1e3, 2e3, 3e3])))
    v2.insert(2, hi + rng.normal(0, 1e-6, 3))
    v2.insert(3, db + rng.normal(0, 1e-7, 3))
    v2.insert(4, S + rng.normal(0, 0.01, 9))

    def err(t, vals, J):
        return fac.magnetometer_error(m_b, b_t, M, True, True, t, vals, J, has_axis_error=True)

    H = _analytic(f, err, v2)

    def fn(vals: gtsam.Values) -> np.ndarray:
        return np.asarray(f.unwhitenedError(vals))

    for i, (key, dim, eps) in enumerate(((1, 6, 1e-6), (2, 3, 1e-7), (3, 3, 1e-7),
                                         (4, 9, 1e-6))):
        Hn = _numerical_jacobian(fn, v2, key, dim, eps=eps)
        np.testing.assert_allclose(H[i], Hn, atol=1e-12, rtol=1e-5)


def test_magnetometer_rotation_about_field_is_unobservable() -> None:
    b_t = np.array([0.0, 30e-6, -35e-6])
    R = gtsam.Rot3.Ypr(0.4, 0.1, 0.2)
    f = fac.make_magnetometer_factor(1, R.matrix().T @ b_t, b_t, 1e-7)
    v = gtsam.Values()
    v.insert(1, gtsam.Pose3(R, np.zeros(3)))
    H = _analytic(f, lambda t, vals, J: fac.magnetometer_error(
        R.matrix().T @ b_t, b_t, np.eye(3), False, False, t, vals, J), v)
    axis_b = R.matrix().T @ b_t / np.linalg.norm(b_t)
    np.testing.assert_allclose(H[0][:, :3] @ axis_b, 0.0, atol=1e-18)
    assert np.linalg.matrix_rank(H[0][:, :3] / np.linalg.norm(b_t)) == 2


def test_gauss_markov_velocity_factor() -> None:
    f = fac.make_gauss_markov_velocity_factor(1, 2, 1.0, 10.0, 600.0)
    phi = math.exp(-1.0 / 600.0)
    v = gtsam.Values()
    v.insert(1, np.array([10.0, -4.0, 5.0]))
    v.insert(2, np.array([10.0 * phi, -4.0 * phi, -3.0]))
    np.testing.assert_allclose(np.asarray(f.unwhitenedError(v)), 0.0, atol=1e-12)
    # whitened sigma: 10 sqrt(1 - phi^2) (stationary Gauss-Markov)
    H = _analytic(f, lambda t, vals, J: fac.gauss_markov_velocity_error(phi, t, vals, J), v)

    def fn(vals: gtsam.Values) -> np.ndarray:
        return np.asarray(f.unwhitenedError(vals))

    np.testing.assert_allclose(H[0], _numerical_jacobian(fn, v, 1, 3, pose_keys=()),
                               atol=1e-8)
    np.testing.assert_allclose(H[1], _numerical_jacobian(fn, v, 2, 3, pose_keys=()),
                               atol=1e-8)


def test_robust_noise_models() -> None:
    assert isinstance(fac.make_noise(1.0, "huber"), gtsam.noiseModel.Robust)
    assert isinstance(fac.make_noise(1.0, "cauchy"), gtsam.noiseModel.Robust)
    assert isinstance(fac.make_noise(np.ones(3)), gtsam.noiseModel.Diagonal)
    with pytest.raises(ValueError):
        fac.make_noise(1.0, "tukey")  # type: ignore[arg-type]


# --- magnetometer averaging and adaptive scale -----------------------------------------------
def _frame(dtheta: list, mags_ut: list) -> TelemetryFrame:
    n = len(dtheta)
    return TelemetryFrame(schema_version=SCHEMA_VERSION, station_id="S", sonde_id="X", seq=1,
                          t_ns=10**18, station=Station(lat_deg=32.0, lon_deg=118.8, h_m=0.0),
                          imu=ImuBlock(dt_s=0.1, dtheta_b_rad=dtheta,
                                       dv_b_mps=[(0.0, 0.0, 0.98)] * n),
                          mag_b_ut=mags_ut, p_pa=1e5, temp_k=288.0)


def test_mean_magnetometer_derotates_samples() -> None:
    # body spins about z at 0.3 rad/s: sample j is C_{b_j t} b; averaging after
    # de-rotation gives exactly C_{b_end t} b, and a hard iron h appears as M h
    b_t = np.array([5.0, 30.0, -35.0])  # uT
    hi = np.array([1.0, -0.5, 0.2])
    w = np.array([0.0, 0.0, 0.3 * 0.1])
    C = [gtsam.Rot3.Expmap(w * (j + 1)).matrix() for j in range(10)]  # C_{t b_j}
    mags = [tuple((Cj.T @ b_t + hi).tolist()) for Cj in C]
    m, M, n = mean_magnetometer(_frame([tuple(w)] * 10, mags))
    assert n == 10
    expected = C[-1].T @ b_t + M @ hi
    np.testing.assert_allclose(m * 1e6, expected, atol=1e-9)
    M_ref = np.mean([C[-1].T @ Cj for Cj in C], axis=0)
    np.testing.assert_allclose(M, M_ref, atol=1e-12)
    m1, M1, n1 = mean_magnetometer(_frame([tuple(w)], mags[-1:]))
    assert n1 == 1 and np.allclose(M1, np.eye(3))
    np.testing.assert_allclose(m1 * 1e6, mags[-1], atol=1e-12)


def test_adaptive_noise_scale() -> None:
    rng = np.random.default_rng(3)
    a = AdaptiveNoise(window=2000, min_samples=30, bounds=(0.5, 5.0))
    assert a.scale == 1.0
    a.add(rng.normal(0.0, 2.0, 2000))
    assert a.scale == pytest.approx(2.0, rel=0.08)
    b = AdaptiveNoise(window=100, min_samples=10, bounds=(0.5, 5.0))
    b.add(np.full(100, 100.0))
    assert b.scale == 5.0
    b.add(np.full(100, 0.0))
    assert b.scale == 0.5


def test_fast_gravity_matches_earth_module() -> None:
    from inswind.estimators.fgo import FactorGraphConfig, GraphBuilder

    b = GraphBuilder(FactorGraphConfig(calibration="none"))
    b.origin = ORIGIN
    rng = np.random.default_rng(2)
    for p in rng.uniform([-3e5, -3e5, -100.0], [3e5, 3e5, 4e4], size=(100, 3)):
        np.testing.assert_allclose(b.gravity_t(p), earth.gravity_t(p, LAT0, LON0, 0.0),
                                   atol=1e-10)
    # 100 km east the tangent-plane gravity tilts by d/R towards the origin (0.9 deg)
    g = b.gravity_t(np.array([100e3, 0.0, 0.0]))
    assert math.degrees(math.atan2(-g[0], -g[2])) == pytest.approx(
        math.degrees(100e3 / earth.radii_of_curvature(LAT0)[1]), rel=1e-2)


@pytest.mark.parametrize("robust", [None, "huber", "cauchy"])
@pytest.mark.parametrize("constants", ["both", "hard_iron", "field_error", "none"])
def test_magnetometer_block_equals_gtsam_linearisation(robust, constants) -> None:
    """The vectorised block (``estimators/fgo/mag_block.py``) against GTSAM's own
    linearisation and error of the same custom factors, far from their minimum (the
    robust kernels' outer branches active): whitened Jacobian, right-hand side, error,
    unwhitened residuals."""
    from inswind.estimators.fgo.mag_block import MagnetometerBlock, MagnetometerParams, SplitGraph

    rng = np.random.default_rng(2)
    hi_key = 900 if constants in ("both", "hard_iron") else None
    fe_key = 901 if constants in ("both", "field_error") else None
    v = gtsam.Values()
    if hi_key is not None:
        v.insert(hi_key, rng.normal(0.0, 1e-6, 3))
    if fe_key is not None:
        v.insert(fe_key, rng.normal(0.0, 1e-7, 3))
    g = gtsam.NonlinearFactorGraph()
    params = []
    for k in range(40):
        v.insert(k, gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0.0, 1.0, 3)),
                                rng.normal(0.0, 100.0, 3)))
        m_b, b_t = rng.normal(0.0, 3e-5, 3), rng.normal(0.0, 3e-5, 3)
        M = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
        sigma = 1e-6 * (1.0 + rng.random())
        g.add(fac.make_magnetometer_factor(k, m_b, b_t, sigma, hard_iron_key=hi_key, M_hi=M,
                                           field_error_key=fe_key, robust=robust))
        params.append(MagnetometerParams(k, m_b, b_t, sigma, M, hi_key, fe_key, robust))
    split = SplitGraph(gtsam.NonlinearFactorGraph(), MagnetometerBlock(params))
    assert split.error(v) == pytest.approx(g.error(v), rel=1e-12)
    e_gtsam = np.array([np.asarray(g.at(i).unwhitenedError(v)) for i in range(g.size())])
    np.testing.assert_allclose(split.block.residuals(v), e_gtsam, rtol=1e-12, atol=1e-20)
    assert g.error(v) > 100.0  # far from the minimum: a real comparison
    A1, b1 = g.linearize(v).jacobian()
    A2, b2 = split.linearize(v).jacobian()
    np.testing.assert_allclose(A2, A1, rtol=0, atol=1e-12 * np.abs(A1).max())
    np.testing.assert_allclose(b2, b1, rtol=0, atol=1e-12 * np.abs(b1).max())
    with pytest.raises(ValueError):
        MagnetometerBlock([])


@pytest.mark.parametrize("with_prev", [True, False])
def test_bias_evolution_factor_against_closed_form_and_numerical_derivatives(with_prev) -> None:
    """``make_bias_evolution_factor``: the error ``B_k - B_{k-1} - [K_a df; K_g dw]``
    (whitened by the sigmas, the axis-error variable divided by its prior sigma) computed
    by hand, and its Jacobians against central finite differences of that error."""
    rng = np.random.default_rng(3)
    kb0, kb1, kk = (int(gtsam.symbol("b", 0)), int(gtsam.symbol("b", 1)),
                    int(gtsam.symbol("g", 0)))
    acc_idx, gyro_idx = np.array([0, 4, 8, 1]), np.array([0, 4, 8, 5, 7])
    df, dw = np.array([0.3, -0.2, 1.1]), np.array([0.01, -0.02, 0.3])
    sig = np.array([1e-3, 2e-3, 1e-3, 1e-6, 2e-6, 3e-6])
    scale = rng.uniform(1e-4, 1e-2, acc_idx.size + gyro_idx.size)
    f = fac.make_bias_evolution_factor(kb0 if with_prev else None, kb1, df, dw, sig, kk,
                                       acc_idx, gyro_idx, scale)

    def error(b0: np.ndarray, b1: np.ndarray, k: np.ndarray) -> np.ndarray:
        K = k * scale
        Ka, Kg = np.zeros(9), np.zeros(9)
        Ka[acc_idx], Kg[gyro_idx] = K[:acc_idx.size], K[acc_idx.size:]
        e = b1 - (b0 if with_prev else 0.0)
        e = e - np.concatenate([Ka.reshape(3, 3) @ df, Kg.reshape(3, 3) @ dw])
        return e / sig

    x = {kb0: rng.normal(0, 1e-3, 6), kb1: rng.normal(0, 1e-3, 6),
         kk: rng.normal(0, 1.0, acc_idx.size + gyro_idx.size)}
    v = gtsam.Values()
    for key, val in x.items():
        if key == kk:
            v.insert(key, val)
        elif with_prev or key == kb1:
            v.insert(key, gtsam.imuBias.ConstantBias(val[:3], val[3:]))
    e = error(x[kb0], x[kb1], x[kk])
    assert f.error(v) == pytest.approx(0.5 * float(e @ e), rel=1e-10)
    A, b = f.linearize(v).jacobian()
    np.testing.assert_allclose(-b, e, rtol=1e-9, atol=1e-9)  # A dx - b, b = -e at v
    keys = [int(k) for k in f.keys()]
    c = 0
    for key in keys:
        n = x[key].size
        J = np.zeros((6, n))
        for j in range(n):
            d = np.zeros(n)
            d[j] = 1e-7 if key == kk else 1e-9
            xp, xm = dict(x), dict(x)
            xp[key], xm[key] = x[key] + d, x[key] - d
            J[:, j] = (error(xp[kb0], xp[kb1], xp[kk]) - error(xm[kb0], xm[kb1], xm[kk])) / (
                2 * d[j])
        np.testing.assert_allclose(A[:, c:c + n], J, rtol=1e-6, atol=1e-6 * np.abs(J).max())
        c += n


def test_bias_evolution_without_axis_errors_is_the_bias_random_walk() -> None:
    """No axis-error key: the plain ``BetweenFactorConstantBias`` / prior."""
    f = fac.make_bias_evolution_factor(1, 2, np.ones(3), np.ones(3), np.ones(6), None,
                                       np.array([], dtype=int), np.array([], dtype=int))
    assert isinstance(f, gtsam.BetweenFactorConstantBias)
    p = fac.make_bias_evolution_factor(None, 2, np.ones(3), np.ones(3), np.ones(6), None,
                                       np.array([], dtype=int), np.array([], dtype=int))
    assert isinstance(p, gtsam.PriorFactorConstantBias)


def test_axis_error_jacobian_is_the_matrix_product() -> None:
    x = np.array([0.2, -1.0, 9.8])
    K = np.arange(9.0).reshape(3, 3) * 1e-3
    idx = np.arange(9)
    np.testing.assert_allclose(fac.axis_error_jacobian(x, idx) @ K.reshape(9), K @ x)
