"""WGS-84 Earth model: radii, Earth rate, transport rate, gravity; flat-Earth north/east.

Gravity is the J2 model JSBSim itself uses by default
(``simulation/gravity-model`` = 1, ``FGInertia::GetGravityJ2``) with JSBSim's
constants, so that the truth read from JSBSim and the strapdown integration
of :mod:`alignenv.nav.strapdown` see the same field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.units import FT

Array = NDArray[np.float64]

#: WGS-84 semi-major axis [m] (JSBSim: 20925646.32546 ft).
A = 20925646.32546 * FT
#: WGS-84 semi-minor axis [m] (JSBSim: 20855486.5951 ft).
B = 20855486.5951 * FT
#: Flattening and first eccentricity squared.
F = (A - B) / A
E2 = 1.0 - (B / A) ** 2
#: Earth rotation rate [rad/s] (JSBSim's ``FGInertia`` value).
OMEGA_IE = 0.00007292115
#: Gravitational parameter GM [m^3/s^2] (JSBSim: 14.0764417572e15 ft^3/s^2).
GM = 14.0764417572e15 * FT**3
#: Second zonal harmonic (JSBSim's value).
J2 = 1.0826266836e-03
#: Radius [m] of the sphere of :func:`local_north_east` (plots and telemetry only).
LOCAL_RADIUS = 6.371e6


def local_north_east(lat: Any, lon: Any, lat0: float, lon0: float) -> tuple[Any, Any]:
    """North and east [m] of (*lat*, *lon*) from (*lat0*, *lon0*) [rad] on a flat Earth:
    ``north = (lat - lat0) R``, ``east = (lon - lon0) R cos(lat0)`` with the sphere
    radius ``R`` = :data:`LOCAL_RADIUS` (track plots and telemetry; floats or arrays)."""
    return (lat - lat0) * LOCAL_RADIUS, (lon - lon0) * LOCAL_RADIUS * math.cos(lat0)


def radii(lat: float) -> tuple[float, float]:
    """Meridian radius R_M and prime-vertical radius R_N [m] at geodetic latitude *lat*."""
    s2 = math.sin(lat) ** 2
    d = 1.0 - E2 * s2
    rn = A / math.sqrt(d)
    rm = A * (1.0 - E2) / (d * math.sqrt(d))
    return rm, rn


def earth_rate_n(lat: float) -> Array:
    """Earth rate omega_ie in NED [rad/s]."""
    return np.array([OMEGA_IE * math.cos(lat), 0.0, -OMEGA_IE * math.sin(lat)])


def transport_rate_n(lat: float, h: float, v_n: Array) -> Array:
    """Transport rate omega_en in NED [rad/s] for geodetic *lat*, height *h* and velocity *v_n*."""
    rm, rn = radii(lat)
    return np.array(
        [
            v_n[1] / (rn + h),
            -v_n[0] / (rm + h),
            -v_n[1] * math.tan(lat) / (rn + h),
        ]
    )


def ecef_from_geodetic(lat: float, lon: float, h: float) -> Array:
    """ECEF position [m] of a geodetic point."""
    _, rn = radii(lat)
    cl, sl = math.cos(lat), math.sin(lat)
    return np.array(
        [
            (rn + h) * cl * math.cos(lon),
            (rn + h) * cl * math.sin(lon),
            (rn * (1.0 - E2) + h) * sl,
        ]
    )


def dcm_en(lat: float, lon: float) -> Array:
    """``C_en``: NED (geodetic) to ECEF."""
    cl, sl = math.cos(lat), math.sin(lat)
    co, so = math.cos(lon), math.sin(lon)
    return np.array(
        [
            [-sl * co, -so, -cl * co],
            [-sl * so, co, -cl * so],
            [cl, 0.0, -sl],
        ]
    )


def gravitation_ecef(r_e: Array) -> Array:
    """Gravitational acceleration (J2, no centrifugal term) at ECEF position *r_e* [m/s^2]."""
    x, y, z = r_e
    r2 = x * x + y * y + z * z
    r = math.sqrt(r2)
    sinlat2 = z * z / r2
    a_r2 = A * A / r2
    k = 1.5 * J2 * a_r2
    common = -GM / (r2 * r)
    return np.array(
        [
            common * x * (1.0 + k * (1.0 - 5.0 * sinlat2)),
            common * y * (1.0 + k * (1.0 - 5.0 * sinlat2)),
            common * z * (1.0 + k * (3.0 - 5.0 * sinlat2)),
        ]
    )


def gravity_n(lat: float, lon: float, h: float) -> Array:
    """Apparent gravity (gravitation + centrifugal) in NED [m/s^2] at a geodetic point."""
    r_e = ecef_from_geodetic(lat, lon, h)
    w = np.array([0.0, 0.0, OMEGA_IE])
    g_e = gravitation_ecef(r_e) - np.cross(w, np.cross(w, r_e))
    return dcm_en(lat, lon).T @ g_e
