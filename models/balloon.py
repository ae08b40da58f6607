"""Balloon, suspension line and sonde: the physics of a radiosonde flight, and its truth.

:func:`simulate_flight` draws one flight: a static pre-launch phase (the sonde held still
on the ground, powered on), the release, and the ascent. It integrates the slow physical
dynamics below on a uniform grid (``FlightConfig.physics_dt_s``, 20 Hz by default) and
hands the samples to :func:`inswind.models.trajectory.build_trajectory`, which makes the
100 Hz truth exactly consistent with the navigation equation ([Ye] eq. 2): ``f_b`` and
``omega_ib_b`` are the specific force and inertial rate of the output trajectory.

Model (per horizontal axis E, N unless noted; ``r(t)`` is the release ramp)
--------------------------------------------------------------------------
Release ramp
    ``r(t) = 0`` before release, ``r = 6 s^5 - 15 s^4 + 10 s^3`` with
    ``s = (t - t_launch)/release_s`` for ``0 <= s <= 1``, then 1 ("smootherstep", C2 at
    both ends). Every force that sets the system moving is multiplied by ``r``: it stands
    for the launcher letting go over ``release_s`` instead of the real, abrupt release,
    so that acceleration and jerk start from zero (no launch shock).
Ascent (vertical, balloon and sonde move together on the taut line)::

    dw_b/dt = (r(t) w_free(t) - w_b) / tau_v,    tau_v = drag_tau_s / 2
    w_free(t) = ascent_rate_mps + dw(t)

    ``dw`` is a smooth zero-mean Gauss-Markov process (below) with standard deviation
    ``ascent_rate_sigma_mps`` and 1/e correlation time ``ascent_rate_corr_s``.
Balloon horizontal motion (linearised quadratic drag, frozen wind)::

    dv_b/dt = (r(t) W(h_b(t), t) - v_b) / drag_tau_s

    with ``W`` the wind field at the balloon's height.
Quadratic-drag balloon (option ``balloon_drag="quadratic"``; replaces the two lags above)::

    m_eff dv_b/dt = r(t) F e_z - k(h_b) |v_b - a| (v_b - a),    dh_b/dt = w_b
    a = r(t) (W_e(h_b, t), W_n(h_b, t), dw(t))
    k(h) = 0.5 rho(h) Cd A(h) = k0 (rho(h) / rho0)^(1/3)

    the 3-D relative velocity, ascent included; ``dw`` (the ascent-rate process above)
    enters as vertical air motion. The lift gas is at the ambient pressure and
    temperature, so the volume grows as ``1/rho`` at constant gas mass: the buoyancy
    minus the weight, i.e. the free lift ``F``, stays constant, so does the added mass
    ``0.5 rho Vol`` and with it ``m_eff``; the diameter grows as ``rho^(-1/3)`` and the
    area as ``rho^(-2/3)``. ``rho`` is the U.S. Standard Atmosphere 1976 [USSA76] at the
    balloon's height. ``k0 = F / V0^2`` makes the still-air terminal ascent at the
    launch site ``V0 = ascent_rate_mps`` (:func:`quadratic_balloon_rig`; ``Cd`` 0.23 for
    the default rig, a 1.04 m balloon). In still air the balloon then rises at
    ``V0 (rho0/rho)^(1/6)`` (5.0 m/s at the ground, 6.0 at 10 km, 7.7 at 20 km) and its
    small-signal horizontal response time is ``m_eff / (k |w_rel|)``, at the terminal
    ascent ``m_eff / sqrt(F k)``: 1.32 s at the ground (the linear option's
    :func:`balloon_drag_time_constant_s`), 1.58 s at 10 km, 2.04 s at 20 km; a large
    horizontal relative velocity shortens it (``|v_rel|`` grows). Integrated with the
    classical 4th-order Runge-Kutta scheme on the physics grid (explicit, inputs linear
    between samples; the step is 4 % of the time constant). The wind is looked up at the
    heights of the previous pass until they agree to 1 mm (3-4 passes of ~2 s per hour
    of flight, a pure-Python loop). The pendulum below is then driven by the integrated
    ``dv_b/dt``.
Pendulum (small-angle, moving pivot; ``x`` = sonde horizontal position relative to the
balloon, ``omega0^2 = g0/L``)::

    x'' + 2 zeta omega0 x' + omega0^2 x = -dv_b/dt + r(t) a_f(t) + omega0^2 x0 (1 - r(t))

    ``a_f`` is the turbulent / wake forcing (smooth Gauss-Markov, 1/e time
    ``pendulum_forcing_corr_s``) whose standard deviation is *derived* so that the
    stationary rms of the horizontal swing velocity ``|x'|`` is ``pendulum_speed_rms_mps``
    (continuous Lyapunov equation of the oscillator + forcing filter; see
    :func:`pendulum_forcing_sigma_mps2`). The last term is the launcher's hand holding the
    sonde at the pre-launch offset ``x0`` and letting go with the ramp.
Flexible line (option ``knot_mass_kg > 0``; ``x1`` knot, ``x2`` sonde offsets from the
balloon, :func:`double_pendulum_stiffness`)::

    x1'' = -dv_b/dt - K[0] x - c x1' + omega-hold terms
    x2'' = -dv_b/dt - K[1] x - c x2' + r(t) a_f(t) + hold terms,   c = 2 zeta omega0

    a linearised double pendulum: a point mass (knot, unwinder, or the line's own mass
    lumped) at ``knot_fraction L`` from the balloon. Its slow mode is the single
    pendulum's (10.7 s for 20 g at mid-line on 30 m against 11.0 s); the fast mode
    (2.5 s for 20 g) bends the line, so the sonde's segment is no longer the direction
    to the balloon. ``a_f``'s sigma is derived on this oscillator for the same target
    swing speed of the sonde (:func:`double_pendulum_forcing_sigma_mps2`).
Sonde axis off the line (option ``sonde_axis_tilt_rad``)
    The body is a fixed rotation (angle ``sonde_axis_tilt_rad``, direction
    ``sonde_axis_tilt_azimuth_rad``) away from the frame that hangs along the segment, as
    from an off-centre suspension point (:func:`inswind.models.trajectory.axis_tilt_C_bl`).
Spin::

    dpsi/dt = r(t) (2 pi / spin_period_s) (1 + ds(t))

    ``ds`` a smooth Gauss-Markov process, sigma ``spin_rate_sigma_frac``, 1/e time
    ``spin_rate_corr_s``.
Smooth Gauss-Markov process
    White noise through two identical first-order lags of time constant ``T``
    (critically damped second-order Gauss-Markov, autocorrelation
    ``(1 + |tau|/T) exp(-|tau|/T)``, differentiable), sampled exactly (Van Loan); its 1/e
    correlation time is ``2.1462 T``.
The linear dynamics are discretised exactly for inputs linear between samples
(first-order hold via the matrix exponential) and iterated in modal coordinates
(``scipy.signal.lfilter``), so the slow grid costs milliseconds.

Defaults and their sources
--------------------------
* Launch site: the Lindenberg (WMO 10393) GRUAN launch point of the shared RS41 GDP file
  ``gruan_RS41-GDP1_LIN_20170303T1200_1s.csv`` (t = 0 row: 52.209403 N, 14.120274 E,
  150.3 m WGS-84 height) [GRUAN-GDP-LIN]. Scenarios pass their own site.
* Pre-launch 180 s of static ground time, the window for a static alignment
  (configurable; 120-300 s are the intended values).
* Ascent rate 5 m/s: radiosonde balloons are filled for 5-6 m/s [CIMO8] (the Lindenberg
  GDP averages 4.68 m/s over its first hour). Fluctuation sigma 0.35 m/s, 1/e time 26 s:
  the GDP's ascent speed has a standard deviation of 0.34 m/s about a 5-minute running
  mean over the first hour (0.37 m/s over the whole ascent), with a 1/e autocorrelation
  lag of 26-27 s (computed from the shared file; ``tests/test_balloon.py`` recomputes it).
  The slow drift of the mean ascent rate with height (4.6 to 5.1 m/s in the GDP) is not
  modelled.
* Drag time constant: linearising the quadratic drag ``D = 0.5 rho Cd A |v| v`` about the
  steady ascent ``V`` where drag balances the free lift ``F``, the horizontal response
  time is ``tau_h = m_eff V / F`` and the vertical one ``tau_h / 2`` (the derivative of
  ``v^2`` is ``2V``), independent of ``Cd`` and of ``rho``. ``m_eff`` = balloon + gas +
  payload + added mass (``0.5 rho_air Vol`` for a sphere; constant with height since the
  balloon expands as ``1/rho``). For a 200 g balloon, a 0.12 kg payload (RS41-SG 84 g
  with batteries, Vaisala datasheet, plus unwinder and line), 0.3 kg free lift and
  ``V = 5 m/s`` this is 1.3 s (:func:`balloon_drag_time_constant_s`).
* Line 30 m: pendulum period ``2 pi sqrt(L/g) = 11.0 s`` (60 m: 15.5 s; the Lindenberg
  GDP with a 60 m string reports a median pendulum period of 16.6 s; the randomly forced
  swing simulated here also shows zero-crossing periods 2-5 % above ``2 pi sqrt(L/g)``).
* Pendulum swing speed 1.5 m/s rms (horizontal vector): the Lindenberg GDP's pendulum
  speed (amplitude ``2 pi R / T`` of the swing) is 1.6-2.5 m/s in the first hour (means
  of 1.70 m/s over 0-600 s, 1.58 m/s over 600-1800 s and 2.53 m/s over 1800-3600 s;
  first-hour median 1.63 m/s, 5-95 % range 0.86-5.7 m/s), with radius 4-7 m; GNSS raw
  minus smoothed wind is 2.2-2.4 m/s rms (horizontal vector) in that hour, which includes
  noise and small-scale wind. The physics note puts the swing at ~2 m/s rms at 12-16 s periods.
* Damping ratio 0.05: the envelope of the autocorrelation of the GDP's raw minus
  smoothed wind decays at 0.013-0.05 1/s for a swing frequency of ~0.39 rad/s, i.e.
  zeta ~ 0.03-0.13; the period scatter (16.5 +- 1.9 s) points the same way. (Quasi-steady
  drag on the sonde alone - our estimate for an RS41-sized box, 0.017 m^2 broadside,
  Cd ~ 1, 84 g, rising at 5 m/s near the ground - would give zeta ~ 0.3-0.5; the observed
  persistent swing is sustained by the balloon's wake-induced motion, lumped into
  ``a_f``.)
* Forcing 1/e time 2 s (broadband compared with the swing, so that the resonance shapes
  the response); the derived sigma is 0.25 m/s^2 on a 30 m line, 0.18 m/s^2 on 60 m.
* Spin period 20 s (the physics note's covariance study) with 10 % rms variation and a
  1/e time of 120 s: assumed, not taken from a measurement.
* Pre-launch tilt: each horizontal component of the line/body tilt ~ N(0, 3 deg); yaw
  uniform unless given.

Simplifications (each makes the truth smoother or simpler than nature)
---------------------------------------------------------------------
* By default the balloon is a point driven by linearised drag with one time constant and
  does not expand or change drag with height. Either option: it is not affected by the
  sonde (the line tension's horizontal component is neglected), and has no wake-induced
  oscillation of its own (that excitation is lumped into ``a_f`` acting on the pendulum).
* The quadratic option: a sphere of constant ``Cd`` (no Reynolds-number dependence, no
  drag crisis, though the rig's Reynolds number, 3e5 at the ground and ~1e5 at 20 km, is
  near it), gas at the ambient temperature (no superheating, no skin tension or
  superpressure, no gas loss), so the ascent rate grows as ``rho^(-1/6)`` where
  observed ascents vary less (the Lindenberg GDP's mean drifts from 4.6 to 5.1 m/s);
  added-mass coefficient 0.5 (a sphere in potential flow) at every acceleration; the
  standard atmosphere's density, not a sounding's; the drag acts at the balloon's
  centre with the payload's own drag neglected; no vertical air motion beyond the
  ascent-rate process.
* By default the line is rigid, straight and massless; the flexible option is two rigid
  massless segments joined at one point mass (no distributed line modes, no stretch).
  Either way it is at full length at release (no unwinder paying it out) and pivots at
  the balloon's centre. Both segments get the same linear damping per unit mass.
* The release is a smooth ramp from a balloon held at rest: in a strong surface wind the
  balloon's first seconds of acceleration swing the sonde far (about 15 deg at 6 m/s and
  25 deg at 10 m/s on a 30 m line; 12 and 20 deg on 60 m), beyond the small-angle range
  where the linear pendulum is accurate (the period error at 25 deg is ~1 %). Real
  launches in wind are rougher still (the launcher runs with the sonde; the line snaps
  taut).
* The pendulum is linearised (small angles) with constant ``g0`` (normal gravity at the
  launch site: g drops 0.6 % by 18 km, lengthening the true period by 0.3 %), ignores the
  vertical pivot acceleration in the restoring force, Earth rotation, and the sonde's own
  drag beyond the damping ratio. So the sonde is carried at the balloon's wind: with
  shear, its mean velocity differs from ``wind_n`` (the wind at the sonde's own height)
  by ``dW/dh * L`` (0.05 m/s for 1.5 m/s/km on 30 m), which is also what a real sonde
  on a line does to first order.
* By default the sonde's body z axis is exactly along the line (option: a fixed offset
  angle); the body spins about its segment by the Euler yaw of the hanging frame (for
  tilts of a few degrees the spin about the line equals the yaw rate to ``cos(tilt)``).
  The IMU sits at the suspension point: the lever arm from the line's end to the IMU
  (centimetres) is not modelled, and the offset angle does not change with the swing.
* Frozen wind: the wind field is what it is; any turbulence is the wind field's business.
  The sonde does not lag the air beyond what the balloon's drag and the line impose.
* No launch shock, no vibration, no burst or descent.
* Local-level geometry on the 30-60 m scale of the line (the line offset is an ENU
  vector at the sonde).

References: [CIMO8] Part I ch. 12-13; [GRUAN-GDP-LIN]; [GRUAN-TD8]; [Ye]; [Groves];
[WGS84]; [VanLoan]; [Goldstein]; [USSA76].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm, solve_continuous_lyapunov
from scipy.signal import lfilter

from inswind import InswindError
from inswind.models import atmosphere, earth
from inswind.models.trajectory import MotionSamples, Trajectory, WindLike, build_trajectory

__all__ = [
    "FlightConfig",
    "FlightConfigError",
    "Trajectory",
    "simulate_flight",
    "simulate_motion",
    "balloon_drag_time_constant_s",
    "BALLOON_DRAG_MODELS",
    "QuadraticBalloonRig",
    "quadratic_balloon_rig",
    "pendulum_forcing_sigma_mps2",
    "double_pendulum_stiffness",
    "double_pendulum_forcing_sigma_mps2",
    "release_ramp",
    "smooth_gauss_markov",
    "GM2_CORR_FACTOR",
]

FloatArray = NDArray[np.float64]

GM2_CORR_FACTOR: float = 2.146193220620674
"""1/e correlation time of the critically damped 2nd-order Gauss-Markov process in units
of its stage time constant ``T``: the root of ``(1 + u) exp(-u) = exp(-1)``."""


def balloon_drag_time_constant_s(
    balloon_mass_kg: float = 0.2,
    payload_mass_kg: float = 0.12,
    free_lift_kg: float = 0.3,
    ascent_rate_mps: float = 5.0,
    rho_air_kgpm3: float = 1.225,
    rho_gas_kgpm3: float = 0.169,
    added_mass_coeff: float = 0.5,
    g0_mps2: float = 9.80665,
) -> float:
    """Horizontal drag response time of a radiosonde balloon (s).

    Linearising the quadratic drag ``D = 0.5 rho Cd A |v_rel| v_rel`` about the steady
    ascent ``V``, at which drag equals the free lift ``F = free_lift_kg g0``::

        tau_h = m_eff V / F,   tau_v = tau_h / 2
        m_eff = m_balloon + m_payload + rho_gas Vol + C_a rho_air Vol
        Vol   = (m_balloon + m_payload + free_lift) / (rho_air - rho_gas)

    Defaults: 200 g balloon, 0.12 kg payload (RS41-SG 84 g plus unwinder and line),
    0.3 kg free lift, helium at 15 degC / 1013 hPa (0.169 kg/m^3), ISA sea-level air,
    sphere added-mass coefficient 0.5. Returns ~1.3 s.
    """
    vol = (balloon_mass_kg + payload_mass_kg + free_lift_kg) / (rho_air_kgpm3 - rho_gas_kgpm3)
    m_eff = (
        balloon_mass_kg
        + payload_mass_kg
        + rho_gas_kgpm3 * vol
        + added_mass_coeff * rho_air_kgpm3 * vol
    )
    return m_eff * ascent_rate_mps / (free_lift_kg * g0_mps2)


DEFAULT_DRAG_TAU_S: float = balloon_drag_time_constant_s()

BalloonDrag = Literal["linear", "quadratic"]
BALLOON_DRAG_MODELS: tuple[str, ...] = ("linear", "quadratic")


class FlightConfigError(InswindError, ValueError):
    """A flight configuration that cannot be simulated."""


@dataclass(frozen=True)
class FlightConfig:
    """Configuration of one simulated radiosonde flight (defaults sourced in the module doc).

    Attributes
    ----------
    lat0_deg, lon0_deg : launch site, geodetic WGS-84 (deg).
    h0_m : launch site (sonde) height above the WGS-84 ellipsoid (m).
    geoid_undulation_m : ellipsoid minus MSL height (m) for the wind look-up (0: treat
        ellipsoidal height as MSL height; the Lindenberg GDP file implies ~40 m).
    prelaunch_s : static time from power-on to release (s); must be a whole number of
        samples.
    duration_s : ascent time after release (s).
    rate_hz : output (IMU) rate (Hz).
    ascent_rate_mps, ascent_rate_sigma_mps, ascent_rate_corr_s : mean free ascent rate,
        rms fluctuation and its 1/e correlation time.
    drag_tau_s : horizontal drag response time of the balloon (s); vertical is half.
        Not recomputed when ``ascent_rate_mps`` changes: pass
        :func:`balloon_drag_time_constant_s` of the rig explicitly if it matters.
    release_s : duration of the smooth release ramp (s).
    line_length_m : suspension line length L (m).
    pendulum_damping_ratio : zeta of the swing.
    pendulum_speed_rms_mps : target stationary rms of the horizontal swing velocity
        (vector magnitude, m/s); 0 disables the random forcing.
    pendulum_forcing_corr_s : 1/e correlation time of the random forcing (s).
    spin_period_s : spin period (s), positive = counter-clockwise seen from above
        (psi increasing); ``math.inf`` for no spin.
    spin_rate_sigma_frac, spin_rate_corr_s : relative rms variation of the spin rate and
        its 1/e correlation time (s).
    prelaunch_tilt_sigma_rad : per-component sigma of the pre-launch line/body tilt (rad).
    prelaunch_yaw_rad : pre-launch yaw psi (rad); ``None`` draws it uniformly.
    physics_dt_s : step of the slow physics grid (s).
    sonde_axis_tilt_rad : fixed angle between the sonde's body z axis and the line it
        hangs from (rad), e.g. from an off-centre suspension point; 0 (default) hangs the
        sonde with its axis exactly along the line. Must be below 0.35 rad (20 deg).
    sonde_axis_tilt_azimuth_rad : direction of that tilt in the body frame (rad): the
        line, seen from the body, leans from body z towards
        ``cos(a) x_b + sin(a) y_b``.
    knot_mass_kg : point mass on the line (kg; a knot, the unwinder, or the line's own mass
        lumped): 0 (default) is the rigid single line; > 0 makes the line a double
        pendulum, balloon - upper segment - mass - lower segment - sonde.
    knot_fraction : position of that mass along the line from the balloon, as a fraction
        of ``line_length_m`` (upper segment ``knot_fraction * L``), in (0.05, 0.95).
    sonde_mass_kg : mass of the sonde (kg) for the double pendulum's mass ratio; default
        0.084 kg (RS41-SG with batteries, Vaisala datasheet). Unused for the rigid line.
    balloon_drag : ``"linear"`` (default): the first-order balloon of one time constant
        ``drag_tau_s``; ``"quadratic"``: the expanding balloon in quadratic drag of the
        3-D relative velocity (:func:`quadratic_balloon_rig`, "Quadratic-drag balloon" in
        the module doc); ``drag_tau_s`` is then unused, the rig's own response time
        (1.32 s at the ground for 5 m/s) grows with height, and ``ascent_rate_mps`` is
        the still-air ascent at the launch site (it grows with height).
    """

    lat0_deg: float = 52.209403
    lon0_deg: float = 14.120274
    h0_m: float = 150.3
    geoid_undulation_m: float = 0.0
    prelaunch_s: float = 180.0
    duration_s: float = 3600.0
    rate_hz: float = 100.0
    ascent_rate_mps: float = 5.0
    ascent_rate_sigma_mps: float = 0.35
    ascent_rate_corr_s: float = 26.0
    drag_tau_s: float = DEFAULT_DRAG_TAU_S
    release_s: float = 3.0
    line_length_m: float = 30.0
    pendulum_damping_ratio: float = 0.05
    pendulum_speed_rms_mps: float = 1.5
    pendulum_forcing_corr_s: float = 2.0
    spin_period_s: float = 20.0
    spin_rate_sigma_frac: float = 0.1
    spin_rate_corr_s: float = 120.0
    prelaunch_tilt_sigma_rad: float = math.radians(3.0)
    prelaunch_yaw_rad: float | None = None
    physics_dt_s: float = 0.05
    sonde_axis_tilt_rad: float = 0.0
    sonde_axis_tilt_azimuth_rad: float = 0.0
    knot_mass_kg: float = 0.0
    knot_fraction: float = 0.5
    sonde_mass_kg: float = 0.084
    balloon_drag: BalloonDrag = "linear"

    def __post_init__(self) -> None:
        def need(ok: bool, msg: str) -> None:
            if not ok:
                raise FlightConfigError(msg)

        need(-90.0 < self.lat0_deg < 90.0, "lat0_deg must be within (-90, 90)")
        need(math.isfinite(self.lon0_deg) and math.isfinite(self.h0_m), "site must be finite")
        need(self.rate_hz > 0.0, "rate_hz must be positive")
        need(self.prelaunch_s >= 0.0, "prelaunch_s must be >= 0")
        k = self.prelaunch_s * self.rate_hz
        need(abs(k - round(k)) < 1e-6, "prelaunch_s must be a whole number of samples")
        need(self.duration_s > 0.0, "duration_s must be positive")
        need(self.ascent_rate_mps > 0.0, "ascent_rate_mps must be positive")
        need(self.ascent_rate_sigma_mps >= 0.0, "ascent_rate_sigma_mps must be >= 0")
        need(self.drag_tau_s > 0.0 and self.release_s > 0.0, "time constants must be > 0")
        need(self.line_length_m > 0.0, "line_length_m must be positive")
        need(0.0 < self.pendulum_damping_ratio < 1.0, "damping ratio must be in (0, 1)")
        need(self.pendulum_speed_rms_mps >= 0.0, "pendulum_speed_rms_mps must be >= 0")
        need(
            min(self.ascent_rate_corr_s, self.pendulum_forcing_corr_s, self.spin_rate_corr_s)
            > 0.0,
            "correlation times must be positive",
        )
        need(self.spin_period_s != 0.0 and not math.isnan(self.spin_period_s),
             "spin_period_s must be non-zero (math.inf for no spin)")
        need(0.0 <= self.spin_rate_sigma_frac < 0.5, "spin_rate_sigma_frac must be in [0, 0.5)")
        need(0.0 <= self.prelaunch_tilt_sigma_rad < 0.3, "prelaunch tilt sigma must be < 0.3 rad")
        need(0.0 < self.physics_dt_s <= 0.1, "physics_dt_s must be in (0, 0.1]")
        need(0.0 <= self.sonde_axis_tilt_rad < 0.35 and math.isfinite(
            self.sonde_axis_tilt_azimuth_rad), "sonde_axis_tilt_rad must be in [0, 0.35)")
        need(math.isfinite(self.knot_mass_kg) and self.knot_mass_kg >= 0.0,
             "knot_mass_kg must be >= 0")
        need(0.05 < self.knot_fraction < 0.95, "knot_fraction must be in (0.05, 0.95)")
        need(self.sonde_mass_kg > 0.0, "sonde_mass_kg must be positive")
        need(self.balloon_drag in BALLOON_DRAG_MODELS,
             f"balloon_drag must be one of {', '.join(BALLOON_DRAG_MODELS)}, "
             f"not {self.balloon_drag!r}")

    @property
    def g0_mps2(self) -> float:
        """Normal gravity at the launch site (m/s^2), used by the pendulum."""
        return float(earth.normal_gravity(math.radians(self.lat0_deg), self.h0_m))

    @property
    def pendulum_period_s(self) -> float:
        """Undamped small-angle period ``2 pi sqrt(L/g0)`` (s)."""
        return 2.0 * math.pi * math.sqrt(self.line_length_m / self.g0_mps2)

    @property
    def n_samples(self) -> int:
        """Number of output samples (power-on to end of ascent, both ends included)."""
        return int(round((self.prelaunch_s + self.duration_s) * self.rate_hz)) + 1


# --------------------------------------------------------------------------------------
# Building blocks
# --------------------------------------------------------------------------------------
def release_ramp(t_s: ArrayLike, t_launch_s: float, release_s: float) -> FloatArray:
    """Smootherstep release ramp ``r(t)`` in [0, 1] (C2; 0 before, 1 after the ramp)."""
    s = np.clip((np.asarray(t_s, dtype=np.float64) - t_launch_s) / release_s, 0.0, 1.0)
    return s * s * s * (s * (6.0 * s - 15.0) + 10.0)


def _gm2_matrices(T: float) -> tuple[FloatArray, FloatArray]:
    """State matrices of the 2-stage lag ``x1' = -x1/T + w``, ``x2' = (x1 - x2)/T``."""
    A = np.array([[-1.0 / T, 0.0], [1.0 / T, -1.0 / T]])
    B = np.array([[1.0], [0.0]])
    return A, B


def smooth_gauss_markov(
    rng: np.random.Generator, n: int, dt_s: float, sigma: float, corr_s: float, m: int = 1
) -> FloatArray:
    """Samples of ``m`` independent, stationary, smooth Gauss-Markov processes, (n, m).

    Continuous model: white noise through two identical lags of time constant
    ``T = corr_s / GM2_CORR_FACTOR`` (autocorrelation ``(1 + |tau|/T) e^(-|tau|/T)``,
    1/e time ``corr_s``), scaled to standard deviation ``sigma``. Sampled exactly: the
    discrete transition ``Phi = e^(-dt/T) [[1, 0], [dt/T, 1]]`` and noise covariance
    ``Q_d`` from Van Loan's matrix exponential [VanLoan]; the initial state is drawn from
    the stationary covariance.
    """
    if sigma == 0.0 or n == 0:
        return np.zeros((n, m))
    T = corr_s / GM2_CORR_FACTOR
    A, B = _gm2_matrices(T)
    P = solve_continuous_lyapunov(A, -(B @ B.T))  # unit white-noise intensity
    scale2 = sigma**2 / P[1, 1]
    P = P * scale2
    Qc = (B @ B.T) * scale2
    M = np.zeros((4, 4))
    M[:2, :2] = -A * dt_s
    M[:2, 2:] = Qc * dt_s
    M[2:, 2:] = A.T * dt_s
    E = expm(M)
    Phi = E[2:, 2:].T
    Qd = Phi @ E[:2, 2:]
    Qd = 0.5 * (Qd + Qd.T)
    Lq = np.linalg.cholesky(Qd + 1e-300 * np.eye(2))
    Lp = np.linalg.cholesky(P)
    x0 = Lp @ rng.standard_normal((2, m))  # (2, m)
    w = np.einsum("ij,kjm->kim", Lq, rng.standard_normal((n - 1, 2, m)))  # (n-1, 2, m)
    a = Phi[0, 0]
    b = Phi[1, 0]
    e1 = np.concatenate([x0[0][None, :], w[:, 0, :]], axis=0)
    x1 = lfilter([1.0], [1.0, -a], e1, axis=0)
    e2 = np.concatenate([x0[1][None, :], b * x1[:-1] + w[:, 1, :]], axis=0)
    return lfilter([1.0], [1.0, -a], e2, axis=0)


def _foh(A: FloatArray, B: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact discretisation for inputs linear between samples (first-order hold).

    ``s[k+1] = Phi s[k] + G0 u[k] + G1 u[k+1]`` from the exponential of
    ``[[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]``.
    """
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * dt_s
    M[:n, n:n + m] = B * dt_s
    M[n:n + m, n + m:] = np.eye(m)
    E = expm(M)
    Phi = E[:n, :n]
    Gu = E[:n, n:n + m]
    Gd = E[:n, n + m:]
    return Phi, Gu - Gd, Gd


def _lsim_foh(A: FloatArray, B: FloatArray, u: FloatArray, dt_s: float,
              s0: FloatArray) -> FloatArray:
    """Simulate ``s' = A s + B u`` exactly for piecewise-linear ``u``.

    Parameters
    ----------
    u : (K, m, c) inputs for ``c`` independent channels sharing (A, B).
    s0 : (n, c) initial states.

    Returns
    -------
    (K, n, c) states at the input samples.
    """
    Phi, G0, G1 = _foh(A, B, dt_s)
    drive = np.einsum("ij,kjc->kic", G0, u[:-1]) + np.einsum("ij,kjc->kic", G1, u[1:])
    lam, V = np.linalg.eig(Phi)
    if np.linalg.cond(V) > 1e8:  # defective: fall back to the plain recursion
        out = np.empty((u.shape[0],) + s0.shape)
        out[0] = s0
        s = s0.astype(np.float64)
        for k in range(u.shape[0] - 1):
            s = Phi @ s + drive[k]
            out[k + 1] = s
        return out
    Vi = np.linalg.inv(V)
    z0 = Vi @ s0  # (n, c)
    dz = np.einsum("ij,kjc->kic", Vi, drive)  # (K-1, n, c)
    z = np.empty((u.shape[0],) + s0.shape, dtype=np.complex128)
    z[0] = z0
    for i in range(lam.shape[0]):
        z[1:, i, :] = lfilter([1.0], [1.0, -lam[i]], dz[:, i, :], axis=0,
                              zi=(lam[i] * z0[i])[None, :])[0]
    return np.real(np.einsum("ij,kjc->kic", V, z))


def pendulum_forcing_sigma_mps2(
    omega0_rps: float, zeta: float, corr_s: float, speed_rms_mps: float
) -> float:
    """Standard deviation of the random pendulum forcing for a target swing speed.

    Stationary covariance ``P`` of ``[x, x', f1, f2]`` for
    ``x'' + 2 zeta omega0 x' + omega0^2 x = f2`` with ``f2`` the smooth Gauss-Markov
    forcing (two lags, 1/e time ``corr_s``) from ``A P + P A^T + B q B^T = 0``; ``q`` is
    scaled so that ``2 P[1, 1] = speed_rms_mps^2`` (two isotropic horizontal axes), and
    the forcing sigma is ``sqrt(P[3, 3])``.
    """
    if speed_rms_mps == 0.0:
        return 0.0
    T = corr_s / GM2_CORR_FACTOR
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-(omega0_rps**2), -2.0 * zeta * omega0_rps, 0.0, 1.0],
            [0.0, 0.0, -1.0 / T, 0.0],
            [0.0, 0.0, 1.0 / T, -1.0 / T],
        ]
    )
    B = np.array([[0.0], [0.0], [1.0], [0.0]])
    P = solve_continuous_lyapunov(A, -(B @ B.T))
    q = 0.5 * speed_rms_mps**2 / P[1, 1]
    return float(math.sqrt(q * P[3, 3]))


def double_pendulum_stiffness(
    g_mps2: float, line_length_m: float, knot_fraction: float, knot_mass_kg: float,
    sonde_mass_kg: float,
) -> FloatArray:
    """Stiffness ``K`` (1/s^2) of the linearised double pendulum, ``x'' = -K x + ...``.

    ``x = [x1, x2]``: horizontal offsets of the knot (mass ``m1``, on an upper segment of
    length ``L1 = knot_fraction L``) and of the sonde (``m2``, lower segment
    ``L2 = L - L1``) from the balloon, one horizontal axis. Small angles, massless
    segments in tension ``T1 = (m1 + m2) g`` and ``T2 = m2 g`` ([Goldstein] ch. 6, the
    double pendulum's small oscillations, written in offsets)::

        m1 x1'' = -T1 x1 / L1 + T2 (x2 - x1) / L2
        m2 x2'' = -T2 (x2 - x1) / L2
    """
    L1 = knot_fraction * line_length_m
    L2 = line_length_m - L1
    m1, m2 = knot_mass_kg, sonde_mass_kg
    return np.array(
        [
            [g_mps2 * (m1 + m2) / (m1 * L1) + g_mps2 * m2 / (m1 * L2), -g_mps2 * m2 / (m1 * L2)],
            [-g_mps2 / L2, g_mps2 / L2],
        ]
    )


def _oscillator_forcing_sigma(A_osc: FloatArray, i_force: int, i_vel: int, corr_s: float,
                              speed_rms_mps: float) -> float:
    """Forcing sigma making ``2 P[i_vel, i_vel] = speed_rms^2`` (stationary Lyapunov)."""
    if speed_rms_mps == 0.0:
        return 0.0
    n = A_osc.shape[0]
    T = corr_s / GM2_CORR_FACTOR
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = A_osc
    A[i_force, n + 1] = 1.0
    A[n, n] = -1.0 / T
    A[n + 1, n] = 1.0 / T
    A[n + 1, n + 1] = -1.0 / T
    B = np.zeros((n + 2, 1))
    B[n, 0] = 1.0
    P = solve_continuous_lyapunov(A, -(B @ B.T))
    q = 0.5 * speed_rms_mps**2 / P[i_vel, i_vel]
    return float(math.sqrt(q * P[n + 1, n + 1]))


def double_pendulum_forcing_sigma_mps2(
    K: FloatArray, damping_1ps: float, corr_s: float, speed_rms_mps: float
) -> float:
    """Sigma of the random forcing on the sonde of a double pendulum for a target swing.

    Same construction as :func:`pendulum_forcing_sigma_mps2` for the oscillator
    ``x'' = -K x - c x' + [0, f]`` (``c = damping_1ps`` on both masses, forcing on the
    sonde): the stationary rms of the sonde's horizontal velocity relative to the balloon
    (vector, two isotropic axes) is ``speed_rms_mps``.
    """
    A_osc = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-K[0, 0], -damping_1ps, -K[0, 1], 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-K[1, 0], 0.0, -K[1, 1], -damping_1ps],
        ]
    )
    return _oscillator_forcing_sigma(A_osc, 3, 3, corr_s, speed_rms_mps)


# --------------------------------------------------------------------------------------
# The quadratic-drag balloon (option ``balloon_drag="quadratic"``)
# --------------------------------------------------------------------------------------
HELIUM_AIR_DENSITY_RATIO: float = 0.169 / 1.225
"""Density of helium over that of air at the same pressure and temperature (molar masses
4.003 / 28.96 = 0.138; the ratio of :func:`balloon_drag_time_constant_s`'s defaults)."""


@dataclass(frozen=True)
class QuadraticBalloonRig:
    """The expanding balloon in quadratic drag, from the launch state (SI units).

    Attributes
    ----------
    m_eff_kg : balloon + payload + lift gas + added mass ``0.5 rho V`` (kg); constant
        with height (``rho V`` is).
    free_lift_n : free lift ``F`` (N); constant with height.
    k0_kgpm : ``0.5 rho0 Cd A0`` at the launch site (kg/m), set so that the drag at the
        ascent rate balances the free lift: ``k0 = F / V0^2``.
    rho0_kgpm3 : air density at the launch site (kg/m^3).
    volume0_m3, diameter0_m : balloon volume and diameter at the launch site.
    """

    m_eff_kg: float
    free_lift_n: float
    k0_kgpm: float
    rho0_kgpm3: float
    volume0_m3: float
    diameter0_m: float

    @property
    def drag_coefficient(self) -> float:
        """``Cd`` implied by ``k0`` and the launch diameter."""
        area = 0.25 * math.pi * self.diameter0_m**2
        return 2.0 * self.k0_kgpm / (self.rho0_kgpm3 * area)

    def k_kgpm(self, rho_kgpm3: ArrayLike) -> FloatArray:
        """``0.5 rho Cd A`` at density ``rho``: ``k0 (rho / rho0)^(1/3)`` (``A ~ rho^(-2/3)``)."""
        return self.k0_kgpm * (np.asarray(rho_kgpm3, dtype=np.float64) / self.rho0_kgpm3) ** (
            1.0 / 3.0)

    def terminal_ascent_mps(self, rho_kgpm3: ArrayLike) -> FloatArray:
        """Ascent rate in still air where drag balances the free lift: ``sqrt(F / k)``."""
        return np.sqrt(self.free_lift_n / self.k_kgpm(rho_kgpm3))

    def horizontal_tau_s(self, rho_kgpm3: ArrayLike, w_rel_mps: ArrayLike | None = None
                         ) -> FloatArray:
        """Small-signal horizontal response time ``m_eff / (k |w_rel|)`` (s).

        The derivative of ``k |v| v_h`` by ``v_h`` at zero horizontal relative velocity is
        ``k |w_rel|``; ``w_rel`` defaults to the terminal ascent (then
        ``tau = m_eff / sqrt(F k)``, proportional to ``rho^(-1/6)``).
        """
        k = self.k_kgpm(rho_kgpm3)
        w = self.terminal_ascent_mps(rho_kgpm3) if w_rel_mps is None else np.asarray(
            w_rel_mps, dtype=np.float64)
        return np.asarray(self.m_eff_kg / (k * w))


def quadratic_balloon_rig(
    rho0_kgpm3: float,
    ascent_rate_mps: float = 5.0,
    balloon_mass_kg: float = 0.2,
    payload_mass_kg: float = 0.12,
    free_lift_kg: float = 0.3,
    added_mass_coeff: float = 0.5,
    g0_mps2: float = 9.80665,
) -> QuadraticBalloonRig:
    """The rig of :func:`balloon_drag_time_constant_s` as an expanding balloon.

    Helium at the ambient pressure and temperature (density ``0.138 rho``) lifts the gross
    mass plus the free lift at the launch density ``rho0``::

        V0 = (m_balloon + m_payload + free_lift) / (rho0 (1 - 0.138))
        m_eff = m_balloon + m_payload + 0.138 rho0 V0 + C_a rho0 V0
        F = free_lift g0,   k0 = 0.5 rho0 Cd A0 = F / ascent_rate^2

    ``Cd`` is whatever makes the rig rise at ``ascent_rate_mps`` in still air at the
    launch site (0.23 for the defaults: a 1.04 m sphere above its drag crisis, Reynolds
    number 3.5e5). ``m_eff V0 / F`` is :func:`balloon_drag_time_constant_s` of the same
    rig for any ``rho0`` (``rho0 V0`` does not depend on it).
    """
    gross_kg = balloon_mass_kg + payload_mass_kg + free_lift_kg
    vol = gross_kg / (rho0_kgpm3 * (1.0 - HELIUM_AIR_DENSITY_RATIO))
    m_eff = (balloon_mass_kg + payload_mass_kg + HELIUM_AIR_DENSITY_RATIO * rho0_kgpm3 * vol
             + added_mass_coeff * rho0_kgpm3 * vol)
    F = free_lift_kg * g0_mps2
    return QuadraticBalloonRig(m_eff_kg=m_eff, free_lift_n=F, k0_kgpm=F / ascent_rate_mps**2,
                               rho0_kgpm3=rho0_kgpm3, volume0_m3=vol,
                               diameter0_m=(6.0 * vol / math.pi) ** (1.0 / 3.0))


def _air_density_kgpm3(h_m: ArrayLike, geoid_undulation_m: float) -> FloatArray:
    """USSA76 density at ellipsoidal height ``h_m`` (the wind look-up's MSL convention)."""
    h_geop = atmosphere.geometric_to_geopotential(np.asarray(h_m) - geoid_undulation_m)
    return np.asarray(atmosphere.density_kgm3(h_geop), dtype=np.float64)


def _integrate_quadratic_balloon(
    rig: QuadraticBalloonRig, t: FloatArray, r: FloatArray, r_mid: FloatArray,
    air: FloatArray, h_start_m: float, h_tab_m: FloatArray, k_tab: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Classical RK4 of the 3-D balloon on the physics grid (pure floats; ~2 s per hour).

    ``m_eff dv/dt = r F e_z - k(h) |v - a| (v - a)``, ``dh/dt = v_z``, with the air velocity
    ``a`` (K, 3) already ramped, linear between samples; ``k(h)`` interpolated linearly
    in the uniform table ``h_tab_m, k_tab``. Returns velocity (K, 3), acceleration (K, 3)
    (the right-hand side at the samples) and height (K,).
    """
    dt = float(t[1] - t[0])
    K = t.shape[0]
    h_lo = float(h_tab_m[0])
    dz = float(h_tab_m[1] - h_tab_m[0])
    n_tab = k_tab.shape[0]
    kt = k_tab.tolist()
    m = rig.m_eff_kg
    F = rig.free_lift_n

    def k_of(h: float) -> float:
        x = (h - h_lo) / dz
        i = int(x)
        if i < 0:
            return kt[0]
        if i >= n_tab - 1:
            return kt[-1]
        f = x - i
        return kt[i] + f * (kt[i + 1] - kt[i])

    def rhs(u: float, v: float, w: float, h: float, au: float, av: float, aw: float,
            rr: float) -> tuple[float, float, float]:
        du, dv, dw_ = u - au, v - av, w - aw
        c = k_of(h) * math.sqrt(du * du + dv * dv + dw_ * dw_) / m
        return -c * du, -c * dv, rr * F / m - c * dw_

    A = air.tolist()
    Am = (0.5 * (air[1:] + air[:-1])).tolist()
    R = r.tolist()
    Rm = r_mid.tolist()
    out_v = np.zeros((K, 3))
    out_a = np.zeros((K, 3))
    out_h = np.empty(K)
    u = v = w = 0.0
    h = h_start_m
    out_h[0] = h
    h2 = 0.5 * dt
    for j in range(K - 1):
        a0, am, a1 = A[j], Am[j], A[j + 1]
        k1 = rhs(u, v, w, h, a0[0], a0[1], a0[2], R[j])
        k2 = rhs(u + h2 * k1[0], v + h2 * k1[1], w + h2 * k1[2], h + h2 * w,
                 am[0], am[1], am[2], Rm[j])
        w2 = w + h2 * k1[2]
        k3 = rhs(u + h2 * k2[0], v + h2 * k2[1], w + h2 * k2[2], h + h2 * w2,
                 am[0], am[1], am[2], Rm[j])
        w3 = w + h2 * k2[2]
        k4 = rhs(u + dt * k3[0], v + dt * k3[1], w + dt * k3[2], h + dt * w3,
                 a1[0], a1[1], a1[2], R[j + 1])
        w4 = w + dt * k3[2]
        out_a[j] = k1
        h += dt / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4)
        u += dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        v += dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        w += dt / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        out_v[j + 1] = (u, v, w)
        out_h[j + 1] = h
    aK = A[K - 1]
    out_a[K - 1] = rhs(u, v, w, h, aK[0], aK[1], aK[2], R[K - 1])
    return out_v, out_a, out_h


def _quadratic_balloon_motion(
    cfg: FlightConfig, t: FloatArray, r: FloatArray, dw: FloatArray, wind: WindLike,
    h_start_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Balloon velocity, acceleration and height of the quadratic-drag option.

    The air is ``r(t) (W(h_b, t), dw(t))``: the horizontal wind at the balloon's height and
    the ascent-rate process as vertical air motion. ``W`` is looked up at the heights of
    the previous pass (first pass: the still-air terminal ascent), repeated until the
    heights agree to 1 mm (3-4 passes: the height depends on the wind only through
    ``|v_rel|``).
    """
    rho0 = float(_air_density_kgpm3(cfg.h0_m, cfg.geoid_undulation_m))
    rig = quadratic_balloon_rig(rho0, cfg.ascent_rate_mps, g0_mps2=cfg.g0_mps2)
    dt = cfg.physics_dt_s
    r_mid = release_ramp(t[:-1] + 0.5 * dt, float(t[0]), cfg.release_s)
    w_top = float(rig.terminal_ascent_mps(_air_density_kgpm3(30000.0, 0.0)))
    h_hi = h_start_m + (w_top + 4.0 * cfg.ascent_rate_sigma_mps) * float(t[-1] - t[0]) + 500.0
    h_tab = np.arange(h_start_m - 200.0, h_hi, 2.0)
    k_tab = rig.k_kgpm(_air_density_kgpm3(h_tab, cfg.geoid_undulation_m))
    w_still = r * rig.terminal_ascent_mps(
        _air_density_kgpm3(h_start_m + cfg.ascent_rate_mps * (t - t[0]), cfg.geoid_undulation_m))
    h_guess = h_start_m + np.concatenate([[0.0], np.cumsum(0.5 * (w_still[1:] + w_still[:-1])
                                                           * dt)])
    air = np.zeros((t.shape[0], 3))
    air[:, 2] = r * dw
    for _ in range(8):
        W = np.asarray(wind.uv_mps(h_guess - cfg.geoid_undulation_m, t),
                       dtype=np.float64).reshape(-1, 2)
        air[:, :2] = r[:, None] * W
        v_b, a_b, h_b = _integrate_quadratic_balloon(rig, t, r, r_mid, air, h_start_m,
                                                     h_tab, k_tab)
        done = float(np.max(np.abs(h_b - h_guess))) < 1e-3
        h_guess = h_b
        if done:
            break
    return v_b, a_b, h_b


# --------------------------------------------------------------------------------------
# The flight
# --------------------------------------------------------------------------------------
_MARGIN_S = 10.0


def simulate_motion(
    cfg: FlightConfig, wind: WindLike, rng: np.random.Generator
) -> MotionSamples:
    """Integrate the slow balloon / pendulum / spin dynamics from the release on.

    Draws, in this order from ``rng``: the pre-launch tilt (2 normals), the pre-launch
    yaw (1 uniform, only if ``cfg.prelaunch_yaw_rad`` is None), then the ascent-rate,
    spin-rate and pendulum-forcing processes.

    Returns
    -------
    MotionSamples on the grid ``t_launch + k physics_dt_s`` up to ``_MARGIN_S`` beyond
    the end of the flight.
    """
    dt = cfg.physics_dt_s
    L = cfg.line_length_m
    t_l = cfg.prelaunch_s
    K = int(math.ceil((cfg.duration_s + _MARGIN_S) / dt)) + 1
    t = t_l + dt * np.arange(K)
    r = release_ramp(t, t_l, cfg.release_s)

    x0 = L * cfg.prelaunch_tilt_sigma_rad * rng.standard_normal(2)
    x0 = x0 * min(1.0, 0.5 * L / max(float(np.hypot(*x0)), 1e-300))
    if cfg.prelaunch_yaw_rad is None:
        psi0 = float(rng.uniform(-math.pi, math.pi))
    else:
        psi0 = float(cfg.prelaunch_yaw_rad)
    dw = smooth_gauss_markov(rng, K, dt, cfg.ascent_rate_sigma_mps, cfg.ascent_rate_corr_s)[:, 0]
    ds = smooth_gauss_markov(rng, K, dt, cfg.spin_rate_sigma_frac, cfg.spin_rate_corr_s)[:, 0]
    omega0 = math.sqrt(cfg.g0_mps2 / L)
    zeta = cfg.pendulum_damping_ratio
    flexible = cfg.knot_mass_kg > 0.0
    if flexible:
        K2 = double_pendulum_stiffness(cfg.g0_mps2, L, cfg.knot_fraction, cfg.knot_mass_kg,
                                       cfg.sonde_mass_kg)
        sig_f = double_pendulum_forcing_sigma_mps2(K2, 2.0 * zeta * omega0,
                                                   cfg.pendulum_forcing_corr_s,
                                                   cfg.pendulum_speed_rms_mps)
    else:
        sig_f = pendulum_forcing_sigma_mps2(omega0, zeta, cfg.pendulum_forcing_corr_s,
                                            cfg.pendulum_speed_rms_mps)
    a_f = smooth_gauss_markov(rng, K, dt, sig_f, cfg.pendulum_forcing_corr_s, m=2)
    if cfg.balloon_drag == "quadratic":
        spin_q = 0.0 if math.isinf(cfg.spin_period_s) else 2.0 * math.pi / cfg.spin_period_s
        spin_r = r * spin_q * (1.0 + ds)
        spin_r[0] = 0.0
        return _quadratic_motion(cfg, np.asarray(t, dtype=np.float64), r, dw, a_f, x0, wind,
                                 spin_r, psi0, K2 if flexible else None)

    # --- vertical: balloon (and sonde) ascent ---------------------------------------
    tau_h = cfg.drag_tau_s
    tau_v = 0.5 * tau_h
    u_v = (r * (cfg.ascent_rate_mps + dw))[:, None, None]
    w_b = _lsim_foh(np.array([[-1.0 / tau_v]]), np.array([[1.0 / tau_v]]), u_v, dt,
                    np.zeros((1, 1)))[:, 0, 0]
    S0 = math.sqrt(L * L - float(x0 @ x0))
    h_b = cfg.h0_m + S0 + np.concatenate([[0.0], np.cumsum(0.5 * (w_b[1:] + w_b[:-1]) * dt)])

    # --- horizontal: balloon drag lag and pendulum ------------------------------------
    W = np.asarray(wind.uv_mps(h_b - cfg.geoid_undulation_m, t), dtype=np.float64).reshape(K, 2)
    spin0 = 0.0 if math.isinf(cfg.spin_period_s) else 2.0 * math.pi / cfg.spin_period_s
    spin = r * spin0 * (1.0 + ds)
    spin[0] = 0.0
    if flexible:
        return _double_pendulum_motion(cfg, np.asarray(t, dtype=np.float64), r, W, a_f, x0,
                                       w_b, K2, spin, psi0)
    A = np.array(
        [
            [-1.0 / tau_h, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0 / tau_h, -(omega0**2), -2.0 * zeta * omega0],
        ]
    )
    B = np.array([[1.0 / tau_h, 0.0], [0.0, 0.0], [-1.0 / tau_h, 1.0]])
    u_h = np.empty((K, 2, 2))
    u_h[:, 0, :] = r[:, None] * W
    u_h[:, 1, :] = r[:, None] * a_f + omega0**2 * (1.0 - r)[:, None] * x0[None, :]
    s0 = np.zeros((3, 2))
    s0[1] = x0
    s = _lsim_foh(A, B, u_h, dt, s0)  # (K, 3, 2)

    v_b = np.column_stack([s[:, 0, 0], s[:, 0, 1], w_b])
    v_b[0] = 0.0
    off = saturate_swing_offset(s[:, 1, :], L)
    off[0] = x0
    return MotionSamples(t_s=np.asarray(t, dtype=np.float64), balloon_v_n=v_b,
                         offset_h_n=off, spin_rate_rps=spin,
                         line_length_m=L, psi0_rad=psi0,
                         axis_tilt_rad=cfg.sonde_axis_tilt_rad,
                         axis_tilt_azimuth_rad=cfg.sonde_axis_tilt_azimuth_rad)


def _double_pendulum_motion(
    cfg: FlightConfig, t: FloatArray, r: FloatArray, W: FloatArray, a_f: FloatArray,
    x0: FloatArray, w_b: FloatArray, K2: FloatArray, spin: FloatArray, psi0: float,
) -> MotionSamples:
    """Balloon drag lag and the linearised double pendulum (flexible line), per axis.

    State ``[v_b, x1, x1', x2, x2']`` (balloon velocity, knot and sonde offsets from the
    balloon and their rates), inputs ``[W, h1, h2]``::

        v_b' = (r W - v_b) / tau
        x1'' = -(r W - v_b) / tau - K[0] x - c x1' + h1
        x2'' = -(r W - v_b) / tau - K[1] x - c x2' + h2

    with ``c = 2 zeta sqrt(g0/L)`` on both masses (the single line's damping), the random
    forcing on the sonde ``h2 = r a_f + (1 - r) (K x0)[1]`` and ``h1 = (1 - r) (K x0)[0]``:
    the launcher's hand holds the straight line at its pre-launch tilt ``x0`` (knot at
    ``knot_fraction x0``) and lets go with the ramp.
    """
    dt = cfg.physics_dt_s
    L = cfg.line_length_m
    tau_h = cfg.drag_tau_s
    c = 2.0 * cfg.pendulum_damping_ratio * math.sqrt(cfg.g0_mps2 / L)
    A = np.array(
        [
            [-1.0 / tau_h, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
            [1.0 / tau_h, -K2[0, 0], -c, -K2[0, 1], 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0],
            [1.0 / tau_h, -K2[1, 0], 0.0, -K2[1, 1], -c],
        ]
    )
    B = np.zeros((5, 3))
    B[0, 0] = 1.0 / tau_h
    B[2, 0] = B[4, 0] = -1.0 / tau_h
    B[2, 1] = B[4, 2] = 1.0
    u, x_init = _flexible_inputs(cfg, r[:, None] * W, r, a_f, x0, K2)
    s0 = np.zeros((5, 2))
    s0[1] = x_init[0]
    s0[3] = x_init[1]
    s = _lsim_foh(A, B, u, dt, s0)  # (K, 5, 2)
    v_b = np.column_stack([s[:, 0, 0], s[:, 0, 1], w_b])
    v_b[0] = 0.0
    return _flexible_samples(cfg, t, v_b, s[:, 1, :], s[:, 3, :], x_init, spin, psi0)


def _flexible_inputs(cfg: FlightConfig, u_balloon: FloatArray, r: FloatArray,
                     a_f: FloatArray, x0: FloatArray, K2: FloatArray
                     ) -> tuple[FloatArray, FloatArray]:
    """The flexible line's inputs ``[u_balloon, h1, h2]`` (K, 3, 2 axes) and the masses'
    starting offsets ``x_init`` (2 masses, 2 axes): ``h1 = (1 - r) (K x0)[0]``, ``h2 = r
    a_f + (1 - r) (K x0)[1]``, the knot at ``knot_fraction x0`` (the launcher's hand holds
    the straight line at its pre-launch tilt and lets go with the ramp ``r``)."""
    x_init = np.stack([cfg.knot_fraction * x0, x0])  # (2 masses, 2 axes)
    hold = K2 @ x_init  # (2, 2 axes)
    u = np.empty((r.shape[0], 3, 2))
    u[:, 0, :] = u_balloon
    u[:, 1, :] = (1.0 - r)[:, None] * hold[0][None, :]
    u[:, 2, :] = r[:, None] * a_f + (1.0 - r)[:, None] * hold[1][None, :]
    return u, x_init


def _flexible_samples(cfg: FlightConfig, t: FloatArray, v_b: FloatArray, x1: FloatArray,
                      x2: FloatArray, x_init: FloatArray, spin: FloatArray, psi0: float
                      ) -> MotionSamples:
    """:class:`MotionSamples` of the flexible line from the knot's and the sonde's offsets
    from the balloon ``x1``, ``x2`` (K, 2), each segment kept inside its length
    (:func:`saturate_swing_offset`) and the first sample at ``x_init``."""
    L = cfg.line_length_m
    L1 = cfg.knot_fraction * L
    knot = saturate_swing_offset(x1, L1)
    lower = saturate_swing_offset(x2 - x1, L - L1)
    knot[0] = x_init[0]
    lower[0] = x_init[1] - x_init[0]
    return MotionSamples(t_s=t, balloon_v_n=v_b, offset_h_n=knot + lower, spin_rate_rps=spin,
                         line_length_m=L, psi0_rad=psi0, knot_offset_h_n=knot,
                         knot_line_length_m=L1, axis_tilt_rad=cfg.sonde_axis_tilt_rad,
                         axis_tilt_azimuth_rad=cfg.sonde_axis_tilt_azimuth_rad)


def _quadratic_motion(
    cfg: FlightConfig, t: FloatArray, r: FloatArray, dw: FloatArray, a_f: FloatArray,
    x0: FloatArray, wind: WindLike, spin: FloatArray, psi0: float, K2: FloatArray | None,
) -> MotionSamples:
    """The quadratic-drag balloon, then the pendulum driven by its acceleration.

    The balloon does not feel the sonde, so its motion is integrated first
    (:func:`_quadratic_balloon_motion`) and the (single or double) pendulum of the linear
    option is solved with the balloon's acceleration ``a_b`` as input, per axis::

        x'' = -a_b - 2 zeta omega0 x' - omega0^2 x + r a_f + omega0^2 x0 (1 - r)

    (flexible line: ``x1'' = -a_b - K[0] x - c x1' + h1``, ``x2'' = -a_b - K[1] x - c x2'
    + h2``, the inputs of :func:`_double_pendulum_motion`).
    """
    dt = cfg.physics_dt_s
    L = cfg.line_length_m
    S0 = math.sqrt(L * L - float(x0 @ x0))
    v_b, a_b, _ = _quadratic_balloon_motion(cfg, t, r, dw, wind, cfg.h0_m + S0)
    v_b[0] = 0.0
    omega0 = math.sqrt(cfg.g0_mps2 / L)
    zeta = cfg.pendulum_damping_ratio
    Kn = t.shape[0]
    if K2 is None:
        A = np.array([[0.0, 1.0], [-(omega0**2), -2.0 * zeta * omega0]])
        B = np.array([[0.0, 0.0], [-1.0, 1.0]])
        u = np.empty((Kn, 2, 2))
        u[:, 0, :] = a_b[:, :2]
        u[:, 1, :] = r[:, None] * a_f + omega0**2 * (1.0 - r)[:, None] * x0[None, :]
        s0 = np.zeros((2, 2))
        s0[0] = x0
        s = _lsim_foh(A, B, u, dt, s0)
        off = saturate_swing_offset(s[:, 0, :], L)
        off[0] = x0
        return MotionSamples(t_s=t, balloon_v_n=v_b, offset_h_n=off, spin_rate_rps=spin,
                             line_length_m=L, psi0_rad=psi0,
                             axis_tilt_rad=cfg.sonde_axis_tilt_rad,
                             axis_tilt_azimuth_rad=cfg.sonde_axis_tilt_azimuth_rad)
    c = 2.0 * zeta * omega0
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-K2[0, 0], -c, -K2[0, 1], 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-K2[1, 0], 0.0, -K2[1, 1], -c],
        ]
    )
    B = np.zeros((4, 3))
    B[1, 0] = B[3, 0] = -1.0
    B[1, 1] = B[3, 2] = 1.0
    u, x_init = _flexible_inputs(cfg, a_b[:, :2], r, a_f, x0, K2)
    s0 = np.zeros((4, 2))
    s0[0] = x_init[0]
    s0[2] = x_init[1]
    s = _lsim_foh(A, B, u, dt, s0)
    return _flexible_samples(cfg, t, v_b, s[:, 0, :], s[:, 2, :], x_init, spin, psi0)


SWING_LIMIT_FRAC = 0.9   # largest horizontal offset as a fraction of the line length
_SWING_SAT_POWER = 8.0


def saturate_swing_offset(x_h: FloatArray, L: float) -> FloatArray:
    """Keep the linear pendulum's horizontal offset inside the line (smooth saturation).

    The linear swing model (small angles) can ask for an offset longer than the line after
    a release into a strong surface wind. The offset radius ``r`` is mapped to
    ``r / (1 + (r / r_max)^p)^(1/p)`` with ``r_max = 0.9 L`` and ``p = 8``: identity to
    better than 0.01 % below 30 deg of swing, C-infinity, and never beyond ``r_max``. This is
    a simplification (a nonlinear pendulum would be the physics); it only acts in the first
    seconds after a release into more than ~10 m/s of wind.
    """
    r = np.linalg.norm(x_h, axis=-1, keepdims=True)
    r_max = SWING_LIMIT_FRAC * L
    scale = 1.0 / (1.0 + (r / r_max) ** _SWING_SAT_POWER) ** (1.0 / _SWING_SAT_POWER)
    return np.asarray(x_h * scale)


def simulate_flight(cfg: FlightConfig, wind: WindLike, rng: np.random.Generator) -> Trajectory:
    """Simulate the truth of one radiosonde flight (pre-launch + ascent) at ``cfg.rate_hz``.

    Parameters
    ----------
    cfg : FlightConfig
    wind : WindField
        Air velocity ``uv_mps(h_m, t_s)`` (MSL height, trajectory time).
    rng : numpy.random.Generator
        Source of every random draw (tilt, yaw, ascent/spin fluctuations, swing forcing).

    Returns
    -------
    Trajectory
        Samples ``t_s = k / rate_hz`` for ``k = 0 .. (prelaunch_s + duration_s) rate_hz``;
        ``f_b`` and ``omega_ib_b`` are exactly the specific force and inertial rate of the
        returned motion in [Ye] eq. (2).
    """
    motion = simulate_motion(cfg, wind, rng)
    t_out = np.arange(cfg.n_samples) / cfg.rate_hz
    return build_trajectory(
        motion,
        lat0_rad=math.radians(cfg.lat0_deg),
        lon0_rad=math.radians(cfg.lon0_deg),
        h0_m=cfg.h0_m,
        t_out_s=t_out,
        wind=wind,
        geoid_undulation_m=cfg.geoid_undulation_m,
    )
