"""What the graph builder hands to the engines: keyframes, measurement records, increments."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np
from numpy.typing import NDArray

from inswind.estimators.fgo.keys import B, V, X
from inswind.estimators.fgo.mag_block import MagnetometerParams

__all__ = ["Keyframe", "MeasurementRecord", "GraphIncrement"]

FloatArray = NDArray[np.float64]


@dataclass
class Keyframe:
    """One keyframe: its keys, time and the frame's pressure data.

    ``t_s`` is seconds since the first frame (the smoother's timestamps); ``z_geop_m`` the
    hypsometric geopotential height (layers), ``h_meas_m`` the ellipsoidal pressure height
    (factor), ``prelaunch`` whether it was made before the launch was detected.
    """

    index: int
    t_ns: int
    t_s: float
    p_pa: float
    temp_k: float | None
    z_geop_m: float
    prelaunch: bool
    h_meas_m: float = math.nan

    @property
    def x(self) -> int:
        return X(self.index)

    @property
    def v(self) -> int:
        return V(self.index)

    @property
    def b(self) -> int:
        return B(self.index)


@dataclass
class MeasurementRecord:
    """A measurement factor and how to re-make it (new sigma scale / new position).

    ``make(scale, p_t)`` returns the factor with sigma ``scale * nominal`` and any
    position-dependent model (field, gravity-free) evaluated at ``p_t``; ``nominal_sigma``
    is the per-row sigma the adaptive scale refers to; ``p_t`` is the position the current
    ``factor`` was made at (None: made by no ``make``).

    ``mag_params(scale, p_t)``: a magnetometer factor's measurement as
    :class:`~inswind.estimators.fgo.mag_block.MagnetometerParams` (None: not a magnetometer
    factor, or one with the axis-error variable): the whole-flight batch solve
    linearises all of them as one block (:mod:`inswind.estimators.fgo.mag_block`).
    """

    kind: str
    keyframe: int
    factor: gtsam.NoiseModelFactor
    nominal_sigma: FloatArray
    make: Callable[[float, FloatArray], gtsam.NoiseModelFactor] | None = None
    scale: float = 1.0
    project: Callable[[gtsam.NoiseModelFactor], FloatArray] | None = None
    p_t: FloatArray | None = None
    mag_params: Callable[[float, FloatArray], MagnetometerParams] | None = None

    def whitened_residual(self, values: gtsam.Values) -> FloatArray:
        """Unwhitened error at ``values`` divided by the nominal sigma (dimensionless).

        ``project(factor)``, when set, is the matrix taking the factor's unwhitened error to the
        measurement residual (the linearised pressure-height factor's 3-row error to its
        height residual, :func:`~inswind.estimators.fgo.factors.
        make_linearised_pressure_height_factor`).
        """
        e = np.asarray(self.factor.unwhitenedError(values))
        if self.project is not None:
            e = self.project(self.factor) @ e
        return e / self.nominal_sigma


@dataclass
class GraphIncrement:
    """What one frame added to the graph.

    ``factors`` holds every new factor *except* the measurement factors, which come with
    their :class:`MeasurementRecord` in ``records`` (so a batch solver can replace them);
    :meth:`graph` joins both. ``imu`` is the new keyframe's ``ImuFactor`` and its
    per-interval parameters (shared with the factor: mutating ``n_gravity`` changes it).
    """

    factors: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    timestamps: dict[int, float]
    keyframe: Keyframe | None = None
    records: list[MeasurementRecord] = field(default_factory=list)
    imu: tuple[gtsam.ImuFactor, gtsam.PreintegrationParams] | None = None
    launch_t_ns: int | None = None

    def graph(self) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph(self.factors)
        for r in self.records:
            g.add(r.factor)
        return g
