"""Layer by layer, the live (fixed-lag) and replay (batch) factor graph on the same
flight: each layer's vector error against the air and its reported 1-sigma (east /
north), side by side.

    .venv/bin/python benchmarks/fgo_live_vs_batch.py short --seed 4

A case of ``benchmarks/fgo_cases.py`` at any seed. Used to find where the live sigma
falls short of the batch's (README "Open work").
"""

from __future__ import annotations

import argparse

import numpy as np
from fgo_cases import CASES

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator
from inswind.scenarios.simulate import simulate_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    spec = dict(CASES[a.case])
    scenario = str(spec.pop("scenario"))
    spec.pop("seed")
    flight = simulate_scenario(scenario, a.seed, **spec)
    t_ns = np.array([s.t_ns for s in flight.truth])
    wind = np.array([s.wind_n_mps for s in flight.truth])
    layers = {}
    for mode in ("fixed_lag", "batch"):
        est = FactorGraphEstimator(FactorGraphConfig(
            sensor_suite=str(spec["sensor_preset"]), calibration=spec["calibration"],  # type: ignore[arg-type]
            mode=mode))
        for frame in flight.frames:
            est.push(frame)
        layers[mode] = {lw.index: lw for lw in est.finish().layers}

    def err(lw) -> float:  # type: ignore[no-untyped-def]
        m = (t_ns >= lw.t_start_ns) & (t_ns <= lw.t_end_ns)
        return float(np.hypot(lw.u_mps - wind[m, 0].mean(), lw.v_mps - wind[m, 1].mean()))

    print("layer | batch: error, sigma_u / sigma_v (m/s) | live: error, sigma_u / sigma_v")
    for k in sorted(layers["batch"]):
        b, live = layers["batch"][k], layers["fixed_lag"].get(k)
        row = f"{k:5d} | {err(b):7.1f}  {b.sigma_u_mps:7.1f} / {b.sigma_v_mps:7.1f} |"
        if live is not None:
            row += f" {err(live):7.1f}  {live.sigma_u_mps:7.1f} / {live.sigma_v_mps:7.1f}"
        print(row)


if __name__ == "__main__":
    main()
