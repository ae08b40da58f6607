"""One typed product record per reported level: what every product format writes.

:func:`build_product` turns a :class:`~inswind.estimators.base.FlightProfile` and the
flight's :class:`FlightMetadata` into a :class:`WindProduct`: one
:class:`ProductRecord` per height layer and per WMO standard pressure level, ordered
bottom to top (decreasing pressure, layers before a level at the same pressure), each
with its significance (standard level, significant wind level, maximum-wind level, top
of the wind sounding; :mod:`inswind.products.levels`). CSV, NetCDF, BUFR and the plots
all write these records, so the formats agree value by value.

Quantities
----------
Time after launch
    Middle of the layer's samples, ``(t_start + t_end) / 2 - t_launch`` (s).
Pressure
    A layer's pressure is the log-pressure middle ``sqrt(p_bottom p_top)`` (Pa); a
    standard level's is the level itself.
Geopotential height above mean sea level
    The estimators integrate the hypsometric equation from a base of
    ``geometric_to_geopotential(h_ell)``, the station's *ellipsoidal* height
    (:mod:`inswind.estimators.raw_ins`, :mod:`inswind.estimators.fgo.builder`). Mean sea level
    is the geoid, so every height is shifted by the difference of the two bases::

        z_msl = z_est - Z(h_ell) + Z(h_ell - N),     Z(h) = r0 h / (r0 + h)

    with ``N`` the geoid undulation (:mod:`inswind.models.geoid`, [EGM2008]); the shift
    is ``-N`` to within 1e-5 relative. A layer's height is the middle of its bounds; a
    standard level's the height where the sonde crossed it.
Displacement from the launch site
    The sonde drifts with the wind, so its horizontal track is the time integral of the
    layer winds ([CIMO8] ch. 13: a wind-finding track and its winds are one another's
    derivative and integral). The wind is taken piecewise constant: layer ``k``'s
    ``(u, v)`` from its first sample to the next layer's first sample (the first layer's
    also from launch); unusable layers are skipped (the previous usable wind carries on).
    East/north metres become degrees with the WGS-84 radii of curvature at the launch
    latitude ([Groves] ch. 2): ``dlat = dn / (R_M + h)``, ``dlon = de / ((R_N + h) cos
    lat)``. Simplification: the radii are those of the launch latitude (a 200 km drift
    changes them by < 0.1 %).
Uncertainties
    The profile's 1-sigma values, NaN where the estimator gives none.
Air temperature
    When the frames carry the sonde's temperature (:class:`AirTemperature`), the mean
    of the measurements taken within the record's time span ``[t_start, t_end]``; NaN
    otherwise (the wind-only product). It is the sensor's reading as received: no
    radiation or lag correction is applied.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.base import FlightProfile, LayerWind
from inswind.models.atmosphere import geometric_to_geopotential
from inswind.models.earth import radii_of_curvature
from inswind.models.geoid import GEOID_MODEL, geoid_undulation_m
from inswind.products.levels import (
    is_standard_level,
    maximum_wind_levels,
    significant_wind_levels,
)

__all__ = [
    "FLAG_STANDARD",
    "FLAG_MAX_WIND",
    "FLAG_SIG_WIND",
    "FLAG_TOP",
    "FLAG_NAMES",
    "QUALITY_CODES",
    "ESTIMATOR_DESCRIPTIONS",
    "FlightMetadata",
    "ProductRecord",
    "WindProduct",
    "build_product",
    "wigos_parts",
    "describe",
    "iso_utc",
    "AirTemperature",
]

FLAG_STANDARD = 1
"""Record is a WMO standard isobaric surface ([WMO306])."""
FLAG_MAX_WIND = 2
"""Record is a maximum-wind level ([WMO306] Reg. 32.2.3)."""
FLAG_SIG_WIND = 4
"""Record is a significant wind level ([WMO306] Reg. 32.3.1)."""
FLAG_TOP = 8
"""Record is the highest level of the wind sounding."""
FLAG_NAMES = {FLAG_STANDARD: "standard_level", FLAG_MAX_WIND: "maximum_wind_level",
              FLAG_SIG_WIND: "significant_wind_level", FLAG_TOP: "top_of_wind_sounding"}

QUALITY_CODES = {"good": 0, "uncertain": 1, "unusable": 2}
"""Integer quality flag of the products (the estimators' ``quality`` words)."""

ESTIMATOR_DESCRIPTIONS = {
    "raw_ins": "strapdown INS with pressure height (the paper's raw INS)",
    "fgo": "factor-graph smoother over IMU, pressure height and magnetometer",
    "gnss_lowpass": "GNSS velocity, 60 s centred moving average (operational baseline)",
    "theodolite": "radio-theodolite angles with pressure height (operational baseline)",
    "radar": "radar angles and range (operational baseline)",
}
"""Estimator names in words, for product metadata and plot titles."""

_WIGOS = "0-20000-0-"


@dataclass(frozen=True)
class FlightMetadata:
    """What a product says about the flight besides the winds.

    Attributes
    ----------
    station_id, sonde_id : str
        The telemetry's identifiers.
    lat_deg, lon_deg, h_ell_m : float
        Launch site, WGS-84 geodetic; ``h_ell_m`` is the *ellipsoidal* height.
    launch_t_ns : int or None
        Launch time (UTC ns since the Unix epoch); None: the profile's, else its first layer's.
    wigos_id : str or None
        WIGOS station identifier ``series-issuer-issue-local`` (e.g. ``0-20000-0-10393``);
        None: ``station_id`` if it has that form, else none is reported.
    sonde_type : str
        The sonde type in words.
    sonde_type_code : int or None
        BUFR code table 002011 (radiosonde type); None: missing.
    sensor_preset, calibration : str
        What the estimators were told about the sonde's sensors
        (:class:`inswind.estimators.registry.EstimatorOptions`).
    """

    station_id: str
    sonde_id: str
    lat_deg: float
    lon_deg: float
    h_ell_m: float
    launch_t_ns: int | None = None
    wigos_id: str | None = None
    sonde_type: str = "inswind INS radiosonde"
    sonde_type_code: int | None = None
    sensor_preset: str = "paper"
    calibration: str = "none"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0
                and math.isfinite(self.lon_deg) and math.isfinite(self.h_ell_m)):
            raise ValueError("FlightMetadata: launch site latitude/longitude/height invalid")
        if self.wigos_id is not None and wigos_parts(self.wigos_id) is None:
            raise ValueError(f"FlightMetadata: {self.wigos_id!r} is not a WIGOS identifier "
                             "'series-issuer-issue-local'")
        if self.sonde_type_code is not None and not 0 <= self.sonde_type_code <= 255:
            raise ValueError("FlightMetadata: sonde_type_code is BUFR table 002011 (0..255)")

    @classmethod
    def from_frame(cls, frame: TelemetryFrame, **fields: object) -> FlightMetadata:
        """Metadata of the flight that ``frame`` belongs to: its station and sonde ids and
        launch site; ``fields`` sets the rest (``launch_t_ns``, ``wigos_id``, ...)."""
        st = frame.station
        return cls(station_id=frame.station_id, sonde_id=frame.sonde_id, lat_deg=st.lat_deg,
                   lon_deg=st.lon_deg, h_ell_m=st.h_m, **fields)  # type: ignore[arg-type]

    @property
    def wigos(self) -> str | None:
        """The WIGOS identifier reported (given, or ``station_id`` if it is one)."""
        if self.wigos_id is not None:
            return self.wigos_id
        return self.station_id if wigos_parts(self.station_id) is not None else None


def wigos_parts(wigos_id: str) -> tuple[int, int, int, str] | None:
    """``(series, issuer, issue number, local id)`` of a WIGOS identifier, or None.

    Form ``series-issuer-issue-local`` with numeric series (0..15), issuer and issue
    number (0..65535) and a local identifier of 1..16 characters ([WMO306-B/C25]
    descriptors 001125-001128).
    """
    parts = wigos_id.split("-", 3)
    if len(parts) != 4 or not all(p.isdigit() for p in parts[:3]):
        return None
    series, issuer, issue = (int(p) for p in parts[:3])
    local = parts[3]
    if not (series <= 15 and issuer <= 65535 and issue <= 65535 and 1 <= len(local) <= 16
            and local.isascii() and local.isprintable()):
        return None
    return series, issuer, issue, local


@dataclass(frozen=True)
class AirTemperature:
    """The sonde's air-temperature measurements of a flight (UTC ns, K), time order."""

    t_ns: tuple[int, ...]
    temp_k: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.t_ns) != len(self.temp_k):
            raise ValueError("AirTemperature: t_ns and temp_k need one length")

    @classmethod
    def from_frames(cls, frames: Sequence[TelemetryFrame]) -> AirTemperature | None:
        """The frames' ``temp_k`` (None if no frame has one)."""
        pairs = [(f.t_ns, float(f.temp_k)) for f in frames
                 if f.temp_k is not None and math.isfinite(f.temp_k)]
        if not pairs:
            return None
        return cls(tuple(t for t, _ in pairs), tuple(k for _, k in pairs))

    def mean_k(self, t_start_ns: int, t_end_ns: int) -> float:
        """Mean temperature (K) over ``[t_start_ns, t_end_ns]``; NaN without samples."""
        t = np.asarray(self.t_ns, dtype=np.int64)
        i0, i1 = np.searchsorted(t, t_start_ns, "left"), np.searchsorted(t, t_end_ns, "right")
        if i1 <= i0:
            return math.nan
        return float(np.mean(np.asarray(self.temp_k[i0:i1], dtype=float)))


@dataclass(frozen=True)
class ProductRecord:
    """One reported level (a height layer or a standard pressure level).

    Units: s, Pa, geopotential m above mean sea level, deg, m/s. Sigmas are 1-sigma,
    NaN when unknown. ``flags`` is a sum of ``FLAG_*``.
    """

    kind: Literal["layer", "standard_level"]
    index: int
    t_after_launch_s: float
    p_pa: float
    z_geop_msl_m: float
    z_bottom_msl_m: float
    z_top_msl_m: float
    dlat_deg: float
    dlon_deg: float
    u_mps: float
    v_mps: float
    speed_mps: float
    dir_deg: float
    sigma_u_mps: float
    sigma_v_mps: float
    sigma_speed_mps: float
    sigma_dir_deg: float
    quality: str
    n_samples: int
    flags: int = 0
    temp_k: float = math.nan

    @property
    def quality_code(self) -> int:
        return QUALITY_CODES[self.quality]


@dataclass(frozen=True)
class WindProduct:
    """The records of one flight and one estimator, with what describes them."""

    metadata: FlightMetadata
    estimator: str
    finished: bool
    launch_t_ns: int
    records: tuple[ProductRecord, ...]
    geoid_undulation_m: float
    height_shift_m: float
    geoid_model: str = GEOID_MODEL
    extra: dict[str, str] = field(default_factory=dict)

    @property
    def estimator_description(self) -> str:
        return ESTIMATOR_DESCRIPTIONS.get(self.estimator, self.estimator)

    @property
    def layers(self) -> list[ProductRecord]:
        return [r for r in self.records if r.kind == "layer"]


def _sig(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _track(layers: Sequence[LayerWind], launch_t_ns: int) -> tuple[np.ndarray, np.ndarray,
                                                                    np.ndarray]:
    """Breakpoints (s after launch) and the east/north velocity after each one."""
    usable = sorted((lw for lw in layers if lw.quality != "unusable"
                     and math.isfinite(lw.u_mps) and math.isfinite(lw.v_mps)),
                    key=lambda lw: lw.t_start_ns)
    if not usable:
        return np.zeros(1), np.zeros(1), np.zeros(1)
    t = np.array([(lw.t_start_ns - launch_t_ns) / 1e9 for lw in usable])
    t[0] = min(t[0], 0.0)
    return t, np.array([lw.u_mps for lw in usable]), np.array([lw.v_mps for lw in usable])


def _displacement_m(t_s: float, bp: np.ndarray, u: np.ndarray, v: np.ndarray
                    ) -> tuple[float, float]:
    """East and north metres drifted from launch to ``t_s`` (piecewise-constant wind)."""
    if t_s <= 0.0:
        return 0.0, 0.0
    edges = np.append(np.maximum(bp, 0.0), math.inf)
    dt = np.clip(np.minimum(edges[1:], t_s) - edges[:-1], 0.0, None)
    return float(dt @ u), float(dt @ v)


def build_product(profile: FlightProfile, metadata: FlightMetadata,
                  air_temperature: AirTemperature | None = None) -> WindProduct:
    """Records of ``profile`` with heights above mean sea level, drift and significance
    (and the layer-mean air temperature when ``air_temperature`` is given).

    See the module docstring for every quantity. Records are ordered bottom to top:
    decreasing pressure; a layer before a standard level of equal pressure.
    """
    launch = (metadata.launch_t_ns if metadata.launch_t_ns is not None
              else profile.launch_t_ns)
    if launch is None:
        starts = [lw.t_start_ns for lw in (*profile.layers, *profile.levels)]
        launch = min(starts) if starts else 0
    N = geoid_undulation_m(metadata.lat_deg, metadata.lon_deg)
    shift = float(geometric_to_geopotential(metadata.h_ell_m - N)
                  - geometric_to_geopotential(metadata.h_ell_m))
    lat0 = math.radians(metadata.lat_deg)
    R_M, R_N = (float(r) for r in radii_of_curvature(lat0))
    bp, ue, vn = _track(profile.layers, launch)
    records: list[ProductRecord] = []
    for lw in (*profile.layers, *profile.levels):
        standard = lw.kind == "pressure"
        t_mid = 0.5 * (lw.t_start_ns + lw.t_end_ns)
        t_s = (t_mid - launch) / 1e9
        if standard:
            p = float(lw.p_level_pa) if lw.p_level_pa is not None else \
                math.sqrt(lw.p_bottom_pa * lw.p_top_pa)
        else:
            p = math.sqrt(lw.p_bottom_pa * lw.p_top_pa)
        z = 0.5 * (lw.z_bottom_m + lw.z_top_m) + shift
        de, dn = _displacement_m(t_s, bp, ue, vn)
        h = max(z, 0.0)
        records.append(ProductRecord(
            kind="standard_level" if standard else "layer", index=lw.index,
            t_after_launch_s=t_s, p_pa=p, z_geop_msl_m=z,
            z_bottom_msl_m=lw.z_bottom_m + shift, z_top_msl_m=lw.z_top_m + shift,
            dlat_deg=math.degrees(dn / (R_M + h)),
            dlon_deg=math.degrees(de / ((R_N + h) * math.cos(lat0))),
            u_mps=lw.u_mps, v_mps=lw.v_mps, speed_mps=lw.speed_mps, dir_deg=lw.dir_deg,
            sigma_u_mps=_sig(lw.sigma_u_mps), sigma_v_mps=_sig(lw.sigma_v_mps),
            sigma_speed_mps=_sig(lw.sigma_speed_mps), sigma_dir_deg=_sig(lw.sigma_dir_deg),
            quality=lw.quality, n_samples=lw.n_samples,
            flags=FLAG_STANDARD if standard and is_standard_level(p) else 0,
            temp_k=(math.nan if air_temperature is None
                    else air_temperature.mean_k(lw.t_start_ns, lw.t_end_ns))))
    records.sort(key=lambda r: (-r.p_pa, r.kind != "layer", r.index))
    records = _mark_significance(records)
    return WindProduct(metadata=metadata, estimator=profile.estimator,
                       finished=profile.finished, launch_t_ns=int(launch),
                       records=tuple(records), geoid_undulation_m=N, height_shift_m=shift)


def _mark_significance(records: list[ProductRecord]) -> list[ProductRecord]:
    """Flag the significant wind, maximum-wind and top levels among the usable layers."""
    cand: list[int] = []
    for i, r in enumerate(records):
        if r.kind != "layer" or r.quality == "unusable":
            continue
        if not all(math.isfinite(x) for x in (r.p_pa, r.speed_mps, r.dir_deg)):
            continue
        if cand and not r.p_pa < records[cand[-1]].p_pa:
            continue  # the rules need strictly decreasing pressure
        cand.append(i)
    if not cand:
        return records
    p = [records[i].p_pa for i in cand]
    s = [records[i].speed_mps for i in cand]
    d = [records[i].dir_deg for i in cand]
    sig = significant_wind_levels(p, s, d)
    mx = maximum_wind_levels(p, s, sig)
    add = dict.fromkeys(cand, 0)
    for k in sig:
        add[cand[k]] |= FLAG_SIG_WIND
    for k in mx:
        add[cand[k]] |= FLAG_MAX_WIND
    add[cand[-1]] |= FLAG_TOP
    return [replace(r, flags=r.flags | add.get(i, 0)) for i, r in enumerate(records)]


def iso_utc(t_ns: int) -> str:
    """ISO 8601 UTC time of integer nanoseconds since the Unix epoch (to the second)."""
    import datetime as _dt

    t = _dt.datetime.fromtimestamp(t_ns // 1_000_000_000, tz=_dt.UTC)
    return t.strftime("%Y-%m-%dT%H:%M:%SZ")


def describe(product: WindProduct) -> dict[str, str]:
    """Metadata of a product as words, shared by the CSV header and the plots."""
    m = product.metadata
    from inswind import __version__

    return {
        "station_id": m.station_id,
        "wigos_id": m.wigos or "",
        "sonde_id": m.sonde_id,
        "sonde_type": m.sonde_type,
        "launch_time_utc": iso_utc(product.launch_t_ns),
        "launch_lat_deg": repr(m.lat_deg),
        "launch_lon_deg": repr(m.lon_deg),
        "launch_h_ellipsoid_m": repr(m.h_ell_m),
        "geoid_model": product.geoid_model,
        "geoid_undulation_m": f"{product.geoid_undulation_m:.3f}",
        "estimator": product.estimator,
        "estimator_description": product.estimator_description,
        "sensor_preset": m.sensor_preset,
        "calibration": m.calibration,
        "finished": str(product.finished).lower(),
        "software": f"inswind {__version__}",
    }
