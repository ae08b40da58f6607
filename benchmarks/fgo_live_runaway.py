"""The live (fixed-lag) factor graph against truth and against its own filter bound,
layer by layer over a flight: does it run away, and does its sigma say so?

    .venv/bin/python benchmarks/fgo_live_runaway.py --preset navigation --calibration factory \
        --seeds 1,2 --out /tmp/live_nav_factory.json
    .venv/bin/python benchmarks/fgo_live_runaway.py --preset tactical --calibration none \
        --seeds 1 --set graph.estimate_field_error=false

For each seed: the scenario (default ``table2_30mps_090``, 1 hour) is simulated, pushed
frame by frame through ``FactorGraphEstimator(mode="fixed_lag")`` and the final live layers
are compared with the layer-mean true air wind. Printed at 300 / 600 / 1800 / 3600 s after
launch (the layer nearest each time): vector error, published component sigma, NEES and
quality, beside the bound's filter sigma (inswind's linear covariance analysis on the same
trajectory, ``baro,mag``). Pooled: RMS component error / RMS filter bound over the layers
whose bound is below 20 m/s, 95 % coverage, the largest error where the sigma is below
3 m/s, the number of ``unusable`` layers. ``--out`` writes every layer as JSON.
Seeds run in ``--jobs`` processes (default 1).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import msgspec
import numpy as np

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides
from inswind.estimators.layers import LayerConfig, LiveGuardConfig, quality_from_sigmas
from inswind.scenarios.evaluation.metrics import TruthSeries, layer_table
from inswind.scenarios.simulate import simulate_scenario

TIMES_S = (300.0, 600.0, 1800.0, 3600.0)


def run_one(args: tuple[str, str, str, int, float | None, dict[str, Any], bool, bool]
            ) -> dict[str, Any]:
    scenario, preset, cal, seed, duration, over, bound, guard_on = args
    kw: dict[str, Any] = {"sensor_preset": preset, "calibration": cal}
    if duration:
        kw["duration_s"] = duration
    flight = simulate_scenario(scenario, seed, **kw)
    if not guard_on:
        over = {**over, "layer": LayerConfig(live_guard=LiveGuardConfig(enabled=False))}
    est = FactorGraphEstimator(apply_overrides(FactorGraphConfig(
        sensor_suite=preset, calibration=cal, mode="fixed_lag"), over))  # type: ignore[arg-type]
    for frame in flight.frames:
        est.push(frame)
    prof = est.finish()
    guard = getattr(est._engine, "guard", None)
    d2 = ([guard.score_by_layer.get((lw.t_start_ns, lw.t_end_ns), float("nan"))
           for lw in prof.layers] if guard is not None else [float("nan")] * len(prof.layers))
    # the same layers without the guard's inflation and flag (the estimates do not depend
    # on the guard): the guard's before/after from one run
    unguarded = []
    for lw in prof.layers:
        su, sv = lw.sigma_u_mps or np.nan, lw.sigma_v_mps or np.nan
        if guard is not None and (lw.t_start_ns, lw.t_end_ns) in guard.results:
            add = guard.results[(lw.t_start_ns, lw.t_end_ns)][1]
            su = float(np.sqrt(max(su**2 - add[0, 0], 0.0)))
            sv = float(np.sqrt(max(sv**2 - add[1, 1], 0.0)))
        unguarded.append((su, sv))
    truth = TruthSeries.from_states(flight.truth)
    tab = layer_table(prof.layers, truth)
    launch = prof.launch_t_ns or 0
    t_mid = np.array([(0.5 * (lw.t_start_ns + lw.t_end_ns) - launch) / 1e9
                      for lw in prof.layers])
    sig = np.array([np.sqrt(0.5 * ((lw.sigma_u_mps or np.nan) ** 2
                                   + (lw.sigma_v_mps or np.nan) ** 2)) for lw in prof.layers])
    tab0 = layer_table([msgspec.structs.replace(lw, sigma_u_mps=su, sigma_v_mps=sv)
                        for lw, (su, sv) in zip(prof.layers, unguarded, strict=True)], truth)
    out: dict[str, Any] = {
        "nees_noguard": tab0.nees.tolist(),
        "sigma_noguard": [float(np.sqrt(0.5 * (su**2 + sv**2))) for su, sv in unguarded],
        "quality_noguard": [quality_from_sigmas(su, sv, est.cfg.layer) for su, sv in unguarded],
        "seed": seed, "t_s": t_mid.tolist(), "err": tab.vec_err.tolist(),
        "nees": tab.nees.tolist(), "sigma": sig.tolist(),
        "quality": [lw.quality for lw in prof.layers], "guard_d2": d2,
        "diag": {k: v for k, v in prof.diagnostics.items()
                 if k.startswith(("smoother", "live_guard", "adaptive", "update_ms"))},
    }
    if bound:
        from inswind.scenarios.bound_run import wind_bound_sigma
        times = [float(t) for t in np.arange(0.0, float(t_mid.max()) + 30.0, 30.0)]
        bkw: dict[str, Any] = {"scenario": scenario, "seed": seed}
        if duration:
            bkw["duration_s"] = duration
        try:
            b = wind_bound_sigma(preset, cal, "baro,mag", times, **bkw)
            be, bn = np.array(b["filter_e"]), np.array(b["filter_n"])
            comp = np.sqrt(0.5 * (be**2 + bn**2))
            out["bound"] = np.interp(t_mid, times, comp).tolist()
        except Exception as exc:  # noqa: BLE001 - printed, run goes on
            out["bound_error"] = str(exc)[:200]
    return out


def _summary(r: dict[str, Any]) -> str:
    t, e, s, n = (np.array(r[k]) for k in ("t_s", "err", "sigma", "nees"))
    bd = np.array(r.get("bound", [np.nan] * len(t)))
    q = r["quality"]
    parts = []
    for T in TIMES_S:
        if t.size == 0 or T > t.max() + 60:
            continue
        i = int(np.argmin(abs(t - T)))
        parts.append(f"{T:.0f}s: err {e[i]:.2f} sig {r['sigma_noguard'][i]:.2f}/{s[i]:.2f} "
                     f"bnd {bd[i]:.2f} NEES {r['nees_noguard'][i]:.1f}/{n[i]:.1f} {q[i]} "
                     f"score {r['guard_d2'][i]:.2f}")
    return " | ".join(parts)


def _pooled(rs: list[dict[str, Any]], suffix: str = "") -> str:
    e = np.concatenate([r["err"] for r in rs])
    s = np.concatenate([r["sigma" + suffix] for r in rs])
    n = np.concatenate([r["nees" + suffix] for r in rs])
    b = np.concatenate([r.get("bound", [np.nan] * len(r["t_s"])) for r in rs])
    q = np.concatenate([r["quality" + suffix] for r in rs])
    ok = b < 20.0
    rms = np.sqrt(np.mean(e[ok] ** 2 / 2.0)) if ok.any() else np.nan
    rmsb = np.sqrt(np.mean(b[ok] ** 2)) if ok.any() else np.nan
    small = s < 3.0
    return (f"{len(e)} layers; bound<20: {ok.sum()} layers, RMS comp err {rms:.2f} / RMS "
            f"bound {rmsb:.2f} = {rms / rmsb:.2f}; coverage {np.mean(n < 5.991):.3f}; "
            f"max err {e.max():.1f}; max err with sigma<3: "
            f"{(e[small].max() if small.any() else float('nan')):.1f}; "
            f"unusable {np.sum(q == 'unusable')}; max err not unusable: "
            f"{(e[q != 'unusable'].max() if (q != 'unusable').any() else float('nan')):.1f}; "
            f"err>150 and not unusable: "
            f"{np.sum((e > 150) & (q != 'unusable'))}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="table2_30mps_090")
    ap.add_argument("--preset", default="navigation")
    ap.add_argument("--calibration", default="factory")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--no-bound", action="store_true")
    ap.add_argument("--no-guard", action="store_true",
                    help="switch the live consistency guard off (LiveGuardConfig.enabled)")

    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    tasks = [(a.scenario, a.preset, a.calibration, int(s), a.duration, over, not a.no_bound,
              not a.no_guard)
             for s in a.seeds.split(",")]
    if a.jobs <= 1:
        res = list(map(run_one, tasks))
    else:
        with ProcessPoolExecutor(max_workers=a.jobs) as pool:
            res = list(pool.map(run_one, tasks))
    shown = {k: v for k, v in over.items() if k != "layer"}
    print(f"{a.scenario} {a.preset}/{a.calibration} {shown or ''}"
          f"{' (guard off)' if a.no_guard else ''}")
    for r in res:
        print(f"seed {r['seed']}: {_summary(r)}")
        print(f"   guard off: {_pooled([r], '_noguard')}")
        print(f"   guard on:  {_pooled([r])}")
        print(f"   diag {r['diag']}")
    print(f"pooled, guard off: {_pooled(res, '_noguard')}")
    print(f"pooled, guard on:  {_pooled(res)}")
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(res, fh)


if __name__ == "__main__":
    main()
