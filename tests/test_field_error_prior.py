"""The prior of the geomagnetic field-error variable per calibration.

Magnitude only (along the model field) where what the calibration leaves of the
magnetometer's scale-factor and misalignment errors at the field is below the model
field's uncertainty; 3-D otherwise. Independent numbers: the HMC5883L factory residuals
(0.2 % gain, 1 mrad non-orthogonality) give hypot(2e-3, 1e-3) x 50 uT = 111.8 nT; the
uncalibrated part (2 % gain tolerance, 0.2 % cross-axis) hypot(0.02, 0.002) x 50 uT =
1005 nT; WMM-level field uncertainty 150 nT.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from inswind.estimators.fgo import FIELD_ERROR_KEY, FactorGraphConfig, GraphBuilder, SensorNoise
from inswind.estimators.fgo.measurements import field_error_magnitude_only
from inswind.models import sensors


@pytest.mark.parametrize("cal, axis_nt, magnitude_only", [
    ("none", math.hypot(0.02, 0.002) * 50e3, False),
    ("factory", math.hypot(2e-3, 1e-3) * 50e3, True),
    ("ground_calibrated", 0.0, True),
])
def test_rule_follows_the_residual_axis_error(cal: str, axis_nt: float,
                                              magnitude_only: bool) -> None:
    nav = sensors.PRESETS["navigation"]
    noise = SensorNoise.from_suite(nav, cal)  # type: ignore[arg-type]
    assert noise.mag_axis_error_t * 1e9 == pytest.approx(axis_nt, rel=1e-9, abs=1e-9)
    cfg = FactorGraphConfig(calibration=cal, sensor_suite="navigation")  # type: ignore[arg-type]
    assert cfg.noise.field_model_sigma_t == pytest.approx(150e-9)
    assert field_error_magnitude_only(cfg, noise) is magnitude_only


def _field_error_prior_cov(cal: str) -> tuple[np.ndarray, np.ndarray]:
    """The covariance of the prior the builder puts on ``FIELD_ERROR_KEY`` on the first
    keyframe of a short simulated flight, and the model field at the origin."""
    from inswind.scenarios.simulate import simulate_scenario

    flight = simulate_scenario("table2_30mps_090", 1, sensor_preset="navigation",
                               calibration=cal, duration_s=20.0)
    b = GraphBuilder(FactorGraphConfig(calibration=cal, sensor_suite="navigation",  # type: ignore[arg-type]
                                       mode="batch"))
    for frame in flight.frames:
        inc = b.push(frame)
        if inc is None:
            continue
        for i in range(inc.factors.size()):
            f = inc.factors.at(i)
            if isinstance(f, gtsam.PriorFactorVector) and FIELD_ERROR_KEY in f.keys():
                assert b.field is not None
                return f.noiseModel().covariance(), np.asarray(b.field.b_t(np.zeros(3)))
    raise AssertionError("no field-error prior")


@pytest.mark.parametrize("cal", ["factory", "ground_calibrated", "none"])
def test_builder_prior(cal: str) -> None:
    """150 nT along the launch-site field; across it 1.5 nT (magnitude only) or 150 nT.
    A covariance of entries ~1e-14 T^2 must stay a full Gaussian: GTSAM's default
    ``smart`` test of the off-diagonal entries (absolute 1e-9) would reduce it to its
    diagonal, an axis-aligned prior."""
    cov, b_t = _field_error_prior_cov(cal)
    u = b_t / np.linalg.norm(b_t)
    along = math.sqrt(float(u @ cov @ u))
    across = math.sqrt(float(np.trace(cov) - u @ cov @ u) / 2.0)
    assert along == pytest.approx(150e-9, rel=1e-3)
    assert across == pytest.approx(150e-9 if cal == "none" else 1.5e-9, rel=2e-2)
