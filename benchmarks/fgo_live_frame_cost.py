"""Where the live (fixed-lag) factor graph's per-frame p99 comes from.

    nice -n 10 .venv/bin/python benchmarks/fgo_live_frame_cost.py out/t2tac.mcap \
        --sensors tactical --calibration factory

Pushes a recorded flight frame by frame through ``FactorGraphEstimator(mode="fixed_lag")``
and splits the per-frame wall time (median, p99) into the frames that complete a layer
(they take the layer's joint marginal, ``ConsistentMarginals.joint``, and the live guard's
test) and all the others; it also times ``ConsistentMarginals.joint`` itself, split into
linearising the window (``linearised``) and the QR marginal (``marginal_of``).
"""

from __future__ import annotations

import argparse
import json
import time

import gtsam
import numpy as np

from inswind.contract.mcap_io import read_flight
from inswind.estimators import marginals
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides

_T = {"linearise_s": 0.0, "marginal_s": 0.0, "calls": 0}


def _timed_joint(self: marginals.ConsistentMarginals, keys: list[int],
                 estimate: gtsam.Values) -> np.ndarray:
    """``ConsistentMarginals.joint`` with its two steps timed (the same calls)."""
    t0 = time.perf_counter()
    lin = self.linearised(estimate)
    t1 = time.perf_counter()
    out = self.marginal_of(lin, keys)
    _T["linearise_s"] += t1 - t0
    _T["marginal_s"] += time.perf_counter() - t1
    _T["calls"] += 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("flight")
    ap.add_argument("--sensors", required=True)
    ap.add_argument("--calibration", required=True)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    frames = read_flight(a.flight).frames
    marginals.ConsistentMarginals.joint = _timed_joint  # type: ignore[method-assign]
    est = FactorGraphEstimator(apply_overrides(FactorGraphConfig(
        sensor_suite=a.sensors, calibration=a.calibration,  # type: ignore[arg-type]
        mode="fixed_lag"), over))
    ms, layer_frame = [], []
    n_prev = 0
    for f in frames:
        t0 = time.perf_counter()
        est.push(f)
        ms.append((time.perf_counter() - t0) * 1e3)
        shadow = est._shadow  # noqa: SLF001 (diagnostic)
        n = len(shadow.layers) if shadow is not None else 0
        layer_frame.append(n > n_prev)
        n_prev = n
    est.finish()
    t, lay = np.array(ms), np.array(layer_frame)
    print(f"{len(t)} frames: median {np.median(t):.2f} ms, p99 {np.percentile(t, 99):.2f} ms")
    print(f"  {lay.sum()} frames completing a layer: median {np.median(t[lay]):.2f} ms")
    print(f"  the other {(~lay).sum()}: median {np.median(t[~lay]):.2f} ms, "
          f"p99 {np.percentile(t[~lay], 99):.2f} ms")
    c = max(int(_T["calls"]), 1)
    print(f"  ConsistentMarginals.joint: {_T['calls']} calls, linearise "
          f"{_T['linearise_s'] * 1e3 / c:.2f} ms, QR marginal {_T['marginal_s'] * 1e3 / c:.2f} "
          f"ms per call")


if __name__ == "__main__":
    main()
