"""Growing-window initialisation of the batch factor graph (``batch_stage_s``,
``_Batch._grow``): stage boundaries, the re-initialisation of a stage's new keyframes, and
the two-candidate solve end to end on a short simulated flight (tactical parts,
``factory``), which keeps the candidate of lower graph cost."""

from __future__ import annotations

import functools

import gtsam
import numpy as np
import pytest

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator

NS = 1_000_000_000
STAGE_S = 100.0


@functools.lru_cache(maxsize=1)
def _flight():
    from inswind.scenarios.simulate import simulate_scenario

    return simulate_scenario("table2_30mps_090", 1, sensor_preset="tactical",
                             calibration="factory", duration_s=420.0)


def _pushed(**over) -> FactorGraphEstimator:
    est = FactorGraphEstimator(FactorGraphConfig(sensor_suite="tactical",
                                                 calibration="factory", mode="batch",
                                                 **over))
    for f in _flight().frames:
        est.push(f)
    return est


def test_stage_ends_every_stage_length_after_launch() -> None:
    est = _pushed(batch_stage_s=STAGE_S)
    eng = est._engine  # noqa: SLF001
    eng.b.flush_pending()
    launch = eng.b.launch_t_ns
    assert launch is not None
    ends = eng._stage_ends()  # noqa: SLF001
    assert len(ends) >= 2
    assert ends == sorted(set(ends)) and ends[-1] < len(eng.kfs) - 1
    for j, n in enumerate(ends, start=1):
        # the stage's last keyframe is within its stage, the next one beyond it
        assert eng.kfs[n].t_ns <= launch + j * STAGE_S * NS < eng.kfs[n + 1].t_ns


def test_predicted_keyframes_satisfy_their_imu_factors() -> None:
    """``batch_stage_init="predict"`` chains the IMU factors' preintegrated increments
    from the solved keyframe: at the re-initialised values each of those factors' error is
    zero (the prediction is the factor's own measurement model), and the bias changes of
    the initial values are kept."""
    est = _pushed(batch_stage_s=STAGE_S)
    eng = est._engine  # noqa: SLF001
    init = gtsam.Values(eng.values)
    vals = gtsam.Values(eng.values)
    n = eng._stage_ends()[0]  # noqa: SLF001
    m = min(n + 40, len(eng.kfs) - 1)
    kn = eng.kfs[n]
    # move the anchor keyframe: the re-initialised keyframes must follow it
    vals.update(kn.v, vals.atVector(kn.v) + np.array([3.0, -2.0, 0.5]))
    vals.update(kn.b, gtsam.imuBias.ConstantBias(np.full(3, 1e-3), np.full(3, 1e-5)))
    eng._reinit(vals, init, n, m)  # noqa: SLF001
    for kf in eng.kfs[n + 1:m + 1]:
        f = eng.imu[kf.index][0]
        assert f.error(vals) < 1e-9
        db = vals.atConstantBias(kf.b).vector() - init.atConstantBias(kf.b).vector()
        np.testing.assert_allclose(db, np.r_[np.full(3, 1e-3), np.full(3, 1e-5)]
                                   - init.atConstantBias(kn.b).vector(), atol=1e-15)
    # beyond m nothing changed
    if m + 1 < len(eng.kfs):
        k = eng.kfs[m + 1]
        np.testing.assert_array_equal(vals.atVector(k.v), init.atVector(k.v))


@pytest.mark.parametrize("stage_s", [None, STAGE_S])
def test_staged_solve_runs_to_layers(stage_s) -> None:
    est = _pushed(batch_stage_s=stage_s)
    prof = est.finish()
    d = est._engine.diagnostics()  # noqa: SLF001
    assert len(prof.layers) >= 5
    assert all(np.isfinite([lw.u_mps, lw.v_mps, lw.sigma_u_mps]).all() for lw in prof.layers)
    if stage_s is None:
        assert "batch_stages" not in d and "batch_chosen" not in d
    else:
        assert d["batch_stages"] >= 2 and d["batch_stage_iterations"] > 0
        # the candidate kept is the one of lower graph cost
        costs = {"single": d["batch_cost_single"], "staged": d["batch_cost_staged"]}
        assert all(np.isfinite(list(costs.values())))
        assert costs[d["batch_chosen"]] == min(costs.values())
