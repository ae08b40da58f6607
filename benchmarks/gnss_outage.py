"""GNSS jamming outages bridged by the INS: layer-wind error inside the outage per IMU grade,
pooled over seeds, against inswind's own bound for the same flight and measurements.

One flight per (outage length, IMU grade, calibration, seed): a simulated GNSS sonde
(``gnss_clean``: random wind, mean 30 m/s from 90 deg) jammed from 600 s after release
(full jamming; the receiver loses its fix ~14 s before and regains it ~18 s after) that
flies on 5 minutes past the outage. The simulator draws the trajectory (wind, balloon
motion) from (scenario, seed) and the sensor noise from (scenario, preset, calibration,
seed), so the grades of one seed fly the same trajectory with independent sensor noise.
``fgo`` runs live (fixed lag) and batch on the same frames.

Outage layers are the height layers during which the receiver reported no usable fix for
all or part of the time. Per layer: the vector error of the layer-mean wind against the
simulated air, the stated sigmas, the quality flag, and inswind's bound
(:func:`inswind.scenarios.bound_run.run_scenario_bound` on the flight's own trajectory,
preset and calibration, with the factor graph's measurements as the evaluation's bound
columns take them, :func:`inswind.scenarios.evaluation.aiding_of`: baro + mag + GNSS, plus
``itemp`` where the frames carry the IMU temperature; the receiver's own no-fix intervals
are the bound's GNSS outages; filter covariance for live, smoother for batch) at the
layer's mid-time, as the component sigma ``sqrt((s_E^2 + s_N^2) / 2)``.

Pooled per case over the seeds (:func:`summarize`): mean of the per-flight mean vector
errors and its standard deviation over flights, the maximum vector error, the mean stated
vector sigma ``hypot(sigma_u, sigma_v)``, the share of outage layers flagged usable
(quality not ``unusable``) and with an error below 1 m/s, the coverage of the 95 % error
ellipse and the mean NEES (diagonal covariance; layers without sigma count as not covered,
``scenarios/evaluation/metrics.py``), the RMS component error, the RMS component bound
over the same layers, and their ratio measured / bound; then the air floor: per layer the
layer mean of the true sonde velocity minus the layer-mean true air wind over the
layer's own span (:func:`inswind.scenarios.evaluation.bounds.air_floor_uv`, what no
estimator of the sonde's velocity beats: the bound is the sonde's), its RMS per component
over the same layers, the bound with it ``sqrt(bound^2 + floor^2)`` and the ratio
measured / bound with the floor. Records carry per layer ``floor_u``, ``floor_v`` and
``floor`` (the flight's RMS over all its height layers after release); records without
them leave the floor columns empty.

Each flight's per-layer record is appended to ``--out`` (JSON lines) as soon as it is
done; a rerun with the same ``--out`` skips the flights already there, and
``--summary-only`` prints the table from the file. The last two columns are the RMS
component error and bound, and the air floor and bound with it, of the same flights'
layers with a fix throughout (after release): the estimator's floor with GNSS, to read the
outage figures against.

    python benchmarks/gnss_outage.py --seeds 1,2,3 --outages 300,600,1200 \\
        --presets consumer,industrial,tactical --calibrations none,factory \\
        --jobs 2 --out gnss_outage.jsonl
    python benchmarks/gnss_outage.py --seeds 1,2,3 --outages 300 --presets paper \\
        --calibrations none,factory --out gnss_outage.jsonl
    python benchmarks/gnss_outage.py --summary-only --out gnss_outage.jsonl --markdown

``--scenario`` flies another scenario's trajectory and wind (its own jamming replaced by
the outage here) and ``--jam-start`` moves the outage (s after release), e.g. into the
idealised jet of ``gnss_jam_20min_jet`` (peak 50 m/s at 11 km above mean sea level; the
simulated sonde of seed 1 crosses the peak speed 2222 s after release: a 10-minute
outage from 1920 s is centred on it)::

    python benchmarks/gnss_outage.py --scenario gnss_jam_20min_jet --jam-start 1920 \\
        --outages 600 --seeds 1,2,3 --presets consumer,industrial,tactical \\
        --calibrations factory --out gnss_outage.jsonl

Rows of another scenario or start carry them in the outage column.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides
from inswind.scenarios.bound_run import run_scenario_bound
from inswind.scenarios.evaluation.bounds import (
    aiding_of,
    air_floor_rms,
    air_floor_uv,
    bound_with_air_floor,
)
from inswind.scenarios.evaluation.metrics import CHI2_2DOF_95, mahalanobis2
from inswind.scenarios.simulate import simulate_scenario

SCENARIO = "gnss_clean"
JAM_START_S = 600.0
AFTER_S = 300.0
MODES = ("fixed_lag", "batch")
#: which covariance of the bound belongs to which mode
BOUND_KIND = {"fixed_lag": "filter", "batch": "smoother"}


def no_fix_intervals_s(t_after_launch_s: np.ndarray, ok: np.ndarray,
                       dt_s: float = 1.0) -> list[tuple[float, float]]:
    """Contiguous runs of frames without a usable fix, ``[first bad, next good)`` in s after
    release, clipped at the release (the bound's GNSS outages)."""
    out: list[tuple[float, float]] = []
    start = None
    for t, good in zip(t_after_launch_s, ok, strict=True):
        if not good and start is None:
            start = float(t)
        elif good and start is not None:
            out.append((start, float(t)))
            start = None
    if start is not None:
        out.append((start, float(t_after_launch_s[-1]) + dt_s))
    return [(max(a, 0.0), b) for a, b in out if b > 0.0]


def run_flight(outage_s: float, preset: str, calibration: str, seed: int,
               modes: Sequence[str] = MODES, scenario: str = SCENARIO,
               jam_start_s: float = JAM_START_S, overrides: Sequence[str] = ()
               ) -> dict[str, Any]:
    """Simulate one jammed flight, run ``fgo`` in each mode and the bound; per-layer
    records of the outage layers per mode. ``overrides``: ``KEY=JSON`` options of the
    estimator's configuration (:func:`~inswind.estimators.fgo.apply_overrides`)."""
    t0 = time.monotonic()
    duration_s = jam_start_s + outage_s + AFTER_S
    fl = simulate_scenario(scenario, seed, duration_s=duration_s,
                           sensor_preset=preset, calibration=calibration,
                           gnss_jam=((jam_start_s, jam_start_s + outage_s),),
                           keep_trajectory=True)
    tn = np.array([s.t_ns for s in fl.truth])
    w = np.array([s.wind_n_mps for s in fl.truth])
    vs = np.array([s.v_n_mps[:2] for s in fl.truth])
    launch_ns = next(s.t_ns for s in fl.truth if s.launched)
    ft = np.array([f.t_ns for f in fl.frames])
    ok = np.array([f.gnss is not None and f.gnss.usable for f in fl.frames])
    outages = no_fix_intervals_s((ft - launch_ns) / 1e9, ok)
    itemp = getattr(fl.frames[0], "sensor_temp_k", None) is not None
    aiding = aiding_of("fgo", overrides=(("gnss", True),), internal_temperature=itemp)
    assert aiding is not None
    t1 = time.monotonic()
    bres = run_scenario_bound(preset, calibration, aiding, scenario=scenario, seed=seed,
                              duration_s=duration_s,
                              gnss_outages_s=outages, trajectory=fl.trajectory)
    bound_s = time.monotonic() - t1
    fl.trajectory = None  # ~60 MB: not needed any more
    comp = {k: np.sqrt(0.5 * (en[:, 0] ** 2 + en[:, 1] ** 2))
            for k, en in (("filter", bres.filter_en), ("smoother", bres.smoother_en))}
    rec: dict[str, Any] = dict(outage_s=outage_s, preset=preset, calibration=calibration,
                               seed=seed, scenario=scenario, jam_start_s=jam_start_s,
                               aiding=aiding, no_fix_s=outages,
                               sim_s=t1 - t0, bound_s=bound_s, modes={})
    for mode in modes:
        t2 = time.monotonic()
        est = FactorGraphEstimator(apply_overrides(FactorGraphConfig(
            calibration=calibration, sensor_suite=preset, mode=mode),  # type: ignore[arg-type]
            {k: json.loads(v) for k, v in (s.split("=", 1) for s in overrides)}))
        for f in fl.frames:
            est.push(f)
        prof = est.finish()
        keys = ("t_mid_s", "err_u", "err_v", "sigma_u", "sigma_v", "quality", "bound",
                "floor_u", "floor_v", "floor")
        outage_layers: dict[str, list[Any]] = {k: [] for k in keys}
        fix_layers: dict[str, list[Any]] = {k: [] for k in keys}
        hl = [lw for lw in prof.layers if lw.kind == "height"
              and 0.5 * (lw.t_start_ns + lw.t_end_ns) >= launch_ns]
        d_uv = air_floor_uv(np.array([lw.t_start_ns for lw in hl], dtype=np.int64),
                            np.array([lw.t_end_ns for lw in hl], dtype=np.int64),
                            tn, vs, w)
        # the flight's air floor: RMS per component over all its height layers after release
        floor_flight = air_floor_rms(d_uv)
        row = {id(lw): j for j, lw in enumerate(hl)}
        for lw in prof.layers:
            if lw.kind != "height":
                continue
            m = (ft >= lw.t_start_ns) & (ft <= lw.t_end_ns)
            t_mid = (0.5 * (lw.t_start_ns + lw.t_end_ns) - launch_ns) / 1e9
            if t_mid < 0.0:
                continue
            layers = fix_layers if ok[m].all() else outage_layers
            mt = (tn >= lw.t_start_ns) & (tn <= lw.t_end_ns)
            tu, tv = w[mt].mean(axis=0)
            layers["t_mid_s"].append(t_mid)
            layers["err_u"].append(lw.u_mps - float(tu))
            layers["err_v"].append(lw.v_mps - float(tv))
            layers["sigma_u"].append(math.nan if lw.sigma_u_mps is None else lw.sigma_u_mps)
            layers["sigma_v"].append(math.nan if lw.sigma_v_mps is None else lw.sigma_v_mps)
            layers["quality"].append(lw.quality)
            layers["bound"].append(float(np.interp(t_mid, bres.t_after_launch_s,
                                                   comp[BOUND_KIND[mode]])))
            j = row[id(lw)]
            layers["floor_u"].append(float(d_uv[j, 0]))
            layers["floor_v"].append(float(d_uv[j, 1]))
            layers["floor"].append(floor_flight)
        rec["modes"][mode] = dict(layers=outage_layers, fix_layers=fix_layers,
                                  run_s=time.monotonic() - t2,
                                  integrity=str(prof.diagnostics.get("gnss_integrity")),
                                  solve={k: prof.diagnostics.get(k) for k in (
                                      "batch_total_s", "batch_error", "batch_refreshes",
                                      "batch_lm_iterations", "batch_max_shift_m",
                                      "batch_refresh_settled")})
    return rec


def flight_stats(layers: dict[str, Sequence[Any]]) -> dict[str, float]:
    """Per-flight figures of one mode's outage layers (see :func:`summarize`)."""
    eu = np.asarray(layers["err_u"], dtype=float)
    ev = np.asarray(layers["err_v"], dtype=float)
    e = np.hypot(eu, ev)
    return dict(n=float(e.size), mean=float(e.mean()) if e.size else math.nan)


def summarize(flights: Iterable[dict[str, Sequence[Any]]]) -> dict[str, float]:
    """Pool the outage layers of several flights (seeds) of one case.

    ``flights``: per flight the per-layer lists ``err_u``, ``err_v`` (estimate - truth,
    m/s), ``sigma_u``, ``sigma_v`` (stated 1-sigma, NaN if none), ``quality`` and ``bound``
    (the bound's component 1-sigma at the layer, m/s). Returns ``flights``, ``layers``;
    ``mean`` / ``sd``: mean and standard deviation (ddof 1; NaN for one flight) over
    flights of the per-flight mean vector error; ``max`` vector error over all layers;
    ``sigma``: mean stated vector sigma ``hypot(sigma_u, sigma_v)`` (layers with sigmas);
    ``usable``, ``below1``, ``coverage``: shares of all layers flagged not ``unusable``,
    with vector error < 1 m/s, with NEES < 5.991 (no sigma: not covered); ``nees``: mean
    NEES of the layers with sigmas; ``rms_err``: RMS component error
    ``sqrt(mean((e_u^2 + e_v^2) / 2))``; ``rms_bound``: ``sqrt(mean(bound^2))``;
    ``ratio``: ``rms_err / rms_bound``; where the layers carry ``floor_u``, ``floor_v``
    (layer-mean true sonde velocity minus layer-mean true air wind, m/s):
    ``floor``: its RMS per component ``sqrt(mean((f_u^2 + f_v^2) / 2))``,
    ``bound_floor``: ``sqrt(rms_bound^2 + floor^2)``, ``ratio_floor``:
    ``rms_err / bound_floor`` (NaN without them).
    """
    fl = [f for f in flights if len(f["err_u"])]
    if not fl:
        return dict(flights=0.0, layers=0.0)
    cat = {k: np.concatenate([np.asarray(f[k], dtype=float) for f in fl])
           for k in ("err_u", "err_v", "sigma_u", "sigma_v", "bound")}
    quality = [q for f in fl for q in f["quality"]]
    e = np.hypot(cat["err_u"], cat["err_v"])
    per_flight = np.array([flight_stats(f)["mean"] for f in fl])
    sig = np.hypot(cat["sigma_u"], cat["sigma_v"])
    nees = mahalanobis2(cat["err_u"], cat["err_v"], cat["sigma_u"], cat["sigma_v"])
    has = np.isfinite(nees)
    rms_err = float(np.sqrt(np.mean(0.5 * (cat["err_u"] ** 2 + cat["err_v"] ** 2))))
    rms_bound = float(np.sqrt(np.mean(cat["bound"] ** 2)))
    if all(len(f.get("floor_u", ())) == len(f["err_u"]) for f in fl):
        fu = np.concatenate([np.asarray(f["floor_u"], dtype=float) for f in fl])
        fv = np.concatenate([np.asarray(f["floor_v"], dtype=float) for f in fl])
        floor = air_floor_rms(np.column_stack([fu, fv]))
    else:
        floor = math.nan
    bound_floor = float(bound_with_air_floor(rms_bound, floor))
    return dict(
        flights=float(len(fl)), layers=float(e.size),
        mean=float(per_flight.mean()),
        sd=float(per_flight.std(ddof=1)) if len(fl) > 1 else math.nan,
        max=float(e.max()),
        sigma=float(np.mean(sig[np.isfinite(sig)])) if np.isfinite(sig).any() else math.nan,
        usable=float(np.mean([q != "unusable" for q in quality])),
        below1=float(np.mean(e < 1.0)),
        coverage=float(np.mean(has & (np.where(has, nees, np.inf) < CHI2_2DOF_95))),
        nees=float(np.mean(nees[has])) if has.any() else math.nan,
        rms_err=rms_err, rms_bound=rms_bound,
        ratio=rms_err / rms_bound if rms_bound > 0 else math.nan,
        floor=floor, bound_floor=bound_floor,
        ratio_floor=rms_err / bound_floor if bound_floor > 0 else math.nan,
    )


# --- driver ---------------------------------------------------------------------------------
Key = tuple[float, str, str, int, str, float]


def _key(outage_s: float, preset: str, cal: str, seed: int, scenario: str = SCENARIO,
         jam_start_s: float = JAM_START_S) -> Key:
    return (float(outage_s), preset, cal, int(seed), scenario, float(jam_start_s))


def _rkey(r: dict[str, Any]) -> Key:
    """A record's key (records without scenario / start are the defaults')."""
    return _key(r["outage_s"], r["preset"], r["calibration"], r["seed"],
                r.get("scenario", SCENARIO), r.get("jam_start_s", JAM_START_S))


def _done(path: Path) -> dict[Key, dict[str, Any]]:
    out: dict[Key, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                out[_rkey(r)] = r
    return out


def _work(args: tuple[float, str, str, int, tuple[str, ...], str, float, tuple[str, ...]]
          ) -> dict[str, Any]:
    outage_s, preset, cal, seed, modes, scenario, start, over = args
    try:
        return run_flight(outage_s, preset, cal, seed, modes, scenario, start, over)
    except Exception as exc:  # noqa: BLE001 - one failed flight is reported, the rest run
        return dict(outage_s=outage_s, preset=preset, calibration=cal, seed=seed,
                    scenario=scenario, jam_start_s=start,
                    error=f"{type(exc).__name__}: {exc}")


def _case_label(outage_s: float, scenario: str, jam_start_s: float) -> str:
    """The outage cell: its length in minutes, and where it starts when not the default."""
    label = f"{outage_s / 60:g}"
    if scenario != SCENARIO or jam_start_s != JAM_START_S:
        label += f" ({scenario}, from {jam_start_s:g} s)"
    return label


_MODE_WORD = {"fixed_lag": "live", "batch": "batch"}
_PRESET_ORDER = ("paper", "consumer", "industrial", "tactical")


def table(records: Iterable[dict[str, Any]], markdown: bool = False) -> str:
    """The pooled table of the records (one row per outage, preset, calibration, mode)."""
    groups: dict[tuple[float, str, str, str, str, float], list[dict[str, Any]]] = {}
    fix: dict[tuple[float, str, str, str, str, float], list[dict[str, Any]]] = {}
    seeds: dict[tuple[float, str, str, str, str, float], list[int]] = {}
    for r in records:
        if "error" in r:
            continue
        _, _, _, _, scen, start = _rkey(r)
        for mode, m in r["modes"].items():
            k = (r["outage_s"], r["preset"], r["calibration"], mode, scen, start)
            groups.setdefault(k, []).append(m["layers"])
            fix.setdefault(k, []).append(m.get("fix_layers") or {"err_u": []})
            seeds.setdefault(k, []).append(r["seed"])
    order = sorted(groups, key=lambda k: (k[4] != SCENARIO, k[4], k[5], k[0],
                                          _PRESET_ORDER.index(k[1])
                                          if k[1] in _PRESET_ORDER else 9, k[2],
                                          MODES.index(k[3]) if k[3] in MODES else 9))
    head = ["outage (min)", "IMU", "calibration", "mode", "seeds", "layers",
            "mean error (m/s)", "max error (m/s)", "mean sigma (m/s)", "usable",
            "error < 1 m/s", "in 95 % ellipse", "mean NEES", "RMS comp. error (m/s)",
            "RMS comp. bound (m/s)", "error / bound", "air floor (m/s)",
            "bound with air floor (m/s)", "error / bound with air floor",
            "with fix: RMS comp. error / bound (m/s)",
            "with fix: air floor / bound with air floor (m/s)"]
    rows = []
    for k in order:
        s = summarize(groups[k])
        f = summarize(fix[k])
        ref = f"{f['rms_err']:.2f} / {f['rms_bound']:.3g}" if f["layers"] else ""
        ref_f = (f"{f['floor']:.3g} / {f['bound_floor']:.3g}"
                 if f["layers"] and math.isfinite(f["floor"]) else "")
        sd = "" if math.isnan(s["sd"]) else f" ± {s['sd']:.2f}"
        rows.append([_case_label(k[0], k[4], k[5]), k[1], k[2], _MODE_WORD.get(k[3], k[3]),
                     ",".join(str(x) for x in sorted(seeds[k])), f"{s['layers']:.0f}",
                     f"{s['mean']:.2f}{sd}", f"{s['max']:.2f}", f"{s['sigma']:.2f}",
                     f"{100 * s['usable']:.0f} %", f"{100 * s['below1']:.0f} %",
                     f"{100 * s['coverage']:.0f} %", f"{s['nees']:.3g}",
                     f"{s['rms_err']:.2f}", f"{s['rms_bound']:.3g}", f"{s['ratio']:.3g}",
                     _g(s["floor"]), _g(s["bound_floor"]), _g(s["ratio_floor"]), ref, ref_f])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
    else:
        lines = ["  ".join(head)] + ["  ".join(r) for r in rows]
    return "\n".join(lines)


def _g(x: float) -> str:
    """3 significant figures; empty where not known (records without the air floor)."""
    return f"{x:.3g}" if math.isfinite(x) else ""


def _csv(text: str, conv: type = str) -> list[Any]:
    return [conv(x) for x in text.split(",") if x.strip()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1", help="comma-separated seeds (default 1)")
    ap.add_argument("--outages", default="300,600,1200", help="outage lengths (s)")
    ap.add_argument("--presets", default="consumer,industrial,tactical")
    ap.add_argument("--calibrations", default="none,factory")
    ap.add_argument("--modes", default="fixed_lag,batch")
    ap.add_argument("--scenario", default=SCENARIO,
                    help=f"scenario whose trajectory and wind are flown (default {SCENARIO})")
    ap.add_argument("--jam-start", type=float, default=JAM_START_S,
                    help=f"start of the full jamming, s after release (default "
                         f"{JAM_START_S:g}); the flight ends {AFTER_S:g} s after the outage"),
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--out", type=Path, default=Path("gnss_outage.jsonl"),
                    help="per-flight records, appended as they finish (JSON lines)")
    ap.add_argument("--summary-only", action="store_true",
                    help="print the table of the records in --out and stop")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="estimator option by its dotted path (e.g. "
                         "batch.refresh_passes=3); use a fresh --out per setting")
    a = ap.parse_args()
    done = _done(a.out)
    if not a.summary_only:
        modes = tuple(_csv(a.modes))
        bad = [m for m in modes if m not in MODES]
        if bad:
            ap.error(f"unknown mode(s) {', '.join(bad)}; known: {', '.join(MODES)}")
        # seed-major order: an interrupted run leaves whole seeds of every case
        todo = [(o, p, c, s, modes, a.scenario, a.jam_start, tuple(a.set))
                for s in _csv(a.seeds, int)
                for o in _csv(a.outages, float) for p in _csv(a.presets)
                for c in _csv(a.calibrations)
                if _key(o, p, c, s, a.scenario, a.jam_start) not in done]
        print(f"{len(todo)} flights to run ({len(done)} already in {a.out})", flush=True)
        ctx = mp.get_context("fork")
        with ctx.Pool(max(1, a.jobs)) if a.jobs > 1 else _Serial() as pool, \
                a.out.open("a") as fh:
            for r in pool.imap_unordered(_work, todo):
                fh.write(json.dumps(r) + "\n")
                fh.flush()
                k = _rkey(r)
                done[k] = r
                if "error" in r:
                    print(f"{k}: FAILED {r['error']}", flush=True)
                    continue
                runs = " ".join(f"{_MODE_WORD[m]} {v['run_s']:.0f} s"
                                for m, v in r["modes"].items())
                print(f"{k}: sim {r['sim_s']:.0f} s, bound {r['bound_s']:.0f} s, {runs}",
                      flush=True)
    print(table(done.values(), markdown=a.markdown))


class _Serial:
    """``imap_unordered`` in this process (``--jobs 1``)."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @staticmethod
    def imap_unordered(fn: Any, items: Iterable[Any]) -> Iterable[Any]:
        return map(fn, items)


if __name__ == "__main__":
    main()
