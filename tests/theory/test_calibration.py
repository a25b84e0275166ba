"""Appendix A: two-position calibration and the numbers stated there."""

from __future__ import annotations

import numpy as np
import pytest
from theory_mc import assert_agrees

from alignenv.theory import calibration as cal
from alignenv.theory.constants import ARCSEC, MRAD


def test_two_position_recovers_bias_and_scale():
    a0, a1 = 3e-5, 1.0002
    a0h, a1h = cal.two_position_calibration(a0 + a1, a0 - a1, 1.0)
    assert (a0h, a1h) == (pytest.approx(a0), pytest.approx(a1))


def test_appendix_a_statements():
    """'an uncertainty in this angle of up to 1 milliradian still guarantees knowledge of the
    input magnitude to at least five parts in 10^7'; 'For an uncertainty (1 sigma) of
    5 x 10^-7 |g| in x_i*, a0 has an uncertainty (1 sigma) of 3.5 x 10^-7 g'; 'l_sa may be
    placed normal to g within 3.5 x 10^-4 milliradian (or somewhat less than 0.1 arc sec)';
    'An orthogonality accuracy of 1 milliradian can be had for a magnitude uncertainty of only
    1 part in 10^3'."""
    assert cal.magnitude_error_from_angle(1 * MRAD) <= 5e-7
    s0 = cal.two_position_bias_sigma(5e-7)
    assert round(s0, 8) == 3.5e-7
    ang = cal.null_placement_sigma(s0, 1.0)
    assert round(ang / MRAD, 5) == 3.5e-4 and ang < 0.1 * ARCSEC
    assert cal.null_placement_sigma(1e-3, 1.0) == pytest.approx(1 * MRAD)


def test_two_position_bias_sigma_monte_carlo(rng):
    """Readings with independent noise sigma: the spread of a0 = (x1 + x2)/2 is sigma/sqrt 2."""
    n = 200_000
    x1 = 1.0 + rng.normal(0, 5e-7, n)
    x2 = -1.0 + rng.normal(0, 5e-7, n)
    a0, _ = cal.two_position_calibration(x1, x2, 1.0)
    assert_agrees(a0 ** 2, cal.two_position_bias_sigma(5e-7) ** 2, "App. A")


def test_calibration_validation():
    with pytest.raises(ValueError, match="magnitude"):
        cal.two_position_calibration(1.0, -1.0, 0.0)
    with pytest.raises(ValueError, match="sigma_reading"):
        cal.two_position_bias_sigma(-1.0)
    assert np.isfinite(cal.magnitude_error_from_angle(np.pi))
