"""Where the report's bound columns come from: inswind's own covariance analysis, per flight.

The report compares the measured RMS component error of an estimator's layers with the
1-sigma wind error the linear covariance analysis of :mod:`inswind.estimators.bound` gives
for the *same* flight: the simulated trajectory (spin, pendulum, ascent, Earth rate, the
field along the path), the flight's sensor preset and calibration, and the measurements the
estimator uses. :func:`flight_bounds` computes it in the worker that ran the flight (it
takes 5-20 s per 1-hour flight and is stored with the flight's result, so a resumed study
does not compute it again); :class:`FlightBoundSource` reads it back for the report.

Which bound belongs to which estimator (:func:`bound_setting`):

=====================  ====================================================  ===========
estimator              aiding of the bound                                   covariance
=====================  ====================================================  ===========
``raw_ins``            ``none`` (free inertial after release)                 filter
``fgo`` batch          ``baro,mag`` + ``gnss`` / ``tracking`` / ``radar``     smoother
                       where the flight carries them, + ``wind_prior``
                       where the run uses it; GNSS jamming intervals are
                       the bound's GNSS outages
``fgo`` fixed-lag      the same                                               filter
baselines              none (no INS: no inertial bound)                       —
=====================  ====================================================  ===========

Where the flight's frames carry the IMU temperature (``sensor_temp_k``), the factor
graph's bound adds ``itemp``: the bias and scale-factor temperature coefficients become
states against the measured temperature, as the graph estimates them. Without it the
temperature coefficients are not states of the bound while the simulator still applies
them (an optimistic bound for a sonde without a thermostat; ``docs/bound.md``). The bound's
component sigma is the RMS of its east and north sigmas, ``sqrt((s_E^2 + s_N^2) / 2)``,
to compare with the RMS of the u and v errors.

The air floor (:func:`air_floor_uv`, :func:`bound_with_air_floor`). The bound is the error
of the sonde's velocity; a layer is scored against the layer-mean **air** wind
(:mod:`.metrics`). The layer mean of the *true* sonde velocity already differs from that:
the balloon lags the air by its drag response and drifts with the air a line length
above the sonde, and the pendulum swing does not average out within a layer
(:class:`inswind.estimators.layers.SondeAirModel`). No estimator that publishes the
sonde's layer-mean velocity can beat that difference, so the report states it as a
separate term: per layer ``d = mean_layer(v_sonde_true) - mean_layer(wind_true)`` (both
means over the layer's time span as :func:`.metrics.layer_truth_means` takes them, the
10 Hz truth), its RMS per component over a flight's layers ``f``, and the bound with
the floor ``sqrt(bound^2 + f^2)``. The floor is computed per flight from its own truth
(the bound is a property of the flight, not of an estimator); the plain INS bound stays
beside it.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from inswind.scenarios.evaluation.runs import FlightResult, RunSpec

__all__ = ["BOUND_GRID_S", "BoundSource", "FlightBoundSource", "air_floor_rms", "air_floor_uv",
           "aiding_of", "bound_setting", "bound_with_air_floor", "flight_bounds"]

BOUND_GRID_S = 30.0
"""Spacing (s after release) of the bound curve stored with each flight."""


def air_floor_uv(t_start_ns: np.ndarray, t_end_ns: np.ndarray, t_ns: np.ndarray,
                 sonde_uv: np.ndarray, wind_uv: np.ndarray) -> np.ndarray:
    """Per layer, the layer-mean true sonde velocity minus the layer-mean true air wind.

    Parameters
    ----------
    t_start_ns, t_end_ns : (M,) int
        Layer time spans (ns, closed).
    t_ns : (N,) int
        Truth sample times, ascending.
    sonde_uv, wind_uv : (N, 2) float
        True horizontal sonde velocity over ground and true air wind at the sonde,
        east/north (m/s).

    Returns
    -------
    (M, 2) float
        ``mean(sonde_uv) - mean(wind_uv)`` over each span (m/s), the means of
        :func:`inswind.scenarios.evaluation.metrics.layer_truth_means`.
    """
    from inswind.scenarios.evaluation.metrics import layer_truth_means

    sonde, _ = layer_truth_means(t_start_ns, t_end_ns, t_ns, sonde_uv)
    air, _ = layer_truth_means(t_start_ns, t_end_ns, t_ns, wind_uv)
    return sonde.reshape(-1, 2) - air.reshape(-1, 2)


def air_floor_rms(d_uv: np.ndarray) -> float:
    """RMS per component of layer differences ``d_uv`` (M, 2):
    ``sqrt(mean((d_u^2 + d_v^2) / 2))`` over the finite ones (NaN if none)."""
    d = np.asarray(d_uv, dtype=float).reshape(-1, 2)
    d2 = 0.5 * (d[:, 0] ** 2 + d[:, 1] ** 2)
    d2 = d2[np.isfinite(d2)]
    return float(np.sqrt(d2.mean())) if d2.size else math.nan


def bound_with_air_floor(bound_mps: np.ndarray | float, floor_mps: np.ndarray | float
                         ) -> np.ndarray:
    """The INS bound and the air floor as independent terms: ``sqrt(bound^2 + floor^2)``
    (component 1-sigma, m/s)."""
    return np.hypot(np.asarray(bound_mps, dtype=float), np.asarray(floor_mps, dtype=float))


def aiding_of(estimator: str, wind_prior: bool = False,
              overrides: Sequence[tuple[str, Any]] = (),
              internal_temperature: bool = False) -> str | None:
    """The bound's aiding for an estimator on a flight with ``overrides`` (None: no bound);
    ``internal_temperature``: the frames carry the IMU temperature."""
    if estimator == "raw_ins":
        return "none"
    if estimator != "fgo":
        return None
    ov = dict(overrides)
    names = ["baro", "mag"]
    if ov.get("gnss") or ov.get("gnss_jam"):
        names.append("gnss")
    if ov.get("radar"):
        names.append("radar")
    elif ov.get("tracking"):
        names.append("tracking")
    if wind_prior:
        names.append("wind_prior")
    if internal_temperature:
        names.append("itemp")
    return ",".join(names)


def bound_setting(run: RunSpec, estimator: str, internal_temperature: bool = False
                  ) -> tuple[str, str] | None:
    """(aiding, ``filter`` or ``smoother``) of ``estimator``'s bound on ``run``; None if none.

    The scenario's own GNSS and tracking flags count as well as the run's overrides;
    ``internal_temperature``: the flight's frames carry the IMU temperature.
    """
    from inswind.scenarios.catalog import get_scenario

    spec = get_scenario(run.scenario)
    ov: dict[str, Any] = {"gnss": spec.gnss, "gnss_jam": spec.gnss_jam,
                          "tracking": spec.tracking, "radar": spec.radar}
    ov.update(dict(run.overrides))
    aiding = aiding_of(estimator, run.wind_prior, tuple(ov.items()), internal_temperature)
    if aiding is None:
        return None
    kind = "smoother" if (estimator == "fgo" and run.fgo_mode == "batch") else "filter"
    return aiding, kind


def flight_bounds(run: RunSpec, trajectory: Any = None, internal_temperature: bool = False
                  ) -> dict[str, dict[str, Any]]:
    """The bound of every estimator of ``run`` that has one, on the run's own trajectory.

    ``trajectory``: the simulated flight's truth trajectory (used as is); without it the
    trajectory is drawn again from the run's scenario and seed. ``internal_temperature``:
    the flight's frames carry the IMU temperature (:func:`bound_setting`). Returns estimator ->
    ``{"aiding", "kind", "times_s", "sigma_e", "sigma_n", "error"}`` (lists, m/s; one
    bound computation per distinct aiding). A bound that cannot be computed is returned
    with its ``error`` text and empty lists, never silently dropped.
    """
    from inswind.scenarios.bound_run import wind_bound_sigma
    from inswind.scenarios.catalog import get_scenario

    spec = get_scenario(run.scenario)
    ov = dict(run.overrides)
    duration = float(ov.get("duration_s", spec.duration_s))
    jam = tuple(ov.get("gnss_jam", spec.gnss_jam) or ())
    times = [float(t) for t in np.arange(0.0, duration + 1e-6, BOUND_GRID_S)]
    kw: dict[str, Any] = {"scenario": run.scenario, "seed": run.seed,
                          "profile_path": run.profile_path}
    if "duration_s" in ov:
        kw["duration_s"] = duration
    if "prelaunch_s" in ov:
        kw["prelaunch_s"] = float(ov["prelaunch_s"])
    if trajectory is not None:
        kw["trajectory"] = trajectory
    cache: dict[str, dict[str, Any]] = {}
    out: dict[str, dict[str, Any]] = {}
    for est in run.estimators:
        setting = bound_setting(run, est, internal_temperature)
        if setting is None:
            continue
        aiding, kind = setting
        if aiding not in cache:
            try:
                outages = jam if "gnss" in aiding.split(",") else ()
                got = wind_bound_sigma(run.sensor_preset, run.calibration, aiding, times,
                                       gnss_outages_s=outages, **kw)
                cache[aiding] = {"times_s": times, "error": None,
                                 "filter": (got["filter_e"], got["filter_n"]),
                                 "smoother": (got["smoother_e"], got["smoother_n"])}
            except Exception as exc:  # noqa: BLE001 - reported in the table, run goes on
                tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
                cache[aiding] = {"times_s": [], "error": tb, "filter": ([], []),
                                 "smoother": ([], [])}
        c = cache[aiding]
        e, n = c[kind]
        out[est] = {"aiding": aiding, "kind": kind, "times_s": list(c["times_s"]),
                    "sigma_e": [float(x) for x in e], "sigma_n": [float(x) for x in n],
                    "error": c["error"]}
    return out


class BoundSource(Protocol):
    """A 1-sigma bound on one horizontal wind component (m/s) for the report's columns."""

    @property
    def name(self) -> str:
        """Column label in the report (e.g. ``bound``)."""
        ...

    @property
    def description(self) -> str:
        """What the bound is, for the report's section heading."""
        ...

    def sigma_at(self, result: FlightResult, estimator: str,
                 t_after_launch_s: np.ndarray) -> np.ndarray:
        """Component 1-sigma of ``estimator``'s bound on this flight at the given times
        after launch (m/s); NaN where there is none."""
        ...

    def setting(self, result: FlightResult, estimator: str) -> str:
        """Short text of the bound used (e.g. ``smoother, baro,mag``; ``—`` if none)."""
        ...


@dataclass(frozen=True)
class FlightBoundSource:
    """inswind's covariance analysis on each evaluated flight (stored in ``result.bounds``)."""

    name: str = "bound"
    description: str = ("inswind's own bound (linear covariance analysis on each evaluated "
                        "flight's trajectory, sensors and calibration)")

    def sigma_at(self, result: FlightResult, estimator: str,
                 t_after_launch_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_after_launch_s, dtype=float)
        b = result.bounds.get(estimator)
        if not b or b.get("error") or not b.get("times_s"):
            return np.full(t.shape, math.nan)
        ts = np.asarray(b["times_s"], dtype=float)
        comp = np.sqrt(0.5 * (np.asarray(b["sigma_e"]) ** 2 + np.asarray(b["sigma_n"]) ** 2))
        out = np.interp(t, ts, comp)
        out[(t < ts[0] - 1e-9) | (t > ts[-1] + 1e-9) | ~np.isfinite(t)] = math.nan
        return out

    def setting(self, result: FlightResult, estimator: str) -> str:
        b = result.bounds.get(estimator)
        if not b:
            return "—"
        txt = f"{b['kind']}, {b['aiding']}"
        return txt + (f" (failed: {b['error']})" if b.get("error") else "")
