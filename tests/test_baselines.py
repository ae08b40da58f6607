"""Operational baselines: GNSS low-pass, theodolite and radar winds (estimators.baselines)."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from inswind.contract.telemetry import GnssFix, Tracking
from inswind.estimators.baselines import (
    theodolite_horizontal_distance_m,
    theodolite_radial_sigma_m,
)
from inswind.estimators.registry import make_estimators
from inswind.models import earth
from inswind.scenarios.simulate import simulate_scenario

SITE = (32.0, 118.8, 10.0)


def test_theodolite_distance_matches_the_ellipsoid_geometry() -> None:
    """A point 60 km north at 12 km: elevation from the exact WGS-84 tangent frame,
    inverted with the spherical closed form, gives its tangent-plane distance to 0.2 %."""
    lat0, lon0, h0 = math.radians(SITE[0]), math.radians(SITE[1]), SITE[2]
    lat = lat0 + 60e3 / 6.35e6
    p = np.asarray(earth.tangent_from_geodetic(lat, lon0, 12_000.0, lat0, lon0, h0))
    rho_true = float(np.hypot(p[0], p[1]))
    el = math.atan2(p[2], rho_true)
    rho = theodolite_horizontal_distance_m(el, 12_000.0 - h0)
    assert rho == pytest.approx(rho_true, rel=2e-3)
    # a flat Earth would be 2.5 % off here: the curvature term matters
    assert abs(12_000.0 / math.tan(el) - rho_true) / rho_true > 0.02


@pytest.mark.parametrize("el_deg", [5.0, 15.0, 45.0])
def test_theodolite_sigma_is_the_derivative_of_the_geometry(el_deg: float) -> None:
    el, z = math.radians(el_deg), 8000.0
    h = 1e-6
    d_el = (theodolite_horizontal_distance_m(el + h, z)
            - theodolite_horizontal_distance_m(el - h, z)) / (2 * h)
    d_z = (theodolite_horizontal_distance_m(el, z + 1.0)
           - theodolite_horizontal_distance_m(el, z - 1.0)) / 2.0
    s_el, s_z = math.radians(0.1), 10.0
    assert theodolite_radial_sigma_m(el, z, s_el, s_z) == pytest.approx(
        math.hypot(d_el * s_el, d_z * s_z), rel=1e-5)


def test_theodolite_error_grows_as_one_over_sin_squared() -> None:
    """[CIMO8] ch. 13: radial error z s_el / sin^2(el) (flat Earth; near the station the
    curvature term is negligible): 10 deg vs 40 deg is (sin 40 / sin 10)^2 = 13.7 x."""
    z, s_el = 1000.0, math.radians(0.1)
    lo = theodolite_radial_sigma_m(math.radians(10.0), z, s_el, 0.0)
    hi = theodolite_radial_sigma_m(math.radians(40.0), z, s_el, 0.0)
    assert lo == pytest.approx(z * s_el / math.sin(math.radians(10.0)) ** 2, rel=0.01)
    assert lo / hi == pytest.approx((math.sin(math.radians(40.0))
                                     / math.sin(math.radians(10.0))) ** 2, rel=0.02)


def _noise_free(fl):  # type: ignore[no-untyped-def]
    """The flight's frames with exact pressure, temperature, GNSS and tracking (truth)."""
    truth = {s.t_ns: s for s in fl.truth}
    lat0, lon0, h0 = (math.radians(SITE[0]), math.radians(SITE[1]), SITE[2])
    out = []
    for f in fl.frames:
        s = truth[f.t_ns]
        p = np.asarray(earth.tangent_from_geodetic(math.radians(s.lat_deg),
                                                   math.radians(s.lon_deg), s.h_m,
                                                   lat0, lon0, h0))
        rho = float(np.hypot(p[0], p[1]))
        el = math.degrees(math.atan2(p[2], rho))
        tr = None
        if s.launched and el > 0.0:
            tr = Tracking(az_deg=math.degrees(math.atan2(p[0], p[1])) % 360.0, el_deg=el,
                          sigma_angle_deg=0.01, range_m=float(np.linalg.norm(p)),
                          sigma_range_m=1.0)
        g = GnssFix(lat_deg=s.lat_deg, lon_deg=s.lon_deg, h_m=s.h_m, v_enu_mps=s.v_n_mps,
                    sigma_h_pos_m=0.1, sigma_v_pos_m=0.1, sigma_vel_mps=0.01, n_sats=9)
        out.append(msgspec.structs.replace(f, p_pa=s.p_pa, temp_k=s.temp_k, gnss=g,
                                           tracking=tr))
    return out


def test_noise_free_flight_recovers_the_truth() -> None:
    """A constant 10 m/s westerly without turbulence and exact measurements: every layer of
    every baseline within 0.15 m/s of the true layer-mean wind after the first layer (the
    release, where the sonde accelerates into the wind; the residual is the pendulum
    swing the 60 s / 120 s windows do not cancel exactly)."""
    fl = simulate_scenario("calm_short", 2)
    frames = _noise_free(fl)
    ests = make_estimators(["gnss_lowpass", "theodolite", "radar"], frames[0])
    for f in frames:
        for e in ests:
            e.push(f)
    for e in ests:
        prof = e.finish()
        layers = [lw for lw in prof.layers if lw.kind == "height"]
        assert len(layers) >= 8, e.name
        for lw in layers[1:]:
            assert lw.u_mps == pytest.approx(10.0, abs=0.15), (e.name, lw.index)
            assert lw.v_mps == pytest.approx(0.0, abs=0.15), (e.name, lw.index)


def _noise_part(name: str, speed: float, seed: int):  # type: ignore[no-untyped-def]
    """Layer winds of a flight minus those of the same flight measured exactly: the part
    of the error that the measurement noise makes, and the stated sigmas."""
    fl = simulate_scenario("table2_30mps_090", seed, duration_s=900.0, prelaunch_s=60.0,
                           mean_speed_mps=speed, tracking=True, radar=True)
    runs = []
    for frames in (fl.frames, _noise_free(fl)):
        (est,) = make_estimators([name], frames[0])
        for f in frames:
            est.push(f)
        runs.append({lw.index: lw for lw in est.finish().layers if lw.kind == "height"})
    noisy, exact = runs
    idx = sorted(set(noisy) & set(exact))[1:]  # layer 0: the release
    d = np.array([math.hypot(noisy[i].u_mps - exact[i].u_mps, noisy[i].v_mps - exact[i].v_mps)
                  for i in idx])
    sig = np.array([math.hypot(noisy[i].sigma_u_mps, noisy[i].sigma_v_mps) for i in idx])
    return d, sig


def test_theodolite_winds_blow_up_at_low_elevation_as_stated() -> None:
    """Same seed, 3 m/s (elevation ~60 deg) vs 30 m/s mean wind (elevation falling to
    ~10 deg): the noise-made layer errors of the low-elevation flight are several times
    larger, and there the stated sigma (the closed form, plus the layer's own
    representativeness floor, ~0.25 m/s, which dominates at high elevation) follows them:
    rms error / rms sigma within 0.3-2. The radar's range keeps its winds far better at
    low elevation."""
    e_hi, s_hi = _noise_part("theodolite", 3.0, 3)
    e_lo, s_lo = _noise_part("theodolite", 30.0, 3)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    assert rms(e_lo) > 3.0 * rms(e_hi)
    assert 0.3 < rms(e_lo) / rms(s_lo) < 2.0
    assert rms(s_lo) > rms(s_hi)
    e_radar, _ = _noise_part("radar", 30.0, 3)
    assert rms(e_radar) < 0.5 * rms(e_lo)


def test_swing_mean_variance_is_the_pendulum_velocity_autocorrelation_integral() -> None:
    """``G(T)`` (closed form via the swing's displacement) against the direct double
    integral ``(2 / T) int_0^T (1 - tau / T) R_v(tau) dtau`` of the velocity
    autocorrelation of a white-forced damped oscillator, ``R_v = (s^2 / 2)
    exp(-zeta omega0 tau) (cos(omega_d tau) - zeta / sqrt(1 - zeta^2) sin(omega_d tau))``
    (the oscillator's stationary response, derived independently), for 30 m, 1.5 m/s,
    zeta 0.05; ``G(0) = s^2 / 2``, and beyond a few periods the layer builder's
    ``s^2 / (omega0 T)^2``."""
    from inswind.estimators.baselines import swing_mean_variance
    from inswind.estimators.layers import SondeAirModel

    m = SondeAirModel(line_length_m=30.0, swing_speed_rms_mps=1.5, swing_damping_ratio=0.05)
    w0 = math.sqrt(9.80665 / 30.0)
    z = 0.05
    wd = w0 * math.sqrt(1 - z * z)
    for T in (3.0, 5.5, 11.0, 20.0, 60.0):
        tau = np.linspace(0.0, T, 200_001)
        rv = 1.125 * np.exp(-z * w0 * tau) * (np.cos(wd * tau)
                                              - z / math.sqrt(1 - z * z) * np.sin(wd * tau))
        f = (1.0 - tau / T) * rv
        direct = 2.0 / T * float(np.sum(0.5 * (f[1:] + f[:-1])) * (tau[1] - tau[0]))
        assert swing_mean_variance(m, T) == pytest.approx(direct, rel=1e-4, abs=1e-7)
    assert swing_mean_variance(m, 0.0) == pytest.approx(1.125)
    assert swing_mean_variance(m, 600.0) == pytest.approx(1.5**2 / (w0 * 600.0) ** 2,
                                                          rel=0.01)


def _lowpass_points(t_s: np.ndarray, z_m: np.ndarray, s_vel: float):  # type: ignore[no-untyped-def]
    from inswind.estimators.baselines import _Pt

    return [_Pt(int(round(t * 1e9)), float(z), 50000.0, np.array([-20.0, 0.0]),
                np.full(2, s_vel**2)) for t, z in zip(t_s, z_m, strict=True)]


def test_gnss_lowpass_sigma_of_a_full_and_a_one_sided_window() -> None:
    """A full centred 60 s window (61 fixes, 0.1 m/s each, 5 m/s ascent, 3 km above the
    launch): ``0.1^2 / 61 + 0.15^2`` exactly (no excess swing, the fixes centred on the
    sample). A window cut by an outage to the 21 fixes 10-30 s after the sample: their
    noise ``0.01 / 21``, the swing a 21 s span leaves beyond a 60 s one, and the wind
    change between the sample's height and the fixes' mean height, 100 m higher, at the
    sonde-air model's shear rms (0.015 s^-1) above the boundary layer."""
    from inswind.estimators.baselines import GnssLowpassEstimator, _Pt, swing_mean_variance
    from inswind.estimators.layers import LayerBuilder

    est = GnssLowpassEstimator()
    est._layers = LayerBuilder(est.name, est.cfg.layer, 0.0)  # launched from z = 0
    sa = est.cfg.layer.sonde_air
    assert sa is not None
    z_c = 3000.0
    c = _Pt(0, z_c, 50000.0)
    t = np.arange(-30.0, 31.0)
    mean, var = est._estimate(c, _lowpass_points(t, z_c + 5.0 * t, 0.1))
    assert mean == pytest.approx([-20.0, 0.0])
    assert var == pytest.approx(np.full(2, 0.01 / 61 + 0.15**2), rel=1e-9)
    t = np.arange(10.0, 31.0)
    _, var = est._estimate(c, _lowpass_points(t, z_c + 5.0 * t, 0.1))
    swing = swing_mean_variance(sa, 21.0) - swing_mean_variance(sa, 60.0)
    assert swing > 0.0
    expect = 0.01 / 21 + 0.15**2 + swing + (0.015 * 100.0) ** 2
    assert var == pytest.approx(np.full(2, expect), rel=1e-9)
    # the shortened window's sigma is several times the full window's
    assert math.sqrt(var[0]) > 5.0 * math.sqrt(0.01 / 61 + 0.15**2)


def test_gnss_lowpass_layer_covariance_is_the_correlation_free_bound() -> None:
    """Layer variance per component ``(mean sigma_k)^2``: for samples of sigma 0.2 and
    1.0 m/s, 0.36, between the fully correlated mean's (the bound) and the builder's
    default mean of squares (0.52); samples outside the layer's span do not count."""
    from inswind.estimators.baselines import GnssLowpassEstimator

    est = GnssLowpassEstimator()
    for i, (a, b) in enumerate([(0.2, 0.3), (1.0, 0.3), (9.0, 9.0)]):
        est._sigmas.append((i * 1_000_000_000, a, b))
    P = est._layer_covariance(0, 1_000_000_000)
    assert P == pytest.approx(np.diag([0.6**2, 0.3**2]))
    assert 0.6**2 < (0.2**2 + 1.0**2) / 2
    assert np.isnan(est._layer_covariance(5_000_000_000, 6_000_000_000)).all()
