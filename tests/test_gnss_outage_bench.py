"""The pooling and ratio arithmetic of benchmarks/gnss_outage.py against hand-computed numbers."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from benchmark_scripts import load_benchmark  # noqa: E402


def _bench():
    return load_benchmark("gnss_outage")


# flight A: errors (3, 4) -> 5 m/s and (0, 0) -> 0; flight B: (0, 1) -> 1 and (6, 8) -> 10
FLIGHT_A = dict(err_u=[3.0, 0.0], err_v=[4.0, 0.0], sigma_u=[1.0, 1.0],
                sigma_v=[1.0, 1.0], quality=["good", "unusable"], bound=[1.0, 3.0])
FLIGHT_B = dict(err_u=[0.0, 6.0], err_v=[1.0, 8.0], sigma_u=[2.0, math.nan],
                sigma_v=[2.0, math.nan], quality=["uncertain", "good"], bound=[1.0, 1.0])


def test_summarize_pools_two_flights_as_computed_by_hand():
    s = _bench().summarize([FLIGHT_A, FLIGHT_B])
    assert s["flights"] == 2 and s["layers"] == 4
    # per-flight mean vector errors 2.5 and 5.5: mean 4, sd (ddof 1) sqrt(4.5)
    assert s["mean"] == pytest.approx(4.0)
    assert s["sd"] == pytest.approx(math.sqrt(4.5))
    assert s["max"] == pytest.approx(10.0)
    # vector sigmas sqrt(2), sqrt(2), sqrt(8); the layer without sigma is left out
    assert s["sigma"] == pytest.approx((2 * math.sqrt(2.0) + math.sqrt(8.0)) / 3)
    assert s["usable"] == pytest.approx(0.75)
    assert s["below1"] == pytest.approx(0.25)  # only the 0 m/s layer (1 m/s is not below)
    # NEES 25, 0, 0.25, none: covered 2 of 4 (no sigma counts as not covered)
    assert s["coverage"] == pytest.approx(0.5)
    assert s["nees"] == pytest.approx((25.0 + 0.0 + 0.25) / 3)
    # component RMS: sqrt(mean((eu^2 + ev^2) / 2)) = sqrt((25 + 0 + 1 + 100) / 8)
    assert s["rms_err"] == pytest.approx(math.sqrt(126.0 / 8.0))
    assert s["rms_bound"] == pytest.approx(math.sqrt((1 + 9 + 1 + 1) / 4.0))
    assert s["ratio"] == pytest.approx(math.sqrt(126.0 / 8.0) / math.sqrt(3.0))


def test_summarize_one_flight_has_no_spread_and_empty_flights_are_skipped():
    empty = {k: [] for k in FLIGHT_A}
    s = _bench().summarize([FLIGHT_A, empty])
    assert s["flights"] == 1 and s["layers"] == 2
    assert s["mean"] == pytest.approx(2.5)
    assert math.isnan(s["sd"])
    assert _bench().summarize([empty]) == {"flights": 0.0, "layers": 0.0}


def test_no_fix_intervals_run_from_first_bad_frame_to_next_good_one_after_release():
    t = np.arange(-3.0, 8.0)  # s after release, 1 Hz
    ok = np.array([0, 0, 1, 1, 1, 0, 0, 1, 1, 0, 0], dtype=bool)  # t = -3,-2 | 2,3 | 6,7
    got = _bench().no_fix_intervals_s(t, ok)
    assert got == [(2.0, 4.0), (6.0, 8.0)]  # the pre-release run ends before release
    ok2 = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1], dtype=bool)  # bad -3..0: ends at 1
    assert _bench().no_fix_intervals_s(t, ok2) == [(0.0, 1.0)]


def test_records_of_another_scenario_or_start_are_their_own_rows(tmp_path):
    """``--scenario`` / ``--jam-start``: a record without them is the default case
    (``gnss_clean`` from 600 s); the same outage, preset, calibration and seed flown in
    another scenario from another start is a separate record and table row, labelled."""
    b = _bench()
    layers = dict(FLIGHT_A, t_mid_s=[1.0, 2.0])
    base = dict(outage_s=600.0, preset="tactical", calibration="factory", seed=1,
                modes={"batch": dict(layers=layers, fix_layers=layers)})
    jet = dict(base, scenario="gnss_jam_20min_jet", jam_start_s=1920.0)
    p = tmp_path / "r.jsonl"
    import json
    p.write_text(json.dumps(base) + "\n" + json.dumps(jet) + "\n")
    done = b._done(p)
    assert set(done) == {(600.0, "tactical", "factory", 1, "gnss_clean", 600.0),
                         (600.0, "tactical", "factory", 1, "gnss_jam_20min_jet", 1920.0)}
    rows = b.table(done.values(), markdown=True).splitlines()[2:]
    assert len(rows) == 2
    assert rows[0].startswith("| 10 | tactical")
    assert rows[1].startswith("| 10 (gnss_jam_20min_jet, from 1920 s) | tactical")
