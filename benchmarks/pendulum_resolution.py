"""Effective vertical resolution and 1-s swing residual: pendulum-corrected winds vs low-pass.

Each flight is a GNSS sonde (scenario ``table2_10mps_200``: the random wind field of
:mod:`inswind.models.wind`, mean 10 m/s, with its stated shear + turbulence spectrum) on
top of which :class:`~inswind.models.wind.SinusoidWindField` adds sinusoids of known
vertical wavelengths (20-800 m, ``--amp`` m/s on u and on v, random phases per seed).
The same telemetry goes to:

* ``pendulum_gnss`` (:mod:`inswind.estimators.pendulum`): GNSS velocity minus the
  estimated swing, through the inverse of the balloon's drag lag, published at the
  estimated balloon height, 1 s; ``pendulum_gnss+LABEL`` (``--variant``) the same with
  other configuration fields, on the same telemetry;
* ``gnss_raw``: the GNSS velocity itself at 1 s (what the swing does to an unfiltered wind);
* ``lowpass_60s``: the operational baseline ``gnss_lowpass`` (a centred 60 s moving
  average of the GNSS velocity, :class:`inswind.estimators.baselines.BaselineConfig`'s
  window; its closed-form gain ``|sinc(w T / lambda)|`` falls to 3 dB at 677 m and has its
  first zero at 300 m for 5 m/s);
* ``lowpass_3db300``: the same boxcar, 26.6 s long, whose 3 dB point is 300 m at 5 m/s
  (a low-pass that resolves the 300 m the operational filter is said to act at);
* ``pendulum_ins`` (``--ins``): the INS-only variant (strapdown velocity minus the swing);
* ``balloon_truth``: a reference, not an estimator: the simulator's true balloon velocity
  at the same epochs (the limit of any wind that follows the balloon, set by its drag lag);
* ``balloon_closed_form``: the measurement's own check, the first-order drag lag's
  closed-form gain averaged over the flight's true ascent rates (``balloon_truth``'s
  measured gains should reproduce it).

Measured per series: the gain ``|H(lambda)|`` at each injected wavelength (least-squares
amplitude at the known wavenumber over the flight, divided by the injected amplitude,
:func:`inswind.models.wind.fit_height_sinusoids`), the effective resolution (shortest
wavelength from which on ``|H|`` stays within 3 dB, :func:`resolution_from_gains`), the
1-s error against the truth balloon velocity (the swing residual) and against the air at
the balloon, and the share of 1-s errors inside the published 2-sigma. The first
``--skip`` seconds after launch are left out (the line-axis and heading fits settle).

Balloon (``--balloon``): ``linear`` (default), the first-order drag lag of one time constant;
``quadratic``, the expanding balloon in quadratic drag of the 3-D relative velocity
(``FlightConfig.balloon_drag``), whose response time grows from 1.32 s at the ground with
height; ``balloon_closed_form`` then uses the local small-signal ``tau(h)`` along the
true flight.

Line options (``--lines``): ``rigid`` (the default sonde), ``axis`` (sonde axis 4 deg off
the line), ``flex`` (a 20 g knot at mid-line: a double pendulum), ``axis+flex``.

Example (the figures of docs/pendulum.md)::

    nice -n 10 .venv/bin/python benchmarks/pendulum_resolution.py --duration 1800 \\
        --seeds 1 2 --presets paper:none industrial:none --lines rigid axis flex axis+flex \\
        --option-seeds 2 --variant nolag:balloon_lag_tau_s=0.0
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from inswind.estimators.pendulum import (
    PendulumConfig,
    PendulumGnssEstimator,
    PendulumInsEstimator,
    centred_moving_average,
    resolution_from_gains,
)
from inswind.models import atmosphere
from inswind.models.balloon import BALLOON_DRAG_MODELS, DEFAULT_DRAG_TAU_S, quadratic_balloon_rig
from inswind.models.wind import SinusoidWindField, WaveComponent, fit_height_sinusoids
from inswind.scenarios.catalog import get_scenario
from inswind.scenarios.simulate import make_wind_field, simulate_scenario

try:  # the operational baseline's window, if the baselines module is present
    from inswind.estimators.baselines import BaselineConfig

    LOWPASS_WINDOW_S = float(BaselineConfig().window_s)
except ImportError:  # pragma: no cover - the same definition, stated here
    LOWPASS_WINDOW_S = 60.0

DRAG_TAU_S = DEFAULT_DRAG_TAU_S  # the simulated balloon's drag lag (FlightConfig default)
WAVELENGTHS_M = (20.0, 25.0, 30.0, 40.0, 50.0, 70.0, 100.0, 150.0, 200.0, 300.0, 500.0)
SINC_3DB = 0.44295  # sinc(x) = 1/sqrt(2) at x = 0.44295
LINES = {
    "rigid": {},
    "axis": {"sonde_axis_tilt_rad": math.radians(4.0), "sonde_axis_tilt_azimuth_rad": 0.7},
    "flex": {"knot_mass_kg": 0.02, "knot_fraction": 0.5},
    "axis+flex": {"sonde_axis_tilt_rad": math.radians(4.0), "sonde_axis_tilt_azimuth_rad": 0.7,
                  "knot_mass_kg": 0.02, "knot_fraction": 0.5},
}


def wave_field(seed: int, amp: float, scenario: str) -> SinusoidWindField:
    """The scenario's random field (its own seed stream) plus the known sinusoids."""
    spec = get_scenario(scenario)
    rng = np.random.default_rng([seed, 7])
    base = make_wind_field(spec, rng)
    ph = rng.uniform(-np.pi, np.pi, (len(WAVELENGTHS_M), 2))
    comps = [WaveComponent(lam, amp, amp, float(p[0]), float(p[1]))
             for lam, p in zip(WAVELENGTHS_M, ph, strict=True)]
    return SinusoidWindField(base, comps)


def run_flight(seed: int, preset: str, calibration: str, line: str, duration_s: float,
               amp: float, skip_s: float, ins: bool, scenario: str,
               kind: str = "waves", pconf: dict[str, object] | None = None,
               variants: dict[str, dict[str, object]] | None = None,
               balloon: str = "linear",
               ) -> dict[str, object]:
    """One flight; ``kind`` "waves" (sinusoids added: gains) or "plain" (residuals).

    ``variants``: further ``pendulum_gnss`` configurations (``pconf`` updated by each) run
    on the same telemetry, as series ``pendulum_gnss+LABEL``.
    """
    waves = wave_field(seed, amp, scenario)
    field = waves if kind == "waves" else waves.base
    t0 = time.perf_counter()
    f = simulate_scenario(scenario, seed, gnss=True, duration_s=duration_s,
                          sensor_preset=preset, calibration=calibration,
                          keep_trajectory=True,
                          flight_options={**LINES[line], "balloon_drag": balloon},
                          wind_field=field)
    t_sim = time.perf_counter() - t0
    tr = f.trajectory
    assert tr is not None
    frames = f.frames
    spf = int(round(frames[0].imu.dt_s * len(frames[0].imu.dtheta_b_rad) / tr.dt_s))
    t_first = frames[0].t_ns

    def index(t_ns: int) -> int:
        return int(round((t_ns - t_first) / (tr.dt_s * 1e9))) + spf

    ests: dict[str, PendulumGnssEstimator | PendulumInsEstimator] = {
        "pendulum_gnss": PendulumGnssEstimator(PendulumConfig(line_length_m=30.0,
                                                              **(pconf or {})))}  # type: ignore[arg-type]
    for label, extra in (variants or {}).items():
        ests[f"pendulum_gnss+{label}"] = PendulumGnssEstimator(PendulumConfig(
            **{"line_length_m": 30.0, **(pconf or {}), **extra}))  # type: ignore[arg-type]
    if ins:
        ests["pendulum_ins"] = PendulumInsEstimator(PendulumConfig(line_length_m=30.0,
                                                                   **(pconf or {})))  # type: ignore[arg-type]
    t0 = time.perf_counter()
    for fr in frames:
        for e in ests.values():
            e.push(fr)
    for e in ests.values():
        e.finish()  # publishes what a delayed filter still holds
    t_est = time.perf_counter() - t0

    comps = waves.components
    amps = np.array([[c.amp_u_mps, c.amp_v_mps] for c in comps])
    lam = np.array([c.wavelength_m for c in comps])
    out: dict[str, object] = {"seed": seed, "preset": preset, "calibration": calibration,
                              "line": line, "balloon": balloon, "kind": kind,
                              "t_sim_s": t_sim, "t_est_s": t_est}
    series: dict[str, dict[str, np.ndarray]] = {}
    for name, e in ests.items():
        S = e.samples
        idx = np.array([index(s.t_ns) for s in S])
        series[name] = {
            "idx": idx, "h": np.array([s.h_m for s in S]),
            "uv": np.array([[s.u_mps, s.v_mps] for s in S]),
            "sig": np.array([[s.sigma_u_mps, s.sigma_v_mps] for s in S]),
        }
    # GNSS raw and low-passed, at the frame times with a usable fix
    gi, gh, gv, gs = [], [], [], []
    for fr in frames:
        g = fr.gnss
        if g is None or getattr(g, "fix_type", "3d") == "none":
            continue
        gi.append(index(fr.t_ns))
        gh.append(g.h_m)
        gv.append(g.v_enu_mps[:2])
        gs.append(g.sigma_vel_mps)
    gi_a = np.array(gi)
    gv_a = np.array(gv, dtype=float)
    tg = tr.t_s[gi_a]
    for name, win in (("gnss_raw", None), ("lowpass_60s", LOWPASS_WINDOW_S),
                      ("lowpass_3db300", SINC_3DB * 300.0 / 5.0)):
        uv = gv_a if win is None else centred_moving_average(tg, gv_a, win)
        s = np.sqrt(np.array(gs, dtype=float) ** 2 + (0.15**2 if win else 0.0))
        series[name] = {"idx": gi_a, "h": np.array(gh, dtype=float), "uv": uv,
                        "sig": np.column_stack([s, s])}
    # reference, not an estimator: the true balloon velocity at the GNSS epochs, at the
    # true balloon height (the physical limit of any wind that follows the balloon)
    series["balloon_truth"] = {"idx": gi_a, "h": tr.balloon_h_m[gi_a],
                               "uv": tr.balloon_v_n[gi_a, :2],
                               "sig": np.full((gi_a.size, 2), np.nan)}
    t_l = tr.t_launch_s
    t_end = tr.t_s[-1]
    if kind == "waves":
        # the measurement's own check: the first-order drag lag's closed-form gain
        # |1 / (1 + 2 pi i w tau / lambda)| averaged over this flight's ascent rates w
        sel = (tr.t_s > t_l + skip_s) & (tr.t_s < t_end - 0.5 * LOWPASS_WINDOW_S)
        w_up = tr.balloon_v_n[sel, 2]
        tau = np.full(w_up.shape, DRAG_TAU_S)
        if balloon == "quadratic":
            # local small-signal tau = m_eff / (k(h) |w_rel|), the air's vertical part
            # being the ascent-rate process: |w_rel| ~ the still-air terminal ascent
            h_geop = atmosphere.geometric_to_geopotential
            rho = atmosphere.density_kgm3(h_geop(tr.balloon_h_m[sel]))
            rig = quadratic_balloon_rig(float(atmosphere.density_kgm3(h_geop(tr.h_m[0]))))
            tau = rig.horizontal_tau_s(rho)
            out["balloon_tau_s"] = {"min": float(tau.min()), "median": float(np.median(tau)),
                                    "max": float(tau.max())}
        g_cf = np.array([np.mean(1.0 / np.abs(1.0 + 2j * np.pi * w_up * tau / x))
                         for x in lam])
        out["balloon_closed_form"] = {"gain_u": g_cf.tolist(), "gain_v": g_cf.tolist(),
                                      "mean_ascent_mps": float(np.mean(w_up)),
                                      "resolution_m": resolution_from_gains(lam, g_cf)}
    for name, sr in series.items():
        idx = sr["idx"]
        # the baselines' centred windows need their half-width inside the flight
        keep = (tr.t_s[idx] > t_l + skip_s) & (tr.t_s[idx] < t_end - 0.5 * LOWPASS_WINDOW_S)
        idx, h, uv, sig = idx[keep], sr["h"][keep], sr["uv"][keep], sr["sig"][keep]
        air = np.asarray(field.uv_mps(tr.balloon_h_m[idx]))
        if kind == "waves":
            # gain: the published series' amplitude at each injected wavenumber over the
            # true air's at the same samples (the base field's own structure at that
            # wavenumber then cancels to first order)
            A = fit_height_sinusoids(h, uv, lam, poly_degree=5)
            A_air = fit_height_sinusoids(h, air, lam, poly_degree=5)
            gain = np.abs(A) / np.abs(A_air)
            rel_err = np.abs(A - A_air) / np.abs(A_air)
            out[name] = {"gain_u": gain[:, 0].tolist(), "gain_v": gain[:, 1].tolist(),
                         "rel_err_u": rel_err[:, 0].tolist(), "rel_err_v": rel_err[:, 1].tolist(),
                         "air_amp_over_injected": float(np.median(np.abs(A_air) / amps)),
                         "resolution_m": resolution_from_gains(
                             lam, np.sqrt(gain[:, 0] * gain[:, 1]))}
            continue
        if name == "balloon_truth":
            continue  # the truth's 1-s errors are zero by definition
        if name == "pendulum_ins":
            # frame means against frame means of the truth
            fr_idx = idx[:, None] - np.arange(spf)[None, :]
            vb = tr.balloon_v_n[fr_idx, :2].mean(axis=1)
        else:
            vb = tr.balloon_v_n[idx, :2]
        err_b = uv - vb
        err_a = uv - air
        ok = np.all(np.isfinite(err_a), axis=1) & np.all(np.isfinite(sig), axis=1)
        out[name] = {
            "swing_residual_rms_mps": float(np.sqrt(np.nanmean(np.sum(err_b**2, axis=1)))),
            "air_error_rms_mps": float(np.sqrt(np.nanmean(np.sum(err_a**2, axis=1)))),
            "coverage_2sigma": float(np.mean(np.abs(err_a[ok]) <= 2.0 * sig[ok])),
            "median_sigma_mps": float(np.median(sig[ok])),
        }
    gd = ests["pendulum_gnss"].snapshot().diagnostics
    out["swing_gain_arg_deg"] = gd.get("swing_gain_arg_deg")
    out["line_axis_tilt_deg"] = gd.get("line_axis_tilt_deg")
    return out


def effective_resolution_m(wavelengths_m: np.ndarray, gains: np.ndarray,
                           rel_err: np.ndarray, db: float = 3.0) -> float:
    """Shortest wavelength from which on the published wind keeps the air's sinusoid.

    A wavelength passes when its gain is within ``db`` of unity *and* its relative complex
    error ``|A_pub - A_air| / |A_air|`` is at most ``1 - 10^(-db/20)``'s first-order-lag
    equivalent ``1/sqrt 2`` (a first-order lag meets both limits at the same wavelength, its
    3 dB point; a zero-phase low-pass is held to the first, a coherent artefact that leaves
    the amplitude but not the phase to the second). The crossing is interpolated in
    log-wavelength on the criterion that fails; ``inf`` if the longest fails.
    """
    lam = np.asarray(wavelengths_m, dtype=np.float64)
    order = np.argsort(lam)[::-1]
    lam, g, e = lam[order], np.asarray(gains)[order], np.asarray(rel_err)[order]
    thr = 10.0 ** (-db / 20.0)
    e_max = 1.0 / math.sqrt(2.0)
    ok_g = (g >= thr) & (g <= 1.0 / thr)
    ok_e = e <= e_max
    ok = ok_g & ok_e
    if not ok[0]:
        return math.inf
    if np.all(ok):
        return float(lam[-1])
    k = int(np.argmin(ok))
    if not ok_g[k]:
        edge = thr if g[k] < thr else 1.0 / thr
        f = (g[k - 1] - edge) / (g[k - 1] - g[k])
    else:
        f = (e_max - e[k - 1]) / (e[k] - e[k - 1])
    x0, x1 = math.log(lam[k - 1]), math.log(lam[k])
    return float(math.exp(x0 + f * (x1 - x0)))


def summarise(results: list[dict[str, object]]) -> str:
    """Markdown tables per (preset, line): gains and resolution, then 1-s residuals."""
    out = []
    keys = sorted({(str(r["preset"]), str(r["calibration"]), str(r["line"])) for r in results},
                  key=lambda k: (k[0], list(LINES).index(k[2])))
    balloons = sorted({str(r.get("balloon", "linear")) for r in results})
    out.append(f"balloon: {', '.join(balloons)}")
    taus: list[dict[str, float]] = [r["balloon_tau_s"] for r in results  # type: ignore[misc]
                                    if "balloon_tau_s" in r]
    if taus:
        out.append("balloon small-signal tau along the flights: "
                   f"{min(x['min'] for x in taus):.2f}-{max(x['max'] for x in taus):.2f} s "
                   f"(median {np.median([x['median'] for x in taus]):.2f} s)")
    var = sorted({k for r in results for k in r if str(k).startswith("pendulum_gnss+")})
    names = ["balloon_closed_form", "balloon_truth", "pendulum_gnss", *var, "pendulum_ins",
             "gnss_raw", "lowpass_60s", "lowpass_3db300"]
    lam = np.array(WAVELENGTHS_M)
    for preset, cal, line in keys:
        rs = [r for r in results
              if (r["preset"], r["calibration"], r["line"]) == (preset, cal, line)]
        waves = [r for r in rs if r["kind"] == "waves"]
        plain = [r for r in rs if r["kind"] == "plain"]
        out.append(f"\n### {preset} / {cal}, line {line}\n")
        if waves:
            seeds = ",".join(str(r["seed"]) for r in waves)
            out.append(f"Gain |H| (median over u, v and seeds {seeds}) and 3 dB resolution:\n")
            out.append("| series | 3 dB resolution (m) | effective resolution (m) | "
                       "effective, per flight (m) | "
                       + " | ".join(f"{x:g} m" for x in lam) + " |")
            out.append("|" + "---|" * (4 + lam.size))
            for n in names:
                rr = [r[n] for r in waves if n in r]
                if not rr:
                    continue
                g = np.median(np.array([np.concatenate([x["gain_u"], x["gain_v"]])  # type: ignore[index]
                                        .reshape(2, -1) for x in rr]), axis=(0, 1))
                res = resolution_from_gains(lam, g)
                if all("rel_err_u" in x for x in rr):
                    e = np.median(np.array([np.concatenate([x["rel_err_u"], x["rel_err_v"]])  # type: ignore[index]
                                            .reshape(2, -1) for x in rr]), axis=(0, 1))
                    eff = f"{effective_resolution_m(lam, g, e):.0f}"
                    per = [effective_resolution_m(
                        lam, np.median([x["gain_u"], x["gain_v"]], axis=0),  # type: ignore[index]
                        np.median([x["rel_err_u"], x["rel_err_v"]], axis=0))  # type: ignore[index]
                        for x in rr]
                    spread = f"{min(per):.0f}-{max(per):.0f}"
                else:
                    eff = "-"
                    spread = "-"
                out.append(f"| {n} | {res:.0f} | {eff} | {spread} | "
                           + " | ".join(f"{x:.2f}" for x in g) + " |")
            out.append("\nRelative error amplitude |A_pub - A_air| / |A_air| at each wavelength "
                       "(0: the published wind reproduces the air's sinusoid in amplitude and "
                       "phase; a lag or a coherent artefact shows here even where |H| is near 1):"
                       "\n")
            out.append("| series | " + " | ".join(f"{x:g} m" for x in lam) + " |")
            out.append("|" + "---|" * (1 + lam.size))
            for n in names:
                rr = [r[n] for r in waves if n in r and "rel_err_u" in r[n]]
                if not rr:
                    continue
                e = np.median(np.array([np.concatenate([x["rel_err_u"], x["rel_err_v"]])  # type: ignore[index]
                                        .reshape(2, -1) for x in rr]), axis=(0, 1))
                out.append(f"| {n} | " + " | ".join(f"{x:.2f}" for x in e) + " |")
        if plain:
            seeds = ",".join(str(r["seed"]) for r in plain)
            out.append(f"\n1-s errors without the sinusoids (mean over seeds {seeds}):\n")
            out.append("| series | vs balloon: swing residual (m/s, rms vector) | "
                       "vs air at the balloon (m/s) | within 2 sigma (per component) | "
                       "median sigma (m/s) |")
            out.append("|---|---|---|---|---|")
            for n in names[2:]:
                rr = [r[n] for r in plain if n in r]
                if not rr:
                    continue

                def m(k: str, rr: list = rr) -> float:  # type: ignore[type-arg]
                    return float(np.mean([x[k] for x in rr]))
                out.append(f"| {n} | {m('swing_residual_rms_mps'):.2f} | "
                           f"{m('air_error_rms_mps'):.2f} | {100 * m('coverage_2sigma'):.0f} % "
                           f"| {m('median_sigma_mps'):.2f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1800.0, help="ascent seconds")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--presets", nargs="+", default=["paper:none"],
                    help="sensor preset:calibration pairs")
    ap.add_argument("--lines", nargs="+", default=["rigid"], choices=list(LINES))
    ap.add_argument("--amp", type=float, default=0.3, help="sinusoid amplitude (m/s)")
    ap.add_argument("--skip", type=float, default=120.0, help="seconds after launch left out")
    ap.add_argument("--ins", action="store_true", help="also the INS-only variant")
    ap.add_argument("--option-seeds", type=int, default=1,
                    help="how many of the seeds the non-rigid line options run")
    ap.add_argument("--scenario", default="table2_10mps_200")
    ap.add_argument("--kinds", nargs="+", default=["waves", "plain"],
                    choices=["waves", "plain"])
    ap.add_argument("--json", help="write the per-flight results here")
    ap.add_argument("--summarise", nargs="+", metavar="JSON",
                    help="only print the tables of earlier --json files (pooled)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="PendulumConfig fields for both pendulum estimators (Python literals)")
    ap.add_argument("--balloon", default="linear", choices=list(BALLOON_DRAG_MODELS),
                    help="the simulated balloon's drag (FlightConfig.balloon_drag)")
    ap.add_argument("--variant", action="append", default=[], metavar="LABEL:KEY=VALUE,...",
                    help="a further pendulum_gnss configuration on the same flights, as the "
                         "series pendulum_gnss+LABEL (repeatable)")
    a = ap.parse_args(argv)
    import ast

    pconf = {k: ast.literal_eval(v) for k, _, v in (x.partition("=") for x in a.set)}
    variants: dict[str, dict[str, object]] = {}
    for spec in a.variant:
        label, _, kv = spec.partition(":")
        variants[label] = {k: ast.literal_eval(v) for k, _, v in
                           (x.partition("=") for x in kv.split(",") if x)}
    if a.summarise:
        pooled: list[dict[str, object]] = []
        for path in a.summarise:
            with open(path) as fh:
                pooled += json.load(fh)
        print(summarise(pooled))
        return 0
    results = []
    for pc in a.presets:
        preset, _, cal = pc.partition(":")
        for line in a.lines:
            seeds = a.seeds if line == "rigid" else a.seeds[: a.option_seeds]
            for seed in seeds:
                for kind in a.kinds:
                    r = run_flight(seed, preset, cal or "none", line, a.duration, a.amp,
                                   a.skip, a.ins, a.scenario, kind, pconf, variants,
                                   a.balloon)
                    pg = r["pendulum_gnss"]
                    what = (f"{pg['resolution_m']:.0f} m" if kind == "waves"  # type: ignore[index]
                            else f"residual {pg['swing_residual_rms_mps']:.2f} m/s")  # type: ignore[index]
                    print(f"# {preset}/{cal} {line} seed {seed} {kind}: pendulum_gnss {what}; "
                          f"sim {r['t_sim_s']:.1f} s, estimators {r['t_est_s']:.1f} s",
                          file=sys.stderr)
                    results.append(r)
    print(f"lowpass_60s window {LOWPASS_WINDOW_S:g} s; lowpass_3db300 window "
          f"{SINC_3DB * 300.0 / 5.0:.1f} s; sinusoid amplitude {a.amp:g} m/s; "
          f"duration {a.duration:g} s; skip {a.skip:g} s")
    print(summarise(results))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
