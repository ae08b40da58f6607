"""The factor-graph wind estimator (name ``"fgo"``): INS + pressure altitude + magnetometer.

The graph (keyframes, factors, adaptive noise) is built by
:class:`~inswind.estimators.graph.GraphBuilder`, the same code for both modes:

``mode="fixed_lag"`` (live)
    Each increment goes to a GTSAM ``IncrementalFixedLagSmoother`` (ISAM2 with QR
    factorisation, window ``lag_s``). A keyframe's estimate is final when it is about to
    leave the window: only then does its wind sample enter the layer builder, so
    :meth:`FactorGraphEstimator.push` returns layers built from final estimates, and
    :meth:`~FactorGraphEstimator.snapshot` adds the provisional layers. If the smoother
    raises (upstream reports marginalisation failures: borglab/gtsam PR #1795, issue
    #1976), the window is rebuilt in a fresh smoother from the factors still in it and
    priors at the last estimates (twice as a new incremental smoother, then as a
    ``BatchFixedLagSmoother``), counted in ``diagnostics["smoother_fallbacks"]``.
``mode="batch"`` (replay)
    ``push`` buffers (returns ``[]``) and runs the live fixed-lag smoother on the same
    increments, publishing nothing, whose final estimate of each keyframe (adaptive
    sigmas updated causally as live) is the initial value; ``finish`` solves the whole
    flight from there with Levenberg-Marquardt,
    re-evaluates gravity and the model field at the solution when positions moved more
    than ``batch_refresh_min_shift_m``, continues the solve, and builds every layer with
    covariances from the joint marginals (QR, :class:`~inswind.estimators.marginals.QrMarginals`).

The batch's Levenberg-Marquardt is driven from Python
(:mod:`inswind.estimators.levenberg_marquardt` says why). The marginals are multifrontal
QR: GTSAM's Cholesky declares the undamped system indeterminate once a marginal
information drops below its absolute pivot threshold, which the horizontal position of
an INS-only flight does after minutes.

Winds. A keyframe's wind sample is its velocity rotated from ``t`` to the local-level
``n`` at the sonde, ``v_n = C_tn^T v_t`` (u east, v north); its layer mean covariance is
``(1/k^2) sum_ij C_i Sigma_ij C_j^T`` over up to ``covariance_keys_per_layer`` velocity
keys spread through the layer (``Sigma_ij`` blocks of their joint marginal, ``C_i`` the
2x3 east/north rows of ``C_tn^T`` at key ``i``). In live mode the joint marginal is taken
at the estimate of the frame that completes the layer in a *provisional* layer builder
fed at push time (so all of the layer's keys are still in the window when the layer is
shorter than the lag), and is cached for the final layer builder fed as estimates leave
the window. Its work is spread over the next ``covariance_spread_frames`` frames
(:class:`~inswind.estimators.marginals.JointJob`), and the provisional layer is published
once it is done. It comes from
:class:`ConsistentMarginals` (the flight so far linearised at one point: the window at the
estimate, the past at its final estimates), not from the smoother's Bayes tree, whose
linearisation point and marginalisation prior make the weakly observed directions look
observed (decision 0004: median NEES 18.5 and 18 % coverage from iSAM2's marginal against
7.1 and 42 % from the consistent one on the same estimates). The same joint gives the flight
constants' marginal, which the live consistency guard (:class:`LiveGuard`,
``LayerConfig.live_guard``, docs/live-smoother.md) tests: a constant that moves more than
the information gained allows flags the layer and every later one ``unusable`` and
inflates its covariance.

Known limitations
-----------------
* The graph has no states for g-sensitivity, nonlinearity or the temperature dependence
  of biases beyond a random walk (``SensorNoise``); IMU scale factor and misalignment
  are variables through the bias evolution with the interval's mean input
  (:mod:`inswind.estimators.graph`), which neglects their effect of the input's variation
  inside one keyframe interval.
* Gravity is evaluated at the estimate (its position Jacobian, the Schuler coupling, is
  ignored; see :mod:`inswind.estimators.graph`); the model field is too, with its
  position Jacobian in the magnetometer factor (``FactorGraphConfig.mag_field_gradient``).
* GTSAM's Coriolis correction uses the interval's start velocity: with the pendulum the
  velocity changes by up to ~1 m/s within a second, an error of 2 omega_ie x dv/2, up to
  7e-5 m/s^2 in one interval, zero-mean over swings.
* With error-free simulated sensors a slow drift of ~5e-8 m/s^3 remains (0.1 m/s after
  25 minutes) whose origin is not identified: the simulator's truth satisfies the t-frame
  navigation equation to 4e-6 m/s^2, the preintegrated rotation matches the increments to
  0.5 urad per interval.
* The live layer covariance is taken when the layer completes (no later data), so it is
  at least the smoothed one; a layer longer than the lag uses only its keys still in the
  window.

Nothing here reads truth.
"""

from __future__ import annotations

import functools
import math
import time
import zlib
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.base import FlightProfile, LayerWind
from inswind.estimators.graph import (
    FIELD_ERROR_KEY,
    FactorGraphConfig,
    GraphBuilder,
    GraphIncrement,
    Keyframe,
    MeasurementRecord,
    X,
)
from inswind.estimators.layers import LayerBuilder, LiveGuardConfig
from inswind.estimators.levenberg_marquardt import (
    LevenbergMarquardt,
    keyframe_dissection_ordering,
    solve_levenberg_marquardt,
)
from inswind.estimators.mag_block import MagnetometerBlock, SplitGraph
from inswind.estimators.marginals import ConsistentMarginals, JointJob, QrMarginals

__all__ = [
    "ESTIMATOR_NAME",
    "FactorGraphConfig",
    "FactorGraphEstimator",
    "WindSample",
    "QrMarginals",
    "ConsistentMarginals",
    "solve_levenberg_marquardt",
]

ESTIMATOR_NAME = "fgo"
FloatArray = NDArray[np.float64]
_NS = 1_000_000_000


@dataclass(frozen=True)
class WindSample:
    """Final wind of one post-launch keyframe (local-level ``n`` at the sonde)."""

    t_ns: int
    z_geop_m: float
    p_pa: float
    u_mps: float
    v_mps: float
    w_mps: float
    lat_rad: float
    lon_rad: float
    h_m: float


def _C_tn(origin: Any, lat: float, lon: float) -> FloatArray:
    """``C_tn = C_et^T C_en(lat, lon)`` with plain floats (same as :func:`earth.C_tn`)."""
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    C_en = np.array([[-so, -sl * co, cl * co], [co, -sl * so, cl * so], [0.0, cl, sl]])
    return origin.C_et.T @ C_en


def _n_rows(origin: Any, p_t: FloatArray) -> tuple[FloatArray, float, float, float]:
    """2x3 rows of ``C_tn^T`` (east, north of ``n`` at ``p_t``) and the geodetic position."""
    lat, lon, h = origin.geodetic(p_t)
    return _C_tn(origin, lat, lon).T[:2, :], lat, lon, h


def _select(kfs: list[Keyframe], k_max: int) -> list[Keyframe]:
    if len(kfs) <= k_max:
        return kfs
    idx = np.unique(np.round(np.linspace(0, len(kfs) - 1, k_max)).astype(int))
    return [kfs[i] for i in idx]


def _mean_cov(joint: FloatArray, rows: list[FloatArray]) -> FloatArray:
    """``(1/k^2) sum_ij C_i Sigma_ij C_j^T`` from a (3k, 3k) joint velocity covariance."""
    k = len(rows)
    P = np.zeros((2, 2))
    for i in range(k):
        for j in range(k):
            P += rows[i] @ joint[3 * i:3 * i + 3, 3 * j:3 * j + 3] @ rows[j].T
    P /= k * k
    return 0.5 * (P + P.T)


# --- the estimator ---------------------------------------------------------------------------
class FactorGraphEstimator:
    """Streaming factor-graph wind estimator (:class:`StreamingWindEstimator`).

    Parameters
    ----------
    config : FactorGraphConfig

    Attributes
    ----------
    samples : list of WindSample
        Final per-keyframe winds after launch, when ``config.keep_samples`` (grows with the
        flight: ~180 B per keyframe; the service does not keep them).
    diagnostics : dict
        Counters and timings (see :meth:`snapshot`).
    """

    name = ESTIMATOR_NAME

    def __init__(self, config: FactorGraphConfig) -> None:
        self.cfg = config
        self.builder = GraphBuilder(config)
        self.samples: list[WindSample] = []
        self._station_id = ""
        self._sonde_id = ""
        self._final: LayerBuilder | None = None
        self._shadow: LayerBuilder | None = None
        self._finished: FlightProfile | None = None
        self._last_t_ns = 0
        self._cov_cache: dict[tuple[int, int], FloatArray] = {}
        self._last_layer_cov: FloatArray | None = None
        self.diagnostics: dict[str, float | int | str | None] = {
            "mode": config.mode, "keyframes": 0, "smoother_fallbacks": 0,
            "layer_cov_fallbacks": 0, "frames": 0, "frames_out_of_order": 0,
        }
        self._engine: _FixedLag | _Batch = (_FixedLag(self) if config.mode == "fixed_lag"
                                            else _Batch(self))

    # -- StreamingWindEstimator ------------------------------------------------------------
    def push(self, frame: TelemetryFrame) -> list[LayerWind]:
        if self._finished is not None:
            raise RuntimeError("push after finish")
        if self._last_t_ns and frame.t_ns <= self._last_t_ns:
            self.diagnostics["frames_out_of_order"] = int(
                self.diagnostics["frames_out_of_order"] or 0) + 1
            return []
        if not self._station_id:
            self._station_id, self._sonde_id = frame.station_id, frame.sonde_id
        self._last_t_ns = frame.t_ns
        self.diagnostics["frames"] = int(self.diagnostics["frames"] or 0) + 1
        inc = self.builder.push(frame)
        if inc is None:
            return []
        if inc.keyframe is not None:
            self.diagnostics["keyframes"] = int(self.diagnostics["keyframes"] or 0) + 1
        if inc.launch_t_ns is not None:
            z_l = self.builder.launch.ground_z_m
            z_launch = float(z_l) if z_l is not None else self.builder.z0_geop_m
            flag = self._layer_flag if self.cfg.mode == "fixed_lag" else None
            self._final = LayerBuilder(self.name, self.cfg.layer, z_launch, self._final_cov,
                                       flag)
            if self.cfg.mode == "fixed_lag":
                self._shadow = LayerBuilder(self.name, self.cfg.layer, z_launch,
                                            self._shadow_cov, flag)
        return self._engine.add(inc)

    def finish(self) -> FlightProfile:
        if self._finished is None:
            self._engine.finish()
            self._finished = self._profile(True)
        return self._finished

    def snapshot(self) -> FlightProfile:
        if self._finished is not None:
            return self._finished
        return self._profile(False)

    # -- layers ----------------------------------------------------------------------------
    @property
    def launch_t_ns(self) -> int | None:
        return self.builder.launch_t_ns

    def _emit(self, kf: Keyframe, pose: gtsam.Pose3, vel: FloatArray,
              builder: LayerBuilder | None, record: bool) -> list[LayerWind]:
        """Add one post-launch keyframe's wind to a layer builder."""
        origin = self.builder.origin
        rows, lat, lon, h = _n_rows(origin, np.asarray(pose.translation()))
        uv = rows @ vel
        if record and self.cfg.keep_samples:
            w = float((_C_tn(origin, lat, lon).T @ vel)[2])
            self.samples.append(WindSample(kf.t_ns, kf.z_geop_m, kf.p_pa, float(uv[0]),
                                           float(uv[1]), w, lat, lon, h))
        if builder is None:
            return []
        return builder.add(kf.t_ns, kf.z_geop_m, kf.p_pa, float(uv[0]), float(uv[1]), None)

    def _final_cov(self, t0_ns: int, t1_ns: int) -> FloatArray:
        P = self._cov_cache.pop((t0_ns, t1_ns), None)
        if P is None:
            P = self._engine.layer_cov(t0_ns, t1_ns)
        return self._checked(P)

    def _shadow_cov(self, t0_ns: int, t1_ns: int) -> FloatArray:
        P = self._checked(self._engine.layer_cov(t0_ns, t1_ns))
        self._cov_cache[(t0_ns, t1_ns)] = P
        return P

    def _layer_flag(self, t0_ns: int, t1_ns: int) -> bool:
        """Whether the live consistency guard flagged the layer ``[t0_ns, t1_ns]``."""
        guard = getattr(self._engine, "guard", None)
        return guard is not None and guard.flagged(t0_ns, t1_ns)

    def _checked(self, P: FloatArray | None) -> FloatArray:
        if P is None or not np.all(np.isfinite(P)):
            self.diagnostics["layer_cov_fallbacks"] = int(
                self.diagnostics["layer_cov_fallbacks"] or 0) + 1
            P = (self._last_layer_cov * 4.0 if self._last_layer_cov is not None
                 else np.eye(2) * 1e4)
        else:
            self._last_layer_cov = P
        return P

    def _profile(self, finished: bool) -> FlightProfile:
        b = self._final
        layers: list[LayerWind] = []
        levels: list[LayerWind] = []
        if b is not None:
            layers, levels = b.layers, b.levels
        if not finished and self._shadow is not None:
            # provisional layers (not yet final) after the final ones
            done = {(lw.kind, lw.index) for lw in layers + levels}
            layers = layers + [lw for lw in self._shadow.layers if ("height", lw.index)
                               not in done]
            levels = levels + [lw for lw in self._shadow.levels if ("pressure", lw.index)
                               not in done]
        diag = dict(self.diagnostics)
        diag.update(self.builder.diagnostics)
        diag.update(self._engine.diagnostics())
        for k, a in self.builder.adaptive.items():
            diag[f"adaptive_scale_{k}"] = a.scale if self.cfg.adaptive_noise else 1.0
        return FlightProfile(station_id=self._station_id, sonde_id=self._sonde_id,
                             estimator=self.name, finished=finished,
                             launch_t_ns=self.builder.launch_t_ns, layers=layers,
                             levels=levels, diagnostics=diag)


# --- live: consistency guard ------------------------------------------------------------------
class LiveGuard:
    """Consistency test of the live smoother's flight constants (:class:`LiveGuardConfig`).

    At each layer covariance the engine passes the constants' estimate ``g``, their joint
    marginal ``P_gg`` and the layer wind's cross-covariance ``P_wg`` (the same
    :class:`ConsistentMarginals` joint as the layer's). With ``g_r, P_r`` the last state
    recorded at least ``window_s`` before now and ``d = g - g_r``, each constant's block
    is tested with ``D^2 = d^T S^+ d``, ``S = P_r - P_gg + slack P_r`` (the negative
    eigenvalues of ``P_r - P_gg`` set to zero; scaled to unit diagonal, pseudo-inverse at
    relative rcond 1e-9, its rank the degrees of freedom). For a linear-Gaussian model
    ``cov(d) = P_r - P_gg`` exactly, so ``D^2`` is stochastically below chi-square(rank)
    and a block exceeds its ``1 - false_alarm / n_blocks`` quantile with probability at
    most that (the union bound: at most ``false_alarm`` per layer). Once one does, the
    layer and every later one are flagged, the reference stays at the state before the
    first flag (the test is then of the whole drift since), and the layer covariance gets
    the inflation of :class:`LiveGuardConfig`.

    Simplifications: the graph is not linear and the two marginals are at different
    linearisation points (``slack``); the fixed-lag estimate of a constant is a filter
    estimate only approximately (the window smooths the last ``lag_s``). The measured
    false-alarm rate is in docs/live-smoother.md. The inflation is an order of
    magnitude, not the error: a drift that does not pass through the constants is not
    caught.
    """

    def __init__(self, cfg: LiveGuardConfig) -> None:
        self.cfg = cfg
        self.history: deque[tuple[float, FloatArray, FloatArray]] = deque()
        self.ref: tuple[float, FloatArray, FloatArray] | None = None
        self.first_flag_s: float | None = None
        self.results: dict[tuple[int, int], tuple[bool, FloatArray]] = {}
        self.score_by_layer: dict[tuple[int, int], float] = {}
        self.score_max = 0.0
        self.tests = 0
        self._kd_max: FloatArray | None = None
        self._ramp_max = 0.0
        self.inflation_max_mps = 0.0

    def flagged(self, t0_ns: int, t1_ns: int) -> bool:
        r = self.results.get((t0_ns, t1_ns))
        return bool(r is not None and r[0])

    def _reference(self, t_s: float) -> tuple[float, FloatArray, FloatArray] | None:
        if self.first_flag_s is not None:
            return self.ref
        while len(self.history) > 1 and self.history[1][0] <= t_s - self.cfg.window_s:
            self.history.popleft()
        if self.history and self.history[0][0] <= t_s - self.cfg.window_s:
            return self.history[0]
        return None

    def check(self, t0_ns: int, t1_ns: int, t_s: float, g: FloatArray, P_gg: FloatArray,
              C_wg: FloatArray, P_layer: FloatArray,
              blocks: Sequence[slice] | None = None,
              field: tuple[slice, FloatArray | None] | None = None) -> FloatArray:
        """The layer covariance ``P_layer`` (2x2), inflated if the test flags the layer.

        ``blocks``: the entries of ``g`` tested apart (one flight constant each; default
        all together), each at ``false_alarm / len(blocks)`` (the union bound keeps the
        layer's rate at ``false_alarm``). ``field``: the entries of the field-model error
        (T, ``t``) and the model field there, for the tilt ramp of the inflation."""
        key = (t0_ns, t1_ns)
        if key in self.results:  # the same layer asked again (final after provisional)
            flag, add = self.results[key]
            return P_layer + add
        ref = self._reference(t_s)
        if self.first_flag_s is None and (not self.history or t_s > self.history[-1][0]):
            self.history.append((t_s, g.copy(), P_gg.copy()))
        flag = self.first_flag_s is not None
        add = np.zeros((2, 2))
        score = float("nan")
        if ref is not None and ref[1].shape == g.shape:
            d = g - ref[1]
            parts = list(blocks) if blocks else [slice(0, g.size)]
            score = 0.0
            for sl in parts:
                d2, rank = _mahalanobis(d[sl], _allowed(ref[2][sl, sl], P_gg[sl, sl],
                                                        self.cfg.slack))
                if rank > 0:
                    q = _chi2_quantile(1.0 - self.cfg.false_alarm / len(parts), rank)
                    score = max(score, d2 / q)
            self.tests += 1
            self.score_max = max(self.score_max, score)
            if score > 1.0:
                if self.first_flag_s is None:
                    self.first_flag_s = t_s
                    self.ref = ref
                flag = True
            if flag:
                kd = _regression(C_wg, P_gg) @ d
                if self._kd_max is None or kd @ kd > self._kd_max @ self._kd_max:
                    self._kd_max = kd
                tilt = 0.0
                b_t = field[1] if field is not None else None
                if field is not None and b_t is not None:
                    sl = field[0]
                    u = b_t / np.linalg.norm(b_t)
                    d_f = d[sl] - (d[sl] @ u) * u
                    tilt = float(np.linalg.norm(d_f) / np.linalg.norm(b_t))
                ramp = 0.5 * _G0 * tilt * max(t_s - self.ref[0], 0.0) if self.ref else 0.0
                self._ramp_max = max(self._ramp_max, ramp)
                add = (np.outer(self._kd_max, self._kd_max)
                       + (self.cfg.inflation_floor_mps ** 2 + self._ramp_max ** 2) * np.eye(2))
                self.inflation_max_mps = max(self.inflation_max_mps,
                                             float(np.sqrt(np.max(np.diag(add)))))
        self.results[key] = (flag, add)
        self.score_by_layer[key] = score
        return P_layer + add

    def diagnostics(self) -> dict[str, float | int | str | None]:
        return {"live_guard_tests": self.tests, "live_guard_score_max": self.score_max,
                "live_guard_first_flag_s": self.first_flag_s,
                "live_guard_flagged_layers": sum(1 for f, _ in self.results.values() if f),
                "live_guard_inflation_max_mps": self.inflation_max_mps}


_G0 = 9.80665  # m/s^2, standard gravity: the tilt-to-acceleration factor of the ramp


def _allowed(P_ref: FloatArray, P_now: FloatArray, slack: float) -> FloatArray:
    """Covariance allowed for ``g(t) - g(t_r)``: ``P_ref - P_now`` (its negative
    eigenvalues, from the two linearisation points, set to zero) plus ``slack P_ref``."""
    D = P_ref - P_now
    s = np.sqrt(np.clip(np.diag(P_ref), 1e-300, None))
    R = (0.5 * (D + D.T)) / np.outer(s, s)
    w, V = np.linalg.eigh(R)
    R = (V * np.clip(w, 0.0, None)) @ V.T
    return np.asarray(R * np.outer(s, s) + slack * P_ref)


def _mahalanobis(d: FloatArray, P: FloatArray) -> tuple[float, int]:
    """``d^T P^+ d`` with ``P`` scaled to unit diagonal (mixed units: T, normalised), and
    the rank of the pseudo-inverse (relative rcond 1e-9)."""
    s = np.sqrt(np.clip(np.diag(P), 1e-300, None))
    z = d / s
    R = P / np.outer(s, s)
    w, V = np.linalg.eigh(0.5 * (R + R.T))
    keep = w > 1e-9 * max(float(w.max()), 1e-300)
    y = V[:, keep].T @ z
    return float(np.sum(y * y / w[keep])), int(keep.sum())


def _regression(C_wg: FloatArray, P_gg: FloatArray) -> FloatArray:
    """``K = C_wg P_gg^+`` with ``P_gg`` scaled to unit diagonal first (its blocks mix
    tesla and normalised units, 14 orders of magnitude apart)."""
    s = np.sqrt(np.clip(np.diag(P_gg), 1e-300, None))
    R = P_gg / np.outer(s, s)
    R_inv = np.linalg.pinv(0.5 * (R + R.T), rcond=1e-9, hermitian=True)
    return np.asarray((C_wg / s) @ R_inv / s)


@functools.lru_cache(maxsize=256)
def _chi2_quantile(q: float, dof: int) -> float:
    """The ``q`` quantile of chi-square with ``dof`` degrees of freedom."""
    from scipy.stats import chi2

    return float(chi2.ppf(q, dof))


# --- live: fixed-lag smoothing -----------------------------------------------------------------
@dataclass
class _WindowEntry:
    kf: Keyframe
    records: list[MeasurementRecord]


class _LayerCovJob:
    """A layer's joint marginal (:class:`~inswind.estimators.marginals.JointJob`) with what
    its mean covariance and the live guard's test take from the estimate it was started
    at (the keys' east/north rows; the constants' values, blocks and field, the time)."""

    def __init__(self, t0_ns: int, t1_ns: int, job: JointJob, rows: list[FloatArray],
                 guard: tuple[float, FloatArray, list[slice], Any] | None) -> None:
        self.t0_ns, self.t1_ns = t0_ns, t1_ns
        self.job, self.rows, self.guard = job, rows, guard
        self.failed = False
        self.started = False  # past the frame that closed the layer
        self.skipped = 0  # heavy frames passed without a step (:meth:`_FixedLag._advance_cov`)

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
        P = _mean_cov(joint, rows)
        nv = 3 * len(rows)
        if guard is not None and self.guard is not None and joint.shape[0] > nv:
            t_s, g_hat, blocks, field = self.guard
            C_wg = sum(r @ joint[3 * i:3 * i + 3, nv:] for i, r in enumerate(rows)) / len(rows)
            P = guard.check(self.t0_ns, self.t1_ns, t_s, g_hat, joint[nv:, nv:],
                            np.asarray(C_wg), P, blocks, field)
        return P


class _FixedLag:
    """Fixed-lag engine: smoother, window bookkeeping, fallback.

    ``publish=False``: the batch's initialiser (:class:`_Batch`): no layer is emitted and
    no layer covariance kept; each keyframe's estimate as it leaves the window (its final
    one) and the flight constants' last estimate are collected in ``finals``.
    """

    def __init__(self, est: FactorGraphEstimator, publish: bool = True) -> None:
        self.est = est
        self.publish = publish
        self.finals = gtsam.Values()
        self.cfg = est.cfg
        self.b = est.builder
        self.smoother: Any = self._new_incremental()
        self.kind = "incremental"
        self.window: deque[_WindowEntry] = deque()
        self.buffer: deque[tuple[float, GraphIncrement]] = deque()
        self.estimate: gtsam.Values | None = None
        # update costs (s) of the last 3600 keyframes, a preallocated ring (28.8 kB: a
        # deque of float objects grew by ~0.1 MB over the first hour)
        self._times = np.zeros(3600)
        self._n_times = 0
        self.fallbacks = 0
        self.last_error = ""
        self._phase_s: float | None = None
        self._n_updates = 0
        # the layer covariances (only for a smoother that publishes its layers)
        self.cov = ConsistentMarginals(self.b.global_keys()) if publish else None
        self._cov_s = 0.0
        # provisional layers whose joint marginal is spread over frames
        # (covariance_spread_frames, :meth:`_to_shadow`): a probe builder (the same layers,
        # no covariance) tells which sample closes a layer; the shadow builder's samples
        # wait, in order, until the jobs of the layers they close are done
        self._probe: LayerBuilder | None = None
        self._held: deque[tuple[Keyframe, gtsam.Pose3, FloatArray, list[_LayerCovJob]]] = (
            deque())
        self._ready: dict[tuple[int, int], FloatArray | None] = {}
        self._capture_folds = 0  # _capture calls that folded final keyframes
        self._last_block = -math.inf
        gcfg = self.cfg.layer.live_guard
        self.guard = (LiveGuard(gcfg) if gcfg.enabled and self.cov is not None
                      and self.b.global_keys() else None)

    def _isam_params(self) -> gtsam.ISAM2Params:
        p = gtsam.ISAM2Params()
        p.setFactorization("QR")
        c = self.cfg
        thr = gtsam.ISAM2ThresholdMap()  # per variable type; every key's char must be in it
        thr.insert(("x", np.array([c.relinearize_threshold] * 3
                                  + [c.relinearize_position_m] * 3)))  # Pose3: [rot, pos]
        thr.insert(("v", np.full(3, c.relinearize_velocity_mps)))
        thr.insert(("b", np.full(6, c.relinearize_threshold)))
        for key in self.b.global_keys():  # the flight constants (graph.py), by their size
            ch = chr(gtsam.Symbol(key).chr())
            thr.insert((ch, np.full(len(self.b.global_sigmas(key)), c.relinearize_threshold)))
        p.setRelinearizeThreshold(thr)
        p.relinearizeSkip = self.cfg.relinearize_skip
        p.findUnusedFactorSlots = True
        return p

    def _new_incremental(self) -> Any:
        return gtsam.IncrementalFixedLagSmoother(self.cfg.lag_s, self._isam_params())

    # -- updates ---------------------------------------------------------------------------
    def _sonde_phase(self) -> float:
        """A number in [0, 1) fixed per sonde by its ids (CRC-32: the same live and in
        replay), used to spread periodic work of sondes switched on in the same second."""
        ids = f"{self.est._station_id}/{self.est._sonde_id}".encode()
        return (zlib.crc32(ids) % 1000) / 1000.0

    def add(self, inc: GraphIncrement) -> list[LayerWind]:
        t0 = time.perf_counter()
        if self._n_updates == 0 and self.cfg.relinearize_skip > 1:
            # iSAM2 relinearises on every relinearize_skip-th update, counted from the
            # smoother's first: empty updates shift that count by a per-sonde phase, so a
            # station's sondes switched on in the same second do not all relinearise in
            # the same second (measured: 120 identical flights, p99 ack latency ~1 s in
            # the seconds where they did). Half a period away from the sonde's
            # marginalisation blocks (:meth:`_block`), so the two never share an update.
            phase = (self._sonde_phase() + 0.5) % 1.0
            for _ in range(int(phase * self.cfg.relinearize_skip)):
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
        try:  # an update can succeed and leave a system the estimate cannot be solved from
            est = self.smoother.calculateEstimate()
        except (RuntimeError, IndexError, ValueError) as exc:
            self._fallback(inc, exc)
            est = self.smoother.calculateEstimate()
        self.estimate = est
        t_now = max(ts.values()) if ts else (self.window[-1].kf.t_s if self.window else 0.0)
        self.buffer.append((t_now, inc))
        keep_s = self.cfg.lag_s + self.cfg.marginalize_every_s + 10.0
        while self.buffer and self.buffer[0][0] < t_now - keep_s:
            self.buffer.popleft()
        out: list[LayerWind] = []
        if inc.keyframe is not None:
            kf = inc.keyframe
            self.window.append(_WindowEntry(kf, list(inc.records)))
            self.b.set_latest(kf.index, est.atPose3(kf.x), est.atVector(kf.v),
                              est.atConstantBias(kf.b))
        if not self.publish:
            pass
        elif inc.launch_t_ns is not None and self.est._shadow is not None:
            for e in self.window:
                if e.kf.t_ns >= inc.launch_t_ns:
                    self._to_shadow(e.kf, est.atPose3(e.kf.x), est.atVector(e.kf.v))
        elif (inc.keyframe is not None and self.est._shadow is not None
              and not inc.keyframe.prelaunch):
            kf = inc.keyframe
            self._to_shadow(kf, est.atPose3(kf.x), est.atVector(kf.v))
        folded, marginalised = self._capture_folds, self._marginalised(t_now)
        out += self._capture(t_now)
        if self._held:  # a frame that marginalises or folds (the heavy ones) defers steps
            self._advance_cov(heavy=marginalised or self._capture_folds > folded)
        if inc.keyframe is not None:
            self._times[self._n_times % self._times.size] = time.perf_counter() - t0
            self._n_times += 1
        return out

    def _block(self, t_s: float) -> float:
        """The smoother's timestamp of a key at ``t_s``: rounded down to its block.

        Blocks start at ``phase + n * marginalize_every_s`` with a phase fixed per sonde
        by its ids (CRC-32, so the same in live and replay): a station running many
        sondes that were switched on in the same second does not marginalise all of them
        in the same second (a marginalising update costs ~5x an ordinary one).
        """
        b = self.cfg.marginalize_every_s
        if b <= 0.0:
            return t_s
        if self._phase_s is None:
            self._phase_s = self._sonde_phase() * b
        return self._phase_s + b * math.floor((t_s - self._phase_s) / b + 1e-9)

    def _capture(self, t_now: float, everything: bool = False) -> list[LayerWind]:
        """Final estimates of keyframes that the next update will marginalise.

        The smoother marginalises keys stamped before ``latest stamp - lag_s``; the next
        update's latest stamp is that of ``t_now + spacing`` (stamps: :meth:`_block`).
        """
        spacing = (1.0 / self.cfg.keyframe_rate_hz if self.b.launch_t_ns is not None
                   else self.cfg.prelaunch_keyframe_s)
        limit = self._block(t_now + spacing + 0.25) - self.cfg.lag_s
        out: list[LayerWind] = []
        est = self.estimate
        assert est is not None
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
                out += self.est._emit(kf, est.atPose3(kf.x), est.atVector(kf.v),
                                      self.est._final, record=True)
        if final and self.cov is not None:
            self._capture_folds += 1
            t0 = time.perf_counter()
            try:
                self.cov.finalise(final, est)
            except (RuntimeError, IndexError, ValueError) as exc:
                # cannot fold: the smoother's own marginals from here on (counted)
                self.cov = None
                self.est.diagnostics["covariance_error"] = (
                    f"{type(exc).__name__}: {str(exc)[:200]}")
            self._cov_s += time.perf_counter() - t0
        return out

    def finish(self) -> None:
        inc = self.b.flush_pending()
        if inc.factors.size() > 0:
            try:
                self.smoother.update(inc.graph(), inc.values, {})
            except (RuntimeError, IndexError, ValueError) as exc:
                self._fallback(inc, exc)
            self.estimate = self.smoother.calculateEstimate()
        self._advance_cov(everything=True)
        if self.publish and self.est._shadow is not None:
            self.est._shadow.flush()
        if self.estimate is not None:
            self._capture(0.0, everything=True)
            if not self.publish:
                glob = [k for k in self.b.global_keys() if self.estimate.exists(k)]
                self.finals.insert(self.estimate.extract(glob))
        if self.publish and self.est._final is not None:
            self.est._final.flush()

    # -- covariance --------------------------------------------------------------------------
    def layer_cov(self, t0_ns: int, t1_ns: int) -> FloatArray | None:
        """The layer ``[t0_ns, t1_ns]``'s mean covariance: a spread job's result
        (:meth:`_to_shadow`) if there is one, else the joint marginal at the current
        estimate, now."""
        if (t0_ns, t1_ns) in self._ready:
            return self._ready.pop((t0_ns, t1_ns))
        job = self._cov_job(t0_ns, t1_ns, 1)
        if job is None:
            return None
        t0 = time.perf_counter()
        job.run()
        self._cov_s += time.perf_counter() - t0
        return job.result(self.guard)

    def _cov_job(self, t0_ns: int, t1_ns: int, steps: int) -> _LayerCovJob | None:
        """The joint marginal of the layer's velocity keys (and, with the guard, the flight
        constants) at the current estimate, to be done in ``steps`` steps."""
        est = self.estimate
        if est is None or self.cov is None:
            return None
        kfs = [e.kf for e in self.window if t0_ns <= e.kf.t_ns <= t1_ns and est.exists(e.kf.v)]
        if not kfs:
            return None
        sel = _select(kfs, self.cfg.covariance_keys_per_layer)
        gkeys = ([k for k in self.b.global_keys() if est.exists(k)]
                 if self.guard is not None else [])
        try:
            job = self.cov.start([kf.v for kf in sel] + gkeys, est, steps)
        except (RuntimeError, IndexError, ValueError):
            return None
        rows = [_n_rows(self.b.origin, np.asarray(est.atPose3(kf.x).translation()))[0]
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
        return _LayerCovJob(t0_ns, t1_ns, job, rows, guard)

    def _to_shadow(self, kf: Keyframe, pose: gtsam.Pose3, vel: FloatArray) -> None:
        """A keyframe's wind into the provisional layers.

        With ``covariance_spread_frames = n > 0`` the sample goes first into a probe
        builder (the same layers without covariances); each layer it closes starts a
        joint-marginal job at this estimate, one step per later frame
        (:meth:`_advance_cov`; a frame whose update marginalises or that folds final
        keyframes into the prior, the heaviest of the others, is skipped, at most twice
        per job), and the provisional builder gets the sample once those jobs are done:
        the layer appears ``n`` to ``n + 2`` frames after the frame that closed it, with
        the covariance it would have had in that frame (up to rounding).
        """
        n = self.cfg.covariance_spread_frames
        shadow = self.est._shadow
        assert shadow is not None
        if n <= 0:
            self.est._emit(kf, pose, vel, shadow, record=False)
            return
        if self._probe is None:
            self._probe = LayerBuilder(self.est.name, self.cfg.layer, shadow.z_launch_m)
        closed = self.est._emit(kf, pose, vel, self._probe, record=False)
        jobs = [j for j in (self._cov_job(lw.t_start_ns, lw.t_end_ns, n) for lw in closed)
                if j is not None]
        if jobs or self._held:
            self._held.append((kf, pose, vel, jobs))
        else:
            self.est._emit(kf, pose, vel, shadow, record=False)

    def _marginalised(self, t_now: float) -> bool:
        """Whether this update's latest stamp started a new block (:meth:`_block`): the
        smoother marginalised the keys that left the lag."""
        block = self._block(t_now)
        new, self._last_block = block != self._last_block, block
        return new

    def _advance_cov(self, everything: bool = False, heavy: bool = False) -> None:
        """One step of every held layer's job (``everything``: all of them; ``heavy``: a
        frame that marginalised or folded, which a job skips, at most twice), then the
        held samples whose jobs are done into the provisional builder, in order."""
        t0 = time.perf_counter()
        for _, _, _, jobs in self._held:
            for j in jobs:
                if everything:
                    j.run()
                elif not j.started:  # the frame that closed the layer: the snapshot only
                    j.started = True
                elif heavy and j.skipped < 2 and not j.done:
                    j.skipped += 1
                else:
                    j.step()
        self._cov_s += time.perf_counter() - t0
        shadow = self.est._shadow
        while self._held and all(j.done for j in self._held[0][3]):
            kf, pose, vel, jobs = self._held.popleft()
            for j in jobs:  # the guard's tests in the order of the layers
                self._ready[(j.t0_ns, j.t1_ns)] = j.result(self.guard)
            if shadow is not None:
                self.est._emit(kf, pose, vel, shadow, record=False)
            self._ready.clear()

    # -- fallback ----------------------------------------------------------------------------
    def _fallback(self, inc: GraphIncrement, exc: BaseException) -> None:
        """Rebuild the window in a new smoother after a failure.

        The window's factors (kept in ``self.buffer``) whose variables are all still in the
        window are re-added, with the last estimates as values and priors on the oldest
        keyframe (loose: 0.02 rad, 50 m, 2 m/s, the bias power-up sigmas) standing in for
        the marginalised past. The first two failures re-seed an
        ``IncrementalFixedLagSmoother`` (fast); from the third on, a
        ``BatchFixedLagSmoother`` (Levenberg-Marquardt on the window each update, ~60 ms).
        """
        self.fallbacks += 1
        self.est.diagnostics["smoother_fallbacks"] = self.fallbacks
        self.last_error = f"{type(exc).__name__}: {str(exc)[:200]}"
        self.est.diagnostics["smoother_last_error"] = self.last_error
        prev = self.estimate if self.estimate is not None else gtsam.Values()
        window_kfs = [e.kf for e in self.window]
        if inc.keyframe is not None:
            window_kfs = window_kfs + [inc.keyframe]
        keys: set[int] = set(self.b.global_keys())
        for kf in window_kfs:
            keys.update((kf.x, kf.v, kf.b))
        values = gtsam.Values()
        for k in keys:
            if prev.exists(k):
                _copy_value(values, prev, k)
            elif inc.values.exists(k):
                _copy_value(values, inc.values, k)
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
            self.smoother = gtsam.BatchFixedLagSmoother(self.cfg.lag_s, lm)
            self.kind = "batch"
        self.smoother.update(graph, values, {k: self._block(v) for k, v in ts.items()})

    def diagnostics(self) -> dict[str, float | int | str | None]:
        t = self._times[:min(self._n_times, self._times.size)] * 1e3
        d: dict[str, float | int | str | None] = {"smoother": self.kind,
                                                   "smoother_fallbacks": self.fallbacks}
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


def _copy_value(dst: gtsam.Values, src: gtsam.Values, key: int) -> None:
    """Insert ``src``'s value of ``key`` into ``dst`` (pose, bias or vector by its symbol)."""
    c = chr(gtsam.Symbol(key).chr())
    if c == "x":
        dst.insert(key, src.atPose3(key))
    elif c == "b":
        dst.insert(key, src.atConstantBias(key))
    else:
        dst.insert(key, src.atVector(key))


# --- replay: whole-flight batch -----------------------------------------------------------------
class _Batch:
    """Batch engine: buffers the whole graph, solves it in :meth:`finish`."""

    def __init__(self, est: FactorGraphEstimator) -> None:
        self.est = est
        self.cfg = est.cfg
        self.b = est.builder
        self.graph = gtsam.NonlinearFactorGraph()
        self.values = gtsam.Values()
        self.kfs: list[Keyframe] = []
        self.records: list[tuple[int, MeasurementRecord]] = []  # (graph index, record)
        self.imu: dict[int, tuple[gtsam.ImuFactor, gtsam.PreintegrationParams]] = {}
        self.marginals: QrMarginals | None = None
        self.result: gtsam.Values | None = None
        self.stats: dict[str, float | int | str | None] = {}
        self.live = _FixedLag(est, publish=False)  # the initialiser (:meth:`_initialise`)

    def _add_factor(self, f: gtsam.NonlinearFactor) -> int:
        self.graph.add(f)
        return self.graph.size() - 1

    def add(self, inc: GraphIncrement) -> list[LayerWind]:
        self.live.add(inc)
        for i in range(inc.factors.size()):
            self._add_factor(inc.factors.at(i))
        for r in inc.records:
            self.records.append((self._add_factor(r.factor), r))
        self.values.insert(inc.values)
        if inc.keyframe is not None:
            self.kfs.append(inc.keyframe)
            if inc.imu is not None:
                self.imu[inc.keyframe.index] = inc.imu
        return []

    # -- solve -------------------------------------------------------------------------------
    def finish(self) -> None:
        t_start = time.perf_counter()
        inc = self.b.flush_pending()
        for i in range(inc.factors.size()):
            self._add_factor(inc.factors.at(i))
        if not self.kfs:
            return
        est, p_eval = self._initialise()
        t_init = time.perf_counter()
        # elimination order: nested dissection of the keyframe chain, flight constants
        # last (keyframe_dissection_ordering: 125 ms per step instead of COLAMD's 159 ms)
        ordering = keyframe_dissection_ordering([int(k) for k in est.keys()])
        # a few iterations bring the positions near the solution; gravity and the model
        # field are then re-evaluated there and the same solve continues (one refresh
        # costs no separate convergence tail)
        iters = trials = refreshes = 0

        def solver(lam: float = 1e-4) -> LevenbergMarquardt:
            return LevenbergMarquardt(self._split_graph(), ordering=ordering,
                                      velocity_tol_mps=self.cfg.batch_velocity_tol_mps,
                                      # from the live estimates, near the solution:
                                      # identity damping takes full Gauss-Newton steps
                                      scaling="identity", lambda_initial=lam)

        def solve(lm: LevenbergMarquardt, est_: gtsam.Values, n: int) -> gtsam.Values:
            nonlocal iters, trials
            out, info_ = lm.run(est_, n)
            iters += int(info_["iterations"])
            trials += int(info_["trials"])
            self.stats["batch_qr_fallbacks"] = int(self.stats.get("batch_qr_fallbacks") or 0
                                                   ) + int(info_["qr_fallbacks"])
            self.stats["batch_error"] = info_["error"]
            return out

        def maybe_refresh(est_: gtsam.Values) -> bool:
            nonlocal p_eval, refreshes
            shift = max(float(np.linalg.norm(np.asarray(est_.atPose3(kf.x).translation())
                                             - p_eval[kf.index])) for kf in self.kfs)
            self.stats["batch_max_shift_m"] = shift
            if refreshes >= self.cfg.batch_refresh_passes or (
                    shift < self.cfg.batch_refresh_min_shift_m):
                return False
            p_eval = self._refresh(est_)
            refreshes += 1
            return True

        # a refresh re-makes factors (a new system: a new solver); without one the same
        # solver continues where it stopped (its damping and scaling kept)
        lm = solver()
        est = solve(lm, est, 3)       # positions near the solution,
        if maybe_refresh(est):        # gravity and field re-evaluated there,
            lm = solver(lm.lam)
        est = solve(lm, est, self.cfg.batch_max_iterations)
        if maybe_refresh(est):        # and once more if the solve still moved them
            est = solve(solver(lm.lam), est, 5)
        del lm  # its damping rows (~9 MB per lambda) are not needed by the marginals
        t_solve = time.perf_counter()
        self.result = est
        # the marginals at the solution need every factor linearised there: the
        # linearised pressure-height factors made at an earlier position (their row is
        # the ellipsoid normal at that position, up to 0.3 mrad off the vertical at the
        # solution, a horizontal information no sensor carries) are re-made at it.
        # Measured (benchmarks/fgo_seeds.py short, seeds 1-6, batch, layers below
        # 150 m/s): median NEES 5.24 -> 4.95, coverage 53 -> 56 %, the winds unchanged;
        # re-making the magnetometer factors (model field) and gravity too changed
        # nothing more (positions moved < batch_refresh_min_shift_m since they were made)
        for i, r in self.records:
            if r.kind == "baro" and r.make is not None:
                r.p_t = np.asarray(est.atPose3(X(r.keyframe)).translation())
                r.factor = r.make(r.scale, r.p_t)
                self.graph.replace(i, r.factor)
        try:
            self.marginals = QrMarginals(self._split_graph(), est, ordering)
        except RuntimeError as exc:
            self.marginals = None
            self.stats["marginals_error"] = f"{type(exc).__name__}: {str(exc)[:120]}"
        t_marg = time.perf_counter()
        launch = self.b.launch_t_ns
        if launch is not None:
            for kf in self.kfs:
                if kf.t_ns >= launch:
                    self.est._emit(kf, est.atPose3(kf.x), est.atVector(kf.v), self.est._final,
                                   record=True)
            if self.est._final is not None:
                self.est._final.flush()
        t_end = time.perf_counter()
        for kind in ("baro", "mag"):
            ss = [r.scale for _, r in self.records if r.kind == kind]
            if ss:
                self.stats[f"batch_scale_{kind}_median"] = float(np.median(ss))
        self.stats.update({
            "batch_keyframes": len(self.kfs), "batch_factors": int(self.graph.size()),
            "batch_lm_iterations": iters, "batch_lm_trials": trials,
            "batch_refreshes": refreshes,
            "batch_init_s": t_init - t_start, "batch_solve_s": t_solve - t_init,
            "batch_marginals_s": t_marg - t_solve, "batch_layers_s": t_end - t_marg,
            "batch_total_s": t_end - t_start,
        })

    def _split_graph(self) -> gtsam.NonlinearFactorGraph | SplitGraph:
        """The graph with its magnetometer factors as one vectorised block (same system,
        :mod:`inswind.estimators.mag_block`; measured on the paper-part hour: 96 -> 65 ms
        per linearisation, 39 -> 22 ms per error evaluation), or the graph itself when it
        has no such factors."""
        idx, params = [], []
        for i, r in self.records:
            if r.mag_params is not None and r.p_t is not None:
                idx.append(i)
                params.append(r.mag_params(r.scale, r.p_t))
        if not params:
            return self.graph
        try:
            block = MagnetometerBlock(params)
        except ValueError:  # mixed keys or kernels: leave the graph as it is
            return self.graph
        return SplitGraph(self._graph_without(set(idx)), block)

    def _graph_without(self, skip: set[int]) -> gtsam.NonlinearFactorGraph:
        """The graph's factors except those at the indexes ``skip`` (shared, not copied)."""
        rest = gtsam.NonlinearFactorGraph()
        for i in range(self.graph.size()):
            if i not in skip:
                rest.add(self.graph.at(i))
        return rest

    def _initialise(self) -> tuple[gtsam.Values, dict[int, FloatArray]]:
        """The initial values of the whole-flight solve: the live smoother's (run over the
        same increments, :class:`_FixedLag` with ``publish=False``), each keyframe at its
        final fixed-lag estimate and the flight constants at their last one; a key the
        smoother lost (after a fallback) keeps the builder's prediction. Gravity and the
        measurement factors are then re-evaluated there (:meth:`_refresh`).

        A causal smoother started at the pre-launch alignment keeps the launch (the
        sonde's acceleration to the wind in the first minute) where a solve of the
        whole flight from open-loop predictions can settle in a basin near zero
        velocity; the whole-flight solve then only corrects the smoother's estimates."""
        self.live.finish()
        est = gtsam.Values(self.values)
        finals = self.live.finals
        keep = [int(k) for k in finals.keys() if est.exists(int(k))]
        if keep:
            est.update(finals.extract(keep))
        self.stats["batch_init_keys_from_live"] = len(keep)
        self.stats["batch_init_smoother_fallbacks"] = self.live.fallbacks
        self.live = None  # type: ignore[assignment]  # its iSAM2 holds the factors
        return est, self._refresh(est)

    def _refresh(self, est: gtsam.Values) -> dict[int, FloatArray]:
        """Gravity and the measurement factors (model field, pressure-height row)
        re-evaluated at the solution (adaptive scales kept)."""
        for k, (_, params) in self.imu.items():
            prev, kf = self.kfs[k - 1], self.kfs[k]
            p0 = np.asarray(est.atPose3(prev.x).translation())
            v0 = est.atVector(prev.v)
            params.n_gravity = self.b.gravity_t(p0 + 0.5 * (kf.t_s - prev.t_s) * v0)
        for i, r in self.records:
            if r.make is None:
                continue
            r.p_t = np.asarray(est.atPose3(X(r.keyframe)).translation())
            r.factor = r.make(r.scale, r.p_t)
            self.graph.replace(i, r.factor)
        return {kf.index: np.asarray(est.atPose3(kf.x).translation()) for kf in self.kfs}

    def layer_cov(self, t0_ns: int, t1_ns: int) -> FloatArray | None:
        if self.marginals is None or self.result is None:
            return None
        kfs = [kf for kf in self.kfs if t0_ns <= kf.t_ns <= t1_ns]
        if not kfs:
            return None
        sel = _select(kfs, self.cfg.covariance_keys_per_layer)
        try:
            joint = self.marginals.joint([kf.v for kf in sel])
        except RuntimeError:
            return None
        rows = [_n_rows(self.b.origin, np.asarray(self.result.atPose3(kf.x).translation()))[0]
                for kf in sel]
        return _mean_cov(joint, rows)

    def diagnostics(self) -> dict[str, float | int | str | None]:
        return dict(self.stats)
