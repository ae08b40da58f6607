"""The batch-consistency diagnostic's level-frame field gradient
(``benchmarks/fgo_batch_nees.py --level-gradient``), against closed forms."""

from __future__ import annotations

import math
import sys

import numpy as np
from benchmark_scripts import BENCHMARKS, load_benchmark

from inswind.estimators.fgo.factors import TangentOrigin
from inswind.models.field_cache import FieldCache, field_gradient

sys.path.insert(0, str(BENCHMARKS))  # fgo_batch_nees imports fgo_bound_check
nees = load_benchmark("fgo_batch_nees")

LAT0, LON0 = math.radians(32.0), math.radians(118.8)
R_EARTH_M = 6.371e6


def _origin() -> TangentOrigin:
    return TangentOrigin.from_geodetic(LAT0, LON0, 10.0)


def test_field_fixed_in_the_local_level_has_no_level_gradient() -> None:
    # "launch_site": the launch-site field held constant in the local level, so its
    # gradient in the local level is zero; in t only the local level turns with position,
    # by dp / R: |d b_t / d p_east| lies between |b_h| / R (the turn about north) and
    # |b| / (R cos lat) (with the turn about up, tan(lat) dp / R)
    fc = FieldCache(_origin(), 2026.9, model="launch_site")
    p = np.array([20_000.0, -5_000.0, 8_000.0])
    level = nees._level_gradient(fc, p)
    full = field_gradient(fc, p)
    b = fc.b_t(np.zeros(3))
    b_h = math.hypot(b[0], b[1])
    assert np.max(np.abs(level)) < 1e-3 * np.max(np.abs(full))
    east = float(np.linalg.norm(full[:, 0]))
    assert 0.95 * b_h / R_EARTH_M < east < 1.05 * np.linalg.norm(b) / (R_EARTH_M * math.cos(LAT0))


def test_vertical_column_is_unchanged() -> None:
    # a vertical step does not turn the local level: both gradients agree there
    fc = FieldCache(_origin(), 2026.9)
    p = np.array([10_000.0, 3_000.0, 6_000.0])
    level, full = nees._level_gradient(fc, p), field_gradient(fc, p)
    np.testing.assert_allclose(level[:, 2], full[:, 2], rtol=0.0,
                               atol=0.02 * float(np.max(np.abs(full[:, 2]))))
