"""The factor-graph estimator (``fgo``): noise-free recovery, live vs batch, long flights.

Truth comes from two independent sources: a closed-form synthetic flight built here
(static 120 s, then a constant-velocity ascent in the Earth-fixed tangent frame with
noise-free increments from the navigation equations of the rotating frame,
``f_t = a_t - g_t(p) + 2 omega_ie x v_t``), and the project's simulator
(:func:`inswind.scenarios.simulate.simulate_scenario`) with error-free sensors.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import replace

import msgspec
import numpy as np
import pytest

from inswind.contract.telemetry import SCHEMA_VERSION, ImuBlock, Station, TelemetryFrame
from inswind.estimators import fgo as graph_mod
from inswind.estimators.base import FlightProfile, StreamingWindEstimator
from inswind.estimators.fgo import (
    FactorGraphConfig,
    FactorGraphEstimator,
    GraphConfig,
    LiveConfig,
    NoiseConfig,
)
from inswind.models import atmosphere, earth, geomagnetic, sensors
from inswind.models.attitude import C_nb_from_euler

LAT0_DEG, LON0_DEG, H0_M = 32.0, 118.8, 10.0
T0_NS = int(dt.datetime(2026, 6, 1, 11, 10, tzinfo=dt.UTC).timestamp()) * 10**9
NS = 1_000_000_000


# --- a closed-form synthetic flight ----------------------------------------------------------
def synthetic_flight(static_s: int = 120, ascent_s: int = 480,
                     v_t: tuple[float, float, float] = (10.0, -6.0, 5.0), ramp_s: float = 10.0,
                     euler: tuple[float, float, float] = (0.7, 0.05, -0.03), n_sub: int = 4,
                     ) -> tuple[list[TelemetryFrame], dict[int, tuple[float, float, float]], int]:
    """Frames, truth ``{t_ns: (u, v, w)}`` (local-level n at the sonde) and release time.

    The body is fixed in ``t`` (attitude ``euler``); after ``static_s`` it accelerates
    uniformly for ``ramp_s`` to the constant tangent-frame velocity ``v_t``. Increments:
    ``dtheta_b = C_bt omega_ie_t dt`` (a body fixed in the rotating ``t``) and
    ``dv_b = int_0^dt (I + [omega_b x] tau) C_bt f_t(tau) dtau`` (resolved at the start of
    the increment, midpoint rule on ``n_sub`` sub-steps); pressure and temperature are
    USSA76 at the ellipsoidal height (taken as geometric), the field WMM2025 at the truth
    position.
    """
    lat0, lon0 = math.radians(LAT0_DEG), math.radians(LON0_DEG)
    v = np.asarray(v_t, dtype=float)
    C_bt = np.asarray(C_nb_from_euler(*euler)).T
    w_t = np.asarray(earth.omega_ie_n(lat0))
    w_b = C_bt @ w_t
    W_b = np.array([[0, -w_b[2], w_b[1]], [w_b[2], 0, -w_b[0]], [-w_b[1], w_b[0], 0]])
    a_r = v / ramp_s

    def kin(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = np.clip(t - static_s, 0.0, None)[:, None]
        tr = np.minimum(tau, ramp_s)
        return (0.5 * a_r * tr**2 + v * np.maximum(tau - ramp_s, 0.0), a_r * tr,
                np.where((tau > 0) & (tau < ramp_s), a_r, 0.0))

    n_frames = static_s + ascent_s
    n_inc, dt_inc = n_frames * 10, 0.1
    tau_s = (np.arange(n_sub) + 0.5) * dt_inc / n_sub
    t = (np.arange(n_inc)[:, None] * dt_inc + tau_s[None, :]).ravel()
    p, vel, acc = kin(t)
    f_t = acc - np.asarray(earth.gravity_t(p, lat0, lon0, H0_M)) + 2.0 * np.cross(w_t, vel)
    rot = np.eye(3)[None] + W_b[None] * np.tile(tau_s, n_inc)[:, None, None]
    dv = (np.einsum("nij,nj->ni", rot, f_t @ C_bt.T) * (dt_inc / n_sub)).reshape(
        n_inc, n_sub, 3).sum(axis=1)
    dth = np.tile(w_b * dt_inc, (n_inc, 1))
    t_end = np.arange(1, n_frames + 1, dtype=float)
    pe, ve, _ = kin(t_end)
    lat, lon, h = earth.geodetic_from_tangent(pe, lat0, lon0, H0_M)
    zg = atmosphere.geometric_to_geopotential(h)
    p_pa, temp = atmosphere.pressure_pa(zg), atmosphere.temperature_k(zg)
    year = geomagnetic.decimal_year_from_unix_ns(T0_NS)
    v_n = np.einsum("nji,nj->ni", np.asarray(earth.C_tn(lat, lon, lat0, lon0)), ve)
    st = Station(lat_deg=LAT0_DEG, lon_deg=LON0_DEG, h_m=H0_M)
    frames, truth = [], {}
    dthl, dvl = dth.tolist(), dv.tolist()
    for j in range(n_frames):
        b_t = np.asarray(geomagnetic.field_t(pe[j], lat0, lon0, H0_M, year))
        m_b = tuple((C_bt @ b_t * 1e6).tolist())
        t_ns = T0_NS + int(round(t_end[j] * NS))
        frames.append(TelemetryFrame(
            schema_version=SCHEMA_VERSION, station_id="TEST", sonde_id="SYN1", seq=j,
            t_ns=t_ns, station=st,
            imu=ImuBlock(dt_s=dt_inc, dtheta_b_rad=[tuple(x) for x in dthl[10 * j:10 * j + 10]],
                         dv_b_mps=[tuple(x) for x in dvl[10 * j:10 * j + 10]]),
            mag_b_ut=[m_b] * 10, p_pa=float(p_pa[j]), temp_k=float(temp[j]),
            end_of_flight=(j == n_frames - 1)))
        truth[t_ns] = (float(v_n[j, 0]), float(v_n[j, 1]), float(v_n[j, 2]))
    return frames, truth, T0_NS + int(static_s * NS)


def _layer_truth(lw, truth: dict[int, tuple[float, float, float]], samples
                 ) -> tuple[float, float]:
    """Truth mean over the keyframes the estimator averaged (before launch detection the
    keyframes are 5 s apart, so not every second is in a layer)."""
    ts = [truth[s.t_ns] for s in samples if lw.t_start_ns <= s.t_ns <= lw.t_end_ns]
    return float(np.mean([x[0] for x in ts])), float(np.mean([x[1] for x in ts]))


@pytest.fixture(scope="module")
def synthetic():
    return synthetic_flight()


@pytest.fixture(scope="module")
def synthetic_runs(synthetic):
    """Both modes on the noise-free synthetic flight (navigation-grade noise model)."""
    frames, _, _ = synthetic
    out = {}
    for mode in ("fixed_lag", "batch"):
        est = FactorGraphEstimator(FactorGraphConfig(calibration="ground_calibrated",
                                                     sensor_suite="navigation", mode=mode))
        streamed = []
        mid = None
        for i, f in enumerate(frames):
            streamed += est.push(f)
            if i == len(frames) // 2:
                mid = est.snapshot()
        out[mode] = (est, est.finish(), streamed, mid)
    return out


# --- noise-free recovery -------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["fixed_lag", "batch"])
def test_noise_free_synthetic_recovers_truth(synthetic, synthetic_runs, mode) -> None:
    _, truth, t_release = synthetic
    est, prof, _, _ = synthetic_runs[mode]
    # launch from pressure data, back-dated (the uniform-acceleration start rises slowly)
    assert prof.launch_t_ns is not None
    assert abs(prof.launch_t_ns - t_release) < 5 * NS
    err = np.array([[s.u_mps - truth[s.t_ns][0], s.v_mps - truth[s.t_ns][1],
                     s.w_mps - truth[s.t_ns][2]] for s in est.samples])
    assert len(err) > 450
    # every per-keyframe wind within 3 cm/s, vertical within 1 cm/s
    assert np.abs(err[:, :2]).max() < 0.03
    assert np.abs(err[:, 2]).max() < 0.01
    assert len(prof.layers) == 8  # 2.4 km of ascent in 300 m layers
    for lw in prof.layers:
        u, v = _layer_truth(lw, truth, est.samples)
        assert abs(lw.u_mps - u) < 0.03 and abs(lw.v_mps - v) < 0.03
        assert lw.sigma_u_mps is not None and 0.0 < lw.sigma_u_mps < 1.0
        assert lw.quality == "good"
    assert prof.finished and prof.estimator == "fgo"


def test_fixed_lag_agrees_with_batch(synthetic_runs) -> None:
    # stated tolerance: 2 cm/s on each layer component (measured 0.6 cm/s). The live
    # layer covariance is taken when the layer completes, before later data arrive, so it
    # is at least the batch (full-smoother) one and, here, at most 1.6 times it.
    a = synthetic_runs["fixed_lag"][1]
    b = synthetic_runs["batch"][1]
    assert [lw.index for lw in a.layers] == [lw.index for lw in b.layers]
    for la, lb in zip(a.layers + a.levels, b.layers + b.levels, strict=True):
        assert abs(la.u_mps - lb.u_mps) < 0.02 and abs(la.v_mps - lb.v_mps) < 0.02
        for sa, sb in ((la.sigma_u_mps, lb.sigma_u_mps), (la.sigma_v_mps, lb.sigma_v_mps)):
            assert 0.95 * sb <= sa <= 1.6 * sb


def test_batch_starts_at_the_live_smoothers_estimates(synthetic, synthetic_runs) -> None:
    """The whole-flight solve starts at the live smoother's final estimate of every
    keyframe (run over the same increments, publishing nothing): every keyframe's three
    keys and the flight constants come from it, and on the noise-free flight the solve
    has almost nothing left to do."""
    est, prof, _, _ = synthetic_runs["batch"]
    d = prof.diagnostics
    n_kf = int(d["batch_keyframes"])
    n_glob = len(est.builder.global_keys())
    assert d["batch_init_keys_from_live"] == 3 * n_kf + n_glob
    assert d["batch_init_smoother_fallbacks"] == 0
    assert int(d["batch_lm_iterations"]) <= 10
    live = synthetic_runs["fixed_lag"][1]
    assert len(live.layers) == len(prof.layers)  # the inner smoother published nothing


def test_streaming_contract(synthetic_runs, synthetic) -> None:
    est, prof, streamed, mid = synthetic_runs["fixed_lag"]
    assert isinstance(est, StreamingWindEstimator)
    # live: layers come out of push() once their keyframes left the lag window ...
    assert len(streamed) >= len(prof.layers) + len(prof.levels) - 3
    assert {(lw.kind, lw.index) for lw in streamed} <= {
        (lw.kind, lw.index) for lw in prof.layers + prof.levels}
    assert isinstance(mid, FlightProfile) and not mid.finished
    assert mid.diagnostics["smoother"] == "incremental"
    assert est.finish() is prof  # idempotent
    with pytest.raises(RuntimeError):
        est.push(synthetic[0][-1])
    # batch: push() buffers and returns nothing, finish() returns every layer
    b_est, b_prof, b_streamed, b_mid = synthetic_runs["batch"]
    assert b_streamed == [] and b_mid.layers == []
    assert b_prof.diagnostics["batch_keyframes"] > 450
    msgspec.json.encode(b_prof)  # the profile serialises (no NaN, no numpy types)


def test_telemetry_gap_is_coasted(synthetic) -> None:
    frames, truth, _ = synthetic
    kept = [f for f in frames if not 400 <= f.seq < 403]  # 3 s lost after launch
    est = FactorGraphEstimator(FactorGraphConfig(calibration="ground_calibrated",
                                                 sensor_suite="navigation", mode="batch"))
    for f in kept:
        est.push(f)
    prof = est.finish()
    assert prof.diagnostics["gaps"] == 1
    assert prof.diagnostics["gap_s"] == pytest.approx(3.0)
    err = [abs(s.u_mps - truth[s.t_ns][0]) + abs(s.v_mps - truth[s.t_ns][1])
           for s in est.samples]
    # coasting a constant velocity costs little: over the gap the IMU noise is inflated
    # (1 m/s^2 per sqrt(Hz)), so the horizontal velocity after it is held by the
    # IMU chain only, to ~0.1 m/s (measured 0.13 m/s at the end, the live smoother the
    # same), and each layer stays within three of its reported sigmas
    assert max(err) < 0.2
    for lw in prof.layers:
        u, v = _layer_truth(lw, truth, est.samples)
        assert abs(lw.u_mps - u) < 3.0 * lw.sigma_u_mps
        assert abs(lw.v_mps - v) < 3.0 * lw.sigma_v_mps


def test_measurement_registry_hook(synthetic) -> None:
    calls: list[int] = []

    @graph_mod.register_measurement("test_counter")
    def _counter(ctx: graph_mod.MeasurementContext) -> list[graph_mod.MeasurementRecord]:
        calls.append(ctx.keyframe.index)
        return []

    try:
        cfg = FactorGraphConfig(calibration="ground_calibrated", sensor_suite="navigation",
                                mode="batch", measurements=("baro", "mag", "test_counter"))
        est = FactorGraphEstimator(cfg)
        for f in synthetic[0][:200]:
            est.push(f)
        assert calls == list(range(len(calls))) and len(calls) == est.diagnostics["keyframes"]
    finally:
        graph_mod.MEASUREMENT_FACTORIES.pop("test_counter")
    with pytest.raises(ValueError):
        FactorGraphConfig(calibration="none", measurements=("sonar",))


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        FactorGraphConfig(calibration="tumbled")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        FactorGraphConfig(calibration="none", graph=GraphConfig(keyframe_rate_hz=2.0))
    with pytest.raises(ValueError):
        FactorGraphConfig(calibration="none", live=LiveConfig(lag_s=20.0))  # < the prior guard
    with pytest.raises(ValueError):
        FactorGraphConfig(calibration="none", noise=NoiseConfig(adaptive_bounds=(2.0, 5.0)))


# --- simulator flights -------------------------------------------------------------------------
def _perfect_triad(name: str) -> sensors.TriadSpec:
    return sensors.TriadSpec(name=name, full_scale=math.inf, lsb=0.0, noise_density=0.0,
                             turn_on_bias_sigma=0.0, bias_instability_sigma=0.0,
                             bias_tau_s=1.0, odr_hz=100.0, source="error-free (test)")


IDEAL = sensors.SensorSuite(
    name="ideal_test", accel=_perfect_triad("a"), gyro=_perfect_triad("g"),
    mag=replace(_perfect_triad("m"), odr_hz=10.0),
    baro=sensors.ScalarSpec(name="p", full_scale_min=-math.inf, full_scale_max=math.inf,
                            lsb=0.0, noise_sigma=0.0, turn_on_bias_sigma=0.0),
    temp=sensors.ScalarSpec(name="t", full_scale_min=-math.inf, full_scale_max=math.inf,
                            lsb=0.0, noise_sigma=0.0, turn_on_bias_sigma=0.0),
    description="every sensor error-free (test only)", source="test")


def _sim(name: str, seed: int, **kw):
    from inswind.scenarios.simulate import simulate_scenario

    return simulate_scenario(name, seed, **kw)


def test_ideal_sensor_simulated_flight(monkeypatch) -> None:
    """25 minutes of the simulator's pendulum/spin flight, every sensor error-free."""
    monkeypatch.setitem(sensors.ALL_SUITES, "ideal_test", IDEAL)
    fl = _sim("calm_short", 2, sensor_preset="ideal_test", calibration="ground_calibrated",
              duration_s=1500.0)
    # the simulator evaluates WMM2025 along the true path: the estimator's default model
    cfg = FactorGraphConfig(calibration="ground_calibrated", sensor_suite=IDEAL, mode="batch")
    est = FactorGraphEstimator(cfg)
    for f in fl.frames:
        est.push(f)
    prof = est.finish()
    truth = {s.t_ns: s for s in fl.truth}
    t_launch = int(fl.metadata["launch_t_ns"])
    assert abs(prof.launch_t_ns - t_launch) < 5 * NS
    err = np.array([[s.u_mps - truth[s.t_ns].v_n_mps[0], s.v_mps - truth[s.t_ns].v_n_mps[1]]
                    for s in est.samples])
    assert len(err) > 1450
    # measured: rms 0.075 m/s, max 0.14 m/s; a slow drift (~5e-8 m/s^3) remains whose origin
    # is not identified (see the fgo module docstring, "Known limitations")
    assert np.sqrt((err**2).mean()) < 0.15
    assert np.abs(err).max() < 0.3
    assert len(prof.layers) >= 24
    for lw in prof.layers:
        ts = [truth[s.t_ns] for s in est.samples if lw.t_start_ns <= s.t_ns <= lw.t_end_ns]
        assert abs(lw.u_mps - np.mean([s.v_n_mps[0] for s in ts])) < 0.2
        assert abs(lw.v_mps - np.mean([s.v_n_mps[1] for s in ts])) < 0.2


def test_gnss_velocity_factor() -> None:
    fl = _sim("calm_short", 4, sensor_preset="paper", calibration="none", gnss=True)
    est = FactorGraphEstimator(FactorGraphConfig(calibration="none", sensor_suite="paper",
                                                 mode="batch"))
    for f in fl.frames:
        est.push(f)
    prof = est.finish()
    truth = {s.t_ns: s for s in fl.truth}
    err = np.array([[s.u_mps - truth[s.t_ns].v_n_mps[0], s.v_mps - truth[s.t_ns].v_n_mps[1]]
                    for s in est.samples])
    assert np.sqrt((err**2).mean()) < 0.15  # GNSS velocity noise 0.1 m/s per axis
    assert all(lw.quality == "good" for lw in prof.layers)


def test_pressure_spikes_robust_kernel() -> None:
    """3 % of the frames carry a +-1 % pressure spike; the Huber kernel absorbs them."""
    fl = _sim("calm_short", 3, sensor_preset="consumer", calibration="ground_calibrated")
    rng = np.random.default_rng(7)
    frames = [msgspec.structs.replace(f, p_pa=f.p_pa * (1.0 + 0.01 * rng.choice([-1, 1])))
              if f.seq > 5 and rng.random() < 0.03 else f for f in fl.frames]
    truth = {s.t_ns: s for s in fl.truth}
    rms = {}
    for robust in (None, "huber"):
        est = FactorGraphEstimator(FactorGraphConfig(
            calibration="ground_calibrated", sensor_suite="consumer", mode="batch",
            noise=NoiseConfig(robust_kernel=robust), graph=GraphConfig(field_model="launch_site")))
        for f in frames:
            est.push(f)
        prof = est.finish()
        d = []
        for lw in prof.layers:
            ts = [truth[s.t_ns] for s in est.samples if lw.t_start_ns <= s.t_ns <= lw.t_end_ns]
            d.append((lw.u_mps - np.mean([s.v_n_mps[0] for s in ts]),
                      lw.v_mps - np.mean([s.v_n_mps[1] for s in ts])))
        rms[robust] = float(np.sqrt(np.mean(np.square(d))))
    # measured: 17.9 m/s without, 7.1 m/s with the kernel (7.1 on clean data)
    assert rms["huber"] < 0.6 * rms[None]


def test_wind_prior_is_reported_as_climatology() -> None:
    fl = _sim("calm_short", 5, sensor_preset="paper", calibration="none")
    est = FactorGraphEstimator(FactorGraphConfig(calibration="none", sensor_suite="paper",
                                                 mode="batch", graph=GraphConfig(wind_prior=True)))
    for f in fl.frames:
        est.push(f)
    prof = est.finish()
    d = prof.diagnostics
    assert int(d["wind_prior_factors"]) > 500
    assert "climatology" in str(d["wind_prior"])
    # the prior caps the layer sigma near its own 10 m/s spread
    assert max(lw.sigma_u_mps for lw in prof.layers) < 12.0


def _rss_mb() -> float:
    page = 4096.0
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * page / 1e6


@pytest.mark.slow
def test_one_hour_flight_fixed_lag() -> None:
    """A whole 1-hour sounding through the live smoother: no crash, bounded state."""
    fl = _sim("table2_30mps_090", 1, sensor_preset="paper", calibration="ground_calibrated")
    est = FactorGraphEstimator(FactorGraphConfig(calibration="ground_calibrated",
                                                 sensor_suite="paper", mode="fixed_lag"))
    sizes, rss = [], []
    streamed = 0
    for i, f in enumerate(fl.frames):
        streamed += len(est.push(f))
        if i % 600 == 300:
            sizes.append(est._engine.estimate.size())
            rss.append(_rss_mb())
    prof = est.finish()
    d = prof.diagnostics
    assert prof.finished and len(prof.layers) >= 55 and streamed >= 55
    assert abs(prof.launch_t_ns - int(fl.metadata["launch_t_ns"])) < 5 * NS
    # the window holds lag x rate keyframes of 3 variables (+2 flight constants)
    assert max(sizes) <= 3 * (60 + 3) + 2 and min(sizes[1:]) >= 3 * 55
    assert rss[-1] - rss[1] < 60.0  # MB over 50 minutes of flight
    assert d["update_ms_median"] < 100.0
    assert int(d["smoother_fallbacks"]) >= 0 and d["smoother"] in ("incremental", "batch")
    assert all(lw.sigma_u_mps is not None for lw in prof.layers)



class _FailingOnce:
    """Delegates to a smoother but raises once, like the upstream marginalisation bugs
    (in ``update``), or like an indeterminate system (in ``calculateEstimate``)."""

    def __init__(self, inner, fail_at: int, where: str = "update") -> None:
        self._inner, self._n, self._fail_at, self._where = inner, 0, fail_at, where

    def update(self, *args):
        if self._where == "update":
            self._n += 1
            if self._n == self._fail_at:
                raise RuntimeError("Requested variable 'x28' is not in this VectorValues.")
        return self._inner.update(*args)

    def calculateEstimate(self):
        if self._where == "estimate":
            self._n += 1
            if self._n == self._fail_at:
                raise RuntimeError("Indeterminant linear system detected near variable x75")
        return self._inner.calculateEstimate()

    def __getattr__(self, name):
        return getattr(self._inner, name)


@pytest.mark.parametrize("failures,kind", [(1, "incremental"), (3, "batch")])
def test_fixed_lag_falls_back_after_smoother_exception(synthetic, failures, kind) -> None:
    frames, truth, _ = synthetic
    est = FactorGraphEstimator(FactorGraphConfig(calibration="ground_calibrated",
                                                 sensor_suite="navigation", mode="fixed_lag"))
    eng = est._engine
    n_frames = 300 if failures == 1 else 250
    for i, f in enumerate(frames[:n_frames]):
        if i in (150, 160, 170)[:failures]:
            eng.smoother = _FailingOnce(eng.smoother, fail_at=1)
        est.push(f)
    d = est.snapshot().diagnostics
    assert d["smoother_fallbacks"] == failures and d["smoother"] == kind
    assert "VectorValues" in str(d["smoother_last_error"])
    # the rebuilt window carries on: winds of the keyframes after the failure still good
    late = [s for s in est.samples if s.t_ns > frames[180].t_ns]
    assert late and max(abs(s.u_mps - truth[s.t_ns][0]) for s in late) < 0.2


def test_fixed_lag_falls_back_when_the_estimate_fails(synthetic) -> None:
    """An update that succeeds but leaves a system no estimate can be solved from is a
    counted fallback, not an exception out of ``push`` (a session never crashes on it)."""
    frames, truth, _ = synthetic
    est = FactorGraphEstimator(FactorGraphConfig(calibration="ground_calibrated",
                                                 sensor_suite="navigation", mode="fixed_lag"))
    eng = est._engine
    for i, f in enumerate(frames[:300]):
        if i == 150:
            eng.smoother = _FailingOnce(eng.smoother, fail_at=1, where="estimate")
        est.push(f)
    d = est.snapshot().diagnostics
    assert d["smoother_fallbacks"] == 1 and "Indeterminant" in str(d["smoother_last_error"])
    late = [s for s in est.samples if s.t_ns > frames[180].t_ns]
    assert late and max(abs(s.u_mps - truth[s.t_ns][0]) for s in late) < 0.2


def test_ground_tracking_angles_pin_the_wind() -> None:
    """Radio-theodolite angles (0.1 deg, the simulator's CIMO-sourced noise) with the
    pressure height fix the position, so the paper's uncalibrated parts give sub-m/s
    layer winds (without tracking tens of m/s after 10 minutes). The published sigma
    covers the sonde's own layer-mean velocity (what the graph estimates) and, through
    ``LayerConfig.sonde_air``, the sonde's departure from the air (README)."""
    from inswind.scenarios.evaluation.metrics import TruthSeries, layer_table
    from inswind.scenarios.simulate import simulate_scenario

    flight = simulate_scenario("table2_20mps_180", 2, sensor_preset="paper",
                               calibration="none", imu_thermostat=True, duration_s=600,
                               tracking=True)
    truth = TruthSeries.from_states(flight.truth)
    errs = {}
    for meas in (("baro", "mag", "tracking"), ("baro", "mag")):
        est = FactorGraphEstimator(FactorGraphConfig(sensor_suite="paper", calibration="none",
                                                     mode="batch", measurements=meas))
        for f in flight.frames:
            est.push(f)
        prof = est.finish()
        air = layer_table(prof.layers, truth)
        sonde = layer_table(prof.layers, truth, reference="sonde")
        errs[len(meas)] = (float(np.mean(air.vec_err)), float(np.mean(sonde.nees < 5.991)),
                           float(np.mean(air.nees < 5.991)))
    assert errs[3][0] < 1.0, errs
    assert errs[2][0] > 5.0, errs
    assert errs[3][1] >= 0.9, errs
    assert errs[3][2] >= 0.9, errs  # against the air too (the sonde-minus-air term)


# --- the Python Levenberg-Marquardt driver ---------------------------------------------------
def _lm_problem() -> tuple[object, object, dict[int, np.ndarray], object]:
    """A consistent pose chain with a weighted-mean vector: closed-form solution.

    x0 has a prior at P0, x1 = x0 * T01 and x2 = x1 * T12 by exact between factors, so
    the minimum is the chain itself (zero error); the vector v0 has two priors, 1.0
    (sigma 1) and 4.0 (sigma 2) per axis: its minimum is the inverse-variance mean,
    (1 / 1 + 4 / 4) / (1 / 1 + 1 / 4) = 1.6.
    """
    import gtsam

    P0 = gtsam.Pose3(gtsam.Rot3.Ypr(0.3, -0.1, 0.2), np.array([10.0, -5.0, 2.0]))
    T01 = gtsam.Pose3(gtsam.Rot3.Ypr(-0.5, 0.2, 0.1), np.array([1.0, 2.0, 3.0]))
    T12 = gtsam.Pose3(gtsam.Rot3.Ypr(0.9, 0.0, -0.3), np.array([-4.0, 0.5, 1.0]))
    x = [int(gtsam.symbol("x", i)) for i in range(3)]
    v = int(gtsam.symbol("v", 0))
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose3(x[0], P0, gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    g.add(gtsam.BetweenFactorPose3(x[0], x[1], T01, gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    g.add(gtsam.BetweenFactorPose3(x[1], x[2], T12, gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    g.add(gtsam.PriorFactorVector(v, np.full(3, 1.0), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    g.add(gtsam.PriorFactorVector(v, np.full(3, 4.0), gtsam.noiseModel.Isotropic.Sigma(3, 2.0)))
    init = gtsam.Values()
    off = gtsam.Pose3(gtsam.Rot3.Ypr(0.2, 0.2, -0.2), np.array([3.0, -2.0, 1.0]))
    init.insert(x[0], P0.compose(off))
    init.insert(x[1], P0.compose(T01))
    init.insert(x[2], P0)
    init.insert(v, np.zeros(3))
    truth = {x[0]: P0.matrix(), x[1]: P0.compose(T01).matrix(),
             x[2]: P0.compose(T01).compose(T12).matrix()}
    return g, init, truth, v


@pytest.mark.parametrize("linear_solver", ["cholesky", "qr"])
@pytest.mark.parametrize("scaling", ["identity", "marquardt"])
def test_levenberg_marquardt_closed_form(linear_solver, scaling) -> None:
    from inswind.estimators.fgo import solve_levenberg_marquardt

    g, init, truth, v = _lm_problem()
    sol, info = solve_levenberg_marquardt(g, init, 50, rel_tol=1e-12, abs_tol=1e-14,
                                          linear_solver=linear_solver,
                                          scaling=scaling)
    for k, T in truth.items():
        np.testing.assert_allclose(sol.atPose3(k).matrix(), T, atol=1e-7)
    np.testing.assert_allclose(sol.atVector(v), 1.6, atol=1e-9)
    assert info["error"] < info["error0"]
    assert info["error"] == pytest.approx(0.5 * 3 * (0.6**2 + (2.4 / 2.0) ** 2), rel=1e-9)


@pytest.mark.parametrize("scaling", ["identity", "marquardt"])
def test_levenberg_marquardt_resumed_reaches_closed_form(scaling) -> None:
    """A solve stopped after one iteration and continued by the same solver (its damping
    and scaling kept) reaches the closed-form solution, and the continued run starts
    from the first run's error."""
    from inswind.estimators.fgo.solver.levenberg_marquardt import LevenbergMarquardt

    g, init, truth, v = _lm_problem()
    lm = LevenbergMarquardt(g, rel_tol=1e-12, abs_tol=1e-14, scaling=scaling)
    mid, info1 = lm.run(init, 1)
    assert info1["iterations"] == 1 and info1["error"] < info1["error0"]
    sol, info2 = lm.run(mid, 50)
    assert info2["error0"] == info1["error"]
    for k, T in truth.items():
        np.testing.assert_allclose(sol.atPose3(k).matrix(), T, atol=1e-7)
    np.testing.assert_allclose(sol.atVector(v), 1.6, atol=1e-9)


def test_levenberg_marquardt_velocity_tolerance_stops_at_the_damping_floor() -> None:
    """``velocity_tol_mps`` ends a run at the first accepted step taken at the damping
    floor whose largest velocity change is within the tolerance; without it the run goes
    on until the error decrease is below ``rel_tol``. The weighted mean 1.6 is reached
    from 0 in one undamped step (a linear problem in v), so a tolerance above that step
    (1.6 m/s) stops there and one below it does not."""
    from inswind.estimators.fgo.solver.levenberg_marquardt import LevenbergMarquardt

    g, init, _, v = _lm_problem()
    runs = {}
    for tol in (None, 2.0, 1.0):
        lm = LevenbergMarquardt(g, rel_tol=1e-12, abs_tol=1e-14, lambda_initial=1e-7,
                                lambda_min=1e-7, velocity_tol_mps=tol)
        sol, info = lm.run(init, 50)
        runs[tol] = info["iterations"]
        np.testing.assert_allclose(sol.atVector(v), 1.6, atol=1e-6)
    assert runs[2.0] == 1
    assert runs[None] > 1 and runs[1.0] > 1


def test_keyframe_dissection_ordering_solves_a_chain_exactly() -> None:
    """The nested-dissection order holds every key once, the flight constants last, each
    half's keys before its separator keyframe; eliminating a linear keyframe chain (plus
    one constant linked to every keyframe) in that order gives numpy's dense
    least-squares solution."""
    import gtsam

    from inswind.estimators.fgo.solver.levenberg_marquardt import keyframe_dissection_ordering

    rng = np.random.default_rng(3)
    n = 37
    keys = [(int(gtsam.symbol("x", i)), int(gtsam.symbol("v", i)), int(gtsam.symbol("b", i)))
            for i in range(n)]
    h = int(gtsam.symbol("h", 0))
    dims = {"x": 6, "v": 3, "b": 6, "h": 3}
    flat = [k for trio in keys for k in trio] + [h]
    col: dict[int, int] = {}
    for k in flat:
        col[k] = sum(dims[chr(gtsam.Symbol(j).chr())] for j in col)
    ncol = sum(dims[chr(gtsam.Symbol(k).chr())] for k in flat)
    g = gtsam.GaussianFactorGraph()
    rows, rhs = [], []

    def add(ks: list[int], m: int) -> None:
        As = [rng.normal(size=(m, dims[chr(gtsam.Symbol(k).chr())])) for k in ks]
        b = rng.normal(size=m)
        args: list[object] = []
        for k, A in zip(ks, As, strict=True):
            args += [k, A]
        g.add(gtsam.JacobianFactor(*args, b, gtsam.noiseModel.Unit.Create(m)))
        row = np.zeros((m, ncol))
        for k, A in zip(ks, As, strict=True):
            row[:, col[k]:col[k] + A.shape[1]] = A
        rows.append(row)
        rhs.append(b)

    for i in range(n):
        x, v, b = keys[i]
        add([x, v, h], 10)                            # per keyframe, with the constant
        add([b, v], 9)
        if i:                                         # the chain links
            add([keys[i - 1][0], keys[i - 1][1], x], 9)
            add([keys[i - 1][2], b], 6)
    order = keyframe_dissection_ordering(flat[::-1], leaf=4)
    got = [int(order.at(i)) for i in range(order.size())]
    assert sorted(got) == sorted(flat) and got[-1] == h
    mid = n // 2  # the top separator comes after both halves
    assert max(got.index(k) for trio in keys for k in trio if trio != keys[mid]) < min(
        got.index(k) for k in keys[mid])
    delta = g.eliminateMultifrontal(order).optimize()
    x_ref = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    for k in flat:
        np.testing.assert_allclose(delta.at(k), x_ref[col[k]:col[k] + len(delta.at(k))],
                                   atol=1e-9)


def test_qr_marginals_of_a_random_walk() -> None:
    """Joint marginals of a velocity random walk (prior sigma0 on v0, steps sigma_w):
    ``Cov(v_i, v_j) = (sigma0^2 + min(i, j) sigma_w^2) I``, for keys far apart in the
    chain and given out of order."""
    import gtsam

    from inswind.estimators.fgo import QrMarginals

    s0, sw, n = 2.0, 0.5, 40
    keys = [int(gtsam.symbol("v", i)) for i in range(n)]
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorVector(keys[0], np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, s0)))
    vals = gtsam.Values()
    vals.insert(keys[0], np.zeros(3))
    for i in range(1, n):
        g.add(gtsam.BetweenFactorVector(keys[i - 1], keys[i], np.zeros(3),
                                        gtsam.noiseModel.Isotropic.Sigma(3, sw)))
        vals.insert(keys[i], np.full(3, 0.1 * i))
    pick = [33, 2, 17]
    P = QrMarginals(g, vals).joint([keys[i] for i in pick])
    for a, i in enumerate(pick):
        for b, j in enumerate(pick):
            np.testing.assert_allclose(P[3 * a:3 * a + 3, 3 * b:3 * b + 3],
                                       (s0**2 + min(i, j) * sw**2) * np.eye(3), atol=1e-9)


def test_consistent_marginals_match_the_whole_graph() -> None:
    """``ConsistentMarginals`` folds the final part of a chain into a prior as it goes; the
    joint marginal of the window's keys must equal the QR joint marginal of the whole graph
    linearised at the same values (one linearisation point for every factor)."""
    import gtsam

    from inswind.estimators.fgo import ConsistentMarginals, QrMarginals

    X, V, H = graph_mod.X, graph_mod.V, graph_mod.HARD_IRON_KEY
    rng = np.random.default_rng(3)
    n = 12
    values = gtsam.Values()
    factors = []  # (factor, keyframe index it completes)
    values.insert(H, rng.normal(size=3))
    factors.append((gtsam.PriorFactorVector(H, np.zeros(3),
                                            gtsam.noiseModel.Isotropic.Sigma(3, 2.0)), 0))
    for i in range(n):
        pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(scale=0.3, size=3)),
                           rng.normal(scale=5.0, size=3))
        values.insert(X(i), pose)
        values.insert(V(i), rng.normal(size=3))
        # a velocity that depends on the attitude (nonlinear) and a flight constant
        factors.append((gtsam.BetweenFactorVector(V(i), H, rng.normal(size=3),
                                                  gtsam.noiseModel.Isotropic.Sigma(3, 0.5)), i))
        if i == 0:
            factors.append((gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.
                                                   Isotropic.Sigma(6, 0.1)), 0))
            factors.append((gtsam.PriorFactorVector(V(0), np.zeros(3), gtsam.noiseModel.
                                                    Isotropic.Sigma(3, 1.0)), 0))
            continue
        step = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(scale=0.1, size=3)),
                           rng.normal(scale=1.0, size=3))
        factors.append((gtsam.BetweenFactorPose3(X(i - 1), X(i), step, gtsam.noiseModel.
                                                 Isotropic.Sigma(6, 0.2)), i))
        factors.append((gtsam.BetweenFactorVector(V(i - 1), V(i), np.zeros(3), gtsam.noiseModel.
                                                  Isotropic.Sigma(3, 0.3)), i))
    full = gtsam.NonlinearFactorGraph()
    for f, _ in factors:
        full.add(f)
    cm = ConsistentMarginals([H])
    for i in range(n):  # keyframe by keyframe, as the smoother receives them
        g = gtsam.NonlinearFactorGraph()
        for f, k in factors:
            if k == i:
                g.add(f)
        cm.add(g)
        if i >= 4:  # keyframe i - 4 leaves the window with its final value
            cm.finalise([X(i - 4), V(i - 4)], values)
    keys = [V(n - 3), V(n - 1), X(n - 2)]
    np.testing.assert_allclose(cm.joint(keys, values), QrMarginals(full, values).joint(keys),
                               rtol=1e-8, atol=1e-12)
    assert cm.dropped == 0
    assert len(cm._pending) < 5 * len(factors) // n  # the folded past left the list


def test_sensor_noise_takes_the_calibrations_residuals() -> None:
    """``SensorNoise.from_suite`` priors are the residuals ``residual_suite`` leaves: the
    L3G4200D's turn-on bias 15 deg/s (none) or 0.5 deg/s (factory) beside its in-run and
    temperature terms, its axis-error prior 1 % (none) or 0.1 % (factory) on the diagonal,
    no axis-error variable once ground calibrated."""
    from inswind.estimators.fgo import IMU_AXIS_KEY, GraphBuilder, SensorNoise

    paper = sensors.PRESETS["paper"]
    g = paper.gyro
    rest = g.bias_instability_sigma**2 + (g.bias_tempco_per_k * 15.0) ** 2
    for cal, on, k in (("none", 15.0, 0.01), ("factory", 0.5, 1e-3)):
        n = SensorNoise.from_suite(paper, cal)  # type: ignore[arg-type]
        np.testing.assert_allclose(n.gyro_bias_sigma, math.sqrt((on * math.pi / 180) ** 2
                                                                + rest), rtol=1e-12)
        np.testing.assert_allclose(n.gyro_axis_sigma.reshape(3, 3).diagonal(), k)
        b = GraphBuilder(FactorGraphConfig(calibration=cal, sensor_suite="paper"))  # type: ignore[arg-type]
        assert IMU_AXIS_KEY in b.global_keys()
        np.testing.assert_allclose(b.global_sigmas(IMU_AXIS_KEY), 1.0)  # whitened variable
        assert b.imu_axis_sigma().size == 18  # all nine entries of both triads
    n = SensorNoise.from_suite(paper, "ground_calibrated")
    assert not np.any(n.gyro_axis_sigma) and not np.any(n.acc_axis_sigma)
    b = GraphBuilder(FactorGraphConfig(calibration="ground_calibrated", sensor_suite="paper"))
    assert b.imu_axis_sigma().size == 0  # IMU_AXIS_KEY keeps only the turn-on biases
    assert b.imu_constant_size() == 6    # (FactorGraphConfig.graph.bias_model)
    # the white noise is the datasheet's (no scale-factor inflation) whatever the calibration
    np.testing.assert_allclose(SensorNoise.from_suite(paper, "none").gyro_psd, n.gyro_psd)
