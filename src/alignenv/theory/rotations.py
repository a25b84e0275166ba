"""Whole-angle rotations (Lipton 1967, §2.4.1, eqs. 2.4-1 to 2.4-42).

The *whole angle* Phi of a misalignment is the angle of the single rotation
(Chasles) that carries one frame into the other; it is invariant under change
of coordinates and is the headline error metric of alignenv.

All angles are in radians.  Functions accept arrays and broadcast over leading
dimensions; a 0-d result is returned as a Python float.

Euler-angle matrices follow the thesis' eq. 2.4-16 exactly (frame-rotation
matrices ``L(theta_1)`` about axis 1, ``M(theta_2)`` about axis 2 and
``N(theta_3)`` about axis 3, with the signs printed there).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import _checks as ck

__all__ = [
    "whole_angle",
    "whole_angle_from_trace",
    "whole_angle_from_axis_angles",
    "whole_angle_from_axis_angles_small",
    "axis_angles",
    "axis_angle_from_whole_angle",
    "axis_angle_from_whole_angle_small",
    "euler_L",
    "euler_M",
    "euler_N",
    "euler_trace",
    "euler_trace_313",
    "whole_angle_euler",
    "whole_angle_euler_small",
    "whole_angle_vertical_azimuth",
    "whole_angle_313",
    "whole_angle_313_small",
    "whole_angle_nonorthogonal",
    "nonorthogonal_rotation_matrix",
]


def whole_angle(R: Any, *, check: bool = True) -> Any:
    """Whole angle Phi of a rotation matrix, eq. 2.4-15: ``tr R = 1 + 2 cos Phi``.

    Parameters
    ----------
    R : (..., 3, 3) array
        Proper rotation matrices (orthogonal, det +1, checked to 1e-6).
    check : bool
        Validate *R* as rotation matrices (:class:`~alignenv.errors.ConfigError`
        otherwise).  ``False`` skips the check: the per-step error metric of the
        navigation layers (:func:`alignenv.nav.rotations.whole_angle`), whose
        matrices are rotations by construction.

    Returns
    -------
    Phi in [0, pi] rad.

    Notes
    -----
    Evaluated as ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, which equals
    ``arccos((tr R - 1) / 2)`` for a rotation (``|vee(R - R^T)| = 2 sin Phi``)
    but keeps full precision for small angles, where ``arccos`` near 1 loses
    half of the significant digits.  One matrix is evaluated on Python floats
    (the per-step path; ``math.atan2`` and ``numpy.arctan2`` may differ in the
    last bit), a stack with numpy.
    """
    R = ck.rotation(R) if check else np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
        cos_phi = 0.5 * (r00 + r11 + r22 - 1.0)
        w = np.array([r21 - r12, r02 - r20, r10 - r01])  # vee(R - R^T) = 2 sin(Phi) axis
        return math.atan2(0.5 * math.sqrt(float(w.dot(w))), cos_phi)
    tr = np.trace(R, axis1=-2, axis2=-1)
    w = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    return ck.out(np.arctan2(0.5 * np.linalg.norm(w, axis=-1), 0.5 * (tr - 1.0)))


def whole_angle_from_trace(trace: Any) -> Any:
    """Whole angle from a trace, eq. 2.4-15 solved: ``Phi = arccos((tr - 1) / 2)`` [rad].

    *trace* must lie in [-1, 3] (the range of a rotation's trace, 1e-9 slack).
    """
    t = ck.arr(trace, "trace")
    if np.any(t < -1 - 1e-9) or np.any(t > 3 + 1e-9):
        raise ck.ConfigError(
            f"trace={t!r} is invalid; allowed: [-1, 3] (the trace of a rotation matrix)"
        )
    return ck.out(np.arccos(np.clip(0.5 * (t - 1.0), -1.0, 1.0)))


def whole_angle_from_axis_angles(phi: Any) -> Any:
    """Exact whole angle from the principal-direction-cosine angles, eq. 2.4-32.

    ``cos Phi = (cos phi_1 + cos phi_2 + cos phi_3 - 1) / 2`` where
    ``phi_i = arccos(r_i . d_i)`` (eq. 2.4-1) is the angle between corresponding
    axes of the two frames (eq. 2.4-31: ``tr R = sum cos phi_i``).

    Parameters
    ----------
    phi : (..., 3) array, rad, each in [0, pi].

    Notes
    -----
    Evaluated in the algebraically identical half-angle form of eq. 2.4-9,
    ``sin^2(Phi/2) = 1/2 sum sin^2(phi_i/2)``, for precision at small angles.
    Three angles for which the right-hand side exceeds 1 belong to no rotation
    and raise ``ValueError``.  Exact for orthonormal frames; see
    :func:`whole_angle_nonorthogonal` and ``docs/errata.md`` for skewed frames.
    """
    p = ck.interval(phi, "phi", 0.0, np.pi)
    if p.shape[-1:] != (3,):
        raise ck.ConfigError(f"phi has shape {p.shape}; allowed: (..., 3)")
    s2 = 0.5 * np.sum(np.sin(0.5 * p) ** 2, axis=-1)
    if np.any(s2 > 1.0 + 1e-12):
        raise ck.ConfigError(
            f"phi={p!r} is invalid; allowed: axis angles of a rotation "
            "(1/2 sum sin^2(phi_i/2) <= 1, eq. 2.4-9)"
        )
    return ck.out(2.0 * np.arcsin(np.sqrt(np.clip(s2, 0.0, 1.0))))


def whole_angle_from_axis_angles_small(phi: Any) -> Any:
    """Small-angle whole angle, eq. 2.4-10: ``Phi = sqrt(phi_1^2 + phi_2^2 + phi_3^2) / sqrt 2``.

    Agrees with the exact eq. 2.4-32 to 1 % for Phi up to 0.83 rad (47 deg), any axis;
    see ``tests/theory/test_rotations.py``.  *phi* (..., 3) rad, >= 0.
    """
    p = ck.nonneg(phi, "phi")
    if p.shape[-1:] != (3,):
        raise ck.ConfigError(f"phi has shape {p.shape}; allowed: (..., 3)")
    return ck.out(np.sqrt(0.5 * np.sum(p * p, axis=-1)))


def axis_angles(R: Any) -> Any:
    """Angles between corresponding axes, eq. 2.4-1: ``phi_i = arccos(R_ii)`` [rad], shape (..., 3).

    For ``R`` relating the d and r frames the diagonal terms are ``r_i . d_i``.
    """
    R = ck.rotation(R)
    d = np.diagonal(R, axis1=-2, axis2=-1)
    return ck.out(np.arccos(np.clip(d, -1.0, 1.0)))


def axis_angle_from_whole_angle(whole: Any, psi: Any) -> Any:
    """Angle phi_i between an axis and its rotated image, eq. 2.4-7 (exact).

    ``sin(phi_i / 2) = sin(psi_i) sin(Phi / 2)`` where ``psi_i`` is the angle
    between the rotation axis and the coordinate axis.  *whole* in [0, pi] rad,
    *psi* in [0, pi] rad; broadcast.  (Figure 2-8.)
    """
    P = ck.interval(whole, "whole", 0.0, np.pi)
    s = ck.interval(psi, "psi", 0.0, np.pi)
    return ck.out(2.0 * np.arcsin(np.clip(np.sin(s) * np.sin(0.5 * P), -1.0, 1.0)))


def axis_angle_from_whole_angle_small(whole: Any, psi: Any) -> Any:
    """Small-angle form of eq. 2.4-7, eq. 2.4-8: ``phi_i = sin(psi_i) Phi`` [rad]."""
    P = ck.nonneg(whole, "whole")
    s = ck.interval(psi, "psi", 0.0, np.pi)
    return ck.out(np.sin(s) * P)


def _rot(theta: Any, axis: int) -> Any:
    t = ck.arr(theta, "theta")
    c, s = np.cos(t), np.sin(t)
    z, o = np.zeros_like(t), np.ones_like(t)
    if axis == 0:  # L of eq. 2.4-16
        rows = [[o, z, z], [z, c, s], [z, -s, c]]
    elif axis == 1:  # M of eq. 2.4-16 (sign as printed)
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    else:  # N of eq. 2.4-16
        rows = [[c, s, z], [-s, c, z], [z, z, o]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def euler_L(theta1: Any) -> Any:
    """Frame rotation L(theta_1) about axis 1 of eq. 2.4-16 (..., 3, 3)."""
    return _rot(theta1, 0)


def euler_M(theta2: Any) -> Any:
    """Frame rotation M(theta_2) about axis 2 of eq. 2.4-16 (..., 3, 3)."""
    return _rot(theta2, 1)


def euler_N(theta3: Any) -> Any:
    """Frame rotation N(theta_3) about axis 3 of eq. 2.4-16 (..., 3, 3)."""
    return _rot(theta3, 2)


def euler_trace(theta1: Any, theta2: Any, theta3: Any, sense: str = "LMN") -> Any:
    """Trace of a three-axis Euler rotation for either cyclic sense, eqs. 2.4-22 / 2.4-23.

    ``sense="LMN"`` (also MNL, NLM, eq. 2.4-19):
    ``tr = c1 c2 + c2 c3 + c3 c1 - s1 s2 s3`` (eq. 2.4-22);
    ``sense="LNM"`` (also NML, MLN, eq. 2.4-20):
    ``tr = c1 c2 + c2 c3 + c3 c1 + s1 s2 s3`` (eq. 2.4-23).
    Angles in rad; exact for any magnitude.
    """
    sense = ck.choice(sense, "sense", ("LMN", "MNL", "NLM", "LNM", "NML", "MLN"))
    t1, t2, t3 = (ck.arr(t, n) for t, n in ((theta1, "theta1"), (theta2, "theta2"),
                                          (theta3, "theta3")))
    c1, c2, c3 = np.cos(t1), np.cos(t2), np.cos(t3)
    sss = np.sin(t1) * np.sin(t2) * np.sin(t3)
    sign = -1.0 if sense in ("LMN", "MNL", "NLM") else 1.0
    return ck.out(c1 * c2 + c2 * c3 + c3 * c1 + sign * sss)


def whole_angle_euler(theta1: Any, theta2: Any, theta3: Any, sense: str = "LMN") -> Any:
    """Exact whole angle of a three-axis Euler rotation, eqs. 2.4-22/2.4-23 with 2.4-15 [rad]."""
    return whole_angle_from_trace(euler_trace(theta1, theta2, theta3, sense))


def whole_angle_euler_small(theta1: Any, theta2: Any, theta3: Any) -> Any:
    """Small-angle whole angle of three-axis Euler angles, eq. 2.4-25 (also 2.4-26).

    ``Phi = sqrt(theta_1^2 + theta_2^2 + theta_3^2)``, independent of the order
    of rotation (third-order terms dropped, eq. 2.4-24).  Angles in rad.
    """
    t = [ck.arr(x, n) for x, n in ((theta1, "theta1"), (theta2, "theta2"), (theta3, "theta3"))]
    return ck.out(np.sqrt(t[0] ** 2 + t[1] ** 2 + t[2] ** 2))


def whole_angle_vertical_azimuth(theta_v: Any, theta_a: Any) -> Any:
    """Whole angle from a vertical error and an azimuth error, eq. 2.4-27.

    ``Phi = sqrt(2 theta_v^2 + theta_a^2)``: the thesis' convention is that a
    "vertical error theta_v" is present about *both* level axes.  Small angles, rad.
    """
    v = ck.arr(theta_v, "theta_v")
    a = ck.arr(theta_a, "theta_a")
    return ck.out(np.sqrt(2.0 * v * v + a * a))


def euler_trace_313(theta1: Any, theta2: Any, theta3: Any) -> Any:
    """Trace of the 3-1-3 sequence ``R = N(theta_1) L(theta_2) N(theta_3)``, eq. 2.4-29.

    ``tr = c1 c3 + c2 + c1 c2 c3 - s1 s3 c2 - s1 s3``; exact, rad.
    """
    t1, t2, t3 = (ck.arr(t, n) for t, n in ((theta1, "theta1"), (theta2, "theta2"),
                                          (theta3, "theta3")))
    c1, c2, c3 = np.cos(t1), np.cos(t2), np.cos(t3)
    s1, s3 = np.sin(t1), np.sin(t3)
    return ck.out(c1 * c3 + c2 + c1 * c2 * c3 - s1 * s3 * c2 - s1 * s3)


def whole_angle_313(theta1: Any, theta2: Any, theta3: Any) -> Any:
    """Exact whole angle of the 3-1-3 sequence, eq. 2.4-29 with 2.4-15 [rad]."""
    return whole_angle_from_trace(euler_trace_313(theta1, theta2, theta3))


def whole_angle_313_small(theta1: Any, theta2: Any, theta3: Any) -> Any:
    """Small-angle whole angle of the 3-1-3 sequence, eq. 2.4-30.

    ``Phi = sqrt(theta_1^2 + theta_2^2 + theta_3^2 + 2 theta_1 theta_3)``
    (the first and third rotations are about nearly the same axis and add).
    Returns NaN-free values: the radicand ``(theta_1+theta_3)^2 + theta_2^2`` is >= 0.
    """
    t1, t2, t3 = (ck.arr(t, n) for t, n in ((theta1, "theta1"), (theta2, "theta2"),
                                          (theta3, "theta3")))
    return ck.out(np.sqrt(t1 ** 2 + t2 ** 2 + t3 ** 2 + 2.0 * t1 * t3))


def nonorthogonal_rotation_matrix(basis: Any, rotated: Any) -> Any:
    """The matrix R* of eq. 2.4-33, ``n' = R* n``, for a skewed (non-orthogonal) frame.

    *basis* and *rotated* hold the frame's axis vectors as **rows** (3, 3)
    (``n_i`` and ``n'_i`` resolved in any common orthonormal frame).  Then
    ``R* = N' N^-1``; eq. 2.4-36 states ``tr R* = 1 + 2 cos Phi``.
    """
    N = ck.arr(basis, "basis")
    Np = ck.arr(rotated, "rotated")
    if N.shape[-2:] != (3, 3) or Np.shape != N.shape:
        raise ck.ConfigError(
            f"basis {N.shape} and rotated {Np.shape} are invalid; allowed: equal shapes (..., 3, 3)"
        )
    if np.any(np.abs(np.linalg.det(N)) < 1e-12):
        raise ck.ConfigError("basis is singular; allowed: three non-coplanar axes (eq. 2.4-35)")
    return np.linalg.solve(np.swapaxes(N, -1, -2), np.swapaxes(Np, -1, -2)).swapaxes(-1, -2)


def whole_angle_nonorthogonal(R_star: Any, B: Any | None = None) -> Any:
    """Whole angle between skewed frames, eq. 2.4-42: ``1 + 2 cos Phi = tr(R* B)`` [rad].

    ``R*`` carries the n-frame into the rotated n1'-frame (eq. 2.4-40) and
    ``B`` relates the two (eq. 2.4-39, ``n = B n1``); ``B = I`` (default) is the
    case of identical frames, eq. 2.4-36.

    Note that ``tr R*`` is the sum of the *contravariant* coefficients of
    ``n'_i`` along ``n_i``; it equals ``sum cos phi_i`` (eq. 2.4-37) only for an
    orthonormal frame.  ``docs/errata.md`` quantifies the difference.
    """
    Rs = ck.arr(R_star, "R_star")
    if Rs.shape[-2:] != (3, 3):
        raise ck.ConfigError(f"R_star has shape {Rs.shape}; allowed: (..., 3, 3)")
    P = Rs if B is None else Rs @ ck.arr(B, "B")
    return whole_angle_from_trace(np.trace(P, axis1=-2, axis2=-1))
