"""The vector seeker and its transducer errors (Lipton 1967, §2.4.2.1 to §2.4.2.3).

A "vector seeker" is a single-axis idealisation of one to three single-degree-
of-freedom sensors.  Its direction-indication error alpha combines the
transducer uncertainty alpha_T (where the true sensitive axis comes to rest
relative to the vector) and the sensitive-axis uncertainty alpha_SA (where the
observer believes that axis is), eqs. 2.4-43 to 2.4-49.

Instrument model (eq. 2.4-55): ``V_ind = a0 + a1 V`` with bias ``a0`` (same
units as the vector magnitude V) and scale factor ``a1 = 1 + Delta a1``
(dimensionless).  Random coefficients have zero mean (eq. 2.4-63), are
independent between instruments and between bias and scale factor.

Angles in rad; mean squares in rad^2.  Functions broadcast over arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _checks as ck

__all__ = [
    "appendix_b_mean",
    "appendix_b_ms",
    "seeker_angle",
    "seeker_angle_small",
    "seeker_mean",
    "seeker_ms",
    "magnitude_seek_angle",
    "null_seek_angle",
    "single_magnitude_angle",
    "null_tilt",
    "triad_direction_ms",
    "triad_magnitude_ms",
    "triad_error_vector_ms",
    "triad_magnitude_ratio",
    "pair_direction_ms",
    "null_pair_angle",
    "null_pair_ms",
    "null_pair_mismatch",
    "null_pair_nonorthogonal",
    "equal_misalignment_mismatch",
    "orientation_gain_limit",
]


# --------------------------------------------------------------------------- Appendix B
def appendix_b_mean(B: Any, C: Any) -> Any:
    """Mean of ``A = sqrt(B^2 + C^2 +- 2 B C cos eta)`` over a uniform azimuth, eq. B-13.

    ``mean A = (2/pi) (B + C) E(k^2)`` with ``k^2 = 4 B C / (B + C)^2`` (eq. B-14)
    and ``E`` the complete elliptic integral of the second kind.  The thesis
    (after Abramowitz & Stegun) writes E with the *parameter* ``m = k^2``, which
    is exactly scipy's convention: ``scipy.special.ellipe(m)``.  Do not pass k.

    B, C >= 0 held fixed (for random B, C take a further expectation).  The
    result holds for either sign and for ``eta = eta_1 - eta_2`` with
    independent uniform eta_i (eqs. B-2 to B-10).
    """
    from scipy.special import ellipe  # here, so ``import alignenv.theory`` needs no scipy

    b = ck.nonneg(B, "B")
    c = ck.nonneg(C, "C")
    s = b + c
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.where(s > 0, 4.0 * b * c / np.where(s > 0, s * s, 1.0), 0.0)
    return ck.out(2.0 / np.pi * s * ellipe(np.clip(m, 0.0, 1.0)))


def appendix_b_ms(B_ms: Any, C_ms: Any) -> Any:
    """Mean square of A in eq. B-1, eq. B-16: ``mean A^2 = mean B^2 + mean C^2`` [units^2]."""
    return ck.out(ck.nonneg(B_ms, "B_ms") + ck.nonneg(C_ms, "C_ms"))


# --------------------------------------------------------------------------- 2.4.2.1
def seeker_angle(alpha_t: Any, alpha_sa: Any, eta1: Any, eta2: Any) -> Any:
    """Exact indication error of the vector seeker, eqs. 2.4-43 and 2.4-45.

    Spherical law of cosines on the triangle (vector, true axis, assumed axis):
    ``cos alpha = cos aT cos aSA + sin aT sin aSA cos eta`` with
    ``eta = pi - (eta_1 - eta_2)``, eta_1 and eta_2 the azimuths of the cones of
    half-angle alpha_T and alpha_SA.  Evaluated in the equivalent haversine form
    ``sin^2(alpha/2) = sin^2((aT - aSA)/2) + sin aT sin aSA cos^2(eta'/2)`` with
    ``eta' = eta_1 - eta_2`` (so ``1 - cos eta = 2 cos^2(eta'/2)``) for precision.
    Angles in rad, alpha_T, alpha_SA in [0, pi].
    """
    aT = ck.interval(alpha_t, "alpha_t", 0.0, np.pi)
    aS = ck.interval(alpha_sa, "alpha_sa", 0.0, np.pi)
    d = ck.arr(eta1, "eta1") - ck.arr(eta2, "eta2")
    h = np.sin(0.5 * (aT - aS)) ** 2 + np.sin(aT) * np.sin(aS) * np.cos(0.5 * d) ** 2
    return ck.out(2.0 * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0))))


def seeker_angle_small(alpha_t: Any, alpha_sa: Any, eta1: Any, eta2: Any) -> Any:
    """Small-angle indication error, eq. 2.4-46.

    ``alpha^2 = aT^2 + aSA^2 + 2 aT aSA cos(eta_1 - eta_2)`` [rad].
    """
    aT = ck.nonneg(alpha_t, "alpha_t")
    aS = ck.nonneg(alpha_sa, "alpha_sa")
    d = ck.arr(eta1, "eta1") - ck.arr(eta2, "eta2")
    return ck.out(np.sqrt(np.clip(aT * aT + aS * aS + 2 * aT * aS * np.cos(d), 0.0, None)))


def seeker_mean(alpha_t: Any, alpha_sa: Any) -> Any:
    """Mean indication error for fixed alpha_T, alpha_SA, eq. 2.4-47 (Appendix B).

    ``mean alpha = (2/pi)(aT + aSA) E(k^2)``, ``k^2 = 4 aT aSA / (aT + aSA)^2``
    (scipy ``ellipe(k^2)``).  Small angles; purely geometric (eta uniform).
    """
    return appendix_b_mean(alpha_t, alpha_sa)


def seeker_ms(alpha_t_ms: Any, alpha_sa_ms: Any) -> Any:
    """Mean-square indication error, eqs. 2.4-48 / 2.4-49: ``mean a^2 = mean aT^2 + mean aSA^2``.

    Inputs and result in rad^2; holds for random alpha_T, alpha_SA of any
    distribution because the azimuths are uniform and independent.
    """
    return appendix_b_ms(alpha_t_ms, alpha_sa_ms)


# --------------------------------------------------------------------------- 2.4.2.1 single
def magnitude_seek_angle(eps_m: Any, *, reading: str = "high", exact: bool = True) -> Any:
    """Direction error of locating a unit vector by its magnitude, eqs. 2.4-50 to 2.4-52.

    *eps_m* >= 0 is the fractional magnitude error (dimensionless).  Exact:
    ``cos alpha_a = 1 - eps_m`` (high reading, eq. 2.4-50a) or
    ``sec alpha_b = 1 + eps_m`` (low reading, eq. 2.4-50b).  ``exact=False``
    returns eq. 2.4-52, ``alpha_m = sqrt(2 eps_m)`` (eps_m << 1) [rad].
    """
    e = ck.nonneg(eps_m, "eps_m")
    reading = ck.choice(reading, "reading", ("high", "low"))
    if not exact:
        return ck.out(np.sqrt(2.0 * e))
    if reading == "high":
        if np.any(e > 2.0):
            raise ck.ConfigError(f"eps_m={e!r} is invalid; allowed: <= 2 for a high reading")
        return ck.out(np.arccos(1.0 - e))
    return ck.out(np.arccos(1.0 / (1.0 + e)))


def null_seek_angle(eps_n: Any, *, exact: bool = True) -> Any:
    """Direction error of a null-plane measurement, eq. 2.4-53.

    ``tan alpha_n = eps_n`` (exact); ``exact=False`` gives ``alpha_n = eps_n``.
    *eps_n* is the null output normalised by the vector magnitude; rad.
    """
    e = ck.arr(eps_n, "eps_n")
    return ck.out(np.arctan(e) if exact else e)


def single_magnitude_angle(a0: Any, delta_a1: Any, magnitude: Any) -> Any:
    """Direction error of one instrument constrained to read the known magnitude, eq. 2.4-56.

    ``alpha_T = sqrt(2 (a0/V + Delta a1))`` [rad]; a0 in the units of V.
    Only realisable for ``a0/V + Delta a1 >= 0``: a low-reading instrument can
    never indicate the known magnitude (``ValueError``).
    """
    a0 = ck.arr(a0, "a0")
    d1 = ck.arr(delta_a1, "delta_a1")
    V = ck.positive(magnitude, "magnitude")
    x = a0 / V + d1
    if np.any(x < 0):
        raise ck.ConfigError(
            f"a0/V + delta_a1 = {x!r} < 0 is invalid: a low-reading instrument cannot "
            "close the loop on an a priori magnitude (eq. 2.4-56); allowed: >= 0"
        )
    return ck.out(np.sqrt(2.0 * x))


def null_tilt(a0: Any, magnitude: Any, a1: Any = 1.0, *, exact: bool = True) -> Any:
    """Tilt of a nulling instrument's axis out of the null plane, eqs. 2.4-72 / 2.4-73.

    Exact: ``a0 + a1 V sin alpha_t = 0`` so ``alpha_t = -arcsin(a0 / (a1 V))``;
    small: ``alpha_t = -(a0/V) / a1``.  Signed, rad; a0 in the units of V.
    """
    a0 = ck.arr(a0, "a0")
    V = ck.positive(magnitude, "magnitude")
    a1 = ck.positive(a1, "a1")
    x = a0 / (a1 * V)
    if not exact:
        return ck.out(-x)
    if np.any(np.abs(x) > 1):
        raise ck.ConfigError(f"|a0/(a1 V)| = {np.abs(x)!r} > 1: no null exists; allowed: <= 1")
    return ck.out(-np.arcsin(x))


# --------------------------------------------------------------------------- 2.4.2.2 triad
def _psi3(psi: Any) -> Any:
    p = ck.arr(psi, "psi")
    if p.shape[-1:] != (3,):
        raise ck.ConfigError(
            f"psi has shape {p.shape}; allowed: (..., 3) angles between the vector and each axis"
        )
    c2 = np.sum(np.cos(p) ** 2, axis=-1)
    if np.any(np.abs(c2 - 1.0) > 1e-6):
        raise ck.ConfigError(
            f"psi={p!r} is invalid: sum cos^2(psi_i) = {c2!r}; allowed: direction angles of a "
            "unit vector (sum cos^2 = 1 within 1e-6, eq. 2.4-57)"
        )
    return np.sum(np.cos(p) ** 4, axis=-1)


def _sig(sigma_bias: Any, sigma_scale: Any, magnitude: Any) -> tuple[Any, Any]:
    b = ck.nonneg(sigma_bias, "sigma_bias")
    s = ck.nonneg(sigma_scale, "sigma_scale")
    V = ck.positive(magnitude, "magnitude")
    return b / V, s


def triad_direction_ms(sigma_bias: Any, sigma_scale: Any, magnitude: Any, psi: Any) -> Any:
    """Mean-square direction error of an orthogonal triad, eq. 2.4-66 (Figure 2-17).

    ``E(alpha_T^2) = 2 (sigma_a0/V)^2 + sigma_da1^2 (1 - sum cos^4 psi_i)`` [rad^2].
    sigma_bias in the units of V; sigma_scale dimensionless; psi (..., 3) the
    angles between V and the three sensitive axes (sum cos^2 = 1).  Fourth-order
    terms dropped; equal, independent instruments with symmetric coefficients.
    """
    b, s = _sig(sigma_bias, sigma_scale, magnitude)
    return ck.out(2.0 * b * b + s * s * (1.0 - _psi3(psi)))


def triad_magnitude_ms(sigma_bias: Any, sigma_scale: Any, magnitude: Any, psi: Any) -> Any:
    """Mean-square magnitude error of an orthogonal triad, eq. 2.4-67 (Figure 2-18).

    ``E[(|V_ind| - |V|)^2] = sigma_a0^2 + V^2 sigma_da1^2 sum cos^4 psi_i`` [units of V, squared].
    """
    b = ck.nonneg(sigma_bias, "sigma_bias")
    s = ck.nonneg(sigma_scale, "sigma_scale")
    V = ck.positive(magnitude, "magnitude")
    return ck.out(b * b + V * V * s * s * _psi3(psi))


def triad_error_vector_ms(sigma_bias: Any, sigma_scale: Any, magnitude: Any) -> Any:
    """Mean square of the triad's error vector, eq. 2.4-68: ``3 sigma_a0^2 + V^2 sigma_da1^2``.

    Independent of the orientation; with eqs. 2.4-66/67 it gives the constraint
    2.4-69, ``E(eps^2) = V^2 E(alpha_T^2) + E[(|V_ind| - |V|)^2]`` (Figure 2-19).
    """
    b = ck.nonneg(sigma_bias, "sigma_bias")
    s = ck.nonneg(sigma_scale, "sigma_scale")
    V = ck.positive(magnitude, "magnitude")
    return ck.out(3.0 * b * b + V * V * s * s)


def triad_magnitude_ratio(r: Any, psi: Any) -> Any:
    """Triad versus one aligned instrument, mean-square magnitude error, eq. 2.4-70 (Fig. 2-20).

    ``(1 + r^2 sum cos^4 psi_i) / (1 + r^2)`` with ``r = sigma_da1 / (sigma_a0 / V)``.
    The single instrument's error is ``sigma_a0^2 + V^2 sigma_da1^2`` (eq. 2.4-67
    with the vector on its axis).  Bounds: 1 (vector on an axis) and
    ``(1 + r^2/3)/(1 + r^2)`` (vector at the triad's centre).
    """
    r = ck.nonneg(r, "r")
    return ck.out((1.0 + r * r * _psi3(psi)) / (1.0 + r * r))


def pair_direction_ms(sigma_bias: Any, sigma_scale: Any, magnitude: Any, psi: Any) -> Any:
    """Mean-square in-plane direction error of two orthogonal instruments, eq. 2.4-71.

    ``E(alpha_T^2) = (sigma_a0/V)^2 + sigma_da1^2 (1 - cos^4 psi - sin^4 psi)`` [rad^2]
    with psi the in-plane angle of Figure 2-21 and V the magnitude of the
    projection of the vector onto the instruments' plane.
    """
    b, s = _sig(sigma_bias, sigma_scale, magnitude)
    p = ck.arr(psi, "psi")
    return ck.out(b * b + s * s * (1.0 - np.cos(p) ** 4 - np.sin(p) ** 4))


def orientation_gain_limit(n_sensors: int) -> float:
    """Bias-to-scale ratio below which orientation buys >= 10 % in E(alpha_T^2), §2.4.2.2.

    Triad (eq. 2.4-66): ``sigma_a0/V <= sqrt(3) sigma_da1``; pair (eq. 2.4-71):
    ``sigma_a0/V <= sqrt(4.5) sigma_da1 = 2.12 sigma_da1``.  Returns the factor.
    """
    if n_sensors == 3:
        # (2/3) s^2 >= 0.1 (2 b^2 + (2/3) s^2)  <=>  b^2 <= 3 s^2
        return float(np.sqrt(3.0))
    if n_sensors == 2:
        # s^2/2 >= 0.1 (b^2 + s^2/2)  <=>  b^2 <= 4.5 s^2
        return float(np.sqrt(4.5))
    raise ck.ConfigError(f"n_sensors={n_sensors!r} is invalid; allowed: 2 or 3")


# --------------------------------------------------------------------------- 2.4.2.3 null pair
def null_pair_angle(alpha_a: Any, alpha_b: Any, theta: Any = np.pi / 2, *,
                    model: str = "thesis") -> Any:
    """Transducer error alpha_T of two nulling instruments, eqs. 2.4-76 / 2.4-77 (Fig. 2-22).

    alpha_a, alpha_b: signed tilts of each sensitive axis out of the null plane
    (``1_V . 1_a = sin alpha_a``, eq. 2.4-73) [rad]; theta: angle between the
    sensitive axes (nominally pi/2) [rad].

    ``model="thesis"``: eq. 2.4-77, ``alpha_T^2 = a^2 + b^2 + 2 a b cos theta``.

    ``model="exact"``: the exact geometry.  Resolving ``1_V`` on the skewed
    basis (1_a, 1_b, 1_ab) needs the reciprocal basis, so the in-plane part is
    ``(sin^2 a + sin^2 b - 2 sin a sin b cos theta) / sin^2 theta`` and
    ``sin^2 alpha_T`` equals it.  For theta = pi/2 this is eq. 2.4-76 written
    with ``cos^2 alpha_T`` (the printed ``cos alpha_T = 1 - ...`` lacks the
    square; with it, it reduces to 2.4-77 as the text says).  For theta != pi/2
    eq. 2.4-77 has the wrong sign of the cross term and lacks ``1/sin^2 theta``
    (``docs/errata.md``).
    """
    a = ck.arr(alpha_a, "alpha_a")
    b = ck.arr(alpha_b, "alpha_b")
    th = ck.theta_open(theta, "theta")
    model = ck.choice(model, "model", ("thesis", "exact"))
    if model == "thesis":
        return ck.out(np.sqrt(np.clip(a * a + b * b + 2 * a * b * np.cos(th), 0.0, None)))
    sa, sb = np.sin(a), np.sin(b)
    s2 = (sa * sa + sb * sb - 2 * sa * sb * np.cos(th)) / np.sin(th) ** 2
    if np.any(s2 > 1 + 1e-12):
        raise ck.ConfigError("alpha_a, alpha_b, theta admit no unit vector; tilts too large")
    return ck.out(np.arcsin(np.sqrt(np.clip(s2, 0.0, 1.0))))


def null_pair_ms(sigma_bias: Any, magnitude: Any) -> Any:
    """Mean-square transducer error of an orthogonal, equal null-seeking pair, eq. 2.4-78.

    ``E(alpha_T^2) = 2 (sigma_a0 / V)^2`` [rad^2]; the scale factor enters only
    at second order (through ``1/a1`` in eq. 2.4-73) and is dropped.
    """
    b = ck.nonneg(sigma_bias, "sigma_bias")
    V = ck.positive(magnitude, "magnitude")
    return ck.out(2.0 * (b / V) ** 2)


def null_pair_mismatch(n: Any, alpha_t: Any) -> Any:
    """Orthogonal but unequal nulling pair, eq. 2.4-79: ``alpha_T = sqrt(n^2 + 1) alpha_t``.

    n >= 1 is the ratio of the two tilts (larger over smaller); alpha_t the smaller [rad].
    """
    n = ck.interval(n, "n", 1.0, np.inf, unit="")
    t = ck.nonneg(alpha_t, "alpha_t")
    return ck.out(np.sqrt(n * n + 1.0) * t)


def null_pair_nonorthogonal(theta: Any, alpha_t: Any) -> Any:
    """Equal but non-orthogonal nulling pair, eq. 2.4-80: ``alpha_T = 2 cos(theta/2) alpha_t``.

    As published (from eq. 2.4-77 with equal same-sign tilts).  See
    :func:`null_pair_angle` with ``model="exact"`` for the exact geometry.
    """
    th = ck.theta_open(theta, "theta")
    t = ck.nonneg(alpha_t, "alpha_t")
    return ck.out(2.0 * np.cos(0.5 * th) * t)


def equal_misalignment_mismatch(orthogonality_error: Any, *, model: str = "thesis") -> Any:
    """Instrument mismatch n - 1 that costs as much as a given orthogonality error (Fig. 2-23).

    *orthogonality_error* is ``1 - theta/(pi/2)`` (a fraction, e.g. 0.02 for
    2 %; theta < 90 deg).  Returns the fractional mismatch ``n - 1``.

    * ``"thesis"``: equate eq. 2.4-79 and eq. 2.4-80, ``n^2 + 1 = 2 + 2 cos theta``.
    * ``"worst"``: exact geometry, worst sign combination of the two tilts,
      ``n^2 + 1 = 2 / (1 - |cos theta|)``; agrees with the thesis to first order
      in the orthogonality error.
    * ``"rms"``: exact geometry, random independent signs (mean square),
      ``n^2 + 1 = 2 / sin^2 theta``: non-orthogonality then costs only at
      second order.
    """
    e = ck.interval(orthogonality_error, "orthogonality_error", 0.0, 1.0,
                    open_hi=True, unit="")
    model = ck.choice(model, "model", ("thesis", "worst", "rms"))
    th = 0.5 * np.pi * (1.0 - e)
    c = np.cos(th)
    if model == "thesis":
        n2 = 1.0 + 2.0 * c
    elif model == "worst":
        n2 = 2.0 / (1.0 - np.abs(c)) - 1.0
    else:
        n2 = 2.0 / np.sin(th) ** 2 - 1.0
    return ck.out(np.sqrt(n2) - 1.0)
