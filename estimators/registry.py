"""Build estimator sessions by name: one place shared by replay, evaluation and the service.

Names: ``raw_ins`` (the paper's strapdown INS, section II), ``fgo`` (the factor graph
with pressure altitude and magnetometer, plus GNSS and tracking when the frames carry
them) and the operational baselines without an INS (:mod:`inswind.estimators.baselines`):
``gnss_lowpass`` (GNSS velocity low-passed), ``theodolite`` (angles + pressure height) and
``radar`` (angles + range); and the pendulum-corrected 1 s winds of
:mod:`inswind.estimators.pendulum`, ``pendulum_gnss`` (GNSS velocity minus the swing the
gyros and the line geometry give) and ``pendulum_ins`` (the same on an INS velocity). The
options carry what a ground station knows
about the sonde type — its sensor datasheet preset and whether it was ground-calibrated —
never anything from a simulator's truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from inswind import InswindError
from inswind.contract.telemetry import TelemetryFrame
from inswind.estimators.base import StreamingWindEstimator

ESTIMATOR_NAMES = ("raw_ins", "fgo", "gnss_lowpass", "theodolite", "radar", "pendulum_gnss",
                   "pendulum_ins")
BASELINE_NAMES = ("gnss_lowpass", "theodolite", "radar")


class UnknownEstimatorError(InswindError):
    """No estimator of that name."""


@dataclass(frozen=True)
class EstimatorOptions:
    """What the ground station knows about the sonde type and how to run the estimators."""

    sensor_preset: str = "paper"
    calibration: Literal["none", "ground_calibrated", "factory"] = "none"
    fgo_mode: Literal["fixed_lag", "batch"] = "fixed_lag"
    wind_prior: bool = False


def make_estimator(name: str, frame: TelemetryFrame,
                   options: EstimatorOptions) -> StreamingWindEstimator:
    """A fresh estimator session for the flight that ``frame`` (its first frame) opens."""
    if name == "raw_ins":
        from inswind.estimators.raw_ins import RawInsConfig, RawInsEstimator

        return RawInsEstimator(RawInsConfig(sensor_suite=options.sensor_preset,
                                            calibration=options.calibration))
    if name == "fgo":
        from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator, GraphConfig

        return FactorGraphEstimator(FactorGraphConfig(
            sensor_suite=options.sensor_preset, calibration=options.calibration,
            mode=options.fgo_mode, graph=GraphConfig(wind_prior=options.wind_prior),
            keep_samples=False))
    if name == "gnss_lowpass":
        from inswind.estimators.baselines import GnssLowpassEstimator

        return GnssLowpassEstimator()
    if name in ("theodolite", "radar"):
        from inswind.estimators.baselines import TrackingWindEstimator

        return TrackingWindEstimator(name)  # type: ignore[arg-type]
    if name == "pendulum_gnss":
        from inswind.estimators.pendulum import PendulumGnssEstimator

        return PendulumGnssEstimator()
    if name == "pendulum_ins":
        from inswind.estimators.pendulum import PendulumInsEstimator

        return PendulumInsEstimator()
    raise UnknownEstimatorError(f"unknown estimator {name!r}; known: {', '.join(ESTIMATOR_NAMES)}")


def make_estimators(names: Sequence[str], frame: TelemetryFrame,
                    options: EstimatorOptions | None = None) -> list[StreamingWindEstimator]:
    """Sessions for each name, in order."""
    opts = options or EstimatorOptions()
    return [make_estimator(n, frame, opts) for n in names]
