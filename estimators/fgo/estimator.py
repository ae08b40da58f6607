"""The factor-graph wind estimator (name ``"fgo"``): INS + pressure altitude + magnetometer.

:class:`FactorGraphEstimator` is the facade of the package
(:class:`~inswind.estimators.base.StreamingWindEstimator`): the builder
(:class:`~inswind.estimators.fgo.builder.GraphBuilder`, the same code for both modes)
turns frames into graph increments, an engine (:class:`~inswind.estimators.fgo.engine.
Engine`) solves them and returns keyframe states, and the facade owns the layer builders
that turn those states into layer winds:

``mode="fixed_lag"`` (live, :class:`~inswind.estimators.fgo.live.FixedLagEngine`)
    A keyframe's estimate is final when it is about to leave the smoother's window: only
    then does its wind sample enter the final layer builder, so :meth:`FactorGraphEstimator.push`
    returns layers built from final estimates, and :meth:`~FactorGraphEstimator.snapshot`
    adds the provisional layers.
``mode="batch"`` (replay, :class:`~inswind.estimators.fgo.batch.BatchEngine`)
    ``push`` buffers (returns ``[]``); ``finish`` solves the whole flight and builds every
    layer from the solution, with covariances from its joint marginals.

Winds. A keyframe's wind sample is its velocity rotated from ``t`` to the local-level
``n`` at the sonde, ``v_n = C_tn^T v_t`` (u east, v north); its layer mean covariance is
``(1/k^2) sum_ij C_i Sigma_ij C_j^T`` over up to ``graph.covariance_keys_per_layer`` velocity
keys spread through the layer (``Sigma_ij`` blocks of their joint marginal, ``C_i`` the
2x3 east/north rows of ``C_tn^T`` at key ``i``). In live mode the joint marginal is taken
at the estimate of the frame that completes the layer (so all of the layer's keys are
still in the window when the layer is shorter than the lag), and is cached for the final
layer builder fed as estimates leave the window; a final layer without a cached
covariance asks the engine again. Its work is spread over the next
``live.covariance_spread_frames`` frames: a *probe* layer builder (the same layers, no
covariance) tells which keyframe closes a layer, the engine starts the layer's joint
marginal then (:meth:`~inswind.estimators.fgo.engine.Engine.start_layer_cov`), and the
keyframe's state waits, in order, until it is done before it enters the *provisional*
layer builder, which publishes the layer. The live consistency guard
(:class:`~inswind.estimators.fgo.guard.LiveGuard`, ``LayerConfig.live_guard``,
docs/live-smoother.md) flags a layer whose flight constants moved more than the
information gained allows, and every later one, ``unusable`` and inflates its covariance.

Known limitations
-----------------
* The graph has no states for g-sensitivity, nonlinearity or the temperature dependence
  of biases beyond a random walk (:class:`~inswind.estimators.fgo.noise.SensorNoise`);
  IMU scale factor and misalignment are variables through the bias evolution with the
  interval's mean input (:mod:`inswind.estimators.fgo.builder`), which neglects their
  effect of the input's variation inside one keyframe interval.
* Gravity is evaluated at the estimate (its position Jacobian, the Schuler coupling, is
  ignored; see :mod:`inswind.estimators.fgo.builder`); the model field is too, with its
  position Jacobian in the magnetometer factor (``FactorGraphConfig.graph.mag_field_gradient``).
* GTSAM's Coriolis correction uses the interval's start velocity: with the pendulum the
  velocity changes by up to ~1 m/s within a second, an error of 2 omega_ie x dv/2, up to
  7e-5 m/s^2 in one interval, zero-mean over swings.
* With error-free simulated sensors a slow drift of ~5e-8 m/s^3 remains (0.1 m/s after
  25 minutes) whose origin is not identified: the simulator's truth satisfies the t-frame
  navigation equation to 4e-6 m/s^2, the preintegrated rotation matches the increments to
  0.5 urad per interval.
* The live layer covariance is taken at the estimate of the frame that completes the
  layer (no later data), so it is at least the smoothed one; the provisional layer
  appears ``live.covariance_spread_frames`` to two more frames later; a layer longer
  than the lag uses only its keys still in the window.

Nothing here reads truth.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.base import FlightProfile, LayerWind
from inswind.estimators.fgo.batch import BatchEngine
from inswind.estimators.fgo.builder import GraphBuilder
from inswind.estimators.fgo.config import FactorGraphConfig
from inswind.estimators.fgo.engine import Engine, KeyframeState, PendingCov, en_rows_at
from inswind.estimators.fgo.live import FixedLagEngine
from inswind.estimators.fgo.records import Keyframe
from inswind.estimators.layers import LayerBuilder
from inswind.models import geodesy

__all__ = ["ESTIMATOR_NAME", "FactorGraphEstimator", "WindSample"]

ESTIMATOR_NAME = "fgo"
FloatArray = NDArray[np.float64]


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
        # the layer builders: final layers, and (live) the provisional ones
        self._final: LayerBuilder | None = None
        self._shadow: LayerBuilder | None = None
        # live, live.covariance_spread_frames > 0: the probe builder (the provisional
        # layers without covariances), and the provisional states waiting for the
        # covariance jobs of the layers they close
        self._probe: LayerBuilder | None = None
        self._held: deque[tuple[KeyframeState, list[PendingCov]]] = deque()
        self._finished: FlightProfile | None = None
        self._last_t_ns = 0
        self._cov_cache: dict[tuple[int, int], FloatArray] = {}
        self._timings: dict[str, float | int | str | None] = {}
        self._last_layer_cov: FloatArray | None = None
        self.diagnostics: dict[str, float | int | str | None] = {
            "mode": config.mode, "keyframes": 0, "smoother_fallbacks": 0,
            "layer_cov_fallbacks": 0, "frames": 0, "frames_out_of_order": 0,
        }
        self._engine: Engine = (FixedLagEngine(config, self.builder)
                                if config.mode == "fixed_lag"
                                else BatchEngine(config, self.builder))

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
                if self.cfg.live.covariance_spread_frames > 0:
                    self._probe = LayerBuilder(self.name, self.cfg.layer, z_launch)
        upd = self._engine.add(inc)
        self._to_shadow(upd.provisional)
        out = self._add_states(self._engine.settle().final, self._final, record=True)
        self._release_held()
        return out

    def finish(self) -> FlightProfile:
        if self._finished is None:
            t0 = time.perf_counter()
            upd = self._engine.finish()
            t1 = time.perf_counter()
            self._release_held()
            if self._shadow is not None:
                self._shadow.flush()
            final = upd.final + self._engine.settle(everything=True).final
            self._add_states(final, self._final, record=True)
            if self._final is not None:
                self._final.flush()
            if "batch_total_s" in self._engine.diagnostics():  # the batch solved
                t2 = time.perf_counter()
                self._timings = {"batch_layers_s": t2 - t1, "batch_total_s": t2 - t0}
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

    def _add_states(self, states: list[KeyframeState], builder: LayerBuilder | None,
                    record: bool) -> list[LayerWind]:
        out: list[LayerWind] = []
        for s in states:
            out += self._emit(s.kf, s.pose, s.vel, builder, record)
        return out

    def _to_shadow(self, states: list[KeyframeState]) -> None:
        """Provisional states into the provisional layer builder; with a probe builder
        (``live.covariance_spread_frames > 0``) each layer a state closes there starts
        its covariance job in the engine, and the state waits (:meth:`_release_held`)."""
        for s in states:
            if self._probe is None:
                self._emit(s.kf, s.pose, s.vel, self._shadow, record=False)
                continue
            closed = self._emit(s.kf, s.pose, s.vel, self._probe, record=False)
            jobs = [j for j in (self._engine.start_layer_cov(lw.t_start_ns, lw.t_end_ns)
                                for lw in closed) if j is not None]
            if jobs or self._held:
                self._held.append((s, jobs))
            else:
                self._emit(s.kf, s.pose, s.vel, self._shadow, record=False)

    def _release_held(self) -> None:
        """The held provisional states whose layers' covariance jobs are done into the
        provisional layer builder, in order (their results released to the engine's
        ``layer_cov`` first)."""
        while self._held and all(j.done for j in self._held[0][1]):
            s, jobs = self._held.popleft()
            self._engine.release_layer_covs(jobs)
            self._emit(s.kf, s.pose, s.vel, self._shadow, record=False)

    def _emit(self, kf: Keyframe, pose: gtsam.Pose3, vel: FloatArray,
              builder: LayerBuilder | None, record: bool) -> list[LayerWind]:
        """Add one post-launch keyframe's wind to a layer builder (``record``: and keep
        it in :attr:`samples`)."""
        origin = self.builder.origin
        assert origin is not None
        rows, lat, lon, h = en_rows_at(origin, np.asarray(pose.translation()))
        uv = rows @ vel
        if record and self.cfg.keep_samples:
            w = float((geodesy.C_tn_scalar(origin.C_et, lat, lon).T @ vel)[2])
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
        return self._engine.layer_flagged(t0_ns, t1_ns)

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
        diag.update(self._timings)
        for k, a in self.builder.adaptive.items():
            diag[f"adaptive_scale_{k}"] = a.scale if self.cfg.noise.adaptive else 1.0
        return FlightProfile(station_id=self._station_id, sonde_id=self._sonde_id,
                             estimator=self.name, finished=finished,
                             launch_t_ns=self.builder.launch_t_ns, layers=layers,
                             levels=levels, diagnostics=diag)
