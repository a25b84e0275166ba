"""Direct-measurement techniques (Lipton 1967, Chapter III, §3.2 to §3.5).

Vertical indication (§3.2), gyrocompassing (§3.3), star tracking (§3.4) and
fix-monitored azimuth (§3.5).  Each technique has a sensor-limited error alpha
(Tables 2-2/2-3) and a base-motion error beta; gamma^2 = alpha^2 + beta^2
(eq. 2.4-99).  SI units: m, s, rad, m/s, m/s^2, rad/s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _checks as ck
from .constants import EARTH_RADIUS, EARTH_RATE, G0
from .tables import direction_error_ms
from .vector_seeker import appendix_b_mean, appendix_b_ms

__all__ = [
    "vertical_deflection",
    "vertical_deflection_horizontal",
    "coriolis_deflection_per_speed",
    "path_radius_deflection",
    "vertical_alpha_ms",
    "gyrocompass_beta",
    "gyrocompass_beta_exact",
    "gyrocompass_beta_compensated",
    "gyrocompass_beta_ms",
    "gyrocompass_alpha_ms",
    "gyrocompass_alpha_ms_enu",
    "one_gyro_alpha_t_ms",
    "one_gyro_azimuth_ms",
    "star_tracking_beta",
    "star_tracking_gamma_ms",
    "star_tracking_gamma_mean",
    "fma_lateral_error",
    "fma_step",
    "fma_sequence",
    "fma_residual",
    "fma_bias_floor",
    "fma_drift_lateral_error",
    "fma_lateral_error_total",
    "fma_model_valid",
    "runway_azimuth_error",
]


# --------------------------------------------------------------------------- 3.2 vertical
def vertical_deflection(f: Any, g: Any) -> Any:
    """Angle beta between the specific force f and gravity g, eq. 3.2-1 [rad].

    The thesis writes ``beta = |g x f| / (|g| |f|)`` for small angles; this
    returns the exact angle ``atan2(|g x f|, g . f)`` (equal to first order).
    f, g: (..., 3) non-zero vectors in any common frame and units.
    """
    f = ck.vec3(f, "f")
    g = ck.vec3(g, "g")
    return ck.out(np.arctan2(np.linalg.norm(np.cross(g, f), axis=-1), np.sum(g * f, axis=-1)))


def vertical_deflection_horizontal(a_h: Any, g: Any = G0) -> Any:
    """Deflection of the apparent vertical by a horizontal acceleration, eq. 3.2-1 with |f| ~ |g|.

    ``beta = a_h / g`` [rad] ("1 minute of arc for each 290 micro-g").
    ``a_h`` and g in m/s^2.
    """
    return ck.out(ck.arr(a_h, "a_h") / ck.positive(g, "g"))


def coriolis_deflection_per_speed(latitude: Any, *, earth_rate: float = EARTH_RATE,
                                  g: float = G0) -> Any:
    """Vertical deflection per unit speed by the Coriolis term of eq. 3.2-4 [rad per m/s].

    ``|2 omega_ie x v|_horizontal / g = 2 Omega sin(lat) / g`` for horizontal
    velocity v ("2.29e-2 sin(lat) minutes of arc per mile per hour").
    """
    lat = ck.interval(latitude, "latitude", -np.pi / 2, np.pi / 2)
    return ck.out(2.0 * ck.positive(earth_rate, "earth_rate") * np.sin(lat)
                  / ck.positive(g, "g"))


def path_radius_deflection(speed: Any, radius: Any, *, g: float = G0) -> Any:
    """Vertical deflection by the centripetal acceleration of a curved path (Figure 3-3) [rad].

    ``beta = atan(V^2 / (r g))`` (the p_E^2 R_EC term of eq. 3.2-4 at constant
    speed V on a path of radius of curvature r; exact angle between g and f).
    """
    V = ck.nonneg(speed, "speed")
    r = ck.positive(radius, "radius")
    return ck.out(np.arctan(V * V / (r * ck.positive(g, "g"))))


def vertical_alpha_ms(n_sensors: int, *, alpha_sa_ms: Any, sigma_bias: Any,
                      sigma_scale: Any = 0.0, psi: Any = None, g: float = G0,
                      sensitive_axis_model: str = "thesis") -> Any:
    """Sensor-limited mean-square vertical error, eqs. 3.2-5 (2 sensors) and 3.2-6 (3) [rad^2].

    Two nulling accelerometers: ``2 E alpha_sa^2 + 2 (sigma_a0/g)^2`` (the printed
    3.2-5, ``[2 alpha_sa^2 + (sigma_a0/g)]^2``, is a typesetting slip; the
    tables it cites give this sum).  Three accelerometers (magnitude triad):
    ``3/2 E alpha_sa^2 + 2 (sigma_a0/g)^2 + sigma_da1^2 (1 - sum cos^4 psi_i)``.
    sigma_bias in m/s^2 (|f| ~ |g|).
    """
    if n_sensors == 2:
        return direction_error_ms("null", 2, sigma_bias=sigma_bias, sigma_scale=sigma_scale,
                                  magnitude=g, alpha_sa_ms=alpha_sa_ms,
                                  sensitive_axis_model=sensitive_axis_model)
    if n_sensors == 3:
        return direction_error_ms("magnitude", 3, sigma_bias=sigma_bias,
                                  sigma_scale=sigma_scale, magnitude=g, alpha_sa_ms=alpha_sa_ms,
                                  psi=psi, sensitive_axis_model=sensitive_axis_model)
    raise ck.ConfigError(f"n_sensors={n_sensors!r} is invalid; allowed: 2 or 3 accelerometers")


# --------------------------------------------------------------------------- 3.3 gyrocompassing
def gyrocompass_beta(v_north: Any, speed: Any, *, radius: float = EARTH_RADIUS,
                     earth_rate: float = EARTH_RATE) -> Any:
    """Deflection of the sensed angular velocity from the polar axis, eq. 3.3-3 [rad].

    ``sin beta = V_N / (R sqrt(Omega^2 + V^2 / R^2))`` for horizontal motion at
    ground speed V with northerly component V_N (m/s), R the distance from the
    Earth's centre (m), Omega the Earth rate (rad/s); omega_CD filtered out.
    Exact for due-north motion; see :func:`gyrocompass_beta_exact` otherwise.
    """
    vn = ck.arr(v_north, "v_north")
    V = ck.nonneg(speed, "speed")
    if np.any(np.abs(vn) > V * (1 + 1e-12)):
        raise ck.ConfigError(f"|v_north|={np.abs(vn)!r} exceeds speed={V!r}; allowed: |v_N| <= V")
    R = ck.positive(radius, "radius")
    W = ck.positive(earth_rate, "earth_rate")
    return ck.out(np.arcsin(np.clip(vn / (R * np.sqrt(W * W + (V / R) ** 2)), -1, 1)))


def gyrocompass_beta_exact(v_north: Any, v_east: Any, latitude: Any, *,
                           radius: float = EARTH_RADIUS, earth_rate: float = EARTH_RATE) -> Any:
    """Exact eq. 3.3-2 for horizontal motion: angle between omega_IE and omega_IE + omega_EC [rad].

    In NED, ``omega_IE = Omega (cos lat, 0, -sin lat)`` and the horizontal
    transport rate of a vehicle at ``(V_N, V_E)`` is ``(V_E, -V_N, 0) / R``.
    Equals eq. 3.3-3 exactly when ``V_E = 0``; the east component adds
    ``V_E sin lat`` to the numerator and ``2 Omega V_E cos lat / R`` to the
    denominator that 3.3-3 drops.
    """
    vn, ve = ck.arr(v_north, "v_north"), ck.arr(v_east, "v_east")
    lat = ck.interval(latitude, "latitude", -np.pi / 2, np.pi / 2)
    R = ck.positive(radius, "radius")
    W = ck.positive(earth_rate, "earth_rate")
    vn, ve, lat = np.broadcast_arrays(vn, ve, lat)
    w_ie = np.stack([W * np.cos(lat), np.zeros_like(lat), -W * np.sin(lat)], axis=-1)
    w_ec = np.stack([ve / R, -vn / R, np.zeros_like(lat)], axis=-1)
    w_id = w_ie + w_ec
    return ck.out(np.arctan2(np.linalg.norm(np.cross(w_ie, w_id), axis=-1),
                             np.sum(w_ie * w_id, axis=-1)))


def gyrocompass_beta_compensated(a0: Any, delta_a1: Any, v_north: Any, speed: Any, *,
                                 radius: float = EARTH_RADIUS,
                                 earth_rate: float = EARTH_RATE) -> Any:
    """Residual beta after velocity compensation (bias a0, scale error Delta a1), eq. 3.3-4 [rad].

    ``beta = (a0 + Delta a1 V_N) / (R sqrt(Omega^2 + (a0 + Delta a1 V)^2 / R^2))``;
    a0 in m/s, Delta a1 dimensionless.
    """
    a0, d1 = ck.arr(a0, "a0"), ck.arr(delta_a1, "delta_a1")
    vn, V = ck.arr(v_north, "v_north"), ck.nonneg(speed, "speed")
    R, W = ck.positive(radius, "radius"), ck.positive(earth_rate, "earth_rate")
    return ck.out((a0 + d1 * vn) / (R * np.sqrt(W * W + ((a0 + d1 * V) / R) ** 2)))


def gyrocompass_beta_ms(sigma_v_bias: Any, sigma_v_scale: Any, v_north: Any, *,
                        radius: float = EARTH_RADIUS, earth_rate: float = EARTH_RATE) -> Any:
    """Mean-square residual beta with a velocity reference, eq. 3.3-5 [rad^2].

    ``E beta^2 = (sigma_a0^2 + sigma_da1^2 V_N^2) / (R^2 Omega^2)`` with
    sigma_v_bias the reference's velocity-bias sigma (m/s), sigma_v_scale its
    scale-factor sigma (dimensionless; about 1e-3 for Doppler radar), V_N the
    northerly speed (m/s).  Zero-mean errors; second-order terms dropped.
    """
    b = ck.nonneg(sigma_v_bias, "sigma_v_bias")
    s = ck.nonneg(sigma_v_scale, "sigma_v_scale")
    vn = ck.arr(v_north, "v_north")
    R, W = ck.positive(radius, "radius"), ck.positive(earth_rate, "earth_rate")
    return ck.out((b * b + s * s * vn * vn) / (R * W) ** 2)


def gyrocompass_alpha_ms(n_sensors: int, *, alpha_sa_ms: Any, sigma_bias: Any,
                         sigma_scale: Any = 0.0, psi: Any = None,
                         earth_rate: float = EARTH_RATE,
                         sensitive_axis_model: str = "thesis") -> Any:
    """Sensor-limited mean-square error locating omega_IE, eqs. 3.3-6 (2 gyros), 3.3-7 (3) [rad^2].

    Two nulling gyros: ``2 [E alpha_sa^2 + (sigma_a0/Omega)^2]``; three gyros:
    ``3/2 E alpha_sa^2 + 2 (sigma_a0/Omega)^2 + sigma_da1^2 (1 - sum cos^4 psi_i)``.
    sigma_bias is the gyro drift sigma in rad/s (|omega_ID| ~ Omega).
    """
    if n_sensors == 2:
        return direction_error_ms("null", 2, sigma_bias=sigma_bias, sigma_scale=sigma_scale,
                                  magnitude=earth_rate, alpha_sa_ms=alpha_sa_ms,
                                  sensitive_axis_model=sensitive_axis_model)
    if n_sensors == 3:
        return direction_error_ms("magnitude", 3, sigma_bias=sigma_bias,
                                  sigma_scale=sigma_scale, magnitude=earth_rate,
                                  alpha_sa_ms=alpha_sa_ms, psi=psi,
                                  sensitive_axis_model=sensitive_axis_model)
    raise ck.ConfigError(f"n_sensors={n_sensors!r} is invalid; allowed: 2 or 3 gyros")


def gyrocompass_alpha_ms_enu(latitude: Any, *, alpha_sa_ms: Any, sigma_bias: Any,
                             sigma_scale: Any, earth_rate: float = EARTH_RATE,
                             sensitive_axis_model: str = "thesis") -> Any:
    """Three gyros east, north and vertical, eq. 3.3-8 [rad^2].

    ``3/2 E alpha_sa^2 + 2 (sigma_a0/Omega)^2 + sigma_da1^2 (1 - cos^4 lat - sin^4 lat)``.
    """
    lat = ck.interval(latitude, "latitude", -np.pi / 2, np.pi / 2)
    # direction cosines of omega_IE on (east, north, up): (0, cos lat, sin lat)
    psi = np.stack([np.full(lat.shape, np.pi / 2), np.arccos(np.cos(lat)),
                    np.arccos(np.sin(lat))], axis=-1)
    return gyrocompass_alpha_ms(3, alpha_sa_ms=alpha_sa_ms, sigma_bias=sigma_bias,
                                sigma_scale=sigma_scale, psi=psi, earth_rate=earth_rate,
                                sensitive_axis_model=sensitive_axis_model)


def one_gyro_alpha_t_ms(sigma_bias: Any, latitude: Any, theta_vn_ms: Any = 0.0, *,
                        earth_rate: float = EARTH_RATE) -> Any:
    """Transducer error of one gyro nulling the horizontal earth rate, eqs. 3.3-9 / 3.3-10 [rad^2].

    ``(sigma_a0 / (Omega cos lat))^2 + E theta_Vn^2 tan^2 lat``: a vertical error
    theta_Vn about the north-south axis makes the gyro see ``theta_Vn Omega sin lat``.
    sigma_bias in rad/s, theta_vn_ms in rad^2.
    """
    b = ck.nonneg(sigma_bias, "sigma_bias")
    lat = ck.interval(latitude, "latitude", -np.pi / 2, np.pi / 2, open_lo=True, open_hi=True)
    v = ck.nonneg(theta_vn_ms, "theta_vn_ms")
    W = ck.positive(earth_rate, "earth_rate")
    return ck.out((b / (W * np.cos(lat))) ** 2 + v * np.tan(lat) ** 2)


def one_gyro_azimuth_ms(alpha_sa_ms: Any, alpha_t_ms: Any, beta_ms: Any, *,
                        latitude: Any = None, sensitive_axis_model: str = "thesis") -> Any:
    """Total mean-square azimuth error of the one-gyro gyrocompass, eq. 3.3-11 [rad^2].

    ``E theta_a^2 = E alpha_sa^2 + E alpha_T^2 + E beta^2`` (3.3-10 and 3.3-5).

    ``sensitive_axis_model="cones"`` (needs *latitude*): with the gyro's input
    axis on a cone of half-angle alpha_sa about its nominal (east) direction at a
    uniform azimuth, the horizontal component of the displacement turns the
    null directly and the vertical one tilts the axis into the vertical earth
    rate (like theta_Vn in 3.3-10), so the sensitive-axis term is
    ``E alpha_sa^2 / 2 * (1 + tan^2 lat)`` instead of ``E alpha_sa^2``.
    """
    sa = ck.nonneg(alpha_sa_ms, "alpha_sa_ms")
    model = ck.choice(sensitive_axis_model, "sensitive_axis_model", ("thesis", "cones"))
    if model == "cones":
        if latitude is None:
            raise ck.ConfigError("latitude=None is invalid for sensitive_axis_model='cones'; "
                                 "allowed: a latitude in (-pi/2, pi/2) rad")
        lat = ck.interval(latitude, "latitude", -np.pi / 2, np.pi / 2, open_lo=True,
                          open_hi=True)
        sa = 0.5 * sa * (1.0 + np.tan(lat) ** 2)
    return ck.out(sa + ck.nonneg(alpha_t_ms, "alpha_t_ms") + ck.nonneg(beta_ms, "beta_ms"))


# --------------------------------------------------------------------------- 3.4 star tracking
def star_tracking_beta(C_tracker_platform: Any, los: Any) -> Any:
    """Transfer error beta of a separately mounted star tracker (§3.4.1) [rad].

    The whole-angle rotation between the platform and the tracker's case has a
    component along the line of sight, which is of no consequence, and a
    perpendicular component, which is beta.  Returned exactly as the angle
    between ``los`` and ``C los`` (equal to ``|phi x los|`` to first order).
    """
    C = ck.rotation(C_tracker_platform, "C_tracker_platform")
    u = ck.vec3(los, "los")
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    w = np.einsum("...ij,...j->...i", C, u)
    return ck.out(np.arctan2(np.linalg.norm(np.cross(u, w), axis=-1), np.sum(u * w, axis=-1)))


def star_tracking_gamma_ms(alpha_ms: Any, beta_ms: Any) -> Any:
    """Mean-square star line-of-sight error gamma (Figure 3-5, eq. 2.4-99) [rad^2].

    alpha is the tracker's "tracking accuracy" (§3.4.2), beta the transfer error.
    """
    return appendix_b_ms(alpha_ms, beta_ms)


def star_tracking_gamma_mean(alpha: Any, beta: Any) -> Any:
    """Mean gamma for fixed alpha and beta, eq. 2.4-98 [rad]."""
    return appendix_b_mean(alpha, beta)


# --------------------------------------------------------------------------- 3.5 FMA
def fma_lateral_error(range_: Any, azimuth_error: Any) -> Any:
    """Lateral position error after navigating a range with a fixed azimuth error, eq. 3.5-1 [m].

    ``delta L = R theta_a``; R in m, theta_a in rad.
    """
    return ck.out(ck.nonneg(range_, "range_") * ck.arr(azimuth_error, "azimuth_error"))


def fma_step(previous_error: Any, bias: Any, scale_error: Any, leg_range: Any) -> Any:
    """One FMA checkpoint update, eqs. 3.5-2 and 3.5-3 [rad].

    ``(d theta)_i = (a0 + Delta a1 delta L_i) / R_{i-1,i}`` with
    ``delta L_i = R_{i-1,i} (d theta)_{i-1}``; a0 (m) and Delta a1 are the
    bias and proportional errors of the lateral-error measurement.
    """
    p = ck.arr(previous_error, "previous_error")
    a0, d1 = ck.arr(bias, "bias"), ck.arr(scale_error, "scale_error")
    R = ck.positive(leg_range, "leg_range")
    return ck.out((a0 + d1 * R * p) / R)


def fma_sequence(initial_azimuth_error: float, leg_ranges: Any, *, bias: Any = 0.0,
                 scale_error: Any = 0.0) -> Any:
    """Azimuth uncertainty after each checkpoint by iterating eqs. 3.5-2 / 3.5-3 (rad, one per leg).

    *bias* and *scale_error* may be scalars or one value per leg.  With zero
    bias this is the recursion 3.5-5; its closed form is :func:`fma_residual`.
    """
    legs = ck.positive(leg_ranges, "leg_ranges").reshape(-1)
    a0 = np.broadcast_to(ck.arr(bias, "bias"), legs.shape)
    d1 = np.broadcast_to(ck.arr(scale_error, "scale_error"), legs.shape)
    err = float(ck.arr(initial_azimuth_error, "initial_azimuth_error"))
    out = []
    for R, b, s in zip(legs, a0, d1, strict=True):
        err = float(fma_step(err, b, s, R))
        out.append(err)
    return np.asarray(out)


def fma_residual(initial_azimuth_error: Any, scale_error: Any, n_checkpoints: Any) -> Any:
    """Azimuth error left after n checkpoints (n - 1 estimates), eq. 3.5-6 [rad].

    ``(d theta_a)_n = (Delta a1)^(n-1) (theta_a)_1``, valid while the
    proportional error dominates the bias (eq. 3.5-4); see :func:`fma_bias_floor`.
    scale_error is the fractional lateral-measurement error (|Delta a1| < 1 for
    convergence); n_checkpoints >= 1 (integer).
    """
    th = ck.arr(initial_azimuth_error, "initial_azimuth_error")
    s = ck.arr(scale_error, "scale_error")
    n = ck.arr(n_checkpoints, "n_checkpoints")
    if np.any(n < 1) or np.any(n != np.round(n)):
        raise ck.ConfigError(f"n_checkpoints={n!r} is invalid; allowed: integers >= 1")
    return ck.out(s ** (n - 1) * th)


def fma_bias_floor(bias: Any, leg_range: Any) -> Any:
    """Lower limit of FMA azimuth correction, eq. 3.5-7: ``a0 / R_{i-1,i}`` [rad].

    bias: the lateral-measurement bias a0 (m, >= 0); leg_range: the range of the
    last inter-checkpoint leg (m, > 0).
    """
    return ck.out(ck.nonneg(bias, "bias") / ck.positive(leg_range, "leg_range"))


def fma_drift_lateral_error(t: Any, *, speed: Any, drift_vertical: Any = 0.0,
                            drift_range: Any = 0.0, g: float = G0) -> Any:
    """Lateral error from uncalibrated platform drifts, eqs. 3.5-8 and 3.5-9 [m].

    ``1/2 V D_v t^2 + 1/6 D_R g t^3``: a drift D_v (rad/s) about the vertical
    turns the track at D_v t, so the lateral error is ``1/2 V D_v t^2`` (the
    printed 3.5-8, ``1/2 D_v t^2``, omits the speed V; dimensional check in
    ``docs/errata.md``); a drift D_R about the range vector tilts the platform
    and integrates g twice, eq. 3.5-9.
    """
    t = ck.nonneg(t, "t")
    V = ck.nonneg(speed, "speed")
    return ck.out(0.5 * V * ck.arr(drift_vertical, "drift_vertical") * t * t
                  + ck.arr(drift_range, "drift_range") * ck.positive(g, "g") * t ** 3 / 6.0)


def fma_lateral_error_total(t: Any, previous_error: Any, *, speed: Any,
                            drift_vertical: Any = 0.0, drift_range: Any = 0.0,
                            g: float = G0) -> Any:
    """Sum of the azimuth and drift contributions to delta L_i, eq. 3.5-10 [m].

    ``V t (d theta)_{i-1} + 1/2 V D_v t^2 + 1/6 D_R g t^3`` at constant speed V
    (so ``R_{i-1,i} = V t``).
    """
    t = ck.nonneg(t, "t")
    V = ck.nonneg(speed, "speed")
    return ck.out(V * t * ck.arr(previous_error, "previous_error")
                  + fma_drift_lateral_error(t, speed=V, drift_vertical=drift_vertical,
                                            drift_range=drift_range, g=g))


def fma_model_valid(t: Any, previous_error: Any, *, speed: Any, drift_vertical: Any = 0.0,
                    drift_range: Any = 0.0, g: float = G0) -> Any:
    """True where the azimuth term of eq. 3.5-10 dominates the drift terms (§3.5 inequality)."""
    t = ck.nonneg(t, "t")
    V = ck.nonneg(speed, "speed")
    az = np.abs(V * t * ck.arr(previous_error, "previous_error"))
    dr = np.abs(fma_drift_lateral_error(t, speed=V, drift_vertical=drift_vertical,
                                        drift_range=drift_range, g=g))
    res = az > dr
    return bool(res) if np.ndim(res) == 0 else res


def runway_azimuth_error(lateral_miss: Any, runway_length: Any) -> Any:
    """Azimuth error of the runway FMA variant, ``theta_a = delta L / R_0`` (§3.5) [rad]."""
    return ck.out(ck.arr(lateral_miss, "lateral_miss") / ck.positive(runway_length,
                                                                       "runway_length"))
