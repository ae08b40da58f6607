"""The factor-graph estimator is a pure function of its frames.

The same flight pushed into two estimator sessions of one process gives the same
profile bit for bit, in both modes: the live fixed-lag smoother and the replay batch
(whose whole-flight Levenberg-Marquardt solve starts from the live smoother's
estimates). Two sessions in one process share every module-level state (model caches,
the allocator's heap), so this is the stricter of the two repeatability checks; the
simulated flight itself is a function of its seed.

The batch solver's damping rows must have each variable's own dimension: a flight
constant whose size depends on the configuration (the IMU axis-error vector, one entry
per estimated scale-factor/misalignment term) given a row block of another size makes a
linear system with two sizes for one key, which gtsam's elimination does not check and
reads past (results that change from run to run, or a corrupted heap). The first test
pins that on a graph whose solution is known in closed form, in a child process so that
a heap corruption fails the test instead of ending the test session.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap

import msgspec
import pytest

from inswind.estimators.registry import EstimatorOptions, make_estimator
from inswind.scenarios.simulate import simulate_scenario

# a prior-only graph: its least-squares solution is the prior means (closed form)
_LM_CHILD = textwrap.dedent("""
    import gtsam, numpy as np
    from inswind.estimators.fgo.solver.levenberg_marquardt import solve_levenberg_marquardt
    g, h, x = gtsam.symbol("g", 0), gtsam.symbol("h", 0), gtsam.symbol("x", 0)
    m_g = np.linspace(-1.0, 1.0, 18)          # an 18-entry vector variable
    m_h = np.array([2.0, -3.0, 0.5])
    m_x = gtsam.Pose3(gtsam.Rot3.Rz(0.3), np.array([10.0, -5.0, 2.0]))
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorVector(g, m_g, gtsam.noiseModel.Isotropic.Sigma(18, 0.1)))
    graph.add(gtsam.PriorFactorVector(h, m_h, gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    graph.add(gtsam.PriorFactorPose3(x, m_x, gtsam.noiseModel.Isotropic.Sigma(6, 0.5)))
    values = gtsam.Values()
    values.insert(g, np.zeros(18))
    values.insert(h, np.zeros(3))
    values.insert(x, gtsam.Pose3())
    for scaling in ("identity", "marquardt"):
        out, info = solve_levenberg_marquardt(graph, values, 50, scaling=scaling,
                                              rel_tol=0.0, abs_tol=1e-12)
        err = max(float(np.abs(out.atVector(g) - m_g).max()),
                  float(np.abs(out.atVector(h) - m_h).max()),
                  float(np.abs(out.atPose3(x).localCoordinates(m_x)).max()))
        print(scaling, repr(err), int(info["qr_fallbacks"]))
""")


def test_lm_damping_rows_have_each_keys_dimension() -> None:
    r = subprocess.run([sys.executable, "-c", _LM_CHILD], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [line.split() for line in r.stdout.splitlines()]
    assert [row[0] for row in rows] == ["identity", "marquardt"]
    for _, err, qr in rows:
        assert float(err) < 1e-6  # at the prior means
        assert int(qr) == 0  # every damped step positive definite: Cholesky, no fallback


# the diagnostics that are wall-clock timings (everything else must repeat)
_TIMING = re.compile(r"^(batch_\w+_s|update_\w+|covariance_s_total)$")


@pytest.fixture(scope="module")
def flight():  # type: ignore[no-untyped-def]
    # uncalibrated paper parts: the IMU axis-error vector is a graph variable
    return simulate_scenario("table2_20mps_180", 2, duration_s=300.0)


def _profile(flight, mode: str) -> tuple[bytes, dict]:  # type: ignore[no-untyped-def]
    est = make_estimator("fgo", flight.frames[0],
                         EstimatorOptions(sensor_preset="paper", calibration="none",
                                          fgo_mode=mode))
    for frame in flight.frames:
        est.push(frame)
    p = est.finish()
    assert len(p.layers) > 5
    diag = {k: v for k, v in p.diagnostics.items() if not _TIMING.match(k)}
    return msgspec.json.encode(p.layers), diag


@pytest.mark.parametrize("mode", ["batch", "fixed_lag"])
def test_same_flight_twice_same_profile(flight, mode: str) -> None:  # type: ignore[no-untyped-def]
    layers_a, diag_a = _profile(flight, mode)
    layers_b, diag_b = _profile(flight, mode)
    assert layers_a == layers_b
    assert diag_a == diag_b
    if mode == "batch":
        assert diag_a["batch_qr_fallbacks"] == 0
