"""Factor graph: where in the flight the layer NEES grows, and what changes it.

    nice -n 10 .venv/bin/python benchmarks/fgo_batch_nees.py --sensors tactical \
        --calibration factory --seeds 1,2,3,4,5,6 --duration 1800 --mode batch --jobs 2 \
        --bins 0,300,600,900,1200,1500,1800

Runs the flights of ``benchmarks/fgo_bound_check.py`` (same options: ``--set``, ``--zero``,
``--sim``, ``--flight``) and prints, per bin of layer mid-time after launch, the number of
layers, the RMS per-component error, the RMS reported sigma, the 95 % coverage (NEES <
5.991) and the median NEES, pooled over seeds; then the RMS error and sigma of the layers
within 60 s of each of ``--times`` (s after launch). ``--save FILE.npy`` keeps the rows
(seed, t_mid_s, du, dv, sigma_u, sigma_v).

Diagnostics beyond ``fgo_bound_check.py``: ``--zero-axis accel,gyro,mag`` sets the
calibration residuals of those triads' scale factor and misalignment
(``FACTORY_RESIDUALS``) to zero for the *simulated* sensors only (``--zero`` cannot: the
residual table replaces the datasheet fields by part name); ``--level-gradient`` gives
the magnetometer factor the model field's gradient in the local level (its own spatial
gradient) instead of :func:`~inswind.models.field_cache.field_gradient`, which also holds
the rotation of the local level with position that the IMU factor's gravity has no
Jacobian for.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import fgo_bound_check  # type: ignore[import-not-found]
import numpy as np

import inswind.estimators.fgo.measurements as meas
import inswind.models.sensors as sensors
from inswind.models import earth

_ZERO_RESIDUAL: list[str] = []


def _simulate_zeroed(*args, **kw):  # type: ignore[no-untyped-def]
    """``simulate_scenario`` with the calibration residuals of the triads in
    ``_ZERO_RESIDUAL`` (accel, gyro, mag) set to zero for the simulated sensors only."""
    saved = dict(sensors.FACTORY_RESIDUALS)
    suite = sensors.get_suite(kw["sensor_preset"])
    for triad in _ZERO_RESIDUAL:
        name = getattr(suite, triad).name
        sensors.FACTORY_RESIDUALS[name] = {**saved.get(name, {}), "scale_factor_sigma": 0.0,
                                           "misalignment_sigma_rad": 0.0}
    try:
        return _simulate(*args, **kw)
    finally:
        sensors.FACTORY_RESIDUALS.clear()
        sensors.FACTORY_RESIDUALS.update(saved)


_simulate = fgo_bound_check.simulate_scenario
fgo_bound_check.simulate_scenario = _simulate_zeroed


def _level_gradient(field, p_t, step_m=5000.0):  # type: ignore[no-untyped-def]
    """``C_tn(p) d b_n / d p_t``: the model field's gradient in the local level at ``p_t``
    (the field's own spatial gradient), without the rotation of the local level with
    position that the IMU factor's gravity does not carry either."""
    o = field._o  # noqa: SLF001 (diagnostic)

    def C_tn(p):  # type: ignore[no-untyped-def]
        lat, lon, _ = o.geodetic(p)
        return np.asarray(earth.C_tn(lat, lon, o.lat0_rad, o.lon0_rad))

    p = np.asarray(p_t, dtype=float)
    G = np.empty((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = step_m
        G[:, i] = (C_tn(p + d).T @ field.b_t(p + d) - C_tn(p - d).T @ field.b_t(p - d)
                   ) / (2.0 * step_m)
    return C_tn(p) @ G


def _one(job):  # type: ignore[no-untyped-def]
    *rest, zero_res, level = job
    _ZERO_RESIDUAL[:] = [t for t in zero_res.split(",") if t]
    if level:
        meas.field_gradient = _level_gradient
    return fgo_bound_check._one(tuple(rest))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="table2_30mps_090")
    ap.add_argument("--sensors", default="tactical")
    ap.add_argument("--calibration", default="factory")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--duration", type=float, default=1800.0)
    ap.add_argument("--mode", choices=["fixed_lag", "batch"], default="batch")
    ap.add_argument("--bins", default="0,120,600,1200,1800,2700,3600")
    ap.add_argument("--times", default="300,600,1800")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--zero", default="")
    ap.add_argument("--sim", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--flight", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--save", default="")
    ap.add_argument("--zero-axis", default="",
                    help="TRIAD,... (accel, gyro, mag) whose factory scale-factor and "
                         "misalignment residuals the simulator sets to zero")
    ap.add_argument("--level-gradient", action="store_true",
                    help="the magnetometer factor's position Jacobian without the rotation "
                         "of the local level (the field's own gradient only)")
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    sim_over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.sim)}
    fl_over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.flight)}
    seeds = [int(s) for s in a.seeds.split(",")]
    jobs = [(a.scenario, a.sensors, a.calibration, a.calibration, s, a.duration, a.mode,
             over, a.zero, sim_over, fl_over, a.zero_axis, a.level_gradient) for s in seeds]
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            res = list(ex.map(_one, jobs))
    else:
        res = [_one(j) for j in jobs]
    rows = np.concatenate([np.column_stack([np.full(len(r), s), r]) for s, r, _, _ in res])
    if a.save:
        np.save(a.save, rows)
    print(f"{a.sensors} {a.calibration} {a.mode}, {a.scenario}, {a.duration:g} s, seeds "
          f"{a.seeds}, set {over or '-'}, zeroed {a.zero or '-'}, axis residuals zeroed "
          f"{a.zero_axis or '-'}, simulated {sim_over or '-'}"
          + (", level-frame field gradient" if a.level_gradient else ""))
    for seed, r, wall, diag in res:
        extra = {k: diag[k] for k in ("batch_lm_iterations", "batch_init_smoother_fallbacks",
                                      "batch_error") if k in diag}
        print(f"  seed {seed}: {len(r)} layers, wall {wall:.1f} s, {extra}")
    nees = (rows[:, 2] / rows[:, 4]) ** 2 + (rows[:, 3] / rows[:, 5]) ** 2
    edges = [float(x) for x in a.bins.split(",")]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (rows[:, 1] >= lo) & (rows[:, 1] < hi)
        if not sel.any():
            continue
        e = rows[sel]
        rms = float(np.sqrt(np.mean(np.concatenate([e[:, 2], e[:, 3]]) ** 2)))
        sig = float(np.sqrt(np.mean(np.concatenate([e[:, 4], e[:, 5]]) ** 2)))
        print(f"  {lo:5.0f}-{hi:5.0f} s: {int(sel.sum()):4d} layers, RMS error {rms:6.2f} m/s, "
              f"RMS sigma {sig:6.2f} m/s, coverage {np.mean(nees[sel] < 5.991):.2f}, "
              f"median NEES {np.median(nees[sel]):6.2f}")
    times = [float(x) for x in a.times.split(",")]
    for T in times:
        sel = np.abs(rows[:, 1] - T) <= 60.0
        if sel.any():
            e = rows[sel]
            rms = float(np.sqrt(np.mean(np.concatenate([e[:, 2], e[:, 3]]) ** 2)))
            sig = float(np.sqrt(np.mean(np.concatenate([e[:, 4], e[:, 5]]) ** 2)))
            print(f"  t {T:5.0f} s (+-60 s): RMS error {rms:6.2f} m/s, RMS sigma {sig:6.2f} m/s")
    print(f"  all: {len(rows)} layers, coverage {np.mean(nees < 5.991):.2f}, median NEES "
          f"{np.median(nees):.2f}")


if __name__ == "__main__":
    main()
