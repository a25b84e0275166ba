"""Whole-angle rotations, §2.4.1: exact relations against independent geometry, the
small-angle forms against the exact ones with their documented 1 % ranges, validation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from theory_mc import angle_between, unit

from alignenv.theory import rotations as R
from alignenv.theory import whole_angle, whole_angle_from_axis_angles


def _rot(rng, n, max_angle=np.pi):
    axis = unit(rng.standard_normal((n, 3)))
    ang = rng.uniform(0, max_angle, n)
    return Rotation.from_rotvec(axis * ang[:, None]).as_matrix(), ang, axis


def test_whole_angle_eq_2_4_15_matches_rotation_angle(rng):
    M, ang, _ = _rot(rng, 500)
    np.testing.assert_allclose(whole_angle(M), ang, atol=1e-9)
    assert whole_angle(np.eye(3)) == 0.0
    np.testing.assert_allclose(np.trace(M, axis1=1, axis2=2), 1 + 2 * np.cos(ang), atol=1e-12)


def test_whole_angle_precise_for_tiny_angles():
    M = Rotation.from_rotvec([1e-9, 0, 0]).as_matrix()
    assert whole_angle(M) == pytest.approx(1e-9, rel=1e-6)  # arccos would give ~0 or 2e-8


def test_axis_angles_exact_eq_2_4_32(rng):
    M, ang, _ = _rot(rng, 500)
    phi = R.axis_angles(M)
    np.testing.assert_allclose(whole_angle_from_axis_angles(phi), ang, atol=1e-7)
    np.testing.assert_allclose(np.cos(phi).sum(axis=1), np.trace(M, axis1=1, axis2=2))  # 2.4-31


def test_eq_2_4_7_against_rotated_axis_geometry(rng):
    M, ang, axis = _rot(rng, 500)
    for i in range(3):
        e = np.eye(3)[i]
        phi_geo = angle_between(np.broadcast_to(e, (500, 3)), M[:, :, i])  # angle(e_i, R e_i)
        psi = np.arccos(np.clip(axis[:, i], -1, 1))
        np.testing.assert_allclose(R.axis_angle_from_whole_angle(ang, psi), phi_geo, atol=1e-9)
    assert np.all(R.axis_angle_from_whole_angle(ang, psi) <= ang + 1e-12)  # eq. 2.4-2


def _worst_10(P, rng):
    n = unit(rng.standard_normal((5000, 3)))
    phi = R.axis_angle_from_whole_angle(P, np.arccos(np.abs(n)))
    return np.max(np.abs(R.whole_angle_from_axis_angles_small(phi) / P - 1))


def test_small_angle_eq_2_4_10_one_percent_range(rng):
    """Documented: 2.4-10 within 1 % of 2.4-32 for Phi <= 0.83 rad, any axis."""
    assert _worst_10(0.80, rng) < 0.01
    assert _worst_10(0.88, rng) > 0.01


def test_small_angle_eq_2_4_8_one_percent_range():
    """Documented: 2.4-8 within 1 % of 2.4-7 for Phi <= 0.488 rad (worst as psi -> 0)."""
    psi = np.linspace(1e-3, np.pi / 2, 200)
    for P, ok in ((0.48, True), (0.50, False)):
        err = np.max(np.abs(R.axis_angle_from_whole_angle_small(P, psi)
                            / R.axis_angle_from_whole_angle(P, psi) - 1))
        assert bool(err < 0.01) is ok


def test_euler_traces_eqs_2_4_22_23_29_match_matrix_products(rng):
    t = rng.uniform(-np.pi, np.pi, (3, 200))
    L, M, N = R.euler_L(t[0]), R.euler_M(t[1]), R.euler_N(t[2])
    tr = lambda X: np.trace(X, axis1=-2, axis2=-1)  # noqa: E731
    for prod in (L @ M @ N, M @ N @ L, N @ L @ M):
        np.testing.assert_allclose(R.euler_trace(*t, "LMN"), tr(prod), atol=1e-12)
    for prod in (L @ N @ M, N @ M @ L, M @ L @ N):
        np.testing.assert_allclose(R.euler_trace(*t, "LNM"), tr(prod), atol=1e-12)
    N1, L2 = R.euler_N(t[0]), R.euler_L(t[1])
    np.testing.assert_allclose(R.euler_trace_313(*t), tr(N1 @ L2 @ N), atol=1e-12)
    np.testing.assert_allclose(R.whole_angle_euler(*t), whole_angle(L @ M @ N), atol=1e-7)


def _worst(P, rng, exact, small, floor=0.0):
    d = unit(rng.standard_normal((5000, 3))) * P
    ex, sm = exact(*d.T), small(*d.T)
    m = ex > floor * P
    return np.max(np.abs(sm[m] / ex[m] - 1))


def test_small_angle_euler_eq_2_4_25_one_percent_range(rng):
    """Documented: 2.4-25 within 1 % of the exact 2.4-22/2.4-23 only for Phi <= 0.10 rad
    (the dropped s1 s2 s3 term is third order, so the error grows linearly)."""
    for sense in ("LMN", "LNM"):
        ex = lambda a, b, c, s=sense: R.whole_angle_euler(a, b, c, s)  # noqa: E731
        assert _worst(0.095, rng, ex, R.whole_angle_euler_small) < 0.01
        assert _worst(0.11, rng, ex, R.whole_angle_euler_small) > 0.01


def test_small_angle_313_eq_2_4_30_one_percent_range(rng):
    """Documented: 2.4-30 within 1 % of 2.4-29 for Phi <= 0.82 rad (where Phi > 0.2 |theta|)."""
    assert _worst(0.78, rng, R.whole_angle_313, R.whole_angle_313_small, 0.2) < 0.01
    assert _worst(0.88, rng, R.whole_angle_313, R.whole_angle_313_small, 0.2) > 0.01


def test_vertical_azimuth_eq_2_4_27():
    """Vertical error theta_v about both level axes and azimuth error theta_a."""
    tv, ta = 1e-4, 3e-4
    M = R.euler_L(tv) @ R.euler_M(tv) @ R.euler_N(ta)
    assert R.whole_angle_vertical_azimuth(tv, ta) == pytest.approx(whole_angle(M), rel=1e-4)


def test_nonorthogonal_trace_eq_2_4_36_and_skew_refinement(rng):
    """tr R* = 1 + 2 cos Phi holds for a skewed frame (2.4-36), but sum cos phi_i (2.4-37)
    does not: for a rotation Phi about axis 1 of the frame (e1, (cos t, sin t, 0), e3) the
    axis angles give Phi sqrt((1 + sin^2 t)/2) through 2.4-10 (docs/errata.md)."""
    t = np.deg2rad(60)
    basis = np.array([[1, 0, 0], [np.cos(t), np.sin(t), 0], [0, 0, 1.0]])
    Mrot, ang, _ = _rot(rng, 1, 0.5)
    rotated = basis @ Mrot[0].T
    Rs = R.nonorthogonal_rotation_matrix(basis, rotated)
    assert R.whole_angle_nonorthogonal(Rs) == pytest.approx(ang[0], abs=1e-9)
    P = 0.01
    Rx = Rotation.from_rotvec([P, 0, 0]).as_matrix()
    phi = angle_between(basis, basis @ Rx.T)
    assert R.whole_angle_from_axis_angles_small(phi) == pytest.approx(
        P * np.sqrt((1 + np.sin(t) ** 2) / 2), rel=1e-4)
    assert abs(R.whole_angle_from_axis_angles(phi) / P - 1) > 0.05  # not skew-independent


def test_rotation_validation():
    with pytest.raises(ValueError, match="not a rotation"):
        whole_angle(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="not a rotation"):
        whole_angle(np.eye(3) * 1.01)
    with pytest.raises(ValueError, match=r"shape"):
        whole_angle(np.eye(2))
    with pytest.raises(ValueError, match="phi"):
        whole_angle_from_axis_angles([0.1, -0.2, 0.1])
    with pytest.raises(ValueError, match="axis angles of a rotation"):
        whole_angle_from_axis_angles([np.pi, np.pi, np.pi])
    with pytest.raises(ValueError, match="trace"):
        R.whole_angle_from_trace(3.5)
    with pytest.raises(ValueError, match="sense"):
        R.euler_trace(0.1, 0.1, 0.1, "LLL")
