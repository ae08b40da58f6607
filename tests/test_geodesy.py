"""Plain-float geodesy (inswind.models.geodesy) against the vectorised WGS-84 model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from inswind.models import earth, geodesy

LAT0, LON0, H0 = math.radians(52.2), math.radians(14.1), 120.0
C_ET = np.asarray(earth.C_en(LAT0, LON0))


def test_C_tn_scalar_matches_earth() -> None:
    rng = np.random.default_rng(4)
    for lat, lon in rng.uniform([-1.4, -3.1], [1.4, 3.1], size=(50, 2)):
        np.testing.assert_allclose(geodesy.C_tn_scalar(C_ET, lat, lon),
                                   earth.C_tn(lat, lon, LAT0, LON0), atol=1e-14)
    # at the origin n = t
    np.testing.assert_allclose(geodesy.C_tn_scalar(C_ET, LAT0, LON0), np.eye(3), atol=1e-15)
    np.testing.assert_allclose(geodesy.en_rows(C_ET, LAT0, LON0), np.eye(3)[:2], atol=1e-15)


def test_normal_gravity_scalar_published_and_matches_earth() -> None:
    # TR8350.2 Table 3.4: gamma_e, gamma_p on the ellipsoid
    assert geodesy.normal_gravity_scalar(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert geodesy.normal_gravity_scalar(0.5 * math.pi, 0.0) == pytest.approx(9.8321849378,
                                                                              abs=1e-9)
    for lat, h in ((0.3, 0.0), (0.9, 15e3), (-1.2, 35e3)):
        assert abs(geodesy.normal_gravity_scalar(lat, h)
                   - float(earth.normal_gravity(lat, h))) < 1e-12


def test_gravity_t_scalar_matches_earth() -> None:
    rng = np.random.default_rng(5)
    for p in rng.uniform([-3e5, -3e5, -100.0], [3e5, 3e5, 4e4], size=(30, 3)):
        lat, lon, h = earth.geodetic_from_tangent(p, LAT0, LON0, H0)
        np.testing.assert_allclose(geodesy.gravity_t_scalar(C_ET, float(lat), float(lon),
                                                            float(h)),
                                   earth.gravity_t(p, LAT0, LON0, H0), atol=1e-10)

