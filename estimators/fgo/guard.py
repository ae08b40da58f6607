"""The live smoother's consistency guard (:class:`LiveGuard`, docs/live-smoother.md)."""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from inswind.estimators.layers import LiveGuardConfig

__all__ = ["LiveGuard"]

FloatArray = NDArray[np.float64]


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
    estimate only approximately (the window smooths the last ``live.lag_s``). The measured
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
