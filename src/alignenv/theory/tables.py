"""Tables 2-2 and 2-3 of Lipton (1967, §2.4.2.5) as one function.

``direction_error_ms`` returns the mean-square direction-indication error of a
"vector seeker" built from equal-quality sensors,
``E(alpha^2) = E(alpha_SA^2) [Table 2-2] + E(alpha_T^2) [Table 2-3]``
(eq. 2.4-49).  ``measurement_table`` tabulates every entry for printing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _checks as ck
from .sensitive_axis import METHODS, _check_entry, sensitive_axis_ms
from .vector_seeker import pair_direction_ms, triad_direction_ms

__all__ = ["transducer_ms", "direction_error_ms", "measurement_table", "ENTRIES"]

#: (method, n_sensors) pairs with an entry in Table 2-2.
ENTRIES = (("null", 1), ("null", 2), ("magnitude", 1), ("magnitude", 2), ("magnitude", 3),
           ("angle", 1), ("angle", 2))


def transducer_ms(method: str, n_sensors: int, *, sigma_bias: Any = 0.0, sigma_scale: Any = 0.0,
                  magnitude: Any = 1.0, psi: Any = None, alpha_t_ms: Any = None) -> Any:
    """Mean-square transducer contribution E(alpha_T^2), Table 2-3 [rad^2].

    * null, 1: ``(sigma_a0/V)^2`` (eq. 2.4-73, one angle);
    * null, 2: ``2 (sigma_a0/V)^2`` (eq. 2.4-78);
    * magnitude, 1: indeterminate (ValueError; eq. 2.4-56 is not a zero-mean error);
    * magnitude, 2: ``(sigma_a0/V)^2 + sigma_da1^2 (1 - cos^4 psi - sin^4 psi)`` (eq. 2.4-71);
    * magnitude, 3: ``2 (sigma_a0/V)^2 + sigma_da1^2 (1 - sum cos^4 psi_i)`` (eq. 2.4-66);
    * angle, 1: ``E alpha_t^2``; angle, 2: ``2 E alpha_t^2`` (orthogonal measurement planes).

    sigma_bias in the units of *magnitude* V; sigma_scale dimensionless;
    alpha_t_ms in rad^2; psi as in :func:`direction_error_ms`.
    """
    _check_entry(method, n_sensors)
    if method == "angle":
        if alpha_t_ms is None:
            raise ck.ConfigError(
                "alpha_t_ms=None is invalid for method='angle'; allowed: the mean-square "
                "transducer uncertainty of one angle-sensitive instrument [rad^2]"
            )
        return ck.out(float(n_sensors) * ck.nonneg(alpha_t_ms, "alpha_t_ms"))
    b = ck.nonneg(sigma_bias, "sigma_bias")
    s = ck.nonneg(sigma_scale, "sigma_scale")
    V = ck.positive(magnitude, "magnitude")
    if method == "null":
        return ck.out(float(n_sensors) * (b / V) ** 2)
    if n_sensors == 1:
        raise ck.ConfigError(
            "method='magnitude' with n_sensors=1 is marked 'Indeterminate' in Table 2-3; "
            "allowed: 2 or 3 magnitude sensors (or see vector_seeker.single_magnitude_angle)"
        )
    if psi is None:
        if np.all(s == 0):
            psi = 0.0 if n_sensors == 2 else np.array([0.0, np.pi / 2, np.pi / 2])
        else:
            raise ck.ConfigError(
                f"psi=None is invalid for {n_sensors} magnitude sensors with sigma_scale > 0; "
                "allowed: the in-plane angle (2 sensors) or the (3,) angles to each axis [rad]"
            )
    if n_sensors == 2:
        return pair_direction_ms(b, s, V, psi)
    return triad_direction_ms(b, s, V, psi)


def direction_error_ms(method: str, n_sensors: int, *, sigma_bias: Any, sigma_scale: Any,
                       magnitude: Any, alpha_sa_ms: Any = 0.0, psi: Any = None,
                       alpha_t_ms: Any = None, sensitive_axis_model: str = "thesis") -> Any:
    """Mean-square total direction error ``E(alpha^2)`` = Table 2-2 + Table 2-3, eq. 2.4-49 [rad^2].

    Parameters
    ----------
    method : "null" (null-seeking magnitude-sensitive instruments), "magnitude"
        (magnitude measurement) or "angle" (angle-sensitive instruments).
    n_sensors : 1, 2 or 3 as the tables allow.  Entries the tables leave empty
        (null 3, angle 3) or mark indeterminate (magnitude 1 in Table 2-3) raise
        ``ValueError``.
    sigma_bias : standard deviation of each instrument's bias a0, in the units
        of *magnitude* (for "angle" it is not used).
    sigma_scale : standard deviation of each scale-factor error Delta a1 (dimensionless).
    magnitude : |V| > 0, the magnitude of the measured vector (for 2 magnitude
        sensors, of its projection onto their plane).
    alpha_sa_ms : E(alpha_sa^2) of one instrument's sensitive-axis uncertainty [rad^2].
    psi : 3 sensors: the (..., 3) angles between the vector and each sensitive
        axis (sum cos^2 = 1); 2 sensors: the in-plane angle psi of Fig. 2-21
        [rad].  Needed for magnitude measurements when ``sigma_scale > 0`` or
        with ``sensitive_axis_model="cones"``.
    alpha_t_ms : E(alpha_t^2) of one angle-sensitive instrument [rad^2] (method "angle").
    sensitive_axis_model : "thesis" (default, Table 2-2 as published) or
        "cones" (the value the thesis' per-instrument cone model gives; see
        :mod:`alignenv.theory.sensitive_axis` and ``docs/errata.md``).

    Assumptions: equal-quality, independent instruments with zero-mean
    coefficients (eq. 2.4-63); orthogonal sensitive axes; small angles
    (fourth-order terms dropped).  Worked example (§2.4.2.5): alpha_sa = 0.1 mrad,
    sigma_a0 = 5e-5 g, sigma_da1 = 1e-4 give 0.158 mrad rms for null seeking and
    0.141 to 0.163 mrad for a triad.
    """
    ck.choice(method, "method", METHODS)
    sa = sensitive_axis_ms(method, n_sensors, alpha_sa_ms, psi, model=sensitive_axis_model)
    t = transducer_ms(method, n_sensors, sigma_bias=sigma_bias, sigma_scale=sigma_scale,
                      magnitude=magnitude, psi=psi, alpha_t_ms=alpha_t_ms)
    return ck.out(np.asarray(sa) + np.asarray(t))


def measurement_table(*, sigma_bias: float, sigma_scale: float, magnitude: float,
                      alpha_sa_ms: float, alpha_t_ms: float, psi2: float = np.pi / 4,
                      psi3: Any = None) -> list[dict[str, Any]]:
    """Every entry of Tables 2-2 and 2-3 for one set of sensor parameters.

    Returns one dict per (method, n_sensors) with keys ``method``, ``n``,
    ``sa_thesis``, ``sa_cones``, ``t`` (rad^2; ``None`` where Table 2-3 is
    indeterminate), ``total_thesis`` and ``total_cones`` (rad^2 or None).
    psi2 is the in-plane angle for the pair, psi3 the triad angles (default:
    the vector at the triad's centre, the worst orientation).
    """
    if psi3 is None:
        psi3 = np.full(3, np.arccos(1.0 / np.sqrt(3.0)))
    rows = []
    for method, n in ENTRIES:
        psi = psi2 if n == 2 else psi3 if n == 3 else None
        sa_t = sensitive_axis_ms(method, n, alpha_sa_ms, psi, model="thesis")
        sa_c = sensitive_axis_ms(method, n, alpha_sa_ms, psi, model="cones")
        try:
            t = transducer_ms(method, n, sigma_bias=sigma_bias, sigma_scale=sigma_scale,
                              magnitude=magnitude, psi=psi, alpha_t_ms=alpha_t_ms)
        except ValueError:
            t = None
        rows.append({
            "method": method, "n": n, "sa_thesis": sa_t, "sa_cones": sa_c, "t": t,
            "total_thesis": None if t is None else sa_t + t,
            "total_cones": None if t is None else sa_c + t,
        })
    return rows
