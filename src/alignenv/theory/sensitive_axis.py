"""Sensitive-axis uncertainty of systems of sensors (Lipton 1967, §2.4.2.4, eqs. 2.4-81 to 2.4-91).

Per-instrument model (§2.4.2.1, eqs. 2.4-81 and 2.4-83): each instrument's
actual sensitive axis lies on a cone of half-angle alpha_sa about its assumed
("scribed") axis, at an azimuth eta uniform on [0, 2 pi), independent between
instruments.  alpha_sa itself may be random; only its mean square enters.

Two sets of values are provided for Table 2-2:

* ``model="thesis"`` -- the table as published;
* ``model="cones"`` -- what that per-instrument model actually gives.

Derivation of the ``"cones"`` values (first order in alpha_sa, the order of
every result in the chapter).  Write the displacement of axis i as
``delta_i = alpha_sa,i (cos eta_i p_i + sin eta_i q_i)`` with (p_i, q_i) the
unit vectors normal to the nominal axis.  For any fixed unit vector u normal
to the nominal axis, ``E[(delta_i . u)^2] = alpha_sa^2 / 2``: a cone with a
uniform azimuth puts, on average, half of its mean square into each transverse
direction.  Then

* **null seeking, 1 sensor**: the measured null plane tilts only by the
  component of delta along the vector: ``alpha_SA = alpha_sa cos eta``,
  ``E = alpha_sa^2 / 2`` (one measured angle, as in Table 2-3's entry).
* **null seeking, 2 sensors**: the normal of the plane of the actual axes
  moves by the out-of-plane components of both displacements; with eq. 2.4-83
  ``alpha_SA^2 = a1^2 cos^2 eta_1 + a2^2 cos^2 eta_2`` to second order, so
  ``E = (a1^2 + a2^2)/2 = alpha_sa^2``.  The printed eq. 2.4-84 carries an
  extra factor 2 (and a cross term of zero mean), whence the published
  ``2 alpha_sa^2`` (eq. 2.4-85).  Even the thesis' own deterministic four-bar
  linkage (eq. 2.4-89, ``alpha_SA = sqrt 2 alpha_sa sin eta``) averages to
  ``alpha_sa^2`` over a uniform eta.
* **magnitude, 1 sensor**: the indicated direction is the scribed axis, the
  vector lies on the actual axis: ``alpha_SA = alpha_sa`` exactly,
  ``E = alpha_sa^2`` (agrees with the thesis).
* **magnitude, 2 sensors** (in-plane direction, Figure 2-21, vector at psi
  from sensor a): the readings are ``V (cos psi + d_a sin psi)`` and
  ``V (sin psi + d_b cos psi)`` with d the in-plane displacement components,
  so the in-plane angle errs by ``cos^2 psi d_b - sin^2 psi d_a`` and
  ``E = (alpha_sa^2 / 2)(cos^4 psi + sin^4 psi)``, between ``alpha_sa^2/4``
  (psi = 45 deg) and ``alpha_sa^2/2`` (on an axis).  The thesis' ``alpha_sa^2``
  assumes the pair rotates rigidly ("an orthogonality constraint").
* **magnitude, 3 sensors** (triad, direction cosines u_i = cos psi_i): the
  indicated vector errs by ``V sum_i e_i (u . delta_i)`` with independent
  ``c_i = u . delta_i`` of variance ``alpha_sa^2 (1 - u_i^2) / 2``; its part
  normal to u has mean square ``sum_i var(c_i)(1 - u_i^2)``, so
  ``E = (alpha_sa^2 / 2)(1 + sum cos^4 psi_i)``, between ``2/3 alpha_sa^2``
  (vector at the triad's centre) and ``alpha_sa^2`` (on an axis), against the
  published ``3/2 alpha_sa^2`` (eq. 2.4-91).
* **angle-sensitive, 1 sensor**: the instrument reads the angle between the
  vector and its sensitive axis in their common plane; the axis displacement
  changes it by its component in that plane: ``E = alpha_sa^2 / 2``.
* **angle-sensitive, 2 sensors** (orthogonal measurement planes that intersect
  in the vector, §2.4.2.5): the two in-plane errors move the indicated vector
  along orthogonal directions: ``E = alpha_sa^2``.

All seven are confirmed by the Monte Carlo simulations of the exact geometry in
``tests/theory/test_table_2_2_cones.py``; ``docs/errata.md`` lists the
differences from the published table.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _checks as ck

__all__ = [
    "cone_axis",
    "null_pair_sa_angle",
    "null_pair_sa_sq_thesis",
    "fourbar_sa_angle",
    "fourbar_sa_angle_small",
    "triad_sa_ms",
    "sensitive_axis_ms",
    "METHODS",
]

#: Measurement methods of Tables 2-2 and 2-3.
METHODS = ("null", "magnitude", "angle")

_EMPTY = {("null", 3), ("angle", 3)}


def cone_axis(nominal: Any, alpha_sa: Any, eta: Any, ref: Any | None = None) -> Any:
    """Unit vector on the cone of half-angle alpha_sa about *nominal* at azimuth eta (§2.4.2.1).

    ``a = cos(alpha) n + sin(alpha) (cos(eta) p + sin(eta) q)`` with ``p`` the unit
    vector of ``ref - (ref . n) n`` (default: the coordinate axis least aligned
    with n) and ``q = n x p``.  Shapes broadcast: nominal (..., 3); alpha_sa, eta (...).
    Exact (this is the model the small-angle eq. 2.4-83 linearises).
    """
    n = ck.vec3(nominal, "nominal")
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    a = ck.interval(alpha_sa, "alpha_sa", 0.0, np.pi)
    e = ck.arr(eta, "eta")
    if ref is None:
        idx = np.argmin(np.abs(n), axis=-1)
        r = np.zeros(n.shape)
        np.put_along_axis(r, idx[..., None], 1.0, axis=-1)
    else:
        r = np.broadcast_to(ck.vec3(ref, "ref"), n.shape)
    p = r - np.sum(r * n, axis=-1, keepdims=True) * n
    p = p / np.linalg.norm(p, axis=-1, keepdims=True)
    q = np.cross(n, p)
    a = a[..., None]
    e = e[..., None]
    return np.cos(a) * n + np.sin(a) * (np.cos(e) * p + np.sin(e) * q)


def null_pair_sa_angle(alpha_sa1: Any, alpha_sa2: Any, eta1: Any, eta2: Any) -> Any:
    """Exact alpha_SA of a nulling pair, eq. 2.4-82 with the exact form of eq. 2.4-83.

    The assumed axes are i and j; the actual axes are
    ``1_a = cos a1 i + sin a1 (sin eta1 j + cos eta1 k)`` and
    ``1_b = cos a2 j + sin a2 (-sin eta2 i + cos eta2 k)`` (eq. 2.4-83 to first
    order), and ``cos alpha_SA = (1_a x 1_b) . k / |1_a x 1_b|`` [rad].
    """
    a1 = ck.interval(alpha_sa1, "alpha_sa1", 0.0, np.pi / 2)
    a2 = ck.interval(alpha_sa2, "alpha_sa2", 0.0, np.pi / 2)
    e1, e2 = ck.arr(eta1, "eta1"), ck.arr(eta2, "eta2")
    a1, a2, e1, e2 = np.broadcast_arrays(a1, a2, e1, e2)
    la = np.stack([np.cos(a1), np.sin(a1) * np.sin(e1), np.sin(a1) * np.cos(e1)], axis=-1)
    lb = np.stack([-np.sin(a2) * np.sin(e2), np.cos(a2), np.sin(a2) * np.cos(e2)], axis=-1)
    n = np.cross(la, lb)
    return ck.out(np.arctan2(np.hypot(n[..., 0], n[..., 1]), n[..., 2]))


def null_pair_sa_sq_thesis(alpha_sa1: Any, alpha_sa2: Any, eta1: Any, eta2: Any) -> Any:
    """alpha_SA^2 of a nulling pair as printed, eq. 2.4-84 [rad^2].

    ``2 {a1^2 cos^2 eta1 + a2^2 cos^2 eta2 - a1 a2 sin eta1 sin eta2}`` (the
    printed cross term "a1^2 a2^2" is read as the dimensionally consistent
    ``a1 a2``).  Its mean over uniform azimuths is ``a1^2 + a2^2`` (eq. 2.4-85:
    ``2 alpha_sa^2`` for equal instruments); the exact geometry,
    :func:`null_pair_sa_angle`, gives ``a1^2 cos^2 eta1 + a2^2 cos^2 eta2`` whose
    mean is half that (see the module docstring).
    """
    a1, a2 = ck.nonneg(alpha_sa1, "alpha_sa1"), ck.nonneg(alpha_sa2, "alpha_sa2")
    e1, e2 = ck.arr(eta1, "eta1"), ck.arr(eta2, "eta2")
    return ck.out(2.0 * (a1 ** 2 * np.cos(e1) ** 2 + a2 ** 2 * np.cos(e2) ** 2
                         - a1 * a2 * np.sin(e1) * np.sin(e2)))


def fourbar_sa_angle(alpha_sa: Any, eta: Any) -> Any:
    """alpha_SA of the deterministic four-bar linkage, eqs. 2.4-87 and 2.4-88 (exact).

    ``cos alpha_SA = cos^2 alpha_sa + sin^2 alpha_sa cos^2 eta`` (equal half-cone
    angles, the linkage of Figure 2-24c).  Range ``0 <= alpha_SA <= sqrt 2 alpha_sa``
    (eq. 2.4-90) for small angles.  [rad]
    """
    a = ck.interval(alpha_sa, "alpha_sa", 0.0, np.pi / 2)
    e = ck.arr(eta, "eta")
    # 1 - cos alpha_SA = sin^2 a (1 - cos^2 eta) = sin^2 a sin^2 eta
    h = 0.5 * (np.sin(a) * np.sin(e)) ** 2
    return ck.out(2.0 * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0))))


def fourbar_sa_angle_small(alpha_sa: Any, eta: Any) -> Any:
    """Small-angle four-bar result, eq. 2.4-89: ``alpha_SA = sqrt 2 alpha_sa |sin eta|`` [rad]."""
    a = ck.nonneg(alpha_sa, "alpha_sa")
    return ck.out(np.sqrt(2.0) * a * np.abs(np.sin(ck.arr(eta, "eta"))))


def triad_sa_ms(alpha_sa_ms: Any) -> Any:
    """Equivalent sensitive-axis mean square of a magnitude-measuring triad, eq. 2.4-91.

    ``E(alpha_SA^2) = 3/2 E(alpha_sa^2)`` as published [rad^2].  The per-instrument
    cone model gives ``(1 + sum cos^4 psi_i)/2 E(alpha_sa^2)`` instead
    (:func:`sensitive_axis_ms` with ``model="cones"``).
    """
    return ck.out(1.5 * ck.nonneg(alpha_sa_ms, "alpha_sa_ms"))


def _check_entry(method: str, n_sensors: int) -> None:
    ck.choice(method, "method", METHODS)
    if n_sensors not in (1, 2, 3):
        raise ck.ConfigError(f"n_sensors={n_sensors!r} is invalid; allowed: 1, 2 or 3")
    if (method, n_sensors) in _EMPTY:
        raise ck.ConfigError(
            f"method={method!r} with n_sensors={n_sensors} is an empty entry of "
            "Tables 2-2 and 2-3; allowed: null with 1-2 sensors, magnitude with 1-3, angle with 1-2"
        )


def sensitive_axis_ms(method: str, n_sensors: int, alpha_sa_ms: Any, psi: Any = None, *,
                      model: str = "thesis") -> Any:
    """Mean-square sensitive-axis contribution E(alpha_SA^2), Table 2-2 [rad^2].

    Parameters
    ----------
    method : "null" | "magnitude" | "angle"
    n_sensors : 1, 2 or 3 as Table 2-2 allows (null 3 and angle 3 are empty: ValueError).
    alpha_sa_ms : mean square E(alpha_sa^2) of one instrument's sensitive-axis
        uncertainty (the half-angle of its cone) [rad^2].
    psi : needed only for ``model="cones"`` with magnitude measurements: the
        in-plane angle (2 sensors, Fig. 2-21) or the (..., 3) angles between
        the vector and each axis (3 sensors) [rad].
    model : "thesis" (published Table 2-2) or "cones" (the per-instrument cone
        model, derived in the module docstring; confirmed by Monte Carlo).

    Published (``"thesis"``): null 1: ``a``; null 2: ``2a`` (eq. 2.4-85);
    magnitude 1: ``a``; magnitude 2: ``a``; magnitude 3: ``3/2 a`` (eq. 2.4-91);
    angle 1: ``a``; angle 2: ``2a``  (``a = E alpha_sa^2``).

    Cone model (``"cones"``): null 1: ``a/2``; null 2: ``a``; magnitude 1: ``a``;
    magnitude 2: ``a/2 (cos^4 psi + sin^4 psi)``; magnitude 3:
    ``a/2 (1 + sum cos^4 psi_i)``; angle 1: ``a/2``; angle 2: ``a``.
    """
    _check_entry(method, n_sensors)
    model = ck.choice(model, "sensitive_axis_model", ("thesis", "cones"))
    a = ck.nonneg(alpha_sa_ms, "alpha_sa_ms")
    if model == "thesis":
        factor = {("null", 1): 1.0, ("null", 2): 2.0, ("magnitude", 1): 1.0,
                  ("magnitude", 2): 1.0, ("magnitude", 3): 1.5, ("angle", 1): 1.0,
                  ("angle", 2): 2.0}[(method, n_sensors)]
        return ck.out(factor * a)
    if method in ("null", "angle"):
        return ck.out((0.5 if n_sensors == 1 else 1.0) * a)
    if n_sensors == 1:
        return ck.out(a)
    if psi is None:
        raise ck.ConfigError(
            f"psi=None is invalid for sensitive_axis_model='cones' with {n_sensors} magnitude "
            "sensors; allowed: the vector's angle(s) to the sensor axes [rad]"
        )
    if n_sensors == 2:
        p = ck.arr(psi, "psi")
        return ck.out(0.5 * a * (np.cos(p) ** 4 + np.sin(p) ** 4))
    from .vector_seeker import _psi3

    return ck.out(0.5 * a * (1.0 + _psi3(psi)))
