"""The evaluation's report: markdown tables and a JSON-able summary of the flight results.

Every error figure comes from :mod:`.metrics`; the bound columns come from a
:class:`~.bounds.BoundSource` (default: inswind's own bound computed on each evaluated
flight, :class:`~.bounds.FlightBoundSource`); the plots from :mod:`.plots`. Nothing here
simulates or estimates.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from inswind import __version__
from inswind.scenarios.catalog import get_scenario
from inswind.scenarios.evaluation import metrics, runs
from inswind.scenarios.evaluation.bounds import (
    BoundSource,
    FlightBoundSource,
    air_floor_rms,
    bound_with_air_floor,
)
from inswind.scenarios.evaluation.metrics import (
    CHI2_2DOF_95,
    COMPARE_TIMES_S,
    LayerTable,
    Table2Stats,
    compare_window,
    consistency_stats,
    rms_component_error,
    seed_sd,
    subset,
    table2_stats,
)
from inswind.scenarios.evaluation.runs import (
    GRADE_PRESETS,
    EvalConfig,
    FlightResult,
    ResultIndex,
    aided_keys,
    grade_calib_keys,
    grade_scenarios,
    mode_setting,
)

__all__ = ["Report", "build_report", "definitions_text", "jsonable", "md_table"]


def _f(x: float, digits: int | None = None) -> str:
    """Compact number: NaN -> em dash; 3 significant figures for big values."""
    if x is None or not math.isfinite(x):
        return "—"
    if digits is not None:
        return f"{x:.{digits}f}"
    a = abs(x)
    if a >= 1000:
        return f"{x:.3g}" if a >= 1e5 else f"{x:.0f}"
    if a >= 100:
        return f"{x:.0f}"
    if a >= 10:
        return f"{x:.1f}"
    if 0 < a < 0.01:
        return f"{x:.2g}"
    return f"{x:.2f}"


def _pm(avg: float, sd: float, digits: int | None = None) -> str:
    """``avg ± sd`` (the spread across seeds); ``avg`` alone where there is no spread."""
    if not math.isfinite(sd):
        return _f(avg, digits)
    return f"{_f(avg, digits)} ± {_f(sd, digits)}"


def md_table(headers: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A GitHub-flavoured markdown table."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


_T2_HEADERS = ("avg speed err (m/s)", "max speed err (m/s)", "avg dir err (deg)",
               "max dir err (deg)", "avg rel speed err (%)", "max rel speed err (%)")


def _t2_cells(s: Table2Stats) -> list[str]:
    return [_pm(s.avg_speed_err, s.sd_seed_avg_speed_err), _f(s.max_speed_err),
            _pm(s.avg_dir_err, s.sd_seed_avg_dir_err), _f(s.max_dir_err),
            _pm(s.avg_rel_pct, s.sd_seed_avg_rel_pct), _f(s.max_rel_pct),
            _pm(s.pct_in_spec, s.sd_seed_pct_in_spec, 0), str(s.n_layers), str(s.n_flights)]


@dataclass
class Report:
    """The evaluation's report: markdown for stdout/report.md and a JSON-able summary."""

    markdown: str
    summary: dict[str, Any]
    plots: list[Path]
    failures: list[str]


Setting = Callable[[str], tuple[str, str]]


def variants(cfg: EvalConfig) -> list[tuple[str, Setting]]:
    """(label, scenario -> (preset, calibration)) of the custom setting and each mode."""
    out: list[tuple[str, Setting]] = []
    if cfg.custom is not None:
        custom = cfg.custom

        def custom_setting(sc: str) -> tuple[str, str]:
            spec = get_scenario(sc)
            return (custom[0] or spec.sensor_preset, custom[1] or spec.calibration)
        out.append(("custom", custom_setting))
    for mode in cfg.modes:
        out.append((mode, lambda sc, m=mode: mode_setting(m, sc)))  # type: ignore[misc]
    return out


def _section_modes(cfg: EvalConfig, idx: ResultIndex, summary: dict[str, Any]) -> list[str]:
    out = ["## Table II: layer-wind errors against truth", "",
           "Height layers (300 m), pooled over seeds; `±` is the spread (sample s.d.) of the "
           "per-seed averages. \"in spec\" = % of layers meeting 10 % / 10 deg (vector error "
           "<= 1 m/s where the true speed is below 10 m/s). Paper = [Ye] Table II as "
           "published (average speed error, average direction error, maximum relative speed "
           "error only).", ""]
    headers = ["scenario", "mode", "estimator", *_T2_HEADERS, "in spec (%)", "layers",
               "flights"]
    rows: list[list[str]] = []
    summary["table2"] = []
    vs = variants(cfg)
    for sc in cfg.scenarios:
        paper = get_scenario(sc).paper_table2
        if paper is not None:
            rows.append([sc, "paper (published)", "[Ye]", _f(paper[0]), "—", _f(paper[1]), "—",
                         "—", _f(paper[2]), "—", "—", "—"])
        for mode, setting in vs:
            preset, calib = setting(sc)
            keys = [(sc, s, preset, calib, "") for s in cfg.seeds]
            for est in cfg.estimators:
                st = table2_stats(idx.tables(keys, est))
                label = mode if mode != "custom" else f"{preset}/{calib}"
                rows.append([sc, label, est, *_t2_cells(st)])
                summary["table2"].append({"scenario": sc, "mode": label, "estimator": est,
                                          "sensor_preset": preset, "calibration": calib,
                                          **dataclasses.asdict(st)})
    out += [md_table(headers, rows), ""]

    out += ["## Consistency of the published uncertainty", "",
            f"Coverage: % of layers whose truth lies inside the reported 95 % ellipse "
            f"(NEES < {CHI2_2DOF_95:.3f}, diagonal covariance from sigma_u, sigma_v: LayerWind "
            "has no u-v correlation term); layers without sigmas count as not covered. "
            "Consistent: coverage 95 %, mean NEES 2. Flags are the estimator's own. "
            "Last column: RMS vector difference between the estimate and the mean *sonde* "
            "velocity (diagnostic: what an INS actually measures). `±`: spread (sample s.d.) "
            "of the per-seed figure.", ""]
    headers = ["scenario", "mode", "estimator", "coverage 95 % (%)", "coverage, usable (%)",
               "speed coverage (%)", "mean NEES", "median NEES", "good (%)", "uncertain (%)",
               "unusable (%)", "RMS vec err usable (m/s)", "RMS vs sonde (m/s)"]
    rows = []
    summary["consistency"] = []
    for sc in cfg.scenarios:
        for mode, setting in vs:
            preset, calib = setting(sc)
            keys = [(sc, s, preset, calib, "") for s in cfg.seeds]
            for est in cfg.estimators:
                c = consistency_stats(idx.tables(keys, est))
                label = mode if mode != "custom" else f"{preset}/{calib}"
                rows.append([sc, label, est,
                             _pm(100 * c.coverage95, 100 * c.sd_seed_coverage95, 0),
                             _f(100 * c.coverage95_usable, 0), _f(100 * c.speed_coverage95, 0),
                             _pm(c.mean_nees, c.sd_seed_mean_nees), _f(c.median_nees),
                             _f(100 * c.frac_good, 0),
                             _f(100 * c.frac_uncertain, 0), _f(100 * c.frac_unusable, 0),
                             _pm(c.rms_vec_err_usable, c.sd_seed_rms_vec_err_usable),
                             _f(c.rms_vec_err_vs_sonde)])
                summary["consistency"].append({"scenario": sc, "mode": label, "estimator": est,
                                               **dataclasses.asdict(c)})
    out += [md_table(headers, rows), ""]
    return out


def _section_levels(cfg: EvalConfig, idx: ResultIndex, summary: dict[str, Any]) -> list[str]:
    """RMS vector error at the WMO standard pressure levels, per mode and estimator."""
    cols: list[tuple[str, str, list[LayerTable]]] = []
    for mode in cfg.modes:
        keys = [(sc, s, *mode_setting(mode, sc), "") for sc in cfg.scenarios
                for s in cfg.seeds]
        for est in cfg.estimators:
            tabs = [idx.by_key[k].level_tables[est] for k in keys
                    if k in idx.by_key and idx.by_key[k].error is None
                    and est in idx.by_key[k].level_tables]
            cols.append((mode, est, tabs))
    p_all = sorted({round(float(p)) for _, _, tabs in cols for t in tabs
                    for p in getattr(t, "p_level_pa", np.zeros(0))}, reverse=True)
    if not p_all:
        return []
    out = ["## WMO standard pressure levels", "",
           "RMS vector error (m/s) of the level winds (±150 m about the level), pooled over "
           "scenarios and seeds; in brackets the number of level winds.", ""]
    headers = ["level (hPa)"] + [f"{m} {e}" for m, e, _ in cols]
    rows = []
    summary["levels"] = {"p_hpa": [p / 100.0 for p in p_all], "columns": {}}
    for p in p_all:
        row = [f"{p / 100.0:g}"]
        for m, e, tabs in cols:
            errs = np.concatenate([t.vec_err[np.round(t.p_level_pa) == p] for t in tabs]
                                  ) if tabs else np.zeros(0)
            rms = float(np.sqrt(np.mean(errs**2))) if errs.size else math.nan
            row.append(f"{_f(rms)} ({errs.size})")
            summary["levels"]["columns"].setdefault(f"{m} {e}", []).append(rms)
        rows.append(row)
    out += [md_table(headers, rows), ""]
    return out


def _section_grades(cfg: EvalConfig, idx: ResultIndex, summary: dict[str, Any]) -> list[str]:
    if not cfg.grades:
        return []
    out = [f"## Sensor grades (faithful sensors, calibration "
           f"{', '.join(cfg.grade_calibrations)})", "",
           f"Pooled over scenarios {', '.join(grade_scenarios(cfg))} and seeds "
           f"{', '.join(map(str, cfg.grade_seeds))}; `±` here is the s.d. of the per-flight "
           "averages (across scenarios and seeds). Target: 10 % / 10 deg (1 m/s at low "
           "wind); \"in spec\" = % of layers meeting it. \"usable\" = % of layers not "
           "flagged unusable by the estimator.", ""]
    headers = ["grade", "calibration", "estimator", *_T2_HEADERS, "in spec (%)", "layers",
               "flights", "coverage 95 % (%)", "mean NEES", "usable (%)"]
    rows = []
    summary["grades"] = []
    for grade in cfg.grades:
        for calib in cfg.grade_calibrations:
            for est in cfg.estimators:
                tabs = idx.tables(grade_calib_keys(cfg, grade, calib), est)
                st, c = table2_stats(tabs), consistency_stats(tabs)
                rows.append([grade, calib, est, *_t2_cells(st),
                             _pm(100 * c.coverage95, 100 * c.sd_seed_coverage95, 0),
                             _pm(c.mean_nees, c.sd_seed_mean_nees),
                             _f(100 * (1 - c.frac_unusable), 0)])
                summary["grades"].append({"grade": grade, "calibration": calib,
                                          "estimator": est, **dataclasses.asdict(st),
                                          "coverage95": c.coverage95,
                                          "sd_seed_coverage95": c.sd_seed_coverage95,
                                          "mean_nees": c.mean_nees,
                                          "frac_unusable": c.frac_unusable})
    out += [md_table(headers, rows), ""]
    return out


DISAGREE_BELOW = 0.7
"""A ratio under this means the bound and the simulator disagree about a term."""
TARGET_BATCH, TARGET_LIVE = 1.3, 1.5
"""Targets: batch factor graph against its smoother bound, live against its filter bound."""
BOUND_TARGET_LIMIT_MPS = 20.0
"""The targets apply where the bound is below this (above it the flight is unusable)."""


def _bound_pairs(results: Sequence[FlightResult], est: str, bound: BoundSource
                 ) -> list[tuple[LayerTable, np.ndarray]]:
    """(layer table, the bound's component sigma at each layer's mid-time) per flight."""
    out = []
    for r in results:
        if r.error is None and est in r.tables:
            t = r.tables[est]
            out.append((t, bound.sigma_at(r, est, t.t_mid_s)))
    return out


def _pooled_bound(pairs: Sequence[tuple[LayerTable, np.ndarray]], mask_of: Callable[
        [LayerTable], np.ndarray]) -> float:
    """RMS of the bound's component sigma over the selected layers of every flight."""
    b = [s[mask_of(t)] for t, s in pairs]
    allb = np.concatenate(b) if b else np.zeros(0)
    allb = allb[np.isfinite(allb)]
    return float(np.sqrt(np.mean(allb**2))) if allb.size else math.nan


def _pooled_floor(tables: Sequence[LayerTable], mask_of: Callable[[LayerTable], np.ndarray]
                  ) -> float:
    """The air floor over the selected layers of every flight: RMS per component of the
    layer-mean true sonde velocity minus the layer-mean true air wind, each flight's layers
    from its own truth (:func:`~.bounds.air_floor_uv`; the tables' truth is the air's)."""
    d = [np.column_stack([t.sonde_u - t.true_u, t.sonde_v - t.true_v])[mask_of(t)]
         for t in tables if len(t)]
    return air_floor_rms(np.vstack(d)) if d else math.nan


def _with_floor(bound: float, floor: float) -> float:
    """``sqrt(bound^2 + floor^2)`` (NaN where either is missing)."""
    return float(bound_with_air_floor(bound, floor))


def _window(t_s: float) -> Callable[[LayerTable], np.ndarray]:
    """The layers :func:`~.metrics.rms_component_error` pools at ``t_s``."""
    def mask(table: LayerTable) -> np.ndarray:
        return compare_window(table.t_mid_s, t_s)
    return mask


def _verdict(ratio: float, sigma: float, est: str, kind: str) -> str:
    if not (math.isfinite(ratio) and math.isfinite(sigma)):
        return "—"
    big = sigma >= BOUND_TARGET_LIMIT_MPS
    if ratio < DISAGREE_BELOW:
        return "**bound and simulator disagree**" + (
            f" (bound >= {BOUND_TARGET_LIMIT_MPS:g} m/s)" if big else "")
    if big:
        return f"bound >= {BOUND_TARGET_LIMIT_MPS:g} m/s: unusable"
    if est != "fgo":
        return "reference"
    target = TARGET_BATCH if kind == "smoother" else TARGET_LIVE
    return f"within {target:g}" if ratio <= target else f"**above {target:g}**"


def _section_bound(cfg: EvalConfig, results: Sequence[FlightResult],
                   summary: dict[str, Any], bound: BoundSource) -> list[str]:
    """Measured RMS component error against the bound, per preset, calibration, estimator."""
    name = bound.name
    out = [f"## Against {bound.description}", "",
           "For each sensor preset and calibration, pooled over every flight of the Table II "
           "and grade runs with those sensors: the RMS of the u and v errors of the layers "
           "whose mid-time after launch is within ±10 % (at least ±60 s) of t (`±`: spread of "
           "the per-flight RMS); \"sigma\" = RMS of the estimator's own reported component "
           f"sigma there; \"{name}\" = RMS over the same layers of the component 1-sigma of "
           "inswind's bound *for that flight* (its own trajectory, sensors and calibration; "
           "raw INS: filter, aiding none; factor graph batch: smoother, aiding baro,mag; "
           "live fixed-lag: filter; + `itemp` for the factor graph where the frames carry "
           "the IMU temperature; the column \"bound used\" says which); "
           f"ratio = measured / {name} (`±`: spread of the per-flight ratios). Verdict: a "
           f"ratio under {DISAGREE_BELOW:g} means the bound and the simulator disagree about "
           "a term (not a success); the factor graph's targets are "
           f"<= {TARGET_BATCH:g} (batch, smoother bound) and <= {TARGET_LIVE:g} (live, filter "
           f"bound) where the bound is below {BOUND_TARGET_LIMIT_MPS:g} m/s; the raw INS is "
           "a reference. The bound is the error of the sonde's velocity; the layers are "
           "scored against the air's. \"air floor\" = RMS per component over the same "
           "layers of the layer-mean *true* sonde velocity minus the layer-mean true air "
           "wind (balloon lag and line offset, the swing left in a layer mean), from each "
           "flight's own truth: no estimator of the sonde's velocity beats it. "
           f"\"{name} with air floor\" = sqrt({name}^2 + floor^2) and the ratio against it "
           f"are stated beside the plain {name}; the verdict is on the plain ratio.", ""]
    headers = ["sensors", "calibration", "estimator", "bound used", "t after launch (s)",
               "measured RMS (m/s)", "reported sigma (m/s)", f"{name} 1-sigma (m/s)",
               f"measured / {name}", "verdict", "air floor (m/s)",
               f"{name} with air floor (m/s)", f"measured / {name} with air floor", "layers",
               "flights"]
    rows = []
    summary["bound"] = []
    std = [r for r in results if not r.run.case]
    calib_order = ("none", "factory", "ground_calibrated")
    settings = sorted({(r.run.sensor_preset, r.run.calibration) for r in std},
                      key=lambda pc: (GRADE_PRESETS.index(pc[0]) if pc[0] in GRADE_PRESETS
                                      else 99, pc[0],
                                      calib_order.index(pc[1]) if pc[1] in calib_order else 9,
                                      pc[1]))
    for preset, calib in settings:
        group = [r for r in std if (r.run.sensor_preset, r.run.calibration) == (preset, calib)]
        for est in cfg.estimators:
            pairs = _bound_pairs(group, est, bound)
            if not pairs:
                continue
            used = sorted({bound.setting(r, est) for r in group if est in r.tables})
            used_txt = "; ".join(used)
            if used_txt == "—":
                continue
            tabs = [t for t, _ in pairs]
            meas = rms_component_error(tabs)
            per_flight = [rms_component_error([t]) for t in tabs]
            entry: dict[str, Any] = {"sensors": preset, "calibration": calib, "estimator": est,
                                     "bound_used": used_txt, "times_s": list(COMPARE_TIMES_S),
                                     "measured": [], "sd_flight_measured": [],
                                     "reported_sigma": [], "bound": [], "ratio": [],
                                     "sd_flight_ratio": [], "verdict": [], "n": [],
                                     "air_floor": [], "bound_with_air_floor": [],
                                     "ratio_with_air_floor": [], "flights": len(tabs)}
            kind = "smoother" if "smoother" in used_txt else "filter"
            for j, (t, (rms, sig, n)) in enumerate(zip(COMPARE_TIMES_S, meas, strict=True)):
                sd = seed_sd([pf[j][0] for pf in per_flight])
                in_window = _window(t)
                ref = _pooled_bound(pairs, in_window)
                ratio = rms / ref if math.isfinite(ref) and ref > 0 else math.nan
                pfr = []
                for (tb, sg), pf in zip(pairs, per_flight, strict=True):
                    b1 = _pooled_bound([(tb, sg)], in_window)
                    if math.isfinite(b1) and b1 > 0 and math.isfinite(pf[j][0]):
                        pfr.append(pf[j][0] / b1)
                verdict = _verdict(ratio, ref, est, kind)
                floor = _pooled_floor(tabs, in_window)
                ref_f = _with_floor(ref, floor)
                ratio_f = rms / ref_f if math.isfinite(ref_f) and ref_f > 0 else math.nan
                rows.append([preset, calib, est, used_txt, f"{t:.0f}", _pm(rms, sd), _f(sig),
                             _f(ref), _pm(ratio, seed_sd(pfr)), verdict, _f(floor),
                             _f(ref_f), _f(ratio_f), str(n), str(len(tabs))])
                for k, v in (("measured", rms), ("sd_flight_measured", sd),
                             ("reported_sigma", sig), ("bound", ref), ("ratio", ratio),
                             ("sd_flight_ratio", seed_sd(pfr)), ("verdict", verdict),
                             ("n", n), ("air_floor", floor), ("bound_with_air_floor", ref_f),
                             ("ratio_with_air_floor", ratio_f)):
                    entry[k].append(v)
            summary["bound"].append(entry)
    if not rows:
        return []
    failed = sorted({f"{r.run.label} {e}: {b['error']}" for r in std
                     for e, b in r.bounds.items() if b.get("error")})
    out += [md_table(headers, rows), ""]
    if failed:
        out += ["Bounds that could not be computed (left out of the pooled bound):", ""]
        out += [f"- {f}" for f in failed] + [""]
    return out


AIDED_ROWS: tuple[tuple[str, str, str, bool], ...] = (
    # (label, aided case, estimator, only the layers inside the outage)
    ("INS only: raw INS", "ins", "raw_ins", False),
    ("INS only: factor graph (baro + mag)", "ins", "fgo", False),
    ("GNSS only (GNSS velocity low-passed)", "gnss", "gnss_lowpass", False),
    ("GNSS + INS (factor graph)", "gnss", "fgo", False),
    ("GNSS only, layers inside the outage", "gnss_outage", "gnss_lowpass", True),
    ("INS bridging the outage (factor graph), layers inside it", "gnss_outage", "fgo", True),
    ("GNSS + INS with the outage, whole flight", "gnss_outage", "fgo", False),
    ("theodolite only (angles + pressure height)", "tracking", "theodolite", False),
    ("theodolite + INS (factor graph)", "tracking", "fgo", False),
    ("radar only (angles + range)", "radar", "radar", False),
    ("radar + INS (factor graph)", "radar", "fgo", False),
)


def aided_selection(cfg: EvalConfig, idx: ResultIndex, case: str, est: str, inside: bool
                    ) -> list[tuple[FlightResult, LayerTable]]:
    """(flight, its layer table for ``est``, cut to the outage if ``inside``) per seed."""
    a, b = cfg.aided_outage_s
    out = []
    for k in aided_keys(cfg, case):
        r = idx.by_key.get(k)
        if r is None or r.error is not None or est not in r.tables:
            continue
        t = r.tables[est]
        if inside:
            t = subset(t, (t.t_mid_s >= a) & (t.t_mid_s <= b))
        out.append((r, t))
    return out


def _section_aided(cfg: EvalConfig, idx: ResultIndex, summary: dict[str, Any],
                   bound: BoundSource) -> list[str]:
    if not cfg.aided:
        return []
    a, b = cfg.aided_outage_s
    dur = cfg.aided_duration_s or get_scenario(cfg.aided_scenario).duration_s
    out = ["## Baselines beside every aided result", "",
           f"The same flights of scenario {cfg.aided_scenario} ({dur:g} s after release), "
           f"seeds {', '.join(map(str, cfg.aided_seeds))}, sensors {cfg.aided_sensors}, "
           f"calibration {cfg.aided_calibration}, flown with different ground equipment "
           "(only the sensors and the tracking change; the wind field and the flight's "
           "motion are the same draw). GNSS outage: full jamming "
           f"{a:g}-{b:g} s after release ({(b - a) / 60:.3g} minutes; the receiver's C/N0 "
           "ramps over 30 s either side); its rows marked \"inside\" take only the layers "
           "whose mid-time is in the outage, so the GNSS-only row shows the gap. Errors: "
           "layer means against the air's (metrics module); `±`: spread of the per-seed "
           "figure. Coverage: % of layers inside the 95 % ellipse (a layer without sigma "
           "counts as not covered); NEES: 2 for a consistent sigma. Bound: RMS over the "
           "same layers of inswind's bound on that flight (factor graph only: smoother, "
           "with the flight's measurements, the jamming interval as a GNSS outage); ratio "
           "= RMS component error / bound. With GNSS or tracking the bound is the error of "
           "the sonde's velocity alone: it does not model the sonde lagging the air or the "
           "swing left in a layer mean, which set the floor of every aided layer wind here "
           "(the GNSS-only baseline has the same floor), so an aided ratio far above 1 "
           "measures that floor, not the INS (verdict \"floor not in the bound\"); the "
           "INS-only rows have the verdicts of the bound table. \"air floor\" states that "
           "floor: RMS per component over the same layers of the layer-mean *true* sonde "
           "velocity minus the layer-mean true air wind, from each flight's own truth; "
           "\"bound with air floor\" = sqrt(bound^2 + floor^2) and the ratio against it "
           "stand beside the plain bound.", ""]
    headers = ["case", "estimator", "layers", "flights", "RMS vector err (m/s)",
               "avg speed err (m/s)", "max vector err (m/s)", "RMS component err (m/s)",
               "coverage 95 % (%)", "mean NEES", "usable (%)", "bound 1-sigma (m/s)",
               "err / bound", "verdict", "air floor (m/s)", "bound with air floor (m/s)",
               "err / bound with air floor"]
    rows = []
    summary["aided"] = []
    kind = "smoother" if cfg.fgo_mode == "batch" else "filter"
    for label, case, est, inside in AIDED_ROWS:
        sel = aided_selection(cfg, idx, case, est, inside)
        tabs = [t for _, t in sel]
        st, c = table2_stats(tabs), consistency_stats(tabs)
        rms_c = metrics.rms_component(tabs) if any(len(t) for t in tabs) else math.nan
        ve = np.concatenate([t.vec_err for t in tabs]) if tabs else np.zeros(0)
        rms_v = float(np.sqrt(np.mean(ve**2))) if ve.size else math.nan
        per_seed_v = [float(np.sqrt(np.mean(t.vec_err**2))) for t in tabs if len(t)]
        pairs = [(t, bound.sigma_at(r, est, t.t_mid_s)) for r, t in sel]
        bnd = _pooled_bound(pairs, lambda x: np.ones(len(x), dtype=bool))
        ratio = rms_c / bnd if math.isfinite(bnd) and bnd > 0 else math.nan
        floor = _pooled_floor(tabs, lambda x: np.ones(len(x), dtype=bool))
        bnd_f = _with_floor(bnd, floor)
        ratio_f = rms_c / bnd_f if math.isfinite(bnd_f) and bnd_f > 0 else math.nan
        n_layers = int(sum(len(t) for t in tabs))
        verdict = _verdict(ratio, bnd, est, kind)
        if case != "ins" and math.isfinite(ratio) and ratio >= DISAGREE_BELOW:
            verdict = "floor not in the bound"  # aided: sonde-minus-air and swing residual
        rows.append([label, est, str(n_layers), str(len(tabs)),
                     _pm(rms_v, seed_sd(per_seed_v)), _pm(st.avg_speed_err,
                                                        st.sd_seed_avg_speed_err),
                     _f(float(np.max(ve)) if ve.size else math.nan), _f(rms_c),
                     _pm(100 * c.coverage95, 100 * c.sd_seed_coverage95, 0),
                     _pm(c.mean_nees, c.sd_seed_mean_nees),
                     _f(100 * (1 - c.frac_unusable), 0), _f(bnd), _f(ratio),
                     verdict, _f(floor), _f(bnd_f), _f(ratio_f)])
        summary["aided"].append({"case": label, "aided_case": case, "estimator": est,
                                 "inside_outage": inside, "n_layers": n_layers,
                                 "n_flights": len(tabs), "rms_vec_err": rms_v,
                                 "sd_seed_rms_vec_err": seed_sd(per_seed_v),
                                 "rms_component_err": rms_c, "bound": bnd, "ratio": ratio,
                                 "air_floor": floor, "bound_with_air_floor": bnd_f,
                                 "ratio_with_air_floor": ratio_f,
                                 "verdict": verdict,
                                 **dataclasses.asdict(c)})
    out += [md_table(headers, rows), ""]
    return out


def _where(cfg: EvalConfig) -> str:
    if cfg.scheduler:
        return f"on the Dask scheduler at {cfg.scheduler}"
    if cfg.jobs == 0:
        return "in one process"
    return f"with {cfg.jobs} process(es)"


def _section_timing(cfg: EvalConfig, results: Sequence[FlightResult], wall_s: float,
                    summary: dict[str, Any], n_resumed: int) -> list[str]:
    ok = [r for r in results if r.error is None]
    resumed = (f" ({n_resumed} of them read back from the output folder, not re-run)"
               if n_resumed else "")
    out = ["## Cost", "",
           f"{len(results)} flights{resumed}, wall time {wall_s:.0f} s {_where(cfg)}. "
           "Per flight: wall-clock seconds inside the estimator (all pushes + finish), the "
           "per-frame push cost, and the launch time each estimator detected minus the "
           "truth's.", ""]
    headers = ["estimator", "flight length (s)", "total per flight: median (s)", "max (s)",
               "x real time", "finish median (s)", "push p50 (ms)", "push p99 (ms)",
               "launch detection error: mean (s)", "max abs (s)"]
    rows = []
    summary["timing"] = {"wall_s": wall_s, "jobs": cfg.jobs, "scheduler": cfg.scheduler,
                         "n_flights": len(results), "n_resumed": n_resumed,
                         "simulate_median_s": (float(np.median([r.sim_s for r in results]))
                                               if results else math.nan)}
    for est in cfg.estimators:
        rs = [r for r in ok if est in r.est_total_s]
        if not rs:
            continue
        tot = np.array([r.est_total_s[est] for r in rs])
        fl = np.array([r.flight_s for r in rs])
        le = np.array([r.launch_err_s.get(est, math.nan) for r in rs])
        rows.append([est, _f(float(np.median(fl))), _f(float(np.median(tot))),
                     _f(float(tot.max())), _f(float(np.median(fl / tot))),
                     _f(float(np.median([r.est_finish_s[est] for r in rs]))),
                     _f(float(np.median([r.push_p50_ms[est] for r in rs]))),
                     _f(float(np.median([r.push_p99_ms[est] for r in rs]))),
                     _f(metrics._nanmean(le)), _f(metrics._nanmax(np.abs(le)))])
        summary["timing"][est] = {"median_total_s": float(np.median(tot)),
                                  "max_total_s": float(tot.max()),
                                  "median_flight_s": float(np.median(fl))}
    bsec = [r.bound_s for r in results if math.isfinite(r.bound_s)]
    summary["timing"]["bound_median_s"] = float(np.median(bsec)) if bsec else math.nan
    out += [md_table(headers, rows), "",
            f"Simulation: median {_f(summary['timing']['simulate_median_s'])} s per flight; "
            f"inswind's bound (every estimator's aiding of the flight): median "
            f"{_f(summary['timing']['bound_median_s'])} s per flight.", ""]
    return out


def build_report(cfg: EvalConfig, results: Sequence[FlightResult], *, command: str,
                 wall_s: float, out_dir: Path | None, n_resumed: int = 0,
                 bound: BoundSource | None = None) -> Report:
    """Markdown report, JSON summary and (if ``out_dir`` and ``cfg.plots``) PNG plots.

    ``bound`` supplies the bound columns and curves (default :class:`FlightBoundSource`).
    """
    from inswind.scenarios.evaluation.plots import make_plots

    source: BoundSource = bound or FlightBoundSource()
    idx = ResultIndex(results)
    summary: dict[str, Any] = {"command": command, "version": __version__,
                               "config": jsonable(dataclasses.asdict(cfg))}
    failures = [r.error for r in results if r.error]
    md = ["# inswind evaluation", "",
          f"`{command}` — inswind {__version__}, "
          f"{dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}", "",
          f"Scenarios {', '.join(cfg.scenarios)}; seeds {', '.join(map(str, cfg.seeds))}; "
          f"modes {', '.join(cfg.modes) or '—'}; grades {', '.join(cfg.grades) or '—'} "
          f"(scenarios {', '.join(grade_scenarios(cfg))}, seeds "
          f"{', '.join(map(str, cfg.grade_seeds))}, calibrations "
          f"{', '.join(cfg.grade_calibrations)}); estimators "
          f"{', '.join(cfg.estimators)} (factor graph {cfg.fgo_mode}"
          f"{', wind prior' if cfg.wind_prior else ''})"
          + (f"; overrides {dict(cfg.overrides)}" if cfg.overrides else "")
          + (f"; aided study: scenario {cfg.aided_scenario}, seeds "
             f"{', '.join(map(str, cfg.aided_seeds))}, {cfg.aided_sensors}/"
             f"{cfg.aided_calibration}, {cfg.aided_duration_s or 0:g} s flights (0: the "
             f"scenario's own), GNSS outage {cfg.aided_outage_s[0]:g}-"
             f"{cfg.aided_outage_s[1]:g} s" if cfg.aided else "") + ".", ""]
    if failures:
        md += ["**Failed flights** (left out of every table):", ""]
        md += [f"- {f}" for f in failures] + [""]
    md += _section_modes(cfg, idx, summary)
    md += _section_levels(cfg, idx, summary)
    md += _section_grades(cfg, idx, summary)
    md += _section_bound(cfg, results, summary, source)
    md += _section_aided(cfg, idx, summary, source)
    md += _section_timing(cfg, results, wall_s, summary, n_resumed)
    plots: list[Path] = []
    if out_dir is not None and cfg.plots:
        plots = make_plots(cfg, idx, out_dir, source)
        if plots:
            md += ["## Plots", ""]
            md += [f"![{p.stem}]({p.name})" for p in plots] + [""]
    md += ["## Definitions", "", definitions_text(), ""]
    summary["failures"] = failures
    return Report(markdown="\n".join(md), summary=summary, plots=plots, failures=failures)


def _doc_from(doc: str | None, heading: str) -> str:
    """The text of a module docstring from the line after ``heading``'s underline on."""
    doc = doc or ""
    start = doc.find(heading)
    return doc[start:].split("\n", 2)[-1].strip("\n") if start >= 0 else ""


def definitions_text() -> str:
    """The metric definitions (``metrics``) and the modes (``runs``), as a text block."""
    body = (_doc_from(metrics.__doc__, "Definitions (") + "\n\nModes\n-----\n"
            + _doc_from(runs.__doc__, "Modes\n"))
    return "```text\n" + body.strip("\n") + "\n```"


def jsonable(x: Any) -> Any:
    """Plain JSON values: NaN and infinities become None, numpy scalars Python ones."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x
