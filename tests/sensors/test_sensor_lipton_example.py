"""Lipton's worked example (§2.4.2.5) through the IMU model: null-seeking levelling.

Two accelerometers (x, y) are nulled in gravity; the indicated vertical is the
nominal z axis, and the error is the angle between it and the true direction
of g.  To first order each nulled axis contributes
``delta_i = -a0_i / g - t_i``, with ``t_i = alpha_i sin(eta_i)`` the
out-of-plane component of its sensitive-axis tilt.  With alpha Rayleigh of
RMS alpha_sa and eta uniform, ``t_i ~ N(0, alpha_sa^2 / 2)`` exactly, so

    E[alpha^2] = 2 (sigma_a0 / g)^2 + alpha_sa^2 = 5e-9 + 1e-8  ->  0.1225 mrad rms.

The thesis quotes 0.158 mrad for this case, from ``alpha_SA^2 = 2 alpha_sa^2``
(eq. 2.4-85, via eq. 2.4-84 whose leading factor 2 the exact cone geometry of
Fig. 2-13b / eq. 2.4-83 does not reproduce: the normal of the plane of two
tilted axes moves by ``alpha_1 cos(eta_1)`` and ``alpha_2 cos(eta_2)``, whose mean
squares add to alpha_sa^2).  This test pins the simulation to the exact
geometry; the discrepancy is recorded in docs/sensors.md for the theory layer.
"""

from __future__ import annotations

import math

import numpy as np

from alignenv.sensors import Imu, lipton1967
from alignenv.units import G0


def _null_seek(imu: Imu) -> float:
    """Tilt [rad] of the nominal z axis from g after nulling the x and y accelerometers."""
    dt = imu.dt
    d = np.array([0.0, 0.0, 1.0])  # direction of the specific force (up) in the case frame
    for _ in range(4):  # the problem is linear to first order: converges in 2-3 steps
        _, dv = imu.measure(np.zeros((1, 3)), (G0 * dt * d)[None, :])
        y = dv[0, :2] / (G0 * dt)
        d = d.copy()
        d[:2] -= y
        d /= np.linalg.norm(d)
    return math.atan2(math.hypot(d[0], d[1]), d[2])


def test_null_seeking_rms_matches_exact_cone_geometry() -> None:
    n = 4000
    tilts = np.array([_null_seek(Imu(lipton1967(), np.random.default_rng(s))) for s in range(n)])
    ms = float(np.mean(tilts**2))
    expect = 2 * (5e-5) ** 2 + (1e-4) ** 2  # 1.5e-8 rad^2
    # alpha^2 / expect ~ chi2_2 / 2 (two independent equal-variance normals): rel. std 1/sqrt(n)
    assert abs(ms / expect - 1) < 4.5 / math.sqrt(n)
    # the thesis' 0.158 mrad (2.5e-8 rad^2) is 67 % above and clearly excluded
    assert ms < 0.8 * 0.158e-3**2
