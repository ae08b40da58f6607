"""Named scenarios: the paper's Table II flights first, then weak-wind and strong-jet cases,
then GNSS sondes that are jammed, spoofed or carry a degraded receiver.

A scenario fixes the site, the wind, the balloon/sonde configuration, the sensor preset and
the calibration assumption; a seed fixes every random draw. ``inswind scenarios`` lists them.
GNSS receivers, jamming and spoofing are modelled in :mod:`inswind.models.gnss`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from inswind import InswindError
from inswind.models.gnss import RECEIVERS, Spoofing

WindKind = Literal["random", "profile", "constant", "jet"]

# Nanjing (WMO 58238), 32.0 N 118.8 E: a CMA upper-air station in the paper's country; the
# physics note's covariance study uses 32 N (inclination 48 deg), so its numbers apply here.
NANJING = (32.0, 118.8, 10.0)
# Synoptic 12 UTC sounding: power-on at 11:10 UTC, release after the pre-launch period.
DEFAULT_START_ISO = "2026-06-01T11:10:00+00:00"


class UnknownScenarioError(InswindError):
    """No scenario of that name."""


@dataclass(frozen=True)
class ScenarioSpec:
    """Everything that defines a simulated flight except the seed."""

    name: str
    description: str
    wind_kind: WindKind
    mean_speed_mps: float = 0.0
    mean_dir_deg: float = 0.0
    turbulence: bool = True
    needs_profile: bool = False
    site: tuple[float, float, float] = NANJING
    start_iso: str = DEFAULT_START_ISO
    station_id: str = "58238"
    sonde_id: str = "SIM0001"
    duration_s: float = 3600.0
    prelaunch_s: float = 180.0
    ascent_rate_mps: float = 5.0
    line_length_m: float = 30.0
    spin_period_s: float = 20.0
    sensor_preset: str = "paper"
    calibration: Literal["none", "ground_calibrated", "factory"] = "none"
    # True: the IMU is held at its launch temperature (a thermostat), which removes the
    # datasheet temperature sensitivities from the flight; the covariance study assumes it.
    imu_thermostat: bool = False
    # the simulated in-run bias: the datasheet's one Gauss-Markov term, or a flicker floor
    # of the same Allan minimum (models.sensors.TriadErrorModel); the estimators always
    # assume the datasheet's term, so "flicker" tests them against that simplification
    bias_instability: Literal["gauss_markov", "flicker"] = "gauss_markov"
    gnss: bool = False
    gnss_jam: tuple[tuple[float, float], ...] = ()   # (start_s, end_s) after release
    # full-strength jamming inside gnss_jam; C/N0 ramps over this many seconds either side
    gnss_jam_ramp_s: float = 30.0
    gnss_receiver: str = "radiosonde"                # a models.gnss.RECEIVERS key
    gnss_spoof: Spoofing | None = None
    # wind_kind "jet": an idealised jet of this peak speed (m/s) at this height (m MSL)
    jet_peak_mps: float = 50.0
    jet_height_m: float = 11_000.0
    tracking: bool = False
    radar: bool = False
    # [Ye] Table II: (avg speed error m/s, avg direction error deg, max rel speed error %)
    paper_table2: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.gnss_receiver not in RECEIVERS:
            raise ValueError(f"unknown gnss_receiver {self.gnss_receiver!r}; known: "
                             f"{', '.join(sorted(RECEIVERS))}")
        for a, b in self.gnss_jam:
            if not b > a:
                raise ValueError(f"gnss_jam interval ({a}, {b}) needs end > start")

    def with_overrides(self, **kw: object) -> ScenarioSpec:
        """A copy with some fields replaced (unknown names raise TypeError)."""
        return replace(self, **kw)  # type: ignore[arg-type]


_TABLE2 = (
    # name, speed, dir, paper Table II (avg speed error m/s, avg dir error deg, max rel speed err %)
    ("table2_30mps_090", 30.0, 90.0, (0.73, 7.0, 8.2)),
    ("table2_20mps_180", 20.0, 180.0, (0.73, 14.0, 9.2)),
    ("table2_10mps_200", 10.0, 200.0, (0.47, 13.0, 11.2)),
)

SCENARIOS: dict[str, ScenarioSpec] = {
    name: ScenarioSpec(
        name=name,
        description=(f"Paper Table II: 1-hour flight, random wind field with mean {spd:.0f} m/s "
                     f"from {dr:.0f} deg"),
        wind_kind="random", mean_speed_mps=spd, mean_dir_deg=dr, paper_table2=paper,
    )
    for name, spd, dr, paper in _TABLE2
}
SCENARIOS["weak_wind"] = ScenarioSpec(
    name="weak_wind",
    description="Weak wind: mean 3 m/s from 270 deg (summer tropics), 1 hour",
    wind_kind="random", mean_speed_mps=3.0, mean_dir_deg=270.0,
)
SCENARIOS["strong_jet"] = ScenarioSpec(
    name="strong_jet",
    description="Strong jet from a real sounding given with --profile FILE (UWyo/CMA/GRUAN)",
    wind_kind="profile", needs_profile=True, line_length_m=30.0,
)
SCENARIOS["calm_short"] = ScenarioSpec(
    name="calm_short",
    description="10-minute flight in a constant 10 m/s westerly (tests, quick looks)",
    wind_kind="constant", mean_speed_mps=10.0, mean_dir_deg=270.0, duration_s=600.0,
    prelaunch_s=120.0, turbulence=False,
)



def jet_profile(spec: ScenarioSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Idealised jet stream (heights m MSL, u, v m/s) for ``wind_kind == "jet"``.

    Speed ``10 + (peak - 10) exp(-((z - z_jet) / 3 km)^2)`` m/s from ``mean_dir_deg``,
    every 250 m from the site to 30 km: a mid-latitude winter jet of the order of the
    subtropical / polar-front jets (peak 40-60 m/s near the tropopause at 10-12 km, shear
    below 15 m/s/km). Turbulence is added by the simulator when ``turbulence`` is set.
    """
    h = np.arange(spec.site[2], 30_000.0 + 1.0, 250.0)
    speed = 10.0 + (spec.jet_peak_mps - 10.0) * np.exp(-((h - spec.jet_height_m) / 3000.0) ** 2)
    a = math.radians(spec.mean_dir_deg)
    return h, -speed * math.sin(a), -speed * math.cos(a)


# --- GNSS sondes: jamming, spoofing, degraded receiver -------------------------------------
_GNSS_BASE = dict(wind_kind="random", mean_speed_mps=30.0, mean_dir_deg=90.0, gnss=True)
_GNSS_CASES: tuple[tuple[str, str, dict[str, object]], ...] = (
    ("gnss_clean", "GNSS sonde, no interference (reference for the GNSS cases), 1 hour", {}),
    ("gnss_jam_5min", "GNSS sonde jammed 5 minutes (full jamming 1200-1500 s after release)",
     dict(gnss_jam=((1200.0, 1500.0),))),
    ("gnss_jam_10min", "GNSS sonde jammed 10 minutes (full jamming 1200-1800 s after release)",
     dict(gnss_jam=((1200.0, 1800.0),))),
    ("gnss_jam_20min_jet", "GNSS sonde jammed 20 minutes in a 50 m/s jet at 11 km (full "
     "jamming 1800-3000 s, 9-15 km)",
     dict(wind_kind="jet", mean_dir_deg=260.0, gnss_jam=((1800.0, 3000.0),))),
    ("gnss_jam_10min_short", "20-minute GNSS sonde, tactical MEMS IMU (HG4930), jammed "
     "10 minutes (300-900 s; the demo)",
     dict(duration_s=1200.0, prelaunch_s=120.0, gnss_jam=((300.0, 900.0),),
          sensor_preset="tactical")),
    ("gnss_spoof_jump", "GNSS sonde spoofed at 900 s: position jumps 1 km east, 100 m up",
     dict(gnss_spoof=Spoofing("jump", 900.0, 1000.0, direction_deg=90.0, vertical_m=100.0))),
    ("gnss_spoof_drift", "GNSS sonde spoofed at 900 s: position dragged north at 5 m/s, "
     "velocity consistent (10 s ramp)",
     dict(gnss_spoof=Spoofing("drift", 900.0, 5.0, direction_deg=0.0, ramp_s=10.0))),
    ("gnss_spoof_velocity", "GNSS sonde spoofed at 900 s: velocity offset 3 m/s towards "
     "south, position true",
     dict(gnss_spoof=Spoofing("velocity", 900.0, 3.0, direction_deg=180.0, ramp_s=5.0))),
    ("gnss_degraded", "GNSS sonde with a degraded receiver: errors 3 x the reported "
     "accuracy, 0.3 m/s multipath", dict(gnss_receiver="degraded")),
)
for _name, _desc, _kw in _GNSS_CASES:
    _fields = {**_GNSS_BASE, **_kw}
    SCENARIOS[_name] = ScenarioSpec(name=_name, description=_desc, **_fields)  # type: ignore[arg-type]


def get_scenario(name: str) -> ScenarioSpec:
    try:
        return SCENARIOS[name]
    except KeyError:
        known = ", ".join(sorted(SCENARIOS))
        raise UnknownScenarioError(f"unknown scenario {name!r}; known: {known}") from None
