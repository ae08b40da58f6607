"""Diagnostic: the batch started from the live smoother's estimates instead of its own
chunked initialisation (is the batch's solution a basin problem?).

    .venv/bin/python benchmarks/fgo_live_init.py tac
    .venv/bin/python benchmarks/fgo_live_init.py tac --set batch_chunk_free_constants_s=-1

Runs the ``benchmarks/fgo_cases.py`` case live (fixed-lag), keeps each keyframe's estimate
as it leaves the window, then runs the batch twice: as it is, and with its initialisation's
result replaced by those live estimates (gravity and field re-evaluated there) before the
whole-flight solve. Prints each run's final objective and layer errors against the air.
The live estimates stand in for a better initialisation only; nothing here is an
estimator mode (it wraps ``_FixedLag._capture`` and ``_Batch._initialise_best`` for this
process).
"""

from __future__ import annotations

import argparse
import json

import gtsam
import numpy as np
from fgo_cases import CASES, run_case

from inswind.estimators import fgo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    spec = dict(CASES[a.case])
    seed = int(spec["seed"])  # type: ignore[call-overload]

    live = gtsam.Values()
    capture = fgo._FixedLag._capture

    def keep(self, t_now, everything=False):  # type: ignore[no-untyped-def]
        est = self.estimate
        for e in self.window:  # the last value a key has before it leaves is its final one
            keys = [k for k in (e.kf.x, e.kf.v, e.kf.b) if est.exists(k)]
            for k in keys:
                if live.exists(k):
                    live.erase(k)
            live.insert(est.extract(keys))
        for k in self.b.global_keys():
            if est.exists(k):
                if live.exists(k):
                    live.erase(k)
                live.insert(est.extract([k]))
        return capture(self, t_now, everything)

    fgo._FixedLag._capture = keep  # type: ignore[method-assign]
    out, _, _ = run_case(spec, seed, "fixed_lag", over)
    fgo._FixedLag._capture = capture  # type: ignore[method-assign]
    e = np.array(out["air"][0])
    print(f"live: mean {e.mean():.2f} max {e.max():.1f} m/s")

    best = fgo._Batch._initialise_best
    for start in ("own", "live"):
        def init(self, start=start):  # type: ignore[no-untyped-def]
            est, p_eval = best(self)
            if start == "live":
                keys = [k for kf in self.kfs for k in (kf.x, kf.v, kf.b)]
                keys += self.b.global_keys()
                est.update(live.extract([k for k in keys if live.exists(k)]))
                p_eval = self._refresh(est)
            return est, p_eval

        fgo._Batch._initialise_best = init  # type: ignore[method-assign]
        out, _, d = run_case(spec, seed, "batch", over)
        e, n = np.array(out["air"][0]), np.array(out["air"][1])
        print(f"batch from {start} initialisation: objective {d.get('batch_error', 0.0):.1f}, "
              f"{d.get('batch_lm_iterations')} iterations, mean {e.mean():.2f} max "
              f"{e.max():.1f} m/s, median NEES {np.median(n):.2f}, "
              f"coverage {np.mean(n < 5.991):.2f}")
    fgo._Batch._initialise_best = best  # type: ignore[method-assign]


if __name__ == "__main__":
    main()
