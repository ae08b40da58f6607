"""Batch factor graph through a GNSS outage: solver, initialisation or error model?

    nice -n 10 .venv/bin/python benchmarks/fgo_outage_diag.py --sensors consumer \
        --calibration factory --seed 7 --outage 600

Simulates ``--scenario`` (default ``gnss_clean``) jammed from ``--jam-start`` s after
release for ``--outage`` s (flight ending 300 s after it, as ``benchmarks/gnss_outage.py``
flies it), runs the batch factor graph and prints, per 60 s of keyframes from the outage
start to 180 s past its end, the horizontal keyframe-velocity error (E, N) against the
simulated truth of

* ``init``: the batch's initial values (the live smoother's estimates);
* ``solution``: the batch solution, beside its keyframe marginal sigma (E, N);
* ``run on``: the batch's own solver continued from the solution (``--iterations``, no
  velocity-tolerance stop);
* ``from truth``: the same solver started at the truth (keyframe poses and velocities
  from the simulation, biases at the mean of measured minus true increments over the
  keyframe interval, flight constants at the solution's);

and the graph's cost (``0.5 chi^2``) at each point, gravity and the position-dependent
factors evaluated at the point's own positions. A solution dearer than the optimum from
the truth with a smaller error means the solver stops short of or beside the error
model's optimum; a solution as cheap as it means the error model itself allows the
error. Diagnostic only: truth enters here, never the estimator.
"""

from __future__ import annotations

import argparse
import json

import gtsam
import numpy as np

from inswind.estimators.fgo import B, FactorGraphConfig, FactorGraphEstimator, V, X
from inswind.estimators.fgo.config import replace_path
from inswind.estimators.fgo.solver.levenberg_marquardt import (
    LevenbergMarquardt,
    keyframe_dissection_ordering,
)
from inswind.models import earth, geodesy, onboard
from inswind.scenarios.simulate import simulate_scenario


def truth_values(flight, sol: gtsam.Values, kfs, origin) -> gtsam.Values:  # type: ignore[no-untyped-def]
    """Keyframe poses, velocities and effective biases from the simulated truth."""
    traj = flight.trajectory
    dt = float(traj.t_s[1] - traj.t_s[0])
    t0_ns = flight.frames[0].t_ns - int(round(100 * dt * 1e9))
    dth_true, dv_true = onboard.preintegrate_increments(traj.omega_ib_b, traj.f_b, dt, 10)
    dth_meas = np.array([x for fr in flight.frames for x in fr.imu.dtheta_b_rad])
    dv_meas = np.array([x for fr in flight.frames for x in fr.imu.dv_b_mps])
    n = min(len(dth_true), len(dth_meas))
    b_g = ((dth_meas[:n] - dth_true[:n]) / (10 * dt))[: 10 * (n // 10)]
    b_a = ((dv_meas[:n] - dv_true[:n]) / (10 * dt))[: 10 * (n // 10)]
    b_g_fr = b_g.reshape(-1, 10, 3).mean(axis=1)
    b_a_fr = b_a.reshape(-1, 10, 3).mean(axis=1)
    frame_t = np.array([fr.t_ns for fr in flight.frames])[: len(b_a_fr)]
    truth = gtsam.Values(sol)
    prev_t = -np.inf
    for kf in kfs:
        i = int(round((kf.t_ns - t0_ns) / 1e9 / dt))
        lat, lon, h = float(traj.lat_rad[i]), float(traj.lon_rad[i]), float(traj.h_m[i])
        r_e = np.asarray(earth.geodetic_to_ecef(lat, lon, h))
        p_t = origin.C_et.T @ (r_e - origin.r0_e)
        C_tn = geodesy.C_tn_scalar(origin.C_et, lat, lon)
        truth.update(X(kf.index), gtsam.Pose3(gtsam.Rot3(C_tn @ traj.C_nb[i]), p_t))
        truth.update(V(kf.index), C_tn @ traj.v_n[i])
        sel = (frame_t > prev_t) & (frame_t <= kf.t_ns)
        if sel.any():
            truth.update(B(kf.index), gtsam.imuBias.ConstantBias(
                b_a_fr[sel].mean(axis=0), b_g_fr[sel].mean(axis=0)))
        prev_t = kf.t_ns
    return truth


def _zero_simulated(fields: list[str]) -> None:
    """The simulator's suite with ``TRIAD.FIELD`` datasheet terms zero (diagnostic: the
    estimator's own suite, :meth:`FactorGraphConfig.suite`, is not touched)."""
    import dataclasses

    import inswind.scenarios.simulate as sim

    orig = sim.get_suite

    def get_suite(name: str):  # type: ignore[no-untyped-def]
        suite = orig(name)
        for item in fields:
            triad, fname = item.split(".", 1)
            suite = dataclasses.replace(suite, **{triad: dataclasses.replace(
                getattr(suite, triad), **{fname: 0.0})})
        return suite

    sim.get_suite = get_suite


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="gnss_clean")
    ap.add_argument("--sensors", default="consumer")
    ap.add_argument("--calibration", default="factory")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jam-start", type=float, default=600.0)
    ap.add_argument("--outage", type=float, default=600.0)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--set", action="append", default=[], metavar="PATH=JSON",
                    help="a configuration option by its dotted path, e.g. batch.max_iterations=30")
    ap.add_argument("--no-truth", action="store_true", help="skip the solve from the truth")
    ap.add_argument("--sim-zero", default="",
                    help="TRIAD.FIELD,... datasheet fields (e.g. gyro.sf_tempco_per_k) set to "
                         "zero for the simulated sensors only (the graph keeps the datasheet)")
    a = ap.parse_args()
    if a.sim_zero:
        _zero_simulated(a.sim_zero.split(","))

    js, je = a.jam_start, a.jam_start + a.outage
    flight = simulate_scenario(a.scenario, a.seed, duration_s=je + 300.0,
                               sensor_preset=a.sensors, calibration=a.calibration,
                               gnss_jam=((js, je),), keep_trajectory=True)
    cfg = FactorGraphConfig(sensor_suite=a.sensors, calibration=a.calibration, mode="batch")
    for s in a.set:
        k, v = s.split("=", 1)
        cfg = replace_path(cfg, k, json.loads(v))
    est = FactorGraphEstimator(cfg)
    eng = est._engine  # noqa: SLF001 (diagnostic)
    init_box: list[gtsam.Values] = []
    orig_init = eng._initialise  # noqa: SLF001

    def keep_init():  # type: ignore[no-untyped-def]
        v, p = orig_init()
        init_box.append(gtsam.Values(v))
        return v, p

    eng._initialise = keep_init  # noqa: SLF001
    for fr in flight.frames:
        est.push(fr)
    prof = est.finish()
    sol, kfs, b = eng.result, eng.kfs, est.builder
    origin = b.origin
    launch = b.launch_t_ns
    print("batch stats:", {k: v for k, v in eng.diagnostics().items()
                           if k.startswith("batch_") and not k.endswith("_s")})
    truth = truth_values(flight, sol, kfs, origin)
    ordering = keyframe_dissection_ordering([int(k) for k in sol.keys()])

    def cost_at(vals: gtsam.Values) -> float:
        eng._refresh(vals)  # noqa: SLF001
        return float(eng._split_graph().error(vals))  # noqa: SLF001

    def run(start: gtsam.Values) -> tuple[gtsam.Values, dict[str, float]]:
        eng._refresh(start)  # noqa: SLF001
        lm = LevenbergMarquardt(eng._split_graph(), ordering=ordering, rel_tol=1e-7,  # noqa: SLF001
                                abs_tol=1e-6)
        out, info = lm.run(start, a.iterations)
        eng._refresh(out)  # noqa: SLF001
        out, info2 = LevenbergMarquardt(eng._split_graph(), ordering=ordering,  # noqa: SLF001
                                        rel_tol=1e-7, abs_tol=1e-6).run(out, 10)
        info["iterations"] += info2["iterations"]
        info["error"] = info2["error"]
        return out, info

    pts: dict[str, gtsam.Values] = {"init": init_box[0], "solution": sol}
    costs = {"solution": cost_at(sol)}
    on, info_on = run(sol)
    pts["run on"], costs["run on"] = on, cost_at(on)
    costs["truth"] = cost_at(truth)
    if not a.no_truth:
        ft, info_ft = run(truth)
        pts["from truth"], costs["from truth"] = ft, cost_at(ft)
    print(f"{a.sensors} {a.calibration} {a.scenario} seed {a.seed}, outage {js:g}-{je:g} s:"
          " cost (0.5 chi^2, factors at each point's positions): "
          + ", ".join(f"{k} {c:.1f}" for k, c in costs.items()))

    def en_err(vals: gtsam.Values, kf) -> np.ndarray:  # type: ignore[no-untyped-def]
        lat, lon, _ = origin.geodetic(truth.atPose3(X(kf.index)).translation())
        C_tn = geodesy.C_tn_scalar(origin.C_et, lat, lon)
        return (C_tn.T @ (vals.atVector(V(kf.index)) - truth.atVector(V(kf.index))))[:2]

    def en_sigma(kf) -> np.ndarray:  # type: ignore[no-untyped-def]
        lat, lon, _ = origin.geodetic(sol.atPose3(X(kf.index)).translation())
        C_tn = geodesy.C_tn_scalar(origin.C_et, lat, lon)
        P = C_tn.T @ eng.marginals.joint([kf.v]) @ C_tn
        return np.sqrt(np.diag(P)[:2])

    edges = np.arange(js - 60.0, je + 240.0, 60.0)
    print("keyframe velocity error E/N (m/s, RMS over 60 s bins), solution sigma E/N")
    print("  t after release | " + " | ".join(f"{k:>13s}" for k in pts) + " |  sigma sol.")
    for t0 in edges:
        sel = [kf for kf in kfs if t0 <= (kf.t_ns - launch) / 1e9 < t0 + 60.0]
        if not sel:
            continue
        cells = []
        for vals in pts.values():
            e = np.array([en_err(vals, kf) for kf in sel])
            r = np.sqrt(np.mean(e ** 2, axis=0))
            m = e.mean(axis=0)
            cells.append(f"{m[0]:+6.2f} {m[1]:+6.2f}")
            del r
        s = en_sigma(sel[len(sel) // 2])
        print(f"  {t0:6.0f}-{t0 + 60:6.0f}  | " + " | ".join(cells) + f" | {s[0]:5.2f} {s[1]:5.2f}")
    # the published layers inside the outage
    w = np.array([s.wind_n_mps for s in flight.truth])
    tn = np.array([s.t_ns for s in flight.truth])
    print("layers: t_mid, error u/v, sigma u/v")
    for lw in prof.layers:
        if lw.kind != "height":
            continue
        tm = (0.5 * (lw.t_start_ns + lw.t_end_ns) - launch) / 1e9
        if not js - 60 <= tm <= je + 200:
            continue
        mt = (tn >= lw.t_start_ns) & (tn <= lw.t_end_ns)
        tu, tv = w[mt].mean(axis=0)[:2]
        print(f"  {tm:6.0f}  {lw.u_mps - tu:+6.2f} {lw.v_mps - tv:+6.2f}  "
              f"{lw.sigma_u_mps:5.2f} {lw.sigma_v_mps:5.2f}")


if __name__ == "__main__":
    main()
