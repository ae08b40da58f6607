"""The batch's shortcuts give the reference path's numbers.

* The batch's initialiser (a fixed-lag smoother with ``publish=False``) reads the
  smoother's estimate of the new keyframe only, and the whole window's when keyframes
  leave it: its final estimates equal, bit for bit, those of a publishing smoother that
  reads the whole window after every update (same builder inputs, same iSAM2 delta);
  a smoother failure between two whole-window reads rebuilds the window from the last
  whole-window estimate and the new keyframes' own estimates.
* A solver made after a refresh takes the previous solver's identity damping rows
  (``damping_from``): the same iterations and solution as a solver that builds its own.
* The refresh leaves the graph's own magnetometer factors to the block; re-made
  (:meth:`BatchEngine._remake_native`) they give the block's error.
* End to end, on a 7-minute tactical factory flight: the batch's layers and sigmas
  with every shortcut equal, bit for bit, those of the reference path (each shortcut
  patched back to the plain computation).
"""

from __future__ import annotations

import dataclasses

import gtsam
import msgspec
import numpy as np
import pytest

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator
from inswind.estimators.fgo.batch import BatchEngine
from inswind.estimators.fgo.live import FixedLagEngine
from inswind.estimators.fgo.mag_block import MagnetometerBlock
from inswind.estimators.fgo.solver.levenberg_marquardt import LevenbergMarquardt
from inswind.scenarios.simulate import simulate_scenario


@pytest.fixture(scope="module")
def flight():  # type: ignore[no-untyped-def]
    return simulate_scenario("table2_30mps_090", 3, duration_s=420.0,
                             sensor_preset="tactical", calibration="factory")


def _cfg(mode: str = "batch", **batch: object) -> FactorGraphConfig:
    cfg = FactorGraphConfig(sensor_suite="tactical", calibration="factory", mode=mode,
                            keep_samples=False)
    return dataclasses.replace(cfg, batch=dataclasses.replace(cfg.batch, **batch))


def _batch(flight, **batch: object):  # type: ignore[no-untyped-def]
    est = FactorGraphEstimator(_cfg(**batch))
    for f in flight.frames:
        est.push(f)
    return est, est.finish()


def test_lazy_window_estimate_equals_full_estimate(flight) -> None:  # type: ignore[no-untyped-def]
    """publish=False keeps finals bit-equal to a smoother reading its window each update."""
    est = FactorGraphEstimator(_cfg())
    b = est.builder
    lazy = FixedLagEngine(est.cfg, b, publish=False)
    full = FixedLagEngine(est.cfg, b, publish=True)
    full.cov = None  # the estimates only (no layer covariances)
    rec = _Recorder(b)
    states = {}
    n_keyframes = n_window = 0
    for f in flight.frames:
        inc = b.push(f)
        if inc is None:
            continue
        full.add(inc)  # drives the builder (set_latest, adaptive residuals)
        for s in full.settle().final:
            states[s.kf.index] = s
        lazy.b = rec
        lazy.add(inc)
        stale = lazy._stale
        lazy.settle()
        lazy.b = b
        if inc.keyframe is not None:
            n_keyframes += 1
            n_window += stale and not lazy._stale
            # the new keyframe's estimate is the one the publishing smoother gave
            pose, vel, bias = rec.latest
            assert pose.equals(b._nav.pose(), 0.0)
            assert np.array_equal(vel, b._nav.velocity())
            assert bias.equals(b._bias, 0.0)
    finals = lazy.collect_finals()
    assert 0 < n_window < n_keyframes / 3  # the window read once per marginalisation block
    assert len(states) > 200
    for k, s in states.items():
        assert finals.atPose3(s.kf.x).equals(s.pose, 0.0), k
        assert np.array_equal(finals.atVector(s.kf.v), s.vel), k


class _Recorder:
    """The builder as the second engine sees it: reads pass through, feedback is kept
    aside (the first engine already gave it)."""

    def __init__(self, b: object) -> None:
        self._b = b
        self.latest: tuple = ()

    def __getattr__(self, name: str) -> object:
        return getattr(self._b, name)

    def set_latest(self, k: int, *args: object) -> None:
        self.latest = args

    def observe_residual(self, *args: object) -> None:
        pass


def test_damping_rows_shared_after_refresh() -> None:
    """A second solver on the same keys with damping_from: same steps as its own rows."""
    xs = [gtsam.symbol("x", i) for i in range(4)]
    vs = [gtsam.symbol("v", i) for i in range(4)]
    bs = [gtsam.symbol("b", i) for i in range(4)]
    g = gtsam.NonlinearFactorGraph()
    vals = gtsam.Values()
    rng = np.random.default_rng(7)
    for i in range(4):
        p = gtsam.Pose3(gtsam.Rot3.Rz(0.1 * i), rng.normal(size=3))
        g.add(gtsam.PriorFactorPose3(xs[i], p, gtsam.noiseModel.Isotropic.Sigma(6, 0.3)))
        g.add(gtsam.PriorFactorVector(vs[i], rng.normal(size=3),
                                      gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
        g.add(gtsam.PriorFactorConstantBias(bs[i], gtsam.imuBias.ConstantBias(),
                                            gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
        vals.insert(xs[i], gtsam.Pose3())
        vals.insert(vs[i], np.zeros(3))
        vals.insert(bs[i], gtsam.imuBias.ConstantBias(rng.normal(size=3), np.zeros(3)))
    first = LevenbergMarquardt(g, lambda_initial=1e-2)
    mid, _ = first.run(vals, 1)
    own = LevenbergMarquardt(g, lambda_initial=first.lam)
    shared = LevenbergMarquardt(g, lambda_initial=first.lam, damping_from=first)
    assert shared._rows is first._rows
    a, ia = own.run(mid, 20)
    c, ic = shared.run(mid, 20)
    assert ia["iterations"] == ic["iterations"] and ia["error"] == ic["error"]
    for k in xs:
        assert a.atPose3(k).equals(c.atPose3(k), 0.0)
    with pytest.raises(ValueError):  # other keys: not the system the rows were made for
        LevenbergMarquardt(g, damping_from=first).run(_drop(mid, vs[0]), 1)


def _drop(values: gtsam.Values, key: int) -> gtsam.Values:
    out = gtsam.Values(values)
    out.erase(key)
    return out


def test_refresh_leaves_native_magnetometer_factors_to_the_block(flight) -> None:  # type: ignore[no-untyped-def]
    est, _ = _batch(flight, refresh_min_shift_m=0.0)  # a refresh however little moved
    eng = est._engine
    assert isinstance(eng, BatchEngine) and eng.result is not None
    assert eng.stats["batch_refreshes"] == 1 and eng._native_stale
    # the block is made at the records' positions; the graph's own factors are the
    # builder's until re-made, then the same system
    split = eng._split_graph()
    e_block = split.error(eng.result)
    eng._remake_native()
    assert not eng._native_stale
    assert abs(eng.graph.error(eng.result) - e_block) < 1e-9 * e_block


def test_fallback_between_window_reads(flight) -> None:  # type: ignore[no-untyped-def]
    """A smoother failure between two whole-window reads (publish=False) rebuilds the
    window at the last whole-window estimate, the keyframes added since at their own
    estimates."""
    est = FactorGraphEstimator(_cfg())
    b = est.builder
    eng = FixedLagEngine(est.cfg, b, publish=False)
    tested = False
    for f in flight.frames:
        inc = b.push(f)
        if inc is None:
            continue
        if (not tested and inc.keyframe is not None and b.launch_t_ns is not None
                and eng._stale and len(eng._recent) >= 3 and eng.estimate is not None):
            recent = list(eng._recent)
            window = [e.kf for e in eng.window]
            full = gtsam.Values(eng.estimate)
            eng.smoother = _Failing(eng.smoother)
            eng.add(inc)
            eng.settle()
            assert eng.fallbacks == 1 and "forced" in eng.last_error
            lin = eng.smoother.getLinearizationPoint()
            own = {kf.index for kf, _ in recent}
            for kf, (pose, vel, bias) in recent:
                assert lin.atPose3(kf.x).equals(pose, 0.0)
                assert np.array_equal(lin.atVector(kf.v), vel)
                assert lin.atConstantBias(kf.b).equals(bias, 0.0)
            older = [kf for kf in window if kf.index not in own and lin.exists(kf.x)]
            assert older
            for kf in older:
                assert lin.atPose3(kf.x).equals(full.atPose3(kf.x), 0.0)
            tested = True
            continue
        eng.add(inc)
        eng.settle()
    assert tested


class _Failing:
    """A smoother whose next update raises (what GTSAM's marginalisation failures do)."""

    def __init__(self, real: object) -> None:
        self._real = real

    def __getattr__(self, name: str) -> object:
        return getattr(self._real, name)

    def update(self, *args: object) -> None:
        raise RuntimeError("forced failure")


def test_batch_layers_equal_reference_path(flight, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The batch's layers and sigmas with every shortcut equal, bit for bit, those of the
    reference path: the initialiser reading its whole window after every update, each
    solver building its own damping rows, the refresh re-making the graph's own
    magnetometer factors, poses read one key at a time."""
    _, fast = _batch(flight, refresh_min_shift_m=0.0)

    def full_read(self, kf):  # type: ignore[no-untyped-def]
        self.estimate, self._stale = self.smoother.calculateEstimate(), False
        self._recent = []
        return None

    init = LevenbergMarquardt.__init__

    def own_rows(self, graph, **kw):  # type: ignore[no-untyped-def]
        kw.pop("damping_from", None)
        init(self, graph, **kw)

    refresh = BatchEngine._refresh

    def refresh_native(self, est):  # type: ignore[no-untyped-def]
        out = refresh(self, est)
        self._remake_native()
        return out

    def positions(self, values):  # type: ignore[no-untyped-def]
        return {kf.index: np.asarray(values.atPose3(kf.x).translation()) for kf in self.kfs}

    def poses(self, values):  # type: ignore[no-untyped-def]
        ps = [values.atPose3(k) for k in self.pose_keys]
        return (np.array([p.rotation().matrix() for p in ps]),
                np.array([p.translation() for p in ps], dtype=float))

    monkeypatch.setattr(FixedLagEngine, "_refresh_estimate", full_read)
    monkeypatch.setattr(LevenbergMarquardt, "__init__", own_rows)
    monkeypatch.setattr(BatchEngine, "_refresh", refresh_native)
    monkeypatch.setattr(BatchEngine, "_positions", positions)
    monkeypatch.setattr(MagnetometerBlock, "_poses", poses)
    _, ref = _batch(flight, refresh_min_shift_m=0.0)
    assert fast.diagnostics["batch_refreshes"] == ref.diagnostics["batch_refreshes"] == 1
    assert len(fast.layers) >= 5
    assert msgspec.json.encode(fast.layers) == msgspec.json.encode(ref.layers)
    assert msgspec.json.encode(fast.levels) == msgspec.json.encode(ref.levels)
