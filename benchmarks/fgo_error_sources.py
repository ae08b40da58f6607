"""Live factor graph: which simulated sensor error drives the first minutes' error?

    .venv/bin/python benchmarks/fgo_error_sources.py          # as simulated
    .venv/bin/python benchmarks/fgo_error_sources.py \
        accel.turn_on_bias_sigma,accel.turn_on_bias_sigma_axes
    .venv/bin/python benchmarks/fgo_error_sources.py \
        gyro.scale_factor_sigma,gyro.misalignment_sigma_rad   # or mag.*, *.nonlinearity_fs

The 900 s paper-parts flight of ``benchmarks/fgo_cases.py short`` simulated with the named
datasheet fields of the simulated sensors set to zero (``*_axes`` fields to None); the
estimator keeps the unchanged datasheet noise model. Prints the first six 300 m layers
(time after launch, vector error against the air, reported sigma_u, NEES) and the mean
error and 95 % coverage over the flight. Diagnostic only: the simulator's sensors are
replaced for this process by wrapping ``inswind.scenarios.simulate.get_suite``.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import inswind.scenarios.simulate as sim
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator
from inswind.models.sensors import SensorSuite


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("zero", nargs="?", default="",
                    help="comma-separated TRIAD.FIELD names (accel, gyro, mag) to zero")
    a = ap.parse_args()
    fields = [f.split(".") for f in a.zero.split(",") if f]
    datasheet = sim.get_suite

    def zeroed(name: str) -> SensorSuite:
        suite = datasheet(name)
        for triad, fld in fields:
            spec = dataclasses.replace(getattr(suite, triad),
                                       **{fld: None if fld.endswith("_axes") else 0.0})
            suite = dataclasses.replace(suite, **{triad: spec})
        return suite

    sim.get_suite = zeroed  # type: ignore[assignment]
    flight = sim.simulate_scenario("table2_20mps_180", 2, sensor_preset="paper",
                                   calibration="none", imu_thermostat=True, duration_s=900)
    sim.get_suite = datasheet  # type: ignore[assignment]
    est = FactorGraphEstimator(FactorGraphConfig(sensor_suite="paper", calibration="none",
                                                 mode="fixed_lag"))
    for frame in flight.frames:
        est.push(frame)
    prof = est.finish()
    t = np.array([s.t_ns for s in flight.truth])
    w = np.array([s.wind_n_mps for s in flight.truth])
    rows = []
    for lw in prof.layers:
        m = (t >= lw.t_start_ns) & (t <= lw.t_end_ns)
        du, dv = lw.u_mps - w[m, 0].mean(), lw.v_mps - w[m, 1].mean()
        rows.append(((lw.t_end_ns - (prof.launch_t_ns or 0)) / 1e9, float(np.hypot(du, dv)),
                     lw.sigma_u_mps, (du / lw.sigma_u_mps) ** 2 + (dv / lw.sigma_v_mps) ** 2))
    r = np.array(rows)
    print(f"zeroed: {a.zero or 'nothing'}: mean error {r[:, 1].mean():.1f} m/s, "
          f"coverage {np.mean(r[:, 3] < 5.991):.2f}")
    for t_s, err, sig, nees in r[:6]:
        print(f"  t {t_s:4.0f} s  error {err:6.1f} m/s  sigma_u {sig:6.1f} m/s  NEES {nees:6.1f}")


if __name__ == "__main__":
    main()
