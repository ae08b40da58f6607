"""The batch factor graph through a GNSS outage: its solve reaches the optimum.

Bridging an outage from the live smoother's estimates moves the outage's horizontal
positions by hundreds of metres while the attitudes move by mrad. Applied along GTSAM's
``Pose3.Expmap`` such a step adds ``R (w x v) / 2`` to each translation, which differs
from keyframe to keyframe by far more than the IMU factors allow; the solver then damps
every step short and stops with metres per second of error left along the outage's
weakly observed direction (docs/aided.md, "Consumer parts through an outage:
consistency"). The solver applies its steps with the decoupled retraction
``(R Exp(w), t + R v)`` (:func:`~inswind.estimators.fgo.solver.levenberg_marquardt.
decoupled_pose_step`).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, V
from inswind.estimators.fgo.solver.levenberg_marquardt import (
    LevenbergMarquardt,
    decoupled_pose_step,
    keyframe_dissection_ordering,
)
from inswind.scenarios.simulate import simulate_scenario


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """exp([w x]) by Rodrigues' formula (independent of GTSAM)."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3) + _skew(w)
    K = _skew(w / th)
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * K @ K


@pytest.mark.parametrize("w_scale", [1e-9, 1e-5, 1e-3, 0.3, 2.0])
def test_decoupled_step_retracts_to_rotation_and_plain_translation(w_scale: float) -> None:
    """``Pose3.retract`` of the rewritten step is ``(R exp([w x]), t + R v)``: the rotation
    by Rodrigues' formula, the translation moved by the step's own ``v`` in the pose's
    frame, for rotations from 1e-9 to 2 rad (the series branch and the closed form)."""
    rng = np.random.default_rng(3)
    xi = np.concatenate([rng.normal(size=(6, 3)) * w_scale, rng.normal(size=(6, 3)) * 400.0],
                        axis=1)
    fixed = decoupled_pose_step(xi)
    np.testing.assert_array_equal(fixed[:, :3], xi[:, :3])
    for i in range(xi.shape[0]):
        R = _rodrigues(rng.normal(size=3))
        t = rng.normal(size=3) * 1e4
        q = gtsam.Pose3(gtsam.Rot3(R), t).retract(fixed[i])
        np.testing.assert_allclose(q.rotation().matrix(), R @ _rodrigues(xi[i, :3]),
                                   atol=1e-12)
        np.testing.assert_allclose(q.translation(), t + R @ xi[i, 3:], rtol=0, atol=1e-8)


def test_large_step_lands_where_the_linear_model_says() -> None:
    """One pose, a position fix 2 km from it and a rotation prior 0.2 rad from it: the
    position residual is linear in the translation, so one undamped step lands on the
    fix. With the decoupled retraction the solver's first iteration does (to 1 mm); the
    same step along ``Pose3.Expmap`` misses by about ``|w| |v| / 2`` = 200 m."""
    key = gtsam.symbol("x", 0)
    R0 = gtsam.Rot3()
    w_true = np.array([0.0, 0.0, 0.2])
    fix = np.array([2000.0, 0.0, 0.0])
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.GPSFactor(key, fix, gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    # rotation prior (translation free): sigma 1e-4 rad, 1e7 m
    graph.add(gtsam.PriorFactorPose3(
        key, gtsam.Pose3(gtsam.Rot3.Expmap(w_true), np.zeros(3)),
        gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-4] * 3 + [1e7] * 3))))
    start = gtsam.Values()
    start.insert(key, gtsam.Pose3(R0, np.zeros(3)))
    lm = LevenbergMarquardt(graph, lambda_initial=1e-12, lambda_min=1e-12)
    out, info = lm.run(start, 1)
    np.testing.assert_allclose(out.atPose3(key).translation(), fix, atol=1e-3)
    np.testing.assert_allclose(gtsam.Rot3.Logmap(out.atPose3(key).rotation()), w_true,
                               atol=1e-6)
    assert info["error"] < 1e-6
    # the raw step along Expmap, for comparison
    delta = graph.linearize(start).optimize()
    miss = np.linalg.norm(start.retract(delta).atPose3(key).translation() - fix)
    assert 150.0 < miss < 250.0


def test_batch_outage_solution_is_the_optimum() -> None:
    """Consumer parts, factory calibration, a 3-minute GNSS outage in a short flight: the
    batch solution is a stationary point of its own graph. The same solver continued
    from it (gravity and the position-dependent factors re-evaluated there, five more
    near-Gauss-Newton iterations) lowers the cost by under 1 (0.5 chi^2) and moves no
    outage keyframe velocity by more than 0.1 m/s, against a stated keyframe sigma of
    0.2-0.4 m/s inside this outage."""
    jam = (200.0, 380.0)
    fl = simulate_scenario("gnss_clean", 1, duration_s=480.0, sensor_preset="consumer",
                           calibration="factory", gnss_jam=(jam,))
    est = FactorGraphEstimator(FactorGraphConfig(sensor_suite="consumer",
                                                 calibration="factory", mode="batch"))
    for frame in fl.frames:
        est.push(frame)
    est.finish()
    eng = est._engine  # noqa: SLF001 (the solver's own system)
    sol = eng.result
    launch = est.builder.launch_t_ns
    assert sol is not None and launch is not None
    eng._refresh(sol)  # noqa: SLF001
    system = eng._split_graph()  # noqa: SLF001
    cost0 = float(system.error(sol))
    lm = LevenbergMarquardt(system, ordering=keyframe_dissection_ordering(
        [int(k) for k in sol.keys()]), rel_tol=1e-9, abs_tol=1e-9, lambda_initial=1e-7)
    more, _ = lm.run(sol, 5)
    outage = [kf for kf in eng.kfs if jam[0] <= (kf.t_ns - launch) / 1e9 <= jam[1]]
    assert len(outage) > 150
    dv = max(float(np.abs(more.atVector(V(kf.index)) - sol.atVector(V(kf.index)))[:2].max())
             for kf in outage)
    assert dv < 0.1, dv
    assert cost0 - float(system.error(more)) < 1.0
