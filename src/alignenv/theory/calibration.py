"""Appendix A of Lipton (1967): the linear accelerometer and its two-position calibration.

Calibration is the inverse of alignment: a0 and a1 need the *magnitude* of the
reference vector precisely and its direction only crudely; the sensitive-axis
location needs the direction precisely.  Units: readings and a0 in the units
of the reference vector (e.g. g), angles in rad.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _checks as ck

__all__ = [
    "two_position_calibration",
    "magnitude_error_from_angle",
    "two_position_bias_sigma",
    "null_placement_sigma",
]


def two_position_calibration(reading_up: Any, reading_down: Any, magnitude: Any) -> tuple[Any, Any]:
    """Bias and scale factor from readings with the axis parallel and anti-parallel to g (App. A).

    ``a0 = (x1 + x2) / 2`` and ``a1 = (x1 - x2) / (2 |g|)`` for the normalised
    model ``x = a0 + a1 (g . 1_sa)`` of eq. 2.4-55.  Returns ``(a0, a1)``.
    """
    x1, x2 = ck.arr(reading_up, "reading_up"), ck.arr(reading_down, "reading_down")
    g = ck.positive(magnitude, "magnitude")
    return ck.out(0.5 * (x1 + x2)), ck.out(0.5 * (x1 - x2) / g)


def magnitude_error_from_angle(angle: Any) -> Any:
    """Fractional error of the sensed magnitude for an axis misplaced by *angle*: ``1 - cos angle``.

    App. A: "an uncertainty in this angle of up to 1 milliradian still guarantees
    knowledge of the input magnitude to at least five parts in 10^7".
    """
    return ck.out(1.0 - np.cos(ck.interval(angle, "angle", 0.0, np.pi)))


def two_position_bias_sigma(sigma_reading: Any) -> Any:
    """Standard deviation of a0 from two independent readings: ``sigma / sqrt 2`` (App. A)."""
    return ck.out(ck.nonneg(sigma_reading, "sigma_reading") / np.sqrt(2.0))


def null_placement_sigma(sigma_a0: Any, magnitude: Any) -> Any:
    """How well the axis can be placed normal to g given a0's uncertainty, ``sigma_a0 / |g|`` [rad].

    The small-angle null condition of eq. 2.4-73 with a1 = 1.
    """
    return ck.out(ck.nonneg(sigma_a0, "sigma_a0") / ck.positive(magnitude, "magnitude"))
