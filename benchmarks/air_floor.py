"""The air floor: how far the layer mean of the TRUE sonde velocity is from the layer wind the
evaluation scores against, per scenario, pooled over seeds.

An INS (aided or not) measures the sonde. A layer is scored against the mean of the true
**air** wind at the sonde over the layer's time span
(:mod:`inswind.scenarios.evaluation.metrics`). The balloon drifts with the air a line
length above the sonde and lags it by its drag response, and the pendulum swing leaves a
residual in a layer mean (:class:`inswind.estimators.layers.SondeAirModel`): an estimator
that publishes the sonde's layer-mean velocity *exactly* still has this error. It is the
floor beneath inswind's bound, which is the error of the sonde's velocity
(:func:`inswind.scenarios.evaluation.bounds.air_floor_uv`).

Per flight (scenario, seed): the simulator's true trajectory
(:func:`inswind.scenarios.bound_run.scenario_trajectory`: the wind and flight streams of
the scenario and seed, no sensors; the same trajectory :func:`inswind.scenarios.simulate.
simulate_scenario` flies), its truth at 10 Hz from the release on (the truth rate the
evaluation uses), fed to the estimators' own :class:`~inswind.estimators.layers.
LayerBuilder` (300 m height layers from the launch height) with the true sonde velocity
and the true geopotential height as samples: the builder's layer mean is the true sonde
velocity averaged as an estimator averages its own. Per layer the floor is that mean minus
the mean true air wind over the layer's time span, split into its two parts: balloon minus
air (the line offset above the sonde and the drag lag) and sonde minus balloon (the swing
not averaged out).

Printed per scenario, pooled over all layers of all seeds: the RMS per component
``sqrt(mean((d_u^2 + d_v^2) / 2))`` of the floor and of each part, the spread of the
per-flight RMS over seeds (mean ± standard deviation, min-max), the RMS of u and v apart,
the largest layer vector difference, and :class:`~inswind.estimators.layers.SondeAirModel`'s
predicted per-component sigma (its default parameters, each layer's own ascent rate and
duration) to read the measured floor against; with ``--window`` also per window of time
after release.

    python benchmarks/air_floor.py --scenarios gnss_clean,table2_30mps_090 \\
        --seeds 1,2,3,4,5,6,7,8,9,10

The truth heights are geometric; the layer builder's are geopotential (from pressure, in
the estimators): the truth's geometric height is converted with
:func:`inswind.models.atmosphere.geometric_to_geopotential`, so the layer boundaries are
where an estimator with a perfect pressure height puts them.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np

from inswind.estimators.layers import SondeAirModel, sonde_air_variance
from inswind.scenarios.bound_run import scenario_trajectory, trajectory_air_floor
from inswind.scenarios.catalog import get_scenario
from inswind.scenarios.evaluation.bounds import air_floor_rms


def flight_floor(scenario: str, seed: int, duration_s: float | None = None,
                 thickness_m: float = 300.0) -> dict[str, Any]:
    """Per-layer air floor of one simulated flight
    (:func:`inswind.scenarios.bound_run.trajectory_air_floor`) and ``model_sigma`` (M,),
    the SondeAirModel's per-component sigma for each layer's ascent rate and duration."""
    spec = get_scenario(scenario)
    if duration_s is not None:
        spec = spec.with_overrides(duration_s=float(duration_s))
    traj, spec = scenario_trajectory(spec, seed)
    out: dict[str, Any] = trajectory_air_floor(traj, thickness_m=thickness_m)
    model = SondeAirModel()
    out["model_sigma"] = np.array([math.sqrt(sonde_air_variance(model, w, T)) for w, T in
                                   zip(out["ascent_mps"], out["duration_s"], strict=True)])
    return out


def pooled(flights: list[dict[str, Any]], mask_of: Any = None) -> dict[str, float]:
    """Pooled figures of the flights' layers (those ``mask_of(t_mid_s)`` selects)."""
    sel = [(f, np.ones(len(f["t_mid_s"]), bool) if mask_of is None else mask_of(f["t_mid_s"]))
           for f in flights]
    sel = [(f, m) for f, m in sel if m.any()]
    if not sel:
        return dict(layers=0.0)
    d = np.vstack([f["d_uv"][m] for f, m in sel])
    per_flight = np.array([air_floor_rms(f["d_uv"][m]) for f, m in sel])
    return dict(
        flights=float(len(sel)), layers=float(len(d)),
        rms=air_floor_rms(d),
        rms_u=float(np.sqrt(np.mean(d[:, 0] ** 2))), rms_v=float(np.sqrt(np.mean(d[:, 1] ** 2))),
        mean_u=float(d[:, 0].mean()), mean_v=float(d[:, 1].mean()),
        balloon=air_floor_rms(np.vstack([f["d_balloon_uv"][m] for f, m in sel])),
        swing=air_floor_rms(np.vstack([f["d_swing_uv"][m] for f, m in sel])),
        flight_mean=float(per_flight.mean()),
        flight_sd=float(per_flight.std(ddof=1)) if len(sel) > 1 else math.nan,
        flight_min=float(per_flight.min()), flight_max=float(per_flight.max()),
        max_vec=float(np.hypot(d[:, 0], d[:, 1]).max()),
        model=float(np.sqrt(np.mean(np.concatenate([f["model_sigma"][m] for f, m in sel])
                                    ** 2))),
    )


HEAD = ["scenario", "t after release (s)", "seeds", "layers", "floor RMS comp. (m/s)",
        "RMS u / v (m/s)", "mean u / v (m/s)", "balloon - air RMS comp. (m/s)",
        "sonde - balloon RMS comp. (m/s)", "per flight: mean ± sd (min-max) (m/s)",
        "max vector (m/s)", "SondeAirModel sigma (m/s)"]


def row(scenario: str, window: str, seeds: list[int], s: dict[str, float]) -> list[str]:
    sd = "" if math.isnan(s["flight_sd"]) else f" ± {s['flight_sd']:.3f}"
    return [scenario, window, ",".join(map(str, seeds)), f"{s['layers']:.0f}",
            f"{s['rms']:.3f}", f"{s['rms_u']:.3f} / {s['rms_v']:.3f}",
            f"{s['mean_u']:+.3f} / {s['mean_v']:+.3f}", f"{s['balloon']:.3f}",
            f"{s['swing']:.3f}",
            f"{s['flight_mean']:.3f}{sd} ({s['flight_min']:.3f}-{s['flight_max']:.3f})",
            f"{s['max_vec']:.2f}", f"{s['model']:.3f}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="gnss_clean,table2_30mps_090")
    ap.add_argument("--seeds", default="1,2,3,4,5,6,7,8,9,10")
    ap.add_argument("--duration", type=float, default=None,
                    help="flight duration after power-on (s; default the scenario's)")
    ap.add_argument("--window", default="",
                    help="also per window of time after release, e.g. 0-1500,1500-3600")
    ap.add_argument("--markdown", action="store_true")
    a = ap.parse_args()
    seeds = [int(x) for x in a.seeds.split(",") if x.strip()]
    windows = [tuple(float(y) for y in w.split("-")) for w in a.window.split(",") if w.strip()]
    rows = []
    for scen in [x for x in a.scenarios.split(",") if x.strip()]:
        t0 = time.monotonic()
        fl = [flight_floor(scen, s, a.duration) for s in seeds]
        print(f"# {scen}: {len(fl)} flights in {time.monotonic() - t0:.0f} s", flush=True)
        rows.append(row(scen, "all", seeds, pooled(fl)))
        for lo, hi in windows:
            s = pooled(fl, lambda t, lo=lo, hi=hi: (t >= lo) & (t < hi))
            if s["layers"]:
                rows.append(row(scen, f"{lo:g}-{hi:g}", seeds, s))
    if a.markdown:
        print("| " + " | ".join(HEAD) + " |")
        print("|" + "---|" * len(HEAD))
        for r in rows:
            print("| " + " | ".join(r) + " |")
    else:
        print("  ".join(HEAD))
        for r in rows:
            print("  ".join(r))


if __name__ == "__main__":
    main()
