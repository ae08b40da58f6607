"""The smoother bound with the factor graph's modelling choices put into it, one at a time.

    .venv/bin/python benchmarks/nav_bound_terms.py --sensors navigation --calibration factory \
        --seeds 1,2

For each seed's trajectory of ``--scenario`` (default ``table2_30mps_090``) it prints the
RMS per component (``sqrt((E^2 + N^2) / 2)``, pooled over the seeds) of the RTS smoother
bound (``inswind bound``, aiding ``--aiding``, default ``baro,mag,itemp``) at ``--times``,
for these variants of the bound's model:

* ``bound``: as ``inswind bound``;
* ``graph magnetometer``: the magnetometer as the factor graph weighs it without its
  axis-error variable (``graph.estimate_mag_axis_error`` off, the default): white noise
  per 1-s keyframe of ``sqrt(N^2 / 10 + mag_axis_error_t^2 + mag_disturbance_t^2)``
  (:class:`~inswind.estimators.fgo.noise.SensorNoise`, ``noise.mag_disturbance_t``) and
  no soft-iron / axis-error states;
* ``graph hard iron and field error``: plus the graph's platform hard iron (1 uT per axis)
  and a 150 nT field-model error per axis (the graph's prior is along the field only
  with a calibration that leaves the axis errors small, so this over-states it);
* ``no Schuler coupling``: the bound's transport-rate term ``F_w`` (through which a
  velocity error tilts the local level, the Schuler loop of the psi-angle model) set to
  zero: what an estimator whose gravity ignores its position dependence can reach
  (a diagnostic: the term is physics of every flight).
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

import inswind.estimators.bound.ins_model as ins_model
from inswind.estimators.bound import BoundConfig, ErrorBudget, run_bound
from inswind.estimators.fgo import FactorGraphConfig
from inswind.estimators.fgo.noise import SensorNoise
from inswind.models.sensors import get_suite
from inswind.scenarios.bound_run import bound_samples, parse_aiding
from inswind.scenarios.catalog import get_scenario


def _graph_mag_budget(budget: ErrorBudget, preset: str, calibration: str) -> ErrorBudget:
    noise = SensorNoise.from_suite(get_suite(preset), calibration)  # type: ignore[arg-type]
    dist = FactorGraphConfig(calibration=calibration).noise.mag_disturbance_t  # type: ignore[arg-type]
    per_keyframe = math.sqrt(noise.mag_sample_sigma_t**2 / 10.0 + noise.mag_axis_error_t**2
                             + dist**2)
    # the bound's 10 samples per 1-s step at density w give a step-mean sigma of w
    mag = dataclasses.replace(budget.mag, white=np.full(3, per_keyframe), sf=0.0, mis=0.0,
                              k2=0.0)
    return dataclasses.replace(budget, mag=mag)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="table2_30mps_090")
    ap.add_argument("--sensors", default="navigation")
    ap.add_argument("--calibration", default="factory")
    ap.add_argument("--aiding", default="baro,mag,itemp")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--times", default="300,600,1800,3600")
    a = ap.parse_args()
    times = [float(t) for t in a.times.split(",")]
    spec = get_scenario(a.scenario)
    aiding = parse_aiding(a.aiding, spec=spec)
    base = ErrorBudget.from_suite(get_suite(a.sensors), a.calibration)
    gmag = _graph_mag_budget(base, a.sensors, a.calibration)
    variants = [
        ("bound", base, BoundConfig(), False),
        ("graph magnetometer", gmag, BoundConfig(), False),
        ("graph magnetometer, hard iron and field error", gmag,
         BoundConfig(platform_hard_iron_sigma_t=1e-6, field_error_sigma_t=150e-9), False),
        ("no Schuler coupling", base, BoundConfig(), True),
        ("graph magnetometer, no Schuler coupling", gmag, BoundConfig(), True),
    ]
    samples = [bound_samples(spec, int(s)) for s in a.seeds.split(",")]
    orig = ins_model.InsErrorModel._precompute
    print(f"{a.sensors} {a.calibration}, {a.scenario}, seeds {a.seeds}, aiding {a.aiding}: "
          f"RMS smoother sigma per component (m/s) at {a.times} s")
    for name, budget, cfg, no_schuler in variants:
        def pre(self, s, _no=no_schuler):  # type: ignore[no-untyped-def]
            orig(self, s)
            if _no:
                self._Fw[:] = 0.0
        ins_model.InsErrorModel._precompute = pre  # type: ignore[method-assign]
        try:
            var = np.zeros(len(times))
            for smp in samples:
                _, sm = run_bound(smp, budget, aiding, cfg).at(times)
                var += (sm**2).mean(axis=1)
        finally:
            ins_model.InsErrorModel._precompute = orig  # type: ignore[method-assign]
        rms = np.sqrt(var / len(samples))
        print(f"  {name:48s} " + " / ".join(f"{x:.3f}" for x in rms), flush=True)


if __name__ == "__main__":
    main()
