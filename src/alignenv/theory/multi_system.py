"""Multiple systems measuring one vector (Lipton 1967, §4.2 and Appendix D).

n systems indicate the direction of a common vector with independent,
zero-mean misalignments alpha_i (one plane component each, Figure 4-2).
Averaging does not help (direction is not invariant between frames), but an
extra measurement of the angle between two systems' indications,
``z = alpha_2 - alpha_1 + v`` (eq. D-2), does: the linear minimum-variance
update D-6 reduces every system's variance.  Angles in rad, variances in rad^2.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _checks as ck

__all__ = [
    "posterior_covariance",
    "multi_system_posterior_var",
    "multi_system_posterior_cov",
    "pair_measurement_matrix",
]


def posterior_covariance(M: Any, H: Any, R: Any) -> Any:
    """Error covariance after one linear measurement, eq. D-6.

    ``P = M - M H^T (H M H^T + R)^-1 H M`` with prior covariance M (n, n),
    measurement matrix H (m, n) and measurement-noise covariance R (m, m).
    """
    M = ck.arr(M, "M")
    H = np.atleast_2d(ck.arr(H, "H"))
    R = np.atleast_2d(ck.arr(R, "R"))
    n = M.shape[-1]
    if M.shape != (n, n) or H.shape[1] != n or R.shape != (H.shape[0], H.shape[0]):
        raise ck.ConfigError(
            f"shapes M {M.shape}, H {H.shape}, R {R.shape} are inconsistent; allowed: "
            "M (n, n), H (m, n), R (m, m)"
        )
    if np.any(np.linalg.eigvalsh(0.5 * (M + M.T)) < -1e-15) or np.any(
            np.linalg.eigvalsh(0.5 * (R + R.T)) < -1e-15):
        raise ck.ConfigError("M and R must be covariance matrices (symmetric, >= 0)")
    S = H @ M @ H.T + R
    K = np.linalg.solve(S, H @ M).T  # M H^T S^-1 (S symmetric)
    P = M - K @ H @ M
    return 0.5 * (P + P.T)


def multi_system_posterior_var(var1: Any, var2: Any, var_v: Any) -> tuple[Any, Any]:
    """Posterior variances of two systems after measuring the angle between them, eqs. D-9, D-10.

    ``sigma^2(a1^ - a1) = s1 (1 - 1 / (1 + s2/s1 + sv/s1))`` and symmetrically
    for system 2, i.e. ``s1 - s1^2 / (s1 + s2 + sv)``.  var1, var2 are the prior
    misalignment variances, var_v the variance of the angle-measurement noise
    (all rad^2, >= 0, not all of s1 + s2 + sv zero).  For equal systems the
    largest improvement is a factor of two (Figure 4-4).
    """
    s1 = ck.nonneg(var1, "var1")
    s2 = ck.nonneg(var2, "var2")
    sv = ck.nonneg(var_v, "var_v")
    tot = s1 + s2 + sv
    if np.any(tot == 0):
        raise ck.ConfigError("var1 + var2 + var_v = 0 is invalid; allowed: a positive sum")
    return ck.out(s1 - s1 * s1 / tot), ck.out(s2 - s2 * s2 / tot)


def pair_measurement_matrix(n: int, pairs: Sequence[tuple[int, int]]) -> Any:
    """H of eq. D-4 generalised to n systems: one row ``e_j - e_i`` per measured pair (i, j).

    Each row measures ``theta_ij = alpha_j - alpha_i`` (+ noise).
    """
    if int(n) != n or n < 2:
        raise ck.ConfigError(f"n={n!r} is invalid; allowed: an integer >= 2")
    H = np.zeros((len(pairs), int(n)))
    for k, (i, j) in enumerate(pairs):
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise ck.ConfigError(
                f"pair {(i, j)!r} is invalid; allowed: distinct indices in [0, {n})"
            )
        H[k, i], H[k, j] = -1.0, 1.0
    return H


def multi_system_posterior_cov(variances: Any, var_v: Any,
                               pairs: Sequence[tuple[int, int]] | None = None) -> Any:
    """Posterior covariance of n systems after pairwise angle measurements, eq. D-6.

    variances: (n,) prior misalignment variances (independent systems, eq. D-7);
    var_v: noise variance of each angle measurement (scalar or one per pair);
    pairs: the measured pairs (default: neighbours (0,1), (1,2), ..., as the
    theta_{i-1,i} of §4.2).  Returns P (n, n) [rad^2].
    """
    s = ck.nonneg(variances, "variances").reshape(-1)
    n = s.size
    if pairs is None:
        pairs = [(i, i + 1) for i in range(n - 1)]
    H = pair_measurement_matrix(n, pairs)
    v = np.broadcast_to(ck.nonneg(var_v, "var_v"), (H.shape[0],))
    return posterior_covariance(np.diag(s), H, np.diag(v))
