"""Physical constants and unit factors used by :mod:`alignenv.theory` (SI).

The theory layer keeps its own copies so that it depends on nothing but numpy,
scipy and :mod:`alignenv.errors`.  The values agree with :mod:`alignenv.units`.
"""

from __future__ import annotations

import math

#: Earth's sidereal rotation rate [rad/s] (WGS-84 / IERS value).
EARTH_RATE = 7.292115e-5
#: Mean Earth radius [m] (IUGG mean radius R1), the ``R`` of eqs. 3.3-3 to 3.3-5.
EARTH_RADIUS = 6371008.8
#: Standard gravity [m/s^2]; the thesis expresses biases "in equivalent g's".
G0 = 9.80665

MILE = 1609.344  # m per statute mile
MPH = MILE / 3600.0  # m/s per mile per hour
FT = 0.3048  # m per foot
DEG = math.pi / 180.0  # rad per degree
ARCMIN = DEG / 60.0  # rad per minute of arc
ARCSEC = DEG / 3600.0  # rad per second of arc
MRAD = 1e-3  # rad per milliradian
HOUR = 3600.0  # s per hour
