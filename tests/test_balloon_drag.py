"""The quadratic-drag balloon option (``FlightConfig.balloon_drag``), pinned by closed forms.

Independent numbers: the first-order lag's step response ``1 - exp(-t/tau)``; the hand
closed form ``tau = m_eff V / F`` of :func:`balloon_drag_time_constant_s` (a sum of masses
times a speed over a force); the U.S. Standard Atmosphere 1976 table densities at 0 m
(1.2250 kg/m^3) and 10 000 m geometric (0.41351 kg/m^3) [USSA76]; the terminal speed of
quadratic drag, ``sqrt(F / k)``, which for ``k ~ rho^(1/3)`` (a balloon whose volume goes
as ``1/rho``) scales as ``rho^(-1/6)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from inswind.models.balloon import (
    FlightConfig,
    FlightConfigError,
    balloon_drag_time_constant_s,
    simulate_motion,
)

RHO_0M = 1.2250      # USSA76 table, 0 m
RHO_10KM = 0.41351   # USSA76 table, 10 000 m geometric


class _StepWind:
    """Still air, then a horizontal wind ``u_mps`` from ``t_step_s`` on (trajectory time)."""

    def __init__(self, steps: list[tuple[float, float]]) -> None:
        self.steps = steps

    def uv_mps(self, h_m: object, t_s: object) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        u = np.zeros_like(t)
        for t0, val in self.steps:
            u = np.where(t >= t0, val, u)
        return np.column_stack([u, np.zeros_like(u)])


def _quiet(**kw: object) -> FlightConfig:
    """No random forcing, no ascent-rate fluctuation: the balloon's deterministic response."""
    base: dict[str, object] = dict(
        pendulum_speed_rms_mps=0.0, ascent_rate_sigma_mps=0.0, spin_period_s=math.inf,
        prelaunch_tilt_sigma_rad=0.0, prelaunch_yaw_rad=0.0)
    base.update(kw)
    return FlightConfig(**base)  # type: ignore[arg-type]


def _e_folding_s(t: np.ndarray, u: np.ndarray, t_step: float, u0: float, u1: float) -> float:
    """Time from the step until the velocity has covered ``1 - 1/e`` of it (interpolated).

    The simulator's inputs are linear between the physics samples, so a step at sample
    ``t_step`` is a ramp over the interval before it, centred half a step earlier.
    """
    t_step = t_step - 0.5 * float(t[1] - t[0])
    target = u0 + (u1 - u0) * (1.0 - math.exp(-1.0))
    sel = t >= t_step
    ts, us = t[sel], u[sel]
    k = int(np.argmax(us >= target))
    f = (target - us[k - 1]) / (us[k] - us[k - 1])
    return float(ts[k - 1] + f * (ts[k] - ts[k - 1]) - t_step)


def test_default_is_linear_and_unchanged() -> None:
    cfg = _quiet(duration_s=60.0)
    assert cfg.balloon_drag == "linear"
    wind = _StepWind([(cfg.prelaunch_s + 30.0, 0.2)])
    m_def = simulate_motion(cfg, wind, np.random.default_rng(3))
    m_lin = simulate_motion(dataclasses.replace(cfg, balloon_drag="linear"), wind,
                            np.random.default_rng(3))
    np.testing.assert_array_equal(m_def.balloon_v_n, m_lin.balloon_v_n)
    # the linear balloon is the first-order lag of drag_tau_s: exp step response
    t_step = cfg.prelaunch_s + 30.0
    tau = _e_folding_s(m_def.t_s, m_def.balloon_v_n[:, 0], t_step, 0.0, 0.2)
    assert tau == pytest.approx(cfg.drag_tau_s, rel=2e-3)


def test_quadratic_ground_response_time_is_the_rig_closed_form() -> None:
    # small step (0.2 m/s against 5 m/s of ascent) 30 s after release, ~150 m up
    cfg = _quiet(duration_s=60.0, balloon_drag="quadratic", h0_m=0.0)
    t_step = cfg.prelaunch_s + 30.0
    m = simulate_motion(cfg, _StepWind([(t_step, 0.2)]), np.random.default_rng(3))
    tau = _e_folding_s(m.t_s, m.balloon_v_n[:, 0], t_step, 0.0, 0.2)
    assert tau == pytest.approx(balloon_drag_time_constant_s(), rel=0.01)
    # the ascent is the still-air terminal one of the rig: 5 m/s at the ground
    i = int(np.searchsorted(m.t_s, cfg.prelaunch_s + 20.0))
    assert m.balloon_v_n[i, 2] == pytest.approx(5.0, rel=0.01)
    assert np.all(np.abs(m.balloon_v_n[:, 0]) <= 0.2 + 1e-9)


def test_quadratic_terminal_ascent_and_tau_aloft() -> None:
    # still air up to 10 km: the terminal ascent there is V0 (rho0 / rho)^(1/6), and the
    # small-signal horizontal tau grows by the same factor (tau = m_eff / sqrt(F k))
    cfg = _quiet(duration_s=1900.0, balloon_drag="quadratic", h0_m=0.0, physics_dt_s=0.1)
    L = cfg.line_length_m
    probe = _StepWind([])
    m = simulate_motion(cfg, probe, np.random.default_rng(3))
    t = m.t_s
    w = m.balloon_v_n[:, 2]
    h = L + np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    k = int(np.argmax(h >= 10000.0))
    factor = (RHO_0M / RHO_10KM) ** (1.0 / 6.0)
    assert w[k] == pytest.approx(5.0 * factor, rel=3e-3)
    # a small wind step at the moment the balloon passes 10 km
    t_step = float(t[k])
    m2 = simulate_motion(cfg, _StepWind([(t_step, 0.2)]), np.random.default_rng(3))
    tau = _e_folding_s(m2.t_s, m2.balloon_v_n[:, 0], t_step, 0.0, 0.2)
    assert tau == pytest.approx(balloon_drag_time_constant_s() * factor, rel=0.01)
    assert tau > 1.15 * balloon_drag_time_constant_s()


def test_quadratic_drag_is_faster_for_a_large_relative_velocity() -> None:
    # quadratic drag: a 10 m/s step relaxes faster than the small-signal tau (|v_rel| is
    # sqrt(10^2 + 5^2) at first, not 5 m/s); the linear balloon's e-folding is the same
    cfg = _quiet(duration_s=60.0, balloon_drag="quadratic", h0_m=0.0)
    t_step = cfg.prelaunch_s + 30.0
    m = simulate_motion(cfg, _StepWind([(t_step, 10.0)]), np.random.default_rng(3))
    tau_big = _e_folding_s(m.t_s, m.balloon_v_n[:, 0], t_step, 0.0, 10.0)
    assert tau_big < 0.8 * balloon_drag_time_constant_s()


def test_bad_balloon_drag_rejected() -> None:
    with pytest.raises(FlightConfigError, match="balloon_drag"):
        FlightConfig(balloon_drag="cubic")  # type: ignore[arg-type]
