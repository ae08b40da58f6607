"""The protocol between the estimator facade and its engines, and what they share.

An engine (:class:`~inswind.estimators.fgo.live.FixedLagEngine`,
:class:`~inswind.estimators.fgo.batch.BatchEngine`) takes the graph increments of the
builder and returns estimates; it never sees a layer builder. The facade
(:class:`~inswind.estimators.fgo.estimator.FactorGraphEstimator`) turns the keyframe
states it gets back into layer winds and asks the engine for a layer's covariance when
a layer completes. One frame's cycle::

    upd = engine.add(inc)       # solve; upd.provisional: states to show now
    ... provisional layers from upd.provisional (may call engine.layer_cov) ...
    fin = engine.settle()       # fin.final: states that are final from now on
    ... final layers from fin.final ...

and at the end of the flight ``engine.finish()`` (its ``final``: the batch's whole
solution), the provisional layers flushed, then ``engine.settle(everything=True)``. The
split between ``add`` and ``settle`` is what lets a provisional layer's covariance be
taken while all of its keys are still in the live window.

A provisional layer's covariance can be spread over the following frames: the facade
starts it with ``engine.start_layer_cov`` when a layer closes (after ``add``, at that
frame's estimate; ``None``: the engine does not spread, ask ``layer_cov`` now), the
engine advances the started ones in its later ``settle`` calls (all of them in
``finish``), and once a job is ``done`` the facade hands it back with
``engine.release_layer_covs`` just before it feeds the layer's closing state to its
provisional layer builder, whose ``layer_cov`` calls then return the jobs' results.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.estimators.fgo import factors as fac
from inswind.estimators.fgo.records import GraphIncrement, Keyframe
from inswind.models import geodesy

__all__ = ["KeyframeState", "EngineUpdate", "Engine", "PendingCov", "select_keyframes",
           "mean_cov", "en_rows_at"]

FloatArray = NDArray[np.float64]
Diagnostics = dict[str, float | int | str | None]


@dataclass(frozen=True)
class KeyframeState:
    """One keyframe's estimate: pose ``(C_tb, p_t)`` and velocity ``v_t`` (m/s, ``t``)."""

    kf: Keyframe
    pose: gtsam.Pose3
    vel: FloatArray


@dataclass
class EngineUpdate:
    """What one engine call returns: keyframe states, provisional and final, in time
    order (post-launch keyframes only)."""

    provisional: list[KeyframeState] = field(default_factory=list)
    final: list[KeyframeState] = field(default_factory=list)


class PendingCov(Protocol):
    """A layer covariance started by :meth:`Engine.start_layer_cov`, done over frames."""

    @property
    def done(self) -> bool:
        """Whether its result is ready (or it failed: ``layer_cov`` then gives None)."""
        ...


class Engine(Protocol):
    """A factor-graph solver fed by :class:`~inswind.estimators.fgo.builder.GraphBuilder`."""

    def add(self, inc: GraphIncrement) -> EngineUpdate:
        """Take one increment (and solve, live); return the states to show now."""
        ...

    def settle(self, everything: bool = False) -> EngineUpdate:
        """Return the states that became final since the last call (``everything``: all
        that remain, at the end of the flight)."""
        ...

    def finish(self) -> EngineUpdate:
        """End of the data: the last solve (batch: the whole flight's, its states final)."""
        ...

    def layer_cov(self, t0_ns: int, t1_ns: int) -> FloatArray | None:
        """2x2 east/north covariance (m^2/s^2) of the mean wind of the keyframes in
        ``[t0_ns, t1_ns]``; None when the engine cannot give one."""
        ...

    def start_layer_cov(self, t0_ns: int, t1_ns: int) -> PendingCov | None:
        """Start that layer's covariance at the current estimate, to be done over the
        next frames' ``settle`` calls; None when the engine does not spread it (or
        cannot give one: ``layer_cov`` says which)."""
        ...

    def release_layer_covs(self, jobs: list[PendingCov]) -> None:
        """The results of these done jobs (in their order) are what ``layer_cov``
        returns for their layers next."""
        ...

    def layer_flagged(self, t0_ns: int, t1_ns: int) -> bool:
        """Whether a consistency test flagged that layer."""
        ...

    def diagnostics(self) -> Diagnostics:
        """Counters and timings (merged into the profile's diagnostics)."""
        ...


def en_rows_at(origin: fac.TangentOrigin, p_t: FloatArray
               ) -> tuple[FloatArray, float, float, float]:
    """East and north rows (2x3) of ``C_tn^T`` at ``p_t`` (m, ``t``) and its geodetic
    position ``(lat_rad, lon_rad, h_m)``."""
    lat, lon, h = origin.geodetic(p_t)
    return geodesy.en_rows(origin.C_et, lat, lon), lat, lon, h


def select_keyframes(kfs: list[Keyframe], k_max: int) -> list[Keyframe]:
    """At most ``k_max`` keyframes spread evenly through ``kfs`` (first and last kept)."""
    if len(kfs) <= k_max:
        return kfs
    idx = np.unique(np.round(np.linspace(0, len(kfs) - 1, k_max)).astype(int))
    return [kfs[i] for i in idx]


def mean_cov(joint: FloatArray, rows: list[FloatArray]) -> FloatArray:
    """``(1/k^2) sum_ij C_i Sigma_ij C_j^T``: the 2x2 east/north covariance (m^2/s^2) of
    the mean of ``k`` velocities from their (3k, 3k) joint covariance in ``t``, with
    ``C_i = rows[i]`` the east and north rows (:func:`en_rows_at`) at keyframe ``i``."""
    k = len(rows)
    P = np.zeros((2, 2))
    for i in range(k):
        for j in range(k):
            P += rows[i] @ joint[3 * i:3 * i + 3, 3 * j:3 * j + 3] @ rows[j].T
    P /= k * k
    return 0.5 * (P + P.T)
