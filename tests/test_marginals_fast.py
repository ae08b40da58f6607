"""The live smoother's layer covariance, spread over frames, is the same covariance.

* ``covariance_from_factor`` (the keys' covariance from their square-root information,
  by QR) against a closed form where ``A^T A`` is beyond double precision;
* :class:`JointJob` in any number of steps against the closed form of a velocity random
  walk, and unchanged by the smoother's folding between its steps;
* the fixed-lag estimator with ``live.covariance_spread_frames = 6`` against ``0`` on a
  simulated flight: the same published layers (winds bit for bit, sigmas to 1e-9), the
  provisional layers exactly six frames later.
"""

from __future__ import annotations

import gtsam
import msgspec
import numpy as np
import pytest
import scipy.linalg as sla

from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, LiveConfig
from inswind.estimators.fgo.solver.marginals import (
    ConsistentMarginals,
    covariance_from_factor,
)
from inswind.scenarios.simulate import simulate_scenario


def test_covariance_from_factor_keeps_an_ill_conditioned_inverse() -> None:
    """An exact square-root information ``A = H U D`` (``H`` 12 columns of the 16 x 16
    Hadamard matrix / 4, orthonormal; ``U = I + 4 J``, ``J`` the strict upper triangle of
    ones, cond ~8e6; ``D`` powers of two from 2^-20 to 2^20: every entry exact in
    binary) has the covariance ``P = D^-1 U^-1 U^-T D^-1`` with ``U^-1 = sum_k (-4 J)^k``
    (nilpotent, integers, exact). From ``R`` it is kept to ~1e-11; inverting ``A^T A``
    (cond ~6e13 after scaling) loses it at ~1e-6, as on the flight's layer factors."""
    n = 12
    H = sla.hadamard(16)[:, :n] / 4.0
    N = -4.0 * np.triu(np.ones((n, n)), 1)
    U = np.eye(n) - N
    U_inv, Nk = np.eye(n), np.eye(n)
    for _ in range(n):
        Nk = Nk @ N
        U_inv = U_inv + Nk
    assert np.array_equal(U @ U_inv, np.eye(n))
    d = 2.0 ** np.round(np.linspace(-20, 20, n))
    A = H @ (U * d)
    P_ref = (U_inv @ U_inv.T) / np.outer(d, d)
    scale = np.sqrt(np.outer(np.diag(P_ref), np.diag(P_ref)))
    P = covariance_from_factor(A)
    assert np.abs((P - P_ref) / scale).max() < 1e-9
    P_ne = np.linalg.inv(A.T @ A)
    assert np.abs((P_ne - P_ref) / scale).max() > 1e-7  # why not the normal equations
    with pytest.raises(RuntimeError, match="singular"):
        covariance_from_factor(A[:n - 1])


def _random_walk(n: int, s0: float, sw: float) -> tuple[list, gtsam.Values, list[int]]:
    """Factors of a velocity random walk, keyframe by keyframe, and its values."""
    keys = [int(gtsam.symbol("v", i)) for i in range(n)]
    vals = gtsam.Values()
    per_kf = []
    for i in range(n):
        vals.insert(keys[i], np.full(3, 0.1 * i))
        g = gtsam.NonlinearFactorGraph()
        if i == 0:
            g.add(gtsam.PriorFactorVector(keys[0], np.zeros(3),
                                          gtsam.noiseModel.Isotropic.Sigma(3, s0)))
        else:
            g.add(gtsam.BetweenFactorVector(keys[i - 1], keys[i], np.zeros(3),
                                            gtsam.noiseModel.Isotropic.Sigma(3, sw)))
        per_kf.append(g)
    return per_kf, vals, keys


def test_joint_job_in_any_number_of_steps_is_the_closed_form() -> None:
    """``Cov(v_i, v_j) = (sigma0^2 + min(i, j) sigma_w^2) I`` for a random walk whose first
    keyframes were folded into the prior; the job's steps and the keyframes folded between
    them (the smoother going on) do not change it."""
    s0, sw, n = 2.0, 0.5, 40
    per_kf, vals, keys = _random_walk(n, s0, sw)
    cm = ConsistentMarginals([])
    for i in range(30):
        cm.add(per_kf[i])
        if i >= 8:
            cm.finalise([keys[i - 8]], vals)
    pick = [28, 23, 29, 25]
    want = np.block([[(s0**2 + min(i, j) * sw**2) * np.eye(3) for j in pick] for i in pick])
    ref = cm.joint([keys[i] for i in pick], vals)
    np.testing.assert_allclose(ref, want, rtol=1e-9)
    for steps in range(1, 9):
        job = cm.start([keys[i] for i in pick], vals, steps)
        n_calls = 0
        for i in range(30, 40):  # the smoother goes on between the steps
            n_calls += 1
            if job.step():
                break
            cm.add(per_kf[i])
            cm.finalise([keys[i - 8]], vals)
        assert n_calls == steps
        assert job.result is not None
        np.testing.assert_allclose(job.result, want, rtol=1e-9)
        np.testing.assert_allclose(job.result, ref, rtol=1e-12, atol=1e-15)
        cm = ConsistentMarginals([])  # a fresh one for the next count
        for i in range(30):
            cm.add(per_kf[i])
            if i >= 8:
                cm.finalise([keys[i - 8]], vals)
    with pytest.raises(ValueError, match="steps"):
        cm.start([keys[28]], vals, 0)


def test_covariance_spread_frames_bounds() -> None:
    with pytest.raises(ValueError, match="covariance_spread_frames"):
        LiveConfig(covariance_spread_frames=9)
    with pytest.raises(ValueError, match="covariance_spread_frames"):
        LiveConfig(covariance_spread_frames=-1)
    assert LiveConfig(covariance_spread_frames=8).covariance_spread_frames == 8


def _run(flight, spread: int):  # type: ignore[no-untyped-def]
    est = FactorGraphEstimator(FactorGraphConfig(sensor_suite="tactical",
                                                 calibration="factory", mode="fixed_lag",
                                                 live=LiveConfig(
                                                     covariance_spread_frames=spread)))
    published: list = []
    seen: dict[tuple[str, int], int] = {}
    for i, frame in enumerate(flight.frames):
        published += est.push(frame)
        snap = est.snapshot()
        for lw in snap.layers + snap.levels:
            seen.setdefault((lw.kind, lw.index), i)
    return published, seen, est.finish(), est


def _same(a: list, b: list) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        dx, dy = msgspec.structs.asdict(x), msgspec.structs.asdict(y)
        for k, v in dx.items():
            if k.startswith("sigma") and v is not None:
                assert dy[k] == pytest.approx(v, rel=1e-9), k
            else:
                assert dy[k] == v, k


def test_spread_layer_covariance_publishes_the_same_layers_six_to_eight_frames_later() -> None:
    flight = simulate_scenario("table2_30mps_090", 1, duration_s=300.0,
                               sensor_preset="tactical", calibration="factory")
    pub0, seen0, prof0, est0 = _run(flight, 0)
    pub6, seen6, prof6, est6 = _run(flight, 6)
    _same(pub0, pub6)  # the final layers, as push returns them
    _same(prof0.layers + prof0.levels, prof6.layers + prof6.levels)
    assert est6._probe is not None and est0._probe is None  # noqa: SLF001 (the spread path ran)
    closed_in_flight = {k: i for k, i in seen0.items() if i + 6 < len(flight.frames)}
    assert len(closed_in_flight) >= 3
    delays = {seen6[k] - i for k, i in closed_in_flight.items()}
    assert min(delays) >= 6 and max(delays) <= 8, delays  # provisional: 6-8 frames later
    assert est0.diagnostics["layer_cov_fallbacks"] == est6.diagnostics["layer_cov_fallbacks"]
