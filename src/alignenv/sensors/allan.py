"""Overlapping Allan deviation of IMU increments, and the curves of the error terms.

For increments ``y_k`` (delta-theta or delta-v) at interval ``dt`` the
cumulative sum ``Theta_j`` is the integrated rate; the overlapping Allan
variance at cluster time ``tau = m dt`` is (IEEE Std 952, Annex C)

    AVAR(tau) = sum_k (Theta_{k+2m} - 2 Theta_{k+m} + Theta_k)^2 / (2 tau^2 (N + 1 - 2m)).

Reference curves (rate units): white noise of density ``N``:
``AVAR = N^2 / tau``; first-order Gauss-Markov of sigma ``s`` and correlation
time ``T``: ``AVAR = s^2 (2/x) [1 - (3 - 4 e^-x + e^-2x) / (2x)]``, ``x = tau/T``,
which peaks at ``tau = 1.893 T`` with ``ADEV = 0.6174 s``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import require

Array = NDArray[np.float64]

__all__ = [
    "GM_PEAK_ADEV_RATIO",
    "GM_PEAK_TAU_RATIO",
    "allan_deviation",
    "gauss_markov_avar",
    "white_noise_avar",
]

#: ADEV peak of a first-order Gauss-Markov process divided by its sigma.
GM_PEAK_ADEV_RATIO = 0.6173642830660974
#: Cluster time of that peak divided by the correlation time.
GM_PEAK_TAU_RATIO = 1.8926704430299823


def allan_deviation(increments: Array, dt: float,
                    m: Array | None = None) -> tuple[Array, Array]:
    """Overlapping Allan deviation of increments ``(N,)`` or ``(N, k)`` sampled every *dt*.

    Parameters
    ----------
    increments: per-interval increments (rad, m/s), columns are independent channels.
    dt: interval [s].
    m: cluster sizes (integers in ``[1, N // 2]``); default about 10 per decade.

    Returns
    -------
    (tau, adev): cluster times ``(M,)`` [s] and deviations ``(M,)`` or ``(M, k)``
    in rate units (rad/s, m/s^2).
    """
    y = np.asarray(increments, dtype=float)
    require(y.ndim in (1, 2) and y.shape[0] >= 4, "increments.shape", y.shape,
            "(N,) or (N, k) with N >= 4")
    require(np.isfinite(dt) and dt > 0, "dt", dt, "> 0")
    n = y.shape[0]
    if m is None:
        m = np.unique(np.round(np.logspace(0, np.log10(n // 2), 10 * max(1, int(np.log10(n)))))
                      .astype(int))
    m = np.asarray(m, dtype=int)
    require(m.ndim == 1 and m.size > 0 and bool(np.all((m >= 1) & (m <= n // 2))), "m", m,
            f"integers in [1, {n // 2}]")
    theta = np.concatenate([np.zeros((1,) + y.shape[1:]), np.cumsum(y, axis=0)])
    out = np.empty((m.size,) + y.shape[1:])
    for i, mm in enumerate(m):
        d = theta[2 * mm:] - 2.0 * theta[mm:-mm] + theta[:-2 * mm]
        out[i] = np.mean(d * d, axis=0) / (2.0 * (mm * dt) ** 2)
    return m * dt, np.sqrt(out)


def white_noise_avar(density: float, tau: Array) -> Array:
    """Allan variance ``N^2 / tau`` of white rate noise with density *density*."""
    return density**2 / np.asarray(tau, dtype=float)


def gauss_markov_avar(sigma: float, corr_time: float, tau: Array) -> Array:
    """Allan variance of a first-order Gauss-Markov rate of *sigma* and *corr_time*."""
    x = np.asarray(tau, dtype=float) / corr_time
    return sigma**2 * (2.0 / x) * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))
