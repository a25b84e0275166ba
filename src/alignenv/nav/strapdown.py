"""Strapdown inertial navigation in the local NED frame (WGS-84).

Integrates angular-rate and specific-force increments (delta-theta,
delta-v) into attitude ``C_nb``, NED velocity and geodetic position.  Gravity
is :func:`alignenv.nav.earth.gravity_n` (JSBSim's J2 field plus the
centrifugal term), Earth rate and transport rate are those of
:mod:`alignenv.nav.earth`.

Per interval of length ``dt`` with increments ``dth``, ``dv``:

* attitude: ``C_nb+ = C_{n+ n} C_nb C_{b b+}`` with ``C_{b b+} = exp([a x])``,
  ``a = dth + coning`` and ``C_{n+ n} = exp(-[zeta x])``,
  ``zeta = (omega_ie + omega_en) dt`` at mid-interval;
* velocity: ``v+ = v + C_nb (dv + dth x dv / 2 + sculling) - zeta x (C_nb dv) / 2
  + (g - (2 omega_ie + omega_en) x v) dt``;
* position: trapezoidal in latitude, longitude and height.

``coning="two_sample"`` adds the classic previous-sample corrections
``dth_prev x dth / 12`` and ``(dth_prev x dv + dv_prev x dth) / 12``, right
for a rate that varies smoothly within an interval.  ``coning="none"``
leaves them out, right when the rate is constant within each interval (as in
JSBSim's own rectangular attitude integration at the simulation rate, see
:class:`alignenv.sim.truth.IncrementIntegrator`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from alignenv.nav import earth
from alignenv.nav.rotations import dcm_from_rotvec, orthonormalize

Array = NDArray[np.float64]

_CONING = ("none", "two_sample")


@dataclass
class NavState:
    """Navigation state: attitude ``C_nb``, NED velocity [m/s], geodetic lat, lon [rad], h [m]."""

    C_nb: Array
    v_n: Array
    lat: float
    lon: float
    h: float

    def copy(self) -> NavState:
        return NavState(self.C_nb.copy(), self.v_n.copy(), self.lat, self.lon, self.h)


class Strapdown:
    """NED strapdown mechanization driven by IMU increments.

    Parameters
    ----------
    state:
        Initial navigation state (copied).
    dt:
        IMU interval [s].
    coning:
        ``"none"`` or ``"two_sample"`` (see the module docstring).
    """

    def __init__(self, state: NavState, dt: float, coning: str = "none") -> None:
        if coning not in _CONING:
            raise ValueError(f"coning={coning!r} is invalid; allowed: {_CONING}")
        if not dt > 0:
            raise ValueError(f"dt={dt!r} is invalid; allowed: > 0 s")
        self.state = state.copy()
        self.dt = float(dt)
        self.coning = coning
        self._dth_prev = np.zeros(3)
        self._dv_prev = np.zeros(3)
        self._first = True
        self._count = 0

    def update(self, dth: Array, dv: Array) -> NavState:
        """Advance one IMU interval with increments *dth* [rad], *dv* [m/s] (body axes)."""
        s = self.state
        dt = self.dt
        dth = np.asarray(dth, dtype=float)
        dv = np.asarray(dv, dtype=float)
        if self.coning == "two_sample" and not self._first:
            a = dth + np.cross(self._dth_prev, dth) / 12.0
            scul = (np.cross(self._dth_prev, dv) + np.cross(self._dv_prev, dth)) / 12.0
        else:
            a = dth
            scul = 0.0
        dv_b = dv + 0.5 * np.cross(dth, dv) + scul

        # Mid-interval navigation-frame rates (extrapolated with the current velocity).
        lat, h, v = s.lat, s.h, s.v_n
        w_ie = earth.earth_rate_n(lat)
        w_en = earth.transport_rate_n(lat, h, v)
        zeta = (w_ie + w_en) * dt
        dv_n_sf = s.C_nb @ dv_b
        dv_n_sf = dv_n_sf - 0.5 * np.cross(zeta, dv_n_sf)
        g = earth.gravity_n(lat, s.lon, h)
        # Predictor for mid-interval Coriolis/gravity.
        v_pred = v + dv_n_sf + (g - np.cross(2.0 * w_ie + w_en, v)) * dt
        v_mid = 0.5 * (v + v_pred)
        rm, rn = earth.radii(lat)
        lat_mid = lat + 0.5 * v_mid[0] / (rm + h) * dt
        h_mid = h - 0.5 * v_mid[2] * dt
        w_ie_m = earth.earth_rate_n(lat_mid)
        w_en_m = earth.transport_rate_n(lat_mid, h_mid, v_mid)
        g_m = earth.gravity_n(lat_mid, s.lon, h_mid)
        v_new = v + dv_n_sf + (g_m - np.cross(2.0 * w_ie_m + w_en_m, v_mid)) * dt

        # Position (trapezoidal).
        v_avg = 0.5 * (v + v_new)
        rm, rn = earth.radii(lat_mid)
        h_new = h - v_avg[2] * dt
        lat_new = lat + v_avg[0] / (rm + h_mid) * dt
        lon_new = s.lon + v_avg[1] / ((rn + h_mid) * math.cos(lat_mid)) * dt

        # Attitude.
        zeta_m = (w_ie_m + w_en_m) * dt
        C_new = dcm_from_rotvec(-zeta_m) @ s.C_nb @ dcm_from_rotvec(a)
        self._count += 1
        if self._count % 1000 == 0:
            C_new = orthonormalize(C_new)

        self.state = NavState(C_new, v_new, lat_new, lon_new, h_new)
        self._dth_prev = dth
        self._dv_prev = dv
        self._first = False
        return self.state

    def run(self, dth: Array, dv: Array) -> NavState:
        """Apply a batch of increments (N, 3) in order; returns the final state."""
        for k in range(dth.shape[0]):
            self.update(dth[k], dv[k])
        return self.state
