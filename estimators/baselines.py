"""Operational baselines: the winds that sounding stations produce today without an INS.

Each is a :class:`~inswind.estimators.base.StreamingWindEstimator` (registered in
:mod:`inswind.estimators.registry`), fed the same telemetry frames as the INS estimators
and publishing the same layer winds, so every aided result has its baseline beside it.

``gnss_lowpass``
    GNSS velocity of the sonde, low-passed to remove the pendulum swing: a centred moving
    average over ``window_s`` = 60 s. Operational GNSS radiosonde processing removes the
    swing (period 11-16 s on a 30-60 m line) with a low-pass filter; Vaisala's standard
    filter acts at vertical scales below about 300 m at 5 m/s ascent [Faber2023], i.e. ~60 s.
    A 60 s boxcar has its first zero at a 60 s period and passes 6 % of a 14 s swing.
    Fixes with ``fix_type "none"`` or ``suspect`` are not used; a window with fewer than
    ``min_fixes`` fixes gives no wind: a jamming outage is a gap. Next to a gap (and at
    launch) the window holds only the fixes on one side: fewer fixes, a shorter span
    and a centre of mass away from the sample. Variance per axis (m^2/s^2) of a sample
    at time ``t_c`` and height ``z_c`` from the ``N`` fixes ``i`` in its window::

        var = sum_i s_vel,i^2 / N^2 + s_res^2 + var_swing + var_shear

    * ``s_vel,i`` the reported velocity accuracies (independent between fixes);
    * ``s_res`` = 0.15 m/s, the RS41's stated GNSS wind uncertainty [RS41-WIND] (what a
      full window leaves of the swing and the receiver errors);
    * ``var_swing`` = ``max(0, G(T_w) - G(window_s))``, the swing a window of span
      ``T_w`` leaves beyond a full one. The swing velocity ``x'`` (per component variance
      ``s^2 / 2``, ``s`` the swing speed rms) is taken as that of a randomly forced
      pendulum (natural frequency ``omega0 = sqrt(g0 / L)``, damping ratio ``zeta``,
      white forcing, so ``var(x) = var(x') / omega0^2``); a mean of ``x'`` over ``T`` is
      ``(x(t + T) - x(t)) / T``, whose variance is::

          G(T) = (s^2 / 2) 2 (1 - rho(T)) / (omega0 T)^2
          rho(T) = exp(-zeta omega0 T) (cos(omega_d T) + zeta / sqrt(1 - zeta^2)
                   sin(omega_d T)),   omega_d = omega0 sqrt(1 - zeta^2)

      (``rho`` the oscillator's displacement autocorrelation; ``G(0) = s^2 / 2``, the
      whole swing, and ``G ~ s^2 / (omega0 T)^2`` beyond a few periods, the layer
      builder's swing term). ``T_w = (t_last - t_first) N / (N - 1)``, the time the fixes
      cover. ``L``, ``s``, ``zeta`` are the layer configuration's
      :class:`~inswind.estimators.layers.SondeAirModel` (30 m, 1.5 m/s, 0.05);
    * ``var_shear = (shear_rms^2 + b^2) dz^2`` with ``dz = mean_i(z_i) - z_c``: the
      window's fixes stand for the wind at their mean height, not at the sample's.
      ``shear_rms`` is the sonde-air model's prior per component (0.015 s^-1, GRUAN), and
      ``b = alpha |v| / max(z_c - z_launch, L)`` the power-law boundary-layer shear
      [Stull88] below ``boundary_layer_m`` (``|v|`` the window's mean speed, both axes).

    Layer covariance: the samples' errors are strongly correlated (neighbouring windows
    share most fixes), so a layer mean does not average them down; per component the
    layer gets ``(mean_k sigma_k)^2`` over its samples ``k``, the largest variance a mean
    of errors with these sigmas can have whatever their correlation (Cauchy-Schwarz,
    ``var(mean e_k) <= (mean sigma_k)^2``), in place of the layer builder's default mean
    of ``sigma_k^2`` (also a bound, looser where the sigmas differ, as next to a gap).

    Simplifications: the ``N`` fixes' mean is taken as the continuous mean over
    ``T_w`` (1 Hz fixes against an 11 s swing), the forcing's colour is ignored, and a
    window with a hole (fixes on both sides of a short dropout) is treated as
    contiguous; the shear is a per-component rms, not the day's.
``theodolite``
    Radio-theodolite winds [CIMO8] ch. 13: the sonde's position from the tracked azimuth
    and elevation and its pressure height, the wind from the slope of a least-squares line
    through the positions over ``window_s`` = 120 s (CIMO: winds from positions 1-2 min
    apart; assumption within that range). Horizontal distance with the Earth's curvature
    (no refraction, as in the simulator): ``rho^2 / (2 R_e) + rho tan(el) - z = 0``.
    Error per position: radial ``d rho/d el * s_el`` (``~ z s_el / sin^2(el)`` on a flat
    Earth: the theodolite's blow-up below ~15 deg) and ``d rho / dz * s_z``, cross-track
    ``rho s_az``; the slope's variance is ``sum_i w_i^2 s_i^2`` (``w_i`` the LSQ weights).
``radar``
    Secondary-radar winds: position from azimuth, elevation and range, ``rho = r cos(el)``;
    the same 120 s line fit; error radial ``s_r cos(el) + r sin(el) s_el`` and cross-track
    ``rho s_az``.

Simplifications (stated): the tracked positions are resolved in the station's local
level frame and their velocity is taken as the wind in that frame (the local-level frame
at the sonde differs by the drift angle, 0.9 deg per 100 km); per-position errors are
treated as independent between positions and between the east and north axes; the
pressure height's 1-sigma ``z_sigma_m`` = 10 m + 0.2 % of the height (assumption,
hypsometric height from an RS41-class PTU).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.base import FlightProfile, LayerWind
from inswind.estimators.heights import FrameHeight
from inswind.estimators.launch import LaunchConfig, LaunchDetector
from inswind.estimators.layers import LayerBuilder, LayerConfig, SondeAirModel
from inswind.models import atmosphere

__all__ = ["BaselineConfig", "GnssLowpassEstimator", "TrackingWindEstimator",
           "swing_mean_variance", "theodolite_horizontal_distance_m",
           "theodolite_radial_sigma_m"]

_NS = 1_000_000_000
R_EARTH_M = 6_371_000.0
RS41_GNSS_WIND_SIGMA_MPS = 0.15
# Sample sigmas kept for the layer covariance (a sonde floating for hours at 1 Hz).
_SIGMAS_MAX = 50_000


@dataclass(frozen=True)
class BaselineConfig:
    """Window and error assumptions of a baseline (see the module docstring)."""

    window_s: float = 60.0
    min_fixes: int = 10
    residual_sigma_mps: float = RS41_GNSS_WIND_SIGMA_MPS
    z_sigma_m: float = 10.0
    z_sigma_frac: float = 2e-3
    layer: LayerConfig = field(default_factory=LayerConfig)
    launch: LaunchConfig = field(default_factory=LaunchConfig)

    def __post_init__(self) -> None:
        if self.window_s < 4.0 or self.min_fixes < 3:
            raise ValueError("window_s >= 4 s and min_fixes >= 3")


def theodolite_horizontal_distance_m(el_rad: float, z_m: float) -> float:
    """Horizontal distance (m) of a target ``z_m`` above the antenna seen at ``el_rad``.

    Spherical Earth without refraction: the tangent-plane height of a point at horizontal
    distance ``rho`` and height ``z`` is ``z - rho^2 / (2 R_e)``, so
    ``rho = R_e (sqrt(tan^2 el + 2 z / R_e) - tan el)``.
    """
    t = math.tan(el_rad)
    return R_EARTH_M * (math.sqrt(t * t + 2.0 * max(z_m, 0.0) / R_EARTH_M) - t)


def theodolite_radial_sigma_m(el_rad: float, z_m: float, sigma_el_rad: float,
                              sigma_z_m: float) -> float:
    """1-sigma of the theodolite's horizontal distance from the elevation and height errors.

    ``d rho / d el = -R_e sec^2(el) (1 - tan(el) / sqrt(tan^2 el + 2 z / R_e))`` (flat
    Earth limit ``z / sin^2(el)``) and ``d rho / d z = 1 / sqrt(tan^2 el + 2 z / R_e)``.
    """
    t = math.tan(el_rad)
    q = math.sqrt(t * t + 2.0 * max(z_m, 0.0) / R_EARTH_M)
    d_el = R_EARTH_M / math.cos(el_rad) ** 2 * (1.0 - t / q)
    d_z = 1.0 / q
    return math.hypot(d_el * sigma_el_rad, d_z * sigma_z_m)


@dataclass
class _Pt:
    t_ns: int
    z_m: float
    p_pa: float
    xy: np.ndarray | None = None      # position E, N (m) or velocity (m/s)
    var: np.ndarray | None = None     # per-axis variance


class _BaselineBase:
    """Heights, launch detection, the centred window and the layers (shared code)."""

    name = "baseline"

    def __init__(self, config: BaselineConfig) -> None:
        self.cfg = config
        self._height = FrameHeight()
        self._detector = LaunchDetector(config.launch)
        self._launch_t_ns: int | None = None
        self._layers: LayerBuilder | None = None
        self._win: deque[_Pt] = deque()
        self._pending: deque[_Pt] = deque()
        self._station = ("", "")
        self._origin: tuple[float, float, float] | None = None
        self._last_t_ns: int | None = None
        self._finished: FlightProfile | None = None
        self.diagnostics: dict[str, float | int | str | None] = {
            "frames": 0, "samples": 0, "gap_samples": 0, "window_s": config.window_s}

    # -- the protocol ---------------------------------------------------------------------
    def push(self, frame: TelemetryFrame) -> list[LayerWind]:
        if self._finished is not None:
            raise RuntimeError("push after finish")
        if self._last_t_ns is not None and frame.t_ns <= self._last_t_ns:
            return []
        self._last_t_ns = frame.t_ns
        self.diagnostics["frames"] = int(self.diagnostics["frames"] or 0) + 1
        if self._height.z0_geop_m is None:
            self._station = (frame.station_id, frame.sonde_id)
            st = frame.station
            self._origin = (math.radians(st.lat_deg), math.radians(st.lon_deg), st.h_m)
        z = self._height.update(frame)
        out: list[LayerWind] = []
        if self._launch_t_ns is None:
            t_l = self._detector.update(frame.t_ns, z)
            if t_l is None:
                return []
            self._launch_t_ns = t_l
            self._layers = self._new_layers(float(atmosphere.geometric_to_geopotential(
                self._origin[2])) if self._origin else z)
        pt = self._point(frame, z)
        self._win.append(pt)
        self._pending.append(pt)
        half = int(self.cfg.window_s * _NS / 2)
        while self._win and self._win[0].t_ns < frame.t_ns - 2 * half:
            self._win.popleft()
        while self._pending and self._pending[0].t_ns <= frame.t_ns - half:
            out += self._emit(self._pending.popleft())
        return out

    def snapshot(self) -> FlightProfile:
        return self._finished or self._profile(False)

    def finish(self) -> FlightProfile:
        if self._finished is None:
            while self._pending:
                self._emit(self._pending.popleft())
            if self._layers is not None:
                self._layers.flush()
            self._finished = self._profile(True)
        return self._finished

    # -- shared ---------------------------------------------------------------------------
    def _emit(self, c: _Pt) -> list[LayerWind]:
        if self._layers is None or c.t_ns < (self._launch_t_ns or 0):
            return []
        half = int(self.cfg.window_s * _NS / 2)
        pts = [p for p in self._win if abs(p.t_ns - c.t_ns) <= half and p.xy is not None]
        est = self._estimate(c, pts)
        if est is None:
            self.diagnostics["gap_samples"] = int(self.diagnostics["gap_samples"] or 0) + 1
            return []
        uv, var = est
        self.diagnostics["samples"] = int(self.diagnostics["samples"] or 0) + 1
        return self._layers.add(c.t_ns, c.z_m, c.p_pa, float(uv[0]), float(uv[1]),
                                np.diag(var))

    def _profile(self, finished: bool) -> FlightProfile:
        b = self._layers
        return FlightProfile(station_id=self._station[0], sonde_id=self._station[1],
                             estimator=self.name, finished=finished,
                             launch_t_ns=self._launch_t_ns,
                             layers=b.layers if b else [], levels=b.levels if b else [],
                             diagnostics=dict(self.diagnostics))

    def _new_layers(self, z_launch_m: float) -> LayerBuilder:
        return LayerBuilder(self.name, self.cfg.layer, z_launch_m)

    def _point(self, frame: TelemetryFrame, z: float) -> _Pt:
        raise NotImplementedError

    def _estimate(self, c: _Pt, pts: list[_Pt]) -> tuple[np.ndarray, np.ndarray] | None:
        raise NotImplementedError


class GnssLowpassEstimator(_BaselineBase):
    """``gnss_lowpass``: GNSS velocity, 60 s centred moving average (module docstring)."""

    name = "gnss_lowpass"

    def __init__(self, config: BaselineConfig | None = None) -> None:
        super().__init__(config or BaselineConfig(window_s=60.0))
        self._sigmas: deque[tuple[int, float, float]] = deque(maxlen=_SIGMAS_MAX)

    def _new_layers(self, z_launch_m: float) -> LayerBuilder:
        return LayerBuilder(self.name, self.cfg.layer, z_launch_m, self._layer_covariance)

    def _layer_covariance(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        """``diag((mean_k sigma_u,k)^2, (mean_k sigma_v,k)^2)`` over the samples in
        ``[t0_ns, t1_ns]`` (module docstring)."""
        s = np.array([(a, b) for t, a, b in self._sigmas if t0_ns <= t <= t1_ns])
        if s.size == 0:
            return np.full((2, 2), np.nan)
        return np.diag(s.mean(axis=0) ** 2)

    def _point(self, frame: TelemetryFrame, z: float) -> _Pt:
        g = frame.gnss
        if g is None or not g.usable:
            return _Pt(frame.t_ns, z, frame.p_pa)
        return _Pt(frame.t_ns, z, frame.p_pa, np.asarray(g.v_enu_mps[:2], dtype=float),
                   np.full(2, g.sigma_vel_mps**2))

    def _estimate(self, c: _Pt, pts: list[_Pt]) -> tuple[np.ndarray, np.ndarray] | None:
        n = len(pts)
        if n < self.cfg.min_fixes:
            return None
        v = np.array([p.xy for p in pts])
        mean = v.mean(axis=0)
        var = np.array([p.var for p in pts]).sum(axis=0) / n**2
        sa = self.cfg.layer.sonde_air or SondeAirModel()
        span_s = (pts[-1].t_ns - pts[0].t_ns) / _NS * n / (n - 1)
        swing = max(swing_mean_variance(sa, span_s)
                    - swing_mean_variance(sa, self.cfg.window_s), 0.0)
        dz = float(np.mean([p.z_m for p in pts])) - c.z_m
        z0 = self._layers.z_launch_m if self._layers is not None else c.z_m
        bl = 0.0
        if sa.boundary_layer_m > 0.0 and c.z_m - z0 < sa.boundary_layer_m:
            bl = sa.boundary_layer_exponent * float(np.hypot(*mean)) / max(
                c.z_m - z0, sa.line_length_m)
        shear = (sa.shear_rms_per_s**2 + bl**2) * dz * dz
        var = var + self.cfg.residual_sigma_mps**2 + swing + shear
        self._sigmas.append((c.t_ns, float(math.sqrt(var[0])), float(math.sqrt(var[1]))))
        return mean, var


def swing_mean_variance(model: SondeAirModel, span_s: float) -> float:
    """Per-component variance (m^2/s^2) of the swing velocity averaged over ``span_s``:
    ``G(T) = (s^2 / 2) 2 (1 - rho(T)) / (omega0 T)^2`` for a randomly forced damped
    pendulum (module docstring, ``gnss_lowpass``); ``G(0) = s^2 / 2``."""
    s2 = 0.5 * model.swing_speed_rms_mps**2
    omega0 = math.sqrt(9.80665 / model.line_length_m)
    x = omega0 * max(float(span_s), 0.0)
    if x < 1e-3:
        return s2
    z = model.swing_damping_ratio
    wd = math.sqrt(1.0 - z * z)
    rho = math.exp(-z * x) * (math.cos(wd * x) + z / wd * math.sin(wd * x))
    return s2 * min(2.0 * (1.0 - rho) / (x * x), 1.0)


class TrackingWindEstimator(_BaselineBase):
    """``theodolite`` (angles + pressure height) or ``radar`` (angles + range) winds."""

    def __init__(self, kind: Literal["theodolite", "radar"],
                 config: BaselineConfig | None = None) -> None:
        if kind not in ("theodolite", "radar"):
            raise ValueError(f"kind must be theodolite or radar, got {kind!r}")
        self.name = kind
        self.kind = kind
        super().__init__(config or BaselineConfig(window_s=120.0))

    def _point(self, frame: TelemetryFrame, z: float) -> _Pt:
        tr = frame.tracking
        pt = _Pt(frame.t_ns, z, frame.p_pa)
        if tr is None or self._origin is None:
            return pt
        az, el = math.radians(tr.az_deg), math.radians(tr.el_deg)
        s_ang = math.radians(tr.sigma_angle_deg)
        if self.kind == "radar":
            if tr.range_m is None:
                return pt
            rho = tr.range_m * math.cos(el)
            s_r = tr.sigma_range_m or 0.0
            s_rad = math.hypot(s_r * math.cos(el), tr.range_m * math.sin(el) * s_ang)
        else:
            if el < math.radians(0.5):
                return pt
            z_above = float(atmosphere.geopotential_to_geometric(z)) - self._origin[2]
            s_z = self.cfg.z_sigma_m + self.cfg.z_sigma_frac * abs(z_above)
            rho = theodolite_horizontal_distance_m(el, z_above)
            s_rad = theodolite_radial_sigma_m(el, z_above, s_ang, s_z)
        s_cross = rho * s_ang
        e_r = np.array([math.sin(az), math.cos(az)])
        e_c = np.array([math.cos(az), -math.sin(az)])
        var = (e_r * s_rad) ** 2 + (e_c * s_cross) ** 2
        pt.xy, pt.var = rho * e_r, var
        return pt

    def _estimate(self, c: _Pt, pts: list[_Pt]) -> tuple[np.ndarray, np.ndarray] | None:
        if len(pts) < self.cfg.min_fixes:
            return None
        t = np.array([(p.t_ns - c.t_ns) / _NS for p in pts])
        tc = t - t.mean()
        sxx = float(tc @ tc)
        if sxx < (0.25 * self.cfg.window_s) ** 2:
            return None
        w = tc / sxx
        xy = np.array([p.xy for p in pts])
        var = np.array([p.var for p in pts])
        return w @ xy, (w * w) @ var

