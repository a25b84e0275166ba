"""Table 2-2 against a Monte Carlo of the thesis' per-instrument cone model (§2.4.2.1, 2.4-81/83).

Every simulation draws each instrument's actual sensitive axis on a cone of
half-angle alpha_sa about its assumed (scribed) axis at a uniform azimuth,
forms what a perfect-transducer mechanization would indicate, and measures the
exact angle of the indication error.  The ``"cones"`` values must agree; the
published (``"thesis"``) values are shown to be excluded where they differ.
Tolerances: see conftest (K_SE standard errors of the sample mean).
"""

from __future__ import annotations

import numpy as np
import pytest
from theory_mc import angle_between, assert_agrees, assert_excluded, on_cone, unit

from alignenv.theory.sensitive_axis import (
    fourbar_sa_angle,
    fourbar_sa_angle_small,
    null_pair_sa_angle,
    null_pair_sa_sq_thesis,
    sensitive_axis_ms,
)

N = 200_000
A = 1e-3  # alpha_sa [rad]
E1, E2, E3 = np.eye(3)


def _axes(rng, nominal, n=N, a=A):
    return on_cone(rng, np.broadcast_to(nominal, (n, 3)), np.full(n, a))


def sim_null1(rng):
    """One nulling sensor: V nominally e3, the sensor's null plane nominally e2-e3.

    The platform tilts about e2 until V . s = 0; the one measured angle errs by
    that tilt (the angle of V out of the *assumed* null plane)."""
    s = _axes(rng, E1)
    theta = np.arctan2(-s[:, 2], s[:, 0])  # V = (sin t, 0, cos t) with V . s = 0
    return theta ** 2


def sim_null2(rng):
    """Two nulling sensors: V lies along s1 x s2; the observer believes e1 x e2 = e3."""
    s1, s2 = _axes(rng, E1), _axes(rng, E2)
    return angle_between(np.cross(s1, s2), E3) ** 2


def sim_mag1(rng):
    """One instrument driven along V: V is on the actual axis, indicated is the scribed axis."""
    return angle_between(_axes(rng, E1), E1) ** 2


def sim_mag2(rng, psi):
    """Two magnitude instruments, V in their plane at psi: in-plane angle error."""
    V = np.array([np.cos(psi), np.sin(psi), 0.0])
    s1, s2 = _axes(rng, E1), _axes(rng, E2)
    err = np.arctan2(s2 @ V, s1 @ V) - psi
    return np.angle(np.exp(1j * err)) ** 2


def sim_mag3(rng, u):
    """Triad: indicated vector sum_i (V . s_i) e_i, V = u."""
    s = [_axes(rng, e) for e in (E1, E2, E3)]
    ind = np.stack([si @ u for si in s], axis=-1)
    return angle_between(ind, np.broadcast_to(u, ind.shape)) ** 2


TH0 = 0.5  # angle between the vector and an angle sensor's axis [rad]


def sim_angle1(rng):
    """One angle-sensitive instrument reading the angle from its actual axis to V."""
    V = np.array([np.sin(TH0), 0.0, np.cos(TH0)])
    z = _axes(rng, E3)
    return (angle_between(z, np.broadcast_to(V, z.shape)) - TH0) ** 2


def sim_angle2(rng):
    """Two angle instruments in orthogonal planes through V = e3; V reconstructed from both."""
    S, C = np.sin(TH0), np.cos(TH0)
    a1, a2 = np.array([S, 0, C]), np.array([0, S, C])
    V = np.broadcast_to(E3, (N, 3))
    c1 = np.cos(angle_between(_axes(rng, a1), V))
    c2 = np.cos(angle_between(_axes(rng, a2), V))
    # unit V_hat with V_hat . a_k = c_k: x = (c1 - zC)/S, y = (c2 - zC)/S, x^2 + y^2 + z^2 = 1
    qa = 2 * C * C / S ** 2 + 1
    qb = -2 * C * (c1 + c2) / S ** 2
    qc = (c1 ** 2 + c2 ** 2) / S ** 2 - 1
    z = (-qb + np.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    Vh = np.stack([(c1 - z * C) / S, (c2 - z * C) / S, z], axis=-1)
    return angle_between(Vh, V) ** 2


CENTER = np.full(3, 1 / np.sqrt(3))
GENERIC = unit(np.array([0.3, 0.5, 0.81]))


def _psi3(u):
    return np.arccos(u)


CASES = [
    ("null", 1, None, sim_null1),
    ("null", 2, None, sim_null2),
    ("magnitude", 1, None, sim_mag1),
    ("magnitude", 2, 0.0, lambda r: sim_mag2(r, 0.0)),
    ("magnitude", 2, np.pi / 6, lambda r: sim_mag2(r, np.pi / 6)),
    ("magnitude", 2, np.pi / 4, lambda r: sim_mag2(r, np.pi / 4)),
    ("magnitude", 3, _psi3(CENTER), lambda r: sim_mag3(r, CENTER)),
    ("magnitude", 3, _psi3(E3), lambda r: sim_mag3(r, E3)),
    ("magnitude", 3, _psi3(GENERIC), lambda r: sim_mag3(r, GENERIC)),
    ("angle", 1, None, sim_angle1),
    ("angle", 2, None, sim_angle2),
]
IDS = [f"{m}-{n}-{i}" for i, (m, n, _, _) in enumerate(CASES)]


@pytest.mark.parametrize(("method", "n", "psi", "sim"), CASES, ids=IDS)
def test_cones_value_agrees_with_cone_model(rng, method, n, psi, sim):
    x = sim(rng)
    assert_agrees(x, sensitive_axis_ms(method, n, A * A, psi, model="cones"),
                  f"Table 2-2 cones {method} {n}")


# Published entries that the model does not reproduce (see docs/errata.md).
DIFFERENT = [c for c in CASES if c[:2] != ("magnitude", 1)]


@pytest.mark.parametrize(("method", "n", "psi", "sim"), DIFFERENT,
                         ids=[f"{m}-{n}-{i}" for i, (m, n, _, _) in enumerate(DIFFERENT)])
def test_published_value_is_excluded_by_cone_model(rng, method, n, psi, sim):
    x = sim(rng)
    published = sensitive_axis_ms(method, n, A * A, psi, model="thesis")
    z = assert_excluded(x, published, f"Table 2-2 thesis {method} {n}")
    assert z < 0  # the published table overstates the cone model in every differing entry


def test_magnitude_single_instrument_agrees_for_both_models(rng):
    x = sim_mag1(rng)
    assert_agrees(x, sensitive_axis_ms("magnitude", 1, A * A, model="thesis"), "thesis m1")
    np.testing.assert_allclose(np.sqrt(x), A, rtol=1e-9)  # alpha_SA = alpha_sa exactly


def test_random_half_angle_enters_through_its_mean_square(rng):
    """alpha_sa itself random (Rayleigh): only E(alpha_sa^2) matters (null pair)."""
    a1 = rng.rayleigh(A / np.sqrt(2), N)
    a2 = rng.rayleigh(A / np.sqrt(2), N)
    s1 = on_cone(rng, np.broadcast_to(E1, (N, 3)), a1)
    s2 = on_cone(rng, np.broadcast_to(E2, (N, 3)), a2)
    x = angle_between(np.cross(s1, s2), E3) ** 2
    ms = 0.5 * (np.mean(a1 ** 2) + np.mean(a2 ** 2))  # sample E(alpha_sa^2), close to A^2
    assert_agrees(x, sensitive_axis_ms("null", 2, ms, model="cones"), "random alpha_sa")


def test_eq_2_4_84_printed_form_versus_exact_geometry(rng):
    """Printed 2.4-84 averages to 2 alpha_sa^2 (2.4-85); the exact 2.4-82 geometry to alpha_sa^2."""
    e1, e2 = rng.uniform(0, 2 * np.pi, (2, N))
    exact = null_pair_sa_angle(A, A, e1, e2) ** 2
    printed = null_pair_sa_sq_thesis(A, A, e1, e2)
    assert_agrees(exact, A * A, "2.4-82 exact")
    assert_agrees(printed, 2 * A * A, "2.4-84 printed")
    # the exact second-order expansion is a1^2 cos^2 eta1 + a2^2 cos^2 eta2; the first
    # neglected terms are third order, |.| <= 4 alpha_sa^3 (from the cross product of 2.4-83)
    np.testing.assert_allclose(exact, A * A * (np.cos(e1) ** 2 + np.cos(e2) ** 2),
                               rtol=0, atol=4 * A ** 3)


def test_fourbar_linkage_small_angle_and_its_average(rng):
    """Eq. 2.4-89 matches the exact linkage 2.4-87 (1 % up to alpha_sa = 0.17 rad); its
    mean square over a uniform eta is alpha_sa^2, not the 2 alpha_sa^2 of eq. 2.4-85."""
    eta = np.linspace(0.1, 3.0, 50)
    for a, rtol in ((1e-3, 1e-6), (0.17, 1e-2)):
        np.testing.assert_allclose(fourbar_sa_angle_small(a, eta), fourbar_sa_angle(a, eta),
                                   rtol=rtol)
    assert np.max(np.abs(fourbar_sa_angle_small(0.25, eta) / fourbar_sa_angle(0.25, eta) - 1)
                  ) > 0.01
    x = fourbar_sa_angle(A, rng.uniform(0, 2 * np.pi, N)) ** 2
    assert_agrees(x, A * A, "four-bar mean square")
    assert np.max(fourbar_sa_angle_small(A, eta)) <= np.sqrt(2) * A  # eq. 2.4-90 bound


def test_psi_required_for_cones_magnitude():
    with pytest.raises(ValueError, match="psi"):
        sensitive_axis_ms("magnitude", 3, A * A, model="cones")
    with pytest.raises(ValueError, match="sensitive_axis_model"):
        sensitive_axis_ms("null", 2, A * A, model="nonsense")
    with pytest.raises(ValueError, match="empty entry"):
        sensitive_axis_ms("angle", 3, A * A)
    with pytest.raises(ValueError, match="must not be negative"):
        sensitive_axis_ms("null", 2, -1.0)
