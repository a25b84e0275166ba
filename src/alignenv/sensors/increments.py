"""Truth samples -> IMU increments, and the rate bookkeeping between sim and IMU.

A strapdown IMU does not output rates; it outputs the integrals of angular rate
and specific force, resolved in its own (rotating) case axes, over each IMU
interval:

    delta_theta_k = int_{t_k}^{t_k + T} omega_is_s(t) dt
    delta_v_k     = int_{t_k}^{t_k + T} f_s(t) dt

(no coning or sculling compensation -- those belong to the strapdown
algorithm that consumes the increments).  :func:`integrate_increments` forms
these integrals from the simulation's sub-step samples with the composite
trapezoidal rule, which is exact for signals that are piecewise linear between
samples and has error ``-(T h^2 / 12) * mean(x'')`` otherwise (``h`` the
simulation step).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import require

Array = NDArray[np.float64]

__all__ = ["integrate_increments", "substeps_per_interval"]


def substeps_per_interval(sim_rate_hz: float, imu_rate_hz: float) -> int:
    """Number of simulation steps per IMU interval; ``ValueError`` if not an integer.

    >>> substeps_per_interval(240.0, 120.0)
    2
    """
    require(np.isfinite(sim_rate_hz) and sim_rate_hz > 0, "sim_rate_hz", sim_rate_hz, "> 0")
    require(np.isfinite(imu_rate_hz) and imu_rate_hz > 0, "imu_rate_hz", imu_rate_hz, "> 0")
    ratio = sim_rate_hz / imu_rate_hz
    n = int(round(ratio))
    require(
        n >= 1 and abs(ratio - n) <= 1e-9 * ratio,
        "imu_rate_hz",
        imu_rate_hz,
        f"an integer divisor of sim_rate_hz={sim_rate_hz!r}",
    )
    return n


def integrate_increments(
    omega_samples: Array, f_samples: Array, dt_sim: float, substeps: int
) -> tuple[Array, Array]:
    """Per-IMU-interval delta-theta and delta-v from sub-step truth samples.

    Parameters
    ----------
    omega_samples, f_samples:
        ``(M * substeps + 1, 3)`` samples (or ``(N, M * substeps + 1, 3)`` for N slots) of
        the angular rate [rad/s] and the specific force [m/s^2] in the sensor's own axes,
        at the simulation times ``t_0, t_0 + dt_sim, ...`` (both ends of every interval
        included; consecutive intervals share their boundary sample).
    dt_sim:
        Simulation step [s].
    substeps:
        Simulation steps per IMU interval (see :func:`substeps_per_interval`).

    Returns
    -------
    (dtheta, dv):
        ``(M, 3)`` (or ``(N, M, 3)``) increments [rad], [m/s] by the composite
        trapezoidal rule.
    """
    require(int(substeps) == substeps and substeps >= 1, "substeps", substeps, "integer >= 1")
    require(np.isfinite(dt_sim) and dt_sim > 0, "dt_sim", dt_sim, "> 0")
    w = np.asarray(omega_samples, dtype=float)
    f = np.asarray(f_samples, dtype=float)
    require(w.ndim in (2, 3) and w.shape[-1] == 3, "omega_samples.shape", w.shape,
            "(M*substeps+1, 3) or (N, M*substeps+1, 3)")
    require(f.shape == w.shape, "f_samples.shape", f.shape, f"equal to omega_samples {w.shape}")
    k = w.shape[-2] - 1
    require(k >= substeps and k % substeps == 0, "omega_samples.shape[-2]", w.shape[-2],
            f"M*substeps+1 with substeps={substeps}, M >= 1")
    return _trapz_blocks(w, dt_sim, substeps), _trapz_blocks(f, dt_sim, substeps)


def _trapz_blocks(x: Array, h: float, m: int) -> Array:
    """Sum over each block of m sub-intervals of ``h (x_j + x_{j+1}) / 2``."""
    seg = 0.5 * h * (x[..., :-1, :] + x[..., 1:, :])  # (..., M*m, 3) per sub-step integrals
    return seg.reshape(*seg.shape[:-2], -1, m, 3).sum(axis=-2)
