"""Closed-form vector matching: exact recovery with error-free vectors (seeded random rotations),
SVD and q-method agree, TRIAD's geometry, and the azimuth of eq. 3.6-4 against eq. 3.6-3 in a
seeded Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from alignenv.errors import ConfigError
from alignenv.estimation.closed_form import (
    azimuth_dcm,
    azimuth_from_channel,
    azimuth_from_horizontal,
    azimuth_rms_error,
    davenport_q,
    triad,
    wahba_loss,
    wahba_svd,
)
from alignenv.nav.rotations import dcm_from_rotvec
from alignenv.theory.matching import vector_match_angle

# Error-free inputs: every method is a handful of float64 operations on unit
# vectors, so the recovered matrix is exact to a few ulps; 1e-12 leaves a margin of ~1e3.
EXACT = 1e-12


def _rotations(seed: int, n: int) -> np.ndarray:
    return Rotation.random(n, random_state=np.random.default_rng(seed)).as_matrix()


def _angle(C1: np.ndarray, C2: np.ndarray) -> float:
    R = C1.T @ C2
    return float(np.arctan2(np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0],
                                            R[1, 0] - R[0, 1]]) / 2, (np.trace(R) - 1) / 2))


# ----------------------------------------------------------------- exact recovery
def test_exact_recovery_with_error_free_vectors() -> None:
    """50 seeded random C_ms; v_m = C_ms v_s exactly.  TRIAD (2 vectors), Wahba by SVD and by
    the q-method (2, 3 and 12 vectors, random magnitudes and weights) return C_ms."""
    rng = np.random.default_rng(11)
    for C in _rotations(12, 50):
        for n in (2, 3, 12):
            v_s = rng.standard_normal((n, 3)) * rng.uniform(0.1, 10.0, (n, 1))
            v_m = v_s @ C.T
            w = rng.uniform(0.1, 5.0, n)
            np.testing.assert_allclose(wahba_svd(v_m, v_s, w), C, atol=EXACT)
            np.testing.assert_allclose(davenport_q(v_m, v_s, w), C, atol=EXACT)
            np.testing.assert_allclose(wahba_svd(v_m, v_s), C, atol=EXACT)
            assert wahba_loss(C, v_m, v_s, w) < 1e-24
        np.testing.assert_allclose(triad(v_m[0], v_m[1], v_s[0], v_s[1]), C, atol=EXACT)


def test_exact_azimuth_recovery_eq_3_6_4() -> None:
    """Levelled platforms misaligned in azimuth: v_s at psi + phi (eq. 3.6-1).  Eq. 3.6-4 returns
    phi over the whole circle; azimuth_dcm(phi) maps v_s to v_m; theory agrees."""
    rng = np.random.default_rng(13)
    for _ in range(200):
        psi, phi = rng.uniform(-np.pi, np.pi), rng.uniform(-3.1, 3.1)
        V = rng.uniform(0.5, 50.0)
        v_m = np.array([V * np.cos(psi), V * np.sin(psi), rng.normal()])
        v_s = np.array([V * np.cos(psi + phi), V * np.sin(psi + phi), v_m[2]])
        got = azimuth_from_horizontal(v_m, v_s)
        assert got == pytest.approx(phi, abs=EXACT)
        assert got == pytest.approx(vector_match_angle(v_m[:2], v_s[:2]), abs=EXACT)
        np.testing.assert_allclose(azimuth_dcm(got) @ v_s, v_m, atol=EXACT * V)
        # The one-channel forms 3.6-2a/b are first order in phi.  Exactly, the x channel
        # gives sin(phi) + cot(psi)(1 - cos phi) and the y channel sin(phi) - tan(psi)(1 - cos
        # phi); using x where |sin psi| > 1/2 (|cot| <= sqrt 3) and y elsewhere (|tan| <=
        # 1/sqrt 3) bounds the remainder by sqrt(3)/2 phi^2 < phi^2.
        small = 1e-4
        v_s2 = np.array([V * np.cos(psi + small), V * np.sin(psi + small)])
        ch = (azimuth_from_channel(v_m[0] - v_s2[0], v_m[1]) if abs(np.sin(psi)) > 0.5
              else azimuth_from_channel(-(v_m[1] - v_s2[1]), v_m[0]))
        assert ch == pytest.approx(small, abs=small ** 2)


# ----------------------------------------------------------------- SVD vs q-method
def test_svd_and_q_method_agree_with_noisy_vectors() -> None:
    """100 problems with 2..20 noisy vector pairs (direction noise 1e-2 rad) and random weights:
    the two solutions of Wahba's problem coincide (same optimum; differences are eigen-solver
    rounding, <= 1e-9 rad), and no small rotation of it lowers the loss (optimality)."""
    rng = np.random.default_rng(14)
    for C in _rotations(15, 100):
        n = int(rng.integers(2, 21))
        v_s = rng.standard_normal((n, 3))
        v_m = v_s @ C.T + 1e-2 * rng.standard_normal((n, 3)) * np.linalg.norm(v_s, axis=1,
                                                                              keepdims=True)
        w = rng.uniform(0.1, 5.0, n)
        C_svd, C_q = wahba_svd(v_m, v_s, w), davenport_q(v_m, v_s, w)
        assert _angle(C_svd, C_q) < 1e-9
        np.testing.assert_allclose(C_svd @ C_svd.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(C_q) == pytest.approx(1.0, abs=1e-12)
        L0 = wahba_loss(C_svd, v_m, v_s, w)
        for d in 1e-4 * np.vstack([np.eye(3), -np.eye(3)]):
            assert wahba_loss(dcm_from_rotvec(d) @ C_svd, v_m, v_s, w) >= L0


def test_triad_geometry_with_errors() -> None:
    """With measurement errors TRIAD matches the first vector exactly and keeps the second in the
    master's (v1, v2) plane; swapping the order changes which vector is exact."""
    rng = np.random.default_rng(16)
    for C in _rotations(17, 20):
        v_s = rng.standard_normal((2, 3))
        v_m = v_s @ C.T + 1e-3 * rng.standard_normal((2, 3))
        T = triad(v_m[0], v_m[1], v_s[0], v_s[1])
        u = T @ v_s[0]
        np.testing.assert_allclose(u / np.linalg.norm(u), v_m[0] / np.linalg.norm(v_m[0]),
                                   atol=1e-13)
        n = np.cross(v_m[0], v_m[1])
        assert abs((T @ v_s[1]) @ n) < 1e-12 * np.linalg.norm(n) * np.linalg.norm(v_s[1])
    with pytest.raises(ConfigError, match="collinear"):
        triad([1.0, 0, 0], [2.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0])


def test_validation() -> None:
    with pytest.raises(ConfigError):
        wahba_svd(np.ones((3, 3)), np.ones((2, 3)))
    with pytest.raises(ConfigError):
        wahba_svd(np.eye(3), np.eye(3), weights=[1.0, -1.0, 1.0])
    with pytest.raises(ConfigError, match="horizontal"):
        azimuth_from_horizontal([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])


# ----------------------------------------------------------------- 3.6-4 under errors vs 3.6-3
@pytest.mark.parametrize("psi_deg", [0.0, 30.0, 45.0, 100.0, 225.0])
def test_eq_3_6_4_error_matches_eq_3_6_3_monte_carlo(psi_deg: float) -> None:
    """Each of the four measured components (x, y of master and slave) carries an independent
    N(0, dV^2) error; the eq. 3.6-4 azimuth then errs with rms sqrt(2) dV / V (eq. 3.6-3) at every
    psi (derivation in azimuth_rms_error).

    Tolerance: the error e is normal to first order, so e^2 / E e^2 is chi-square(1) with
    variance 2; the sample mean square of N draws has relative standard error sqrt(2 / N) =
    1.0 % for N = 20 000.  We accept |ms / (sqrt(2) dV / V)^2 - 1| <= 4 sqrt(2 / N) (4 standard
    errors, false-failure probability 6e-5; seeded).  The truncation error of the first-order
    formula is O((dV / V)^2) = 1e-6 relative, negligible.  The same interval excludes the
    value without the sqrt(2) (relative gap 50 %), so the test has the power to fail."""
    rng = np.random.default_rng(int(psi_deg) + 100)
    N, V, dV, phi = 20_000, 9.81, 9.81e-3, 0.02
    psi = math.radians(psi_deg)
    m0 = V * np.array([np.cos(psi), np.sin(psi)])
    s0 = V * np.array([np.cos(psi + phi), np.sin(psi + phi)])
    em = dV * rng.standard_normal((N, 2))
    es = dV * rng.standard_normal((N, 2))
    err = np.array([azimuth_from_horizontal(a, b) for a, b in zip(m0 + em, s0 + es,
                                                                   strict=True)]) - phi
    ms = float(np.mean(err ** 2))
    ref = azimuth_rms_error(dV, V) ** 2
    tol = 4.0 * math.sqrt(2.0 / N)
    assert abs(ms / ref - 1.0) <= tol, f"ms {ms:.4g} vs 3.6-3 {ref:.4g}"
    assert abs(ms / (dV / V) ** 2 - 1.0) > tol
    np.testing.assert_allclose(np.mean(err), 0.0, atol=4 * math.sqrt(ref / N))


def test_one_channel_worst_case_is_eq_3_6_3() -> None:
    """3.6-2 with the better channel: an irreducible difference dV in that channel gives
    dV / max(|V_x1|, |V_y1|), whose maximum over psi is sqrt(2) dV / V at psi = 45 deg (3.6-3)."""
    V, dV = 2.0, 1e-4
    psis = np.linspace(0.0, 2 * np.pi, 3601)
    errs = []
    for psi in psis:
        vx, vy = V * np.cos(psi), V * np.sin(psi)
        errs.append(abs(azimuth_from_channel(dV, vy if abs(vy) >= abs(vx) else vx)))
    errs = np.array(errs)
    assert errs.max() == pytest.approx(azimuth_rms_error(dV, V), rel=1e-12)
    assert np.degrees(psis[np.argmax(errs)]) % 90.0 == pytest.approx(45.0, abs=0.1)
    assert errs.min() == pytest.approx(dV / V, rel=1e-12)


# ----------------------------------------------------------------- against the theory layer
def test_triad_and_wahba_equal_the_theory_layer_rotations() -> None:
    """closed_form.triad / wahba_svd equal alignenv.theory.composite.triad_rotation /
    wahba_rotation (which map reference v to indicated d: here slave to master)."""
    from alignenv.theory.composite import triad_rotation, wahba_rotation

    rng = np.random.default_rng(18)
    for _ in range(20):
        s1, s2, m1, m2 = rng.standard_normal((4, 3))
        np.testing.assert_allclose(triad(m1, m2, s1, s2), triad_rotation(s1, s2, m1, m2),
                                   atol=EXACT)
        w1, w2 = rng.uniform(0.1, 3.0, 2)
        np.testing.assert_allclose(wahba_svd(np.stack([m1, m2]), np.stack([s1, s2]), [w1, w2]),
                                   wahba_rotation(s1, s2, m1, m2, w1, w2), atol=1e-10)


def _on_cone(rng: np.random.Generator, u: np.ndarray, alpha: float, n: int) -> np.ndarray:
    """n unit vectors at angle alpha from u, uniform azimuth (Lipton's cone, Figure 3-9a)."""
    p = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
    p /= np.linalg.norm(p)
    q = np.cross(u, p)
    eta = rng.uniform(0.0, 2 * np.pi, n)[:, None]
    return np.cos(alpha) * u + np.sin(alpha) * (np.cos(eta) * p + np.sin(eta) * q)


@pytest.mark.parametrize("theta_deg", [90.0, 60.0])
def test_estimator_errors_match_the_composite_models(theta_deg: float) -> None:
    """Lipton's two-vector error model: each master indication lies on a cone of half-angle
    alpha_k about the true vector at a uniform azimuth, the slave's are exact.  The whole angle of
    TRIAD (better vector first) has E Phi^2 = composite 'triad', and of Wahba with weights
    1/alpha_k^2 E Phi^2 = composite 'optimal'; the published 2.4-95 is an upper bound that the
    same samples exclude (docs/errata.md §2).

    Tolerance: |mean - formula| <= 4 standard errors of the sample mean (std / sqrt N, N = 4 000;
    false-failure probability 6e-5, seeded).  alpha <= 1e-3 keeps the first-order formulas'
    truncation (relative O(alpha^2) = 1e-6) far below the ~1 % standard error.  The published
    value lies 12 % (triad, 60 deg) or more above, i.e. > 10 standard errors."""
    from alignenv.theory import composite_misalignment_ms, whole_angle

    rng = np.random.default_rng(int(theta_deg) + 19)
    N, a1, a2 = 4_000, 1e-3, 6e-4
    th = math.radians(theta_deg)
    u1, u2 = np.array([1.0, 0.0, 0.0]), np.array([math.cos(th), math.sin(th), 0.0])
    d1, d2 = _on_cone(rng, u1, a1, N), _on_cone(rng, u2, a2, N)
    U, w = np.stack([u1, u2]), [1 / a1 ** 2, 1 / a2 ** 2]
    phi_t = whole_angle(np.array([triad(x, y, u1, u2) for x, y in zip(d1, d2, strict=True)]))
    phi_w = whole_angle(np.array([wahba_svd(np.stack([x, y]), U, w)
                                  for x, y in zip(d1, d2, strict=True)]))
    for sample, model in ((phi_t ** 2, "triad"), (phi_w ** 2, "optimal")):
        m, se = sample.mean(), sample.std(ddof=1) / math.sqrt(N)
        ref = composite_misalignment_ms(a1 ** 2, a2 ** 2, th, model=model)
        assert abs(m - ref) <= 4 * se, f"{model}: {m:.4g} +- {se:.2g} vs {ref:.4g}"
        published = composite_misalignment_ms(a1 ** 2, a2 ** 2, th, model="thesis")
        assert published - m > 4 * se
