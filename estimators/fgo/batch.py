"""The batch engine: the whole flight's graph solved once, at the end of the flight.

``add`` buffers the increments and runs the live fixed-lag smoother on them, publishing
nothing, whose final estimate of each keyframe (adaptive sigmas updated causally as
live) is the initial value; ``finish`` solves the whole flight from there with
Levenberg-Marquardt (:mod:`inswind.estimators.fgo.solver.levenberg_marquardt`),
re-evaluates gravity and the model field at the solution when positions moved more than
``batch.refresh_min_shift_m``, continues the solve, and gives every layer a covariance
from the joint marginals (QR, :class:`~inswind.estimators.fgo.solver.marginals.
QrMarginals`): GTSAM's Cholesky declares the undamped system indeterminate once a
marginal information drops below its absolute pivot threshold, which the horizontal
position of an INS-only flight does after minutes.
"""

from __future__ import annotations

import bisect
import time

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.estimators.fgo.builder import GraphBuilder
from inswind.estimators.fgo.config import FactorGraphConfig
from inswind.estimators.fgo.engine import (
    EngineUpdate,
    KeyframeState,
    PendingCov,
    en_rows_at,
    mean_cov,
    select_keyframes,
)
from inswind.estimators.fgo.imu_gravity import BlockGraph, ImuGravityBlock
from inswind.estimators.fgo.live import FixedLagEngine
from inswind.estimators.fgo.mag_block import MagnetometerBlock, SplitGraph
from inswind.estimators.fgo.records import GraphIncrement, Keyframe, MeasurementRecord
from inswind.estimators.fgo.solver.levenberg_marquardt import (
    LevenbergMarquardt,
    keyframe_dissection_ordering,
)
from inswind.estimators.fgo.solver.marginals import QrMarginals
from inswind.models import earth

__all__ = ["BatchEngine"]

FloatArray = NDArray[np.float64]


class BatchEngine:
    """Batch engine (:class:`~inswind.estimators.fgo.engine.Engine`): buffers the whole
    graph, solves it in :meth:`finish` and returns every post-launch keyframe's state."""

    def __init__(self, config: FactorGraphConfig, builder: GraphBuilder) -> None:
        self.cfg = config
        self.b = builder
        self.graph = gtsam.NonlinearFactorGraph()
        self.values = gtsam.Values()
        self.kfs: list[Keyframe] = []
        self.records: list[tuple[int, MeasurementRecord]] = []  # (graph index, record)
        self.imu: dict[int, tuple[gtsam.ImuFactor, gtsam.PreintegrationParams]] = {}
        self.imu_index: dict[int, int] = {}  # keyframe index -> its ImuFactor's graph index
        self.marginals: QrMarginals | None = None
        self.result: gtsam.Values | None = None
        self._estimate: gtsam.Values | None = None  # the solve's current estimate
        self.stats: dict[str, float | int | str | None] = {}
        # the initialiser (:meth:`_initialise`)
        self.live: FixedLagEngine | None = FixedLagEngine(config, builder, publish=False)
        self._live_fallbacks = 0
        # graph indexes of magnetometer factors not re-made at their record's position
        # (the block holds them: _refresh)
        self._native_stale: set[int] = set()
        self._live_error = ""

    def _add_factor(self, f: gtsam.NonlinearFactor) -> int:
        self.graph.add(f)
        return self.graph.size() - 1

    def add(self, inc: GraphIncrement) -> EngineUpdate:
        assert self.live is not None
        self.live.add(inc)
        self.live.settle()
        for i in range(inc.factors.size()):
            f = inc.factors.at(i)
            gi = self._add_factor(f)
            if isinstance(f, gtsam.ImuFactor) and inc.keyframe is not None:
                self.imu_index[inc.keyframe.index] = gi
        for r in inc.records:
            self.records.append((self._add_factor(r.factor), r))
        self.values.insert(inc.values)
        if inc.keyframe is not None:
            self.kfs.append(inc.keyframe)
            if inc.imu is not None:
                self.imu[inc.keyframe.index] = inc.imu
        return EngineUpdate()

    def settle(self, everything: bool = False) -> EngineUpdate:
        """Nothing is final before :meth:`finish`."""
        return EngineUpdate()

    def layer_flagged(self, t0_ns: int, t1_ns: int) -> bool:
        return False

    def start_layer_cov(self, t0_ns: int, t1_ns: int) -> PendingCov | None:
        """The batch's layer covariances come from its solution: none is spread."""
        return None

    def release_layer_covs(self, jobs: list[PendingCov]) -> None:
        return None

    # -- solve -------------------------------------------------------------------------------
    def finish(self) -> EngineUpdate:
        """Solve the whole flight; every post-launch keyframe's state is final."""
        t_start = time.perf_counter()
        inc = self.b.flush_pending()
        for i in range(inc.factors.size()):
            self._add_factor(inc.factors.at(i))
        if not self.kfs:
            return EngineUpdate()
        est, p_eval = self._initialise()
        self._estimate = est
        t_init = time.perf_counter()
        # elimination order: nested dissection of the keyframe chain, flight constants
        # last (keyframe_dissection_ordering: 125 ms per step instead of COLAMD's 159 ms)
        ordering = keyframe_dissection_ordering([int(k) for k in est.keys()])
        # a few iterations bring the positions near the solution; gravity and the model
        # field are then re-evaluated there and the same solve continues (one refresh
        # costs no separate convergence tail)
        iters = trials = refreshes = 0
        shifts: list[float] = []  # largest position change at each refresh check (m)

        def solver(lam: float = 1e-4, prev: LevenbergMarquardt | None = None
                   ) -> LevenbergMarquardt:
            return LevenbergMarquardt(self._split_graph(), ordering=ordering,
                                      velocity_tol_mps=self.cfg.batch.velocity_tol_mps,
                                      # from the live estimates, near the solution:
                                      # identity damping takes full Gauss-Newton steps
                                      scaling="identity", lambda_initial=lam,
                                      damping_from=prev)  # same keys: same damping rows

        def solve(lm: LevenbergMarquardt, est_: gtsam.Values, n: int) -> gtsam.Values:
            nonlocal iters, trials
            out, info_ = lm.run(est_, n)
            iters += int(info_["iterations"])
            trials += int(info_["trials"])
            self.stats["batch_qr_fallbacks"] = int(self.stats.get("batch_qr_fallbacks") or 0
                                                   ) + int(info_["qr_fallbacks"])
            self.stats["batch_error"] = info_["error"]
            self._estimate = out
            return out

        def shift_since_made(est_: gtsam.Values) -> float:
            """The largest position change (m) since the factors were made."""
            p_now = self._positions(est_)
            shift = max(float(np.linalg.norm(p_now[kf.index] - p_eval[kf.index]))
                        for kf in self.kfs)
            self.stats["batch_max_shift_m"] = shift
            shifts.append(shift)
            return shift

        def maybe_refresh(est_: gtsam.Values) -> bool:
            nonlocal p_eval, refreshes
            shift = shift_since_made(est_)
            if refreshes >= self.cfg.batch.refresh_passes or (
                    shift < self.cfg.batch.refresh_min_shift_m):
                return False
            p_eval = self._refresh(est_)
            refreshes += 1
            return True

        # a refresh re-makes factors (a new system: a new solver); without one the same
        # solver continues where it stopped (its damping and scaling kept)
        lm = solver()
        est = solve(lm, est, 3)       # positions near the solution,
        if maybe_refresh(est):        # gravity and field re-evaluated there,
            lm = solver(lm.lam, lm)
        est = solve(lm, est, self.cfg.batch.max_iterations)
        if self.cfg.batch.refresh_schedule == "fixed":
            if maybe_refresh(est):    # and once more if the solve still moved them
                est = solve(solver(lm.lam, lm), est, 5)
                shift_since_made(est)
        else:
            # "converge": while the solve moves some position more than
            # refresh_min_shift_m from where the factors were made, re-make them there and
            # solve again (up to refresh_passes refreshes in all). Such a solve follows a
            # move of kilometres along a flat valley (an outage bridged by the IMU), where
            # the velocity stop's small velocity steps do not mean the positions settled:
            # it stops on the error decrease alone.
            while maybe_refresh(est):
                lm = solver(lm.lam, lm)
                lm.velocity_tol_mps = None
                est = solve(lm, est, self.cfg.batch.max_iterations)
        # 1 if the solution's factors were made within refresh_min_shift_m of it, else 0
        # (an int: diagnostics values are numbers, strings or null on the wire)
        self.stats["batch_refresh_settled"] = int(
            shifts[-1] < self.cfg.batch.refresh_min_shift_m)
        del lm  # its damping rows (~9 MB per lambda) are not needed by the marginals
        t_solve = time.perf_counter()
        self.result = est
        # the marginals at the solution need every factor linearised there: the
        # linearised pressure-height factors made at an earlier position (their row is
        # the ellipsoid normal at that position, up to 0.3 mrad off the vertical at the
        # solution, a horizontal information no sensor carries) are re-made at it; the
        # magnetometer factors and gravity were made within batch.refresh_min_shift_m of
        # it (docs/decisions/0014-fgo-package-and-config.md)
        p_sol = self._positions(est)
        for i, r in self.records:
            if r.kind == "baro" and r.make is not None:
                r.p_t = p_sol[r.keyframe]
                r.factor = r.make(r.scale, r.p_t)
                self.graph.replace(i, r.factor)
        try:
            self.marginals = QrMarginals(self._split_graph(), est, ordering)
        except RuntimeError as exc:
            self.marginals = None
            self.stats["marginals_error"] = f"{type(exc).__name__}: {str(exc)[:120]}"
        t_marg = time.perf_counter()
        out = EngineUpdate()
        launch = self.b.launch_t_ns
        if launch is not None:
            out.final = [KeyframeState(kf, est.atPose3(kf.x), est.atVector(kf.v))
                         for kf in self.kfs if kf.t_ns >= launch]
        for kind in ("baro", "mag"):
            ss = [r.scale for _, r in self.records if r.kind == kind]
            if ss:
                self.stats[f"batch_scale_{kind}_median"] = float(np.median(ss))
        self.stats.update({
            "batch_keyframes": len(self.kfs), "batch_factors": int(self.graph.size()),
            "batch_lm_iterations": iters, "batch_lm_trials": trials,
            "batch_refreshes": refreshes,
            "batch_refresh_shifts_m": " ".join(f"{x:.4g}" for x in shifts),
            "batch_init_s": t_init - t_start, "batch_solve_s": t_solve - t_init,
            "batch_marginals_s": t_marg - t_solve, "batch_total_s": t_marg - t_start,
        })
        return out

    def _split_graph(self) -> gtsam.NonlinearFactorGraph | SplitGraph | BlockGraph:
        """The graph with its magnetometer factors as one vectorised block (same system,
        :mod:`inswind.estimators.fgo.mag_block`, docs/decisions/0007-batch-solver-speed.md)
        and, with ``graph.imu_gravity_gradient``, its IMU factors with gravity's position
        dependence (:mod:`inswind.estimators.fgo.imu_gravity`); the graph itself when it
        has neither."""
        idx, params = [], []
        for i, r in self.records:
            if r.mag_params is not None and r.p_t is not None:
                idx.append(i)
                params.append(r.mag_params(r.scale, r.p_t))
        mag = None
        if params:
            try:
                mag = MagnetometerBlock(params)
            except ValueError:  # mixed keys or kernels: leave those factors in the graph
                idx = []
        if mag is None:
            self._remake_native()
        imu = self._imu_gravity_block() if self.cfg.graph.imu_gravity_gradient else None
        if imu is None:
            if mag is None:
                return self.graph
            return SplitGraph(self._graph_without(set(idx)), mag)
        blk, imu_idx = imu
        skip = set(idx) | set(imu_idx)
        return BlockGraph(self._graph_without(skip), [b for b in (mag, blk) if b is not None])

    def _imu_gravity_block(self) -> tuple[ImuGravityBlock, list[int]] | None:
        """The IMU factors as an :class:`ImuGravityBlock` at the current estimate (the
        solution once there is one) and their graph indexes."""
        est = self.result if self.result is not None else self._estimate
        if est is None or not self.imu_index or self.b.origin is None:
            return None
        factors, params, dts, gidx = [], [], [], []
        for k, gi in sorted(self.imu_index.items()):
            f, prm = self.imu[k]
            prev, kf = self.kfs[k - 1], self.kfs[k]
            factors.append(f)
            params.append(prm)
            dts.append(kf.t_s - prev.t_s)
            gidx.append(gi)
        o = self.b.origin
        blk = ImuGravityBlock(factors, params, dts, (o.lat0_rad, o.lon0_rad, o.h0_m),
                              np.asarray(earth.omega_ie_n(o.lat0_rad), dtype=float), est)
        return blk, gidx

    def _graph_without(self, skip: set[int]) -> gtsam.NonlinearFactorGraph:
        """The graph's factors except those at the indexes ``skip`` (shared, not copied)."""
        rest = gtsam.NonlinearFactorGraph()
        for i in range(self.graph.size()):
            if i not in skip:
                rest.add(self.graph.at(i))
        return rest

    def _initialise(self) -> tuple[gtsam.Values, dict[int, FloatArray]]:
        """The initial values of the whole-flight solve: the live smoother's (run over the
        same increments, :class:`FixedLagEngine` with ``publish=False``), each keyframe at its
        final fixed-lag estimate and the flight constants at their last one; a key the
        smoother lost (after a fallback) keeps the builder's prediction. Gravity and the
        measurement factors are not re-evaluated here: they stay at the builder's
        predictions, which the returned positions stand for, for the first iterations
        of :meth:`finish`, whose refresh then re-evaluates them near the solution. The
        smoother's estimates lie up to ~1.3 km from the predictions and the first
        iterations move them by ~1 km again (tactical factory hour); over such
        distances the factors serve those iterations (the magnetometer factor carries
        the field's position Jacobian, the pressure row's tangent plane is 0.12 m off at
        1.25 km), so a re-evaluation here would be redone at once
        (docs/decisions/0007-batch-solver-speed.md).

        A causal smoother started at the pre-launch alignment keeps the launch (the
        sonde's acceleration to the wind in the first minute) where a solve of the
        whole flight from open-loop predictions can settle in a basin near zero
        velocity; the whole-flight solve then only corrects the smoother's estimates."""
        assert self.live is not None
        finals = self.live.collect_finals()
        est = gtsam.Values(self.values)
        keep = [int(k) for k in finals.keys() if est.exists(int(k))]
        if keep:
            est.update(finals.extract(keep))
        self.stats["batch_init_keys_from_live"] = len(keep)
        self.stats["batch_init_smoother_fallbacks"] = self.live.fallbacks
        self._live_fallbacks, self._live_error = self.live.fallbacks, self.live.last_error
        self.live = None  # its iSAM2 holds the factors
        # gravity and the measurement factors stay as the builder made them, at its
        # predictions (the live estimate of the keyframe before, one interval on), until
        # the refresh after the solve's first iterations
        return est, self._positions(self.values)

    def _refresh(self, est: gtsam.Values) -> dict[int, FloatArray]:
        """Gravity and the measurement factors (model field, pressure-height row)
        re-evaluated at the solution (adaptive scales kept)."""
        pos = self._positions(est)
        for k, (_, params) in self.imu.items():
            prev, kf = self.kfs[k - 1], self.kfs[k]
            p0 = pos[prev.index]
            v0 = est.atVector(prev.v)
            params.n_gravity = self.b.gravity_t(p0 + 0.5 * (kf.t_s - prev.t_s) * v0)
        for i, r in self.records:
            if r.make is None:
                continue
            r.p_t = pos[r.keyframe]
            if r.mag_params is not None:
                # the solver and the marginals take this factor from the magnetometer
                # block, made from mag_params at r.p_t (_split_graph); the graph's own
                # factor is re-made only if there is no block
                self._native_stale.add(i)
                continue
            r.factor = r.make(r.scale, r.p_t)
            self.graph.replace(i, r.factor)
        return pos

    def _positions(self, values: gtsam.Values) -> dict[int, FloatArray]:
        """Every keyframe's position in ``values`` (m, ``t``) by keyframe index: the
        keyframes' poses are the only ``Pose3`` values, in key (= index) order, read in
        one call (``utilities.extractPose3``, rows ``[R (row-major), p]``) instead of a
        pose per keyframe."""
        M = gtsam.utilities.extractPose3(values)
        xs = sorted(self.kfs, key=lambda kf: kf.x)
        if M.shape[0] != len(xs):  # some keyframe without a pose: one by one
            return {kf.index: np.asarray(values.atPose3(kf.x).translation()) for kf in xs}
        P = np.array(M[:, 9:12])
        return {kf.index: P[i] for i, kf in enumerate(xs)}

    def _remake_native(self) -> None:
        """The graph's own magnetometer factors that :meth:`_refresh` left to the block,
        made at their records' positions (the graph without a block)."""
        recs = dict(self.records)
        for i in sorted(self._native_stale):
            r = recs[i]
            assert r.make is not None and r.p_t is not None
            r.factor = r.make(r.scale, r.p_t)
            self.graph.replace(i, r.factor)
        self._native_stale.clear()

    def layer_cov(self, t0_ns: int, t1_ns: int) -> FloatArray | None:
        if self.marginals is None or self.result is None:
            return None
        # the keyframes are in time order: the layer's run by bisection
        lo = bisect.bisect_left(self.kfs, t0_ns, key=lambda kf: kf.t_ns)
        hi = bisect.bisect_right(self.kfs, t1_ns, key=lambda kf: kf.t_ns)
        kfs = self.kfs[lo:hi]
        if not kfs:
            return None
        sel = select_keyframes(kfs, self.cfg.graph.covariance_keys_per_layer)
        try:
            joint = self.marginals.joint([kf.v for kf in sel])
        except RuntimeError:
            return None
        origin = self.b.origin
        assert origin is not None
        rows = [en_rows_at(origin, np.asarray(self.result.atPose3(kf.x).translation()))[0]
                for kf in sel]
        return mean_cov(joint, rows)

    def diagnostics(self) -> dict[str, float | int | str | None]:
        """The batch's counters and timings, and the fallbacks of its initialiser."""
        d = dict(self.stats)
        fallbacks, error = ((self.live.fallbacks, self.live.last_error) if self.live is not None
                            else (self._live_fallbacks, self._live_error))
        d["smoother_fallbacks"] = fallbacks
        if error:
            d["smoother_last_error"] = error
        return d
