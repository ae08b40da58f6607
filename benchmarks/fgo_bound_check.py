"""Factor graph against the wind-error bound: RMS per-component layer error at fixed times
after launch, pooled over seeds, with 95 % ellipse coverage.

    .venv/bin/python benchmarks/fgo_bound_check.py --sensors tactical --calibration none \
        --seeds 1,2 --duration 900 --mode batch
    .venv/bin/python benchmarks/fgo_bound_check.py --sensors navigation \
        --calibration ground_calibrated --seeds 1 --duration 3600 --mode fixed_lag \
        --set graph.estimate_field_error=false

Simulates ``--scenario`` (default ``table2_30mps_090``) with the named preset and
calibration per seed, runs the factor graph in ``--mode`` with the same preset and
calibration (``--est-calibration`` overrides what the estimator assumes), and prints, per
time T in ``--times`` (s after the detected launch), the RMS over seeds and over the layers
whose mid-time lies within ``--window`` s of T of the east and north layer-wind errors
against the air (one number: per component), their RMS reported sigma and the fraction
of those layers whose error lies inside the 95 % ellipse (NEES < 5.991); then that
fraction over all layers, and the first layer's east/north error. Seeds run in
``--jobs`` processes (default 1).
``--set KEY=VALUE`` overrides a ``FactorGraphConfig`` option by its dotted path
(``live.lag_s``; JSON value). ``--zero
TRIAD.FIELD,...`` sets datasheet fields of the *simulated* sensors to zero (the estimator
keeps the datasheet): a diagnostic of which error drives the result, as
``benchmarks/fgo_error_sources.py``. ``--sim KEY=VALUE`` overrides a ``ScenarioSpec`` field
of the simulated flight (JSON value; e.g. ``bias_instability="flicker"``, the in-run bias
as a flicker floor instead of the single Gauss-Markov term the estimator assumes) and
``--flight KEY=VALUE`` a ``FlightConfig`` field (e.g. ``sonde_axis_tilt_rad=0.07``, the
sonde's axis off its line): the simulator breaking an assumption the estimator makes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import inswind.scenarios.simulate as sim
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides
from inswind.scenarios.simulate import simulate_scenario


def _one(args: tuple[str, str, str, str, int, float, str, dict[str, object], str,
                     dict[str, object], dict[str, object]]
         ) -> tuple[int, np.ndarray, float, dict[str, object]]:
    scenario, preset, cal, est_cal, seed, duration, mode, over, zero, sim_over, fl_opts = args
    fields = [f.split(".") for f in zero.split(",") if f]
    datasheet = sim.get_suite

    def zeroed(name: str):  # type: ignore[no-untyped-def]
        suite = datasheet(name)
        for triad, fld in fields:
            spec = dataclasses.replace(getattr(suite, triad),
                                       **{fld: None if fld.endswith("_axes") else 0.0})
            suite = dataclasses.replace(suite, **{triad: spec})
        return suite

    sim.get_suite = zeroed  # type: ignore[assignment]
    try:
        flight = simulate_scenario(scenario, seed, sensor_preset=preset, calibration=cal,
                                   duration_s=duration, flight_options=fl_opts or None,
                                   **sim_over)
    finally:
        sim.get_suite = datasheet  # type: ignore[assignment]
    est = FactorGraphEstimator(apply_overrides(FactorGraphConfig(
        sensor_suite=preset, calibration=est_cal, mode=mode), over))  # type: ignore[arg-type]
    t0 = time.perf_counter()
    for frame in flight.frames:
        est.push(frame)
    prof = est.finish()
    wall = time.perf_counter() - t0
    t_ns = np.array([s.t_ns for s in flight.truth])
    w = np.array([s.wind_n_mps for s in flight.truth])
    t_l = prof.launch_t_ns or int(t_ns[0])
    rows = []
    for lw in prof.layers:
        m = (t_ns >= lw.t_start_ns) & (t_ns <= lw.t_end_ns)
        if not m.any():
            continue
        du, dv = lw.u_mps - w[m, 0].mean(), lw.v_mps - w[m, 1].mean()
        t_mid = (0.5 * (lw.t_start_ns + lw.t_end_ns) - t_l) / 1e9
        rows.append((t_mid, du, dv, lw.sigma_u_mps, lw.sigma_v_mps))
    return seed, np.array(rows), wall, dict(est._engine.diagnostics())  # noqa: SLF001


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="table2_30mps_090")
    ap.add_argument("--sensors", default="tactical")
    ap.add_argument("--calibration", default="none")
    ap.add_argument("--est-calibration", default=None)
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--duration", type=float, default=900.0)
    ap.add_argument("--mode", choices=["fixed_lag", "batch"], default="batch")
    ap.add_argument("--times", default="300,600,1800,3600")
    ap.add_argument("--window", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--zero", default="", help="TRIAD.FIELD,... zeroed in the simulator")
    ap.add_argument("--sim", action="append", default=[], metavar="KEY=VALUE",
                    help="ScenarioSpec field of the simulated flight (JSON value)")
    ap.add_argument("--flight", action="append", default=[], metavar="KEY=VALUE",
                    help="FlightConfig field of the simulated flight (JSON value)")
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    sim_over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.sim)}
    fl_over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.flight)}
    seeds = [int(s) for s in a.seeds.split(",")]
    est_cal = a.est_calibration or a.calibration
    jobs = [(a.scenario, a.sensors, a.calibration, est_cal, s, a.duration, a.mode, over,
             a.zero, sim_over, fl_over) for s in seeds]
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            res = list(ex.map(_one, jobs))
    else:
        res = [_one(j) for j in jobs]
    print(f"{a.sensors} {a.calibration} (estimator: {est_cal}) {a.mode}, {a.scenario}, "
          f"{a.duration:g} s, seeds {a.seeds}, set {over or '-'}, zeroed {a.zero or '-'}, "
          f"simulated {sim_over or '-'}, flight {fl_over or '-'}")
    times = [float(x) for x in a.times.split(",")]
    for seed, r, wall, diag in res:
        first = r[0] if len(r) else [np.nan] * 5
        cov = float(np.mean((r[:, 1] / r[:, 3]) ** 2 + (r[:, 2] / r[:, 4]) ** 2 < 5.991))
        per_t = []
        for T in times:
            sel = np.abs(r[:, 0] - T) <= a.window
            per_t.append(float(np.sqrt(np.mean(np.concatenate([r[sel, 1], r[sel, 2]]) ** 2)))
                         if sel.any() else float("nan"))
        extra = {k: diag[k] for k in ("batch_lm_iterations", "batch_init_smoother_fallbacks",
                                      "batch_error", "smoother_fallbacks",
                                      "batch_total_s", "batch_refreshes",
                                      "batch_refresh_settled", "batch_refresh_shifts_m")
                 if k in diag}
        print(f"  seed {seed}: {len(r)} layers, wall {wall:.1f} s, first layer (t {first[0]:.0f}"
              f" s) error east {first[1]:.2f} north {first[2]:.2f} m/s, coverage {cov:.2f}; "
              f"RMS per component at {a.times} s: "
              + " / ".join(f"{x:.2f}" for x in per_t) + f"; {extra}")
    allr = np.concatenate([r for _, r, _, _ in res])
    for T in times:
        sel = np.abs(allr[:, 0] - T) <= a.window
        if not sel.any():
            continue
        e = allr[sel]
        rms = float(np.sqrt(np.mean(np.concatenate([e[:, 1], e[:, 2]]) ** 2)))
        sig = float(np.sqrt(np.mean(np.concatenate([e[:, 3], e[:, 4]]) ** 2)))
        cov_t = float(np.mean((e[:, 1] / e[:, 3]) ** 2 + (e[:, 2] / e[:, 4]) ** 2 < 5.991))
        print(f"  t {T:5.0f} s: RMS per-component error {rms:8.3f} m/s, RMS sigma "
              f"{sig:8.3f} m/s, 95 % coverage {cov_t:.2f} ({int(sel.sum())} layers)")
    nees = (allr[:, 1] / allr[:, 3]) ** 2 + (allr[:, 2] / allr[:, 4]) ** 2
    print(f"  pooled: {len(allr)} layers, 95 % coverage {np.mean(nees < 5.991):.2f}, "
          f"median NEES {np.median(nees):.2f}")


if __name__ == "__main__":
    main()
