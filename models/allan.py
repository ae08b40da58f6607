"""Allan deviation of inertial-sensor records and closed forms for the standard noise terms.

Definitions follow IEEE Std 952-1997, Annex C [IEEE952] and El-Sheimy, Hou & Niu (2008)
[ElSheimy2008]. For a rate (or specific-force) record ``y[k]`` sampled at ``rate_hz`` the
cluster average over ``tau = m / rate_hz`` is formed from the integrated signal
``theta[k] = sum_{j<k} y[j] / rate_hz`` and the *overlapping* Allan variance is

    AVAR(tau) = 1 / (2 tau^2 (N - 2m + 1)) * sum_k (theta[k+2m] - 2 theta[k+m] + theta[k])^2,

k = 0 .. N - 2m (``theta`` has N + 1 entries, ``theta[0] = 0``).

Closed forms (one-sided conventions used throughout inswind: a white-noise root-PSD ``N``
gives a per-sample sigma ``N * sqrt(rate_hz)``):

* white noise (angle / velocity random walk):  ADEV(tau) = N / sqrt(tau)
* rate random walk with density K:             ADEV(tau) = K * sqrt(tau / 3)
* first-order Gauss-Markov, stationary sigma, correlation time T:

      AVAR(tau) = (2 sigma^2 T / tau) * [1 - (T / (2 tau)) (3 - 4 exp(-tau/T) + exp(-2 tau/T))]

  (from the autocorrelation ``sigma^2 exp(-|t|/T)``; [IEEE952] Annex C, [ElSheimy2008]).
  Its maximum is ``GM_ADEV_PEAK_FACTOR * sigma = 0.6174 sigma`` at
  ``tau = GM_TAU_PEAK_FACTOR * T = 1.8926 T``. This is what maps a datasheet "in-run bias
  stability" (the minimum of the Allan deviation curve) to a Gauss-Markov model:
  ``sigma = BI / 0.6174`` and ``T = tau_min / 1.8926`` (:func:`gauss_markov_from_bias_instability`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: max over tau of ADEV_GM(tau) / sigma (numerically: 0.617364...)
GM_ADEV_PEAK_FACTOR = 0.6173642831444414
#: argmax tau / T of the Gauss-Markov Allan deviation (numerically: 1.892617...)
GM_TAU_PEAK_FACTOR = 1.8926177792691046


def overlapping_adev(
    y: ArrayLike, rate_hz: float, taus_s: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Overlapping Allan deviation of a uniformly sampled record.

    Parameters
    ----------
    y : array_like, shape (N,) or (N, K)
        Samples (any unit, e.g. rad/s or m/s^2); time along axis 0, K independent channels.
    rate_hz : float
        Sample rate (Hz).
    taus_s : array_like, shape (M,)
        Requested averaging times (s); each is rounded to a whole number of samples
        ``m = round(tau * rate_hz) >= 1`` and must satisfy ``2 m < N``.

    Returns
    -------
    taus : ndarray, shape (M,)
        The averaging times actually used, ``m / rate_hz`` (s).
    adev : ndarray, shape (M,) or (M, K)
        Allan deviation, same unit as ``y``.

    Notes
    -----
    Overlapping estimator of [IEEE952] Annex C / [ElSheimy2008] eq. (5); see module docstring.
    """
    y_arr = np.asarray(y, dtype=float)
    squeeze = y_arr.ndim == 1
    if squeeze:
        y_arr = y_arr[:, None]
    n = y_arr.shape[0]
    theta = np.zeros((n + 1, y_arr.shape[1]))
    np.cumsum(y_arr, axis=0, out=theta[1:])
    theta /= rate_hz
    m_all = np.maximum(1, np.rint(np.asarray(taus_s, dtype=float) * rate_hz)).astype(int)
    adev = np.empty((m_all.size, y_arr.shape[1]))
    for i, m in enumerate(m_all):
        if 2 * m >= n:
            raise ValueError(f"tau = {m / rate_hz} s needs more than {n} samples")
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        tau = m / rate_hz
        adev[i] = np.sqrt(np.mean(d * d, axis=0) / (2.0 * tau * tau))
    taus = m_all / rate_hz
    return taus, (adev[:, 0] if squeeze else adev)


def white_noise_adev(tau_s: ArrayLike, density: float) -> NDArray[np.float64]:
    """ADEV of white noise with root-PSD ``density`` (unit/sqrt(Hz)): ``N / sqrt(tau)``."""
    return density / np.sqrt(np.asarray(tau_s, dtype=float))


def rate_random_walk_adev(tau_s: ArrayLike, density: float) -> NDArray[np.float64]:
    """ADEV of a random-walk bias with density ``K`` (unit/s/sqrt(Hz)): ``K sqrt(tau/3)``."""
    return density * np.sqrt(np.asarray(tau_s, dtype=float) / 3.0)


def gauss_markov_adev(tau_s: ArrayLike, sigma: float, tau_c_s: float) -> NDArray[np.float64]:
    """ADEV of a stationary first-order Gauss-Markov process (closed form, module docstring).

    Parameters
    ----------
    tau_s : array_like
        Averaging times (s).
    sigma : float
        Stationary standard deviation of the process (unit of the samples).
    tau_c_s : float
        Correlation time T (s).
    """
    x = np.asarray(tau_s, dtype=float) / tau_c_s
    avar = (2.0 * sigma**2 / x) * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))
    return np.sqrt(avar)


def gauss_markov_from_bias_instability(
    bias_instability: float, tau_min_s: float
) -> tuple[float, float]:
    """Gauss-Markov (sigma, T) whose Allan-deviation peak matches a datasheet bias stability.

    Parameters
    ----------
    bias_instability : float
        In-run bias stability quoted as the minimum of the Allan deviation curve (SI unit).
    tau_min_s : float
        Averaging time at which that minimum occurs (s).

    Returns
    -------
    sigma, tau_c_s : float
        ``sigma = BI / 0.6174`` and ``T = tau_min / 1.8926`` so that the GM ADEV equals BI at
        ``tau_min`` and is never larger. A GM process has an ADEV *bump*, not the flat
        flicker floor of a real sensor, so away from ``tau_min`` the model is lower than the
        datasheet curve (a documented simplification). If a vendor quotes the IEEE 952
        flicker coefficient B instead of the minimum, the minimum is 0.664 B.
    """
    return bias_instability / GM_ADEV_PEAK_FACTOR, tau_min_s / GM_TAU_PEAK_FACTOR


FLICKER_BANK_RATIO = 4.0  #: ratio of successive correlation times in :func:`flicker_gm_bank`


def flicker_gm_bank(bias_instability: float, tau_min_s: float, tau_max_s: float,
                    ratio: float = FLICKER_BANK_RATIO) -> tuple[NDArray[np.float64], float]:
    """A sum of independent first-order Gauss-Markov processes with a flat Allan floor:
    a bias-instability (flicker) floor of level ``bias_instability`` from ``tau_min_s``
    up to about ``tau_max_s / 8``.

    Flicker noise (PSD ``~ 1/f``, a flat Allan deviation [IEEE952] Annex C) is
    approximated by Gauss-Markov terms whose correlation times are spaced by a constant
    ``ratio``, all with the same stationary sigma: a sum of Lorentzian spectra with
    log-uniform corner frequencies is ``1/f`` between the lowest and highest corner
    ([Keshner]). The correlation times
    run from ``tau_min_s / 8`` (below the Allan minimum the white noise dominates) by
    ``ratio`` up to the first at or above ``tau_max_s``; the common sigma is set so that
    the bank's Allan deviation at ``tau_min_s`` equals ``bias_instability`` exactly (the
    sum of the terms' closed-form Allan variances), the same anchor as
    :func:`gauss_markov_from_bias_instability`. Unlike one Gauss-Markov term, whose Allan
    deviation falls as ``1/sqrt(tau)`` beyond its peak, the bank keeps the floor out to
    hours: the bias keeps wandering at the datasheet level over a whole flight.

    Returns
    -------
    tau_c_s : ndarray
        The correlation times (s).
    sigma : float
        The stationary sigma of each term (unit of ``bias_instability``).
    """
    if not (bias_instability >= 0.0 and tau_min_s > 0.0 and tau_max_s > tau_min_s
            and ratio > 1.0):
        raise ValueError("flicker_gm_bank needs bias_instability >= 0, 0 < tau_min_s < "
                         "tau_max_s and ratio > 1")
    taus = [tau_min_s / 8.0]
    while taus[-1] < tau_max_s:
        taus.append(taus[-1] * ratio)
    tau_c = np.array(taus)
    unit = float(np.sqrt(sum(gauss_markov_adev(tau_min_s, 1.0, t) ** 2 for t in tau_c)))
    return tau_c, bias_instability / unit


__all__ = [
    "FLICKER_BANK_RATIO",
    "GM_ADEV_PEAK_FACTOR",
    "GM_TAU_PEAK_FACTOR",
    "flicker_gm_bank",
    "gauss_markov_adev",
    "gauss_markov_from_bias_instability",
    "overlapping_adev",
    "rate_random_walk_adev",
    "white_noise_adev",
]
