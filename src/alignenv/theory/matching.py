"""Transfer techniques (Lipton 1967, §3.6 to §3.8): vector matching, gimbal-angle matching,
optical comparison.

A pre-aligned *master* and a *slave* measure a common vector (vector matching),
compare attitude read-outs across a flexible base (gimbal-angle matching), or
share a light beam (optical).  Angles in rad, mean squares in rad^2.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _checks as ck
from .rotations import whole_angle
from .vector_seeker import appendix_b_mean, appendix_b_ms

__all__ = [
    "vector_match_differences",
    "vector_match_angle_linear",
    "vector_match_angle",
    "vector_match_max_error",
    "vector_match_ms",
    "vector_match_mean",
    "vector_match_angle_cones",
    "quality_factor",
    "vector_match_ms_q",
    "vector_match_rms_ratio",
    "gimbal_match_transform",
    "gimbal_match_trace",
    "gimbal_match_whole_angle",
    "optical_whole_angle",
    "optical_whole_angle_ms",
]


def vector_match_differences(magnitude: Any, psi: Any, phi: Any) -> Any:
    """Component differences of the azimuth vector match, eqs. 3.6-1a / 3.6-1b.

    ``dV_x = V [cos psi - cos(psi + phi)]``, ``dV_y = V [sin psi - sin(psi + phi)]``
    for two levelled platforms misaligned by phi in azimuth, psi the angle of
    the horizontal vector V from the master's x axis (Figure 3-7).  Returns
    ``(dV_x, dV_y)`` in the units of V.
    """
    V = ck.nonneg(magnitude, "magnitude")
    p, f = ck.arr(psi, "psi"), ck.arr(phi, "phi")
    return ck.out(V * (np.cos(p) - np.cos(p + f))), ck.out(V * (np.sin(p) - np.sin(p + f)))


def vector_match_angle_linear(delta: Any, master_component: Any) -> Any:
    """First-order azimuth misalignment from one channel, eqs. 3.6-2a / 3.6-2b [rad].

    ``phi = dV_x / V_y1`` (x channel) or ``phi = dV_y / V_x1`` (y channel, with
    the sign convention of 3.6-1b the y form reads ``-dV_y / V_x1``; pass the
    signed master component accordingly).  The thesis' ``phi ~ dV_x / V_y1``.
    """
    d = ck.arr(delta, "delta")
    m = ck.arr(master_component, "master_component")
    if np.any(m == 0):
        raise ck.ConfigError("master_component=0 is invalid: that channel sees no lever "
                             "on phi (eq. 3.6-2); allowed: non-zero")
    return ck.out(d / m)


def vector_match_angle(v_master: Any, v_slave: Any) -> Any:
    """Exact azimuth misalignment from the measured components, eq. 3.6-4 [rad].

    ``phi = atan(V_y2 / V_x2) - atan(V_y1 / V_x1)``, evaluated with ``atan2``
    and wrapped to (-pi, pi].  v_master, v_slave: (..., 2) horizontal components
    (x, y) in each platform's axes.
    """
    m, s = ck.arr(v_master, "v_master"), ck.arr(v_slave, "v_slave")
    if m.shape[-1:] != (2,) or s.shape[-1:] != (2,):
        raise ck.ConfigError("v_master and v_slave must have shape (..., 2) (x, y components)")
    d = np.arctan2(s[..., 1], s[..., 0]) - np.arctan2(m[..., 1], m[..., 0])
    return ck.out(np.angle(np.exp(1j * d)))


def vector_match_max_error(delta_v: Any, magnitude: Any) -> Any:
    """Worst-case azimuth error with the better channel chosen, eq. 3.6-3 [rad].

    ``phi_max = sqrt 2 dV / V`` (at psi = 45 deg, equal irreducible minima dV
    in both channels).
    """
    return ck.out(np.sqrt(2.0) * ck.nonneg(delta_v, "delta_v") / ck.positive(magnitude,
                                                                            "magnitude"))


def vector_match_angle_cones(alpha_m: Any, alpha_s: Any, eta: Any) -> Any:
    """Misalignment between master and slave indications of the match vector, eq. 3.6-5 [rad].

    ``Phi^2 = alpha_m^2 + alpha_s^2 - 2 alpha_m alpha_s cos eta`` (Figure 3-9b).
    """
    a, b = ck.nonneg(alpha_m, "alpha_m"), ck.nonneg(alpha_s, "alpha_s")
    e = ck.arr(eta, "eta")
    return ck.out(np.sqrt(np.clip(a * a + b * b - 2 * a * b * np.cos(e), 0.0, None)))


def vector_match_mean(alpha_m: Any, alpha_s: Any) -> Any:
    """Mean vector-match misalignment for fixed cone angles, eqs. 3.6-6 and 3.6-8 [rad].

    ``(2/pi)(alpha_m + alpha_s) E(k^2)``, ``k^2 = 4 alpha_m alpha_s / (alpha_m + alpha_s)^2``;
    E is the complete elliptic integral of the second kind in the parameter
    convention (scipy ``ellipe(k^2)``).  Master and slave azimuths independent, uniform.
    """
    return appendix_b_mean(ck.nonneg(alpha_m, "alpha_m"), ck.nonneg(alpha_s, "alpha_s"))


def vector_match_ms(alpha_m_ms: Any, alpha_s_ms: Any) -> Any:
    """Mean-square vector-match misalignment, eq. 3.6-7 [rad^2].

    ``E Phi^2 = E alpha_m^2 + E alpha_s^2``.  Inputs are the mean-square
    direction errors of master and slave (eq. 2.4-49).
    Covers the two degrees of freedom normal to the match vector; rotation
    about the vector needs a second match (§2.4.3).
    """
    return appendix_b_ms(alpha_m_ms, alpha_s_ms)


def quality_factor(alpha_m_ms: Any, alpha_s_ms: Any) -> Any:
    """Relative quality factor q, eq. 3.6-9: ``q = sqrt(E alpha_s^2 / E alpha_m^2)``."""
    m = ck.positive(alpha_m_ms, "alpha_m_ms")
    return ck.out(np.sqrt(ck.nonneg(alpha_s_ms, "alpha_s_ms") / m))


def vector_match_ms_q(q: Any, alpha_m_ms: Any) -> Any:
    """Mean-square misalignment from q and the master's capability, eq. 3.6-10a [rad^2].

    ``E Phi^2 = (q^2 + 1) E alpha_m^2``, q >= 1.
    """
    q = ck.interval(q, "q", 1.0, np.inf, unit="")
    return ck.out((q * q + 1.0) * ck.nonneg(alpha_m_ms, "alpha_m_ms"))


def vector_match_rms_ratio(q: Any) -> Any:
    """RMS Phi / RMS alpha_m, eq. 3.6-10b: ``sqrt(q^2 + 1)`` (q >= 1)."""
    q = ck.interval(q, "q", 1.0, np.inf, unit="")
    return ck.out(np.sqrt(q * q + 1.0))


def gimbal_match_transform(T1: Any, T2: Any, T3: Any) -> Any:
    """Transformation between the two stable members, eq. 3.7-11 [(..., 3, 3)].

    ``T_{1-2} = T1^-1 T3 T1 + T1^-1 T3 (eps2 - eps1)`` with the matched condition
    ``T2 = T1 + (eps2 - eps1)`` (eq. 3.7-10), i.e. ``T_{1-2} = T1^-1 T3 T2``.
    T1, T2: the master's and slave's actual attitude transformations (stable
    member to base); T3: base flexure and installation (slave base to master
    base).  All proper rotations.
    """
    T1 = ck.rotation(T1, "T1")
    T2 = ck.rotation(T2, "T2")
    T3 = ck.rotation(T3, "T3")
    T1i = np.swapaxes(T1, -1, -2)
    return T1i @ T3 @ T1 + T1i @ T3 @ (T2 - T1)


def gimbal_match_trace(T1: Any, T2: Any, T3: Any) -> Any:
    """Trace of T_{1-2} term by term, eqs. 3.7-12 and 3.7-13: ``tr T3 + tr T1^-1 T3 (eps2 - eps1)``.

    ``tr T1^-1 T3 T1 = tr T3`` (eq. 3.7-12, similarity): with perfect attitude
    systems (T2 = T1) the misalignment depends on the base alone, whatever the
    gimbal angles; eps2 - eps1 = T2 - T1 (eq. 3.7-10).
    """
    T1 = ck.rotation(T1, "T1")
    T2 = ck.rotation(T2, "T2")
    T3 = ck.rotation(T3, "T3")
    T1i = np.swapaxes(T1, -1, -2)
    return ck.out(np.trace(T3, axis1=-2, axis2=-1)
                  + np.trace(T1i @ T3 @ (T2 - T1), axis1=-2, axis2=-1))


def gimbal_match_whole_angle(T1: Any, T2: Any, T3: Any) -> Any:
    """Whole-angle misalignment of gimbal-angle matching, eq. 3.7-13 [rad].

    ``cos Phi = 1/2 [tr T3 + tr T1^-1 T3 (eps2 - eps1) - 1]`` (the trace of
    :func:`gimbal_match_trace`); computed with the precise atan2 form of
    eq. 2.4-15 on ``T1^-1 T3 T2``, which has that trace.
    """
    T1 = ck.rotation(T1, "T1")
    T2 = ck.rotation(T2, "T2")
    T3 = ck.rotation(T3, "T3")
    return whole_angle(np.swapaxes(T1, -1, -2) @ T3 @ T2)


def optical_whole_angle(per_axis: Any) -> Any:
    """Whole angle from optical per-axis alignment errors (§3.8 via eq. 2.4-26) [rad].

    ``Phi = sqrt(C_x^2 + C_y^2 + C_z^2)`` for small per-axis correction angles
    (..., 3); an autocollimator link quoted "per axis" converts this way.
    """
    c = ck.arr(per_axis, "per_axis")
    if c.shape[-1:] != (3,):
        raise ck.ConfigError(f"per_axis has shape {c.shape}; allowed: (..., 3)")
    return ck.out(np.linalg.norm(c, axis=-1))


def optical_whole_angle_ms(per_axis_ms: Any) -> Any:
    """Mean-square whole angle from per-axis mean squares: ``E Phi^2 = sum E C_i^2`` [rad^2].

    *per_axis_ms*: scalar (the same on each of the 3 axes) or (..., 3).
    """
    c = ck.nonneg(per_axis_ms, "per_axis_ms")
    if c.ndim == 0 or c.shape[-1:] != (3,):
        return ck.out(3.0 * c)
    return ck.out(np.sum(c, axis=-1))
