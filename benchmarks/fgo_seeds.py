r"""A ``benchmarks/fgo_cases.py`` case over several seeds, pooled: judge the live
factor graph's consistency on many flights, not one (a diverged flight's figures swing
with tiny changes).

    .venv/bin/python benchmarks/fgo_seeds.py short --seeds 1,2,3,4,5,6
    .venv/bin/python benchmarks/fgo_seeds.py short --seeds 1,2,3 \
        --set prelaunch.initial_tilt_sigma_rad=0.3

Prints each seed's layer-wind scores against the air and the pooled ones (mean vector
error, median NEES, 95 % coverage; layers faster than 150 m/s counted apart, since the
implausible-speed rule covers them by construction). Seeds run in ``--jobs`` processes
(default 2; 1 runs them one after another in this process).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from fgo_cases import CASES, run_case


def _one(args: tuple[str, int, str, dict[str, object]]) -> tuple[int, list[float], list[float]]:
    case, seed, mode, over = args
    out, _, _ = run_case(CASES[case], seed, mode, over)
    return seed, out["air"][0], out["air"][1]


def _line(err: np.ndarray, nees: np.ndarray) -> str:
    ok = err < 150.0
    txt = f"{len(err)} layers, mean {err.mean():.2f} m/s"
    if ok.any():
        e, n = err[ok], nees[ok]
        txt += (f" | below 150 m/s: {ok.sum()} layers, mean {e.mean():.2f} m/s, median "
                f"NEES {np.median(n):.2f}, coverage {np.mean(n < 5.991):.2f}")
    return txt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--mode", choices=["fixed_lag", "batch"], default="fixed_lag")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (1: none)")
    a = ap.parse_args()
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    seeds = [int(x) for x in a.seeds.split(",")]
    tasks = [(a.case, s, a.mode, over) for s in seeds]
    if a.jobs <= 1:
        res = sorted(map(_one, tasks))
    else:
        with ProcessPoolExecutor(max_workers=a.jobs) as pool:
            res = sorted(pool.map(_one, tasks))
    errs, nees = [], []
    for seed, e, n in res:
        print(f"seed {seed}: {_line(np.array(e), np.array(n))}")
        errs += e
        nees += n
    print(f"{a.case} ({a.mode}) {over or ''} pooled over seeds {a.seeds}: "
          f"{_line(np.array(errs), np.array(nees))}")


if __name__ == "__main__":
    main()
