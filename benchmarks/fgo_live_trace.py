"""Trace the live (fixed-lag) factor graph's newest keyframe against truth through a flight:
what moves first when the live estimate runs away (docs/live-smoother.md).

    nice -n 10 .venv/bin/python benchmarks/fgo_live_trace.py --preset tactical \
        --calibration factory --seed 2
    nice -n 10 .venv/bin/python benchmarks/fgo_live_trace.py --preset tactical \
        --calibration factory --seed 2 --set graph.mag_field_gradient=false --truth-field

Simulates ``--scenario`` (default ``table2_30mps_090``, 1 hour), pushes it frame by frame
through ``FactorGraphEstimator(mode="fixed_lag")`` (live guard off: it changes no estimate)
and, at the times after launch in ``--times``, prints for the newest keyframe (the filter
estimate) its horizontal velocity error (east, north, m/s), its attitude error in the
local level at the true position (about east, north, up; mrad), its horizontal position
error (km), the attitude error relative to the local level at the *estimated* position
(east, north; ``dtheta + omega(dp)``, the tilt that drives the velocity error), and the
flight constants: hard iron and field-model error (nT), the IMU axis/turn-on entries'
largest distance from the simulator's drawn values (in prior sigmas), the temperature
coefficients' largest value (in prior sigmas).

Diagnostic switches that read truth (never part of the estimator): ``--truth-field``
evaluates the model field at the true position of the frame being pushed instead of the
estimate, ``--truth-gravity`` likewise gravity; ``--no-sensor-temp`` drops the IMU
temperature from the frames (no temperature-coefficient variables). ``--out`` writes the
rows as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gtsam
import msgspec
import numpy as np

from inswind.estimators import fgo as gr
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, apply_overrides
from inswind.estimators.layers import LayerConfig, LiveGuardConfig
from inswind.models import earth
from inswind.models.attitude import C_nb_from_euler
from inswind.models.geodesy import C_tn_scalar
from inswind.models.sensors import TriadErrorModel, get_suite
from inswind.scenarios.simulate import simulate_scenario, stream_rngs


def _patch(b: gr.GraphBuilder, p_now: list[np.ndarray], gravity: bool, field: bool) -> None:
    """Diagnostic only: evaluate gravity / the model field at ``p_now[0]`` (the truth)."""
    g0, f0 = b.gravity_t, b.field.b_t
    if gravity:
        b.gravity_t = lambda p: g0(p_now[0])  # type: ignore[method-assign]
    if field:
        b.field.b_t = lambda p: f0(p_now[0])  # type: ignore[method-assign]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="table2_30mps_090")
    ap.add_argument("--preset", default="tactical")
    ap.add_argument("--calibration", default="factory")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--times", default="300,600,1200,1800,2400,3000,3300,3590")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--truth-field", action="store_true")
    ap.add_argument("--truth-gravity", action="store_true")
    ap.add_argument("--no-sensor-temp", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    fl = simulate_scenario(a.scenario, a.seed, sensor_preset=a.preset,
                           calibration=a.calibration)
    frames = fl.frames
    if a.no_sensor_temp:
        frames = [msgspec.structs.replace(f, sensor_temp_k=None) for f in frames]
    cfg = apply_overrides(FactorGraphConfig(
        sensor_suite=a.preset, calibration=a.calibration,  # type: ignore[arg-type]
        mode="fixed_lag", layer=LayerConfig(live_guard=LiveGuardConfig(enabled=False))), over)
    est = FactorGraphEstimator(cfg)
    b = est.builder
    truth_t = np.array([s.t_ns for s in fl.truth])
    rngs = stream_rngs(fl.spec.name, a.preset, a.calibration, a.seed)
    suite = get_suite(a.preset)
    c_a = TriadErrorModel(suite.accel, rng=rngs["accel"],
                          calibration=a.calibration).constant_errors
    c_g = TriadErrorModel(suite.gyro, rng=rngs["gyro"],
                          calibration=a.calibration).constant_errors
    times = [float(t) for t in a.times.split(",")]

    def truth_at(t_ns: int) -> tuple[Any, np.ndarray, np.ndarray]:
        s = fl.truth[int(np.argmin(abs(truth_t - t_ns)))]
        lat, lon = np.radians(s.lat_deg), np.radians(s.lon_deg)
        r_e = np.asarray(earth.geodetic_to_ecef(lat, lon, s.h_m))
        assert b.origin is not None
        return s, C_tn_scalar(b.origin.C_et, lat, lon), b.origin.C_et.T @ (r_e - b.origin.r0_e)

    p_now: list[np.ndarray] = []
    rows: list[dict[str, Any]] = []
    t_wall = time.perf_counter()
    i_time = 0
    for fr in frames:
        if a.truth_field or a.truth_gravity:
            if b.origin is not None and b.launch_t_ns is not None:
                p_now[:] = [truth_at(fr.t_ns)[2]]
                if not hasattr(b, "_trace_patched"):
                    b._trace_patched = True  # type: ignore[attr-defined]
                    _patch(b, p_now, a.truth_gravity, a.truth_field)
        est.push(fr)
        launch = b.launch_t_ns
        kf = b.last_keyframe
        if launch is None or kf is None or i_time >= len(times):
            continue
        if (kf.t_ns - launch) / 1e9 < times[i_time]:
            continue
        i_time += 1
        e = est._engine.estimate  # noqa: SLF001 (diagnostic)
        s, C_tn, p_true = truth_at(kf.t_ns)
        pose = e.atPose3(kf.x)
        C_tb_true = C_tn @ C_nb_from_euler(*s.euler_rad)
        dth_n = C_tn.T @ gtsam.Rot3.Logmap(gtsam.Rot3(pose.rotation().matrix() @ C_tb_true.T))
        dv_n = C_tn.T @ (e.atVector(kf.v) - C_tn @ np.array(s.v_n_mps))
        dp_n = C_tn.T @ (np.asarray(pose.translation()) - p_true)
        R_M, R_N = (float(r) for r in earth.radii_of_curvature(np.radians(s.lat_deg)))
        # the local level at the estimate is turned by omega = [-dN / R_M, dE / R_N, .]
        rel = dth_n[:2] - np.array([-dp_n[1] / R_M, dp_n[0] / R_N])
        row: dict[str, Any] = {"t_s": (kf.t_ns - launch) / 1e9, "dv_en": dv_n[:2].tolist(),
                               "dtheta_mrad": (dth_n * 1e3).tolist(),
                               "dp_en_km": (dp_n[:2] / 1e3).tolist(),
                               "tilt_rel_mrad": (rel * 1e3).tolist()}
        for key, name in ((gr.HARD_IRON_KEY, "hard_iron_nT"), (gr.FIELD_ERROR_KEY, "field_nT")):
            if e.exists(key):
                row[name] = (e.atVector(key) * 1e9).tolist()
        if e.exists(gr.IMU_AXIS_KEY):
            ent = np.concatenate([(c_a.matrix - np.eye(3)).reshape(9)[b.acc_axis_idx],
                                  (c_g.matrix - np.eye(3)).reshape(9)[b.gyro_axis_idx]])
            ent = ent / b.imu_axis_sigma()
            if b.gm_on:
                ent = np.concatenate([ent, np.concatenate([c_a.bias, c_g.bias])
                                      / b.turn_on_sigma()])
            row["imu_axis_max_off_sigma"] = float(np.abs(e.atVector(gr.IMU_AXIS_KEY)
                                                         - ent).max())
        if e.exists(gr.IMU_TEMPCO_KEY):
            row["tempco_max_sigma"] = float(np.abs(e.atVector(gr.IMU_TEMPCO_KEY)).max())
        rows.append(row)
        print(f"{row['t_s']:6.0f} s: dv {np.round(dv_n[:2], 2)} m/s, dtheta "
              f"{np.round(dth_n * 1e3, 2)} mrad, dp {np.round(dp_n[:2] / 1e3, 1)} km, "
              f"tilt rel. {np.round(rel * 1e3, 2)} mrad"
              + "".join(f", {k} {np.round(v, 1)}" for k, v in row.items()
                        if k in ("field_nT", "imu_axis_max_off_sigma", "tempco_max_sigma")),
              flush=True)
    est.finish()
    print(f"wall {time.perf_counter() - t_wall:.0f} s")
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(rows, fh)


if __name__ == "__main__":
    main()
