"""Multiple systems (§4.2, Appendix D): Monte Carlo of the estimator of eqs. D-2 to D-6 and the
Chapter IV statements."""

from __future__ import annotations

import numpy as np
import pytest
from theory_mc import assert_agrees

from alignenv.theory import multi_system_posterior_cov, multi_system_posterior_var
from alignenv.theory.multi_system import pair_measurement_matrix, posterior_covariance

N = 200_000


def test_d9_d10_monte_carlo(rng):
    """Draw alpha_1, alpha_2 and the noise v, measure z = alpha_2 - alpha_1 + v (D-2), form the
    linear minimum-variance estimate and compare the error variances with D-9 / D-10."""
    s1, s2, sv = 4e-8, 1e-8, 0.5e-8
    a1 = rng.normal(0, np.sqrt(s1), N)
    a2 = rng.normal(0, np.sqrt(s2), N)
    z = a2 - a1 + rng.normal(0, np.sqrt(sv), N)
    tot = s1 + s2 + sv
    a1h, a2h = -s1 / tot * z, s2 / tot * z  # M H^T (H M H^T + R)^-1 z
    p1, p2 = multi_system_posterior_var(s1, s2, sv)
    assert_agrees((a1h - a1) ** 2, p1, "D-9")
    assert_agrees((a2h - a2) ** 2, p2, "D-10")


def test_d6_general_form_reduces_to_d9_d10():
    s1, s2, sv = 3.0, 2.0, 0.7
    P = posterior_covariance(np.diag([s1, s2]), [[-1.0, 1.0]], [[sv]])
    p1, p2 = multi_system_posterior_var(s1, s2, sv)
    np.testing.assert_allclose(np.diag(P), [p1, p2], rtol=1e-12)
    # D-9 as printed in Appendix D
    assert p1 == pytest.approx(s1 * (1 - 1 / (1 + s2 / s1 + sv / s1)))


def test_figure_4_4_factor_of_two():
    """§4.2: 'For systems with equal variances the largest possible improvement in the variance
    of alpha_i is seen to be a factor of two'; the benefit vanishes as sigma_v grows."""
    ratio = np.array([multi_system_posterior_var(1.0, 1.0, r)[0] for r in (0.0, 1.0, 1e6)])
    assert ratio[0] == pytest.approx(0.5) and np.all(ratio >= 0.5)
    assert ratio[-1] == pytest.approx(1.0, abs=1e-5)


def test_n_system_chain_monte_carlo(rng):
    """Four systems, neighbouring pairs measured (theta_{i-1,i}); posterior covariance D-6."""
    s = np.array([2.0, 1.0, 1.5, 3.0]) * 1e-8
    sv = 0.4e-8
    P = multi_system_posterior_cov(s, sv)
    H = pair_measurement_matrix(4, [(0, 1), (1, 2), (2, 3)])
    a = rng.normal(0, np.sqrt(s), (N, 4))
    z = a @ H.T + rng.normal(0, np.sqrt(sv), (N, 3))
    M = np.diag(s)
    K = M @ H.T @ np.linalg.inv(H @ M @ H.T + sv * np.eye(3))
    e = z @ K.T - a
    for i in range(4):
        assert_agrees(e[:, i] ** 2, P[i, i], f"D-6 system {i}")
    assert np.all(np.diag(P) < s)


def test_multi_system_validation():
    with pytest.raises(ValueError, match="var1.*negative"):
        multi_system_posterior_var(-1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="positive sum"):
        multi_system_posterior_var(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="pair"):
        pair_measurement_matrix(3, [(0, 0)])
    with pytest.raises(ValueError, match="shapes"):
        posterior_covariance(np.eye(2), [[1.0, 0.0, 1.0]], [[1.0]])
