"""Batch factor graph: is the whole-flight error the solver's or the error model's?

    nice -n 10 .venv/bin/python benchmarks/fgo_truth_cost.py --sensors tactical \
        --calibration factory --seed 1 --duration 3600

Simulates ``--scenario`` (default ``table2_30mps_090``) with the 100 Hz truth kept, runs
the batch factor graph (``FactorGraphConfig(mode="batch")``, ``--set KEY=VALUE`` overrides
a config field), and evaluates the graph's total error (GTSAM's ``0.5 * chi^2`` with the
robust kernels) at three points, split by factor kind:

* ``solution``: the batch solution;
* ``truth``: every keyframe's pose and velocity from the simulated truth; each bias
  variable at the mean of *measured minus true* increments over its keyframe interval
  (the effective bias the graph's ``B(k)`` stands for, axis errors' share included); the
  IMU axis-error variable at the simulator's drawn scale factor and misalignment (divided
  by the prior sigma); the other flight constants at the solution's values;
* ``optimum from truth``: the batch's own solver (its ordering and damping) run to
  convergence (``--iterations``) from the truth: the optimum of the error model nearest
  the truth;
* ``solution, run on``: the same solver continued from the batch solution.

Per time after launch it prints the RMS horizontal velocity error (per component, over
the keyframes within 60 s) of the solution and of both optima.

If the truth is cheaper than the solution, the solver stops short of the optimum (or in a
wrong basin); if it is dearer, the error model does not describe the simulated sensors,
and the factor kinds whose cost rises at the truth say which part. Diagnostic only: truth
enters here, never the estimator.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import gtsam
import numpy as np

from inswind.estimators.fgo import (
    IMU_AXIS_KEY,
    B,
    FactorGraphConfig,
    FactorGraphEstimator,
    V,
    X,
)
from inswind.estimators.fgo.solver.levenberg_marquardt import (
    LevenbergMarquardt,
    keyframe_dissection_ordering,
)
from inswind.models import earth, geodesy, onboard
from inswind.models.sensors import TriadErrorModel, get_suite
from inswind.scenarios.simulate import simulate_scenario, stream_rngs


def _kinds(graph: gtsam.NonlinearFactorGraph, records: list) -> list[str]:  # type: ignore[type-arg]
    by_index = {i: r.kind for i, r in records}
    out = []
    for i in range(graph.size()):
        f = graph.at(i)
        if i in by_index:
            out.append(by_index[i])
            continue
        name = type(f).__name__
        keys = [chr(gtsam.Symbol(int(k)).chr()) for k in f.keys()]
        if name == "ImuFactor":
            out.append("imu")
        elif "b" in keys and (len(keys) >= 2 or name.startswith("LinearContainer")):
            out.append("bias_evolution")
        elif "b" in keys:
            out.append("bias_prior")
        else:
            out.append(f"{name}[{''.join(sorted(set(keys)))}]")
    return out


def _errors(graph: gtsam.NonlinearFactorGraph, kinds: list[str],
            values: gtsam.Values) -> dict[str, float]:
    acc: dict[str, float] = defaultdict(float)
    for i in range(graph.size()):
        acc[kinds[i]] += graph.at(i).error(values)
    acc["TOTAL"] = sum(v for k, v in acc.items() if k != "TOTAL")
    return dict(acc)


def _window_errors(graph: gtsam.NonlinearFactorGraph, kinds: list[str], values: gtsam.Values,
                   kf_t: dict[int, float], edges: list[float]) -> dict[str, list[float]]:
    """Cost per factor kind per time window after launch (keyed by a factor's last X/V/B
    keyframe)."""
    acc: dict[str, list[float]] = defaultdict(lambda: [0.0] * (len(edges) - 1))
    for i in range(graph.size()):
        f = graph.at(i)
        ks = [gtsam.Symbol(int(k)) for k in f.keys()]
        idx = [int(s.index()) for s in ks if chr(s.chr()) in "xvb"]
        if not idx:
            continue
        t = kf_t.get(max(idx))
        if t is None:
            continue
        w = int(np.searchsorted(edges, t, side="right")) - 1
        if 0 <= w < len(edges) - 1:
            acc[kinds[i]][w] += f.error(values)
    return dict(acc)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="table2_30mps_090")
    ap.add_argument("--sensors", default="tactical")
    ap.add_argument("--calibration", default="factory")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--outer", type=int, default=0,
                    help="first: this many passes of (re-evaluate gravity and the field at "
                         "the current positions, --outer-iterations LM iterations) from the "
                         "solution")
    ap.add_argument("--outer-iterations", type=int, default=5)
    ap.add_argument("--lambda-initial", type=float, default=1e-4)
    ap.add_argument("--lambda-min", type=float, default=1e-7)
    ap.add_argument("--diagonal-floor", type=float, default=1e-6)
    ap.add_argument("--iterations", type=int, default=40,
                    help="LM iterations from the truth and from the solution")
    ap.add_argument("--consistency-only", action="store_true",
                    help="print the solution's cost per factor kind as solved, with gravity "
                         "re-evaluated at its positions, and with every position-dependent "
                         "term re-evaluated there (BatchEngine._refresh); then stop")
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}

    flight = simulate_scenario(a.scenario, a.seed, sensor_preset=a.sensors,
                               calibration=a.calibration, duration_s=a.duration,
                               keep_trajectory=True)
    traj = flight.trajectory
    assert traj is not None
    cfg = FactorGraphConfig(sensor_suite=a.sensors, calibration=a.calibration, mode="batch",
                            **over)  # type: ignore[arg-type]
    est = FactorGraphEstimator(cfg)
    for frame in flight.frames:
        est.push(frame)
    est.finish()
    eng = est._engine  # noqa: SLF001 (diagnostic)
    graph, sol, kfs, b = eng.graph, eng.result, eng.kfs, est.builder
    origin = b.origin
    if a.consistency_only:
        kinds0 = _kinds(graph, eng.records)
        as_solved = _errors(graph, kinds0, sol)
        for k, (_, params) in eng.imu.items():
            prev, kf = kfs[k - 1], kfs[k]
            p0 = np.asarray(sol.atPose3(prev.x).translation())
            params.n_gravity = b.gravity_t(p0 + 0.5 * (kf.t_s - prev.t_s)
                                           * sol.atVector(prev.v))
        grav = _errors(graph, kinds0, sol)
        eng._refresh(sol)  # noqa: SLF001
        every = _errors(graph, kinds0, sol)
        print(f"{a.sensors} {a.calibration} seed {a.seed}: batch_error "
              f"{eng.stats.get('batch_error')}, largest position shift since the last "
              f"refresh {eng.stats.get('batch_max_shift_m')} m; cost by factor kind "
              "as solved / gravity at the solution / everything at the solution")
        for k in sorted(every, key=lambda k: (k == "TOTAL", k)):
            print(f"  {k:28s} {as_solved.get(k, 0.0):10.1f} {grav.get(k, 0.0):10.1f} "
                  f"{every.get(k, 0.0):10.1f}")
        return

    # --- truth values ------------------------------------------------------------------
    dt = float(traj.t_s[1] - traj.t_s[0])
    t0_ns = flight.frames[0].t_ns - int(round(100 * dt * 1e9))  # frame j ends at (j+1)*100

    def sample(t_ns: int) -> int:
        return int(round((t_ns - t0_ns) / 1e9 / dt))

    dth_true, dv_true = onboard.preintegrate_increments(traj.omega_ib_b, traj.f_b, dt, 10)
    dth_meas = np.array([x for fr in flight.frames for x in fr.imu.dtheta_b_rad])
    dv_meas = np.array([x for fr in flight.frames for x in fr.imu.dv_b_mps])
    n = min(len(dth_true), len(dth_meas))
    inc_dt = 10 * dt
    b_g_inc = (dth_meas[:n] - dth_true[:n]) / inc_dt
    b_a_inc = (dv_meas[:n] - dv_true[:n]) / inc_dt
    frame_t = np.array([fr.t_ns for fr in flight.frames])
    b_a_fr = b_a_inc[: 10 * (n // 10)].reshape(-1, 10, 3).mean(axis=1)
    b_g_fr = b_g_inc[: 10 * (n // 10)].reshape(-1, 10, 3).mean(axis=1)

    truth = gtsam.Values(sol)
    prev_t = -np.inf
    for kf in kfs:
        i = sample(kf.t_ns)
        lat, lon, h = float(traj.lat_rad[i]), float(traj.lon_rad[i]), float(traj.h_m[i])
        r_e = np.asarray(earth.geodetic_to_ecef(lat, lon, h))
        p_t = origin.C_et.T @ (r_e - origin.r0_e)
        C_tn = geodesy.C_tn_scalar(origin.C_et, lat, lon)
        truth.update(X(kf.index), gtsam.Pose3(gtsam.Rot3(C_tn @ traj.C_nb[i]), p_t))
        truth.update(V(kf.index), C_tn @ traj.v_n[i])
        sel = (frame_t > prev_t) & (frame_t <= kf.t_ns)
        sel = sel[: len(b_a_fr)]
        if sel.any():
            truth.update(B(kf.index), gtsam.imuBias.ConstantBias(
                b_a_fr[sel].mean(axis=0), b_g_fr[sel].mean(axis=0)))
        prev_t = kf.t_ns
    if truth.exists(IMU_AXIS_KEY):
        rngs = stream_rngs(flight.spec.name, a.sensors, a.calibration, a.seed)
        suite = get_suite(a.sensors)
        # the constant errors are the first draws of each stream (TriadErrorModel.__init__)
        c_a = TriadErrorModel(suite.accel, rng=rngs["accel"],
                              calibration=a.calibration).constant_errors
        c_g = TriadErrorModel(suite.gyro, rng=rngs["gyro"],
                              calibration=a.calibration).constant_errors
        ent = np.concatenate([(c_a.matrix - np.eye(3)).reshape(9)[b.acc_axis_idx],
                              (c_g.matrix - np.eye(3)).reshape(9)[b.gyro_axis_idx]])
        ent = ent / b.imu_axis_sigma()
        if b.gm_on:  # then the turn-on biases (the simulator's power-up draw)
            ent = np.concatenate([ent, np.concatenate([c_a.bias, c_g.bias])
                                  / b.turn_on_sigma()])
        truth.update(IMU_AXIS_KEY, ent)
        print("IMU constants (/sigma): truth", np.round(ent, 2),
              "solution", np.round(sol.atVector(IMU_AXIS_KEY), 2))

    kinds = _kinds(graph, eng.records)
    launch = b.launch_t_ns or kfs[0].t_ns
    kf_t = {kf.index: (kf.t_ns - launch) / 1e9 for kf in kfs}
    edges = [-1e9, 0.0, 300.0, 900.0, 1800.0, 2700.0, 1e9]
    # the same solver as the batch (its ordering and damping), run on from the batch
    # solution and from the truth; each point's cost with gravity, the model field and
    # the pressure rows evaluated at its own positions (as the batch does at its solution)
    ordering = keyframe_dissection_ordering([int(k) for k in sol.keys()])

    def converge(start: gtsam.Values) -> tuple[gtsam.Values, dict[str, float]]:
        lm = LevenbergMarquardt(eng._split_graph(), ordering=ordering, rel_tol=1e-7,  # noqa: SLF001
                                abs_tol=1e-6, lambda_initial=a.lambda_initial,
                                lambda_min=a.lambda_min, diagonal_floor=a.diagonal_floor)
        return lm.run(start, a.iterations)

    def vel_err(vals: gtsam.Values, T: float) -> float:
        e = []
        for kf in kfs:
            if abs(kf_t[kf.index] - T) <= 60.0:
                lat, lon, _ = origin.geodetic(truth.atPose3(X(kf.index)).translation())
                d = geodesy.C_tn_scalar(origin.C_et, lat, lon).T @ (vals.atVector(V(kf.index))
                                                 - truth.atVector(V(kf.index)))
                e.extend(d[:2])
        return float(np.sqrt(np.mean(np.square(e)))) if e else float("nan")

    if a.outer:
        # from the solution: repeatedly re-evaluate gravity and the model field at the
        # current positions (eng._refresh) and run a few LM iterations
        cur = sol
        for it in range(a.outer):
            eng._refresh(cur)  # noqa: SLF001
            cur, inf = LevenbergMarquardt(eng._split_graph(), ordering=ordering,  # noqa: SLF001
                                          rel_tol=1e-9, abs_tol=1e-9).run(cur, a.outer_iterations)
            print(f"  outer {it + 1}: error {inf['error']:.1f}, velocity error at "
                  "300/600/1800/3000/3600 s: " + " / ".join(
                      f"{vel_err(cur, T):.2f}" for T in (300, 600, 1800, 3000, 3600)), flush=True)
        eng._refresh(sol)  # noqa: SLF001
    rows = {"solution": _errors(graph, kinds, sol)}
    ws = _window_errors(graph, kinds, sol, kf_t, edges)
    more, info_m = converge(sol)
    rows["solution, run on"] = _errors(graph, kinds, more)
    eng._refresh(truth)  # noqa: SLF001 (the factors at the true positions)
    rows["truth"] = _errors(graph, kinds, truth)
    wt = _window_errors(graph, kinds, truth, kf_t, edges)
    free, info_f = converge(truth)
    rows["optimum from truth"] = _errors(graph, kinds, free)
    print(f"  LM from truth: {info_f['iterations']} iterations, converged {info_f['converged']};"
          f" from the solution: {info_m['iterations']} iterations, converged "
          f"{info_m['converged']}; batch stats: {eng.diagnostics()}")
    refit = free
    names = sorted({k for r in rows.values() for k in r}, key=lambda k: (k == "TOTAL", k))
    print(f"{a.sensors} {a.calibration}, {a.scenario} seed {a.seed}, {a.duration:g} s, "
          f"set {over or '-'}: graph error (0.5 chi^2) by factor kind")
    print(f"  {'kind':34s}" + "".join(f"{c:>34s}" for c in rows))
    for k in names:
        print(f"  {k:34s}" + "".join(f"{r.get(k, 0.0):34.1f}" for r in rows.values()))
    print("  cost per window after launch (s): solution -> truth"
          + (" -> optimum from truth" if refit is not None else ""))
    wr = _window_errors(graph, kinds, refit, kf_t, edges) if refit is not None else None
    labels = ["pre", "0-300", "300-900", "900-1800", "1800-2700", "2700-"]
    for k in sorted(ws):
        cells = []
        for w in range(len(labels)):
            c = f"{ws[k][w]:.0f}>{wt[k][w]:.0f}"
            if wr is not None:
                c += f">{wr[k][w]:.0f}"
            cells.append(f"{labels[w]}:{c}")
        print(f"  {k:16s} " + "  ".join(cells))
    print("  horizontal velocity error (RMS per component over keyframes within 60 s, m/s):")
    pts = {"solution": sol, "solution, run on": more, "optimum from truth": free}
    for T in (300.0, 600.0, 1800.0, 3000.0, 3600.0):
        sel = [kf for kf in kfs if abs(kf_t[kf.index] - T) <= 60.0]
        if not sel:
            continue
        cells = []
        for name, vals in pts.items():
            if vals is None:
                continue
            e = []
            for kf in sel:
                lat, lon, _ = origin.geodetic(truth.atPose3(X(kf.index)).translation())
                C_tn = geodesy.C_tn_scalar(origin.C_et, lat, lon)
                d = C_tn.T @ (vals.atVector(V(kf.index)) - truth.atVector(V(kf.index)))
                e.extend(d[:2])
            cells.append(f"{name} {float(np.sqrt(np.mean(np.square(e)))):8.3f}")
        print(f"    t {T:5.0f} s: " + ", ".join(cells))
    print("  attitude error of the solution (rotation vector in t, mrad: E, N, U; and along "
          "the model field) and position error (km, E, N, U):")
    b_dir = np.asarray(b.field.b_t(np.zeros(3)))
    b_dir = b_dir / np.linalg.norm(b_dir)
    for T in (300.0, 600.0, 1800.0, 3000.0, 3600.0):
        sel = [kf for kf in kfs if abs(kf_t[kf.index] - T) <= 1.0]
        if not sel:
            continue
        kf = sel[0]
        Rs, Rt = sol.atPose3(X(kf.index)).rotation(), truth.atPose3(X(kf.index)).rotation()
        d = gtsam.Rot3.Logmap(Rs.compose(Rt.inverse())) * 1e3
        dp = (np.asarray(sol.atPose3(X(kf.index)).translation())
              - np.asarray(truth.atPose3(X(kf.index)).translation())) / 1e3
        print(f"    t {T:5.0f} s: {d[0]:8.2f} {d[1]:8.2f} {d[2]:8.2f}  along field "
              f"{float(d @ b_dir):8.2f};  position {dp[0]:7.1f} {dp[1]:7.1f} {dp[2]:7.2f}")
    if free.exists(IMU_AXIS_KEY):
        print("IMU axis (/sigma) optimum from truth", np.round(free.atVector(IMU_AXIS_KEY), 2))
    for key_name in ("h", "f", "s", "c"):
        key = int(gtsam.symbol(key_name, 0))
        if sol.exists(key):
            print(f"global {key_name}0: solution {np.round(sol.atVector(key), 9)}"
                  + (f", optimum from truth {np.round(refit.atVector(key), 9)}" if refit is not None
                     else ""))


if __name__ == "__main__":
    main()
