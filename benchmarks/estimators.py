"""Time one estimator over a recorded 1-hour flight (whole-process figures: run it under
`/usr/bin/time -v` for peak memory).

    inswind simulate table2_30mps_090 --seed 1 --out out/t2.mcap
    /usr/bin/time -v python benchmarks/estimators.py out/t2.mcap --estimator fgo --mode batch

Prints the estimator's own wall time (all pushes + finish), its process CPU time (the
figure to compare on a shared machine, where wall time follows the other load) and, for
the fixed-lag smoother, the per-keyframe update cost (median, p99) and the resident
memory at 10-minute marks.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from inswind.contract.mcap_io import read_flight
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides
from inswind.estimators.registry import EstimatorOptions, make_estimators


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("flight")
    p.add_argument("--estimator", choices=["raw_ins", "fgo"], default="raw_ins")
    p.add_argument("--mode", choices=["batch", "fixed_lag"], default="batch")
    p.add_argument("--sensors", default=None, help="default: the file's sensor preset")
    p.add_argument("--calibration", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="FactorGraphConfig option by its dotted path, e.g. live.lag_s=90 "
                   "(JSON value), fgo only")
    a = p.parse_args()
    flight = read_flight(a.flight)
    preset = a.sensors or flight.metadata.get("sensor_preset", "paper")
    opts = EstimatorOptions(sensor_preset=preset,
                            calibration=a.calibration or flight.metadata.get("calibration", "none"),
                            fgo_mode=a.mode)
    if a.set and a.estimator == "fgo":
        over = {k: json.loads(v) for k, v in (x.split("=", 1) for x in a.set)}
        est = FactorGraphEstimator(apply_overrides(FactorGraphConfig(
            sensor_suite=opts.sensor_preset, calibration=opts.calibration, mode=a.mode,
            keep_samples=False), over))
    else:
        est = make_estimators([a.estimator], flight.frames[0], opts)[0]
    push_ms, rss = [], []
    t0, c0 = time.perf_counter(), time.process_time()
    for i, frame in enumerate(flight.frames):
        t = time.perf_counter()
        est.push(frame)
        push_ms.append((time.perf_counter() - t) * 1e3)
        if i % 600 == 0:
            rss.append(round(_rss_mib(), 1))
    t = time.perf_counter()
    prof = est.finish()
    t_end, c_end = time.perf_counter(), time.process_time()
    pm = np.array(push_ms)
    print(f"{a.estimator} ({a.mode}) on {len(flight.frames)} frames: total {t_end - t0:.2f} s, "
          f"finish {t_end - t:.2f} s, cpu {c_end - c0:.2f} s, push median {np.median(pm):.2f} ms, "
          f"p99 {np.percentile(pm, 99):.2f} ms, max {pm.max():.1f} ms; "
          f"{len(prof.layers)} layers; RSS every 600 frames (MiB): {rss}")


if __name__ == "__main__":
    main()
