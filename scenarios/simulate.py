"""Simulate a named scenario into telemetry frames and truth (the flight simulator's pipeline).

    wind field  ->  balloon + pendulum + spin truth (models.balloon, 100 Hz)
                ->  sensor error models (models.sensors, datasheet presets)
                ->  on-board pre-integration to 10 Hz increments (models.onboard)
                ->  1 Hz telemetry frames (inswind.contract.telemetry) + truth states (10 Hz)

Every random draw comes from its own named stream (:func:`stream_rngs`): the same
(scenario, sensor preset, calibration, seed) gives identical messages, bit for bit. The
trajectory streams (wind, flight) are drawn from (scenario, seed) only, so every sensor
grade and calibration of a seed flies the same trajectory through the same wind: that is
deliberate, for grade comparisons of the same flight. The sensor streams are drawn from
(scenario, preset, calibration, seed), so two grades, two calibrations or two scenarios on
one seed get independent noise draws and pooled comparisons across them are not built on
one shared draw. Optional GNSS and ground tracking are simulated behind the scenario's
flags (documented error models in ``_gnss_fixes`` / ``_tracking``).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from inswind import InswindError, __version__
from inswind.contract.telemetry import (
    SCHEMA_VERSION,
    GnssFix,
    ImuBlock,
    Station,
    TelemetryFrame,
    Tracking,
    TruthState,
)
from inswind.models import atmosphere, earth, geomagnetic, onboard
from inswind.models.balloon import FlightConfig, Trajectory, simulate_flight
from inswind.models.sensors import (
    ALL_SUITES,
    ScalarErrorModel,
    ScalarSpec,
    TriadErrorModel,
    get_suite,
)
from inswind.models.soundings import Sounding, SoundingGapError, read_sounding
from inswind.models.wind import (
    ConstantWindField,
    RandomWindConfig,
    RandomWindField,
    WindField,
    uv_from_speed_dir,
)
from inswind.scenarios.catalog import ScenarioSpec, get_scenario

INCREMENTS_PER_FRAME = 10      # 10 Hz increments in 1 Hz frames (docs/telemetry.md)
TRUTH_DECIMATION = 10          # truth states at 10 Hz from the 100 Hz trajectory
# Random streams, by what they may depend on (a new stream goes in one of the two).
_TRAJECTORY_STREAMS = ("wind", "flight")          # (scenario, seed)
_SENSOR_STREAMS = ("accel", "gyro", "mag", "baro", "temp", "gnss", "tracking", "sensor_temp")
_STREAMS = _TRAJECTORY_STREAMS + _SENSOR_STREAMS


def _name_words(*names: str) -> tuple[int, ...]:
    """Eight 32-bit words of SHA-256 over the names: a key that is the same in every
    process and Python version (``hash()`` of a string is salted per process)."""
    digest = hashlib.sha256("\x1f".join(names).encode("utf-8")).digest()
    return tuple(int.from_bytes(digest[i:i + 4], "little") for i in range(0, 32, 4))


def stream_rngs(scenario: str, sensor_preset: str, calibration: str,
                seed: int) -> dict[str, np.random.Generator]:
    """The flight's random generators, one per stream (``_STREAMS``).

    Each is ``numpy.random.SeedSequence(entropy=seed, spawn_key=K)`` with ``K`` the
    SHA-256 words of the stream's names: ``(scenario, stream)`` for the trajectory streams
    (wind, flight), ``(scenario, sensor_preset, calibration, stream)`` for the sensor
    streams. Different names give statistically independent streams (SeedSequence mixes
    the whole spawn key into the state); the same names and seed give the same draws.
    """
    out: dict[str, np.random.Generator] = {}
    for name in _TRAJECTORY_STREAMS:
        key = _name_words("trajectory", scenario, name)
        out[name] = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
    for name in _SENSOR_STREAMS:
        key = _name_words("sensor", scenario, sensor_preset, calibration, name)
        out[name] = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
    return out


class ScenarioError(InswindError):
    """A scenario that cannot be simulated as asked (e.g. a profile file is missing)."""


@dataclass
class SimulatedFlight:
    """Frames and truth of one simulated flight, plus what made it."""

    spec: ScenarioSpec
    seed: int
    frames: list[TelemetryFrame]
    truth: list[TruthState]
    metadata: dict[str, str]
    trajectory: Trajectory | None = None


def _start_ns(spec: ScenarioSpec) -> int:
    t = dt.datetime.fromisoformat(spec.start_iso)
    return int(round(t.timestamp())) * 1_000_000_000


def make_wind_field(spec: ScenarioSpec, rng: np.random.Generator,
                    profile_path: str | Path | None = None, *,
                    sounding: Sounding | None = None) -> WindField:
    """The scenario's wind field (random, constant, or from a sounding file).

    A sounding-driven field follows the sounding (monotone interpolation between its
    levels, :meth:`~inswind.models.soundings.Sounding.to_wind_field`) and is refused
    when its winds have a gap deeper than ``MAX_WIND_GAP_M`` below the flight's top.
    """
    if spec.wind_kind == "constant":
        u, v = uv_from_speed_dir(spec.mean_speed_mps, spec.mean_dir_deg)
        return ConstantWindField(float(u), float(v))
    if spec.wind_kind == "random":
        top_m = spec.site[2] + spec.ascent_rate_mps * spec.duration_s
        cfg = RandomWindConfig(mean_speed_mps=spec.mean_speed_mps,
                               mean_dir_deg=spec.mean_dir_deg, top_m=top_m,
                               bottom_m=spec.site[2])
        return RandomWindField(cfg, rng)
    if spec.wind_kind == "jet":
        from inswind.models.wind import ProfileWindField
        from inswind.scenarios.catalog import jet_profile

        h_m, u_mps, v_mps = jet_profile(spec)
        turb = RandomWindConfig(mean_speed_mps=0.0, mean_dir_deg=0.0) if spec.turbulence else None
        return ProfileWindField(h_m, u_mps, v_mps, description=(
            f"idealised jet {spec.jet_peak_mps:g} m/s at {spec.jet_height_m:g} m from "
            f"{spec.mean_dir_deg:g} deg"), turbulence=turb, rng=rng)
    if profile_path is None:
        raise ScenarioError(f"scenario {spec.name!r} needs a sounding: pass --profile FILE")
    if sounding is None:
        sounding = read_sounding(profile_path)
    turb = RandomWindConfig(mean_speed_mps=0.0, mean_dir_deg=0.0) if spec.turbulence else None
    top_geop_m = float(atmosphere.geometric_to_geopotential(
        spec.site[2] + spec.ascent_rate_mps * spec.duration_s))
    try:
        return sounding.to_wind_field(turbulence=turb, rng=rng, top_geop_m=top_geop_m)
    except SoundingGapError as exc:
        raise ScenarioError(str(exc)) from None


def simulate_scenario(name_or_spec: str | ScenarioSpec, seed: int, *,
                      profile_path: str | Path | None = None,
                      keep_trajectory: bool = False,
                      flight_options: dict[str, object] | None = None,
                      wind_field: WindField | None = None,
                      **overrides: object) -> SimulatedFlight:
    """Simulate one flight.

    Parameters
    ----------
    name_or_spec : scenario name (``inswind scenarios``) or a ScenarioSpec.
    seed : the seed of every random draw.
    profile_path : sounding file for profile-driven scenarios.
    keep_trajectory : also return the 100 Hz truth trajectory (memory: ~100 MB per hour).
    flight_options : further :class:`FlightConfig` fields (the flight model's options, e.g.
        ``sonde_axis_tilt_rad``, ``knot_mass_kg``, ``balloon_drag``); they override the
        scenario's.
    wind_field : use this wind field instead of the scenario's (e.g. a
        :class:`~inswind.models.wind.SinusoidWindField` for resolution measurements); the
        wind stream of the seed is then unused.
    overrides : ScenarioSpec fields to replace (sensor_preset, calibration, gnss, ...).
    """
    spec = get_scenario(name_or_spec) if isinstance(name_or_spec, str) else name_or_spec
    if overrides:
        spec = spec.with_overrides(**overrides)
    if spec.sensor_preset not in ALL_SUITES:
        raise ScenarioError(f"unknown sensor preset {spec.sensor_preset!r}; "
                            f"known: {', '.join(sorted(ALL_SUITES))}")
    suite = get_suite(spec.sensor_preset)
    rngs = stream_rngs(spec.name, spec.sensor_preset, spec.calibration, seed)

    # A sounding-driven flight launches from the sounding's own site and flies through its
    # own pressure and temperature (continued isothermally above its top); the simulator's
    # heights are ellipsoidal and its atmosphere treats them as heights above sea level
    # (the geoid undulation, up to ~100 m, is neglected inside the simulation).
    sounding = (read_sounding(profile_path) if spec.needs_profile and profile_path is not None
                else None)
    if sounding is not None and sounding.site() is not None and "site" not in overrides:
        spec = spec.with_overrides(site=sounding.site())
    wind = (make_wind_field(spec, rngs["wind"], profile_path, sounding=sounding)
            if wind_field is None else wind_field)
    lat0_deg, lon0_deg, h0_m = spec.site
    fcfg = FlightConfig(lat0_deg=lat0_deg, lon0_deg=lon0_deg, h0_m=h0_m,
                        prelaunch_s=spec.prelaunch_s, duration_s=spec.duration_s,
                        ascent_rate_mps=spec.ascent_rate_mps, line_length_m=spec.line_length_m,
                        spin_period_s=spec.spin_period_s)
    if flight_options:
        fcfg = dataclasses.replace(fcfg, **flight_options)  # type: ignore[arg-type]
    traj = simulate_flight(fcfg, wind, rngs["flight"])
    t0_ns = _start_ns(spec)
    dt_s = 1.0 / fcfg.rate_hz
    n = len(traj.t_s)

    # --- truth atmosphere along the path (USSA76 at the geopotential height) ---------------
    h_geop = atmosphere.geometric_to_geopotential(traj.h_m)
    p_true = atmosphere.pressure_pa(h_geop)
    temp_true = atmosphere.temperature_k(h_geop)
    if sounding is not None:
        air = sounding.atmosphere()
        p_true, temp_true = air.pressure_pa(h_geop), air.temperature_k(h_geop)

    # --- geomagnetic field in the body frame: WMM2025 at the sonde's true position ---------
    # evaluated every FIELD_STEP_S along the path (the field changes by ~20 nT per km of
    # height and ~5 nT per km of drift) and interpolated linearly in time in between.
    year = geomagnetic.decimal_year_from_unix_ns(t0_ns)
    b_b_true = np.einsum("nji,nj->ni", traj.C_nb, _field_along_path(traj, year))
    # --- sensors (datasheet error models; the calibration assumption is explicit) ---------
    # The IMU, magnetometer and pressure sensor sit inside the sonde's insulated housing, so
    # their temperature is the internal one (``internal_temperature_k``); the air-temperature
    # sensor sees the air. Ground calibration, when assumed, happens at the launch-time
    # internal temperature.
    temp_int = internal_temperature_k(traj.t_s, temp_true)
    if spec.imu_thermostat:
        temp_int = np.full_like(temp_int, temp_int[0])
    kw: dict[str, Any] = dict(calibration=spec.calibration, t_cal_k=float(temp_int[0]))
    tri = dict(kw, bias_instability=spec.bias_instability)
    accel = TriadErrorModel(suite.accel, rng=rngs["accel"], **tri)
    gyro = TriadErrorModel(suite.gyro, rng=rngs["gyro"], **tri)
    mag = TriadErrorModel(suite.mag, rng=rngs["mag"], **tri)
    baro = ScalarErrorModel(suite.baro, rng=rngs["baro"], **kw)
    thermo = ScalarErrorModel(suite.temp, rng=rngs["temp"], **kw)
    f_meas = accel.measure(traj.f_b, temp_int, rngs["accel"])
    w_meas = gyro.measure(traj.omega_ib_b, temp_int, rngs["gyro"])
    m_meas = mag.measure(b_b_true, temp_int, rngs["mag"])
    # the IMU's on-chip temperature sensor reads the internal temperature the sensors are at
    imu_thermo = ScalarErrorModel(imu_temperature_spec(spec.sensor_preset),
                                  rng=rngs["sensor_temp"], **kw)

    dtheta_b, dv_b = onboard.preintegrate_increments(w_meas, f_meas, dt_s, INCREMENTS_PER_FRAME)
    n_inc = len(dtheta_b)
    n_frames = n_inc // INCREMENTS_PER_FRAME
    samples_per_frame = INCREMENTS_PER_FRAME * INCREMENTS_PER_FRAME
    end_idx = (np.arange(n_frames) + 1) * samples_per_frame          # 100 Hz index of t_ns
    inc_end_idx = (np.arange(n_frames * INCREMENTS_PER_FRAME) + 1) * INCREMENTS_PER_FRAME
    p_meas = baro.measure(p_true[end_idx], temp_int[end_idx], rngs["baro"])
    temp_meas = thermo.measure(temp_true[end_idx], temp_true[end_idx], rngs["temp"])
    sensor_temp_meas = imu_thermo.measure(temp_int[end_idx], None, rngs["sensor_temp"])
    mag_ut = m_meas[inc_end_idx] * 1e6

    gnss = _gnss_fixes(spec, traj, end_idx, rngs["gnss"]) if spec.gnss else [None] * n_frames
    track = (_tracking(spec, traj, end_idx, rngs["tracking"]) if spec.tracking
             else [None] * n_frames)

    station = Station(lat_deg=lat0_deg, lon_deg=lon0_deg, h_m=h0_m)
    frames: list[TelemetryFrame] = []
    dth = dtheta_b.tolist()
    dvl = dv_b.tolist()
    magl = mag_ut.tolist()
    for j in range(n_frames):
        a, b = j * INCREMENTS_PER_FRAME, (j + 1) * INCREMENTS_PER_FRAME
        frames.append(TelemetryFrame(
            schema_version=SCHEMA_VERSION, station_id=spec.station_id, sonde_id=spec.sonde_id,
            seq=j, t_ns=t0_ns + int(round(end_idx[j] * dt_s * 1e9)), station=station,
            imu=ImuBlock(dt_s=INCREMENTS_PER_FRAME * dt_s,
                         dtheta_b_rad=[tuple(x) for x in dth[a:b]],  # type: ignore[misc]
                         dv_b_mps=[tuple(x) for x in dvl[a:b]]),  # type: ignore[misc]
            mag_b_ut=[tuple(x) for x in magl[a:b]],  # type: ignore[misc]
            p_pa=float(p_meas[j]), temp_k=float(temp_meas[j]),
            gnss=gnss[j], tracking=track[j], end_of_flight=(j == n_frames - 1),
            sensor_temp_k=float(sensor_temp_meas[j]),
        ))

    truth = _truth_states(spec, traj, t0_ns, p_true, temp_true, n)
    metadata = {
        "scenario": spec.name, "seed": str(seed), "sensor_preset": spec.sensor_preset,
        "calibration": spec.calibration, "software_version": __version__,
        "station_id": spec.station_id, "sonde_id": spec.sonde_id,
        "wind": getattr(wind, "description", type(wind).__name__),
        "launch_t_ns": str(t0_ns + int(round(traj.t_launch_s * 1e9))),
        "profile": str(profile_path) if profile_path else "",
        "gnss": str(spec.gnss), "tracking": str(spec.tracking), "radar": str(spec.radar),
        "line_length_m": str(spec.line_length_m), "duration_s": str(spec.duration_s),
        "prelaunch_s": str(spec.prelaunch_s), "imu_thermostat": str(spec.imu_thermostat),
        "bias_instability": spec.bias_instability,
    }
    return SimulatedFlight(spec=spec, seed=seed, frames=frames, truth=truth, metadata=metadata,
                           trajectory=traj if keep_trajectory else None)


# Internal temperature of the sonde: first-order lag towards the air temperature plus the
# electronics' self-heating. The time constant (~25 min) and the self-heating (+20 K) are
# assumptions of the order seen in radiosonde housekeeping data (RS41 internal temperature
# falls from ~+25 C to ~0 C during a 2-hour flight); no datasheet gives them.
INTERNAL_TAU_S = 1500.0
INTERNAL_SELF_HEATING_K = 20.0


def internal_temperature_k(t_s: np.ndarray, temp_air_k: np.ndarray) -> np.ndarray:
    """Sonde internal temperature (K), starting in equilibrium with the ground air.

    Exact discretisation of dT/dt = (T_air + dT_self - T) / tau on the sample grid; before
    release the air temperature is constant, so the internal one is too.
    """
    from scipy.signal import lfilter

    dt_s = float(t_s[1] - t_s[0])
    phi = np.exp(-dt_s / INTERNAL_TAU_S)
    target = temp_air_k + INTERNAL_SELF_HEATING_K
    zi = np.array([phi * target[0]])
    out, _ = lfilter([1.0 - phi], [1.0, -phi], target, zi=zi)
    return out


# The IMU's own (on-chip) temperature sensor, read once per frame. Resolution per part
# [DS*, recalled]: L3G4200D OUT_TEMP 1 LSB/degC (8 bit; the ADXL345 has no temperature
# sensor, so the paper suite's is the gyro's); BMI088 11-bit, 0.125 K/LSB; ADIS16470
# TEMP_OUT 0.1 degC/LSB; HG4930 and HG9900 internal temperature [ASSUMED] 0.1 K. None of
# the datasheets specifies an absolute accuracy (the sensors are meant for relative
# changes): the offset of one unit is [ASSUMED] 2 K (1 sigma), the noise of one reading
# [ASSUMED] 0.05 K. The offset is harmless to an estimator that takes temperature
# coefficients against the change from the first reading. Range: BMI088 -104..+150 degC,
# capped at the telemetry's 350 K. The sensor reads the internal temperature of the sonde
# (the die's self-heating above it is folded into ``INTERNAL_SELF_HEATING_K``).
IMU_TEMPERATURE_LSB_K: dict[str, float] = {
    "paper": 1.0, "consumer": 0.125, "industrial": 0.1, "tactical": 0.1, "navigation": 0.1,
}
IMU_TEMPERATURE_OFFSET_SIGMA_K = 2.0
IMU_TEMPERATURE_NOISE_K = 0.05


def imu_temperature_spec(sensor_preset: str) -> ScalarSpec:
    """The on-chip temperature sensor of ``sensor_preset``'s IMU (K); an unknown preset
    gets the BMI088's 0.125 K resolution."""
    return ScalarSpec(
        name=f"{sensor_preset} IMU on-chip temperature sensor",
        full_scale_min=169.15, full_scale_max=350.0,
        lsb=IMU_TEMPERATURE_LSB_K.get(sensor_preset, 0.125),
        noise_sigma=IMU_TEMPERATURE_NOISE_K,
        turn_on_bias_sigma=IMU_TEMPERATURE_OFFSET_SIGMA_K,
        source="L3G4200D, BMI088, ADIS16470 data sheets (temperature output resolution)")


FIELD_STEP_S = 10.0


def _field_along_path(traj: Trajectory, year: float) -> np.ndarray:
    """WMM field (tesla) in the local-level frame at the sonde, (N, 3), every 100 Hz sample."""
    n = len(traj.t_s)
    step = max(1, int(round(FIELD_STEP_S / (traj.t_s[1] - traj.t_s[0]))))
    idx = np.unique(np.append(np.arange(0, n, step), n - 1))
    b_k = np.array([geomagnetic.geomagnetic_field(traj.lat_rad[i], traj.lon_rad[i],
                                                  traj.h_m[i], year).b_n_t for i in idx])
    return np.column_stack([np.interp(traj.t_s, traj.t_s[idx], b_k[:, j]) for j in range(3)])


def _truth_states(spec: ScenarioSpec, traj: Trajectory, t0_ns: int, p_true: np.ndarray,
                  temp_true: np.ndarray, n: int) -> list[TruthState]:
    idx = np.arange(0, n, TRUTH_DECIMATION)
    dt_ns = (traj.t_s[1] - traj.t_s[0]) * 1e9
    lat = np.degrees(traj.lat_rad[idx]).tolist()
    lon = np.degrees(traj.lon_rad[idx]).tolist()
    h = traj.h_m[idx].tolist()
    v = traj.v_n[idx].tolist()
    w = traj.wind_n[idx].tolist()
    bv = traj.balloon_v_n[idx].tolist()
    eu = traj.euler[idx].tolist()
    p = p_true[idx].tolist()
    tk = temp_true[idx].tolist()
    launched = traj.launched[idx].tolist()
    out = []
    for k, i in enumerate(idx.tolist()):
        out.append(TruthState(
            t_ns=t0_ns + int(round(i * dt_ns)), sonde_id=spec.sonde_id, lat_deg=lat[k],
            lon_deg=lon[k], h_m=h[k], v_n_mps=tuple(v[k]), wind_n_mps=tuple(w[k]),  # type: ignore[arg-type]
            balloon_v_n_mps=tuple(bv[k]), euler_rad=tuple(eu[k]),  # type: ignore[arg-type]
            p_pa=p[k], temp_k=tk[k], launched=bool(launched[k])))
    return out


# GNSS: the receiver model of :mod:`inswind.models.gnss` (u-blox M8/M10 class receiver of a
# radiosonde; datasheet figures and assumptions there). Jamming intervals of the scenario
# are full-strength jamming with ramps either side; the receiver reports no-fix epochs
# (``fix_type = "none"``) with its last solution held, not a missing fix.
def _gnss_fixes(spec: ScenarioSpec, traj: Trajectory, end_idx: np.ndarray,
                rng: np.random.Generator) -> list[GnssFix | None]:
    from inswind.models.gnss import RECEIVERS, Jamming, simulate_receiver

    lat = traj.lat_rad[end_idx]
    lon = traj.lon_rad[end_idx]
    h = traj.h_m[end_idx]
    R_M, R_N = earth.radii_of_curvature(lat)
    # local ENU offsets from the first epoch (small-angle; the errors are metres)
    p_true = np.column_stack([(lon - lon[0]) * (R_N + h) * np.cos(lat),
                              (lat - lat[0]) * (R_M + h), h - h[0]])
    t_rel = traj.t_s[end_idx] - traj.t_launch_s
    jams = tuple(Jamming(a, b, ramp_s=spec.gnss_jam_ramp_s) for a, b in spec.gnss_jam)
    out_r = simulate_receiver(t_rel, p_true, traj.v_n[end_idx], RECEIVERS[spec.gnss_receiver],
                              rng, jamming=jams, spoofing=spec.gnss_spoof)
    err = out_r.p_enu_m - p_true
    lat_deg = np.degrees(lat + err[:, 1] / (R_M + h)).tolist()
    lon_deg = np.degrees(lon + err[:, 0] / ((R_N + h) * np.cos(lat))).tolist()
    h_rep = (h + err[:, 2]).tolist()
    vel = out_r.v_enu_mps.tolist()
    out: list[GnssFix | None] = []
    for j in range(len(end_idx)):
        out.append(GnssFix(lat_deg=lat_deg[j], lon_deg=lon_deg[j], h_m=h_rep[j],
                           v_enu_mps=tuple(vel[j]),  # type: ignore[arg-type]
                           sigma_h_pos_m=float(out_r.sigma_h_pos_m[j]),
                           sigma_v_pos_m=float(out_r.sigma_v_pos_m[j]),
                           sigma_vel_mps=float(out_r.sigma_vel_mps[j]),
                           n_sats=int(out_r.n_sats[j]), fix_type=out_r.fix_type[j],
                           cn0_dbhz=round(float(out_r.cn0_dbhz[j]), 1)))
    return out


# Ground tracking: a radio theodolite at the launch site measures azimuth/elevation with
# white noise 0.1 deg (CIMO Guide No. 8 Part I ch. 13, tracking accuracy 0.05-0.1 deg), a
# secondary radar also range with 20 m. Angles from the Earth-fixed tangent frame at the
# antenna, so Earth curvature is included. Below 0 deg elevation the sonde is not tracked.
_TRACK_SIGMA_DEG, _RANGE_SIGMA_M = 0.1, 20.0


def _tracking(spec: ScenarioSpec, traj: Trajectory, end_idx: np.ndarray,
              rng: np.random.Generator) -> list[Tracking | None]:
    lat0, lon0, h0 = np.radians(spec.site[0]), np.radians(spec.site[1]), spec.site[2]
    p_t = earth.tangent_from_geodetic(traj.lat_rad[end_idx], traj.lon_rad[end_idx],
                                      traj.h_m[end_idx], lat0, lon0, h0)
    horiz = np.hypot(p_t[:, 0], p_t[:, 1])
    az = np.degrees(np.arctan2(p_t[:, 0], p_t[:, 1])) % 360.0
    el = np.degrees(np.arctan2(p_t[:, 2], horiz))
    rng_m = np.linalg.norm(p_t, axis=1)
    n = len(end_idx)
    az_m = (az + _TRACK_SIGMA_DEG * rng.standard_normal(n)) % 360.0
    el_m = el + _TRACK_SIGMA_DEG * rng.standard_normal(n)
    r_m = rng_m + _RANGE_SIGMA_M * rng.standard_normal(n)
    out: list[Tracking | None] = []
    for j in range(n):
        if el[j] < 0.0 or not traj.launched[end_idx[j]]:
            out.append(None)
            continue
        out.append(Tracking(az_deg=float(az_m[j]), el_deg=float(el_m[j]),
                            sigma_angle_deg=_TRACK_SIGMA_DEG,
                            range_m=float(max(r_m[j], 0.0)) if spec.radar else None,
                            sigma_range_m=_RANGE_SIGMA_M if spec.radar else None))
    return out

