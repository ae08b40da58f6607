"""Consistency of the GNSS-aided layer-wind uncertainty on a small Monte Carlo.

Fixed seeds; each case is a set of short GNSS flights (``gnss_clean`` shortened to 600 s
after release, 120 s pre-launch) through the factor graph (``fgo``, batch: the final
product, the mode whose outage sigmas can be overconfident, ``docs/aided.md``) and through
the GNSS-only baseline (``gnss_lowpass``) on the same frames:

* ``gnss``: tactical MEMS IMU (HG4930 class), factory calibration, no interference;
* ``jam``: consumer MEMS IMU, factory calibration, a 5-minute full jamming outage
  200-500 s after release (the receiver has no fix for about 5.5 minutes, its C/N0 ramps).

Per height layer the normalised estimation error squared of the 2-D layer-mean wind
against the layer-mean simulated air, ``NEES = (e_u / s_u)^2 + (e_v / s_v)^2`` (the layer
message states no u-v correlation), is chi-square with 2 dof if the stated sigmas are
right. Pooled over ``N`` layers taken as independent (different flights are; within a
flight, neighbouring layers' errors share the INS drift and the wind's shear),
``sum NEES ~ chi2(2N)``; the test takes its two-sided 99 % interval [BarShalom2001]
(ch. 5.4). The fraction of layers inside their 95 % ellipse (``NEES < chi2_2(0.95) =
5.991``) is binomial(N, 0.95): two-sided 99 % interval.

What is tested, and what is not (measured, ``docs/aided.md``, "Consistency of the aided
uncertainty"):

* the first layer after release, on its own: the sonde is carried at the balloon's wind
  a line length above it in the boundary layer's strong shear and swings after the
  release; the layer builder's along-wind terms (``estimators/layers.py``,
  :class:`~inswind.estimators.layers.SondeAirModel`) carry both;
* the GNSS-only baseline's layers at the edges of the outage, on their own: its windows
  cut by the gap hold fewer fixes centred away from the sample, which its sigma carries
  (``estimators/baselines.py``);
* every layer after the first is tested for overconfidence (upper chi-square bound,
  lower binomial bound of the coverage) and for a coverage above the binomial upper
  bound; the lower chi-square bound is not asserted: with GNSS the layer sigma is
  dominated by the sonde-minus-air model, whose shear prior (0.015 s^-1, the GRUAN RS41
  rms) is about twice the simulated wind field's 300 m shear, so the sigma is
  conservative (pooled mean NEES 0.5-1.4 against 2) and that bound fails.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import stats

from inswind.estimators.baselines import GnssLowpassEstimator
from inswind.estimators.fgo import FactorGraphConfig, FactorGraphEstimator
from inswind.scenarios.evaluation.metrics import TruthSeries, layer_table, no_fix_layers
from inswind.scenarios.simulate import simulate_scenario

SEEDS = (1, 2, 3, 4)
DURATION_S = 600.0
CASES = {
    "gnss": dict(sensor_preset="tactical", calibration="factory", gnss_jam=()),
    "jam": dict(sensor_preset="consumer", calibration="factory",
                gnss_jam=((200.0, 500.0),)),
}
CONFIDENCE = 0.99


@dataclass
class Pooled:
    nees: np.ndarray          # per layer, launch layer excluded
    outage: np.ndarray        # per layer: the receiver had no usable fix part of it
    launch_nees: np.ndarray   # the first layer of each flight


def _nees_of(prof, fl) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    layers = [lw for lw in prof.layers if lw.kind == "height"]
    tab = layer_table(layers, TruthSeries.from_states(fl.truth))
    out = no_fix_layers(layers, fl.frames)
    first = np.array([lw.index == 0 for lw in layers])
    return tab.nees, out, first


@functools.lru_cache(maxsize=4)
def _monte_carlo(case: str) -> dict[str, Pooled]:
    kw = CASES[case]
    acc: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {"fgo": [],
                                                                        "gnss_lowpass": []}
    for seed in SEEDS:
        fl = simulate_scenario("gnss_clean", seed, duration_s=DURATION_S, prelaunch_s=120.0,
                               **kw)
        fgo = FactorGraphEstimator(FactorGraphConfig(
            calibration=str(kw["calibration"]), sensor_suite=str(kw["sensor_preset"]),
            mode="batch"))
        low = GnssLowpassEstimator()
        for f in fl.frames:
            fgo.push(f)
            low.push(f)
        acc["fgo"].append(_nees_of(fgo.finish(), fl))
        acc["gnss_lowpass"].append(_nees_of(low.finish(), fl))
    out = {}
    for name, runs in acc.items():
        nees = np.concatenate([n[~first] for n, _, first in runs])
        outage = np.concatenate([o[~first] for _, o, first in runs])
        launch = np.concatenate([n[first] for n, _, first in runs])
        stated = np.isfinite(nees)  # a layer without a stated sigma is not scored
        out[name] = Pooled(nees[stated], outage[stated], launch)
    return out


def _bounds(n: int) -> tuple[float, float, float, float]:
    """Two-sided ``CONFIDENCE`` intervals: mean NEES of n 2-dof layers, and the share of
    n layers inside their 95 % ellipse."""
    a = (1.0 - CONFIDENCE) / 2.0
    lo, hi = stats.chi2.ppf([a, 1.0 - a], 2 * n) / n
    clo, chi = stats.binom.ppf([a, 1.0 - a], n, 0.95) / n
    return float(lo), float(hi), float(clo), float(chi)


def test_bounds_are_the_chi_square_and_binomial_quantiles() -> None:
    # chi2(2) 95 % point closed form -2 ln 0.05; 99 % interval of chi2(60)/30 from tables
    # (chi2_{0.005}(60) = 35.534, chi2_{0.995}(60) = 91.952)
    assert stats.chi2.ppf(0.95, 2) == pytest.approx(-2.0 * math.log(0.05))
    lo, hi, clo, chi = _bounds(30)
    assert lo == pytest.approx(35.534 / 30, rel=1e-4)
    assert hi == pytest.approx(91.952 / 30, rel=1e-4)
    assert 0.8 < clo < 0.95 <= chi <= 1.0


def _mean_and_cover(nees: np.ndarray) -> tuple[float, float]:
    return float(np.mean(nees)), float(np.mean(nees < stats.chi2.ppf(0.95, 2)))


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize(("estimator", "case"), [
    ("fgo", "gnss"), ("fgo", "jam"), ("gnss_lowpass", "gnss"), ("gnss_lowpass", "jam")])
def test_layer_wind_sigma_is_not_overconfident(case: str, estimator: str) -> None:
    """Pooled mean NEES under the chi-square upper bound; 95 % ellipse coverage inside
    the binomial interval."""
    p = _monte_carlo(case)[estimator]
    n = len(p.nees)
    assert n >= 20
    _, hi, clo, chi = _bounds(n)
    mean, cover = _mean_and_cover(p.nees)
    assert mean <= hi, f"{estimator} {case}: mean NEES {mean:.2f} > {hi:.2f} (N={n})"
    assert clo <= cover <= chi, f"{estimator} {case}: coverage {cover:.3f} (N={n})"


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_outage_layers_bridged_by_the_ins_are_not_overconfident() -> None:
    """The layers the INS bridges through the jamming outage, on their own."""
    p = _monte_carlo("jam")["fgo"]
    nees = p.nees[p.outage]
    n = len(nees)
    assert n >= 4 * len(SEEDS)  # the outage spans about 5 of the 9 layers per flight
    _, hi, clo, chi = _bounds(n)
    mean, cover = _mean_and_cover(nees)
    assert mean <= hi, f"outage layers: mean NEES {mean:.2f} > {hi:.2f} (N={n})"
    assert clo <= cover <= chi, f"outage layers: coverage {cover:.3f} (N={n})"
    # the GNSS-only baseline publishes no wind where it has no fix
    low = _monte_carlo("jam")["gnss_lowpass"]
    assert len(low.nees) < len(p.nees)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_gnss_lowpass_outage_edges_are_not_overconfident() -> None:
    """The GNSS-only baseline's layers next to the outage average windows cut by the gap
    (fewer fixes, a shorter span, centred away from the sample): their sigma carries the
    fixes actually in the window, the swing the short span leaves and the wind's change
    to the fixes' mean height; tested on their own."""
    p = _monte_carlo("jam")["gnss_lowpass"]
    edge = p.nees[p.outage]
    n = len(edge)
    assert n >= len(SEEDS)
    _, hi, clo, chi = _bounds(n)
    mean, cover = _mean_and_cover(edge)
    assert mean <= hi, f"edge layers: mean NEES {mean:.2f} > {hi:.2f} (N={n})"
    assert clo <= cover <= chi, f"edge layers: coverage {cover:.3f} (N={n})"


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("estimator", ["fgo", "gnss_lowpass"])
def test_launch_layer_is_not_overconfident(estimator: str) -> None:
    """The first layer after release, one per flight (the ``gnss`` case; the ``jam``
    case flies the same trajectories): mean NEES under the chi-square upper bound for
    the number of flights, coverage of the 95 % ellipse not below the binomial bound."""
    nees = _monte_carlo("gnss")[estimator].launch_nees
    assert len(nees) == len(SEEDS)
    _, hi, clo, chi = _bounds(len(nees))
    mean, cover = _mean_and_cover(nees)
    assert mean <= hi, f"{estimator} first layer: mean NEES {mean:.2f} > {hi:.2f}"
    assert clo <= cover <= chi, f"{estimator} first layer: coverage {cover:.3f}"
