"""Where the live (fixed-lag) factor graph's per-frame p99 comes from.

    nice -n 10 .venv/bin/python benchmarks/fgo_live_frame_cost.py out/t2tac.mcap \
        --sensors tactical --calibration factory [--set live.covariance_spread_frames=0]

Pushes a recorded flight frame by frame through ``FactorGraphEstimator(mode="fixed_lag")``
and splits the per-frame wall time (median, p99; the thread's CPU time too, which
other processes on the machine do not inflate) into the frames that close a layer or
level (the probe builder's, or with ``live.covariance_spread_frames=0`` the
provisional builder's), the frames that run a step of a layer's joint marginal
(``JointJob.step``, :mod:`inswind.estimators.fgo.solver.marginals`) and all the others.
It times the joint marginal's parts too: linearising the window and the QR elimination
with the keys' covariance, per layer, and the largest single step. With ``--check`` every
joint marginal is also taken by a dense Householder QR of the whole linear system
(LAPACK) and the largest difference (relative to the matrix's largest entry) is printed
(slow: a check, not a timing).
"""

from __future__ import annotations

import argparse
import json
import time

import gtsam
import numpy as np
import scipy.linalg as sla

from inswind.contract.mcap_io import read_flight
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides
from inswind.estimators.fgo.solver import marginals

_T: dict[str, list[float]] = {"step_ms": [], "lin_ms": [], "elim_ms": []}
_ERR: dict[str, list[float]] = {"vs_dense": [], "normal_vs_dense": []}
_FRAME = {"steps": 0}


def _dense(job: marginals.JointJob) -> tuple[np.ndarray, np.ndarray]:
    """The keys' covariance from a dense QR of the job's whole linear system, and the
    same from that factor's normal equations, ``inv(R_k^T R_k)`` (what squaring the
    factor's condition number costs)."""
    keys = job.keys
    ks: set[int] = set()
    for i in range(job.linear.size()):
        f = job.linear.at(i)
        if f is not None:
            ks.update(int(k) for k in f.keys())
    order = gtsam.Ordering()
    for k in [k for k in sorted(ks) if k not in set(keys)] + keys:
        order.push_back(k)
    A, _ = job.linear.jacobian(order)
    assert job.result is not None
    n, nk = A.shape[1], job.result.shape[0]
    R = sla.qr(A, mode="r")[0][:n]
    Rk = R[n - nk:, n - nk:]
    Ri = sla.lapack.dtrtri(Rk, lower=0)[0]
    return np.asarray(Ri @ Ri.T), np.asarray(np.linalg.inv(Rk.T @ Rk))


def _instrument(check: bool) -> None:
    step = marginals.JointJob.step

    def timed_step(self: marginals.JointJob) -> bool:
        in_lin = bool(self._lin_parts) or self.steps == 1
        t0 = time.perf_counter()
        if self.steps == 1:  # the unsplit job: time its two halves
            self.linearise()
            t1 = time.perf_counter()
            done = step(self)
            _T["lin_ms"].append((t1 - t0) * 1e3)
            _T["elim_ms"].append((time.perf_counter() - t1) * 1e3)
        else:
            done = step(self)
            dt = (time.perf_counter() - t0) * 1e3
            (_T["lin_ms"] if in_lin else _T["elim_ms"]).append(dt)
        _T["step_ms"].append((time.perf_counter() - t0) * 1e3)
        _FRAME["steps"] += 1
        if done and check and self.result is not None:
            ref, normal = _dense(self)
            scale = float(np.abs(ref).max())
            _ERR["vs_dense"].append(float(np.abs(self.result - ref).max()) / scale)
            _ERR["normal_vs_dense"].append(float(np.abs(normal - ref).max()) / scale)
        return done

    marginals.JointJob.step = timed_step  # type: ignore[method-assign]


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("flight")
    ap.add_argument("--sensors", required=True)
    ap.add_argument("--calibration", required=True)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--check", action="store_true",
                    help="compare every joint marginal with a dense QR (slow)")
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    frames = read_flight(a.flight).frames
    _instrument(a.check)
    cfg = apply_overrides(FactorGraphConfig(
        sensor_suite=a.sensors, calibration=a.calibration,  # type: ignore[arg-type]
        mode="fixed_lag"), over)
    est = FactorGraphEstimator(cfg)
    ms, cpu, closing, stepping = [], [], [], []
    n_prev = 0
    for f in frames:
        _FRAME["steps"] = 0
        c0 = time.thread_time()
        t0 = time.perf_counter()
        est.push(f)
        ms.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.thread_time() - c0) * 1e3)
        probe = est._probe or est._shadow  # noqa: SLF001 (diagnostic)
        n = len(probe.layers) + len(probe.levels) if probe is not None else 0
        closing.append(n > n_prev)
        n_prev = n
        stepping.append(_FRAME["steps"] > 0 and not closing[-1])
    est.finish()
    t, cl, st = np.array(ms), np.array(closing), np.array(stepping)
    c = np.array(cpu)
    other = ~cl & ~st
    print(f"live.covariance_spread_frames={cfg.live.covariance_spread_frames}")
    print(f"{len(t)} frames: median {np.median(t):.2f} ms, p99 {_pct(t, 99):.2f} ms, "
          f"max {t.max():.1f} ms, {int((t > 10.0).sum())} above 10 ms (wall); CPU time of "
          f"the thread: median {np.median(c):.2f} ms, p99 {_pct(c, 99):.2f} ms")
    def line(name: str, sel: np.ndarray) -> None:
        print(f"  {sel.sum()} {name}: median {np.median(t[sel]):.2f} ms, p99 "
              f"{_pct(t[sel], 99):.2f} ms (CPU {np.median(c[sel]):.2f} / {_pct(c[sel], 99):.2f})")

    line("frames closing a layer or level", cl)
    if st.any():
        line("frames with a joint-marginal step", st)
    line("other frames", other)
    steps = max(cfg.live.covariance_spread_frames, 1)
    n_jobs = max(len(_T["step_ms"]) // steps, 1)
    print(f"  joint marginals: {n_jobs}, per marginal linearise "
          f"{sum(_T['lin_ms']) / n_jobs:.2f} ms, eliminate + keys' covariance "
          f"{sum(_T['elim_ms']) / n_jobs:.2f} ms; steps: median "
          f"{np.median(_T['step_ms']):.2f} ms, max {max(_T['step_ms']):.2f} ms")
    if a.check:
        e = np.array(_ERR["vs_dense"])
        en = np.array(_ERR["normal_vs_dense"])
        print(f"  vs a dense QR of the whole window: max {e.max():.2e}, median "
              f"{np.median(e):.2e} of the largest entry; the normal equations of its "
              f"factor, inv(R_k^T R_k): max {en.max():.2e}, median {np.median(en):.2e}")


if __name__ == "__main__":
    main()
