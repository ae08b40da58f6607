"""Joint marginal covariances for the factor graph's layer winds (pure math).

:class:`QrMarginals`: the batch's, of a whole graph at its solution, by one multifrontal
QR elimination. :class:`ConsistentMarginals`: the fixed-lag smoother's, of the flight so
far linearised at one consistent point (the window at the estimate, the past at its final
estimates, folded into a prior as it leaves the window).
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.estimators.fgo.mag_block import SplitGraph
from inswind.estimators.fgo.solver.levenberg_marquardt import keyframe_dissection_ordering

__all__ = ["ConsistentMarginals", "QrMarginals"]

FloatArray = NDArray[np.float64]


class QrMarginals:
    """Joint marginal covariances of a nonlinear graph at a solution, by QR.

    The graph (a ``NonlinearFactorGraph`` or a :class:`SplitGraph`) is linearised from
    Python (no callback copies, see :mod:`inswind.estimators.fgo.solver.levenberg_marquardt`) and
    eliminated once by multifrontal QR in the keyframe chain's nested-dissection order
    (:func:`keyframe_dissection_ordering`; GTSAM's ``Marginals`` uses Cholesky, which
    fails on the INS's nearly unobservable horizontal position). :meth:`joint` takes
    the keys' joint marginal from the Bayes tree (``GaussianBayesTree.joint``, its
    shortcuts eliminated by QR too) and inverts its information. Measured on the
    paper-part hour, 71 layer covariances: 0.23 s instead of 0.60 s with an ``ISAM2``
    holding the same factors (its own ordering, a deeper tree), equal to 1.2e-7 of each
    matrix's largest entry.
    """

    def __init__(self, graph: gtsam.NonlinearFactorGraph | SplitGraph,
                 values: gtsam.Values, ordering: gtsam.Ordering | None = None) -> None:
        """``ordering``: the elimination order if already made for these keys (default:
        :func:`keyframe_dissection_ordering` of ``values``)."""
        lin = graph.linearize(values)
        if ordering is None:
            ordering = keyframe_dissection_ordering([int(k) for k in values.keys()])
        self._tree = lin.eliminateMultifrontal(ordering, gtsam.EliminateQR)

    def joint(self, keys: list[int]) -> FloatArray:
        """Joint covariance (sum of key dims squared), blocks in ``keys`` order."""
        o = gtsam.Ordering()
        for k in keys:
            o.push_back(int(k))
        A, _ = self._tree.joint([int(k) for k in keys], gtsam.EliminateQR).jacobian(o)
        try:
            return np.asarray(np.linalg.inv(A.T @ A))
        except np.linalg.LinAlgError as exc:
            raise RuntimeError(f"joint marginal information is singular: {exc}") from exc


class ConsistentMarginals:
    """Joint marginals of a fixed-lag smoother's flight so far, linearised consistently.

    The smoother's own marginals (iSAM2's Bayes tree and its marginalisation prior) are
    taken at its linearisation point: each variable at the estimate it had when it was last
    relinearised (thresholds of 0.05 rad, 1 km, 100 m/s), the marginalised past at the
    points it had when it left the window. Consecutive keyframes linearised at mutually
    inconsistent points give the IMU factors' attitude Jacobians (which depend on
    ``R_i^T (v_j - v_i - g dt)`` and ``R_i^T (p_j - p_i - v_i dt - g dt^2 / 2)``) spurious
    components, and the weakly observed directions (the rotation about the magnetic field
    vector and, through gravity, the horizontal velocity) gain information no measurement
    carries (the observability inconsistency of fixed-lag smoothers; first-estimate
    Jacobians, [Huang] 2010).

    This class keeps its own linearisation, one point for every factor: a keyframe still
    in the window at the current estimate, a keyframe that left it at its *final* estimate
    (:meth:`finalise`; it never changes afterwards), the flight constants (hard iron, field
    error) at their estimate when first folded. Factors whose keyframes are all final are
    linearised there and folded, with the prior so far, into a Gaussian prior on the keys
    the remaining factors still need (the newest final keyframe and the flight constants),
    by partial QR elimination; the rest stay nonlinear (:meth:`add`). Memory stays bounded
    by the window. :meth:`joint` linearises the window's factors at the estimate and
    returns the QR joint marginal.

    [Huang] G. Huang, A. Mourikis, S. Roumeliotis, "Observability-based rules for designing
    consistent EKF SLAM estimators", IJRR 29(5), 2010.
    """

    def __init__(self, global_keys: list[int]) -> None:
        self._globals = {int(k) for k in global_keys}
        self._pending: list[tuple[gtsam.NonlinearFactor, tuple[int, ...]]] = []
        self._prior: list[gtsam.GaussianFactor] = []
        self._lin = gtsam.Values()  # final / first values of the keys the prior holds
        self._final: set[int] = set()  # final keys still in _lin (bounded by the window)
        self.dropped = 0  # factors that arrived after one of their keys was folded away

    def add(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """New factors (nonlinear, kept until all their keyframe keys are final)."""
        for i in range(graph.size()):
            f = graph.at(i)
            if f is not None:
                self._pending.append((f, tuple(int(k) for k in f.keys())))

    def finalise(self, keys: list[int], estimate: gtsam.Values) -> None:
        """Keys (of keyframes leaving the window) whose estimate is now final: fold every
        factor whose keys are all final or flight constants into the prior."""
        present = [int(k) for k in keys if estimate.exists(k)]
        for k in present:
            if self._lin.exists(k):
                self._lin.erase(k)
        new = present + [k for k in self._globals
                         if not self._lin.exists(k) and estimate.exists(k)]
        if new:  # one C++ copy, not key by key
            self._lin.insert(estimate.extract(sorted(new)))
        self._final.update(present)
        ready: list[gtsam.NonlinearFactor] = []
        keep: list[tuple[gtsam.NonlinearFactor, tuple[int, ...]]] = []
        for f, ks in self._pending:
            if all(k in self._final or k in self._globals for k in ks):
                if all(self._lin.exists(k) for k in ks):
                    ready.append(f)
                else:
                    self.dropped += 1
            elif all(k in self._final or k in self._globals or estimate.exists(k)
                     for k in ks):
                keep.append((f, ks))
            else:  # a key already folded away (or unknown): it cannot be linearised
                self.dropped += 1
        if not ready:
            return
        lin = gtsam.GaussianFactorGraph()
        for pf in self._prior:
            lin.push_back(pf)
        for f in ready:
            lf = f.linearize(self._lin)
            if lf is not None:
                lin.push_back(lf)
        needed = {k for _, ks in keep for k in ks} | self._globals
        in_graph: set[int] = set()
        for i in range(lin.size()):
            g = lin.at(i)
            if g is not None:
                in_graph.update(int(k) for k in g.keys())
        drop = [k for k in in_graph if k not in needed]
        if drop:
            order = gtsam.Ordering()
            for k in drop:
                order.push_back(k)
            _, rest = lin.eliminatePartialMultifrontal(order, gtsam.EliminateQR)
            lin = rest
            for k in drop:
                if self._lin.exists(k) and k not in self._globals:
                    self._lin.erase(k)
                self._final.discard(k)
        self._prior = [lin.at(i) for i in range(lin.size()) if lin.at(i) is not None]
        self._pending = keep

    def joint(self, keys: list[int], estimate: gtsam.Values) -> FloatArray:
        """Joint covariance of ``keys`` (blocks in that order): window factors linearised
        at ``estimate``, the prior at its own (final) point (:meth:`linearised`); the
        other variables eliminated by QR and the keys' information inverted
        (:meth:`marginal_of`; measured: equal to the whole graph's QR marginals at the
        same values to 5e-10 relative, ~6 ms per layer)."""
        return self.marginal_of(self.linearised(estimate), keys)

    def linearised(self, estimate: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """The flight so far as one linear system: the window's factors linearised at
        ``estimate`` (the folded keys at their own points), plus the folded prior."""
        values = gtsam.Values(self._lin)
        graph = gtsam.NonlinearFactorGraph()
        missing: set[int] = set()
        for f, ks in self._pending:
            missing.update(k for k in ks if not values.exists(k))
            graph.add(f)
        if missing:  # one C++ copy, not key by key
            values.insert(estimate.extract(sorted(missing)))
        lin = graph.linearize(values)
        for pf in self._prior:  # linear already, at self._lin (= values on its keys)
            lin.push_back(pf)
        return lin

    @staticmethod
    def marginal_of(lin: gtsam.GaussianFactorGraph, keys: list[int]) -> FloatArray:
        """Joint covariance of ``keys`` in the linear system ``lin``: the other variables
        eliminated by QR (``GaussianFactorGraph.marginal``), the keys' information
        ``A^T A`` inverted."""
        kv = gtsam.KeyVector()
        order = gtsam.Ordering()
        for k in keys:
            kv.append(int(k))
            order.push_back(int(k))
        A, _ = lin.marginal(kv, gtsam.EliminateQR).jacobian(order)
        return np.asarray(np.linalg.inv(A.T @ A))
