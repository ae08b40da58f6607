"""The live engine: GTSAM's incremental fixed-lag smoother over the builder's increments.

Each increment goes to a GTSAM ``IncrementalFixedLagSmoother`` (ISAM2 with QR
factorisation, window ``live.lag_s``). A keyframe's estimate is final when it is about to
leave the window (:meth:`FixedLagEngine.settle`). If the smoother raises (upstream
reports marginalisation failures: borglab/gtsam PR #1795, issue #1976), the window is
rebuilt in a fresh smoother from the factors still in it and priors at the last
estimates (twice as a new incremental smoother, then as a ``BatchFixedLagSmoother``),
counted in ``diagnostics()["smoother_fallbacks"]``.

Layer covariances come from :class:`~inswind.estimators.fgo.solver.marginals.
ConsistentMarginals` (the flight so far linearised at one point: the window at the
estimate, the past at its final estimates), not from the smoother's Bayes tree, whose
linearisation point and marginalisation prior make the weakly observed directions look
observed (docs/decisions/0004-consistent-live-marginals.md). The same joint gives the
flight constants' marginal, which the live consistency guard
(:class:`~inswind.estimators.fgo.guard.LiveGuard`) tests. A provisional layer's joint
marginal is taken at the estimate of the frame that closes it and its work is spread
over the next ``live.covariance_spread_frames`` frames
(:class:`~inswind.estimators.fgo.solver.marginals.JointJob`,
:meth:`FixedLagEngine.start_layer_cov`): the facade publishes the layer once it is done.
"""

from __future__ import annotations

import math
import time
import zlib
from collections import deque
from dataclasses import dataclass
from typing import Any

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
from inswind.estimators.fgo.guard import LiveGuard
from inswind.estimators.fgo.keys import FIELD_ERROR_KEY
from inswind.estimators.fgo.records import GraphIncrement, Keyframe, MeasurementRecord
from inswind.estimators.fgo.solver.marginals import ConsistentMarginals, JointJob

__all__ = ["FixedLagEngine", "copy_value"]

FloatArray = NDArray[np.float64]


@dataclass
class _WindowEntry:
    kf: Keyframe
    records: list[MeasurementRecord]


class LayerCovJob:
    """A layer's joint marginal (:class:`~inswind.estimators.fgo.solver.marginals.JointJob`)
    with what its mean covariance and the live guard's test take from the estimate it was
    started at (the keys' east/north rows; the constants' values, blocks and field, the
    time); a :class:`~inswind.estimators.fgo.engine.PendingCov`."""

    def __init__(self, t0_ns: int, t1_ns: int, job: JointJob, rows: list[FloatArray],
                 guard: tuple[float, FloatArray, list[slice], Any] | None) -> None:
        self.t0_ns, self.t1_ns = t0_ns, t1_ns
        self.job, self.rows, self.guard = job, rows, guard
        self.failed = False
        self.started = False  # past the frame that closed the layer
        self.skipped = 0  # heavy frames passed without a step (FixedLagEngine._advance_cov)

    @property
    def done(self) -> bool:
        return self.failed or self.job.done

    def step(self) -> None:
        if not self.done:
            try:
                self.job.step()
            except (RuntimeError, IndexError, ValueError):
                self.failed = True

    def run(self) -> None:
        while not self.done:
            self.step()

    def result(self, guard: LiveGuard | None) -> FloatArray | None:
        """The layer's mean covariance (``None`` if the marginal failed), through the
        guard's test when it has one (:meth:`LiveGuard.check`)."""
        joint = self.job.result
        if self.failed or joint is None:
            return None
        rows = self.rows
        P = mean_cov(joint, rows)
        nv = 3 * len(rows)
        if guard is not None and self.guard is not None and joint.shape[0] > nv:
            t_s, g_hat, blocks, field = self.guard
            C_wg = sum(r @ joint[3 * i:3 * i + 3, nv:] for i, r in enumerate(rows)) / len(rows)
            P = guard.check(self.t0_ns, self.t1_ns, t_s, g_hat, joint[nv:, nv:],
                            np.asarray(C_wg), P, blocks, field)
        return P


class FixedLagEngine:
    """Fixed-lag engine (:class:`~inswind.estimators.fgo.engine.Engine`): smoother,
    window bookkeeping, fallback.

    ``publish=False``: the batch's initialiser (:class:`~inswind.estimators.fgo.batch.
    BatchEngine`): no state is returned and no layer covariance kept; each keyframe's
    estimate as it leaves the window (its final one) and the flight constants' last
    estimate are collected in ``finals``.
    """

    def __init__(self, config: FactorGraphConfig, builder: GraphBuilder,
                 publish: bool = True) -> None:
        self.publish = publish
        self.finals = gtsam.Values()
        self.cfg = config
        self.b = builder
        self.smoother: Any = self._new_incremental()
        self.kind = "incremental"
        self.window: deque[_WindowEntry] = deque()
        self.buffer: deque[tuple[float, GraphIncrement]] = deque()
        self.estimate: gtsam.Values | None = None
        # publish=False: the full estimate is computed only when a keyframe leaves the
        # window (_current); between, the new keyframes' own estimates (_refresh_estimate)
        self._stale = False
        self._recent: list[tuple[Keyframe, tuple[gtsam.Pose3, FloatArray,
                                                 gtsam.imuBias.ConstantBias]]] = []
        # update costs (s) of the last 3600 keyframes, a preallocated ring (28.8 kB: a
        # deque of float objects grew by ~0.1 MB over the first hour)
        self._times = np.zeros(3600)
        self._n_times = 0
        self.fallbacks = 0
        self.last_error = ""
        self.covariance_error = ""
        self._t_now = 0.0
        self._phase_s: float | None = None
        self._n_updates = 0
        # the layer covariances (only for a smoother that publishes its layers)
        self.cov = ConsistentMarginals(self.b.global_keys()) if publish else None
        self._cov_s = 0.0
        # provisional layers' joint marginals spread over frames (start_layer_cov), in
        # the order they were started; their results once released, by layer
        self._jobs: list[LayerCovJob] = []
        self._ready: dict[tuple[int, int], FloatArray | None] = {}
        self._capture_folds = 0  # _capture calls that folded final keyframes
        self._folds_at_add = 0
        self._last_block = -math.inf
        self._marginalising = False  # this frame's update started a new block
        gcfg = self.cfg.layer.live_guard
        self.guard = (LiveGuard(gcfg) if gcfg.enabled and self.cov is not None
                      and self.b.global_keys() else None)

    def _isam_params(self) -> gtsam.ISAM2Params:
        p = gtsam.ISAM2Params()
        p.setFactorization("QR")
        c = self.cfg
        thr = gtsam.ISAM2ThresholdMap()  # per variable type; every key's char must be in it
        thr.insert(("x", np.array([c.live.relinearize_threshold] * 3
                                  + [c.live.relinearize_position_m] * 3)))  # Pose3: [rot, pos]
        thr.insert(("v", np.full(3, c.live.relinearize_velocity_mps)))
        thr.insert(("b", np.full(6, c.live.relinearize_threshold)))
        for key in self.b.global_keys():  # the flight constants (builder.py), by their size
            ch = chr(gtsam.Symbol(key).chr())
            thr.insert((ch, np.full(len(self.b.global_sigmas(key)), c.live.relinearize_threshold)))
        p.setRelinearizeThreshold(thr)
        p.relinearizeSkip = self.cfg.live.relinearize_skip
        p.findUnusedFactorSlots = True
        return p

    def _new_incremental(self) -> Any:
        return gtsam.IncrementalFixedLagSmoother(self.cfg.live.lag_s, self._isam_params())

    # -- updates ---------------------------------------------------------------------------
    def _sonde_phase(self) -> float:
        """A number in [0, 1) fixed per sonde by its ids (CRC-32: the same live and in
        replay), used to spread periodic work of sondes switched on in the same second."""
        ids = f"{self.b.station_id}/{self.b.sonde_id}".encode()
        return (zlib.crc32(ids) % 1000) / 1000.0

    def add(self, inc: GraphIncrement) -> EngineUpdate:
        """Update the smoother with ``inc``; the new keyframe's state (at the launch:
        every post-launch keyframe still in the window) is returned as provisional."""
        t0 = time.perf_counter()
        if self._n_updates == 0 and self.cfg.live.relinearize_skip > 1:
            # iSAM2 relinearises on every live.relinearize_skip-th update, counted from the
            # smoother's first: empty updates shift that count by a per-sonde phase, so a
            # station's sondes switched on in the same second do not all relinearise in
            # the same second (measured: 120 identical flights, p99 ack latency ~1 s in
            # the seconds where they did). Half a period away from the sonde's
            # marginalisation blocks (:meth:`_block`), so the two never share an update.
            phase = (self._sonde_phase() + 0.5) % 1.0
            for _ in range(int(phase * self.cfg.live.relinearize_skip)):
                self.smoother.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), {})
        self._n_updates += 1
        g = inc.graph()
        if self.cov is not None:
            self.cov.add(g)
        ts = {int(k): float(v) for k, v in inc.timestamps.items()}
        try:
            self.smoother.update(g, inc.values, {k: self._block(v) for k, v in ts.items()})
        except (RuntimeError, IndexError, ValueError) as exc:
            self._fallback(inc, exc)
        kf_new = inc.keyframe
        latest: tuple[gtsam.Pose3, FloatArray, gtsam.imuBias.ConstantBias] | None = None
        try:  # an update can succeed and leave a system the estimate cannot be solved from
            latest = self._refresh_estimate(kf_new)
        except (RuntimeError, IndexError, ValueError) as exc:
            self._fallback(inc, exc)
            latest = self._refresh_estimate(kf_new)
        t_now = max(ts.values()) if ts else (self.window[-1].kf.t_s if self.window else 0.0)
        self.buffer.append((t_now, inc))
        keep_s = self.cfg.live.lag_s + self.cfg.live.marginalize_every_s + 10.0
        while self.buffer and self.buffer[0][0] < t_now - keep_s:
            self.buffer.popleft()
        self._t_now = t_now
        self._marginalising = self._marginalised(t_now)
        self._folds_at_add = self._capture_folds
        out = EngineUpdate()
        if inc.keyframe is not None:
            kf = inc.keyframe
            self.window.append(_WindowEntry(kf, list(inc.records)))
            if latest is None:
                assert self.estimate is not None
                latest = (self.estimate.atPose3(kf.x), self.estimate.atVector(kf.v),
                          self.estimate.atConstantBias(kf.b))
            self.b.set_latest(kf.index, *latest)
        est = self.estimate
        if not self.publish or est is None:
            pass
        elif inc.launch_t_ns is not None:
            out.provisional = [KeyframeState(e.kf, est.atPose3(e.kf.x), est.atVector(e.kf.v))
                               for e in self.window if e.kf.t_ns >= inc.launch_t_ns]
        elif inc.keyframe is not None and not inc.keyframe.prelaunch:
            kf = inc.keyframe
            out.provisional = [KeyframeState(kf, est.atPose3(kf.x), est.atVector(kf.v))]
        if inc.keyframe is not None:
            self._times[self._n_times % self._times.size] = time.perf_counter() - t0
            self._n_times += 1
        return out

    def _refresh_estimate(self, kf: Keyframe | None
                          ) -> tuple[gtsam.Pose3, FloatArray, gtsam.imuBias.ConstantBias] | None:
        """The smoother's estimate after an update. Publishing (or an increment without
        a keyframe): the whole window's, into :attr:`estimate`. ``publish=False``: only
        the new keyframe's pose, velocity and bias, returned (the builder's next
        prediction starts there); the window's estimate is left stale until a
        keyframe leaves it (:meth:`_current`). Both read the same back-substituted
        delta (iSAM2's ``calculateEstimate`` of a key retracts the same entry of
        ``getDelta()`` as the whole-window call), so the values are identical; the
        window's copy and retraction (0.12 ms per update, 0.43 s of CPU on the tactical
        factory hour: docs/decisions/0007-batch-solver-speed.md) are done once per
        marginalisation block instead of once per keyframe."""
        if self.publish or kf is None:
            self.estimate, self._stale = self.smoother.calculateEstimate(), False
            self._recent = []
            return None
        sm = self.smoother
        out = (sm.calculateEstimatePose3(kf.x), sm.calculateEstimateVector(kf.v),
               sm.calculateEstimateConstantBias(kf.b))
        self._stale = True
        self._recent.append((kf, out))
        return out

    def _current(self) -> gtsam.Values:
        """The smoother's whole-window estimate now (computed if stale)."""
        if self._stale or self.estimate is None:
            self.estimate, self._stale = self.smoother.calculateEstimate(), False
            self._recent = []
        return self.estimate

    def settle(self, everything: bool = False) -> EngineUpdate:
        """The post-launch keyframes that the next update will marginalise (``everything``:
        all left in the window), final from now on; their settled residuals feed the
        adaptive noise and their information is folded into the layer covariances."""
        if self.estimate is None and not self._stale:
            return EngineUpdate()
        if everything:
            return EngineUpdate(final=self._capture(0.0, everything=True))
        final = self._capture(self._t_now)
        if self._jobs:  # a frame that marginalises or folds (the heavy ones) defers steps
            self._advance_cov(heavy=self._marginalising
                              or self._capture_folds > self._folds_at_add)
        return EngineUpdate(final=final)

    def _block(self, t_s: float) -> float:
        """The smoother's timestamp of a key at ``t_s``: rounded down to its block.

        Blocks start at ``phase + n * marginalize_every_s`` with a phase fixed per sonde
        by its ids (CRC-32, so the same in live and replay): a station running many
        sondes that were switched on in the same second does not marginalise all of them
        in the same second (a marginalising update costs ~5x an ordinary one).
        """
        b = self.cfg.live.marginalize_every_s
        if b <= 0.0:
            return t_s
        if self._phase_s is None:
            self._phase_s = self._sonde_phase() * b
        return self._phase_s + b * math.floor((t_s - self._phase_s) / b + 1e-9)

    def _capture(self, t_now: float, everything: bool = False) -> list[KeyframeState]:
        """Final estimates of keyframes that the next update will marginalise.

        The smoother marginalises keys stamped before ``latest stamp - lag_s``; the next
        update's latest stamp is that of ``t_now + spacing`` (stamps: :meth:`_block`).
        """
        spacing = (1.0 / self.cfg.graph.keyframe_rate_hz if self.b.launch_t_ns is not None
                   else self.cfg.prelaunch.keyframe_s)
        limit = self._block(t_now + spacing + 0.25) - self.cfg.live.lag_s
        out: list[KeyframeState] = []
        if not self.window or not (everything or self._block(self.window[0].kf.t_s) < limit):
            return out
        est = self._current()
        final: list[int] = []
        while self.window and (everything or self._block(self.window[0].kf.t_s) < limit):
            e = self.window.popleft()
            kf = e.kf
            if not est.exists(kf.x):
                continue
            final += [kf.x, kf.v, kf.b]
            if not self.publish:
                self.finals.insert(est.extract([kf.x, kf.v, kf.b]))
            for r in e.records:
                if r.kind in ("baro", "mag"):
                    try:
                        self.b.observe_residual(r.kind, r.whitened_residual(est))
                    except RuntimeError:
                        pass
            launch = self.b.launch_t_ns
            if self.publish and launch is not None and kf.t_ns >= launch:
                out.append(KeyframeState(kf, est.atPose3(kf.x), est.atVector(kf.v)))
        if final and self.cov is not None:
            self._capture_folds += 1
            t0 = time.perf_counter()
            try:
                self.cov.finalise(final, est)
            except (RuntimeError, IndexError, ValueError) as exc:
                # cannot fold: the smoother's own marginals from here on (counted)
                self.cov = None
                self.covariance_error = f"{type(exc).__name__}: {str(exc)[:200]}"
            self._cov_s += time.perf_counter() - t0
        return out

    def finish(self) -> EngineUpdate:
        """The pre-launch priors still pending go in (a flight that never launched); the
        layer covariances still spread are done; the window's keyframes stay for
        :meth:`settle`."""
        inc = self.b.flush_pending()
        if inc.factors.size() > 0:
            try:
                self.smoother.update(inc.graph(), inc.values, {})
            except (RuntimeError, IndexError, ValueError) as exc:
                self._fallback(inc, exc)
            self.estimate, self._stale = self.smoother.calculateEstimate(), False
            self._recent = []
        self._advance_cov(everything=True)
        return EngineUpdate()

    def collect_finals(self) -> gtsam.Values:
        """Every keyframe's final estimate and the flight constants' last one (the
        batch's initial values; ``publish=False``)."""
        self.finish()
        if self.estimate is not None or self._stale:
            self._capture(0.0, everything=True)
            est = self._current()
            glob = [k for k in self.b.global_keys() if est.exists(k)]
            self.finals.insert(est.extract(glob))
        return self.finals

    def layer_flagged(self, t0_ns: int, t1_ns: int) -> bool:
        return self.guard is not None and self.guard.flagged(t0_ns, t1_ns)

    # -- covariance --------------------------------------------------------------------------
    def layer_cov(self, t0_ns: int, t1_ns: int) -> FloatArray | None:
        """The layer ``[t0_ns, t1_ns]``'s mean covariance: a released spread job's result
        (:meth:`release_layer_covs`) if there is one, else the joint marginal at the
        current estimate, now."""
        if (t0_ns, t1_ns) in self._ready:
            return self._ready.pop((t0_ns, t1_ns))
        job = self._cov_job(t0_ns, t1_ns, 1)
        if job is None:
            return None
        t0 = time.perf_counter()
        job.run()
        self._cov_s += time.perf_counter() - t0
        return job.result(self.guard)

    def start_layer_cov(self, t0_ns: int, t1_ns: int) -> PendingCov | None:
        """The layer's joint marginal at the current estimate, to be done in
        ``live.covariance_spread_frames`` steps, one per later frame (:meth:`settle`; a
        frame whose update marginalises or that folds final keyframes into the prior,
        the heaviest of the others, is skipped, at most twice per job): done ``n`` to
        ``n + 2`` frames after the frame that closed the layer, with the covariance it
        would have had in that frame (up to rounding). None with ``n = 0`` or when the
        layer has no keys left to take it from."""
        n = self.cfg.live.covariance_spread_frames
        if n <= 0:
            return None
        job = self._cov_job(t0_ns, t1_ns, n)
        if job is not None:
            self._jobs.append(job)
        return job

    def release_layer_covs(self, jobs: list[PendingCov]) -> None:
        """Done jobs' results for :meth:`layer_cov`, the guard's tests in their order."""
        self._ready.clear()
        for j in jobs:
            assert isinstance(j, LayerCovJob) and j.done
            self._jobs.remove(j)
            self._ready[(j.t0_ns, j.t1_ns)] = j.result(self.guard)

    def _cov_job(self, t0_ns: int, t1_ns: int, steps: int) -> LayerCovJob | None:
        """The joint marginal of the layer's velocity keys (and, with the guard, the flight
        constants) at the current estimate, to be done in ``steps`` steps."""
        est = self.estimate
        if est is None or self.cov is None:
            return None
        kfs = [e.kf for e in self.window if t0_ns <= e.kf.t_ns <= t1_ns and est.exists(e.kf.v)]
        if not kfs:
            return None
        sel = select_keyframes(kfs, self.cfg.graph.covariance_keys_per_layer)
        gkeys = ([k for k in self.b.global_keys() if est.exists(k)]
                 if self.guard is not None else [])
        try:
            job = self.cov.start([kf.v for kf in sel] + gkeys, est, steps)
        except (RuntimeError, IndexError, ValueError):
            return None
        origin = self.b.origin
        assert origin is not None
        rows = [en_rows_at(origin, np.asarray(est.atPose3(kf.x).translation()))[0]
                for kf in sel]
        guard = None
        if self.guard is not None and gkeys and self.window:
            vals = [np.atleast_1d(est.atVector(k)) for k in gkeys]
            ends = np.cumsum([0] + [v.size for v in vals])
            blocks = [slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:], strict=True)]
            field = None
            if FIELD_ERROR_KEY in gkeys:
                kf_last = self.window[-1].kf
                b_t = (self.b.field.b_t(np.asarray(est.atPose3(kf_last.x).translation()))
                       if self.b.field is not None and est.exists(kf_last.x) else None)
                field = (blocks[gkeys.index(FIELD_ERROR_KEY)],
                         None if b_t is None else np.asarray(b_t))
            guard = (self.window[-1].kf.t_s, np.concatenate(vals), blocks, field)
        return LayerCovJob(t0_ns, t1_ns, job, rows, guard)

    def _marginalised(self, t_now: float) -> bool:
        """Whether this update's latest stamp started a new block (:meth:`_block`): the
        smoother marginalised the keys that left the lag."""
        block = self._block(t_now)
        new, self._last_block = block != self._last_block, block
        return new

    def _advance_cov(self, everything: bool = False, heavy: bool = False) -> None:
        """One step of every started job (``everything``: all of them; ``heavy``: a frame
        that marginalised or folded, which a job skips, at most twice); a job started in
        this frame (the frame that closed its layer) only keeps its snapshot."""
        t0 = time.perf_counter()
        for j in self._jobs:
            if everything:
                j.run()
            elif not j.started:
                j.started = True
            elif heavy and j.skipped < 2 and not j.done:
                j.skipped += 1
            else:
                j.step()
        self._cov_s += time.perf_counter() - t0

    # -- fallback ----------------------------------------------------------------------------
    def _fallback(self, inc: GraphIncrement, exc: BaseException) -> None:
        """Rebuild the window in a new smoother after a failure.

        The window's factors (kept in ``self.buffer``) whose variables are all still in the
        window are re-added, with the last estimates as values (``publish=False``: the
        last whole-window estimate, the keyframes added since at their own estimates,
        :meth:`_refresh_estimate`) and priors on the oldest
        keyframe (loose: 0.02 rad, 50 m, 2 m/s, the bias power-up sigmas) standing in for
        the marginalised past. The first two failures re-seed an
        ``IncrementalFixedLagSmoother`` (fast); from the third on, a
        ``BatchFixedLagSmoother`` (Levenberg-Marquardt on the window each update, ~60 ms).
        """
        self.fallbacks += 1
        self.last_error = f"{type(exc).__name__}: {str(exc)[:200]}"
        prev = gtsam.Values(self.estimate) if self.estimate is not None else gtsam.Values()
        for kf_r, (pose, vel, bias) in self._recent:  # estimated after the full estimate
            for k in (kf_r.x, kf_r.v, kf_r.b):
                if prev.exists(k):
                    prev.erase(k)
            prev.insert(kf_r.x, pose3=pose)
            prev.insert(kf_r.v, vector=vel)
            prev.insert(kf_r.b, constant_bias=bias)
        window_kfs = [e.kf for e in self.window]
        if inc.keyframe is not None:
            window_kfs = window_kfs + [inc.keyframe]
        keys: set[int] = set(self.b.global_keys())
        for kf in window_kfs:
            keys.update((kf.x, kf.v, kf.b))
        values = gtsam.Values()
        for k in keys:
            if prev.exists(k):
                copy_value(values, prev, k)
            elif inc.values.exists(k):
                copy_value(values, inc.values, k)
        graph = gtsam.NonlinearFactorGraph()
        for _, bi in list(self.buffer) + [(0.0, inc)]:
            g = bi.graph()
            for i in range(g.size()):
                f = g.at(i)
                if f is not None and all(int(k) in keys and values.exists(int(k))
                                         for k in f.keys()):
                    graph.add(f)
        # anchor the oldest keyframe and the globals at their last estimates
        if window_kfs:
            k0 = window_kfs[0]
            if values.exists(k0.x):
                graph.add(gtsam.PriorFactorPose3(k0.x, values.atPose3(k0.x),
                                                 gtsam.noiseModel.Diagonal.Sigmas(
                                                     np.array([0.02] * 3 + [50.0] * 3))))
                graph.add(gtsam.PriorFactorVector(k0.v, values.atVector(k0.v),
                                                  gtsam.noiseModel.Isotropic.Sigma(3, 2.0)))
                bsig = np.concatenate([self.b.noise.acc_bias_sigma, self.b.noise.gyro_bias_sigma])
                graph.add(gtsam.PriorFactorConstantBias(
                    k0.b, values.atConstantBias(k0.b), gtsam.noiseModel.Diagonal.Sigmas(bsig)))
        ts = {}
        for kf in window_kfs:
            for k in (kf.x, kf.v, kf.b):
                if values.exists(k):
                    ts[k] = kf.t_s
        t_last = window_kfs[-1].t_s if window_kfs else 0.0
        for k in self.b.global_keys():
            if values.exists(k):
                ts[k] = t_last
        if self.fallbacks < 3:
            self.smoother = self._new_incremental()
            self.kind = "incremental"
        else:
            lm = gtsam.LevenbergMarquardtParams()
            lm.setMaxIterations(20)
            lm.setLinearSolverType("MULTIFRONTAL_QR")
            self.smoother = gtsam.BatchFixedLagSmoother(self.cfg.live.lag_s, lm)
            self.kind = "batch"
        self.smoother.update(graph, values, {k: self._block(v) for k, v in ts.items()})

    def diagnostics(self) -> dict[str, float | int | str | None]:
        t = self._times[:min(self._n_times, self._times.size)] * 1e3
        d: dict[str, float | int | str | None] = {"smoother": self.kind,
                                                   "smoother_fallbacks": self.fallbacks}
        if self.last_error:
            d["smoother_last_error"] = self.last_error
        if self.covariance_error:
            d["covariance_error"] = self.covariance_error
        if self.cov is not None:
            d["covariance_s_total"] = self._cov_s
            d["covariance_factors_dropped"] = self.cov.dropped
        if self.guard is not None:
            d.update(self.guard.diagnostics())
        if len(t):
            d["update_ms_median"] = float(np.median(t))
            d["update_ms_p99"] = float(np.percentile(t, 99))
            d["update_ms_max"] = float(t.max())
            d["update_s_total"] = float(t.sum() / 1e3)
        return d


def copy_value(dst: gtsam.Values, src: gtsam.Values, key: int) -> None:
    """Insert ``src``'s value of ``key`` into ``dst`` (pose, bias or vector by its symbol)."""
    c = chr(gtsam.Symbol(key).chr())
    if c == "x":
        dst.insert(key, src.atPose3(key))
    elif c == "b":
        dst.insert(key, src.atConstantBias(key))
    else:
        dst.insert(key, src.atVector(key))
