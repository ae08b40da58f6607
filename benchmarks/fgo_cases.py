"""One factor-graph run against truth on a named case: the figures quoted in README.

    .venv/bin/python benchmarks/fgo_cases.py short                 # fixed-lag (live)
    .venv/bin/python benchmarks/fgo_cases.py nav --mode batch
    .venv/bin/python benchmarks/fgo_cases.py shorttrk --set live.relinearize_skip=1

Prints the per-keyframe push cost and the layer-wind errors against the air (mean and
max vector error, median NEES, 95 % coverage), and the same against the sonde's own
layer-mean velocity. ``--set KEY=VALUE`` overrides a ``FactorGraphConfig`` option by its
dotted path (``live.lag_s``; JSON value).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides
from inswind.scenarios.evaluation.metrics import TruthSeries, layer_table
from inswind.scenarios.simulate import simulate_scenario

_T2 = {"scenario": "table2_20mps_180", "seed": 2, "sensor_preset": "paper",
       "calibration": "none", "imu_thermostat": True, "duration_s": 900}
CASES: dict[str, dict[str, object]] = {
    "paper": {"scenario": "table2_30mps_090", "seed": 1, "sensor_preset": "paper",
              "calibration": "none"},                        # paper parts, 1 h (out/t2.mcap)
    "short": _T2,                                            # paper parts, 900 s
    "shorttrk": {**_T2, "tracking": True},                   # ... with theodolite angles
    "nav": {"scenario": "table2_30mps_090", "seed": 1, "sensor_preset": "navigation",
            "calibration": "none"},                          # navigation grade, 1 h
    "tac": {"scenario": "table2_30mps_090", "seed": 1, "sensor_preset": "tactical",
            "calibration": "none", "duration_s": 900},
    "taccal": {"scenario": "table2_30mps_090", "seed": 1, "sensor_preset": "tactical",
               "calibration": "ground_calibrated", "duration_s": 900},
}


def _scores(err: list[float], nees: list[float]) -> str:
    e, n = np.array(err), np.array(nees)
    return (f"mean {e.mean():.2f} max {e.max():.1f} m/s, median NEES {np.median(n):.2f}, "
            f"coverage {np.mean(n < 5.991):.2f}")


def run_case(spec: dict[str, object], seed: int, mode: str, over: dict[str, object]
             ) -> tuple[dict[str, tuple[list[float], list[float]]], list[float], dict]:
    """One flight of ``spec`` (a CASES entry without its seed) at ``seed``: per-layer
    vector errors and NEES against the air and the sonde's own velocity, the push costs
    (ms) and the profile's diagnostics."""
    spec = dict(spec)
    scenario = str(spec.pop("scenario"))
    spec.pop("seed", None)
    flight = simulate_scenario(scenario, seed, **spec)
    est = FactorGraphEstimator(apply_overrides(FactorGraphConfig(
        sensor_suite=str(spec["sensor_preset"]), calibration=spec["calibration"],  # type: ignore[arg-type]
        mode=mode), over))  # type: ignore[arg-type]
    ms = []
    for frame in flight.frames:
        t = time.perf_counter()
        est.push(frame)
        ms.append((time.perf_counter() - t) * 1e3)
    prof = est.finish()
    truth = TruthSeries.from_states(flight.truth)
    out: dict[str, tuple[list[float], list[float]]] = {}
    for ref in ("air", "sonde"):
        tab = layer_table(prof.layers, truth, reference=ref)  # type: ignore[arg-type]
        out[ref] = (tab.vec_err.tolist(), tab.nees.tolist())
    return out, ms, dict(prof.diagnostics)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("--mode", choices=["fixed_lag", "batch"], default="fixed_lag")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    spec = dict(CASES[a.case])
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    out, ms, d = run_case(spec, int(spec["seed"]), a.mode, over)  # type: ignore[call-overload]
    pm = np.array(ms[300:])
    if a.mode == "batch":
        shown = ("_s", "iterations", "trials", "scaling", "fallbacks")
        print("batch: " + ", ".join(
            f"{k[6:]} {d[k]:.2f}" if isinstance(d[k], float) else f"{k[6:]} {d[k]}"
            for k in sorted(d) if k.startswith("batch_") and any(w in k for w in shown)))
    print(f"{a.case} ({a.mode}) {over or ''}: push median {np.median(pm):.2f} ms, p99 "
          f"{np.percentile(pm, 99):.2f} ms | vs air: {_scores(*out['air'])} | vs sonde "
          f"velocity: {_scores(*out['sonde'])}")


if __name__ == "__main__":
    main()
