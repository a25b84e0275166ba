"""Two-vector composite misalignment (§2.4.3) and base motion (§2.4.4) against Monte Carlo of
independent uniform-azimuth direction errors, the §2.4.3 statements, validation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from theory_mc import angle_between, assert_agrees, assert_excluded, on_cone, unit

from alignenv.theory import composite as cm
from alignenv.theory import composite_misalignment_ms, total_error_mean, total_error_ms
from alignenv.theory.rotations import whole_angle

N = 100_000
A1, A2 = 1e-3, 6e-4


def _draw(rng, theta):
    V1 = np.broadcast_to([1.0, 0, 0], (N, 3))
    V2 = np.broadcast_to([np.cos(theta), np.sin(theta), 0.0], (N, 3))
    d1 = on_cone(rng, V1, np.full(N, A1))
    d2 = on_cone(rng, V2, np.full(N, A2))
    return V1, V2, d1, d2


THETAS = [np.pi / 2, np.pi / 3, np.pi / 6, 2.2]


@pytest.mark.parametrize("theta", THETAS)
def test_cones_model_is_the_thesis_construction(rng, theta):
    """alpha_3 = angle between true and indicated normals, Phi^2 = (a1^2+a2^2+a3^2)/2 (2.4-10)."""
    V1, V2, d1, d2 = _draw(rng, theta)
    a3 = angle_between(np.cross(V1, V2), np.cross(d1, d2))
    x = 0.5 * (angle_between(V1, d1) ** 2 + angle_between(V2, d2) ** 2 + a3 ** 2)
    assert_agrees(x, composite_misalignment_ms(A1 ** 2, A2 ** 2, theta, model="cones"), "cones")
    assert_excluded(x, composite_misalignment_ms(A1 ** 2, A2 ** 2, theta), "2.4-95")
    assert_agrees(a3 ** 2, (A1 ** 2 + A2 ** 2) / (2 * np.sin(theta) ** 2), "E alpha_3^2")


@pytest.mark.parametrize("theta", THETAS)
def test_triad_and_optimal_rotations(rng, theta):
    V1, V2, d1, d2 = _draw(rng, theta)
    phi_t = whole_angle(cm.triad_rotation(V1, V2, d1, d2)) ** 2
    assert_agrees(phi_t, composite_misalignment_ms(A1 ** 2, A2 ** 2, theta, model="triad"),
                  "TRIAD")
    C = cm.wahba_rotation(V1, V2, d1, d2, 1 / A1 ** 2, 1 / A2 ** 2)
    phi_o = whole_angle(C) ** 2
    assert_agrees(phi_o, composite_misalignment_ms(A1 ** 2, A2 ** 2, theta, model="optimal"),
                  "Wahba")


def test_published_is_an_upper_bound_of_all_constructions():
    th = np.linspace(0.2, np.pi - 0.2, 50)
    pub = composite_misalignment_ms(A1 ** 2, A2 ** 2, th)
    for model in ("cones", "triad", "optimal"):
        assert np.all(composite_misalignment_ms(A1 ** 2, A2 ** 2, th, model=model) < pub)


def test_eq_2_4_93_with_exact_products_under_rigid_rotation(rng):
    """With the thesis' proviso (the indicated vectors stay theta apart: a rigid rotation),
    2.4-93 with the exact products reproduces the geometric alpha_3; the approximation 2.4-94
    is an upper bound at theta = 90 deg."""
    M = 2000
    phi = unit(rng.standard_normal((M, 3))) * 1e-4
    C = Rotation.from_rotvec(phi).as_matrix()
    for theta in (np.pi / 2, np.pi / 3):
        V1 = np.array([1.0, 0, 0])
        V2 = np.array([np.cos(theta), np.sin(theta), 0])
        d1, d2 = C @ V1, C @ V2
        a1, a2 = angle_between(V1, d1), angle_between(V2, d2)
        a3 = angle_between(np.cross(V1, V2), np.cross(d1, d2))
        a3sq = cm.composite_alpha3_sq(a1, a2, theta, d2 @ V1, d1 @ V2)
        np.testing.assert_allclose(a3sq, a3 ** 2, rtol=0, atol=1e-10)
        if theta == np.pi / 2:
            assert np.all(cm.composite_alpha3_sq(a1, a2, theta) >= a3 ** 2 - 1e-16)


def test_figure_2_26_statements():
    """'at theta = 90 deg the total rms misalignment is approximately 98 per cent attributable
    to the poorer measurement when n = 5 ... twice as good ... almost 90 per cent'."""
    assert round(cm.poorer_share(5.0), 2) == 0.98
    assert 0.88 < cm.poorer_share(2.0) < 0.90
    assert cm.composite_quality_factor(1.0, np.pi / 2) == pytest.approx(np.sqrt(2.0))
    # 2.4-96 is 2.4-95 with a2 = n^2 a1
    assert cm.composite_quality_factor(3.0, 1.0) ** 2 * 1e-8 == pytest.approx(
        composite_misalignment_ms(1e-8, 9e-8, 1.0))


def test_total_error_eqs_2_4_97_to_99(rng):
    """Desired vector V; the compensated measured vector on a cone beta about it; the
    indication on a cone alpha about that; gamma = angle(indication, V)."""
    a, b = 8e-4, 5e-4
    V = np.broadcast_to([0, 0, 1.0], (N, 3))
    g = angle_between(on_cone(rng, on_cone(rng, V, np.full(N, b)), np.full(N, a)), V)
    assert_agrees(g, total_error_mean(a, b), "2.4-98")
    assert_agrees(g ** 2, total_error_ms(a * a, b * b), "2.4-99")


def test_total_error_planar_form_one_percent_range():
    """Documented: planar 2.4-97 within 1 % of the spherical form for alpha <= 0.35 rad
    (beta = 0.7 alpha, all azimuths away from eta = 0)."""
    eta = np.linspace(0.05, 2 * np.pi - 0.05, 400)
    for x, ok in ((0.33, True), (0.37, False)):
        r = cm.total_error_angle(x, 0.7 * x, eta) / cm.total_error_angle(x, 0.7 * x, eta,
                                                                          exact=True)
        assert bool(np.max(np.abs(r - 1)) < 0.01) is ok


def test_composite_validation():
    for bad in (0.0, np.pi, -0.1):
        with pytest.raises(ValueError, match="theta"):
            composite_misalignment_ms(1e-8, 1e-8, bad)
    with pytest.raises(ValueError, match="alpha1_ms.*negative"):
        composite_misalignment_ms(-1e-8, 1e-8, 1.0)
    with pytest.raises(ValueError, match="model"):
        composite_misalignment_ms(1e-8, 1e-8, 1.0, model="best")
    out = composite_misalignment_ms(np.array([1e-8, 2e-8]), 1e-8, np.array([1.0, 1.5]))
    assert out.shape == (2,)
