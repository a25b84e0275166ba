"""Closed-form vector matching (Lipton 1967, §3.6): analytic baselines for the filter.

The unknown is the slave-to-master direction cosine matrix ``C_ms`` with
``v_m = C_ms @ v_s`` for every vector measured by both systems (master frame
m, slave frame s).  Every function takes the master's measurements first and
the slave's second.

* :func:`azimuth_from_horizontal` -- azimuth of two levelled platforms from one
  horizontal vector, eq. 3.6-4; :func:`azimuth_rms_error` its error, eq. 3.6-3;
  :func:`azimuth_from_channel` the linear one-channel form, eqs. 3.6-2a/b;
* :func:`triad` -- three axes from two vectors (the TRIAD rule: the first
  vector exactly, the second fixes the rotation about it; the construction
  behind the two-vector composite of §2.4.3);
* :func:`wahba_svd` and :func:`davenport_q` -- many weighted vector pairs
  (Wahba's problem, ``min sum w_k |u_mk - C u_sk|^2`` over rotations C), by the
  singular value decomposition (Markley 1988) and by Davenport's q-method
  (the largest eigenvector of the 4x4 K matrix).  Both give the same rotation.

Vectors are normalized before matching (vector matching matches directions,
§3.6.2); weights are then the usual ``1 / sigma_k^2`` of the direction errors.
All functions are plain numpy and accept one problem at a time (``(3,)``
vectors, or ``(N, 3)`` stacks of pairs for Wahba).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alignenv.errors import ConfigError

Array = NDArray[np.float64]

__all__ = [
    "azimuth_dcm",
    "azimuth_from_channel",
    "azimuth_from_horizontal",
    "azimuth_rms_error",
    "davenport_q",
    "triad",
    "wahba_loss",
    "wahba_svd",
]


def _vec(v: ArrayLike, name: str) -> Array:
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] != (3,) or not np.isfinite(a).all():
        raise ConfigError(f"{name} has shape {a.shape} or non-finite values; "
                          "allowed: finite (..., 3)")
    return a


def _unit(v: Array, name: str) -> Array:
    nrm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(nrm == 0.0):
        raise ConfigError(f"{name} contains a zero vector; allowed: non-zero vectors")
    return v / nrm


# ----------------------------------------------------------------- azimuth, §3.6.2
def azimuth_from_horizontal(v_m: ArrayLike, v_s: ArrayLike) -> float:
    """Azimuth misalignment phi of two levelled platforms from one horizontal vector, eq. 3.6-4.

    ``phi = atan(V_y2 / V_x2) - atan(V_y1 / V_x1)`` (1 = master, 2 = slave),
    evaluated with ``atan2`` and wrapped to (-pi, pi] [rad].  v_m, v_s: the
    vector's components in master and slave axes; only x and y are used, so
    (2,) or (3,) arrays (a levelled platform's z component does not enter).

    Sign (eq. 3.6-1, ``V_x2 = V cos(psi + phi)``): the vector appears at
    azimuth ``psi + phi`` in the slave's axes, i.e. the slave's axes are
    rotated by ``-phi`` about z from the master's, and
    ``C_ms = azimuth_dcm(phi)`` maps slave components to master components.
    """
    m, s = np.asarray(v_m, dtype=float), np.asarray(v_s, dtype=float)
    if m.shape not in ((2,), (3,)) or s.shape not in ((2,), (3,)):
        raise ConfigError(f"v_m {m.shape}, v_s {s.shape}; allowed: shape (2,) or (3,)")
    if not (np.isfinite(m).all() and np.isfinite(s).all()):
        raise ConfigError("v_m and v_s must be finite")
    if math.hypot(m[0], m[1]) == 0.0 or math.hypot(s[0], s[1]) == 0.0:
        raise ConfigError("the horizontal component is zero: eq. 3.6-4 needs a horizontal vector")
    d = math.atan2(s[1], s[0]) - math.atan2(m[1], m[0])
    return math.remainder(d, 2.0 * math.pi)


def azimuth_dcm(phi: float) -> Array:
    """``C_ms`` of a pure azimuth misalignment phi of eq. 3.6-4 (a rotation by -phi about z).

    ``C_ms @ v_s`` turns the slave's reading (azimuth psi + phi) back to the
    master's (azimuth psi).
    """
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def azimuth_from_channel(delta: float, master_component: float) -> float:
    """First-order azimuth from one channel difference, eqs. 3.6-2a / 3.6-2b [rad].

    x channel: ``phi = Delta V_x / V_y1`` with ``Delta V_x = V_x1 - V_x2``;
    y channel: ``phi = -Delta V_y / V_x1`` with ``Delta V_y = V_y1 - V_y2``
    (the sign follows from eq. 3.6-1b; the thesis prints the magnitude).
    Pass ``delta`` and the master component the channel divides by, signed
    accordingly.  An error dV in the difference gives ``dV / |master_component|``;
    choosing the channel with the larger master component bounds it by
    ``sqrt(2) dV / V`` (eq. 3.6-3, reached at psi = 45 deg).
    """
    if master_component == 0.0:
        raise ConfigError("master_component=0 is invalid: that channel has no lever on phi")
    return float(delta) / float(master_component)


def azimuth_rms_error(sigma_component: float, magnitude: float) -> float:
    """RMS error of the eq. 3.6-4 azimuth, ``sqrt(2) dV / V``: eq. 3.6-3 [rad].

    Derivation (first order in dV / V): the azimuth of a horizontal vector
    errs by the component of its measurement error perpendicular to it,
    divided by V.  With independent errors of rms ``dV = sigma_component`` on
    each of the four measured components (x and y, master and slave), each
    platform's azimuth errs with variance ``dV^2 / V^2`` at every psi, and
    their difference (eq. 3.6-4) with ``2 dV^2 / V^2``.  So the numerical
    evaluation 3.6-4 reaches, at every azimuth, the value eq. 3.6-3 gives as
    the worst case of the one-channel mechanization (3.6-2, at psi = 45 deg).
    """
    if not (sigma_component >= 0.0 and magnitude > 0.0):
        raise ConfigError(f"sigma_component={sigma_component!r}, magnitude={magnitude!r}; "
                          "allowed: sigma_component >= 0, magnitude > 0")
    return math.sqrt(2.0) * sigma_component / magnitude


# ----------------------------------------------------------------- TRIAD, §2.4.3
def _frame(a: Array, b: Array) -> Array:
    t1 = a / np.linalg.norm(a)
    c = np.cross(a, b)
    nc = np.linalg.norm(c)
    if nc <= 1e-12 * np.linalg.norm(a) * np.linalg.norm(b):
        raise ConfigError("the two vectors are collinear: TRIAD needs two non-collinear vectors")
    t2 = c / nc
    return np.column_stack([t1, t2, np.cross(t1, t2)])


def triad(v1_m: ArrayLike, v2_m: ArrayLike, v1_s: ArrayLike, v2_s: ArrayLike) -> Array:
    """``C_ms`` from two vectors measured by both systems (TRIAD; §2.4.3, Figure 2-25).

    Builds the orthonormal triad ``(1_V1, 1_(V1 x V2), 1_V1 x 1_(V1 x V2))`` in
    each system and returns ``M_m M_s^T``: ``C_ms @ v1_s`` is parallel to v1_m
    exactly, and ``C_ms @ v2_s`` lies in the plane of (v1_m, v2_m).  Put the
    better-measured vector first.  The whole-angle error of this
    construction is :func:`alignenv.theory.composite.composite_misalignment_ms`
    with ``model="triad"``.
    """
    a_m, b_m = _vec(v1_m, "v1_m"), _vec(v2_m, "v2_m")
    a_s, b_s = _vec(v1_s, "v1_s"), _vec(v2_s, "v2_s")
    return _frame(a_m, b_m) @ _frame(a_s, b_s).T


# ----------------------------------------------------------------- Wahba
def _pairs(v_m: ArrayLike, v_s: ArrayLike, weights: ArrayLike | None) -> tuple[Array, Array,
                                                                               Array]:
    m = _unit(np.atleast_2d(_vec(v_m, "v_m")), "v_m")
    s = _unit(np.atleast_2d(_vec(v_s, "v_s")), "v_s")
    if m.shape != s.shape:
        raise ConfigError(f"v_m {m.shape} and v_s {s.shape} must have the same shape (N, 3)")
    w = np.ones(m.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (m.shape[0],) or not np.isfinite(w).all() or np.any(w < 0) or w.sum() <= 0:
        raise ConfigError(f"weights={weights!r} is invalid; allowed: (N,) finite, >= 0, sum > 0")
    return m, s, w


def _attitude_profile(m: Array, s: Array, w: Array) -> Array:
    """Davenport's attitude profile matrix ``B = sum w_k u_mk u_sk^T``."""
    return (m * w[:, None]).T @ s


def wahba_svd(v_m: ArrayLike, v_s: ArrayLike, weights: ArrayLike | None = None) -> Array:
    """``C_ms`` minimising ``sum w_k |u_mk - C u_sk|^2`` (Wahba's problem) by SVD.

    ``B = sum w_k u_mk u_sk^T = U Sigma V^T``, ``C = U diag(1, 1, det U det V) V^T``
    (Markley 1988).  v_m, v_s: (N, 3) (normalized here); weights: (N,) >= 0,
    default equal.  Needs two non-collinear directions for a unique answer.
    """
    m, s, w = _pairs(v_m, v_s, weights)
    U, _, Vt = np.linalg.svd(_attitude_profile(m, s, w))
    d = np.linalg.det(U) * np.linalg.det(Vt)
    return (U * np.array([1.0, 1.0, d])) @ Vt


def davenport_q(v_m: ArrayLike, v_s: ArrayLike, weights: ArrayLike | None = None) -> Array:
    """``C_ms`` of Wahba's problem by Davenport's q-method.

    With ``B`` as in :func:`wahba_svd`, ``sigma = tr B``, ``S = B + B^T`` and
    ``z = (B23 - B32, B31 - B13, B12 - B21)``, the optimal quaternion is the
    eigenvector of the largest eigenvalue of
    ``K = [[sigma, z^T], [z, S - sigma I]]`` (scalar first, Davenport 1968;
    Markley & Mortari 2000).  The matrix follows from it as
    ``C = (q0^2 - |q|^2) I + 2 q q^T - 2 q0 [q x]``.
    """
    m, s, w = _pairs(v_m, v_s, weights)
    B = _attitude_profile(m, s, w)
    sigma = np.trace(B)
    z = np.array([B[1, 2] - B[2, 1], B[2, 0] - B[0, 2], B[0, 1] - B[1, 0]])
    K = np.empty((4, 4))
    K[0, 0] = sigma
    K[0, 1:] = z
    K[1:, 0] = z
    K[1:, 1:] = B + B.T - sigma * np.eye(3)
    _, vecs = np.linalg.eigh(K)
    q = vecs[:, -1]
    q0, qv = q[0], q[1:]
    qx = np.array([[0.0, -qv[2], qv[1]], [qv[2], 0.0, -qv[0]], [-qv[1], qv[0], 0.0]])
    return (q0 * q0 - qv @ qv) * np.eye(3) + 2.0 * np.outer(qv, qv) - 2.0 * q0 * qx


def wahba_loss(C_ms: ArrayLike, v_m: ArrayLike, v_s: ArrayLike,
               weights: ArrayLike | None = None) -> float:
    """Wahba's loss ``1/2 sum w_k |u_mk - C u_sk|^2`` of a candidate ``C_ms`` (unit vectors)."""
    m, s, w = _pairs(v_m, v_s, weights)
    r = m - s @ np.asarray(C_ms, dtype=float).T
    return 0.5 * float(np.sum(w * np.sum(r * r, axis=1)))
