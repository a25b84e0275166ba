"""The one home of the rotation and kinematics helpers (issue 14): nav/ and theory/ share
one whole angle and one set of Rodrigues coefficients, the velocity increment of a JSBSim
step is written once, and standard gravity and the flat-Earth radius are named once."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from alignenv.nav import earth
from alignenv.nav.kinematics import (
    IncrementIntegrator,
    cross,
    lever_arm_acceleration,
    lever_arm_specific_force,
    step_delta_v,
)
from alignenv.nav.rotations import (
    dcm_from_rotvec,
    dcm_from_rotvec_batch,
    rodrigues_coefficients,
    whole_angle,
)
from alignenv.theory import constants
from alignenv.theory import rotations as theory_rotations
from alignenv.units import G0

SRC = Path(__file__).resolve().parents[1] / "src" / "alignenv"


def test_nav_whole_angle_is_the_theory_function_without_the_check() -> None:
    rng = np.random.default_rng(1)
    axes = rng.standard_normal((50, 3))
    phis = axes / np.linalg.norm(axes, axis=1)[:, None] * 10.0 ** rng.uniform(-9, 0.45, (50, 1))
    Cs = [dcm_from_rotvec(p) for p in phis]
    for p, C in zip(phis, Cs, strict=True):
        got = whole_angle(C)
        assert type(got) is float
        assert got == theory_rotations.whole_angle(C)
        assert got == pytest.approx(float(np.linalg.norm(p)), rel=1e-12, abs=1e-15)
    # the stack (numpy arithmetic) agrees with one matrix at a time (Python floats)
    np.testing.assert_allclose(theory_rotations.whole_angle(np.array(Cs)),
                               [whole_angle(C) for C in Cs], rtol=1e-15, atol=1e-18)
    # check=False skips the rotation check; the default keeps it
    assert whole_angle(2.0 * np.eye(3)) == 0.0
    with pytest.raises(ValueError, match="not a rotation matrix"):
        theory_rotations.whole_angle(2.0 * np.eye(3))


@pytest.mark.parametrize("th", [0.0, 1e-9, 9.99e-7, 1.001e-6, 1e-3, 0.7, 3.0])
def test_rodrigues_coefficients_float_and_array(th: float) -> None:
    th2 = th * th
    a, b = rodrigues_coefficients(th2)
    assert type(a) is float and type(b) is float
    if th < 1e-6:  # the series: the limits 1 and 1/2 to double precision
        assert a == pytest.approx(1.0, rel=1e-12) and b == pytest.approx(0.5, rel=1e-12)
    else:
        assert a == pytest.approx(math.sin(th) / th, rel=1e-15)
        assert b == pytest.approx((1.0 - math.cos(th)) / th2, rel=1e-15)
    # elementwise on arrays, alone and beside angles on the other side of the switch
    for batch in (np.array([th2]), np.array([th2, 1e-14, 0.25])):
        A, B = rodrigues_coefficients(batch)
        assert A.shape == B.shape == batch.shape
        assert A[0] == pytest.approx(a, rel=1e-15) and B[0] == pytest.approx(b, rel=1e-15)


def test_dcm_from_rotvec_batch_is_dcm_from_rotvec_per_row() -> None:
    rng = np.random.default_rng(2)
    phi = rng.standard_normal((20, 3)) * 10.0 ** rng.uniform(-8, 0, (20, 1))
    phi[0] = 0.0
    for p, C in zip(phi, dcm_from_rotvec_batch(phi), strict=True):
        np.testing.assert_allclose(C, dcm_from_rotvec(p), rtol=0, atol=1e-15)


def test_step_delta_v_is_the_integrators_formula() -> None:
    rng = np.random.default_rng(3)
    dt, n = 1.0 / 120.0, 7
    omega = rng.standard_normal((n, 3)) * 0.5
    f = rng.standard_normal((n, 3)) * 5.0
    integ = IncrementIntegrator(dt)
    integ.reset(omega[0], f[0])
    dth, dv = integ.step_increments(omega[1:], f[1:])
    # the step that ends at state k+1 starts at state k; the one before at state k-1
    f_start, f_before = f[:-1], np.vstack([f[:1], f[:-2]])
    dth_before = np.vstack([omega[:1] * dt, dth[:-1]])
    assert np.array_equal(dv, step_delta_v(f_start, f_before, dth_before, dth, dt))
    # the equation itself: F = 1.5 f_k - 0.5 (f_{k-1} - dth_{k-1} x f_{k-1}),
    # dv = (F - dth_k x F / 2) dt
    F = 1.5 * f_start - 0.5 * (f_before - np.cross(dth_before, f_before))
    np.testing.assert_allclose(dv, (F - 0.5 * np.cross(dth, F)) * dt, rtol=1e-14, atol=1e-16)
    # no rotation, constant specific force: dv = f dt
    z = np.zeros((3, 3))
    c = np.tile([1.0, -2.0, 9.0], (3, 1))
    np.testing.assert_allclose(step_delta_v(c, c, z, z, dt), c * dt, rtol=1e-15)


def test_lever_arm_acceleration() -> None:
    rng = np.random.default_rng(4)
    w, wd = rng.standard_normal((2, 6, 3))
    r = np.array([-1.1, 2.9, 0.4])
    a = lever_arm_acceleration(w, wd, r)
    rr = np.broadcast_to(r, w.shape)
    np.testing.assert_allclose(a, cross(wd, rr) + cross(w, cross(w, rr)), rtol=1e-13,
                               atol=1e-14)
    f = rng.standard_normal((6, 3))
    np.testing.assert_allclose(lever_arm_specific_force(f, w, wd, r), f + a, rtol=1e-14,
                               atol=1e-14)


def test_local_north_east_floats_and_arrays() -> None:
    lat0, lon0 = 0.6, -2.1
    lat = np.array([0.6, 0.6001, 0.5995])
    lon = np.array([-2.1, -2.0998, -2.1003])
    north, east = earth.local_north_east(lat, lon, lat0, lon0)
    assert np.array_equal(north, (lat - lat0) * 6.371e6)
    assert np.array_equal(east, (lon - lon0) * 6.371e6 * math.cos(lat0))
    n1, e1 = earth.local_north_east(float(lat[1]), float(lon[1]), lat0, lon0)
    assert (n1, e1) == (north[1], east[1])
    assert n1 == pytest.approx(0.0001 * 6.371e6) and e1 == pytest.approx(
        0.0002 * 6.371e6 * math.cos(0.6))


def test_standard_gravity_and_the_flat_earth_radius_are_named_once() -> None:
    assert constants.G0 is G0 or constants.G0 == G0 == 9.80665
    where = {lit: sorted(str(p.relative_to(SRC)) for p in SRC.rglob("*.py")
                         if lit in p.read_text(encoding="utf-8"))
             for lit in ("9.80665", "6.371e6")}
    assert where == {"9.80665": ["units.py"], "6.371e6": ["nav/earth.py"]}
