"""Layer and level winds: closed-form cases (constant wind, linear shear, isothermal slab)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from inswind.estimators.layers import (
    WMO_STANDARD_LEVELS_PA,
    LayerBuilder,
    LayerConfig,
    quality_from_sigmas,
    speed_direction_sigmas,
    wind_speed_direction,
)

NS = 1_000_000_000


def _ascent(builder: LayerBuilder, z0: float, rate: float, dt: float, t_end: float,
            wind, cov, p_of_z=None):
    """Feed samples z = z0 + rate*t every dt; return every completed layer in order."""
    out = []
    n = int(round(t_end / dt))
    for i in range(n + 1):
        t = i * dt
        z = z0 + rate * t
        p = p_of_z(z) if p_of_z else 100000.0 * math.exp(-(z - z0) / 8000.0)
        u, v = wind(z) if callable(wind) else wind
        out += builder.add(int(round(t * NS)), z, p, u, v, cov)
    return out


def test_direction_convention():
    # meteorological from-direction, clockwise from north
    assert wind_speed_direction(-30.0, 0.0) == pytest.approx((30.0, 90.0))
    assert wind_speed_direction(0.0, -10.0) == pytest.approx((10.0, 0.0))
    assert wind_speed_direction(10.0, 0.0) == pytest.approx((10.0, 270.0))
    assert wind_speed_direction(0.0, 10.0) == pytest.approx((10.0, 180.0))
    # towards east-south: from the north-west, 360 - atan(5/3)
    s, d = wind_speed_direction(5.0, -3.0)
    assert s == pytest.approx(math.sqrt(34.0))
    assert d == pytest.approx(360.0 - 59.03624346792648)
    assert wind_speed_direction(0.0, 0.0) == (0.0, 0.0)


def test_speed_direction_sigmas_hand_computed():
    # u=3, v=4, s=5: J_s=[0.6,0.8], J_d=[4,-3]/25
    P = np.diag([1.0, 4.0])
    ss, sd = speed_direction_sigmas(3.0, 4.0, P)
    assert ss == pytest.approx(math.sqrt(2.92))  # 0.36*1 + 0.64*4
    assert sd == pytest.approx(math.degrees(math.sqrt(52.0 / 625.0)))  # 16.527 deg
    P = np.array([[1.0, 0.5], [0.5, 4.0]])
    ss, sd = speed_direction_sigmas(3.0, 4.0, P)
    assert ss == pytest.approx(math.sqrt(3.40))  # + 2*0.6*0.8*0.5
    assert sd == pytest.approx(math.degrees(math.sqrt(40.0 / 625.0)))  # 14.4946 deg
    # huge uncertainty: direction capped at 180
    assert speed_direction_sigmas(0.5, 0.0, np.eye(2) * 100.0)[1] == 180.0
    # calm: largest eigenvalue, 180 deg
    assert speed_direction_sigmas(0.0, 0.0, np.diag([4.0, 9.0])) == pytest.approx((3.0, 180.0))


def test_quality_flags():
    cfg = LayerConfig()
    assert quality_from_sigmas(0.5, 1.0, cfg) == "good"
    assert quality_from_sigmas(0.5, 1.01, cfg) == "uncertain"
    assert quality_from_sigmas(3.0, 0.1, cfg) == "uncertain"
    assert quality_from_sigmas(3.01, 0.1, cfg) == "unusable"
    assert quality_from_sigmas(None, None, cfg) == "uncertain"
    assert quality_from_sigmas(math.inf, 0.1, cfg) == "unusable"


def test_constant_wind_layers_boundaries_counts_and_times():
    z0 = 100.0
    b = LayerBuilder("test", LayerConfig(thickness_m=300.0, sonde_air=None), z_launch_m=z0)
    cov = np.diag([0.25, 0.64])
    # 5 m/s at 10 Hz: 0.5 m per sample, 600 samples per 300 m layer; 0..1500 s -> 7500 m
    done = _ascent(b, z0, 5.0, 0.1, 1500.0, (5.0, -3.0), cov)
    heights = [lw for lw in done if lw.kind == "height"]
    assert len(heights) == 25  # 7500 m / 300 m; layer 24 completes at z = 7600 (the last sample)
    for k, lw in enumerate(heights):
        assert lw.index == k
        assert lw.estimator == "test"
        assert lw.z_bottom_m == pytest.approx(z0 + 300.0 * k)
        assert lw.z_top_m == pytest.approx(z0 + 300.0 * (k + 1))
        assert lw.n_samples == 600
        assert lw.t_start_ns == 60 * k * NS
        assert lw.t_end_ns == round((60 * (k + 1) - 0.1) * NS)
        assert lw.u_mps == pytest.approx(5.0, abs=1e-12)
        assert lw.v_mps == pytest.approx(-3.0, abs=1e-12)
        assert lw.speed_mps == pytest.approx(math.sqrt(34.0))
        assert lw.dir_deg == pytest.approx(300.96375653207)
        # default layer covariance: the average of the (equal) sample covariances
        assert lw.sigma_u_mps == pytest.approx(0.5)
        assert lw.sigma_v_mps == pytest.approx(0.8)
        assert lw.quality == "good"
        # boundary pressures of the exponential profile p = 1e5 exp(-(z - z0)/8000)
        assert lw.p_bottom_pa == pytest.approx(1e5 * math.exp(-300.0 * k / 8000.0), rel=1e-9)
        assert lw.p_top_pa == pytest.approx(1e5 * math.exp(-300.0 * (k + 1) / 8000.0), rel=1e-9)
    assert b.layers == heights
    rest = b.flush()
    assert [lw.kind for lw in rest if lw.kind == "height"] == ["height"]
    assert rest[0].index == 25 and rest[0].n_samples == 1  # only the sample at z = 7600
    assert b.flush() == []


def test_sample_covariance_is_averaged_not_shrunk():
    b = LayerBuilder("test", LayerConfig(thickness_m=100.0, sonde_air=None), z_launch_m=0.0)
    out = []
    # 4 samples in layer 0 with variances 1, 2, 3, 4 -> mean 2.5 (not 2.5/4)
    for i, var in enumerate([1.0, 2.0, 3.0, 4.0]):
        out += b.add(i * NS, 20.0 * i, 1e5, 1.0, 0.0, np.eye(2) * var)
    out += b.add(4 * NS, 101.0, 1e5, 1.0, 0.0, np.eye(2))
    (lw,) = out
    assert lw.n_samples == 4
    assert lw.sigma_u_mps == pytest.approx(math.sqrt(2.5))
    assert lw.quality == "uncertain"


def test_missing_covariance_gives_no_sigma():
    b = LayerBuilder("test", LayerConfig(thickness_m=100.0, sonde_air=None), z_launch_m=0.0)
    b.add(0, 10.0, 1e5, 1.0, 2.0, np.eye(2))
    b.add(NS, 50.0, 1e5, 1.0, 2.0, None)
    (lw,) = b.add(2 * NS, 150.0, 1e5, 1.0, 2.0, None)
    assert lw.sigma_u_mps is None and lw.sigma_dir_deg is None
    assert lw.quality == "uncertain"


def test_layer_covariance_callback_replaces_default():
    calls = []

    def joint(t0, t1):
        calls.append((t0, t1))
        return np.diag([16.0, 1.0])

    b = LayerBuilder("test", LayerConfig(thickness_m=100.0, sonde_air=None), z_launch_m=0.0,
                     layer_covariance=joint)
    out = []
    for i in range(12):
        out += b.add(i * NS, 10.0 * i, 1e5, 0.0, 10.0, np.eye(2) * 1e-4)
    (lw,) = [x for x in out if x.kind == "height"]
    assert calls[0] == (0, 9 * NS)
    assert lw.sigma_u_mps == pytest.approx(4.0)
    assert lw.sigma_v_mps == pytest.approx(1.0)
    assert lw.quality == "unusable"
    # u = 0, v = 10: J_s = [0, 1] -> 1; J_d = [10, 0]/100 -> 0.1*4 = 0.4 rad
    assert lw.sigma_speed_mps == pytest.approx(1.0)
    assert lw.sigma_dir_deg == pytest.approx(math.degrees(0.4))


def test_dips_are_kept_descent_dropped_and_empty_layers_skipped():
    b = LayerBuilder("test", LayerConfig(thickness_m=100.0, descent_tolerance_m=50.0,
                                         sonde_air=None), z_launch_m=0.0)
    zs = [10, 50, 95, 90, 99, 120, 110, 350, 360, 200, 380]  # 200 is 160 below 360: dropped
    out = []
    for i, z in enumerate(zs):
        out += b.add(i * NS, float(z), 1e5 * math.exp(-z / 8000.0), float(i), 0.0, np.eye(2))
    out = [lw for lw in out if lw.kind == "height"]
    assert [lw.index for lw in out] == [0, 1]  # layer 2 had no sample: not emitted
    assert out[0].n_samples == 5  # 10, 50, 95, 90, 99
    assert out[0].u_mps == pytest.approx((0 + 1 + 2 + 3 + 4) / 5)
    assert out[1].n_samples == 2  # 120 and the dip to 110
    assert b.n_dropped == 1
    (last,) = [lw for lw in b.flush() if lw.kind == "height"]
    assert last.index == 3 and last.n_samples == 3  # 350, 360, 380


def test_pressure_levels_isothermal_slab_linear_shear():
    # isothermal atmosphere p = p0 exp(-z/H); a level p_L sits at z_L = H ln(p0/p_L)
    p0, H = 95000.0, 7500.0
    cfg = LayerConfig(level_half_thickness_m=150.0, sonde_air=None)
    b = LayerBuilder("test", cfg, z_launch_m=0.0)
    # u linear in z: the symmetric window mean is u(z_L) exactly (up to sampling)
    done = _ascent(b, 0.0, 5.0, 0.1, 4000.0, lambda z: (0.01 * z, -2.0), np.eye(2) * 0.01,
                   p_of_z=lambda z: p0 * math.exp(-z / H))
    levels = [lw for lw in done if lw.kind == "pressure"]
    z_top = 5.0 * 4000.0
    expect = [(i, p) for i, p in enumerate(WMO_STANDARD_LEVELS_PA)
              if p < p0 and H * math.log(p0 / p) + 150.0 < z_top]
    assert [lw.index for lw in levels] == [i for i, _ in expect]
    assert expect[0][1] == 92500.0  # 1000 hPa lies below the station: skipped
    for lw, (_, p_level) in zip(levels, expect, strict=True):
        z_level = H * math.log(p0 / p_level)
        assert lw.p_level_pa == p_level
        assert lw.z_bottom_m == pytest.approx(z_level - 150.0, abs=1e-3)
        assert lw.z_top_m == pytest.approx(z_level + 150.0, abs=1e-3)
        assert lw.u_mps == pytest.approx(0.01 * z_level, abs=0.01)
        assert lw.v_mps == pytest.approx(-2.0)
        assert lw.n_samples in (600, 601)
        assert lw.p_bottom_pa > p_level > lw.p_top_pa
    assert b.levels == levels
    # the next level is open at the end: flushed with the samples seen so far
    open_levels = [lw for lw in b.flush() if lw.kind == "pressure"]
    assert all(lw.n_samples < 600 for lw in open_levels)


def test_launch_above_a_level_skips_it():
    cfg = LayerConfig(levels_pa=(85000.0, 70000.0), sonde_air=None)
    b = LayerBuilder("test", cfg, z_launch_m=1500.0)
    b.add(0, 1500.0, 84000.0, 1.0, 1.0, np.eye(2))
    for i in range(1, 4000):
        z = 1500.0 + i
        b.add(i * NS, z, 84000.0 * math.exp(-(z - 1500.0) / 8000.0), 1.0, 1.0, np.eye(2))
    assert [lw.p_level_pa for lw in b.levels] == [70000.0]


def test_config_validation():
    with pytest.raises(ValueError):
        LayerConfig(thickness_m=0.0)
    with pytest.raises(ValueError):
        LayerConfig(good_sigma_mps=4.0, usable_sigma_mps=3.0)


def test_implausible_speed_layer_reports_its_divergence() -> None:
    # a layer faster than any wind on Earth (LayerConfig.implausible_speed_mps = 150 m/s)
    # gets speed^2 I added to its covariance: any true wind below 150 m/s then lies inside
    # the 95 % ellipse (NEES <= (s + 150)^2 / s^2 <= 4 < 5.991) and quality is unusable
    cfg = LayerConfig(thickness_m=300.0, sonde_air=None)
    b = LayerBuilder("x", cfg, 0.0, lambda t0, t1: np.diag([20.0**2, 20.0**2]))
    for i in range(40):
        b.add(t_ns=i * NS, z_m=10.0 * i, p_pa=100000.0 - 100.0 * i, u_mps=8000.0,
              v_mps=6000.0, cov_uv=None)
    layers = b.flush()
    lw = [x for x in layers if x.kind == "height"][0]
    assert lw.speed_mps == pytest.approx(10000.0)
    assert lw.sigma_u_mps == pytest.approx(math.hypot(20.0, 10000.0))
    assert lw.quality == "unusable"
    for truth in ((0.0, 0.0), (-150.0, -1.0), (100.0, 100.0)):
        nees = ((8000.0 - truth[0]) / lw.sigma_u_mps) ** 2 + ((6000.0 - truth[1]) /
                                                              lw.sigma_v_mps) ** 2
        assert nees < 5.991
    # a plausible layer keeps its covariance
    b2 = LayerBuilder("x", cfg, 0.0, lambda t0, t1: np.diag([2.0**2, 2.0**2]))
    for i in range(40):
        b2.add(t_ns=i * NS, z_m=10.0 * i, p_pa=100000.0 - 100.0 * i, u_mps=120.0,
               v_mps=50.0, cov_uv=None)
    lw2 = [x for x in b2.flush() if x.kind == "height"][0]
    assert lw2.sigma_u_mps == pytest.approx(2.0)


def test_floating_at_a_level_keeps_bounded_samples() -> None:
    # a balloon floating inside the 10 hPa level window for two hours (1 Hz samples):
    # the level window keeps the last level_max_span_s (600 s) of samples, no more
    cfg = LayerConfig(thickness_m=300.0, level_max_span_s=600.0, sonde_air=None)
    b = LayerBuilder("x", cfg, 0.0)
    z_float = 31000.0
    for i in range(7200):
        z = min(5.0 * i, z_float)
        p = 101325.0 * math.exp(-z / 7000.0) if z < z_float else 1000.0
        u = 10.0 if i < 7200 - 300 else 20.0  # the wind changes in the last 5 minutes
        b.add(t_ns=i * NS, z_m=z, p_pa=p, u_mps=u, v_mps=0.0, cov_uv=np.eye(2))
    assert len(b._recent) <= 601
    levels = [lw for lw in b.flush() if lw.kind == "pressure"]
    lw10 = [lw for lw in levels if lw.p_level_pa == 1000.0][0]
    assert lw10.n_samples == 601
    assert lw10.u_mps == pytest.approx((301 * 10.0 + 300 * 20.0) / 601)


def test_sonde_air_term_closed_form() -> None:
    """A 300 m layer flown in 60 s (5 m/s): offset (30 - 1.3 * 5) m x 0.015 s^-1 and the
    swing residual 1.5 m/s / (omega 60 s) with omega = sqrt(9.80665 / 30) per component,
    added to the layer covariance (so 0.5 m/s becomes sqrt(0.25 + var))."""
    from inswind.estimators.layers import SondeAirModel, sonde_air_variance

    m = SondeAirModel(line_length_m=30.0, drag_tau_s=1.3, shear_rms_per_s=0.015,
                      swing_speed_rms_mps=1.5, launch_transient=False,
                      boundary_layer_m=0.0)  # the along-wind terms: tests further down
    offset = (30.0 - 1.3 * 5.0) * 0.015  # 0.3525 m/s
    swing = 1.5 / (math.sqrt(9.80665 / 30.0) * 60.0)  # 0.0437 m/s
    var = sonde_air_variance(m, 5.0, 60.0)
    assert var == pytest.approx(offset**2 + swing**2, rel=1e-12)
    assert math.sqrt(var) == pytest.approx(0.3552, abs=5e-4)
    # a slower ascent lags less (tau = 1.3 s x 2.5 / 5 at 2.5 m/s: a larger offset) and
    # averages more swings
    slow = ((30.0 - 0.65 * 2.5) * 0.015) ** 2 + (swing / 2.0) ** 2
    assert sonde_air_variance(m, 2.5, 120.0) == pytest.approx(slow, rel=1e-12)
    assert sonde_air_variance(replace(m, shear_rms_per_s=0.0), 5.0, 60.0) == pytest.approx(
        swing**2, rel=1e-12)
    b = LayerBuilder("x", LayerConfig(thickness_m=300.0, sonde_air=m), 0.0)
    cov = np.diag([0.25, 0.64])
    done = []
    for i in range(61):  # 0..60 s at 1 Hz, 0..300 m
        done += b.add(t_ns=i * NS, z_m=5.0 * i, p_pa=100000.0 - 50.0 * i, u_mps=5.0,
                      v_mps=-3.0, cov_uv=cov)
    first = [x for x in done + b.flush() if x.kind == "height"][0]
    assert first.index == 0
    assert first.t_end_ns - first.t_start_ns == 59 * NS  # samples 0..59 s below 300 m
    var59 = sonde_air_variance(m, 295.0 / 59.0, 59.0)
    assert first.sigma_u_mps == pytest.approx(math.sqrt(0.25 + var59), rel=1e-9)
    assert first.sigma_v_mps == pytest.approx(math.sqrt(0.64 + var59), rel=1e-9)
    # one sample holds the whole swing (1.5^2 / 2 per component) and no lag
    assert sonde_air_variance(m, 0.0, 0.0) == pytest.approx((30.0 * 0.015) ** 2 + 1.125)
    with pytest.raises(ValueError):
        SondeAirModel(line_length_m=0.0)
    with pytest.raises(ValueError):
        SondeAirModel(drag_ref_ascent_mps=0.0)


SOUNDINGS = Path(__file__).resolve().parents[2] / "shared" / "data" / "soundings"


def _layer_shear_rms(z_m: np.ndarray, u: np.ndarray, v: np.ndarray) -> float:
    ok = np.isfinite(z_m) & np.isfinite(u) & np.isfinite(v)
    z, uu, vv = z_m[ok], u[ok], v[ok]
    o = np.argsort(z)
    z, uu, vv = z[o], uu[o], vv[o]
    zz = np.arange(z[0] + 100.0, min(z[-1], 30000.0) - 300.0, 300.0)
    d = np.concatenate([(np.interp(zz + 300.0, z, c) - np.interp(zz, z, c)) / 300.0
                        for c in (uu, vv)])
    return float(np.sqrt(np.mean(d * d)))


def test_sonde_air_shear_default_from_real_soundings() -> None:
    """``SondeAirModel.shear_rms_per_s`` = 0.015 s^-1: the rms per component of 300 m
    layer wind differences in the Lindenberg GRUAN 1 s product (surface to 30 km); the
    UWyo significant-level soundings, smoothed by their coarse levels, give less."""
    from inswind.estimators.layers import SondeAirModel
    from inswind.models import soundings as snd

    if not SOUNDINGS.is_dir():
        pytest.skip("../shared/data/soundings not present")
    g = snd.parse_gruan_csv((SOUNDINGS / "gruan_RS41-GDP1_LIN_20170303T1200_1s.csv")
                            .read_text())
    rms = _layer_shear_rms(np.asarray(g.h_geop_m, float), np.asarray(g.u_mps, float),
                           np.asarray(g.v_mps, float))
    assert rms == pytest.approx(SondeAirModel().shear_rms_per_s, abs=0.001)
    for name in ("uwyo_72357_OUN_2023052212.csv", "uwyo_72681_BOI_2010120912.csv",
                 "uwyo_82244_Santarem_2012010100.csv"):
        u = snd.parse_uwyo_csv((SOUNDINGS / name).read_text())
        r = _layer_shear_rms(np.asarray(u.h_geop_m, float), np.asarray(u.u_mps, float),
                             np.asarray(u.v_mps, float))
        assert 0.005 < r < rms


def test_sonde_air_shear_adapts_to_well_measured_layers() -> None:
    """A linear shear u = s z, v = -s z (s = 0.004 1/s) measured with zero noise: each
    pair of layers contributes s^2 per component, averaged with the prior (0.015 1/s,
    weight 2 layers = 4 component samples) over the last 10 pairs (20 samples). The same
    flight with 2 m/s layer sigmas (an INS-only flight) keeps the prior."""
    from inswind.estimators.layers import SondeAirModel, sonde_air_variance

    m = SondeAirModel(launch_transient=False, boundary_layer_m=0.0)  # isotropic part only
    s = 0.004

    def fly(sigma: float) -> list:
        b = LayerBuilder("x", LayerConfig(thickness_m=300.0, sonde_air=m), 0.0)
        out = []
        for i in range(25 * 60 + 1):  # 1 Hz at 5 m/s: 25 layers of 300 m
            z = 5.0 * i
            out += b.add(t_ns=i * NS, z_m=z, p_pa=100000.0 * math.exp(-z / 8000.0),
                         u_mps=s * z, v_mps=-s * z, cov_uv=np.eye(2) * sigma**2)
        return [x for x in out if x.kind == "height"]

    layers = fly(0.0)
    assert len(layers) == 25
    shear = math.sqrt((4 * 0.015**2 + 20 * s**2) / 24)  # after >= 11 pairs
    lw = layers[-1]
    w = (lw.n_samples - 1) * 5.0 / ((lw.t_end_ns - lw.t_start_ns) / NS)
    var = sonde_air_variance(m, w, (lw.t_end_ns - lw.t_start_ns) / NS, shear)
    assert lw.sigma_u_mps == pytest.approx(math.sqrt(var), rel=1e-9)
    first = layers[0]  # no pair yet: the prior
    var0 = sonde_air_variance(m, w, (first.t_end_ns - first.t_start_ns) / NS)
    assert first.sigma_u_mps == pytest.approx(math.sqrt(var0), rel=1e-9)
    noisy = fly(2.0)[-1]
    assert noisy.sigma_u_mps == pytest.approx(math.sqrt(4.0 + var0), rel=1e-9)


def test_sonde_air_shear_ignores_a_non_finite_layer() -> None:
    """A layer with a NaN wind gets no sigma of its own meaning, but must not poison the
    shear window: the next layers' sigmas stay finite."""
    b = LayerBuilder("x", LayerConfig(thickness_m=300.0), 0.0)
    out = []
    for i in range(5 * 60 + 1):
        z = 5.0 * i
        u = math.nan if 60 <= i < 120 else 0.004 * z
        out += b.add(t_ns=i * NS, z_m=z, p_pa=100000.0 * math.exp(-z / 8000.0), u_mps=u,
                     v_mps=0.0, cov_uv=np.eye(2) * 0.01)
    heights = [x for x in out if x.kind == "height"]
    assert len(heights) == 5 and math.isnan(heights[1].u_mps)
    for lw in heights[2:]:
        assert math.isfinite(lw.sigma_u_mps) and lw.sigma_u_mps < 1.0


def test_launch_lag_integral_is_the_ramp_into_a_first_order_lag() -> None:
    """``D(t)``: the step-equivalent deficit integral equals, beyond the ramp, the
    integral of ``1 - v`` for the smootherstep ramp ``r`` (3 s) into ``v' = (r - v) /
    tau`` (tau = 1.3 s), integrated here by explicit Euler at 1 ms: ``release_s / 2 +
    tau`` after the transient, and partial integrals agree once past the ramp."""
    from inswind.estimators.layers import launch_lag_integral_s

    R, tau, dt = 3.0, 1.3, 1e-3
    t = np.arange(0.0, 60.0, dt)
    s = np.clip(t / R, 0.0, 1.0)
    r = 6 * s**5 - 15 * s**4 + 10 * s**3
    v = np.zeros_like(t)
    for i in range(1, t.size):
        v[i] = v[i - 1] + dt * (r[i - 1] - v[i - 1]) / tau
    cum = np.cumsum(1.0 - v) * dt
    assert cum[-1] == pytest.approx(R / 2 + tau, rel=2e-3)
    assert launch_lag_integral_s(60.0, R, tau) == pytest.approx(R / 2 + tau, rel=1e-9)
    for t_s in (6.0, 10.0):
        assert launch_lag_integral_s(t_s, R, tau) == pytest.approx(
            cum[int(round(t_s / dt)) - 1], abs=0.02)
    assert launch_lag_integral_s(1.0, R, tau) == 1.0  # before the step: all deficit
    assert launch_lag_integral_s(-5.0, R, tau) == 0.0


def test_launch_transient_variance_closed_form() -> None:
    """25 m/s, 5 m/s ascent, samples 4-64 s after release, L = 30 m, zeta = 0.05,
    tau = 1.3 s, release 3 s: lag ``25 (D(64) - D(4)) / 60`` with ``D(4) = 1.5 + 1.3 (1 -
    e^(-2.5 / 1.3))``, ``D(64) = 2.8`` (to 1e-20); swing amplitude ``min(25 / omega0, 30)
    = 30 m`` (``omega0 = sqrt(9.80665 / 30)``, 43.7 m > 30 m), decaying at ``zeta
    omega0``."""
    from inswind.estimators.layers import SondeAirModel, launch_transient_variance

    m = SondeAirModel(line_length_m=30.0, drag_tau_s=1.3, drag_ref_ascent_mps=5.0,
                      swing_damping_ratio=0.05, release_s=3.0)
    w0 = math.sqrt(9.80665 / 30.0)
    lag = 25.0 * (2.8 - (1.5 + 1.3 * (1.0 - math.exp(-2.5 / 1.3)))) / 60.0
    k = 0.05 * w0
    swing = 900.0 * (math.exp(-2 * k * 4.0) + math.exp(-2 * k * 64.0)) / (2 * 60.0**2)
    assert launch_transient_variance(m, 25.0, 5.0, 4.0, 64.0) == pytest.approx(
        lag**2 + swing, rel=1e-9)
    assert math.sqrt(lag**2 + swing) == pytest.approx(0.33, abs=0.005)  # the docstring's
    # a weak wind: the amplitude is the pendulum's response, 3 m/s / omega0 = 5.2 m
    weak = launch_transient_variance(m, 3.0, 5.0, 4.0, 64.0)
    a = 3.0 / w0
    lag3 = lag * 3.0 / 25.0
    assert weak == pytest.approx(lag3**2 + a * a * (math.exp(-2 * k * 4.0)
                                                   + math.exp(-2 * k * 64.0)) / 7200.0)
    # it dies out: a layer 10 minutes after release keeps < 1 mm/s
    assert math.sqrt(launch_transient_variance(m, 25.0, 5.0, 600.0, 660.0)) < 1e-3
    from dataclasses import replace as _r
    assert launch_transient_variance(_r(m, launch_transient=False), 25.0, 5.0, 4.0,
                                     64.0) == 0.0


def test_boundary_layer_offset_matches_a_power_law_profile() -> None:
    """``(L - tau w) alpha |W| / z`` against the exact layer mean of ``W(z + l) - W(z)``
    (``l = L - tau w`` = 23.5 m) for the power law ``W = 10 (z / 10)^0.2`` m/s [Stull88],
    layer 300-600 m (mid 450 m): within 2 %; zero above the boundary layer."""
    from inswind.estimators.layers import SondeAirModel, boundary_layer_offset_mps

    m = SondeAirModel(line_length_m=30.0, drag_tau_s=1.3, drag_ref_ascent_mps=5.0,
                      boundary_layer_m=1000.0, boundary_layer_exponent=0.2)

    def W(z: np.ndarray) -> np.ndarray:
        return 10.0 * (z / 10.0) ** 0.2

    z = np.linspace(300.0, 600.0, 3001)
    exact = float(np.mean(W(z + 23.5) - W(z)))
    speed = float(np.mean(W(z)))
    got = boundary_layer_offset_mps(m, speed, 5.0, 450.0)
    assert got == pytest.approx(23.5 * 0.2 * speed / 450.0, rel=1e-12)
    assert got == pytest.approx(exact, rel=0.02)
    assert boundary_layer_offset_mps(m, speed, 5.0, 1200.0) == 0.0
    from dataclasses import replace as _r
    assert boundary_layer_offset_mps(_r(m, boundary_layer_m=0.0), speed, 5.0, 450.0) == 0.0
    # below the line length the height is floored at L (the balloon is L above)
    assert boundary_layer_offset_mps(m, 10.0, 5.0, 5.0) == pytest.approx(
        23.5 * 0.2 * 10.0 / 30.0)


def test_layer_builder_adds_the_along_wind_terms_near_the_launch_only() -> None:
    """A flight released at t = 0 from z = 0 (1 Hz, 5 m/s) in a constant 20 m/s wind
    towards the west: the first layer's sigma_u carries the boundary-layer offset and
    the launch transient (along the wind), its sigma_v only the isotropic sonde-air
    term; a layer above the boundary layer, minutes after release, only the latter."""
    from inswind.estimators.layers import (
        SondeAirModel,
        boundary_layer_offset_mps,
        launch_transient_variance,
        sonde_air_variance,
    )

    m = SondeAirModel()
    b = LayerBuilder("x", LayerConfig(thickness_m=300.0, sonde_air=m), 0.0)
    out = []
    for i in range(8 * 60 + 1):
        z = 5.0 * i
        out += b.add(t_ns=i * NS, z_m=z, p_pa=100000.0 * math.exp(-z / 8000.0),
                     u_mps=-20.0, v_mps=0.0, cov_uv=np.zeros((2, 2)))
    lay = [x for x in out if x.kind == "height"]
    first, high = lay[0], lay[5]
    iso0 = sonde_air_variance(m, 5.0, 59.0)
    along = (boundary_layer_offset_mps(m, 20.0, 5.0, 147.5) ** 2
             + launch_transient_variance(m, 20.0, 5.0, 0.0, 59.0))
    assert first.sigma_v_mps == pytest.approx(math.sqrt(iso0), rel=1e-9)
    assert first.sigma_u_mps == pytest.approx(math.sqrt(iso0 + along), rel=1e-9)
    assert first.sigma_u_mps > 2.0 * first.sigma_v_mps
    assert high.z_bottom_m >= 1500.0
    assert high.sigma_u_mps == pytest.approx(high.sigma_v_mps, rel=1e-6)
