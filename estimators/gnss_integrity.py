"""GNSS integrity monitor: detect spoofed and degraded fixes before they reach the estimate.

A robust kernel alone does not protect a wind estimate from a spoofer: a position dragged
away at 5 m/s with a consistent velocity is a smooth, well-fitting measurement. The
monitor tests every fix with statistics whose distribution under a healthy receiver is
known, so each has a stated false-alarm probability, and stops following the receiver
once it is caught lying (``GnssIntegrityMonitor.check``).

Tests (per fix, ``alpha`` = per-epoch false-alarm probability under the null hypothesis
that the receiver's errors follow its reported accuracies, :class:`IntegrityConfig`)
-----------------------------------------------------------------------------------------
A. **Position-velocity consistency** over a window ``W`` (``window_s``): the horizontal
   change of the reported position against the trapezoidal integral of the reported
   velocity, ``r = p(t) - p(t - W) - int v dt``. Null covariance per axis (reported
   horizontal sigma ``s_p`` as a first-order Gauss-Markov error with correlation time
   ``tau`` = ``position_tau_s``, white velocity sigma ``s_v``)::

       var(r) = 2 s_p^2 (1 - exp(-W / tau)) + 2 s_w^2 + W dt s_v^2

   with ``s_w = white_position_m`` (the code-noise part). ``r^T S^-1 r`` is chi-square
   with 2 degrees of freedom: threshold ``-2 ln(alpha)``. Only on windows whose fixes are
   at most ``max_step_s`` apart (the trapezoid misses the pendulum swing between sparser
   fixes, e.g. the 5 s pre-launch keyframes). Catches a position jump, a
   position-only drift and a velocity-only manipulation; blind to a consistent drift.
B. **Pressure height**: the change over ``baro_window_s`` of ``h_gnss - h_baro`` (the
   GNSS height against the pressure height, whose offset changes slowly) against
   ``var = 2 s_pv^2 (1 - exp(-W_b / tau)) + 2 s_w^2 + s_baro^2``, ``s_baro`` =
   ``baro_sigma_m + baro_rel_sigma * |dh|`` (the hypsometric height's error growing with
   the height climbed); chi-square 1 dof: threshold ``z_{alpha/2}^2``. Catches a vertical
   jump or drift.
C. **INS velocity innovation** (only when the caller supplies an INS prediction that does
   not come from GNSS alone: in the factor graph, live and batch, the fixed-lag smoother's
   1 s IMU prediction from its latest estimate, :func:`screen_gnss`):
   ``nu = v_gnss - v_ins``, ``S = (s_v^2 + s_ins^2) I`` with
   ``s_ins^2 = s_ins0^2 + (a_ins dt_since_last_accepted)^2``; per-epoch chi-square (3 dof,
   threshold ``chi2.isf(alpha, 3)``) and a CUSUM for a shift of the horizontal innovation
   by ``delta`` = ``cusum_shift_mps`` (2 m/s, the smallest spoofed drift considered),
   ``g = max(0, g + (|nu_h| - delta / 2) / s)``, alarm at ``cusum_h`` (10), for a slow,
   consistent drag-off (page's CUSUM [Basseville93]). Both are divided by a running variance
   scale of the innovations (mean chi-square over the last ``degraded_window`` fixes / 3,
   its null mean, at least 1): a receiver whose velocity carries multipath beyond its
   reported accuracy widens the test instead of tripping it; a spoofer is caught within
   seconds, long before it moves that mean. The INS is the only reference a consistent
   horizontal drift cannot fake; the magnetometer enters through the INS heading.

Decisions
---------
* A single exceedance rejects that fix (an outlier: multipath spike) and is counted.
* ``latch_after`` consecutive exceedances of which the last is of a size that matters
  (position-velocity or height residual above ``min_position_m`` = 30 m, INS velocity
  innovation above ``min_velocity_mps`` = 1 m/s), or a CUSUM alarm, declare spoofing
  (once the accuracy scales below are known; before, they are outliers): from then on
  no fix is used for the rest of the flight (a spoofer that has been seen once is assumed
  to stay; re-acquisition needs an operator, who can restart the flight).
* Reported accuracies that are too small show as a windowed mean of test A's statistic
  above its mean (2): its running robust scale (1.4826 * median of ``sqrt(chi2/2)``,
  ``degraded_window`` fixes) inflates the sigmas the estimator uses (``sigma_scale``),
  between 1 and ``max_inflation``, and marks the receiver ``degraded`` when above
  ``degraded_threshold``.
* After a gap (no usable fix for ``reset_gap_s``, e.g. a jamming outage) the windows
  restart and test C waits ``settle_fixes`` fixes.
* Fixes with ``fix_type == "none"`` or ``suspect`` are never used (no test needed).

False alarms: the per-epoch ``alpha`` (default 1e-4 for A, B and C) gives ~0.36 single
rejections per hour per test on a healthy receiver; latching needs ``latch_after`` (3)
consecutive exceedances of correlated statistics, measured on clean simulated flights
(``tests/test_gnss_integrity.py``, ``tests/test_gnss_integrity_batch.py``;
``docs/aided.md``). Test C's null covariance is an upper bound: on clean 8-minute
factor-graph flights (industrial MEMS IMU, seeds 1 and 2, live and batch alike) its
statistic averages 0.97 against the null mean 3, so its actual false-alarm rate is below
``alpha``, and a velocity offset must exceed about ``sqrt(chi2_3 s2)`` (0.86 m/s with the
defaults and a 0.1 m/s receiver) to be caught on one fix.

Simplifications (stated): the reported horizontal sigma is used as both axes' sigma; the
INS prediction covariance is the model above (``ins_sigma0_mps``, ``ins_accel_sigma_mps2``:
assumptions covering the smoothed velocity's sigma and 1 s of IMU propagation with a
GNSS-aided tilt error of a few mrad), not the smoother's marginal.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

import msgspec
import numpy as np
from numpy.typing import NDArray
from scipy import stats

from inswind.contract.telemetry import TelemetryFrame
from inswind.models import earth

FloatArray = NDArray[np.float64]
Verdict = Literal["accepted", "outlier", "spoofed", "no_fix", "suspect"]

__all__ = ["IntegrityConfig", "GnssCheck", "GnssIntegrityMonitor", "screen_gnss"]


@dataclass(frozen=True)
class IntegrityConfig:
    """Thresholds and null-hypothesis models of :class:`GnssIntegrityMonitor`."""

    alpha: float = 1e-4
    window_s: float = 20.0
    max_step_s: float = 3.5
    baro_window_s: float = 60.0
    position_tau_s: float = 300.0
    white_position_m: float = 0.5
    baro_sigma_m: float = 2.0
    baro_rel_sigma: float = 5e-3
    ins_sigma0_mps: float = 0.15
    ins_accel_sigma_mps2: float = 0.05
    cusum_shift_mps: float = 2.0
    cusum_h: float = 10.0
    min_position_m: float = 30.0
    min_velocity_mps: float = 1.0
    latch_after: int = 3
    reset_gap_s: float = 10.0
    settle_fixes: int = 30
    degraded_window: int = 120
    degraded_min: int = 30
    degraded_threshold: float = 1.5
    max_inflation: float = 10.0

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha < 0.5:
            raise ValueError("alpha must be in (0, 0.5)")
        if self.window_s < 2.0 or self.baro_window_s < 2.0:
            raise ValueError("the test windows must be >= 2 s")
        if self.latch_after < 1 or self.cusum_h <= 0.0:
            raise ValueError("latch_after >= 1 and cusum_h > 0")

    @property
    def chi2_2(self) -> float:
        return float(stats.chi2.isf(self.alpha, 2))

    @property
    def chi2_1(self) -> float:
        return float(stats.chi2.isf(self.alpha, 1))

    @property
    def chi2_3(self) -> float:
        return float(stats.chi2.isf(self.alpha, 3))


@dataclass
class GnssCheck:
    """The monitor's verdict on one fix: ``use`` it with sigmas times ``sigma_scale``?"""

    verdict: Verdict
    sigma_scale: float = 1.0
    stats: dict[str, float] = field(default_factory=dict)
    reason: str = ""

    @property
    def use(self) -> bool:
        return self.verdict == "accepted"


@dataclass
class _Fix:
    t_s: float
    p_t: FloatArray
    v_t: FloatArray
    h_gnss_m: float
    h_baro_m: float
    s_h: float
    s_v: float
    s_vel: float


class GnssIntegrityMonitor:
    """Screens GNSS fixes of one flight in time order (pure math; see module docstring)."""

    def __init__(self, config: IntegrityConfig | None = None) -> None:
        self.cfg = config or IntegrityConfig()
        self._hist: deque[_Fix] = deque()
        self._robust: deque[float] = deque(maxlen=self.cfg.degraded_window)
        self._robust_v: deque[float] = deque(maxlen=self.cfg.degraded_window)
        self._tested: deque[_Fix] = deque()
        self.scale_v = 1.0  # variance scale of the INS velocity innovations
        self._consecutive = 0
        self._cusum = 0.0
        self._since_reset = 0
        self._ins_fixes = 0
        self._last_accepted_t: float | None = None
        self.spoofed_at_s: float | None = None
        self.spoof_reason = ""
        self.counts = {"accepted": 0, "outlier": 0, "spoofed": 0, "no_fix": 0, "suspect": 0}
        self.rejected_s: list[float] = []
        self._runs: list[list[float]] = []
        self.accepted_stats: deque[dict[str, float]] = deque(maxlen=4000)
        self.scale = 1.0

    # -- state ------------------------------------------------------------------------------
    @property
    def degraded(self) -> bool:
        return max(self.scale, math.sqrt(self.scale_v)) > self.cfg.degraded_threshold

    def status(self) -> str:
        """One line for the status and diagnostics."""
        if self.spoofed_at_s is not None:
            return (f"spoofing detected at t={self.spoofed_at_s:.0f} s ({self.spoof_reason}); "
                    "GNSS not used since")
        if self.degraded:
            return (f"degraded receiver: accuracies inflated x{self.scale:.1f} (position), "
                    f"x{math.sqrt(self.scale_v):.1f} (velocity against the INS)")
        return "ok"

    def _reset_windows(self) -> None:
        self._hist.clear()
        self._tested.clear()
        self._consecutive = 0
        self._cusum = 0.0
        self._since_reset = 0
        self._ins_fixes = 0

    # -- the check --------------------------------------------------------------------------
    def check(self, t_s: float, p_t: FloatArray, v_t: FloatArray, h_gnss_m: float,
              h_baro_m: float, sigma_h_m: float, sigma_v_m: float, sigma_vel_mps: float,
              fix_type: str = "3d", suspect: bool = False,
              v_ins_t: FloatArray | None = None) -> GnssCheck:
        """Test one fix.

        Parameters
        ----------
        t_s : time (s, any origin, increasing). p_t, v_t : reported position (m) and
            velocity (m/s) in a local level frame (ENU-like: axes 0, 1 horizontal, 2 up).
        h_gnss_m, h_baro_m : the fix's ellipsoidal height and the pressure height (m).
        sigma_h_m, sigma_v_m, sigma_vel_mps : the receiver's reported 1-sigma accuracies.
        fix_type, suspect : as in the telemetry contract.
        v_ins_t : the INS-predicted velocity (m/s, same frame), or None (test C off).
        """
        cfg = self.cfg
        if fix_type == "none":
            self.counts["no_fix"] += 1
            return GnssCheck("no_fix", reason="receiver reports no fix")
        if suspect:
            self.counts["suspect"] += 1
            return GnssCheck("suspect", reason="marked suspect by the receiver")
        if self.spoofed_at_s is not None:
            self.counts["spoofed"] += 1
            self._reject(t_s)
            return GnssCheck("spoofed", self.scale, reason=self.status())
        if self._last_accepted_t is not None and t_s - self._last_accepted_t > cfg.reset_gap_s:
            self._reset_windows()
        fix = _Fix(t_s, np.asarray(p_t, float), np.asarray(v_t, float), float(h_gnss_m),
                   float(h_baro_m), float(sigma_h_m), float(sigma_v_m), float(sigma_vel_mps))
        k = self.scale
        st: dict[str, float] = {}
        exceed: list[str] = []
        big = False  # an inconsistency of a size that matters for a wind (not only noise)

        # A: position change against the integrated velocity
        old = self._window_start(t_s, cfg.window_s)
        # the velocity integral runs over every tested fix (accepted or rejected) since
        # the window's first accepted one: a rejected fix's position is not trusted, but
        # its velocity is what the test must check too
        self._tested.append(fix)
        while self._tested and self._tested[0].t_s < t_s - 2.0 * cfg.window_s:
            self._tested.popleft()
        seq = [] if old is None else [f for f in self._tested if f.t_s >= old.t_s]
        ts = np.array([f.t_s for f in seq])
        if old is not None and float(np.max(np.diff(ts))) <= cfg.max_step_s:
            vs = np.array([f.v_t[:2] for f in seq])
            integ = np.trapezoid(vs, ts, axis=0)
            r = fix.p_t[:2] - old.p_t[:2] - integ
            W = fix.t_s - old.t_s
            dt = W / max(len(seq) - 1, 1)
            s_gm2 = 0.5 * (max(fix.s_h**2 - cfg.white_position_m**2, 0.0)
                           + max(old.s_h**2 - cfg.white_position_m**2, 0.0))
            var = (2.0 * s_gm2 * (1.0 - math.exp(-W / cfg.position_tau_s))
                   + 2.0 * cfg.white_position_m**2
                   + W * dt * 0.5 * (fix.s_vel**2 + old.s_vel**2)) * k * k
            chi_a = float(r @ r / var)
            big = big or float(np.hypot(r[0], r[1])) > cfg.min_position_m
            st["chi2_pos_vel"] = chi_a
            self._robust.append(math.sqrt(chi_a / 2.0) * k)
            if chi_a > cfg.chi2_2:
                exceed.append(f"position-velocity chi2 {chi_a:.0f} > {cfg.chi2_2:.1f}")
        # B: GNSS height against the pressure height
        old_b = self._window_start(t_s, cfg.baro_window_s)
        if old_b is not None:
            d = (fix.h_gnss_m - fix.h_baro_m) - (old_b.h_gnss_m - old_b.h_baro_m)
            Wb = fix.t_s - old_b.t_s
            s_gm2 = 0.5 * (max(fix.s_v**2 - cfg.white_position_m**2, 0.0)
                           + max(old_b.s_v**2 - cfg.white_position_m**2, 0.0))
            s_baro = cfg.baro_sigma_m + cfg.baro_rel_sigma * abs(fix.h_baro_m - old_b.h_baro_m)
            var_b = (2.0 * s_gm2 * (1.0 - math.exp(-Wb / cfg.position_tau_s))
                     + 2.0 * cfg.white_position_m**2) * k * k + s_baro**2
            chi_b = d * d / var_b
            big = big or abs(d) > cfg.min_position_m
            st["chi2_height"] = chi_b
            if chi_b > cfg.chi2_1:
                exceed.append(f"GNSS-pressure height chi2 {chi_b:.0f} > {cfg.chi2_1:.1f}")
        # C: velocity against the INS prediction
        cusum_alarm = False
        settled_c = False
        if v_ins_t is not None and self._ins_fixes >= cfg.settle_fixes \
                and self._last_accepted_t is not None:
            dt_acc = t_s - self._last_accepted_t
            s2 = fix.s_vel**2 + cfg.ins_sigma0_mps**2 + (cfg.ins_accel_sigma_mps2 * dt_acc) ** 2
            nu = fix.v_t - np.asarray(v_ins_t, float)
            chi0 = float(nu @ nu / s2)
            self._robust_v.append(chi0)
            settled_c = len(self._robust_v) >= cfg.degraded_window
            if settled_c:
                self.scale_v = float(np.clip(np.mean(np.asarray(self._robust_v)) / 3.0,
                                             1.0, cfg.max_inflation**2))
            kv2 = self.scale_v
            chi_c = chi0 / kv2
            nu_h = float(np.hypot(nu[0], nu[1]))
            st["chi2_ins"] = chi_c
            self._cusum = max(0.0, self._cusum + (nu_h - 0.5 * cfg.cusum_shift_mps)
                              / math.sqrt(s2 * kv2))
            big = big or nu_h > cfg.min_velocity_mps
            st["cusum_ins"] = self._cusum
            if not settled_c:
                self._cusum = 0.0  # learning the innovation scale: no decisions yet
            else:
                if chi_c > cfg.chi2_3:
                    exceed.append(f"INS velocity chi2 {chi_c:.0f} > {cfg.chi2_3:.1f}")
                if self._cusum > cfg.cusum_h:
                    cusum_alarm = True
                    exceed.append(f"INS velocity CUSUM {self._cusum:.0f} > {cfg.cusum_h:g}")

        if exceed:
            self._consecutive += 1
            settled = len(self._robust) >= cfg.degraded_min  # the accuracy scale is known
            if (settled and big and self._consecutive >= cfg.latch_after) or cusum_alarm:
                self.spoofed_at_s = t_s
                self.spoof_reason = exceed[0]
                self.counts["spoofed"] += 1
                self._reject(t_s)
                return GnssCheck("spoofed", k, st, self.status())
            self.counts["outlier"] += 1
            self._reject(t_s)
            return GnssCheck("outlier", k, st, "; ".join(exceed))
        self._consecutive = 0
        self._hist.append(fix)
        horizon = max(cfg.window_s, cfg.baro_window_s) + 5.0
        while self._hist and self._hist[0].t_s < t_s - horizon:
            self._hist.popleft()
        self._since_reset += 1
        if v_ins_t is not None:
            self._ins_fixes += 1
        self._last_accepted_t = t_s
        if len(self._robust) >= cfg.degraded_min:
            med = float(np.median(np.asarray(self._robust)))
            # median of sqrt(chi2_2 / 2) under the null is sqrt(ln 2) = 0.833
            self.scale = float(np.clip(med / math.sqrt(math.log(2.0)), 1.0, cfg.max_inflation))
        self.counts["accepted"] += 1
        self.accepted_stats.append(st)
        return GnssCheck("accepted", self.scale, st)

    def _window_start(self, t_s: float, window_s: float) -> _Fix | None:
        """The oldest accepted fix not older than ``window_s`` (None: too little history)."""
        for f in self._hist:
            if f.t_s >= t_s - window_s - 0.5:
                return f if t_s - f.t_s >= 0.5 * window_s else None
        return None

    def diagnostics(self) -> dict[str, float | int | str | None]:
        d: dict[str, float | int | str | None] = {
            "gnss_integrity": self.status(),
            "gnss_spoofed_at_s": self.spoofed_at_s,
            "gnss_sigma_scale": self.scale,
            "gnss_ins_innovation_scale": math.sqrt(self.scale_v),
        }
        for kk, v in self.counts.items():
            d[f"gnss_{kk}"] = v
        d["gnss_rejected_intervals_s"] = self.rejected_intervals()
        return d

    def _reject(self, t_s: float, join_s: float = 5.0) -> None:
        self.rejected_s.append(t_s)
        if self._runs and t_s - self._runs[-1][1] <= join_s:
            self._runs[-1][1] = t_s
        else:
            self._runs.append([t_s, t_s])

    def rejected_intervals(self) -> str:
        """Times of the rejected fixes as ``"a-b, c-d"`` (s; runs closer than 5 s joined):
        the layers whose time spans meet them were made without those fixes."""
        return ", ".join(f"{a:.0f}-{b:.0f}" for a, b in self._runs)


def screen_gnss(builder: Any, frame: TelemetryFrame, kf: Any, p_t_pred: FloatArray,
                h_baro_m: float) -> TelemetryFrame:
    """The frame as the factor graph should see it: its GNSS fix screened.

    Called by :class:`~inswind.estimators.fgo.builder.GraphBuilder` where the measurement
    factors of a keyframe are made. The builder's monitor (created on the first call,
    ``builder.gnss_monitor``) tests the fix against its history, the pressure height
    ``h_baro_m`` (ellipsoidal, m) and the INS-predicted velocity of the post-launch
    keyframe (``builder._nav``: the fixed-lag smoother's latest estimate propagated by this
    interval's IMU increments). Both modes have that prediction: the batch runs the same
    fixed-lag smoother over the same increments to initialise its whole-flight solve
    (:mod:`inswind.estimators.fgo`), so its monitor sees the live mode's prediction and
    makes the live mode's causal decisions (``tests/test_gnss_integrity_batch.py``); the
    whole-flight solve then uses only the fixes they accepted. A rejected fix is removed
    from the frame (no GNSS factor); an accepted one from a receiver found degraded gets its sigmas
    inflated. The verdict counts go to ``builder.diagnostics``.
    """
    g = frame.gnss
    if g is None or builder.origin is None:
        return frame
    monitor: GnssIntegrityMonitor | None = getattr(builder, "gnss_monitor", None)
    if monitor is None:
        monitor = GnssIntegrityMonitor()
        builder.gnss_monitor = monitor
    o = builder.origin
    lat, lon = math.radians(g.lat_deg), math.radians(g.lon_deg)
    p_t = np.asarray(earth.tangent_from_geodetic(lat, lon, g.h_m, o.lat0_rad, o.lon0_rad,
                                                 o.h0_m), dtype=float)
    v_t = np.asarray(earth.C_tn(lat, lon, o.lat0_rad, o.lon0_rad), dtype=float) @ np.asarray(
        g.v_enu_mps, dtype=float)
    v_ins = None
    nav = getattr(builder, "_nav", None)
    if nav is not None and not kf.prelaunch:
        v_ins = np.asarray(nav.velocity(), dtype=float)
    chk = monitor.check(kf.t_s, p_t, v_t, g.h_m, h_baro_m, g.sigma_h_pos_m, g.sigma_v_pos_m,
                        g.sigma_vel_mps, fix_type=g.fix_type, suspect=g.suspect,
                        v_ins_t=v_ins)
    builder.diagnostics.update(monitor.diagnostics())
    if not chk.use:
        return msgspec.structs.replace(frame, gnss=None)
    if chk.sigma_scale > 1.0:
        s = chk.sigma_scale
        g2 = msgspec.structs.replace(g, sigma_h_pos_m=g.sigma_h_pos_m * s,
                                     sigma_v_pos_m=g.sigma_v_pos_m * s,
                                     sigma_vel_mps=g.sigma_vel_mps * s)
        return msgspec.structs.replace(frame, gnss=g2)
    return frame
