"""The truth's specific force and inertial rate reproduce the truth trajectory (the key test).

An independent strapdown mechanization, written here in plain Python floats (it shares no
code with the simulator, only the WGS-84 constants, which define the navigation equation),
integrates the noise-free ``f_b`` and ``omega_ib_b`` of a simulated flight at 100 Hz in the
local-level ENU frame with the full [Ye] eq. (2):

    dv_n/dt  = C_nb f_b - (2 omega_ie_n + omega_en_n) x v_n + g_n(lat, h)   (normal gravity)
    dq_nb/dt = 0.5 q_nb (x) [0, omega_ib_b] - 0.5 [0, omega_in_n] (x) q_nb
    dlat/dt = v_N/(R_M + h),  dlon/dt = v_E/((R_N + h) cos lat),  dh/dt = v_U

with classical RK4 over steps of two samples (0.02 s; the middle sample is the midpoint),
starting from the truth at t = 0, over the whole flight (180 s static + 3600 s ascent,
with swing, spin and wind shear), with the vertical channel *free* (no height aiding).

Error budget (measured, seed 7; max over the interval):

    ===========================  ================  ============
    quantity                     to release+600 s  whole flight
    ===========================  ================  ============
    horizontal velocity          4.7e-6 m/s        6.2e-6 m/s
    vertical velocity (free)     2.7e-7 m/s        4.6e-5 m/s
    horizontal position          1.4e-3 m          3.5e-3 m
    height (free channel)        5.7e-5 m          2.6e-2 m
    attitude                     3.2e-10 rad       1.7e-9 rad
    ===========================  ================  ============

RK4's local error is O(h^5) in the 0.02 s step and dominates; the truth's own trapezoid
quadrature of latitude/longitude adds < 0.1 mm. The free vertical channel amplifies
whatever error it gets by ~cosh(t / 570 s) (sqrt(R/2g)), which is why the height error
grows ~500-fold from minute 10 to the end; the vertical tolerances are looser for that
reason. The asserted tolerances leave a margin of 3-90 and are still 100-5000 times
tighter than the accuracy asked of the truth (0.05 m/s, 50 m, 1e-4 rad over the hour).
A sensitivity check shows the test has teeth: dropping the Earth rate from the
mechanization moves the answer by orders of magnitude more than the tolerance.

The flight model's options that break the rigid-sonde assumption (the sonde's axis a fixed
4 deg off its line; a flexible two-segment line with a 20 g knot; both) are held to the
same ten-minute tolerances on 600 s flights, plus their geometry: the body axis at the
configured angle to its segment, the segment lengths, the kink between the sonde's segment
and the direction to the balloon.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from inswind.models import earth
from inswind.models.balloon import FlightConfig, Trajectory, simulate_flight

# --- WGS-84 (NIMA TR8350.2 Tables 3.1, 3.4; Somigliana eq. 4-1, height series eq. 4-3) -----
A_M = 6378137.0
F_ = 1.0 / 298.257223563
E2 = F_ * (2.0 - F_)
B_M = A_M * (1.0 - F_)
GM = 3.986004418e14
OMEGA = 7.292115e-5
GAMMA_E = 9.7803253359
K_SOM = 0.00193185265241
M_RATIO = OMEGA**2 * A_M**2 * B_M / GM


def gravity(lat: float, h: float) -> float:
    s2 = math.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + K_SOM * s2) / math.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A_M * (1.0 + F_ + M_RATIO - 2.0 * F_ * s2) * h
                 + 3.0 * h * h / A_M**2)


def mechanize(f_b: np.ndarray, w_ib: np.ndarray, dt: float, q: list[float], v: np.ndarray,
              lat: float, lon: float, h: float, earth_rate: float = 1.0) -> np.ndarray:
    """RK4 ENU strapdown; returns the state [q0..q3, vE, vN, vU, lat, lon, h] every 2 samples.

    ``q`` is the scalar-first quaternion of C_nb. ``earth_rate`` scales the Earth rate
    (1 = correct; 0 for the sensitivity check).
    """
    sin, cos, sqrt = math.sin, math.cos, math.sqrt
    om = OMEGA * earth_rate
    c2a = 2.0 / A_M
    c3a = 3.0 / A_M**2

    def rhs(q0: float, q1: float, q2: float, q3: float, vE: float, vN: float, vU: float,
            lat: float, h: float, fx: float, fy: float, fz: float, wx: float, wy: float,
            wz: float) -> tuple[float, ...]:
        sl = sin(lat)
        cl = cos(lat)
        s2 = sl * sl
        den = 1.0 - E2 * s2
        sq = sqrt(den)
        RNh = A_M / sq + h
        RMh = A_M * (1.0 - E2) / (den * sq) + h
        g = GAMMA_E * (1.0 + K_SOM * s2) / sq * (
            1.0 - c2a * (1.0 + F_ + M_RATIO - 2.0 * F_ * s2) * h + c3a * h * h)
        wie_y = om * cl
        wie_z = om * sl
        wen_x = -vN / RMh
        wen_y = vE / RNh
        wen_z = vE * sl / (cl * RNh)
        n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
        xy, xz, yz = q1 * q2, q1 * q3, q2 * q3
        wxq, wyq, wzq = q0 * q1, q0 * q2, q0 * q3
        fE = ((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * fx + 2.0 * (xy - wzq) * fy
              + 2.0 * (xz + wyq) * fz) / n2
        fN = (2.0 * (xy + wzq) * fx + (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * fy
              + 2.0 * (yz - wxq) * fz) / n2
        fU = (2.0 * (xz - wyq) * fx + 2.0 * (yz + wxq) * fy
              + (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * fz) / n2
        ox, oy, oz = wen_x, 2.0 * wie_y + wen_y, 2.0 * wie_z + wen_z
        dvE = fE - (oy * vU - oz * vN)
        dvN = fN - (oz * vE - ox * vU)
        dvU = fU - (ox * vN - oy * vE) - g
        ix, iy, iz = wen_x, wie_y + wen_y, wie_z + wen_z
        dq0 = 0.5 * ((-q1 * wx - q2 * wy - q3 * wz) - (-ix * q1 - iy * q2 - iz * q3))
        dq1 = 0.5 * ((q0 * wx + q2 * wz - q3 * wy) - (ix * q0 + iy * q3 - iz * q2))
        dq2 = 0.5 * ((q0 * wy + q3 * wx - q1 * wz) - (iy * q0 + iz * q1 - ix * q3))
        dq3 = 0.5 * ((q0 * wz + q1 * wy - q2 * wx) - (iz * q0 + ix * q2 - iy * q1))
        return (dq0, dq1, dq2, dq3, dvE, dvN, dvU, vN / RMh, vE / (RNh * cl), vU)

    fl = f_b.tolist()
    wl = w_ib.tolist()
    H = 2.0 * dt
    Hh = dt
    H6 = H / 6.0
    y = [q[0], q[1], q[2], q[3], float(v[0]), float(v[1]), float(v[2]), lat, lon, h]
    out = [list(y)]
    for i in range(0, len(fl) - 2, 2):
        fa, fm, fb = fl[i], fl[i + 1], fl[i + 2]
        wa, wm, wb = wl[i], wl[i + 1], wl[i + 2]
        y0, y1, y2, y3, y4, y5, y6, y7, _y8, y9 = y
        k1 = rhs(y0, y1, y2, y3, y4, y5, y6, y7, y9, *fa, *wa)
        k2 = rhs(y0 + Hh * k1[0], y1 + Hh * k1[1], y2 + Hh * k1[2], y3 + Hh * k1[3],
                 y4 + Hh * k1[4], y5 + Hh * k1[5], y6 + Hh * k1[6], y7 + Hh * k1[7],
                 y9 + Hh * k1[9], *fm, *wm)
        k3 = rhs(y0 + Hh * k2[0], y1 + Hh * k2[1], y2 + Hh * k2[2], y3 + Hh * k2[3],
                 y4 + Hh * k2[4], y5 + Hh * k2[5], y6 + Hh * k2[6], y7 + Hh * k2[7],
                 y9 + Hh * k2[9], *fm, *wm)
        k4 = rhs(y0 + H * k3[0], y1 + H * k3[1], y2 + H * k3[2], y3 + H * k3[3],
                 y4 + H * k3[4], y5 + H * k3[5], y6 + H * k3[6], y7 + H * k3[7],
                 y9 + H * k3[9], *fb, *wb)
        y = [yj + H6 * (a + 2.0 * b + 2.0 * c + d) for yj, a, b, c, d in zip(y, k1, k2, k3, k4,
                                                                           strict=True)]
        nq = 1.0 / sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3])
        y[0] *= nq
        y[1] *= nq
        y[2] *= nq
        y[3] *= nq
        out.append(y)
    return np.array(out)


class ShearWind:
    """Smooth sheared wind (m/s) in height: exercises the balloon lag and the swing."""

    description = "test shear"

    def uv_mps(self, h_m: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        h = np.asarray(h_m, dtype=float)
        return np.stack([5.0 + 0.002 * h + 3.0 * np.sin(h / 900.0),
                         -2.0 + 2.0 * np.cos(h / 1300.0)], axis=-1)


def errors(tr: Trajectory, Y: np.ndarray) -> dict[str, np.ndarray]:
    idx = np.arange(0, tr.n_samples, 2)[: len(Y)]
    lat, h = tr.lat_rad[idx], tr.h_m[idx]
    R_M, R_N = earth.radii_of_curvature(lat)
    q_est = Rotation.from_quat(Y[:, [1, 2, 3, 0]])
    att = (Rotation.from_matrix(tr.C_nb[idx]).inv() * q_est).magnitude()
    return {
        "t": tr.t_s[idx],
        "v": np.abs(Y[:, 4:7] - tr.v_n[idx]).max(axis=1),
        "vh": np.hypot(Y[:, 4] - tr.v_n[idx, 0], Y[:, 5] - tr.v_n[idx, 1]),
        "vu": np.abs(Y[:, 6] - tr.v_n[idx, 2]),
        "horiz": np.hypot((Y[:, 7] - lat) * (R_M + h),
                          (Y[:, 8] - tr.lon_rad[idx]) * (R_N + h) * np.cos(lat)),
        "vert": np.abs(Y[:, 9] - h),
        "att": att,
    }


def start_state(tr: Trajectory) -> tuple[list[float], np.ndarray, float, float, float]:
    qx = Rotation.from_matrix(tr.C_nb[0]).as_quat()  # scalar last
    return [qx[3], qx[0], qx[1], qx[2]], tr.v_n[0], tr.lat_rad[0], tr.lon_rad[0], tr.h_m[0]


@pytest.fixture(scope="module")
def flight() -> Trajectory:
    cfg = FlightConfig()  # 180 s static + 3600 s ascent at 100 Hz, 30 m line, 20 s spin
    return simulate_flight(cfg, ShearWind(), np.random.default_rng(7))


@pytest.fixture(scope="module")
def hour(flight: Trajectory) -> dict[str, np.ndarray]:
    Y = mechanize(flight.f_b, flight.omega_ib_b, flight.dt_s, *start_state(flight))
    return errors(flight, Y)


def test_mechanization_gravity_matches_earth_model() -> None:
    """The test's own normal gravity is the project's (same navigation equation)."""
    for lat, h in [(0.0, 0.0), (0.91, 150.0), (-0.4, 18000.0), (1.3, 31000.0)]:
        assert gravity(lat, h) == pytest.approx(float(earth.normal_gravity(lat, h)), abs=1e-12)


def test_flight_has_swing_spin_and_shear(flight: Trajectory) -> None:
    """The trajectory under test really moves: swing, spin and ascent are all present."""
    il = flight.i_launch
    swing = flight.v_n[il:, :2] - flight.balloon_v_n[il:, :2]
    assert np.sqrt(np.mean(np.sum(swing**2, axis=1))) > 1.0
    assert np.mean(flight.euler_rates[il + 1000:, 0]) == pytest.approx(2 * np.pi / 20, rel=0.15)
    assert flight.h_m[-1] - flight.h_m[0] > 15000.0
    assert np.degrees(np.arccos(flight.line_n[il:, 2])).max() > 5.0


def test_ten_minutes_of_ascent(flight: Trajectory, hour: dict[str, np.ndarray]) -> None:
    seg = hour["t"] <= flight.t_launch_s + 600.0
    assert hour["v"][seg].max() < 2e-5
    assert hour["horiz"][seg].max() < 5e-3
    assert hour["vert"][seg].max() < 5e-3
    assert hour["att"][seg].max() < 1e-8


@pytest.mark.slow
def test_whole_flight(hour: dict[str, np.ndarray]) -> None:
    """Whole hour (plus pre-launch), free vertical channel."""
    assert hour["vh"].max() < 1e-4
    assert hour["vu"].max() < 5e-4
    assert hour["horiz"].max() < 0.05
    assert hour["vert"].max() < 0.3
    assert hour["att"].max() < 1e-7


def test_prelaunch_is_reproduced_exactly(flight: Trajectory, hour: dict[str, np.ndarray]) -> None:
    pre = hour["t"] < flight.t_launch_s
    assert hour["v"][pre].max() < 1e-12
    assert hour["att"][pre].max() < 1e-12


def test_sensitivity_earth_rate_matters(flight: Trajectory) -> None:
    """Without the Earth-rate terms the same data give a grossly different answer."""
    n = int(round((flight.t_launch_s + 600.0) / flight.dt_s)) + 1
    Y = mechanize(flight.f_b[:n], flight.omega_ib_b[:n], flight.dt_s, *start_state(flight),
                  earth_rate=0.0)
    e = errors(flight, Y)
    assert e["v"].max() > 1e-2  # 500x the tolerance of the correct mechanization
    assert e["att"].max() > 1e-3


def fd4(x: np.ndarray, dt: float) -> np.ndarray:
    """Fourth-order central difference (error dt^4/30 x^(5)), samples 2..N-3."""
    return (x[:-4] - 8.0 * x[1:-3] + 8.0 * x[3:-1] - x[4:]) / (12.0 * dt)


def test_navigation_equation_pointwise(flight: Trajectory) -> None:
    """eq. (2) holds sample by sample, and the derivatives match finite differences."""
    check_pointwise(flight)


def check_pointwise(flight: Trajectory) -> None:
    """The navigation equation and the finite differences of the truth, sample by sample."""
    dt = flight.dt_s
    f_n = np.einsum("nij,nj->ni", flight.C_nb, flight.f_b)
    a = earth.nav_acceleration_n(flight.lat_rad, flight.h_m, flight.v_n, f_n)
    np.testing.assert_allclose(a, flight.a_n, rtol=0, atol=1e-12)
    s = slice(2, -2)
    # a_n is the derivative of v_n (measured 2e-5: the difference formula sees the jumps
    # of the quintic splines' 5th derivative at the 20 Hz knots); dh/dt = v_U (2e-8:
    # exact antiderivative); dlat/dt, dlon/dt (2e-5 m/s: the truth's trapezoid quadrature
    # of latitude/longitude, whose position error is only dt^2/12 |a| ~ 3e-5 m)
    np.testing.assert_allclose(fd4(flight.v_n, dt), flight.a_n[s], rtol=0, atol=1e-4)
    np.testing.assert_allclose(fd4(flight.h_m, dt), flight.v_n[s, 2], rtol=0, atol=1e-6)
    R_M, R_N = earth.radii_of_curvature(flight.lat_rad)
    lat, h = flight.lat_rad[s], flight.h_m[s]
    np.testing.assert_allclose(fd4(flight.lat_rad, dt) * (R_M[s] + h), flight.v_n[s, 1],
                               rtol=0, atol=1e-4)
    np.testing.assert_allclose(fd4(flight.lon_rad, dt) * (R_N[s] + h) * np.cos(lat),
                               flight.v_n[s, 0], rtol=0, atol=1e-4)
    # omega_nb_b from the attitude's finite difference: C^T dC/dt = skew(omega_nb_b)
    C = flight.C_nb
    dC = np.einsum("nji,njk->nik", C[s], fd4(C, dt))
    w_fd = np.stack([dC[:, 2, 1], dC[:, 0, 2], dC[:, 1, 0]], axis=1)
    w_in_n = earth.omega_ie_n(flight.lat_rad) + earth.omega_en_n(flight.lat_rad, flight.h_m,
                                                                  flight.v_n)
    w_nb = flight.omega_ib_b - np.einsum("nji,nj->ni", C, w_in_n)
    np.testing.assert_allclose(w_fd, w_nb[s], rtol=0, atol=1e-6)  # measured 2e-8


def test_body_z_along_line(flight: Trajectory) -> None:
    np.testing.assert_allclose(flight.C_nb[:, :, 2], flight.line_n, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(flight.offset_n, axis=1), 30.0, rtol=1e-12)


# --- the flight model's options: sonde axis off the line, flexible line, quadratic balloon --
TILT_RAD = math.radians(4.0)
VARIANTS: dict[str, dict[str, Any]] = {
    "axis_tilt": dict(sonde_axis_tilt_rad=TILT_RAD, sonde_axis_tilt_azimuth_rad=0.7),
    "flexible": dict(knot_mass_kg=0.02, knot_fraction=0.5),
    "flexible_tilt": dict(knot_mass_kg=0.02, knot_fraction=0.4, sonde_axis_tilt_rad=TILT_RAD,
                          sonde_axis_tilt_azimuth_rad=-2.0),
    "quadratic": dict(balloon_drag="quadratic"),
    "quadratic_flexible": dict(knot_mass_kg=0.02, knot_fraction=0.5, balloon_drag="quadratic"),
}


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def variant(request: pytest.FixtureRequest) -> tuple[str, Trajectory]:
    cfg = FlightConfig(prelaunch_s=20.0, duration_s=600.0, **VARIANTS[request.param])
    return request.param, simulate_flight(cfg, ShearWind(), np.random.default_rng(8))


def test_variant_mechanization(variant: tuple[str, Trajectory]) -> None:
    """The independent RK4 mechanization reproduces the off-axis / flexible-line truth."""
    _, tr = variant
    e = errors(tr, mechanize(tr.f_b, tr.omega_ib_b, tr.dt_s, *start_state(tr)))
    assert e["v"].max() < 2e-5
    assert e["horiz"].max() < 5e-3
    assert e["vert"].max() < 5e-3
    assert e["att"].max() < 1e-8


def test_variant_pointwise(variant: tuple[str, Trajectory]) -> None:
    check_pointwise(variant[1])


def test_variant_geometry(variant: tuple[str, Trajectory]) -> None:
    """Body axis at the fixed angle to its segment; segment lengths exact; the kink."""
    name, tr = variant
    cfg = FlightConfig(**VARIANTS[name])
    cos_axis = np.sum(tr.C_nb[:, :, 2] * tr.segment_n, axis=1)
    expected = math.cos(cfg.sonde_axis_tilt_rad)
    np.testing.assert_allclose(cos_axis, expected, rtol=0, atol=1e-12)
    if cfg.sonde_axis_tilt_rad > 0.0:
        # the segment seen from the body is the fixed direction of the configured azimuth
        u_b = np.einsum("nji,nj->ni", tr.C_nb, tr.segment_n)
        a = cfg.sonde_axis_tilt_azimuth_rad
        d = cfg.sonde_axis_tilt_rad
        np.testing.assert_allclose(
            u_b, np.tile([math.sin(d) * math.cos(a), math.sin(d) * math.sin(a), math.cos(d)],
                         (len(u_b), 1)), rtol=0, atol=1e-12)
    top = tr.segment_top_offset_n
    lower = tr.offset_n - top
    if cfg.knot_mass_kg > 0.0:
        L1 = cfg.knot_fraction * cfg.line_length_m
        np.testing.assert_allclose(np.linalg.norm(top, axis=1), L1, rtol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(lower, axis=1), cfg.line_length_m - L1,
                                   rtol=1e-12)
        np.testing.assert_allclose(-lower / np.linalg.norm(lower, axis=1)[:, None],
                                   tr.segment_n, rtol=0, atol=1e-12)
        # the line bends: the sonde's segment is not the sonde-to-balloon direction
        kink = np.degrees(np.arccos(np.clip(np.sum(tr.segment_n * tr.line_n, axis=1), -1, 1)))
        assert kink[tr.i_launch + 1000:].max() > 0.3
        assert np.linalg.norm(tr.offset_n, axis=1).min() < cfg.line_length_m
    else:
        np.testing.assert_allclose(top, 0.0, atol=0.0)
        np.testing.assert_allclose(tr.segment_n, tr.line_n, rtol=0, atol=1e-12)
