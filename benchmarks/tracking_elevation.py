"""Ground tracking with and without the INS: layer-wind error against elevation angle.

    python benchmarks/tracking_elevation.py --preset paper --seed 1 --duration 1200
    python benchmarks/tracking_elevation.py --preset paper --seeds 1,2,3,4,5 --duration 1200

Two simulated flights with radio-theodolite angles (0.1 deg) and radar range (20 m), no
GNSS: ``weak_wind`` (mean 3 m/s, high elevation) and ``table2_30mps_090`` (mean 30 m/s,
the elevation falls below 15 deg). On each: the operational ``theodolite`` and ``radar``
winds, and ``fgo`` live fed the same frames with the angles only (theodolite + INS) and
with angles and range (radar + INS). Optional ``--gap START:END`` removes the tracking in
that interval (s after release) from every frame. Printed: the mean vector layer error
(m/s) per elevation bin (the layer's mean tracked elevation) and estimator, with the
number of layers, pooled over the seeds (``--seeds``; every layer weighs the same) and,
for more than one seed, ``±`` the standard deviation over seeds of the per-seed mean
(seeds without a layer in the bin left out). The last row, ``air floor``, is the same
figure for the layer mean of the *true* sonde velocity over the radar + INS layers' time
spans: what an estimator that got the sonde's velocity exactly would score against the
air (:func:`inswind.scenarios.evaluation.bounds.air_floor_uv`).

``--mode batch`` runs the two ``fgo`` rows as the whole-flight smoothing instead of the
live fixed-lag smoother. ``--bound`` adds, per bin, for the two ``fgo`` rows the RMS
per-component layer error against the RMS over the same layers of inswind's bound on that
flight's own trajectory (:func:`inswind.scenarios.bound_run.run_scenario_bound`, aiding
``baro,mag,tracking`` for the angles and ``baro,mag,radar`` with range; filter covariance
for the live smoother, smoother covariance for the batch; the component sigma at the
layer's mid-time), their ratio, and the air floor with the bound (``sqrt(bound^2 +
floor^2)``, the floor per component of each layer); not with ``--gap`` (the bound has no
tracking gaps).
"""

from __future__ import annotations

import argparse
import math

import msgspec
import numpy as np

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator
from inswind.estimators.registry import make_estimators
from inswind.scenarios.bound_run import run_scenario_bound
from inswind.scenarios.evaluation.bounds import air_floor_uv
from inswind.scenarios.simulate import simulate_scenario

BINS = ((30.0, 90.0), (15.0, 30.0), (5.0, 15.0), (0.0, 5.0))
#: the bound's aiding for each ``fgo`` row
BOUND_AIDING = {"theodolite+INS": "baro,mag,tracking", "radar+INS": "baro,mag,radar"}
#: estimator -> bin -> list of (error_u^2 + error_v^2) / 2, bound^2, floor^2 per layer
BoundRows = dict[str, dict[int, list[tuple[float, float, float]]]]


def _layers(est, frames):  # type: ignore[no-untyped-def]
    for f in frames:
        est.push(f)
    return [lw for lw in est.finish().layers if lw.kind == "height"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seed", type=int, default=1, help="one seed (default 1)")
    ap.add_argument("--seeds", default="", help="comma-separated seeds, pooled (overrides "
                                               "--seed)")
    ap.add_argument("--duration", type=float, default=1200.0)
    ap.add_argument("--gap", default="", help="START:END (s after release) without tracking")
    ap.add_argument("--markdown", action="store_true", help="print a markdown table")
    ap.add_argument("--mode", choices=("fixed_lag", "batch"), default="fixed_lag",
                    help="the fgo rows' mode (default fixed_lag, the live smoother)")
    ap.add_argument("--bound", action="store_true",
                    help="also the fgo rows' RMS component error against inswind's bound")
    a = ap.parse_args()
    if a.bound and a.gap:
        ap.error("--bound cannot be combined with --gap (the bound has no tracking gaps)")
    seeds = [int(x) for x in a.seeds.split(",") if x.strip()] or [a.seed]
    # estimator -> bin -> seed -> layer errors
    rows: dict[str, dict[int, dict[int, list[float]]]] = {}
    brows: BoundRows = {}
    for seed in seeds:
        for scen in ("weak_wind", "table2_30mps_090"):
            _flight(a, scen, seed, rows, brows)
    print(table(rows, seeds, a.markdown))
    if a.bound:
        print()
        print(bound_table(brows, "filter" if a.mode == "fixed_lag" else "smoother"))


def bound_table(brows: BoundRows, kind: str) -> str:
    """Markdown: per bin RMS component error / RMS component bound (ratio) and the bound
    with the air floor (ratio), with the layer count."""
    def cell(v: list[tuple[float, float, float]]) -> str:
        if not v:
            return "-"
        a = np.asarray(v)
        err, bnd, flo = (float(np.sqrt(a[:, k].mean())) for k in range(3))
        bf = float(np.hypot(bnd, flo))
        return (f"{err:.2f} / {bnd:.2f} ({err / bnd:.2f}); with floor {bf:.2f} "
                f"({err / bf:.2f}) [{len(v)}]")

    head = [f"el {lo:.0f}-{hi:.0f} deg" for lo, hi in BINS]
    out = [f"| RMS comp. error / {kind} bound (ratio); bound with air floor (ratio) "
           f"| {' | '.join(head)} |", "|---|" + "---|" * len(BINS)]
    out += [f"| {n} | " + " | ".join(cell(brows[n].get(k, [])) for k in range(len(BINS)))
            + " |" for n in brows]
    return "\n".join(out)


def table(rows: dict[str, dict[int, dict[int, list[float]]]], seeds: list[int],
          markdown: bool = False) -> str:
    """Pooled mean per bin (± sd over seeds of the per-seed mean) with the layer count."""
    def cell(by_seed: dict[int, list[float]]) -> str:
        e = [x for v in by_seed.values() for x in v]
        if not e:
            return "-"
        per = [float(np.mean(v)) for v in by_seed.values() if v]
        sd = f" ± {np.std(per, ddof=1):.2f}" if len(seeds) > 1 and len(per) > 1 else ""
        return f"{np.mean(e):.2f}{sd} [{len(e)}]"

    names = list(rows)
    head = [f"el {lo:.0f}-{hi:.0f} deg" for lo, hi in BINS]
    title = (f"mean vector layer error m/s [layers], seeds {','.join(map(str, seeds))}")
    if markdown:
        out = [f"| estimator | {' | '.join(head)} |", "|---|" + "---|" * len(BINS)]
        out += [f"| {n} | " + " | ".join(cell(rows[n].get(k, {})) for k in range(len(BINS)))
                + " |" for n in names]
        return "\n".join(out + ["", title])
    out = [f"{'estimator':>15} " + " ".join(f"{h:>22}" for h in head) + f"   ({title})"]
    out += [f"{n:>15} " + " ".join(f"{cell(rows[n].get(k, {})):>22}" for k in range(len(BINS)))
            for n in names]
    return "\n".join(out)


def _flight(a: argparse.Namespace, scen: str, seed: int,
            rows: dict[str, dict[int, dict[int, list[float]]]],
            brows: BoundRows) -> None:
    """One flight's layers, binned by elevation, into ``rows`` (and with ``a.bound`` the
    fgo rows' squared component errors, bounds and floors into ``brows``)."""
    fl = simulate_scenario(scen, seed, duration_s=a.duration, sensor_preset=a.preset,
                           tracking=True, radar=True, keep_trajectory=a.bound)
    bounds = {}
    if a.bound:
        kind = 1 if a.mode == "batch" else 0
        for name, aiding in BOUND_AIDING.items():
            br = run_scenario_bound(a.preset, "none", aiding, scenario=scen, seed=seed,
                                    duration_s=a.duration, trajectory=fl.trajectory)
            en = (br.filter_en, br.smoother_en)[kind]
            bounds[name] = (br.t_after_launch_s, np.sqrt(0.5 * (en[:, 0] ** 2
                                                                + en[:, 1] ** 2)))
        fl.trajectory = None
    launch = int(fl.metadata["launch_t_ns"])
    frames = fl.frames
    if a.gap:
        g0, g1 = (float(x) for x in a.gap.split(":"))
        frames = [msgspec.structs.replace(f, tracking=None)
                  if g0 <= (f.t_ns - launch) / 1e9 < g1 else f for f in frames]
    angles = [msgspec.structs.replace(f, tracking=msgspec.structs.replace(
        f.tracking, range_m=None, sigma_range_m=None)) if f.tracking else f
        for f in frames]
    tn = np.array([s.t_ns for s in fl.truth])
    w = np.array([s.wind_n_mps for s in fl.truth])
    vs = np.array([s.v_n_mps[:2] for s in fl.truth])
    ft = np.array([f.t_ns for f in fl.frames])
    el = np.array([f.tracking.el_deg if f.tracking else np.nan for f in fl.frames])
    cfg = FactorGraphConfig(calibration="none", sensor_suite=a.preset, mode=a.mode)
    runs = {
        "theodolite": _layers(make_estimators(["theodolite"], frames[0])[0], frames),
        "radar": _layers(make_estimators(["radar"], frames[0])[0], frames),
        "theodolite+INS": _layers(FactorGraphEstimator(cfg), angles),
        "radar+INS": _layers(FactorGraphEstimator(cfg), frames),
    }
    ref = runs["radar+INS"][1:]
    d = air_floor_uv(np.array([lw.t_start_ns for lw in ref], dtype=np.int64),
                     np.array([lw.t_end_ns for lw in ref], dtype=np.int64), tn, vs, w)
    launch_ns = int(fl.metadata["launch_t_ns"])
    for name, lws in [*runs.items(), ("air floor", ref)]:
        for j, lw in enumerate(lws[1:] if name != "air floor" else lws):
            # layer 0 (the release) is left out
            m = (ft >= lw.t_start_ns) & (ft <= lw.t_end_ns)
            e_l = float(np.nanmean(el[m])) if np.isfinite(el[m]).any() else np.nan
            comp2 = math.nan
            if name == "air floor":
                err = float(np.hypot(d[j, 0], d[j, 1]))
            else:
                mt = (tn >= lw.t_start_ns) & (tn <= lw.t_end_ns)
                tu, tv = w[mt].mean(axis=0)
                err = float(np.hypot(lw.u_mps - tu, lw.v_mps - tv))
                comp2 = 0.5 * err ** 2
            for k, (lo, hi) in enumerate(BINS):
                if lo <= e_l < hi:
                    rows.setdefault(name, {}).setdefault(k, {}).setdefault(
                        seed, []).append(err)
                    if name in bounds:
                        t_b, b = bounds[name]
                        t_mid = (0.5 * (lw.t_start_ns + lw.t_end_ns) - launch_ns) / 1e9
                        # the floor of the reference layer spanning the same time
                        jr = min(range(len(ref)), key=lambda i: abs(
                            ref[i].t_start_ns + ref[i].t_end_ns
                            - lw.t_start_ns - lw.t_end_ns))
                        brows.setdefault(name, {}).setdefault(k, []).append(
                            (comp2, float(np.interp(t_mid, t_b, b)) ** 2,
                             0.5 * float(d[jr, 0] ** 2 + d[jr, 1] ** 2)))


if __name__ == "__main__":
    main()
