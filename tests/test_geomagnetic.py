"""WMM2025 wrapper against NOAA's published test values and a Nanjing ballpark."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from inswind import InswindError
from inswind.models import earth
from inswind.models import geomagnetic as gm

DEG = math.pi / 180.0

# NOAA WMM2025_TEST_VALUES.txt ([WMM2025] report): decimal year, height above the
# ellipsoid (km), geodetic lat, lon (deg), D, I (deg, 2 decimals), X, Y, Z, F (nT).
WMM2025_TEST_VALUES = [
    (2025.0, 28, 89, -121, -99.77, 88.47, -255.388723, -1482.460628, 56194.288771, 56214.419888),
    (2025.0, 65, 43, 93, 0.50, 64.10, 24299.852822, 210.517066, 50037.923998, 55626.621348),
    (2025.0, 51, -33, 109, -5.49, -67.50, 21737.778822, -2090.274098, -52710.00392, 57054.752538),
    (2025.5, 6, -36, -137, 20.28, -52.11, 23781.930678, 8786.698927, -32577.518648, 41280.516301),
    (2025.5, 8, -66, 17, -33.14, -59.55, 15201.438652, -9925.501123, -30881.123197, 35822.382382),
    (2026.0, 74, -57, 3, -22.51, -58.65, 13268.119649, -5498.179626, -23576.062921, 27606.226129),
    (2026.0, 62, -14, 99, -1.43, -44.70, 33437.82863, -835.919473, -33100.922253, 47058.03012),
    (2026.5, 14, 0, 80, -3.10, -17.15, 39431.415992, -2133.456168, -12188.838466, 41327.424134),
    (2027.0, 37, -66, -5, -17.22, -59.04, 16390.771268, -5079.626554, -28608.243575, 33360.029814),
    (2027.5, 73, -72, 95, -102.64, -76.49, -2912.418045, -12984.118939, -55399.217725,
     56974.931751),
]


@pytest.mark.parametrize(("year", "h_km", "lat", "lon", "d", "i", "x", "y", "z", "f"),
                         WMM2025_TEST_VALUES)
def test_noaa_wmm2025_test_values(year: float, h_km: float, lat: float, lon: float, d: float,
                                  i: float, x: float, y: float, z: float, f: float) -> None:
    fld = gm.geomagnetic_field(lat * DEG, lon * DEG, h_km * 1000.0, year)
    assert math.degrees(fld.declination_rad) == pytest.approx(d, abs=0.006)
    assert math.degrees(fld.inclination_rad) == pytest.approx(i, abs=0.006)
    # ENU: [east, north, up] = [Y, X, -Z] nT.
    np.testing.assert_allclose(fld.b_n_t * 1e9, [y, x, -z], atol=0.05)
    assert fld.intensity_t * 1e9 == pytest.approx(f, abs=0.05)


def test_nanjing_ballpark_and_vector_consistency() -> None:
    # Nanjing 32.0 N 118.8 E, surface, 2026.9. NOAA calculator ballpark: D ~ -6.2 deg,
    # I ~ 49 deg, F ~ 50 uT.
    fld = gm.geomagnetic_field(32.0 * DEG, 118.8 * DEG, 0.0, 2026.9)
    assert math.degrees(fld.declination_rad) == pytest.approx(-6.2, abs=0.5)
    assert math.degrees(fld.inclination_rad) == pytest.approx(49.0, abs=0.5)
    assert fld.intensity_t == pytest.approx(50e-6, abs=1e-6)
    b = fld.b_n_t
    D, inc, F = fld.declination_rad, fld.inclination_rad, fld.intensity_t
    np.testing.assert_allclose(
        b, F * np.array([math.cos(inc) * math.sin(D), math.cos(inc) * math.cos(D), -math.sin(inc)]),
        rtol=1e-12, atol=1e-18)
    assert b[2] < 0.0  # points down in the northern hemisphere
    with pytest.raises(ValueError):
        fld.b_n_t[0] = 1.0  # frozen result, read-only array


def test_validity_span() -> None:
    with pytest.raises(gm.GeomagModelRangeError) as exc:
        gm.geomagnetic_field(0.5, 2.0, 0.0, 2024.99)
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, InswindError)
    assert "2025.0-2030.0" in str(exc.value)
    with pytest.raises(ValueError):
        gm.geomagnetic_field(0.5, 2.0, 0.0, 2030.01)
    gm.geomagnetic_field(0.5, 2.0, 0.0, 2030.0)  # end point is valid


def test_longitude_wrapping() -> None:
    a = gm.geomagnetic_field(10 * DEG, 250 * DEG, 0.0, 2026.0).b_n_t
    b = gm.geomagnetic_field(10 * DEG, -110 * DEG, 0.0, 2026.0).b_n_t
    np.testing.assert_allclose(a, b, rtol=1e-12)


LAT0, LON0, H0 = 32.0 * DEG, 118.8 * DEG, 10.0


def test_field_t_at_origin_and_far_point() -> None:
    year = 2026.9
    b0 = gm.field_t([0.0, 0.0, 0.0], LAT0, LON0, H0, year)
    np.testing.assert_allclose(b0, gm.geomagnetic_field(LAT0, LON0, H0, year).b_n_t, atol=1e-15)
    # 100 km east and 30 km up: b_t is the local field rotated by C_tn, so its norm is
    # the local intensity, and its angle to the local up axis (expressed in t) is 90 + I.
    p_t = np.array([100e3, 0.0, 30e3])
    b_t = gm.field_t(p_t, LAT0, LON0, H0, year)
    lat, lon, h = earth.geodetic_from_tangent(p_t, LAT0, LON0, H0)
    fld = gm.geomagnetic_field(float(lat), float(lon), float(h), year)
    assert np.linalg.norm(b_t) == pytest.approx(fld.intensity_t, rel=1e-12)
    up_t = earth.C_tn(lat, lon, LAT0, LON0)[:, 2]
    ang = math.acos(float(b_t @ up_t) / np.linalg.norm(b_t))
    assert ang == pytest.approx(math.pi / 2 + fld.inclination_rad, abs=1e-9)
    # The rotation matters: local up is ~0.9 deg from t's z axis there.
    assert math.degrees(math.acos(up_t[2])) == pytest.approx(0.9, abs=0.05)
    # Batched input gives the same as one-by-one.
    both = gm.field_t(np.stack([np.zeros(3), p_t]), LAT0, LON0, H0, year)
    np.testing.assert_allclose(both, np.stack([b0, b_t]), rtol=1e-12)


def test_decimal_year_from_unix_ns() -> None:
    def ns(*args: int) -> int:
        return int(datetime(*args, tzinfo=UTC).timestamp()) * 1_000_000_000

    assert gm.decimal_year_from_unix_ns(ns(2025, 1, 1)) == 2025.0
    assert gm.decimal_year_from_unix_ns(ns(2025, 7, 2, 12)) == pytest.approx(2025.5, abs=1e-12)
    # 2028 is a leap year: 1 July 00:00 is day 182 of 366.
    assert gm.decimal_year_from_unix_ns(ns(2028, 7, 1)) == pytest.approx(2028 + 182 / 366,
                                                                        abs=1e-12)
    one_s_before = gm.decimal_year_from_unix_ns(ns(2027, 1, 1) - 1_000_000_000)
    assert one_s_before == pytest.approx(2027.0 - 1 / (365 * 86400), abs=1e-12)
    assert one_s_before < 2027.0


def test_model_instance_and_default_cache() -> None:
    m = gm.GeomagModel()
    assert m.model_name == "WMM-2025"
    assert gm.default_model() is gm.default_model()
    np.testing.assert_array_equal(m.field(0.5, 2.0, 1000.0, 2026.0).b_n_t,
                                  gm.geomagnetic_field(0.5, 2.0, 1000.0, 2026.0).b_n_t)


def test_interpolated_field_cache_matches_direct_wmm() -> None:
    # the factor graph's lattice interpolation against direct WMM evaluation: the bound
    # is far below any magnetometer's noise (models.field_cache.FieldCache: 0.05 nT measured)
    from inswind.estimators.fgo import factors as fac
    from inswind.models.field_cache import FieldCache

    lat0, lon0, year = 32.0 * DEG, 118.8 * DEG, 2026.9
    origin = fac.TangentOrigin.from_geodetic(lat0, lon0, 10.0)
    cache = FieldCache(origin, year)
    rng = np.random.default_rng(3)
    pts = rng.uniform([-150e3, -150e3, -50.0], [150e3, 150e3, 35e3], size=(40, 3))
    for p in pts:
        direct = gm.field_t(p, lat0, lon0, 10.0, year)
        assert np.abs(cache.b_t(p) - direct).max() < 0.1e-9  # 0.1 nT
    # on a lattice node the cache is the WMM value itself
    node = np.array([30e3, -20e3, 10000.0])  # a node of the 5 km lattice
    np.testing.assert_allclose(cache.b_t(node), gm.field_t(node, lat0, lon0, 10.0, year),
                               rtol=0, atol=1e-15)
    # continuity across a cell boundary (the nearest-node cache jumped there)
    a, b = cache.b_t(np.array([0.0, 0.0, 4999.999])), cache.b_t(np.array([0.0, 0.0, 5000.001]))
    assert np.abs(a - b).max() < 1e-12


def test_field_cache_far_from_the_site_is_direct_wmm_and_stays_bounded() -> None:
    from inswind.estimators.fgo import factors as fac
    from inswind.models.field_cache import FieldCache

    lat0, lon0, year = 52.2 * DEG, 14.1 * DEG, 2026.9
    origin = fac.TangentOrigin.from_geodetic(lat0, lon0, 150.0)
    cache = FieldCache(origin, year, max_nodes=64)
    # a diverged estimate 3000 km east: the field is evaluated there (no clamp)
    far = np.array([3000e3, 0.0, 20e3 - 3000e3**2 / (2 * 6.371e6)])
    np.testing.assert_allclose(cache.b_t(far), gm.field_t(far, lat0, lon0, 150.0, year),
                               rtol=0, atol=0.1e-9)
    # a diverging estimate walking away 2 km per keyframe for two hours: bounded memory,
    # and beyond 1000 km one direct evaluation per request
    for k in range(7200):
        cache.b_t(np.array([2000.0 * k, 500.0 * k, 10000.0]))
    assert len(cache) <= 64
    n0 = cache.evaluations
    for k in range(100):
        cache.b_t(np.array([2e6 + 7000.0 * k, 0.0, 10000.0]))
    assert cache.evaluations - n0 == 100
