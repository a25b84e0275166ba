"""Physical constants and unit factors used by :mod:`alignenv.theory` (SI).

The theory layer depends on nothing but numpy, scipy, :mod:`alignenv.errors` and
:mod:`alignenv.units`, the one source of standard gravity and of the unit factors the
two share (foot, degree, hour).
"""

from __future__ import annotations

from alignenv.units import DEG, FT, G0, HOUR

__all__ = ["ARCMIN", "ARCSEC", "DEG", "EARTH_RADIUS", "EARTH_RATE", "FT", "G0", "HOUR", "MILE",
           "MPH", "MRAD"]

#: Earth's sidereal rotation rate [rad/s] (WGS-84 / IERS value).
EARTH_RATE = 7.292115e-5
#: Mean Earth radius [m] (IUGG mean radius R1), the ``R`` of eqs. 3.3-3 to 3.3-5.
EARTH_RADIUS = 6371008.8
# G0: standard gravity [m/s^2] (alignenv.units); the thesis expresses biases "in
# equivalent g's".

MILE = 1609.344  # m per statute mile
MPH = MILE / 3600.0  # m/s per mile per hour
ARCMIN = DEG / 60.0  # rad per minute of arc
ARCSEC = DEG / 3600.0  # rad per second of arc
MRAD = 1e-3  # rad per milliradian
