"""The graph's in-run bias model (FactorGraphConfig.graph.bias_model) against the datasheet's
flat bias-instability floor, in closed form.

A real MEMS/FOG bias has a flicker floor: its Allan deviation stays near the datasheet
bias instability ``B`` from the Allan minimum ``tau_min`` out to hours. The datasheet's
single Gauss-Markov term (``sigma_GM = B / 0.6174``, ``tau = tau_min / 1.8926``, the
published peak of the Gauss-Markov Allan curve, [IEEE952] Annex C, [ElSheimy2008]) falls
below that floor beyond ``tau_min``. ``"flicker_envelope"`` must (1) keep the datasheet's
driving PSD ``2 sigma_GM^2 / tau``, (2) reach ``B`` at the flight horizon, (3) stay at or
above ``B`` on ``[tau_min, horizon]`` and (4) never fall below the datasheet term's Allan
deviation or its variance growth; the graph's bias factor must carry exactly that
process. The Allan variance is written out here from the autocorrelation
``sigma^2 exp(-|t| / T)``, independently of inswind.models.allan.
"""

from __future__ import annotations

import dataclasses
import math

import gtsam
import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar
from test_fgo import synthetic_flight

from inswind.estimators.fgo import (
    BIAS_FLICKER_HORIZON_S,
    IMU_AXIS_KEY,
    FactorGraphConfig,
    GraphBuilder,
    GraphConfig,
    SensorNoise,
    in_run_bias_gm,
    replace_path,
)
from inswind.models.sensors import get_suite


def _avar_gm(t: np.ndarray | float, sigma: float, T: float) -> np.ndarray:
    """Allan variance of a stationary first-order Gauss-Markov process."""
    x = np.asarray(t, dtype=float) / T
    return 2 * sigma**2 / x * (1 - (3 - 4 * np.exp(-x) + np.exp(-2 * x)) / (2 * x))


_peak = minimize_scalar(lambda x: -_avar_gm(x, 1.0, 1.0), bounds=(0.5, 5.0), method="bounded",
                        options={"xatol": 1e-10})
PEAK = math.sqrt(-_peak.fun)  # max_tau ADEV_GM / sigma: 0.6174 ([IEEE952] Annex C)
TAU_PEAK = float(_peak.x)  # its argmax tau / T: 1.8926


def test_gauss_markov_allan_peak_is_the_published_one() -> None:
    assert PEAK == pytest.approx(0.6174, abs=5e-5)
    assert TAU_PEAK == pytest.approx(1.8926, abs=5e-4)


def _envelope(sigma: float, T: float, horizon_s: float) -> tuple[float, float]:
    """Independent solve: the Gauss-Markov term of drive ``2 sigma^2 / T`` whose Allan
    deviation at ``horizon_s`` is the floor ``PEAK * sigma``."""
    q, floor = 2 * sigma**2 / T, PEAK * sigma
    t_c = brentq(lambda tc: math.sqrt(_avar_gm(horizon_s, math.sqrt(q * tc / 2), tc)) - floor,
                 T, 1e4 * horizon_s, xtol=1e-9, rtol=1e-12)
    return math.sqrt(q * t_c / 2), t_c


TRIADS = [(p, k) for p in ("consumer", "industrial", "tactical") for k in ("accel", "gyro")]


@pytest.mark.parametrize(("preset", "kind"), TRIADS)
def test_flicker_envelope_holds_the_flat_floor_out_to_the_flight(preset: str, kind: str
                                                                  ) -> None:
    spec = getattr(get_suite(preset), kind)
    s0, t0 = spec.bias_instability_sigma, spec.bias_tau_s
    floor, tau_min, h = PEAK * s0, TAU_PEAK * t0, BIAS_FLICKER_HORIZON_S
    # the datasheet term leaves the floor: at the horizon it is well below B
    assert math.sqrt(_avar_gm(h, s0, t0)) < 0.5 * floor
    assert in_run_bias_gm(spec, "gauss_markov") == (s0, t0)
    assert in_run_bias_gm(spec, "random_walk") == (s0, t0)
    s1, t1 = in_run_bias_gm(spec, "flicker_envelope")
    se, te = _envelope(s0, t0, h)
    assert (s1, t1) == (pytest.approx(se, rel=1e-6), pytest.approx(te, rel=1e-6))
    assert 2 * s1**2 / t1 == pytest.approx(2 * s0**2 / t0, rel=1e-9)  # the datasheet drive
    assert math.sqrt(_avar_gm(h, s1, t1)) == pytest.approx(floor, rel=1e-6)
    grid = np.geomspace(tau_min, h, 200)
    assert np.all(np.sqrt(_avar_gm(grid, s1, t1)) >= floor * (1 - 1e-6))
    # never below the datasheet term: spectrum q / ((2 pi f)^2 + 1/T^2) at every
    # frequency, Allan deviation and variance growth
    f = np.geomspace(1e-7, 10.0, 400)
    w2 = (2 * np.pi * f) ** 2
    assert t1 >= t0 and np.all(2 * s1**2 / t1 / (w2 + t1**-2)
                               >= 2 * s0**2 / t0 / (w2 + t0**-2) * (1 - 1e-9))
    # E[(b(t) - b(0))^2] = 2 sigma^2 (1 - exp(-t / T)) at every time
    t = np.geomspace(0.1, 10 * h, 300)
    assert np.all(_avar_gm(t, s1, t1) >= _avar_gm(t, s0, t0) * (1 - 1e-9))
    assert np.all(s1**2 * -np.expm1(-t / t1) >= s0**2 * -np.expm1(-t / t0) * (1 - 1e-12))
    # and below the random walk of the same drive, sqrt(q t / 3) (bounded spread)
    q = 2 * s0**2 / t0
    assert np.all(_avar_gm(t, s1, t1) < q * t / 3)
    assert math.sqrt(q * h / 3) / floor > 5.0


def test_random_walk_reaching_the_floor_at_the_horizon() -> None:
    """A random walk whose Allan deviation ``K sqrt(t / 3)`` reaches a flat floor ``B`` at
    ``h`` has ``K = B sqrt(3 / h)`` and stays below ``B`` before ``h``: alone it cannot
    represent the floor at short times; the datasheet-drive random walk instead exceeds
    the floor from ``3 B^2 / q`` onwards."""
    spec = get_suite("tactical").gyro
    s0, t0 = spec.bias_instability_sigma, spec.bias_tau_s
    floor, h = PEAK * s0, BIAS_FLICKER_HORIZON_S
    k = floor * math.sqrt(3 / h)
    t = np.geomspace(TAU_PEAK * t0, h, 50)
    assert np.all(k * np.sqrt(t / 3) <= floor * (1 + 1e-12))
    assert k * math.sqrt(h / 3) == pytest.approx(floor)
    q = 2 * s0**2 / t0
    assert math.sqrt(q * (3 * floor**2 / q) / 3) == pytest.approx(floor)


def test_flicker_envelope_without_a_gauss_markov_term_or_a_short_horizon() -> None:
    nav = get_suite("navigation").gyro
    assert in_run_bias_gm(nav, "flicker_envelope", horizon_s=TAU_PEAK * nav.bias_tau_s
                          ) == pytest.approx((nav.bias_instability_sigma, nav.bias_tau_s))
    no_gm = dataclasses.replace(get_suite("tactical").gyro, bias_instability_sigma=0.0)
    assert in_run_bias_gm(no_gm, "flicker_envelope") == (0.0, 0.0)
    with pytest.raises(ValueError, match="horizon_s"):
        in_run_bias_gm(get_suite("tactical").gyro, "flicker_envelope", horizon_s=0.0)
    with pytest.raises(ValueError, match="bias_model"):
        GraphConfig(bias_model="flicker")  # type: ignore[arg-type]
    # the benchmarks' --set form: a dotted path, validated by GraphConfig
    cfg = FactorGraphConfig(calibration="factory")
    assert replace_path(cfg, "graph.bias_model", "random_walk").graph.bias_model == "random_walk"
    with pytest.raises(ValueError, match="bias_model"):
        replace_path(cfg, "graph.bias_model", "flicker")


@pytest.mark.parametrize("model", ["flicker_envelope", "gauss_markov"])
def test_graph_bias_factor_is_the_closed_form_process(model: str) -> None:
    """The builder's bias-evolution factors between keyframes carry ``phi = exp(-dt/T)``
    and ``sigma sqrt(1 - phi^2)`` of the model's term, and the first bias's prior
    ``sigma`` (whitened error of a unit step on each component, with ``K = 0``, ``c = 0``)."""
    suite = get_suite("tactical")
    if model == "flicker_envelope":
        sa, ta = _envelope(suite.accel.bias_instability_sigma, suite.accel.bias_tau_s,
                           BIAS_FLICKER_HORIZON_S)
        sg, tg = _envelope(suite.gyro.bias_instability_sigma, suite.gyro.bias_tau_s,
                           BIAS_FLICKER_HORIZON_S)
    else:
        sa, ta = suite.accel.bias_instability_sigma, suite.accel.bias_tau_s
        sg, tg = suite.gyro.bias_instability_sigma, suite.gyro.bias_tau_s
    sig, tau = np.repeat([sa, sg], 3), np.repeat([ta, tg], 3)
    cfg = FactorGraphConfig(calibration="factory", sensor_suite="tactical",
                            graph=GraphConfig(bias_model=model))  # type: ignore[arg-type]
    b = GraphBuilder(cfg)
    n = SensorNoise.from_suite(suite, "factory", bias_model=model)  # type: ignore[arg-type]
    np.testing.assert_allclose(n.gyro_gm_sigma, sg, rtol=1e-6)
    frames, _, _ = synthetic_flight(static_s=40, ascent_s=0)
    bias_factors = {}
    kf_t = {}
    for fr in frames:
        inc = b.push(fr)
        if inc is None:
            continue
        if inc.keyframe is not None:
            kf_t[inc.keyframe.b] = inc.keyframe.t_s
        for i in range(inc.factors.size()):
            f = inc.factors.at(i)
            ks = list(f.keys())
            if IMU_AXIS_KEY in ks and any(chr(gtsam.Symbol(k).chr()) == "b" for k in ks):
                bias_keys = sorted((k for k in ks if chr(gtsam.Symbol(k).chr()) == "b"),
                                   key=lambda k: gtsam.Symbol(k).index())
                bias_factors[tuple(bias_keys)] = f
    assert b.gm_on
    n_axis = b.imu_constant_size()
    checked = 0
    assert sum(len(k) == 2 for k in bias_factors) >= 3 and sum(len(k) == 1 for k in
                                                               bias_factors) == 1
    for keys, f in bias_factors.items():
        v = gtsam.Values()
        v.insert(IMU_AXIS_KEY, np.zeros(n_axis))
        for k in keys:
            v.insert(k, gtsam.imuBias.ConstantBias())
        if len(keys) == 1:  # the first bias's prior: sigma
            expected = sig
        else:
            dt = kf_t[keys[1]] - kf_t[keys[0]]
            phi = np.exp(-dt / tau)
            expected = sig * np.sqrt(1 - phi**2)
        for j in range(6):
            e = np.zeros(6)
            e[j] = 1e-6
            v.update(keys[-1], gtsam.imuBias.ConstantBias(e[:3], e[3:]))
            assert math.sqrt(2 * f.error(v)) == pytest.approx(1e-6 / expected[j], rel=1e-6)
            if len(keys) == 2:  # the decay: B_k = phi B_{k-1} has zero error
                v.update(keys[0], gtsam.imuBias.ConstantBias(e[:3], e[3:]))
                v.update(keys[1], gtsam.imuBias.ConstantBias((phi * e)[:3], (phi * e)[3:]))
                assert f.error(v) < 1e-12 * (1e-6 / expected[j]) ** 2
                v.update(keys[0], gtsam.imuBias.ConstantBias())
            v.update(keys[-1], gtsam.imuBias.ConstantBias())
        checked += 1
    assert checked == len(bias_factors)
