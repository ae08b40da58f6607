"""Sensor error models against datasheet numbers and closed-form Allan deviations.

Independent numbers used here: the datasheets (ADXL345 290/430 ug/sqrt(Hz), 0.75/1.1 LSB at
3.9 mg/LSB, 128 LSB/g; L3G4200D 0.03 dps/sqrt(Hz), 17.5 mdps/digit; HMC5883L 1090 LSB/Ga,
2 mG; MS5611 0.012 mbar), the physics note's ARW per grade, and Allan variances computed
here from the autocorrelation definition (not from the module's closed forms).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import quad

from inswind.models import allan, sensors
from inswind.models.sensors import (
    PAPER_IMPLIED,
    PRESETS,
    ScalarErrorModel,
    ScalarSpec,
    SensorModelError,
    TriadErrorModel,
    TriadSpec,
)

G = 9.80665
DEG = math.pi / 180.0


def _quiet(spec: TriadSpec, **kw: object) -> TriadSpec:
    """A spec with every error switched off, then the given ones set."""
    base = dict(lsb=0.0, noise_density=0.0, noise_density_axes=None, turn_on_bias_sigma=0.0,
                turn_on_bias_sigma_axes=None, bias_instability_sigma=0.0, bias_rw_density=0.0,
                scale_factor_sigma=0.0, misalignment_sigma_rad=0.0, nonlinearity_fs=0.0,
                bias_tempco_per_k=0.0, sf_tempco_per_k=0.0)
    base.update(kw)
    return replace(spec, **base)  # type: ignore[arg-type]


def _static(spec: TriadSpec, n: int, seed: int, calibration: str = "ground_calibrated",
            x: np.ndarray | None = None) -> np.ndarray:
    model = TriadErrorModel(spec, calibration=calibration,  # type: ignore[arg-type]
                            rng=np.random.default_rng(seed))
    x_true = np.zeros((n, 3)) if x is None else np.broadcast_to(x, (n, 3))
    return model.measure(x_true, None, np.random.default_rng(seed + 1))


def _gm_adev_from_autocorrelation(tau: float, sigma: float, tau_c: float) -> float:
    """AVAR = E[ybar1^2] - E[ybar1 ybar2] for R(u) = sigma^2 exp(-|u|/tau_c), by quadrature."""
    r = lambda u: sigma**2 * math.exp(-abs(u) / tau_c)  # noqa: E731
    e11 = 2.0 / tau**2 * quad(lambda u: (tau - u) * r(u), 0.0, tau)[0]
    e12 = (quad(lambda u: u * r(u), 0.0, tau)[0]
           + quad(lambda u: (2 * tau - u) * r(u), tau, 2 * tau)[0]) / tau**2
    return math.sqrt(e11 - e12)


# --- Allan helper --------------------------------------------------------------------------
def test_gauss_markov_closed_form_matches_autocorrelation_definition() -> None:
    for tau in (0.2, 1.0, 1.9, 7.0, 40.0):
        ref = _gm_adev_from_autocorrelation(tau, 2.0, 3.0)
        assert allan.gauss_markov_adev(tau, 2.0, 3.0) == pytest.approx(ref, rel=1e-9)
    # the peak that maps a datasheet bias stability: brute-force search over a fine grid
    x = np.linspace(0.5, 5.0, 450001)
    ad = allan.gauss_markov_adev(x, 1.0, 1.0)
    assert x[np.argmax(ad)] == pytest.approx(allan.GM_TAU_PEAK_FACTOR, abs=2e-5)
    assert ad.max() == pytest.approx(allan.GM_ADEV_PEAK_FACTOR, rel=1e-9)
    sigma, tau_c = allan.gauss_markov_from_bias_instability(0.01, 100.0)
    assert allan.gauss_markov_adev(100.0, sigma, tau_c) == pytest.approx(0.01, rel=1e-6)


def test_overlapping_adev_of_white_sequence() -> None:
    # i.i.d. samples of sigma s at rate f: ADEV(tau) = s / sqrt(tau f) (variance of a mean)
    rng = np.random.default_rng(7)
    y = rng.standard_normal((200_000, 2)) * 3.0
    taus, ad = allan.overlapping_adev(y, 50.0, [0.02, 1.0, 10.0])
    np.testing.assert_allclose(taus, [0.02, 1.0, 10.0])
    expect = np.repeat((3.0 / np.sqrt(taus * 50.0))[:, None], 2, axis=1)
    np.testing.assert_allclose(ad, expect, rtol=0.06)


# --- white noise, bias instability, random walk via Allan deviation ------------------------
def test_gyro_and_accel_noise_density_from_adev_paper_parts() -> None:
    fs = 100.0
    gyro = PRESETS["paper"].gyro
    y = _static(gyro, 120_000, seed=11)  # 20 min
    _, ad = allan.overlapping_adev(y, fs, [0.1, 1.0])
    n_dps = ad / DEG * np.sqrt([[0.1], [1.0]])
    np.testing.assert_allclose(n_dps, 0.03, rtol=0.10)      # L3G4200D Rn 0.03 dps/sqrt(Hz)
    assert sensors.arw_deg_per_sqrt_h(gyro) == pytest.approx(1.8)  # physics note

    accel = replace(PRESETS["paper"].accel, lsb=0.0)  # quantisation off: the bare noise
    y = _static(accel, 120_000, seed=12)
    _, ad = allan.overlapping_adev(y, fs, [1.0])
    np.testing.assert_allclose(ad[0] / (1e-6 * G), [290.0, 290.0, 430.0], rtol=0.10)


@pytest.mark.parametrize(("preset", "arw"), [("consumer", 0.84), ("tactical", 0.04),
                                             ("navigation", 0.002), ("industrial", 0.34)])
def test_gyro_arw_per_grade(preset: str, arw: float) -> None:
    """ARW of each grade: physics note (0.84, 0.04, 0.002) or datasheet (ADIS16470 0.34)."""
    gyro = PRESETS[preset].gyro
    assert sensors.arw_deg_per_sqrt_h(gyro) == pytest.approx(arw, rel=1e-9)
    y = _static(_quiet(gyro, noise_density=gyro.noise_density), 60_000, seed=13)
    _, ad = allan.overlapping_adev(y, gyro.odr_hz, [1.0])
    np.testing.assert_allclose(ad[0] / (DEG / 60.0), arw, rtol=0.10)


def test_gauss_markov_bias_allan_bump() -> None:
    sigma, tau_c, fs = 1e-3, 20.0, 10.0
    spec = TriadSpec("gm", full_scale=math.inf, lsb=0.0, noise_density=1e-6,
                     turn_on_bias_sigma=0.0, bias_instability_sigma=sigma, bias_tau_s=tau_c,
                     odr_hz=fs)
    y = _static(spec, 6 * 3600 * 10, seed=21)  # 6 h; Monte Carlo spread <= 2.5 % at 150 s
    taus = [5.0, 38.0, 150.0]
    _, ad = allan.overlapping_adev(y, fs, taus)
    ref = [_gm_adev_from_autocorrelation(t, sigma, tau_c) for t in taus]
    np.testing.assert_allclose(ad.mean(axis=1), ref, rtol=0.10)
    # and the peak value is 0.6174 sigma, near tau = 1.89 tau_c = 38 s
    assert ad.mean(axis=1)[1] == pytest.approx(0.6174 * sigma, rel=0.10)


def test_bias_random_walk_allan_slope() -> None:
    k, fs = 1e-5, 10.0
    spec = TriadSpec("rw", full_scale=math.inf, lsb=0.0, noise_density=0.0,
                     turn_on_bias_sigma=0.0, bias_instability_sigma=0.0, bias_tau_s=1.0,
                     bias_rw_density=k, odr_hz=fs)
    y = _static(spec, 4 * 3600 * 10, seed=22)
    _, ad = allan.overlapping_adev(y, fs, [10.0, 100.0, 300.0])
    ref = k * np.sqrt(np.array([10.0, 100.0, 300.0]) / 3.0)  # K sqrt(tau/3), IEEE 952
    np.testing.assert_allclose(ad.mean(axis=1)[:2], ref[:2], rtol=0.10)
    assert ad.mean(axis=1)[2] == pytest.approx(ref[2], rel=0.15)


def test_preset_bias_instability_maps_to_datasheet_allan_minimum() -> None:
    gyro = PRESETS["industrial"].gyro  # ADIS16470: 8 deg/h in-run bias stability
    assert sensors.bias_instability_deg_per_h(gyro) == pytest.approx(8.0)
    peak = allan.gauss_markov_adev(gyro.bias_tau_s * 1.8926, gyro.bias_instability_sigma,
                                   gyro.bias_tau_s)
    assert peak / (DEG / 3600.0) == pytest.approx(8.0, rel=1e-4)


# --- quantisation and saturation -----------------------------------------------------------
@pytest.mark.parametrize("which", ["accel", "gyro", "mag"])
def test_outputs_are_integer_multiples_of_lsb(which: str) -> None:
    spec = getattr(PRESETS["paper"], which)
    x = np.array([0.3, -0.2, 0.1]) * spec.full_scale
    y = _static(spec, 5000, seed=31, calibration="none", x=x)
    k = y / spec.lsb
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    assert np.unique(k).size > 10


def test_saturation_clips_to_full_scale() -> None:
    spec = PRESETS["paper"].accel
    n = 1000
    x = np.zeros((n, 3))
    x[: n // 2, 0] = 10.0 * G
    x[n // 2 :, 0] = -10.0 * G
    x[:, 1] = 5.0 * G
    x[:, 2] = -4.5 * G
    model = TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(1))
    y = model.measure(x, None, np.random.default_rng(2))
    fs, lsb = 4.0 * G, G / 128.0
    assert np.all(np.abs(y[: n // 2, 0] - fs) <= lsb)
    assert np.all(np.abs(y[n // 2 :, 0] + fs) <= lsb)
    assert np.all(np.abs(y[:, 1] - fs) <= lsb)
    assert np.all(np.abs(y[:, 2] + fs) <= lsb)


# --- datasheet values of the paper's parts -------------------------------------------------
def test_paper_preset_datasheet_numbers() -> None:
    suite = PRESETS["paper"]
    assert G / suite.accel.lsb == pytest.approx(128.0)          # ADXL345 128 LSB/g at +/-4 g
    assert suite.gyro.lsb / DEG == pytest.approx(17.5e-3)        # L3G4200D 17.5 mdps/digit
    assert suite.gyro.turn_on_bias_sigma / DEG == pytest.approx(15.0)
    assert 1e-4 / suite.mag.lsb == pytest.approx(1090.0)         # HMC5883L 1090 LSB/Ga
    # ADXL345 noise "0.75 LSB rms (x, y), 1.1 LSB (z)" at 100 Hz, in 3.9 mg (1/256 g) LSBs
    y = _static(replace(suite.accel, lsb=0.0), 60_000, seed=41)
    np.testing.assert_allclose(y.std(axis=0) / (G / 256.0), [0.75, 0.75, 1.1], rtol=0.05)
    # HMC5883L noise floor 2 mG per sample (quantisation at 0.92 mG adds lsb^2/12)
    y = _static(suite.mag, 20_000, seed=42, x=np.array([2e-5, 0.0, -4e-5]))
    expect = math.sqrt((2e-3 * 1e-4) ** 2 + suite.mag.lsb**2 / 12.0)
    np.testing.assert_allclose(y.std(axis=0), expect, rtol=0.05)


def test_paper_implied_suite() -> None:
    acc = PAPER_IMPLIED.accel
    y = _static(acc, 100_000, seed=51, calibration="none", x=np.array([0.0, 0.0, G]))
    means = y.reshape(-1, 10, 3).mean(axis=1)          # 10 Hz samples
    sigma_10hz = 0.75 * G / 128.0                       # 0.75 LSB x 7.8 mg = 5.9 mg
    np.testing.assert_allclose(means.std(axis=0), sigma_10hz, rtol=0.05)
    np.testing.assert_allclose(means.mean(axis=0), [0.0, 0.0, G], atol=5 * sigma_10hz / 100)
    w = np.random.default_rng(3).standard_normal((500, 3))
    for spec in (PAPER_IMPLIED.gyro, PAPER_IMPLIED.mag):
        model = TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(4))
        np.testing.assert_array_equal(model.measure(w, np.full(500, 220.0),
                                                    np.random.default_rng(5)), w)
    p = np.linspace(500.0, 101325.0, 50)
    baro = ScalarErrorModel(PAPER_IMPLIED.baro, calibration="none", rng=np.random.default_rng(6))
    np.testing.assert_array_equal(baro.measure(p, None, np.random.default_rng(7)), p)


# --- calibration ---------------------------------------------------------------------------
def test_ground_calibration_removes_constant_errors() -> None:
    spec = PRESETS["paper"].gyro
    model = TriadErrorModel(spec, calibration="ground_calibrated", rng=np.random.default_rng(8))
    c = model.constant_errors
    assert not np.any(c.bias) and not np.any(c.scale_factor) and not np.any(c.misalignment)
    assert np.any(c.bias_tempco) and np.any(c.k2)  # kept: one-temperature calibration
    y = model.measure(np.zeros((6000, 3)), None, np.random.default_rng(9))
    # mean of 60 s: white noise 0.03/sqrt(60) dps plus the GM bias (sigma 0.0162 dps)
    assert np.all(np.abs(y.mean(axis=0)) < 0.1 * DEG)
    with pytest.raises(ValueError):
        c.bias[0] = 1.0  # read-only view


def test_uncalibrated_draws_have_stated_sigmas() -> None:
    spec = PRESETS["paper"].accel
    n = 800
    draws = [TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(s))
             .constant_errors for s in range(n)]
    bias = np.array([d.bias for d in draws])
    sf = np.array([d.scale_factor for d in draws])
    off = np.array([d.misalignment[~np.eye(3, dtype=bool)] for d in draws])
    np.testing.assert_allclose(bias.std(axis=0) / (1e-3 * G), [50.0, 50.0, 250.0 / 3], rtol=0.10)
    np.testing.assert_allclose(sf.std(axis=0), 0.01, rtol=0.10)     # +/-1 %
    np.testing.assert_allclose(off.std(), 0.01, rtol=0.10)          # cross-axis 1 %
    assert np.all(np.abs(bias.mean(axis=0)) < 4 * 50e-3 * G / math.sqrt(n))
    d = np.array([m.misalignment.diagonal() for m in draws])
    assert not np.any(d)


def test_measurement_equation_with_constant_errors() -> None:
    spec = _quiet(PRESETS["paper"].accel, turn_on_bias_sigma=0.5, scale_factor_sigma=0.02,
                  misalignment_sigma_rad=0.01, nonlinearity_fs=0.005, bias_tempco_per_k=0.01,
                  sf_tempco_per_k=1e-3)
    model = TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(10))
    c = model.constant_errors
    x = np.array([[1.0, -2.0, 9.0], [3.0, 0.5, -7.0]])
    t = np.array([298.15, 258.15])
    y = model.measure(x, t, np.random.default_rng(11))
    for i in range(2):
        dT = t[i] - 298.15
        T = np.eye(3) + np.diag(c.scale_factor + c.sf_tempco * dT) + c.misalignment
        expect = T @ x[i] + c.k2 * x[i] ** 2 + c.bias + c.bias_tempco * dT
        np.testing.assert_allclose(y[i], expect, rtol=1e-12, atol=1e-12)
    assert abs(c.k2[0]) * spec.full_scale**2 < 5 * 0.005 * spec.full_scale


def test_calibration_is_explicit() -> None:
    spec = PRESETS["paper"].gyro
    with pytest.raises(TypeError):
        TriadErrorModel(spec, rng=np.random.default_rng(0))  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        ScalarErrorModel(PRESETS["paper"].baro, rng=np.random.default_rng(0))  # type: ignore[call-arg]
    with pytest.raises(SensorModelError):
        TriadErrorModel(spec, calibration="tumbled", rng=np.random.default_rng(0))  # type: ignore[arg-type]


def test_factory_calibration_draws_the_residual_sigmas() -> None:
    """``"factory"``: the constant errors are drawn with the per-unit calibration's
    residual sigmas (ADXL345: 5 mg offset on every axis, 0.1 % sensitivity, 1 mrad
    cross-axis, FACTORY_RESIDUALS), from the same random stream as ``"none"`` (the draws
    are the uncalibrated ones scaled), and the rest of the model is unchanged."""
    spec = PRESETS["paper"].accel
    n = 800
    fac = [TriadErrorModel(spec, calibration="factory", rng=np.random.default_rng(s))
           .constant_errors for s in range(n)]
    raw = [TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(s))
           .constant_errors for s in range(n)]
    bias = np.array([d.bias for d in fac])
    np.testing.assert_allclose(bias.std(axis=0) / (1e-3 * G), 5.0, rtol=0.10)
    np.testing.assert_allclose(np.array([d.scale_factor for d in fac]).std(), 1e-3, rtol=0.1)
    np.testing.assert_allclose(bias[:, 0] / np.array([d.bias[0] for d in raw]), 5.0 / 50.0)
    for f, r in zip(fac[:20], raw[:20], strict=True):
        np.testing.assert_array_equal(f.k2, r.k2)
        np.testing.assert_array_equal(f.bias_tempco, r.bias_tempco)
        np.testing.assert_array_equal(f.gm_initial, r.gm_initial)


def test_residual_spec_per_calibration() -> None:
    """What each calibration leaves of the constant errors: the datasheet (none), nothing
    (ground), the FACTORY_RESIDUALS entry or, for a part that the factory already
    calibrates (the HG4930's datasheet is post-calibration), the datasheet."""
    acc = PRESETS["paper"].accel
    assert sensors.residual_spec(acc, "none") is acc
    g = sensors.residual_spec(acc, "ground_calibrated")
    assert g.turn_on_bias_sigma == g.scale_factor_sigma == g.misalignment_sigma_rad == 0.0
    assert g.turn_on_bias_sigma_axes is None and g.noise_density == acc.noise_density
    f = sensors.residual_spec(acc, "factory")
    assert f.turn_on_bias_sigma == pytest.approx(5e-3 * G) and f.turn_on_bias_sigma_axes is None
    tac = PRESETS["tactical"].gyro
    assert sensors.residual_spec(tac, "factory") == tac
    for suite in PRESETS.values():
        for cal in sensors.CALIBRATIONS:
            r = sensors.residual_suite(suite, cal)
            for t in ("accel", "gyro", "mag"):
                a, b = getattr(r, t), getattr(suite, t)
                assert a.scale_factor_sigma <= b.scale_factor_sigma
                assert a.turn_on_bias_sigma <= b.turn_on_bias_sigma
    gc = sensors.residual_suite(PRESETS["paper"], "ground_calibrated")
    assert gc.baro.turn_on_bias_sigma == 0
    for name in sensors.FACTORY_RESIDUALS:  # every entry names a preset part
        assert any(name in (getattr(s, t).name for t in ("accel", "gyro", "mag"))
                   for s in PRESETS.values())
    with pytest.raises(SensorModelError):
        sensors.residual_spec(acc, "tumbled")  # type: ignore[arg-type]


# --- determinism, state, sampling, speed ---------------------------------------------------
def test_same_seed_same_output() -> None:
    spec = PRESETS["consumer"].gyro
    x = np.random.default_rng(0).standard_normal((2000, 3))
    t = np.full(2000, 270.0)
    runs = []
    for seed in (5, 5, 6):
        m = TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(seed))
        runs.append(m.measure(x, t, np.random.default_rng(seed + 100)))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_gauss_markov_state_carries_across_calls() -> None:
    """Sample-by-sample calls give the same process as one call: lag-1 correlation phi."""
    tau_c, fs = 0.05, 100.0
    phi = math.exp(-1.0 / (fs * tau_c))                      # 0.819
    spec = TriadSpec("gm", full_scale=math.inf, lsb=0.0, noise_density=0.0,
                     turn_on_bias_sigma=0.0, bias_instability_sigma=1.0, bias_tau_s=tau_c,
                     odr_hz=fs)
    model = TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(1))
    rng = np.random.default_rng(2)
    y = np.vstack([model.measure(np.zeros((1, 3)), None, rng) for _ in range(4000)])
    np.testing.assert_allclose(y[0], model.constant_errors.gm_initial * phi, atol=3.0)
    r1 = np.mean(y[1:] * y[:-1]) / np.mean(y * y)
    assert r1 == pytest.approx(phi, abs=0.05)                # phi^2 = 0.67 if the state slipped
    assert np.std(y) == pytest.approx(1.0, rel=0.08)         # stationary sigma


def test_block_average_decimation() -> None:
    spec = _quiet(PRESETS["paper"].mag)            # error-free but odr 10 Hz
    model = TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(1))
    x = np.random.default_rng(2).standard_normal((1000, 3)) * 3e-5  # tesla, below 1.88 G
    y = model.measure(x, np.full(1000, 250.0), np.random.default_rng(3), truth_rate_hz=100.0)
    np.testing.assert_allclose(y, x.reshape(100, 10, 3).mean(axis=1), rtol=1e-12)
    with pytest.raises(SensorModelError):
        model.measure(x, None, np.random.default_rng(3), truth_rate_hz=75.0)


def test_measure_390k_samples_is_reproducible() -> None:
    """An hour of 100 Hz samples (plus pre-launch) in one call, the same for the same
    generator (its speed target, < 1 s, is measured by ``benchmarks/hot_paths.py``)."""
    x = np.zeros((390_000, 3))
    t = np.full(390_000, 280.0)
    a, b = (TriadErrorModel(PRESETS["paper"].gyro, calibration="none",
                            rng=np.random.default_rng(1)).measure(x, t, np.random.default_rng(2))
            for _ in range(2))
    assert a.shape == (390_000, 3) and np.array_equal(a, b)


# --- scalar sensors ------------------------------------------------------------------------
def test_barometer_ms5611() -> None:
    spec = PRESETS["paper"].baro
    p = np.full(40_000, 50_000.3)
    m = ScalarErrorModel(spec, calibration="ground_calibrated", rng=np.random.default_rng(1))
    assert m.constant_errors.bias == 0.0
    y = m.measure(p, None, np.random.default_rng(2))
    np.testing.assert_allclose(y, np.round(y))                      # 0.01 mbar = 1 Pa steps
    expect = math.sqrt(1.2**2 + 1.0 / 12.0)                        # 0.012 mbar rms + LSB/sqrt(12)
    assert y.std() == pytest.approx(expect, rel=0.05)
    assert abs(y.mean() - 50_000.3) < 0.05
    low = m.measure(np.array([400.0, 101_325.0, 130_000.0]), None, np.random.default_rng(3))
    assert low[0] == 1000.0 and low[2] == 120_000.0                 # 10..1200 mbar range
    biases = [ScalarErrorModel(spec, calibration="none", rng=np.random.default_rng(s))
              .constant_errors.bias for s in range(600)]
    assert np.std(biases) == pytest.approx(50.0, rel=0.10)          # +/-1.5 mbar as 3 sigma


def test_presets_have_the_expected_keys_and_sources() -> None:
    assert list(PRESETS) == ["paper", "consumer", "industrial", "tactical", "navigation"]
    assert sensors.get_suite("paper_implied") is PAPER_IMPLIED
    for suite in sensors.ALL_SUITES.values():
        for spec in (suite.accel, suite.gyro, suite.mag, suite.baro, suite.temp):
            assert spec.source and spec.source != "..."
    with pytest.raises(SensorModelError):
        sensors.get_suite("hg1700")


def test_datasheet_to_noise_mapping_closed_forms() -> None:
    """The one datasheet-to-noise mapping (graph, raw INS covariance and bound use it):
    a hand-worked spec. N = 1e-3 unit/sqrt(Hz), lsb = 0.012, 100 Hz: PSD = 1e-6 +
    0.012^2 / 1200 = 1.12e-6; one sample: sqrt(1e-6 * 100 + 0.012^2 / 12) =
    sqrt(1.12e-4); Gauss-Markov sigma 0.01, tau 100 s: drive 2 * 1e-4 / 100 = 2e-6."""
    spec = TriadSpec(name="hand", full_scale=math.inf, lsb=0.012, noise_density=1e-3,
                     turn_on_bias_sigma=0.0, bias_instability_sigma=0.01, bias_tau_s=100.0,
                     odr_hz=100.0)
    np.testing.assert_allclose(spec.white_psd_xyz(), 1.12e-6, rtol=1e-12)
    np.testing.assert_allclose(spec.white_density_xyz(), math.sqrt(1.12e-6), rtol=1e-12)
    np.testing.assert_allclose(spec.sample_sigma_xyz(), math.sqrt(1.12e-4), rtol=1e-12)
    assert spec.gm_drive_psd() == pytest.approx(2e-6, rel=1e-12)
    assert replace(spec, bias_instability_sigma=0.0).gm_drive_psd() == 0.0
    baro = ScalarSpec(name="hand", full_scale_min=1000.0, full_scale_max=120000.0, lsb=1.0,
                      noise_sigma=1.5, turn_on_bias_sigma=0.0)
    assert baro.sample_sigma() == pytest.approx(math.sqrt(2.25 + 1.0 / 12.0), rel=1e-12)


def test_flicker_bank_has_a_flat_allan_floor_at_the_datasheet_minimum() -> None:
    """Closed forms: the bank's Allan deviation (root-sum-square of its terms' Gauss-Markov
    closed forms) equals the bias instability at the Allan minimum's time and stays within
    10 % of it out to 2 h, where one Gauss-Markov term of the same minimum has fallen to a
    third of it (its ADEV falls as 1/sqrt(tau) beyond the peak)."""
    bi, tau_min = 1e-3, 300.0
    tau_c, sig = allan.flicker_gm_bank(bi, tau_min, sensors.FLICKER_TAU_MAX_S)
    assert np.all(np.diff(np.log(tau_c)) == pytest.approx(math.log(4.0)))
    tau = np.array([tau_min, 1000.0, 3000.0, 7200.0])
    adev = np.sqrt(sum(allan.gauss_markov_adev(tau, sig, t) ** 2 for t in tau_c))
    assert adev[0] == pytest.approx(bi, rel=1e-12)
    assert np.all(np.abs(adev / bi - 1.0) < 0.10)
    s_gm, t_gm = allan.gauss_markov_from_bias_instability(bi, tau_min)
    assert allan.gauss_markov_adev(7200.0, s_gm, t_gm) < 0.35 * bi


def test_flicker_bias_model_draws_the_flat_floor_and_leaves_other_draws_alone() -> None:
    """Monte Carlo of the simulator's flicker option on a noise-free gyro with only a bias
    instability (BI 1e-4 rad/s, minimum at 100 s, 10 Hz, 8 h): the record's overlapping
    ADEV is at BI at 100 s and still near it at 1000 s, where the Gauss-Markov model is at
    0.51 BI (closed form); the constant draws (bias, scale factor) are the same with
    either model."""
    s_gm, t_gm = allan.gauss_markov_from_bias_instability(1e-4, 100.0)
    spec = _quiet(PRESETS["tactical"].gyro, bias_instability_sigma=s_gm, bias_tau_s=t_gm,
                  odr_hz=10.0, turn_on_bias_sigma=1e-3, full_scale=math.inf)
    n = int(8 * 3600 * spec.odr_hz)
    out = {}
    for model in ("gauss_markov", "flicker"):
        rng = np.random.default_rng(7)
        tm = TriadErrorModel(spec, calibration="none", rng=rng, bias_instability=model)
        y = tm.measure(np.zeros((n, 3)), None, rng) - tm.constant_errors.bias
        out[model] = (tm.constant_errors.bias, np.array(
            [allan.overlapping_adev(y[:, i], spec.odr_hz, [100.0, 1000.0])[1] for i in range(3)]))
    np.testing.assert_array_equal(out["flicker"][0], out["gauss_markov"][0])
    fl, gm = out["flicker"][1], out["gauss_markov"][1]
    assert np.mean(fl[:, 0]) == pytest.approx(1e-4, rel=0.10)
    assert np.mean(fl[:, 1]) == pytest.approx(1e-4, rel=0.25)
    assert np.mean(gm[:, 1]) == pytest.approx(
        float(allan.gauss_markov_adev(1000.0, s_gm, t_gm)), rel=0.25)
    assert float(allan.gauss_markov_adev(1000.0, s_gm, t_gm)) < 0.55e-4
    with pytest.raises(SensorModelError):
        TriadErrorModel(spec, calibration="none", rng=np.random.default_rng(1),
                        bias_instability="pink")  # type: ignore[arg-type]
