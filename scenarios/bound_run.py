"""The wind-error bound of a simulated flight: trajectory sampling and ``inswind bound``.

Samples a scenario's true trajectory (balloon, pendulum, spin, ascent, Earth rate, WGS-84
gravity, the WMM2025 field along the path, the standard atmosphere and the sonde's
internal temperature, as :mod:`inswind.scenarios.simulate` builds them) at
``SAMPLE_RATE_HZ`` into :class:`~inswind.estimators.bound.BoundSamples` and runs the
covariance analysis of :mod:`inswind.estimators.bound` on it.

The trajectory's random draws (wind field, motion) are the simulator's wind and flight
streams of the scenario and seed, so ``inswind bound --seed N`` sees the trajectory of
``inswind simulate --seed N``. The bound depends on the draw: for tactical parts the
filter's 300-s figure spans 0.7-1.2 m/s over seeds 1-3 (the pre-launch heading is drawn
uniformly), the smoother's 0.44-0.56 m/s.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import cast

import numpy as np

from inswind import InswindError
from inswind.estimators.bound import (
    Aiding,
    BoundConfig,
    BoundModelError,
    BoundResult,
    BoundSamples,
    ErrorBudget,
    GnssAiding,
    TrackingAiding,
    WindPrior,
    first_exceedance_s,
    run_bound,
)
from inswind.models import atmosphere, earth, geomagnetic
from inswind.models.balloon import FlightConfig, simulate_flight
from inswind.models.sensors import ALL_SUITES, CALIBRATIONS, get_suite
from inswind.models.trajectory import Trajectory
from inswind.scenarios.catalog import ScenarioSpec, get_scenario
from inswind.scenarios.simulate import internal_temperature_k, make_wind_field

__all__ = ["AIDING_NAMES", "BoundRunError", "DEFAULT_SCENARIO", "bound_samples",
           "parse_aiding", "run_scenario_bound", "samples_from_trajectory", "scenario_trajectory",
           "trajectory_air_floor", "wind_bound_sigma",
           "register_commands"]

#: trajectory sample rate: the magnetometer's 10 Hz, and 10 samples per 1-s filter step
SAMPLE_RATE_HZ = 10.0
FIELD_STEP_S = 60.0
DEFAULT_SCENARIO = "table2_30mps_090"
#: names accepted by ``--aiding`` (``none`` for no aiding at all)
AIDING_NAMES = ("baro", "mag", "gnss", "gnss_vel", "tracking", "radar", "wind_prior", "itemp")
# ground tracking as the simulator draws it: theodolite angles 0.1 deg, radar range 20 m
# ([CIMO8] Part I ch. 13)
TRACK_SIGMA_RAD = math.radians(0.1)
RANGE_SIGMA_M = 20.0


class BoundRunError(InswindError, ValueError):
    """A bound request that cannot be run (unknown preset, aiding, times out of the flight)."""


def _trajectory_rngs(spec: ScenarioSpec, seed: int
                     ) -> tuple[np.random.Generator, np.random.Generator]:
    """The wind and flight generators the simulator uses for ``spec`` and ``seed``."""
    from inswind.scenarios import simulate

    streams = getattr(simulate, "stream_rngs", None)
    if streams is not None:
        r = streams(spec.name, spec.sensor_preset, spec.calibration, seed)
        return r["wind"], r["flight"]
    wind, flight = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    return wind, flight


def bound_samples(spec: ScenarioSpec, seed: int, *, profile_path: str | Path | None = None,
                  rate_hz: float = SAMPLE_RATE_HZ) -> BoundSamples:
    """The true trajectory of ``spec`` and ``seed`` (the simulator's wind and flight
    streams) at ``rate_hz``, as the covariance analysis takes it."""
    traj, spec = scenario_trajectory(spec, seed, profile_path=profile_path, rate_hz=rate_hz)
    return samples_from_trajectory(traj, spec, rate_hz=rate_hz)


def scenario_trajectory(spec: ScenarioSpec, seed: int, *,
                        profile_path: str | Path | None = None,
                        rate_hz: float | None = None) -> tuple[Trajectory, ScenarioSpec]:
    """The true trajectory (wind field, balloon and pendulum motion) of ``spec`` and
    ``seed`` from the simulator's wind and flight streams, without the sensors, and the
    spec it flew (a sounding-driven flight launches from the sounding's site).

    ``rate_hz``: the trajectory's rate; None: the flight model's own (100 Hz, the rate of
    :func:`inswind.scenarios.simulate.simulate_scenario`, whose truth it then equals).
    """
    rng_wind, rng_flight = _trajectory_rngs(spec, seed)
    if spec.needs_profile and profile_path is not None:
        # a sounding-driven flight launches from the sounding's own site, as simulated
        from inswind.models.soundings import read_sounding

        site = getattr(read_sounding(profile_path), "site", lambda: None)()
        if site is not None:
            spec = spec.with_overrides(site=site)
    wind = make_wind_field(spec, rng_wind, profile_path)
    lat0_deg, lon0_deg, h0_m = spec.site
    fcfg = FlightConfig(lat0_deg=lat0_deg, lon0_deg=lon0_deg, h0_m=h0_m,
                        prelaunch_s=spec.prelaunch_s, duration_s=spec.duration_s,
                        ascent_rate_mps=spec.ascent_rate_mps, line_length_m=spec.line_length_m,
                        spin_period_s=spec.spin_period_s)
    if rate_hz is not None:
        fcfg = dataclasses.replace(fcfg, rate_hz=rate_hz)
    return simulate_flight(fcfg, wind, rng_flight), spec


AIR_FLOOR_RATE_HZ = 10.0
"""Rate (Hz) of the truth the air floor averages: the simulator's truth rate."""


def trajectory_air_floor(traj: Trajectory, *, thickness_m: float = 300.0
                         ) -> dict[str, np.ndarray]:
    """The air floor of a flight: per height layer, the layer mean of the *true* sonde
    velocity minus the layer-mean true air wind (the floor beneath the bound, which is the
    error of the sonde's velocity; :mod:`inswind.scenarios.evaluation.bounds`).

    The trajectory's truth at ``AIR_FLOOR_RATE_HZ`` from the release on is fed to the
    estimators' own :class:`~inswind.estimators.layers.LayerBuilder` (height layers of
    ``thickness_m`` from the launch height) with the true sonde velocity and the true
    geopotential height as samples, so each layer mean is the true sonde velocity averaged
    as an estimator averages its own (with a perfect pressure height); the air over the
    same closed time span as the evaluation takes it
    (:func:`inswind.scenarios.evaluation.bounds.air_floor_uv`).

    Returns ``t_start_ns``, ``t_end_ns`` (ns from power-on), ``t_mid_s`` (s after release),
    ``duration_s``, ``ascent_mps`` (climb of the true height over the layer's span over its
    duration), ``layer_mean_sonde_uv`` (M, 2) the layer mean of the true sonde velocity
    (east, north), ``d_uv`` (M, 2) sonde minus air and its
    parts ``d_balloon_uv`` balloon minus air (line offset and drag lag) and ``d_swing_uv``
    sonde minus balloon (the swing left in the mean), m/s.
    """
    from inswind.estimators.layers import LayerBuilder, LayerConfig
    from inswind.scenarios.evaluation.bounds import air_floor_uv

    step = max(1, int(round(1.0 / (AIR_FLOOR_RATE_HZ * traj.dt_s))))
    idx = np.arange(0, len(traj.t_s), step)
    idx = idx[np.asarray(traj.launched)[idx]]
    t_ns = np.round(np.asarray(traj.t_s)[idx] * 1e9).astype(np.int64)
    sonde = np.asarray(traj.v_n)[idx, :2]
    balloon = np.asarray(traj.balloon_v_n)[idx, :2]
    wind = np.asarray(traj.wind_n)[idx, :2]
    z = atmosphere.geometric_to_geopotential(np.asarray(traj.h_m)[idx])
    p = atmosphere.pressure_pa(z)
    lb = LayerBuilder("truth", LayerConfig(thickness_m=thickness_m, sonde_air=None),
                      z_launch_m=float(z[0]))
    layers = []
    for k in range(len(idx)):
        layers += lb.add(int(t_ns[k]), float(z[k]), float(p[k]), float(sonde[k, 0]),
                         float(sonde[k, 1]), None)
    layers += lb.flush()
    hl = [lw for lw in layers if lw.kind == "height"]
    t0 = np.array([lw.t_start_ns for lw in hl], dtype=np.int64)
    t1 = np.array([lw.t_end_ns for lw in hl], dtype=np.int64)
    dur_s = (t1 - t0) / 1e9
    # climb over the layer's own samples (a flushed top layer holds less than its thickness)
    dz = np.interp(t1, t_ns, z) - np.interp(t0, t_ns, z)
    t_rel_ns = traj.t_launch_s * 1e9
    return {"t_start_ns": t0, "t_end_ns": t1, "t_mid_s": (0.5 * (t0 + t1) - t_rel_ns) / 1e9,
            "duration_s": dur_s, "ascent_mps": dz / np.maximum(dur_s, 1e-9),
            "layer_mean_sonde_uv": np.array([[lw.u_mps, lw.v_mps] for lw in hl]).reshape(-1, 2),
            "d_uv": air_floor_uv(t0, t1, t_ns, sonde, wind),
            "d_balloon_uv": air_floor_uv(t0, t1, t_ns, balloon, wind),
            "d_swing_uv": air_floor_uv(t0, t1, t_ns, sonde, balloon)}


def samples_from_trajectory(traj: Trajectory, spec: ScenarioSpec, *,
                            rate_hz: float = SAMPLE_RATE_HZ) -> BoundSamples:
    """:class:`~inswind.estimators.bound.BoundSamples` of a simulated trajectory (e.g. a
    ``SimulatedFlight.trajectory``), decimated to ``rate_hz``.

    Adds what the trajectory does not carry, as the simulator computes it: the WMM2025
    field along the path, the standard atmosphere's pressure gradient, the internal
    temperature (held at its launch value with ``spec.imu_thermostat``) and the position
    in the launch site's tangent frame.
    """
    ratio = 1.0 / (rate_hz * traj.dt_s)
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-6:
        raise BoundRunError(f"the trajectory's {1 / traj.dt_s:g} Hz is not a multiple of "
                            f"{rate_hz:g} Hz")
    sel = slice(None, None, m)
    t_s = np.asarray(traj.t_s)[sel]
    lat, lon, h = (np.asarray(a)[sel] for a in (traj.lat_rad, traj.lon_rad, traj.h_m))
    if not np.any(np.isclose(t_s, traj.t_launch_s, atol=1e-9)):
        raise BoundRunError(f"the release at {traj.t_launch_s:g} s is not on the "
                            f"{rate_hz:g} Hz grid")
    h_geop = atmosphere.geometric_to_geopotential(h)
    temp_air = atmosphere.temperature_k(h_geop)
    rho_g = atmosphere.density_kgm3(h_geop) * earth.normal_gravity(lat, h)
    t_int = internal_temperature_k(t_s, temp_air)
    if spec.imu_thermostat:
        t_int = np.full_like(t_int, t_int[0])
    t0 = dt.datetime.fromisoformat(spec.start_iso)
    year = geomagnetic.decimal_year_from_unix_ns(int(t0.timestamp()) * 1_000_000_000)
    n = len(t_s)
    step = max(1, int(round(FIELD_STEP_S * rate_hz)))
    idx = np.unique(np.append(np.arange(0, n, step), n - 1))
    b_k = np.array([geomagnetic.geomagnetic_field(lat[i], lon[i], h[i], year).b_n_t
                    for i in idx])
    b_n = np.column_stack([np.interp(t_s, t_s[idx], b_k[:, j]) for j in range(3)])
    lat0, lon0, h0 = float(lat[0]), float(lon[0]), float(h[0])
    r_site = earth.tangent_from_geodetic(lat, lon, h, lat0, lon0, h0)
    return BoundSamples(t_s=t_s, t_launch_s=float(traj.t_launch_s),
                        C_nb=np.asarray(traj.C_nb)[sel], f_b=np.asarray(traj.f_b)[sel],
                        omega_ib_b=np.asarray(traj.omega_ib_b)[sel], lat_rad=lat, h_m=h,
                        v_n=np.asarray(traj.v_n)[sel], b_n_t=b_n, rho_g=rho_g,
                        dtemp_k=t_int - t_int[0], r_site_t=r_site)


def parse_aiding(aiding: str | Iterable[str], *, spec: ScenarioSpec | None = None,
                 gnss_outages_s: Sequence[tuple[float, float]] = ()) -> Aiding:
    """An :class:`~inswind.estimators.bound.Aiding` from names (``"baro,mag,gnss"``).

    ``gnss`` is velocity and position, ``gnss_vel`` velocity only; ``radar`` implies
    ``tracking``; ``wind_prior`` a 10 m/s, 600 s climatological prior with the scenario's
    pendulum; ``itemp`` the internal temperature as a measured input.
    """
    names = ([a.strip() for a in aiding.split(",")] if isinstance(aiding, str)
             else [str(a).strip() for a in aiding])
    names = [a for a in names if a and a != "none"]
    bad = [a for a in names if a not in AIDING_NAMES]
    if bad:
        raise BoundRunError(f"unknown aiding {', '.join(bad)}; known: "
                            f"{', '.join(AIDING_NAMES)} (or none)")
    gnss = None
    if "gnss" in names or "gnss_vel" in names:
        gnss = GnssAiding(position="gnss" in names,
                          outages_s=tuple((float(a), float(b)) for a, b in gnss_outages_s))
    elif gnss_outages_s:
        raise BoundRunError("a GNSS outage needs gnss in the aiding")
    tracking = None
    if "tracking" in names or "radar" in names:
        tracking = TrackingAiding(angle_sigma_rad=TRACK_SIGMA_RAD,
                                  range_sigma_m=RANGE_SIGMA_M if "radar" in names else None)
    wind_prior = None
    if "wind_prior" in names:
        fc = FlightConfig(line_length_m=(spec.line_length_m if spec else 30.0))
        wind_prior = WindPrior(swing_rms_mps=fc.pendulum_speed_rms_mps / math.sqrt(2.0),
                               swing_period_s=fc.pendulum_period_s,
                               swing_damping=fc.pendulum_damping_ratio)
    return Aiding(baro="baro" in names, mag="mag" in names, gnss=gnss, tracking=tracking,
                  wind_prior=wind_prior, internal_temperature="itemp" in names)


def run_scenario_bound(preset: str, calibration: str, aiding: str | Iterable[str], *,
                       scenario: str | ScenarioSpec = DEFAULT_SCENARIO, seed: int = 1,
                       duration_s: float | None = None, prelaunch_s: float | None = None,
                       gnss_outages_s: Sequence[tuple[float, float]] = (),
                       config: BoundConfig | None = None, smooth: bool = True,
                       profile_path: str | Path | None = None,
                       trajectory: Trajectory | None = None) -> BoundResult:
    """:func:`~inswind.estimators.bound.run_bound` on a scenario's trajectory.

    ``trajectory``: a simulated flight's own truth (``simulate_scenario(...,
    keep_trajectory=True).trajectory``) instead of the one drawn from ``scenario`` and
    ``seed``; ``scenario`` then only supplies the start time, site and thermostat flag.
    """
    if preset not in ALL_SUITES:
        raise BoundRunError(f"unknown sensor preset {preset!r}; known: {', '.join(ALL_SUITES)}")
    if calibration not in CALIBRATIONS:
        raise BoundRunError(f"unknown calibration {calibration!r}; known: "
                            f"{', '.join(CALIBRATIONS)}")
    spec = get_scenario(scenario) if isinstance(scenario, str) else scenario
    over: dict[str, object] = {}
    if duration_s is not None:
        over["duration_s"] = float(duration_s)
    if prelaunch_s is not None:
        over["prelaunch_s"] = float(prelaunch_s)
    if over:
        spec = spec.with_overrides(**over)
    ad = parse_aiding(aiding, spec=spec, gnss_outages_s=gnss_outages_s)
    try:
        samples = (samples_from_trajectory(trajectory, spec) if trajectory is not None
                   else bound_samples(spec, seed, profile_path=profile_path))
        budget = ErrorBudget.from_suite(get_suite(preset), calibration)
        return run_bound(samples, budget, ad, config, smooth=smooth)
    except BoundModelError as exc:
        raise BoundRunError(str(exc)) from None


def wind_bound_sigma(preset: str, calibration: str, aiding: str | Iterable[str],
                     times_s: Sequence[float], **kw: object) -> dict[str, object]:
    """1-sigma wind error (m/s) of the filter and smoother at ``times_s`` after release.

    Keyword arguments go to :func:`run_scenario_bound` (``scenario``, ``seed``,
    ``duration_s``, ``prelaunch_s``, ``gnss_outages_s``, ``config``, ``profile_path``,
    ``trajectory``). The bound depends on the trajectory's draw (the pre-launch heading
    above all): pass the evaluated flight's ``scenario`` and ``seed``, or its
    ``trajectory``.
    Returns a dict with ``times_s``, ``filter_e``, ``filter_n``, ``smoother_e``,
    ``smoother_n`` (lists, m/s), ``filter_first_above_1mps_s`` and
    ``smoother_first_above_1mps_s`` (s after release, None if never), ``states``.
    """
    res = run_scenario_bound(preset, calibration, aiding, **kw)  # type: ignore[arg-type]
    times = [float(t) for t in times_s]
    if times and max(times) > res.t_after_launch_s[-1] + 1e-6:
        raise BoundRunError(f"time {max(times):g} s is beyond the flight "
                            f"({res.t_after_launch_s[-1]:g} s after release)")
    f, s = res.at(times)
    return {
        "preset": preset, "calibration": calibration,
        "aiding": aiding if isinstance(aiding, str) else ",".join(aiding),
        "times_s": times,
        "filter_e": f[:, 0].tolist(), "filter_n": f[:, 1].tolist(),
        "smoother_e": s[:, 0].tolist(), "smoother_n": s[:, 1].tolist(),
        "filter_first_above_1mps_s": first_exceedance_s(res.t_after_launch_s, res.filter_en),
        "smoother_first_above_1mps_s": first_exceedance_s(res.t_after_launch_s,
                                                          res.smoother_en),
        "states": list(res.state_names),
    }


# --- command line ---------------------------------------------------------------------------
def _parse_interval(text: str) -> tuple[float, float]:
    a, sep, b = text.partition(":")
    try:
        lo, hi = float(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:END in s, got {text!r}") from None
    if not sep or hi <= lo:
        raise argparse.ArgumentTypeError(f"expected START:END with END > START, got {text!r}")
    return lo, hi


def _parse_times(text: str) -> list[float]:
    try:
        out = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, got {text!r}"
                                         ) from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError("times must be >= 0 s after release")
    return out


def _fmt_t(t: float | None) -> str:
    return "never" if t is None else f"{t:.0f} s"


def _cmd_bound(args: argparse.Namespace) -> int:
    cfg = BoundConfig(step_s=args.step, field_error_sigma_t=args.field_error_nt * 1e-9,
                      platform_hard_iron_sigma_t=args.hard_iron_nt * 1e-9,
                      vertical_coupling=not args.decoupled_vertical)
    times = args.times
    duration = args.duration_s if args.duration_s is not None else None
    out = wind_bound_sigma(args.sensor_preset, args.calibration, args.aiding, times,
                           scenario=args.scenario, seed=args.seed, duration_s=duration,
                           prelaunch_s=args.prelaunch, gnss_outages_s=args.gnss_outage,
                           config=cfg, profile_path=args.profile)
    floor = None
    if args.air_floor:
        spec0 = get_scenario(args.scenario)
        ov: dict[str, object] = {}
        if duration is not None:
            ov["duration_s"] = float(duration)
        if args.prelaunch is not None:
            ov["prelaunch_s"] = float(args.prelaunch)
        traj, _ = scenario_trajectory(spec0.with_overrides(**ov) if ov else spec0, args.seed,
                                      profile_path=args.profile)
        from inswind.scenarios.evaluation.bounds import air_floor_rms

        af = trajectory_air_floor(traj)
        floor = air_floor_rms(af["d_uv"])
        out["air_floor_mps"] = floor
        out["air_floor_layers"] = int(len(af["d_uv"]))
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    spec = get_scenario(args.scenario)
    dur = duration if duration is not None else spec.duration_s
    pre = args.prelaunch if args.prelaunch is not None else spec.prelaunch_s
    outages = ", ".join(f"{a:g}-{b:g} s" for a, b in args.gnss_outage) or "none"
    states = cast(list[str], out["states"])
    cols = [cast(list[float], out[k]) for k in ("filter_e", "filter_n", "smoother_e",
                                                 "smoother_n")]
    print(f"wind-error bound: sensors {args.sensor_preset}, calibration {args.calibration}, "
          f"aiding {args.aiding} (GNSS outages: {outages})")
    print(f"  scenario {spec.name} seed {args.seed}: {pre:g} s static alignment, {dur:g} s "
          f"ascent; step {args.step:g} s; vertical channel "
          f"{'decoupled' if args.decoupled_vertical else 'coupled'}; "
          f"{len(states)} state blocks: {' '.join(states)}")
    print("  1-sigma wind error (m/s), per component")
    print(f"  {'t after launch':>15}  {'filter E':>9} {'filter N':>9}  "
          f"{'smoother E':>10} {'smoother N':>10}")
    for i, t in enumerate(cast(list[float], out["times_s"])):
        print(f"  {t:>13.0f} s  {cols[0][i]:>9.3g} {cols[1][i]:>9.3g}  "
              f"{cols[2][i]:>10.3g} {cols[3][i]:>10.3g}")
    print(f"  first above 1 m/s (either component): filter "
          f"{_fmt_t(cast(float | None, out['filter_first_above_1mps_s']))}, smoother "
          f"{_fmt_t(cast(float | None, out['smoother_first_above_1mps_s']))}")
    if floor is not None:
        f_e, f_n, s_e, s_n = (np.asarray(c) for c in cols)
        comp_f = np.hypot(np.sqrt(0.5 * (f_e**2 + f_n**2)), floor)
        comp_s = np.hypot(np.sqrt(0.5 * (s_e**2 + s_n**2)), floor)
        print(f"  air floor (layer-mean true sonde velocity minus layer-mean true air, "
              f"{out['air_floor_layers']} layers of 300 m, RMS per component): {floor:.3g} m/s")
        print("  bound with air floor, per component sqrt(((E^2 + N^2) / 2) + floor^2) (m/s):")
        for i, t in enumerate(cast(list[float], out["times_s"])):
            print(f"  {t:>13.0f} s  filter {comp_f[i]:>8.3g}  smoother {comp_s[i]:>8.3g}")
    return 0


def register_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``inswind bound`` to the CLI's subcommands."""
    p = sub.add_parser("bound", help="covariance bound of the wind error (filter and smoother)",
                       description="Linear covariance analysis of the sonde's INS along a "
                                   "simulated trajectory: the 1-sigma wind error a live "
                                   "filter and a whole-flight smoother can reach.")
    p.add_argument("--sensors", dest="sensor_preset", default="paper",
                   choices=sorted(ALL_SUITES), help="sensor preset (default paper)")
    p.add_argument("--calibration", default="none", choices=list(CALIBRATIONS),
                   help="calibration the sensors had (default none)")
    p.add_argument("--aiding", default="baro,mag",
                   help=f"comma-separated measurements: {', '.join(AIDING_NAMES)} or none "
                        "(default baro,mag)")
    p.add_argument("--gnss-outage", action="append", default=[], type=_parse_interval,
                   metavar="START:END", help="no GNSS from START to END s after release "
                                             "(repeatable)")
    p.add_argument("--times", type=_parse_times, default=[60.0, 300.0, 600.0, 1800.0, 3600.0],
                   help="times after release (s), comma-separated (default "
                        "60,300,600,1800,3600)")
    p.add_argument("--duration", type=float, dest="duration_s",
                   help="ascent duration (s; default the scenario's)")
    p.add_argument("--prelaunch", type=float, help="static alignment before release (s)")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="trajectory's scenario")
    p.add_argument("--profile", type=Path, help="sounding file for profile scenarios")
    p.add_argument("--seed", type=int, default=1, help="seed of the trajectory (default 1)")
    p.add_argument("--step", type=float, default=1.0, help="filter step (s, default 1)")
    p.add_argument("--field-error-nt", type=float, default=0.0,
                   help="field model error per axis (nT, default 0: the simulator's field)")
    p.add_argument("--hard-iron-nt", type=float, default=0.0,
                   help="sonde hard iron per axis (nT, default 0: the simulator has none)")
    p.add_argument("--decoupled-vertical", action="store_true",
                   help="the pressure height fixes the vertical channel only (no path from "
                        "horizontal errors into it, as the project's covariance study)")
    p.add_argument("--air-floor", action="store_true",
                   help="also the flight's air floor: RMS per component of the layer-mean "
                        "true sonde velocity minus the layer-mean true air wind (what no "
                        "estimator of the sonde's velocity beats), and the bound with it")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_bound)

