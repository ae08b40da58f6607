"""The batch's refresh schedule (``BatchConfig.refresh_schedule``): how often gravity, the
model field and the pressure rows are re-made at the solution, and when it stops."""

from __future__ import annotations

import pytest
from test_fgo import synthetic_flight

from inswind.estimators.fgo import BatchConfig, FactorGraphConfig, FactorGraphEstimator


@pytest.fixture(scope="module")
def frames():  # type: ignore[no-untyped-def]
    return synthetic_flight(static_s=40, ascent_s=20)[0]


def _solve(frames, **batch) -> dict:  # type: ignore[no-untyped-def]
    est = FactorGraphEstimator(FactorGraphConfig(
        calibration="ground_calibrated", sensor_suite="navigation", mode="batch",
        batch=BatchConfig(**batch)))
    for f in frames:
        est.push(f)
    return dict(est.finish().diagnostics)


def test_converge_refreshes_while_positions_move_up_to_the_pass_limit(frames) -> None:  # type: ignore[no-untyped-def]
    """With ``refresh_min_shift_m`` = 0 every check finds the positions moved: the fixed
    schedule has two refresh points whatever ``refresh_passes`` allows, ``"converge"``
    refreshes until the limit and reports the factors as not settled (the last solve
    moved the positions again, by any amount, after they were made)."""
    fixed = _solve(frames, refresh_passes=4, refresh_min_shift_m=0.0)
    conv = _solve(frames, refresh_passes=4, refresh_min_shift_m=0.0,
                  refresh_schedule="converge")
    assert fixed["batch_refreshes"] == 2
    assert conv["batch_refreshes"] == 4
    assert conv["batch_refresh_settled"] == 0
    # one check per refresh and one after the last solve
    assert len(str(conv["batch_refresh_shifts_m"]).split()) == 5


def test_converge_stops_once_no_position_moved_past_the_threshold(frames) -> None:  # type: ignore[no-untyped-def]
    """The live estimates put the positions centimetres from the solution (the navigation
    grade with GNSS); with a 1 mm threshold the first check refreshes, the solve after it
    moves no position by 1 mm and the schedule stops well inside its pass limit with the
    solution's factors made within 1 mm of it."""
    d = _solve(frames, refresh_passes=10, refresh_min_shift_m=1e-3,
               refresh_schedule="converge")
    shifts = [float(x) for x in str(d["batch_refresh_shifts_m"]).split()]
    assert shifts[0] > 1e-3
    assert d["batch_refreshes"] == 1
    assert shifts[-1] < 1e-3
    assert d["batch_refresh_settled"] == 1


def test_refresh_schedule_is_checked() -> None:
    with pytest.raises(ValueError, match="refresh_schedule"):
        BatchConfig(refresh_schedule="always")  # type: ignore[arg-type]
