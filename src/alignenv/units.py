"""Unit conversions at the library's boundaries (SI inside).

JSBSim boundary: feet, slugs, pounds-force.  User boundary: deg/h,
deg/sqrt(h), micro-g, ppm, micro-g/sqrt(Hz), m/s/sqrt(h).
"""

from __future__ import annotations

import math

#: Standard gravity [m/s^2] used for g-based units (micro-g, mg, load factor).
G0 = 9.80665
FT = 0.3048  # m per ft
SLUG = 14.593902937206364  # kg per slug
LBF = 4.4482216152605  # N per lbf
KT = 1852.0 / 3600.0  # m/s per knot
DEG = math.pi / 180.0
HOUR = 3600.0


def ft_to_m(x):
    """Feet to metres (works on floats and arrays)."""
    return x * FT


def m_to_ft(x):
    """Metres to feet."""
    return x / FT


def kt_to_mps(x):
    """Knots to m/s."""
    return x * KT


def mps_to_kt(x):
    """m/s to knots."""
    return x / KT


def deg_per_h(x: float) -> float:
    """deg/h to rad/s (gyro bias, drift)."""
    return x * DEG / HOUR


def to_deg_per_h(x: float) -> float:
    """rad/s to deg/h."""
    return x / DEG * HOUR


def deg_per_sqrt_h(x: float) -> float:
    """deg/sqrt(h) to rad/sqrt(s) (angle random walk)."""
    return x * DEG / math.sqrt(HOUR)


def to_deg_per_sqrt_h(x: float) -> float:
    """rad/sqrt(s) to deg/sqrt(h)."""
    return x / DEG * math.sqrt(HOUR)


def micro_g(x: float) -> float:
    """micro-g to m/s^2 (accelerometer bias)."""
    return x * 1e-6 * G0


def to_micro_g(x: float) -> float:
    """m/s^2 to micro-g."""
    return x / (1e-6 * G0)


def milli_g(x: float) -> float:
    """mg to m/s^2."""
    return x * 1e-3 * G0


def ppm(x: float) -> float:
    """Parts per million to a dimensionless fraction (scale factor)."""
    return x * 1e-6


def micro_g_per_sqrt_hz(x: float) -> float:
    """micro-g/sqrt(Hz) to m/s/sqrt(s) (velocity random walk as a white-noise density)."""
    return x * 1e-6 * G0


def mps_per_sqrt_h(x: float) -> float:
    """m/s/sqrt(h) to m/s/sqrt(s) (velocity random walk)."""
    return x / math.sqrt(HOUR)


def fps_per_sqrt_h(x: float) -> float:
    """ft/s/sqrt(h) to m/s/sqrt(s)."""
    return x * FT / math.sqrt(HOUR)
