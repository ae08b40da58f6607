"""The air floor (layer-mean true sonde velocity minus layer-mean true air wind) against
closed forms, and its place beside the bound in the report and the outage benchmark."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from inswind.estimators.base import LayerWind
from inswind.scenarios.evaluation import report
from inswind.scenarios.evaluation.bounds import (
    air_floor_rms,
    air_floor_uv,
    bound_with_air_floor,
)
from inswind.scenarios.evaluation.metrics import TruthSeries, layer_table, layer_truth_means

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from benchmark_scripts import load_benchmark  # noqa: E402

RATE_HZ = 100.0
A_U, A_V = 1.5, 0.8           # swing amplitudes (m/s)
OMEGA = 2 * math.pi / 11.0    # a 30-m line's pendulum: period 2 pi sqrt(30 / 9.81) = 11 s
PHI = 0.7                     # phase (rad)


def _air(t_s: np.ndarray) -> np.ndarray:
    """An arbitrary air wind that changes along the flight (m/s)."""
    return np.column_stack([20.0 + 0.05 * t_s, -3.0 + 2.0 * np.sin(0.01 * t_s)])


def _swing(t_s: np.ndarray) -> np.ndarray:
    return np.column_stack([A_U * np.sin(OMEGA * t_s + PHI), A_V * np.cos(OMEGA * t_s)])


def _discrete_sin_mean(t0: float, n: int, dt: float, omega: float, phi: float) -> complex:
    """Closed-form mean of ``exp(i (omega (t0 + k dt) + phi))`` over k = 0..n-1 (a geometric
    series): its imaginary part is the sample mean of the sine, its real part the cosine's."""
    z = np.exp(1j * omega * dt)
    return complex(np.exp(1j * (omega * t0 + phi)) * (1 - z**n) / (1 - z) / n)


def _truth(duration_s: float = 200.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t_s = np.arange(0.0, duration_s + 1e-9, 1.0 / RATE_HZ)
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    air = _air(t_s)
    return t_ns, air + _swing(t_s), air


# layers (s): spans of 5.5 s (half a period), 55 s (5 periods) and 61.7 s
LAYERS_S = ((10.0, 15.5), (15.5, 70.5), (70.5, 132.2))


def _layer_ns() -> tuple[np.ndarray, np.ndarray]:
    t0 = np.array([round(a * 1e9) for a, _ in LAYERS_S], dtype=np.int64)
    t1 = np.array([round(b * 1e9) for _, b in LAYERS_S], dtype=np.int64)
    return t0, t1


def test_swing_over_a_layer_is_the_closed_form_mean_of_the_sinusoid():
    t_ns, sonde, air = _truth()
    t0, t1 = _layer_ns()
    d = air_floor_uv(t0, t1, t_ns, sonde, air)
    for k, (a, b) in enumerate(LAYERS_S):
        # the closed window [a, b] at 100 Hz holds round((b - a) * 100) + 1 samples
        n = int(round((b - a) * RATE_HZ)) + 1
        m_u = _discrete_sin_mean(a, n, 1 / RATE_HZ, OMEGA, PHI).imag
        m_v = _discrete_sin_mean(a, n, 1 / RATE_HZ, OMEGA, 0.0).real
        assert d[k, 0] == pytest.approx(A_U * m_u, abs=1e-12)
        assert d[k, 1] == pytest.approx(A_V * m_v, abs=1e-12)
        # and the continuous mean of the sinusoid over the layer's duration T = b - a:
        # (1/T) int_a^b A sin(w t + phi) dt = A (cos(w a + phi) - cos(w b + phi)) / (w T)
        T = b - a
        c_u = A_U * (math.cos(OMEGA * a + PHI) - math.cos(OMEGA * b + PHI)) / (OMEGA * T)
        c_v = A_V * (math.sin(OMEGA * b) - math.sin(OMEGA * a)) / (OMEGA * T)
        assert d[k, 0] == pytest.approx(c_u, abs=2 * A_U / n)
        assert d[k, 1] == pytest.approx(c_v, abs=2 * A_V / n)
    # a whole number of periods (the 55-s layer) averages the swing out; half a
    # period does not
    assert abs(d[1]).max() < 0.002
    assert abs(d[0, 0]) > 0.05


def test_line_offset_in_a_linear_shear_is_shear_times_line_length():
    # the sonde moves with the air a line length L above it: W(h + L) - W(h) = s L exactly
    # for W(h) = W0 + s h, whatever the layer (SondeAirModel's offset without the drag lag)
    L, shear = 30.0, np.array([0.012, -0.02])
    t_s = np.arange(0.0, 300.0, 0.1)
    h = 5.0 * t_s
    air = np.array([3.0, -1.0]) + np.outer(h, shear)
    sonde = np.array([3.0, -1.0]) + np.outer(h + L, shear)
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    t0 = np.array([0, 60_000_000_000, 150_000_000_000])
    t1 = np.array([60_000_000_000, 150_000_000_000, 299_000_000_000])
    d = air_floor_uv(t0, t1, t_ns, sonde, air)
    np.testing.assert_allclose(d, np.tile(L * shear, (3, 1)), atol=1e-12)
    assert air_floor_rms(d) == pytest.approx(L * math.sqrt(0.5 * (shear**2).sum()))


def test_rms_per_component_and_the_bound_with_the_floor():
    # layers (0.3, 0), (-0.4, 0): sqrt((0.09 + 0.16) / 4) = 0.25; a NaN layer is left out
    assert air_floor_rms(np.array([[0.3, 0.0], [-0.4, 0.0], [math.nan, 1.0]])) == \
        pytest.approx(0.25)
    assert math.isnan(air_floor_rms(np.zeros((0, 2))))
    assert float(bound_with_air_floor(0.3, 0.4)) == pytest.approx(0.5)
    # the outage row of the issue: a bound of 0.041 m/s and a floor of 0.129 m/s
    assert float(bound_with_air_floor(0.041, 0.129)) == pytest.approx(math.hypot(0.041, 0.129))
    assert math.isnan(float(bound_with_air_floor(0.1, math.nan)))


def _layer_wind(k: int, a: float, b: float) -> LayerWind:
    return LayerWind(estimator="x", kind="height", index=k, z_bottom_m=300.0 * k,
                     z_top_m=300.0 * (k + 1), p_bottom_pa=9e4, p_top_pa=8.7e4,
                     t_start_ns=round(a * 1e9), t_end_ns=round(b * 1e9), n_samples=10,
                     u_mps=20.0, v_mps=-3.0, speed_mps=20.2, dir_deg=261.0,
                     sigma_u_mps=0.5, sigma_v_mps=0.5, sigma_speed_mps=0.5,
                     sigma_dir_deg=1.0, quality="good")


def test_report_floor_is_the_closed_form_over_the_selected_layers():
    t_ns, sonde, air = _truth()
    truth = TruthSeries(t_ns=t_ns, wind_uv=air, sonde_uv=sonde, h_m=5.0 * t_ns / 1e9,
                        launched=np.ones(len(t_ns), dtype=bool))
    tab = layer_table([_layer_wind(k, a, b) for k, (a, b) in enumerate(LAYERS_S)], truth)
    expect = []
    for a, b in LAYERS_S:
        n = int(round((b - a) * RATE_HZ)) + 1
        expect.append([A_U * _discrete_sin_mean(a, n, 0.01, OMEGA, PHI).imag,
                       A_V * _discrete_sin_mean(a, n, 0.01, OMEGA, 0.0).real])
    e = np.array(expect)
    every = report._pooled_floor([tab], lambda t: np.ones(len(t), dtype=bool))
    assert every == pytest.approx(math.sqrt(np.mean(0.5 * (e**2).sum(axis=1))), abs=1e-12)
    first = report._pooled_floor([tab], lambda t: np.arange(len(t)) == 0)
    assert first == pytest.approx(math.sqrt(0.5 * (e[0]**2).sum()), abs=1e-12)
    assert report._with_floor(0.04, first) == pytest.approx(math.hypot(0.04, first))


def test_outage_benchmark_pools_the_floor_over_the_same_layers():
    bench = load_benchmark("gnss_outage")
    a = dict(err_u=[0.3, 0.0], err_v=[0.4, 0.0], sigma_u=[1.0, 1.0], sigma_v=[1.0, 1.0],
             quality=["good", "good"], bound=[0.03, 0.04], floor_u=[0.1, -0.1],
             floor_v=[0.1, 0.1], floor=[0.1, 0.1])
    b = dict(a, floor_u=[0.3, 0.0], floor_v=[0.0, 0.0])
    s = bench.summarize([a, b])
    # floor: (0.02 + 0.02 + 0.09 + 0) / (2 * 4) -> sqrt(0.01625)
    assert s["floor"] == pytest.approx(math.sqrt(0.13 / 8))
    assert s["bound_floor"] == pytest.approx(math.hypot(s["rms_bound"], s["floor"]))
    assert s["ratio_floor"] == pytest.approx(s["rms_err"] / s["bound_floor"])
    assert s["ratio_floor"] < s["ratio"]
    # records without the floor keep the plain bound and leave the floor out (NaN)
    old = {k: v for k, v in a.items() if not k.startswith("floor")}
    s_old = bench.summarize([old])
    assert math.isnan(s_old["floor"]) and math.isfinite(s_old["ratio"])


def test_floor_benchmark_flies_the_simulators_truth():
    """The trajectory ``air_floor.py`` averages is the simulator's own truth (same streams)."""
    from inswind.scenarios.bound_run import scenario_trajectory
    from inswind.scenarios.catalog import get_scenario
    from inswind.scenarios.simulate import simulate_scenario

    fl = simulate_scenario("gnss_clean", 3, duration_s=150.0)
    traj, _ = scenario_trajectory(get_scenario("gnss_clean").with_overrides(duration_s=150.0),
                                  3)
    v = np.array([s.v_n_mps for s in fl.truth])
    w = np.array([s.wind_n_mps for s in fl.truth])
    np.testing.assert_array_equal(v, np.asarray(traj.v_n)[::10][: len(v)])
    np.testing.assert_array_equal(w, np.asarray(traj.wind_n)[::10][: len(w)])
    floor = load_benchmark("air_floor").flight_floor("gnss_clean", 3, duration_s=400.0)
    d = floor["d_uv"]
    # parts add up: (sonde - balloon) + (balloon - air) = sonde - air
    np.testing.assert_allclose(floor["d_swing_uv"] + floor["d_balloon_uv"], d, atol=1e-12)
    assert len(d) >= 4 and np.all(np.isfinite(d))
    # the layer builder's plain mean of the true sonde velocity minus the floor is the
    # evaluation's layer-mean air over the same span
    traj4, _ = scenario_trajectory(get_scenario("gnss_clean").with_overrides(duration_s=400.0),
                                   3)
    t_ns = np.round(np.asarray(traj4.t_s)[::10] * 1e9).astype(np.int64)
    air, _ = layer_truth_means(floor["t_start_ns"], floor["t_end_ns"], t_ns,
                               np.asarray(traj4.wind_n)[::10])
    np.testing.assert_allclose(floor["layer_mean_sonde_uv"] - d, air, atol=1e-9)
    assert np.all(floor["model_sigma"] > 0)


def test_bound_command_states_the_flights_air_floor(capsys):
    from inswind.cli import main
    from inswind.scenarios.bound_run import scenario_trajectory, trajectory_air_floor
    from inswind.scenarios.catalog import get_scenario

    argv = ["bound", "--sensors", "tactical", "--calibration", "factory", "--aiding",
            "baro,mag,gnss", "--scenario", "gnss_clean", "--duration", "300", "--prelaunch",
            "30", "--times", "60,300", "--seed", "2"]
    assert main(argv + ["--json"]) == 0
    assert "air_floor_mps" not in json.loads(capsys.readouterr().out)
    assert main(argv + ["--json", "--air-floor"]) == 0
    got = json.loads(capsys.readouterr().out)
    spec = get_scenario("gnss_clean").with_overrides(duration_s=300.0, prelaunch_s=30.0)
    traj, _ = scenario_trajectory(spec, 2)
    assert got["air_floor_mps"] == pytest.approx(
        air_floor_rms(trajectory_air_floor(traj)["d_uv"]), rel=1e-12)
    assert 0.01 < got["air_floor_mps"] < 2.0
    assert main(argv + ["--air-floor"]) == 0
    text = capsys.readouterr().out
    comp = math.sqrt(0.5 * (got["smoother_e"][1] ** 2 + got["smoother_n"][1] ** 2))
    assert "air floor" in text and f"{math.hypot(comp, got['air_floor_mps']):.3g}" in text


def test_evaluation_report_states_the_floor_beside_the_plain_bound():
    """Layers off by 1 m/s from the air, the true sonde off the air by a constant (0.3, 0.4)
    m/s (floor sqrt((0.09 + 0.16) / 2)), a flat component bound of 2 m/s: the bound table
    keeps ratio 1 / 2 and adds floor, sqrt(4 + floor^2) and the ratio against it."""
    from inswind.scenarios import evaluation as ev

    t_s = np.arange(0.0, 4000.0, 0.1)
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    air = np.zeros((len(t_s), 2))
    truth = TruthSeries(t_ns=t_ns, wind_uv=air, sonde_uv=air + np.array([0.3, 0.4]),
                        h_m=5.0 * t_s, launched=np.ones(len(t_s), dtype=bool))
    lay = [LayerWind(estimator="fgo", kind="height", index=k, z_bottom_m=150.0 * k,
                     z_top_m=150.0 * (k + 1), p_bottom_pa=9e4, p_top_pa=8.9e4,
                     t_start_ns=round((10.0 + 30.0 * k) * 1e9),
                     t_end_ns=round((40.0 + 30.0 * k) * 1e9), n_samples=300, u_mps=1.0,
                     v_mps=1.0, speed_mps=math.sqrt(2.0), dir_deg=225.0, sigma_u_mps=1.0,
                     sigma_v_mps=1.0, sigma_speed_mps=1.0, sigma_dir_deg=40.0,
                     quality="good") for k in range(120)]
    run = ev.RunSpec("table2_30mps_090", 1, "tactical", "none", estimators=("fgo",))
    res = ev.FlightResult(run=run, tables={"fgo": ev.layer_table(lay, truth)})
    times = list(np.arange(0.0, 3630.0, 30.0))
    res.bounds = {"fgo": {"aiding": "baro,mag", "kind": "smoother", "times_s": times,
                          "sigma_e": [2.0] * len(times), "sigma_n": [2.0] * len(times),
                          "error": None}}
    cfg = ev.EvalConfig(scenarios=("table2_30mps_090",), seeds=(1,), modes=(),
                        grades=("tactical",), grade_seeds=(1,), estimators=("fgo",),
                        plots=False)
    rep = ev.build_report(cfg, [res], command="test", wall_s=1.0, out_dir=None)
    (row,) = rep.summary["bound"]
    floor = math.sqrt(0.25 / 2)
    np.testing.assert_allclose(row["ratio"], 0.5)
    np.testing.assert_allclose(row["air_floor"], floor, rtol=1e-9)
    np.testing.assert_allclose(row["bound_with_air_floor"], math.hypot(2.0, floor), rtol=1e-9)
    np.testing.assert_allclose(row["ratio_with_air_floor"], 1.0 / math.hypot(2.0, floor),
                               rtol=1e-9)
    assert "bound with air floor (m/s)" in rep.markdown and "bound 1-sigma (m/s)" in rep.markdown


def test_tracking_benchmark_pools_seeds_as_computed_by_hand():
    bench = load_benchmark("tracking_elevation")
    # bin 0: seed 1 layers 1, 3 (mean 2), seed 2 layer 5 -> pooled mean 3, per-seed 2 and 5:
    # sd sqrt(4.5) = 2.12; bin 2 only seed 1
    rows = {"radar": {0: {1: [1.0, 3.0], 2: [5.0]}, 2: {1: [0.5]}}}
    text = bench.table(rows, [1, 2], markdown=True)
    assert "| radar | 3.00 ± 2.12 [3] | - | 0.50 [1] | - |" in text
    assert "seeds 1,2" in text
