"""Consistency of the GNSS-aided layer-wind sigma on a small Monte Carlo.

Short ``gnss_clean`` flights (``--duration`` s after release, 120 s pre-launch, seeds
``--seeds``), optionally jammed (``--jam START:END`` s after release), through ``fgo``
(``--modes``) and ``gnss_lowpass`` on the same frames. Per estimator: the pooled mean
NEES of the 2-D layer wind against the simulated air (2 dof, layers after the first)
with its two-sided 99 % chi-square interval, the share inside the 95 % ellipse with its
binomial 99 % interval, the same for the layers with part of the outage in them, and
the mean NEES of the first layer after release with its mean vector error and stated
vector sigma ``hypot(sigma_u, sigma_v)``; for ``fgo`` the layer builder's final
shear rms (the sonde-minus-air model's, ``estimators/layers.py``) beside the simulated
air's rms 300 m layer-mean shear, the rms of layer-mean air minus sonde after the first
layer and that difference in the first layer (truth, for the reading only).
``tests/test_aided_consistency.py`` asserts the ``fgo_batch`` and ``gnss_lowpass`` rows of:

    python benchmarks/aided_consistency.py --preset tactical --seeds 1,2,3,4
    python benchmarks/aided_consistency.py --preset consumer --jam 200:500 --seeds 1,2,3,4

``--profile FILE`` flies the GNSS sonde through a real sounding instead (scenario
``strong_jet`` with GNSS: the sounding's own winds, pressure, temperature and site), which
checks the near-ground terms of the sonde-minus-air model (a boundary-layer power law and
the launch transient, ``estimators/layers.py``) on wind profiles the simulator's random
field did not make:

    python benchmarks/aided_consistency.py --seeds 1,2 --modes batch \
        --profile tests/data/soundings/uwyo_72357_OUN_2023052212.csv
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import stats

from inswind.estimators.baselines import GnssLowpassEstimator
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator
from inswind.scenarios.evaluation.metrics import TruthSeries, layer_table, no_fix_layers
from inswind.scenarios.simulate import simulate_scenario


def nees_of(prof, fl, shear=None):
    layers = [lw for lw in prof.layers if lw.kind == "height"]
    tab = layer_table(layers, TruthSeries.from_states(fl.truth))
    if shear is not None:
        dz = np.diff(tab.z_mid_m)[1:]
        d = np.concatenate([np.diff(tab.true_u)[1:] / dz, np.diff(tab.true_v)[1:] / dz])
        a = np.concatenate([(tab.true_u - tab.sonde_u)[1:], (tab.true_v - tab.sonde_v)[1:]])
        shear.append((float(np.sqrt(np.mean(d**2))), float(np.sqrt(np.mean(a**2))),
                      float(np.hypot(tab.true_u[0] - tab.sonde_u[0],
                                     tab.true_v[0] - tab.sonde_v[0]))))
    out = no_fix_layers(layers, fl.frames)
    first = np.array([lw.index == 0 for lw in layers])
    return tab.nees, out, first, np.hypot(tab.err_u, tab.err_v), np.hypot(tab.sigma_u,
                                                                          tab.sigma_v)


def summary(nees: np.ndarray) -> str:
    nees = nees[np.isfinite(nees)]
    n = len(nees)
    if n == 0:
        return "no layers"
    lo, hi = stats.chi2.ppf([0.005, 0.995], 2 * n) / n
    clo, chi = stats.binom.ppf([0.005, 0.995], n, 0.95) / n
    cov = float(np.mean(nees < stats.chi2.ppf(0.95, 2)))
    return (f"N={n:3d} mean NEES {nees.mean():5.2f} [{lo:.2f}, {hi:.2f}]  "
            f"in 95% ellipse {cov:.3f} [{clo:.3f}, {chi:.3f}]")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="tactical")
    ap.add_argument("--calibration", default="factory")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--jam", default=None, help="START:END s after release")
    ap.add_argument("--seeds", default="1,2,3,4")
    ap.add_argument("--modes", default="batch,fixed_lag")
    ap.add_argument("--profile", default=None, help="sounding file: fly through it")
    a = ap.parse_args()
    jam = () if a.jam is None else (tuple(float(x) for x in a.jam.split(":")),)
    names = [f"fgo_{m}" for m in a.modes.split(",")] + ["gnss_lowpass"]
    acc: dict[str, list] = {n: [] for n in names}
    tracked: list[float] = []
    true_shear: list[tuple[float, float]] = []
    for seed in (int(s) for s in a.seeds.split(",")):
        real = {} if a.profile is None else {"profile_path": a.profile, "gnss": True}
        fl = simulate_scenario("gnss_clean" if a.profile is None else "strong_jet", seed,
                               duration_s=a.duration, prelaunch_s=120.0,
                               sensor_preset=a.preset, calibration=a.calibration,
                               gnss_jam=jam, **real)  # type: ignore[arg-type]
        ests = {f"fgo_{m}": FactorGraphEstimator(FactorGraphConfig(
            calibration=a.calibration, sensor_suite=a.preset, mode=m))
            for m in a.modes.split(",")}
        ests["gnss_lowpass"] = GnssLowpassEstimator()
        for f in fl.frames:
            for e in ests.values():
                e.push(f)
        for n, e in ests.items():
            acc[n].append(nees_of(e.finish(), fl, true_shear if n == names[0] else None))
            if n.startswith("fgo") and e._final is not None and e._final._shear is not None:
                tracked.append(e._final._shear.rms_per_s)
    print(f"{a.preset} {a.calibration} {a.duration:.0f} s jam {a.jam} seeds {a.seeds}"
          f"{'' if a.profile is None else ' profile ' + a.profile}")
    print(f"  fgo shear rms (1/s) {', '.join(f'{x:.4f}' for x in tracked)}; simulated "
          f"air {', '.join(f'{x[0]:.4f}' for x in true_shear)}; air minus sonde rms "
          f"(m/s) {', '.join(f'{x[1]:.2f}' for x in true_shear)}; first layer "
          f"|air - sonde| (m/s) {', '.join(f'{x[2]:.2f}' for x in true_shear)}")
    for n, runs in acc.items():
        nees = np.concatenate([x[~f] for x, _, f, _, _ in runs])
        out = np.concatenate([o[~f] for _, o, f, _, _ in runs])
        launch = np.concatenate([x[f] for x, _, f, _, _ in runs])
        err0 = np.concatenate([e[f] for _, _, f, e, _ in runs])
        sig0 = np.concatenate([s[f] for _, _, f, _, s in runs])
        print(f"  {n:14s} layers after the first: {summary(nees)}")
        if out.any():
            print(f"  {n:14s} outage layers:          {summary(nees[out])}")
        print(f"  {n:14s} first layer: mean NEES {np.nanmean(launch):.2f} "
              f"({', '.join(f'{x:.1f}' for x in launch)}), vector error "
              f"{np.nanmean(err0):.2f} m/s, stated vector sigma {np.nanmean(sig0):.2f} m/s")


if __name__ == "__main__":
    main()
