"""The vector seeker (§2.4.2.1) and the single-instrument and null-pair results (§2.4.2.2-3):
Monte Carlo of the cone geometry, exact versus small-angle ranges, worked statements."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from theory_mc import angle_between, assert_agrees, on_cone

from alignenv.theory import vector_seeker as vs

N = 200_000
E3 = np.array([0.0, 0.0, 1.0])


def _seeker_sim(rng, aT, aS):
    """True axis on the cone alpha_T about V, assumed axis on the cone alpha_SA about it."""
    V = np.broadcast_to(E3, (N, 3))
    s = on_cone(rng, V, aT)
    a = on_cone(rng, s, aS)
    return angle_between(a, V)


@pytest.mark.parametrize(("aT", "aS"), [(1e-3, 6e-4), (1e-3, 1e-3), (2e-4, 1e-3)])
def test_seeker_mean_and_ms_eqs_2_4_47_48(rng, aT, aS):
    x = _seeker_sim(rng, np.full(N, aT), np.full(N, aS))
    assert_agrees(x, vs.seeker_mean(aT, aS), "2.4-47 mean")
    assert_agrees(x ** 2, vs.seeker_ms(aT ** 2, aS ** 2), "2.4-48 mean square")


def test_seeker_random_cone_angles_eq_2_4_49(rng):
    """alpha_T, alpha_SA random (Rayleigh): E alpha^2 = E aT^2 + E aS^2 (2.4-49), and the
    mean is the expectation of 2.4-47 over their distribution."""
    aT = rng.rayleigh(7e-4, N)
    aS = rng.rayleigh(4e-4, N)
    x = _seeker_sim(rng, aT, aS)
    assert_agrees(x ** 2, vs.seeker_ms(2 * 7e-4 ** 2, 2 * 4e-4 ** 2), "2.4-49")
    assert_agrees(x - vs.seeker_mean(aT, aS), 0.0, "E[2.4-47]")


def test_seeker_angle_exact_eq_2_4_43_and_small_2_4_46(rng):
    aT, aS = rng.uniform(0, 0.3, (2, 100))
    e1, e2 = rng.uniform(0, 2 * np.pi, (2, 100))
    eta = np.pi - (e1 - e2)
    cos_a = np.cos(aT) * np.cos(aS) + np.sin(aT) * np.sin(aS) * np.cos(eta)
    np.testing.assert_allclose(np.cos(vs.seeker_angle(aT, aS, e1, e2)), cos_a, atol=1e-12)
    small = vs.seeker_angle_small(aT * 1e-3, aS * 1e-3, e1, e2)
    np.testing.assert_allclose(small, vs.seeker_angle(aT * 1e-3, aS * 1e-3, e1, e2),
                               rtol=1e-6, atol=1e-12)


def _exact_mean(aT, aS):
    return quad(lambda e: vs.seeker_angle(aT, aS, e, 0.0), 0, 2 * np.pi)[0] / (2 * np.pi)


def test_seeker_mean_one_percent_range():
    """Documented: 2.4-47 within 1 % of the exact spherical mean for alpha_T = alpha_SA <= 0.42
    rad and alpha_SA = alpha_T / 2 <= 0.71 rad."""
    for r, lim in ((1.0, 0.42), (0.5, 0.71)):
        assert abs(vs.seeker_mean(0.97 * lim, 0.97 * lim * r)
                   / _exact_mean(0.97 * lim, 0.97 * lim * r) - 1) < 0.01
        assert abs(vs.seeker_mean(1.05 * lim, 1.05 * lim * r)
                   / _exact_mean(1.05 * lim, 1.05 * lim * r) - 1) > 0.01


def test_appendix_b_elliptic_parameter_convention():
    """B-13 with scipy's parameter m = k^2: B = C gives 4B/pi (E(1) = 1); C = 0 gives B."""
    assert vs.appendix_b_mean(1.0, 1.0) == pytest.approx(4 / np.pi)
    assert vs.appendix_b_mean(2.0, 0.0) == pytest.approx(2.0)
    B, C = 0.7, 0.3
    direct = quad(lambda e: np.sqrt(B * B + C * C + 2 * B * C * np.cos(e)), 0, 2 * np.pi)[0]
    assert vs.appendix_b_mean(B, C) == pytest.approx(direct / (2 * np.pi), rel=1e-10)
    assert vs.appendix_b_mean(0.0, 0.0) == 0.0


@pytest.mark.parametrize(("fn", "lim"), [
    (lambda e, ex: vs.magnitude_seek_angle(e, exact=ex), 0.118),
    (lambda e, ex: vs.magnitude_seek_angle(e, reading="low", exact=ex), 0.024),
    (lambda e, ex: vs.null_seek_angle(e, exact=ex), 0.174),
    (lambda e, ex: np.abs(vs.null_tilt(e, 1.0, exact=ex)), 0.243),
], ids=["2.4-52-high", "2.4-52-low", "2.4-53", "2.4-73"])
def test_single_instrument_small_forms_one_percent_range(fn, lim):
    """Documented ranges: eps_m <= 0.118 (high), 0.024 (low reading) for 2.4-52;
    eps_n <= 0.174 for 2.4-53; a0/V <= 0.243 for 2.4-73."""
    for e, ok in ((0.95 * lim, True), (1.05 * lim, False)):
        assert bool(abs(fn(e, False) / fn(e, True) - 1) < 0.01) is ok


def test_eq_2_4_52_versus_2_4_53_statement():
    """'For typical values of eps in 1e-1 to 1e-6 the capabilities vary by one-half an order
    of magnitude to over three orders of magnitude' (sqrt(2 eps) / eps)."""
    r = vs.magnitude_seek_angle(np.array([1e-1, 1e-6]), exact=False) / np.array([1e-1, 1e-6])
    assert 10 ** 0.5 <= r[0] < 10 ** 0.7 and r[1] > 1e3


def test_single_magnitude_angle_eq_2_4_56():
    assert vs.single_magnitude_angle(1e-4, 1e-4, 1.0) == pytest.approx(np.sqrt(4e-4))
    with pytest.raises(ValueError, match="low-reading"):
        vs.single_magnitude_angle(-2e-4, 1e-4, 1.0)


def test_null_pair_exact_against_geometry(rng):
    """Exact null-pair geometry for non-orthogonal axes against a direct construction."""
    th = rng.uniform(0.5, 2.5, 50)
    s1 = np.broadcast_to([1.0, 0, 0], (50, 3))
    s2 = np.stack([np.cos(th), np.sin(th), np.zeros(50)], axis=-1)
    a, b = rng.uniform(-0.05, 0.05, (2, 50))
    # find V with V . s1 = sin a, V . s2 = sin b by least squares on the unit sphere
    G = np.stack([s1, s2], axis=1)  # (50, 2, 3)
    t = np.stack([np.sin(a), np.sin(b)], axis=-1)
    inplane = np.einsum("nij,nj->ni", np.linalg.pinv(G), t)
    V = inplane + np.sqrt(1 - np.sum(inplane ** 2, axis=1))[:, None] * np.array([0, 0, 1.0])
    np.testing.assert_allclose(np.einsum("nij,nj->ni", G, V), t, atol=1e-14)
    alpha_T = angle_between(V, np.array([0, 0, 1.0]))
    np.testing.assert_allclose(vs.null_pair_angle(a, b, th, model="exact"), alpha_T, atol=1e-12)
    # eq. 2.4-77 is exact only at theta = 90 deg (to first order)
    assert np.max(np.abs(vs.null_pair_angle(a, b, th) / alpha_T - 1)) > 0.1
    np.testing.assert_allclose(vs.null_pair_angle(a, b, np.pi / 2),
                               vs.null_pair_angle(a, b, np.pi / 2, model="exact"), rtol=2e-3)


def test_null_pair_eq_2_4_77_one_percent_range():
    """Documented: at theta = 90 deg, 2.4-77 is within 1 % of exact for tilts <= 0.34 rad."""
    t = np.linspace(0.01, 2 * np.pi, 400)
    for x, ok in ((0.32, True), (0.36, False)):
        a, b = x * np.cos(t), x * np.sin(t)
        err = np.max(np.abs(vs.null_pair_angle(a, b) / vs.null_pair_angle(a, b, model="exact")
                            - 1))
        assert bool(err < 0.01) is ok


def test_null_pair_random_signs_non_orthogonal(rng):
    """Random independent tilts on non-orthogonal axes: E alpha_T^2 = 2 alpha_t^2 / sin^2 theta
    (exact geometry), not the 2 alpha_t^2 of 2.4-77 (cross term averages out)."""
    th = np.deg2rad(70.0)
    a, b = rng.normal(0, 1e-4, (2, N))
    x = vs.null_pair_angle(a, b, th, model="exact") ** 2
    assert_agrees(x, 2e-8 / np.sin(th) ** 2, "exact non-orthogonal")


def test_figure_2_23_statement():
    """'an error caused by a 3% instrument mismatch is the same as that caused by a 2%
    orthogonality error' (thesis curve, and the exact worst-sign curve to one figure)."""
    assert round(100 * vs.equal_misalignment_mismatch(0.02)) == 3
    assert round(100 * vs.equal_misalignment_mismatch(0.02, model="worst")) == 3
    assert vs.equal_misalignment_mismatch(0.02, model="rms") < 0.001  # second order only
    n = 1 + vs.equal_misalignment_mismatch(0.02)
    th = 0.5 * np.pi * 0.98
    assert vs.null_pair_mismatch(n, 1.0) == pytest.approx(vs.null_pair_nonorthogonal(th, 1.0))


def test_vector_seeker_validation():
    with pytest.raises(ValueError, match="alpha_t"):
        vs.seeker_angle(-0.1, 0.1, 0, 0)
    with pytest.raises(ValueError, match="theta"):
        vs.null_pair_angle(0.1, 0.1, 0.0)
    with pytest.raises(ValueError, match="theta"):
        vs.null_pair_angle(0.1, 0.1, np.pi)
    with pytest.raises(ValueError, match="no null"):
        vs.null_tilt(2.0, 1.0)
    with pytest.raises(ValueError, match="n="):
        vs.null_pair_mismatch(0.5, 1.0)
    with pytest.raises(ValueError, match="B="):
        vs.appendix_b_mean(-1.0, 1.0)
