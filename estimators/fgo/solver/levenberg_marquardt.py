"""Levenberg-Marquardt driven from Python, resumable (the batch factor graph's solver).

Why not GTSAM's own optimiser: its C++ loop hands its internal ``Values`` to Python
``CustomFactor`` callbacks by copy, so each callback costs O(number of variables) and a
one-hour batch would be quadratic (measured: 45 s per iteration on 3600 keyframes).
Linearising and evaluating from Python with Python-owned ``Values`` passes them by
reference. Elimination is GTSAM's multifrontal Cholesky with QR as the fallback.

:class:`LevenbergMarquardt` keeps its state (damping ``lambda``, the scaling ``D``, the
damping rows built per ``lambda``, the elimination ordering) between :meth:`~
LevenbergMarquardt.run` calls on the same graph, so a solve interrupted to inspect the
estimate continues as if it had not been (measured on the paper-part hour: restarting at
``lambda_initial`` cost one more iteration and re-built ``D`` and the damping rows, 0.6 s
of the 4.7 s whole-flight solve). :func:`solve_levenberg_marquardt` is one run.

References: [Marquardt] D. W. Marquardt, "An algorithm for least-squares estimation of
nonlinear parameters", J. SIAM 11 (1963) 431-441; [More] J. J. More, "The
Levenberg-Marquardt algorithm: implementation and theory", Lecture Notes in Mathematics
630 (1978) 105-116.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import gtsam
import numpy as np
from numpy.typing import NDArray

__all__ = ["LevenbergMarquardt", "decoupled_pose_step", "jacobian_diagonal",
           "keyframe_dissection_ordering", "solve_levenberg_marquardt"]

FloatArray = NDArray[np.float64]


class NonlinearSystem(Protocol):
    """What the solver calls: a ``gtsam.NonlinearFactorGraph`` or a
    :class:`~inswind.estimators.fgo.mag_block.SplitGraph`."""

    def linearize(self, values: gtsam.Values) -> gtsam.GaussianFactorGraph: ...

    def error(self, values: gtsam.Values) -> float: ...


def keyframe_dissection_ordering(keys: list[int], leaf: int = 8) -> gtsam.Ordering:
    """Nested-dissection elimination order for a keyframe chain.

    Keys ``x``, ``v``, ``b`` with one symbol index are one keyframe; keyframes of
    consecutive indexes are linked (the IMU factors), so the graph is a chain (plus any
    other keys, the flight constants, linked to many keyframes). The chain is ordered by
    recursive bisection: each half first, then the keyframe between them (a separator),
    down to runs of ``leaf`` keyframes in time order; every other key comes last. Any
    order gives the same solution; this one gives a balanced elimination tree. Measured
    on the damped whole-flight system of the paper-part hour (3633 keyframes, Cholesky):
    125 ms per elimination against 159 ms with COLAMD and 170 ms in time order, the steps
    equal to 3e-14 m/s. (GTSAM's own METIS nested dissection was faster still, 89 ms, but
    gtsam 4.3.0 corrupts its heap with it on a disconnected graph.)
    """
    by_index: dict[int, list[int]] = {}
    rest: list[int] = []
    for k in keys:
        sym = gtsam.Symbol(k)
        if chr(sym.chr()) in "xvb":
            by_index.setdefault(int(sym.index()), []).append(k)
        else:
            rest.append(k)
    idx = sorted(by_index)
    out: list[int] = []
    stack: list[tuple[int, int, bool]] = [(0, len(idx), False)]
    while stack:  # iterative: (lo, hi, emit-separator-only)
        lo, hi, sep = stack.pop()
        if sep:
            out.extend(sorted(by_index[idx[lo]]))
            continue
        if hi - lo <= leaf:
            for i in range(lo, hi):
                out.extend(sorted(by_index[idx[i]]))
            continue
        mid = (lo + hi) // 2
        # pushed in reverse: left half, right half, then the separator
        stack.append((mid, mid + 1, True))
        stack.append((mid + 1, hi, False))
        stack.append((lo, mid, False))
    o = gtsam.Ordering()
    for k in out + sorted(rest):
        o.push_back(k)
    return o


def jacobian_diagonal(lin: gtsam.GaussianFactorGraph, dims: dict[int, int]
                      ) -> dict[int, FloatArray]:
    """Diagonal of ``J^T J`` per key of a linearised (whitened) graph."""
    acc: dict[int, FloatArray] = {k: np.zeros(n) for k, n in dims.items()}
    for i in range(lin.size()):
        f = lin.at(i)
        if f is None:
            continue
        A, _ = f.jacobian()
        col2 = np.einsum("ij,ij->j", A, A)
        c = 0
        for k in f.keys():
            k = int(k)
            n = dims[k]
            acc[k] += col2[c:c + n]
            c += n
    return acc


def _is_pose3(values: gtsam.Values, key: int) -> bool:
    try:
        values.atPose3(key)
    except RuntimeError:
        return False
    return True


def decoupled_pose_step(xi: FloatArray) -> FloatArray:
    """Pose steps ``(w, v)`` (N, 6; rotation first, GTSAM's order) rewritten so that
    ``Pose3.retract`` (GTSAM's ``Expmap``: ``(R Exp(w), t + R J_l(w) v')``) applies the
    decoupled retraction ``(R Exp(w), t + R v)``: ``v' = J_l(w)^-1 v`` with the left
    Jacobian of SO(3),

        J_l(w)^-1 = I - [w x] / 2 + (1 / th^2 - (1 + cos th) / (2 th sin th)) [w x]^2,

    ``th = |w|`` ([Barfoot] ch. 7, the SO(3) left Jacobian; the coefficient's series
    ``1/12 + th^2/720`` below ``th = 1e-4``). The rotation part is unchanged."""
    xi = np.asarray(xi, dtype=float)
    w, v = xi[:, :3], xi[:, 3:]
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th**2 / 720.0,
                 1.0 / ths**2 - (1.0 + np.cos(ths)) / (2.0 * ths * np.sin(ths)))
    wxv = np.cross(w, v)
    return np.concatenate([w, v - 0.5 * wxv + c[:, None] * np.cross(w, wxv)], axis=1)


@dataclass(frozen=True)
class _DampingRows:
    """The damping rows ``D`` (diagonal) grouped per keyframe: ``trios`` the keys ``(x, v,
    b)`` of each keyframe with all three, ``d_trio`` their diagonals stacked
    ``(len(trios), 15)`` (pose 6, velocity 3, bias 6); ``singles`` every other key with its
    diagonal. One factor per keyframe: same rows as one factor per key (the three keys
    share their keyframe's clique anyway, through the IMU factor), a third of the factors
    to build and eliminate."""

    trios: list[tuple[int, int, int]]
    d_trio: FloatArray
    singles: list[tuple[int, FloatArray]]

    @staticmethod
    def of(keys: list[int], scale: dict[int, FloatArray]) -> _DampingRows:
        by_index: dict[int, dict[str, int]] = {}
        singles: list[tuple[int, FloatArray]] = []
        for k in keys:
            sym = gtsam.Symbol(k)
            c = chr(sym.chr())
            if c in "xvb":
                by_index.setdefault(int(sym.index()), {})[c] = k
            else:
                singles.append((k, scale[k]))
        trios: list[tuple[int, int, int]] = []
        for trio in by_index.values():
            if len(trio) != 3 or any(scale[k].size != n for k, n in
                                     ((trio["x"], 6), (trio["v"], 3), (trio["b"], 6))):
                singles.extend((k, scale[k]) for k in trio.values())
                continue
            trios.append((trio["x"], trio["v"], trio["b"]))
        d_trio = (np.array([np.concatenate([scale[k] for k in t]) for t in trios])
                  if trios else np.zeros((0, 15)))
        return _DampingRows(trios, d_trio, singles)

    def graph(self, lam: float) -> gtsam.GaussianFactorGraph:
        """The rows ``sqrt(lam) D`` as unit-noise Jacobian factors with zero right-hand
        side (the trios' blocks made at once as arrays: ~7 instead of ~11 us per
        factor)."""
        s = math.sqrt(lam)
        d = gtsam.GaussianFactorGraph()
        n = len(self.trios)
        if n:
            M = np.zeros((n, 15, 15))
            i = np.arange(15)
            M[:, i, i] = s * self.d_trio
            A_x = np.ascontiguousarray(M[:, :, :6])
            A_v = np.ascontiguousarray(M[:, :, 6:9])
            A_b = np.ascontiguousarray(M[:, :, 9:])
            z, u = np.zeros(15), gtsam.noiseModel.Unit.Create(15)
            for j, (kx, kv, kb) in enumerate(self.trios):
                d.add(gtsam.JacobianFactor(kx, A_x[j], kv, A_v[j], kb, A_b[j], z, u))
        for k, dk in self.singles:
            d.add(gtsam.JacobianFactor(k, np.diag(s * dk), np.zeros(dk.size),
                                       gtsam.noiseModel.Unit.Create(dk.size)))
        return d


class LevenbergMarquardt:
    """Levenberg-Marquardt on one nonlinear system, its state kept between runs.

    Each iteration linearises at the current values and solves the damped least-squares
    problem ``min |J dx + r|^2 + lambda |D dx|^2``, retracts, and accepts the step if
    the error decreased; ``lambda`` is multiplied by 10 after a failure and divided by
    10 after an iteration that succeeded at its first trial (not below ``lambda_min``).
    ``scaling="identity"``: ``D = I`` (damping rows ``sqrt(lambda) I`` on the whitened
    system). ``scaling="marquardt"``: ``D^2 = diag(J^T J)`` at the first linearisation,
    floored at ``diagonal_floor`` and then held ([Marquardt] 1963, [More] 1978),
    scale-invariant across variables whose information differs by ~15 orders of
    magnitude (attitude from gravity and field vs horizontal position from the IMU chain
    alone). Identity damping freezes the weakly observed directions: good when the
    initial values are good there (measured: navigation grade, noise-free flights), bad
    when they are far off (uncalibrated MEMS from open-loop predictions; the factor graph's
    batch starts at the live smoother's estimates and uses identity damping, decision 0102).
    A floor on ``lambda`` matters: along the nearly unobservable horizontal position an
    undamped Gauss-Newton step couples through the rotation and fails (measured with
    GTSAM's ``Expmap`` retraction; the decoupled one below removes that coupling, the
    floor is kept).

    Steps are applied with the decoupled pose retraction (:func:`decoupled_pose_step`):
    a ``Pose3`` moves to ``(R Exp(w), t + R v)`` for its step ``(w, v)``, not along
    GTSAM's ``Pose3.Expmap``, whose translation ``t + R J_l(w) v`` adds the second-order
    term ``R (w x v) / 2``. Both retractions agree to first order, so the linearisation
    (the factors' Jacobians in the pose's local coordinates) and the optimum are the
    same; they differ in how a large step lands. Where a step moves the horizontal
    positions far (a GNSS outage bridged from the live smoother's estimates: hundreds of
    metres with mrad of attitude), ``(w x v) / 2`` differs from keyframe to keyframe by
    far more than the IMU factors' position residual allows (measured, consumer parts,
    10-minute outage: the undamped step that the linear model gives 2168.7 for costs
    50635 with ``Expmap`` and 2172.1 decoupled), so with ``Expmap`` the damping holds
    every step short and the solve creeps along the outage's weakly observed direction.
    A run stops when
    the error decrease is below ``rel_tol * error + abs_tol`` or, with
    ``velocity_tol_mps``, when an accepted step at the damping floor (a step that
    damping did not shorten) moves no velocity variable by more than that (m/s, any
    axis), or after ``max_iterations``.

    ``linear_solver="cholesky"`` solves each damped step by multifrontal Cholesky
    (gtsam's default ``EliminatePreferCholesky``) and falls back to QR for that step when
    Cholesky reports an indeterminate system, and for every later step damped no more
    than that one (less damping only worsens the conditioning; measured: the
    identity-damped initialisation chunks failed Cholesky at 10 of 11 steps, each failure
    costing 1.4 ms before the 2.4 ms QR step); ``"qr"`` always uses QR. The damping rows
    make every step's system positive definite, and measured on the paper-part hour the
    Cholesky steps equal the QR steps to 6e-8 m / 3e-9 m/s at ``lambda = 1e-3`` (3.5e-5
    m/s at ``1e-7``) in 150 instead of 220 ms. Undamped (the marginals), Cholesky fails
    on these graphs: :class:`~inswind.estimators.fgo.solver.marginals.QrMarginals` stays QR.

    The system may not change between runs (re-made factors need a new solver): ``D``
    and the error of the last solution are kept. ``damping_from``: a solver of another
    system on the same keys whose identity damping rows this one reuses (both
    ``scaling="identity"``; otherwise ignored): the batch's solver after a refresh.
    """

    def __init__(
        self,
        graph: NonlinearSystem,
        *,
        rel_tol: float = 1e-4,
        abs_tol: float = 1e-3,
        ordering: gtsam.Ordering | None = None,
        lambda_initial: float = 1e-4,
        lambda_min: float = 1e-7,
        diagonal_floor: float = 1e-6,
        velocity_tol_mps: float | None = None,
        scaling: Literal["marquardt", "identity"] = "identity",
        log: list[tuple[int, float, float, float]] | None = None,
        linear_solver: Literal["cholesky", "qr"] = "cholesky",
        damping_from: LevenbergMarquardt | None = None,
    ) -> None:
        self.graph = graph
        self.rel_tol, self.abs_tol = rel_tol, abs_tol
        self.ordering = ordering
        self.lam = lambda_initial
        self.lambda_min = lambda_min
        self.diagonal_floor = diagonal_floor
        self.velocity_tol_mps = velocity_tol_mps
        self.scaling = scaling
        self.log = log
        self.linear_solver = linear_solver
        self.qr_below = 0.0  # Cholesky failed at this lambda: QR at once for lambda <= it
        self.qr_fallbacks = 0
        self._scale: dict[int, FloatArray] = {}
        self._damping: dict[float, gtsam.GaussianFactorGraph] = {}
        self._rows: _DampingRows | None = None
        self._keys: list[int] = []
        self._dims: dict[int, int] = {}
        self._v_keys: list[int] = []
        self._v_index: NDArray[np.intp] | None = None  # their entries in a step's vector
        self._v_dim = 0
        self._x_keys: list[int] | None = None  # the Pose3 keys (found at the first step)
        self._x_index: NDArray[np.intp] | None = None  # their entries in a step's vector
        self._last: tuple[gtsam.Values, float] | None = None  # last solution, its error
        if (damping_from is not None and scaling == "identity"
                and damping_from.scaling == "identity" and damping_from._keys):
            # identity damping rows depend on the keys and their dimensions only: a solver
            # of a re-made system on the same keys takes them as they are (run checks)
            self._keys, self._dims = damping_from._keys, damping_from._dims
            self._v_keys = damping_from._v_keys
            self._scale = damping_from._scale
            self._rows, self._damping = damping_from._rows, dict(damping_from._damping)

    def _damped(self, lin: gtsam.GaussianFactorGraph, lam: float
                ) -> gtsam.GaussianFactorGraph:
        d = self._damping.get(lam)
        if d is None:  # lambda takes few distinct values (powers of ten): build once each
            if self._rows is None:
                self._rows = _DampingRows.of(self._keys, self._scale)
            d = self._damping[lam] = self._rows.graph(lam)
            # keep the three lambdas nearest this one (each whole-flight set of rows is
            # ~9 MB: 3633 dense 15 x 15 blocks)
            for far in sorted(self._damping, key=lambda x: -abs(math.log(x / lam)))[:-3]:
                del self._damping[far]
        out = gtsam.GaussianFactorGraph()  # shares the factors (elimination copies them)
        out.push_back(lin)
        out.push_back(d)
        return out

    def _solve_step(self, lin: gtsam.GaussianFactorGraph, lam: float) -> gtsam.VectorValues:
        system = self._damped(lin, lam)
        if self.linear_solver == "cholesky" and lam > self.qr_below:
            try:
                return system.eliminateMultifrontal(self.ordering).optimize()
            except RuntimeError:  # indeterminate for Cholesky: this step by QR,
                self.qr_fallbacks += 1  # and every step damped no more than this one
                self.qr_below = lam
                return system.eliminateMultifrontal(self.ordering,
                                                    gtsam.EliminateQR).optimize()
        if self.linear_solver == "cholesky":
            self.qr_fallbacks += 1  # a step below a failed lambda: QR directly
        return system.eliminateMultifrontal(self.ordering, gtsam.EliminateQR).optimize()

    def _offsets(self) -> dict[int, int]:
        """Each key's offset in a step's stacked vector (keys in ascending order)."""
        offsets, o = {}, 0
        for k in sorted(self._keys):
            offsets[k] = o
            o += self._dims[k]
        return offsets

    def _decoupled(self, values: gtsam.Values, delta: gtsam.VectorValues
                   ) -> gtsam.VectorValues:
        """The step whose ``Pose3.Expmap`` retraction is the decoupled one
        (:func:`decoupled_pose_step` on every pose key)."""
        if self._x_keys is None:
            self._x_keys = [k for k in self._keys if self._dims[k] == 6
                            and _is_pose3(values, k)]
            if self._x_keys:
                off = self._offsets()
                self._x_index = np.concatenate([np.arange(off[k], off[k] + 6)
                                                for k in self._x_keys])
        if not self._x_keys:
            return delta
        vec = delta.vector()
        if self._x_index is not None and vec.size == sum(self._dims.values()):
            rows = vec[self._x_index].reshape(-1, 6)
        else:  # a step without some key: per key
            rows = np.array([delta.at(k) for k in self._x_keys])
        fixed = decoupled_pose_step(rows)
        fix = gtsam.VectorValues()
        for k, row in zip(self._x_keys, fixed, strict=True):
            fix.insert(k, row)
        out = gtsam.VectorValues(delta)
        out.update(fix)
        return out

    def _max_velocity_step(self, delta: gtsam.VectorValues) -> float:
        """Largest velocity component of a step (m/s): read from the step's stacked
        vector (keys in ascending order) at the velocity keys' offsets, one array
        operation instead of a lookup per key."""
        if not self._v_keys:
            return 0.0
        if self._v_index is None:
            offsets = self._offsets()
            o = sum(self._dims.values())
            self._v_index = np.concatenate([np.arange(offsets[k], offsets[k] + self._dims[k])
                                            for k in self._v_keys])
            self._v_dim = o
        vec = delta.vector()
        if vec.size != self._v_dim:  # a step without some key: per key
            return max(float(np.abs(delta.at(k)).max()) for k in self._v_keys)
        return float(np.abs(vec[self._v_index]).max())

    def run(self, values: gtsam.Values, max_iterations: int = 30
            ) -> tuple[gtsam.Values, dict[str, float]]:
        """Up to ``max_iterations`` iterations from ``values`` (the keys must stay those
        of the first run). Returns the solution and this run's ``{"iterations",
        "trials", "error0", "error", "converged", "time_s", "qr_fallbacks"}``
        (``qr_fallbacks``: damped steps solved by QR although Cholesky was asked for,
        after a failure or below a failed ``lambda``)."""
        t0 = time.perf_counter()
        if self._keys and len(self._keys) != values.size():
            raise ValueError(f"{values.size()} values for a solver of {len(self._keys)} keys")
        if not self._keys:
            # each key's tangent dimension from its own value: a flight constant's size
            # follows the configuration (the IMU axis-error vector has one entry per
            # estimated term), and a damping row block of another size would give the
            # linear system two sizes for one key, which gtsam's elimination does not
            # check (it reads past the smaller block: results that change from run to
            # run, or a corrupted heap)
            zero = values.zeroVectors()
            self._keys = [int(k) for k in values.keys()]
            self._dims = {k: int(zero.at(k).size) for k in self._keys}
            self._v_keys = [k for k in self._keys if chr(gtsam.Symbol(k).chr()) == "v"]
        if self._last is not None and self._last[0] is values:
            err = self._last[1]  # continuing from the last run's solution
        else:
            err = float(self.graph.error(values))
        err0 = err
        qr0 = self.qr_fallbacks
        want_dv = self.velocity_tol_mps is not None or self.log is not None
        it = trials = 0
        done = False
        for it in range(1, max_iterations + 1):
            lin = self.graph.linearize(values)
            if self.ordering is None:
                self.ordering = gtsam.Ordering.ColamdGaussianFactorGraph(lin)
            if not self._scale:  # D from the first linearisation, then held (any fixed
                # D > 0 is a valid Levenberg-Marquardt scaling; re-computing it cost 0.1 s
                # per iteration)
                if self.scaling == "marquardt":
                    self._scale.update({k: np.sqrt(np.maximum(d, self.diagonal_floor))
                                        for k, d in jacobian_diagonal(lin, self._dims).items()})
                else:
                    self._scale.update({k: np.ones(n) for k, n in self._dims.items()})
            accepted = failed = False
            done = False
            while self.lam <= 1e8:
                lam = self.lam
                trials += 1
                try:
                    delta = self._solve_step(lin, lam)
                except RuntimeError:
                    self.lam = lam * 10.0
                    failed = True
                    continue
                new = values.retract(self._decoupled(values, delta))
                new_err = float(self.graph.error(new))
                dv = self._max_velocity_step(delta) if want_dv else math.inf
                if self.log is not None:
                    self.log.append((it, lam, new_err, dv))
                if math.isfinite(new_err) and new_err < err:
                    accepted = True
                    values = new
                    done = ((err - new_err) <= self.rel_tol * err + self.abs_tol
                            or (self.velocity_tol_mps is not None and lam <= self.lambda_min
                                and dv <= self.velocity_tol_mps))
                    err = new_err
                    if not failed:  # keep a lambda that was needed; relax one that was not
                        self.lam = max(lam / 10.0, self.lambda_min)
                    break
                self.lam = lam * 10.0
                failed = True
            if not accepted or done:
                break
        self._last = (values, err)
        return values, {"iterations": float(it), "trials": float(trials),
                        "error0": float(err0), "error": float(err),
                        "converged": float(done or not accepted),
                        "time_s": time.perf_counter() - t0,
                        "qr_fallbacks": float(self.qr_fallbacks - qr0)}


def solve_levenberg_marquardt(graph: NonlinearSystem, values: gtsam.Values,
                              max_iterations: int = 30, **options: Any
                              ) -> tuple[gtsam.Values, dict[str, float]]:
    """One :meth:`LevenbergMarquardt.run` of a new solver; ``options`` are the solver's
    keyword arguments (see the class for the algorithm, its options and what it
    returns)."""
    return LevenbergMarquardt(graph, **options).run(values, max_iterations)
