"""Joint marginal covariances for the factor graph's layer winds (pure math).

:class:`QrMarginals`: the batch's, of a whole graph at its solution, by one multifrontal
QR elimination. :class:`ConsistentMarginals`: the fixed-lag smoother's, of the flight so
far linearised at one consistent point (the window at the estimate, the past at its final
estimates, folded into a prior as it leaves the window); :class:`JointJob` computes one of
its joint marginals in a given number of steps, so that a live caller can spread the work
over several frames.
"""

from __future__ import annotations

import gtsam
import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from inswind.estimators.fgo.solver.levenberg_marquardt import (
    NonlinearSystem,
    keyframe_dissection_ordering,
)

__all__ = ["ConsistentMarginals", "JointJob", "QrMarginals", "covariance_from_factor"]

FloatArray = NDArray[np.float64]


def covariance_from_factor(A: FloatArray) -> FloatArray:
    """Covariance ``(A^T A)^-1`` of a square-root information matrix ``A`` (rows >= cols).

    Computed from ``A``'s triangular factor, ``A = Q R``, ``P = R^-1 R^-T`` (Householder
    QR, LAPACK ``dgeqrf``, and the triangular inverse ``dtrtri``), not by inverting
    ``A^T A``: forming ``A^T A`` squares
    the condition number. A layer's marginal factor on the flight constants (tesla) and the
    velocities (m/s) has ``cond(A)`` of ~5e9, so ``A^T A`` (~1e19) is beyond double
    precision; from ``R`` the covariance keeps ~1e-9 of the largest entry (against a dense
    Householder QR of the whole window: tests/test_marginals_fast.py).
    """
    A = np.asarray(A, dtype=np.float64)
    n = A.shape[1]
    if A.shape[0] < n:
        raise RuntimeError(f"joint marginal information is singular: {A.shape[0]} rows "
                           f"for {n} unknowns")
    qr, _, _, info = sla.lapack.dgeqrf(A)
    R = np.triu(qr[:n])
    if info != 0 or not np.all(np.isfinite(R)) or np.any(np.diag(R) == 0.0):
        raise RuntimeError("joint marginal information is singular")
    # LAPACK's triangular inverse (dtrtri): scipy's solve_triangular with an identity
    # right-hand side measured ~16 ms for a 33 x 33 factor on the loaded 2-core machine
    Ri, info = sla.lapack.dtrtri(R, lower=0)
    if info != 0:
        raise RuntimeError("joint marginal information is singular")
    P = Ri @ Ri.T
    return np.asarray(0.5 * (P + P.T))


class QrMarginals:
    """Joint marginal covariances of a nonlinear graph at a solution, by QR.

    The graph (a ``NonlinearFactorGraph`` or a :class:`SplitGraph`) is linearised from
    Python (no callback copies, see :mod:`inswind.estimators.fgo.solver.levenberg_marquardt`) and
    eliminated once by multifrontal QR in the keyframe chain's nested-dissection order
    (:func:`keyframe_dissection_ordering`; GTSAM's ``Marginals`` uses Cholesky, which
    fails on the INS's nearly unobservable horizontal position). :meth:`joint` takes
    the keys' joint marginal from the Bayes tree (``GaussianBayesTree.joint``, its
    shortcuts eliminated by QR too) and inverts it from its triangular factor
    (:func:`covariance_from_factor`). Measured on the
    paper-part hour, 71 layer covariances: 0.23 s instead of 0.60 s with an ``ISAM2``
    holding the same factors (its own ordering, a deeper tree), equal to 1.2e-7 of each
    matrix's largest entry.
    """

    def __init__(self, graph: NonlinearSystem,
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
        return covariance_from_factor(A)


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
        """Joint covariance of ``keys`` (blocks in that order): :meth:`start` run in one
        step (window factors linearised at ``estimate``, the prior at its own final
        point; the other variables eliminated by QR, :meth:`marginal_of`)."""
        return self.start(keys, estimate, 1).run()

    def start(self, keys: list[int], estimate: gtsam.Values, steps: int) -> JointJob:
        """A :class:`JointJob` for the joint covariance of ``keys`` at ``estimate``, done in
        ``steps`` calls of :meth:`JointJob.step`.

        The job holds what it needs (the window's factors, the prior, the linearisation
        point): later :meth:`add` and :meth:`finalise` calls do not change its result."""
        return JointJob([f for f, _ in self._pending], list(self._prior),
                        self._point(estimate), keys, steps)

    def _point(self, estimate: gtsam.Values) -> gtsam.Values:
        """The linearisation point: the folded keys at their own (final) values, every
        other key of the window's factors at ``estimate``."""
        values = gtsam.Values(self._lin)
        missing: set[int] = set()
        for _, ks in self._pending:
            missing.update(k for k in ks if not values.exists(k))
        if missing:  # one C++ copy, not key by key
            values.insert(estimate.extract(sorted(missing)))
        return values

    def linearised(self, estimate: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """The flight so far as one linear system: the window's factors linearised at
        ``estimate`` (the folded keys at their own points), plus the folded prior."""
        job = self.start([], estimate, 1)
        job.linearise()
        return job.linear

    @staticmethod
    def marginal_of(lin: gtsam.GaussianFactorGraph, keys: list[int],
                    chunks: int = 1) -> FloatArray:
        """Joint covariance of ``keys`` in the linear system ``lin``: the other variables
        eliminated by multifrontal QR in COLAMD order with ``keys`` last (the order of
        ``GaussianFactorGraph.marginal``), in ``chunks`` consecutive partial eliminations
        of that order; the keys' covariance from their remaining factor
        (:func:`covariance_from_factor`)."""
        order = _marginal_order(lin, keys)
        for part in _split(order, chunks):
            lin = _eliminate(lin, part)
        return _keys_covariance(lin, keys)


class JointJob:
    """One joint marginal of :class:`ConsistentMarginals`, computed in ``steps`` steps.

    The work, in this order: linearising the window's factors at the job's point (in
    ``L = round(steps / 3)`` parts of equal factor count, at least one), then eliminating
    every other variable (``steps - L`` consecutive parts of the COLAMD order of
    :meth:`ConsistentMarginals.marginal_of`), then the keys' covariance. A part's cost is
    about its share of the whole (linearising ~40 %, eliminating ~60 % on the tactical
    flight), so each of ``steps`` frames pays about ``1 / steps`` of the joint marginal.
    The result does not depend on ``steps`` beyond rounding: the linear system is the same
    factor by factor, and splitting an elimination order into consecutive partial
    eliminations gives the same factorisation (measured on the tactical window: 5e-10 of
    the largest entry between 1 and 6 parts, the same as either against a dense QR).
    """

    def __init__(self, factors: list[gtsam.NonlinearFactor], prior: list[gtsam.GaussianFactor],
                 values: gtsam.Values, keys: list[int], steps: int) -> None:
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.keys = [int(k) for k in keys]
        self.steps = int(steps)
        self._factors = factors
        self._prior = prior
        self._values = values
        n_lin = 1 if steps == 1 else max(1, round(steps / 3))
        self._n_elim = 1 if steps == 1 else steps - n_lin
        bounds = np.linspace(0, len(factors), n_lin + 1).round().astype(int)
        self._lin_parts = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:],
                                                              strict=True)]
        self.linear = gtsam.GaussianFactorGraph()  # the linear system, once linearised
        self._rest = self.linear  # what is left of it as the elimination goes on
        self._parts: list[list[int]] | None = None
        self.result: FloatArray | None = None

    @property
    def done(self) -> bool:
        return self.result is not None

    def step(self) -> bool:
        """Do the next part of the work; True once the covariance is in :attr:`result`."""
        if self.result is not None:
            return True
        if self.steps == 1:
            return self._finish_all()
        if self._lin_parts:
            a, b = self._lin_parts.pop(0)
            self._linearise_part(a, b)
            if not self._lin_parts:
                self._push_prior()
            return False
        if self._parts is None:
            self._parts = _split(_marginal_order(self.linear, self.keys), self._n_elim)
            self._rest = self.linear
        if self._parts:
            self._rest = _eliminate(self._rest, self._parts.pop(0))
        if not self._parts:
            self.result = _keys_covariance(self._rest, self.keys)
            self._rest = gtsam.GaussianFactorGraph()
            return True
        return False

    def run(self) -> FloatArray:
        """Every remaining step; the joint covariance (blocks in ``keys`` order)."""
        while not self.step():
            pass
        assert self.result is not None
        return self.result

    def linearise(self) -> None:
        """Every remaining linearisation part (the linear system in :attr:`linear`)."""
        while self._lin_parts:
            a, b = self._lin_parts.pop(0)
            self._linearise_part(a, b)
        self._push_prior()

    def _finish_all(self) -> bool:
        self.linearise()
        self.result = ConsistentMarginals.marginal_of(self.linear, self.keys)
        return True

    def _linearise_part(self, a: int, b: int) -> None:
        graph = gtsam.NonlinearFactorGraph()
        for f in self._factors[a:b]:
            graph.add(f)
        self.linear.push_back(graph.linearize(self._values))

    def _push_prior(self) -> None:
        for pf in self._prior:  # linear already, at the job's point on its keys
            self.linear.push_back(pf)
        self._prior = []


def _marginal_order(lin: gtsam.GaussianFactorGraph, keys: list[int]) -> list[int]:
    """COLAMD order of ``lin``'s variables with ``keys`` constrained last, without them."""
    kl = [int(k) for k in keys]
    o = gtsam.Ordering.ColamdConstrainedLastGaussianFactorGraph(lin, kl)
    return [int(o.at(i)) for i in range(o.size() - len(kl))]


def _split(order: list[int], parts: int) -> list[list[int]]:
    bounds = np.linspace(0, len(order), max(1, int(parts)) + 1).round().astype(int)
    return [order[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def _eliminate(lin: gtsam.GaussianFactorGraph, keys: list[int]) -> gtsam.GaussianFactorGraph:
    """``lin`` with ``keys`` eliminated by multifrontal QR (in that order): the remaining
    factors on the other variables."""
    if not keys:
        return lin
    order = gtsam.Ordering()
    for k in keys:
        order.push_back(int(k))
    _, rest = lin.eliminatePartialMultifrontal(order, gtsam.EliminateQR)
    return rest


def _keys_covariance(lin: gtsam.GaussianFactorGraph, keys: list[int]) -> FloatArray:
    """Covariance of ``keys`` (blocks in that order) from the factors left on them."""
    order = gtsam.Ordering()
    for k in keys:
        order.push_back(int(k))
    A, _ = lin.jacobian(order)
    return covariance_from_factor(A)
