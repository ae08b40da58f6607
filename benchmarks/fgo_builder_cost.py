"""CPU time of the factor graph's builder alone over a recorded flight.

Every frame of the flight is pushed into one :class:`~inswind.estimators.fgo.builder.
GraphBuilder` (the config of the file's sensor preset and calibration); no smoother runs,
so no estimate is fed back and the builder's predictions are pure IMU propagation (they
drift further than in a run, and the model field is evaluated at more lattice nodes).
Prints the builder's process time, the frames and the keyframes made.

    python benchmarks/fgo_builder_cost.py out/t2tac.mcap [--mode batch] [--frames N]
"""

from __future__ import annotations

import argparse
import time

from inswind.contract.mcap_io import read_flight
from inswind.estimators.fgo import FactorGraphConfig
from inswind.estimators.fgo.builder import GraphBuilder


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("flight")
    p.add_argument("--mode", choices=["batch", "fixed_lag"], default="batch")
    p.add_argument("--frames", type=int, default=0, help="first N frames (0: all)")
    a = p.parse_args()
    flight = read_flight(a.flight)
    frames = flight.frames[:a.frames] if a.frames > 0 else flight.frames
    cfg = FactorGraphConfig(sensor_suite=flight.metadata.get("sensor_preset", "paper"),
                            calibration=flight.metadata.get("calibration", "none"),
                            mode=a.mode, keep_samples=False)
    builder = GraphBuilder(cfg)
    c0 = time.process_time()
    for frame in frames:
        builder.push(frame)
    cpu = time.process_time() - c0
    kf = builder.last_keyframe
    print(f"builder ({a.mode}) on {len(frames)} frames: cpu {cpu:.3f} s, "
          f"{0 if kf is None else kf.index + 1} keyframes")


if __name__ == "__main__":
    main()
