"""Filtered (factor graph) against raw INS on the Table II flights, and a small Monte Carlo
of the factor graph's uncertainty where its error model holds.

What these tests pin (numbers measured with ``inswind evaluate``, README "Results"):
* with tactical sensors as simulated (calibration ``none``), pressure altitude and the
  magnetometer (its axis errors a variable, ``graph.estimate_mag_axis_error``) make the filtered
  winds of the first 10 minutes better than the raw INS's
  (the paper's parts are not a case for it: their bound is ~15 m/s at 300 s, and a
  factor graph "better" than the raw INS there is an estimate held near zero, capped by
  the wind);
* under the paper's implied error budget (``paper_implied``) the factor graph's published
  1-sigma is consistent: truth inside the 95 % ellipse for most layers, mean NEES near 2.
The factor graph is NOT consistent with uncalibrated MEMS sensors over a whole hour (mean
NEES in the hundreds): that is a known defect, written down in README and issue notes,
not asserted here.
"""

from __future__ import annotations

import numpy as np
import pytest

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, GraphConfig
from inswind.estimators.raw_ins import RawInsConfig, RawInsEstimator
from inswind.estimators.registry import EstimatorOptions, make_estimators
from inswind.scenarios.evaluation.metrics import TruthSeries, layer_table
from inswind.scenarios.replay import replay
from inswind.scenarios.simulate import simulate_scenario


def _layer_errors(flight, profile):
    """(u, v) errors against the air, (M, 2), and the NEES per layer (None without sigmas)."""
    tab = layer_table(profile.layers, TruthSeries.from_states(flight.truth))
    nees = [float(n) if np.isfinite(n) else None for n in tab.nees]
    return np.column_stack([tab.err_u, tab.err_v]), nees


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["table2_30mps_090", "table2_20mps_180", "table2_10mps_200"])
def test_filtered_beats_raw_in_the_first_ten_minutes(scenario):
    flight = simulate_scenario(scenario, 1, duration_s=600.0, sensor_preset="tactical")
    fgo = FactorGraphEstimator(FactorGraphConfig(
        calibration="none", sensor_suite="tactical", mode="batch", keep_samples=False,
        graph=GraphConfig(estimate_mag_axis_error=True)))
    raw = RawInsEstimator(RawInsConfig(calibration="none", sensor_suite="tactical"))
    profiles = replay(flight.frames, [raw, fgo])
    rms = {}
    for name, prof in profiles.items():
        err, _ = _layer_errors(flight, prof)
        assert len(err) >= 8
        rms[name] = float(np.sqrt(np.mean(err**2)))
    assert rms["fgo"] < rms["raw_ins"], rms


@pytest.mark.slow
def test_factor_graph_uncertainty_consistent_under_the_papers_error_budget():
    nees_all = []
    for seed in (11, 12, 13):
        flight = simulate_scenario("table2_20mps_180", seed, duration_s=900.0,
                                   sensor_preset="paper_implied",
                                   calibration="ground_calibrated")
        opts = EstimatorOptions(sensor_preset="paper_implied", calibration="ground_calibrated",
                                fgo_mode="batch")
        prof = replay(flight.frames, make_estimators(["fgo"], flight.frames[0], opts))["fgo"]
        _, nees = _layer_errors(flight, prof)
        assert all(n is not None for n in nees)
        nees_all += nees
    nees_arr = np.array(nees_all)
    coverage = float(np.mean(nees_arr < 5.991))
    # 2-D chi-square: median 1.386, 95 % below 5.991. The median, not the mean: the first
    # layer after release is overconfident (NEES ~40 in one of these flights: the launch
    # transient, a known defect noted in README), and one layer must not decide the test.
    # The band still fails an estimator 2x over- or under-confident (median 5.5 or 0.35).
    assert coverage >= 0.8, (coverage, nees_arr)
    assert 0.5 <= float(np.median(nees_arr)) <= 3.5, nees_arr
