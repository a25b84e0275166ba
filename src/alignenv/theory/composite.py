"""Composite misalignment from two vector measurements and base motion (Lipton 1967, §2.4.3-2.4.4).

Two non-collinear vectors V1, V2 at angle theta are indicated with direction
errors alpha_1, alpha_2 (each on a cone about its vector at a uniform,
independent azimuth, Figure 2-25).  The thesis fixes the dependent frame to the
skewed triad (V1_ind, V2_ind, n_ind), computes the angle alpha_3 between the
true and indicated normals (eq. 2.4-93) and the whole angle from eq. 2.4-10.

``composite_misalignment_ms`` offers the published result and the values that
follow from the same cone model for three constructions; see its docstring and
``docs/errata.md``.  Base motion enters as the angle beta between the desired
and the (compensated) measured vector, eqs. 2.4-97 to 2.4-99 (Appendix B).

Angles in rad, mean squares in rad^2; theta strictly inside (0, pi).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _checks as ck
from .vector_seeker import appendix_b_mean, appendix_b_ms

__all__ = [
    "composite_alpha3_sq",
    "composite_misalignment_ms",
    "composite_quality_factor",
    "poorer_share",
    "total_error_angle",
    "total_error_mean",
    "total_error_ms",
    "triad_rotation",
    "wahba_rotation",
    "COMPOSITE_MODELS",
]

COMPOSITE_MODELS = ("thesis", "cones", "triad", "optimal")


def composite_alpha3_sq(alpha1: Any, alpha2: Any, theta: Any, p12: Any = None,
                        p21: Any = None) -> Any:
    """alpha_3^2, the squared angle between the true and indicated normals, eq. 2.4-93.

    ``alpha_3^2 = {alpha_1^2 + alpha_2^2 - 2 cos^2 theta + 2 p12 p21} / sin^2 theta``
    with ``p12 = 1_V1 . (1_V2)_ind`` and ``p21 = 1_V2 . (1_V1)_ind``.  Without
    p12, p21 the approximation of eq. 2.4-94 (both = cos theta) is used, giving
    ``(alpha_1^2 + alpha_2^2) / sin^2 theta``.  Small angles, and the thesis'
    proviso that the indicated vectors are also theta apart.
    """
    a1, a2 = ck.nonneg(alpha1, "alpha1"), ck.nonneg(alpha2, "alpha2")
    th = ck.theta_open(theta)
    c = np.cos(th)
    p12 = c if p12 is None else ck.interval(p12, "p12", -1.0, 1.0, unit="")
    p21 = c if p21 is None else ck.interval(p21, "p21", -1.0, 1.0, unit="")
    return ck.out((a1 * a1 + a2 * a2 - 2 * c * c + 2 * p12 * p21) / np.sin(th) ** 2)


def composite_misalignment_ms(alpha1_ms: Any, alpha2_ms: Any, theta: Any, *,
                              model: str = "thesis") -> Any:
    """Mean-square whole-angle misalignment from two vector measurements, eq. 2.4-95 [rad^2].

    Parameters
    ----------
    alpha1_ms, alpha2_ms : E(alpha_1^2), E(alpha_2^2) of the two direction
        indications [rad^2] (from Tables 2-2/2-3, or gamma^2 of eq. 2.4-99 when
        base motion adds beta).
    theta : angle between the two vectors, in (0, pi) [rad].
    model :
        * ``"thesis"`` (default) -- eq. 2.4-95 as published,
          ``1/2 (a1 + a2)(1 + csc^2 theta)`` (a = mean squares).  It uses the
          approximation 2.4-94, which the thesis presents as the upper bound
          of alpha_3 at theta = 90 deg.
        * ``"cones"`` -- the mean square of the thesis' own construction
          (alpha_3 = angle between true and indicated normals, Phi from
          eq. 2.4-10) under independent uniform-azimuth cones:
          to first order the normal moves by ``(z1 u - z2 e2)/sin theta`` with
          z_k the out-of-plane error components (``E z_k^2 = a_k/2``) and
          ``u . e2 = cos theta``, so ``E alpha_3^2 = (a1 + a2) / (2 sin^2 theta)``
          and ``E Phi^2 = 1/2 (a1 + a2)(1 + 1/2 csc^2 theta)``.
        * ``"triad"`` -- the exact whole angle of the rotation built by the
          TRIAD rule (V1 primary, V2 fixes the rotation about it):
          ``a1 + (a2 + a1 cos^2 theta) / (2 sin^2 theta)``.
        * ``"optimal"`` -- the weighted least-squares (Wahba) rotation with
          weights 1/a_k: ``(a1 + a2)/(2 sin^2 theta) + a1 a2 / (2 (a1 + a2))``.

    All four hold to first order in the alphas; the last three are confirmed by
    Monte Carlo in ``tests/theory/test_composite.py``.
    """
    a1 = ck.nonneg(alpha1_ms, "alpha1_ms")
    a2 = ck.nonneg(alpha2_ms, "alpha2_ms")
    th = ck.theta_open(theta)
    model = ck.choice(model, "model", COMPOSITE_MODELS)
    csc2 = 1.0 / np.sin(th) ** 2
    if model == "thesis":
        return ck.out(0.5 * (a1 + a2) * (1.0 + csc2))
    if model == "cones":
        return ck.out(0.5 * (a1 + a2) * (1.0 + 0.5 * csc2))
    if model == "triad":
        return ck.out(a1 + 0.5 * (a2 + a1 * np.cos(th) ** 2) * csc2)
    s = a1 + a2
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(s > 0, a1 * a2 / np.where(s > 0, s, 1.0), 0.0)
    return ck.out(0.5 * s * csc2 + 0.5 * h)


def composite_quality_factor(n: Any, theta: Any) -> Any:
    """RMS Phi / RMS alpha for two measurements of quality ratio n, eq. 2.4-96 (Figure 2-26).

    ``E Phi^2 = [1/2 (n^2 + 1)(1 + csc^2 theta)] E alpha^2`` with alpha the
    better measurement and n >= 1 the ratio of rms errors; returns the square
    root of the bracket (dimensionless).
    """
    n = ck.interval(n, "n", 1.0, np.inf, unit="")
    th = ck.theta_open(theta)
    return ck.out(np.sqrt(0.5 * (n * n + 1.0) * (1.0 + 1.0 / np.sin(th) ** 2)))


def poorer_share(n: Any) -> Any:
    """Fraction of the rms composite error due to the poorer measurement (§2.4.3 text).

    ``sqrt(n^2 / (n^2 + 1))``: 0.98 for n = 5, 0.89 ("almost 90 per cent") for n = 2.
    """
    n = ck.interval(n, "n", 1.0, np.inf, unit="")
    return ck.out(np.sqrt(n * n / (n * n + 1.0)))


def total_error_angle(alpha: Any, beta: Any, eta: Any, *, exact: bool = False) -> Any:
    """Total direction error gamma from sensor error alpha and base-motion error beta, eq. 2.4-97.

    ``gamma^2 = alpha^2 + beta^2 - 2 alpha beta cos eta`` (planar, small angles);
    ``exact=True`` uses the spherical law of cosines
    ``cos gamma = cos alpha cos beta + sin alpha sin beta cos eta``.  [rad]
    """
    a = ck.interval(alpha, "alpha", 0.0, np.pi)
    b = ck.interval(beta, "beta", 0.0, np.pi)
    e = ck.arr(eta, "eta")
    if exact:
        h = np.sin(0.5 * (a - b)) ** 2 + np.sin(a) * np.sin(b) * np.sin(0.5 * e) ** 2
        return ck.out(2.0 * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0))))
    return ck.out(np.sqrt(np.clip(a * a + b * b - 2 * a * b * np.cos(e), 0.0, None)))


def total_error_mean(alpha: Any, beta: Any) -> Any:
    """Mean of gamma for fixed alpha, beta, eq. 2.4-98: ``(2/pi)(alpha+beta) E(k^2)`` [rad]."""
    return appendix_b_mean(alpha, beta)


def total_error_ms(alpha_ms: Any, beta_ms: Any) -> Any:
    """Mean square of gamma, eq. 2.4-99: ``E gamma^2 = E alpha^2 + E beta^2`` [rad^2]."""
    return appendix_b_ms(alpha_ms, beta_ms)


def _unit(v: Any) -> Any:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(a: Any, b: Any) -> Any:
    t1 = _unit(a)
    t2 = _unit(np.cross(a, b))
    t3 = np.cross(t1, t2)
    return np.stack([t1, t2, t3], axis=-1)


def triad_rotation(v1: Any, v2: Any, d1: Any, d2: Any) -> Any:
    """TRIAD rotation ``C`` with ``C v1 = d1`` exactly and ``C v2`` in the plane (d1, d2).

    v1, v2: reference directions; d1, d2: the indicated directions (..., 3).
    Returns (..., 3, 3).  The misalignment is ``whole_angle(C)``.
    """
    v1, v2 = ck.vec3(v1, "v1"), ck.vec3(v2, "v2")
    d1, d2 = ck.vec3(d1, "d1"), ck.vec3(d2, "d2")
    return _frame(d1, d2) @ np.swapaxes(_frame(v1, v2), -1, -2)


def wahba_rotation(v1: Any, v2: Any, d1: Any, d2: Any, w1: Any = 1.0, w2: Any = 1.0) -> Any:
    """Weighted least-squares rotation (Wahba's problem, SVD solution) mapping v_k to d_k.

    Minimises ``sum w_k |d_k - C v_k|^2``; (..., 3, 3).
    """
    v1, v2 = _unit(ck.vec3(v1, "v1")), _unit(ck.vec3(v2, "v2"))
    d1, d2 = _unit(ck.vec3(d1, "d1")), _unit(ck.vec3(d2, "d2"))
    w1 = ck.nonneg(w1, "w1")[..., None, None]
    w2 = ck.nonneg(w2, "w2")[..., None, None]
    B = w1 * d1[..., :, None] * v1[..., None, :] + w2 * d2[..., :, None] * v2[..., None, :]
    U, _, Vt = np.linalg.svd(B)
    det = np.linalg.det(U) * np.linalg.det(Vt)
    D = np.zeros(U.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = det
    return U @ D @ Vt
