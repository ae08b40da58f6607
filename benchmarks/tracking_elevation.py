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
"""

from __future__ import annotations

import argparse

import msgspec
import numpy as np

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator
from inswind.estimators.registry import make_estimators
from inswind.scenarios.evaluation.bounds import air_floor_uv
from inswind.scenarios.simulate import simulate_scenario

BINS = ((30.0, 90.0), (15.0, 30.0), (5.0, 15.0), (0.0, 5.0))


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
    a = ap.parse_args()
    seeds = [int(x) for x in a.seeds.split(",") if x.strip()] or [a.seed]
    # estimator -> bin -> seed -> layer errors
    rows: dict[str, dict[int, dict[int, list[float]]]] = {}
    for seed in seeds:
        for scen in ("weak_wind", "table2_30mps_090"):
            _flight(a, scen, seed, rows)
    print(table(rows, seeds, a.markdown))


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
            rows: dict[str, dict[int, dict[int, list[float]]]]) -> None:
    """One flight's layers, binned by elevation, into ``rows``."""
    fl = simulate_scenario(scen, seed, duration_s=a.duration, sensor_preset=a.preset,
                           tracking=True, radar=True)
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
    cfg = FactorGraphConfig(calibration="none", sensor_suite=a.preset)
    runs = {
        "theodolite": _layers(make_estimators(["theodolite"], frames[0])[0], frames),
        "radar": _layers(make_estimators(["radar"], frames[0])[0], frames),
        "theodolite+INS": _layers(FactorGraphEstimator(cfg), angles),
        "radar+INS": _layers(FactorGraphEstimator(cfg), frames),
    }
    ref = runs["radar+INS"][1:]
    d = air_floor_uv(np.array([lw.t_start_ns for lw in ref], dtype=np.int64),
                     np.array([lw.t_end_ns for lw in ref], dtype=np.int64), tn, vs, w)
    for name, lws in [*runs.items(), ("air floor", ref)]:
        for j, lw in enumerate(lws[1:] if name != "air floor" else lws):
            # layer 0 (the release) is left out
            m = (ft >= lw.t_start_ns) & (ft <= lw.t_end_ns)
            e_l = float(np.nanmean(el[m])) if np.isfinite(el[m]).any() else np.nan
            if name == "air floor":
                err = float(np.hypot(d[j, 0], d[j, 1]))
            else:
                mt = (tn >= lw.t_start_ns) & (tn <= lw.t_end_ns)
                tu, tv = w[mt].mean(axis=0)
                err = float(np.hypot(lw.u_mps - tu, lw.v_mps - tv))
            for k, (lo, hi) in enumerate(BINS):
                if lo <= e_l < hi:
                    rows.setdefault(name, {}).setdefault(k, {}).setdefault(
                        seed, []).append(err)


if __name__ == "__main__":
    main()
