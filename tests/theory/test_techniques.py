"""Chapter III: the worked numbers stated in the text, Monte Carlo of the random models behind
eqs. 3.3-5, 3.3-10 and 3.6-5 to 3.6-7, exact geometry versus the published approximations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.spatial.transform import Rotation
from theory_mc import angle_between, assert_agrees, assert_excluded, on_cone, unit

from alignenv.theory import (
    fma_bias_floor,
    fma_residual,
    gyrocompass_beta,
    gyrocompass_beta_ms,
    vector_match_mean,
    vector_match_ms,
    vertical_deflection,
)
from alignenv.theory import matching as mt
from alignenv.theory import techniques as tq
from alignenv.theory.constants import (
    ARCMIN,
    ARCSEC,
    DEG,
    EARTH_RADIUS,
    EARTH_RATE,
    FT,
    G0,
    MILE,
    MPH,
)
from alignenv.theory.rotations import whole_angle

N = 200_000


# ----------------------------------------------------------------- 3.2 vertical indication
def test_290_micro_g_per_arc_minute():
    """p. 99 (§3.2.1): 'the horizontal component of f deflects the vertical at the rate of
    1 minute of arc for each 290 micro-g'."""
    beta = tq.vertical_deflection_horizontal(290e-6 * G0)
    assert round(beta / ARCMIN, 2) == 1.00
    f = np.array([290e-6 * G0, 0.0, G0])
    assert vertical_deflection(f, [0, 0, G0]) == pytest.approx(beta, rel=1e-6)


def test_coriolis_deflection_per_mph():
    """§3.2.1: the constant-velocity Coriolis term 'deflects the vertical at the rate of
    2.29 x 10^-2 sin(lat) minutes of arc per mile per hour of horizontal speed'."""
    per_mph = tq.coriolis_deflection_per_speed(90 * DEG) * MPH / ARCMIN
    assert round(per_mph, 4) == 0.0229
    assert tq.coriolis_deflection_per_speed(30 * DEG) == pytest.approx(
        0.5 * tq.coriolis_deflection_per_speed(90 * DEG))


def test_man_walking_around_a_one_mile_circle():
    """§3.2.1 (Figure 3-3): 'a man walking at 5 miles per hour around a circular path of one
    mile radius experiences a constant vertical deflection of one arc minute'."""
    assert round(tq.path_radius_deflection(5 * MPH, MILE) / ARCMIN) == 1


def test_vertical_alpha_eqs_3_2_5_and_3_2_6():
    sa, b, s = 1e-8, 50e-6 * G0, 1e-4
    assert tq.vertical_alpha_ms(2, alpha_sa_ms=sa, sigma_bias=b) == pytest.approx(
        2 * sa + 2 * (b / G0) ** 2)
    psi = np.arccos(np.full(3, 1 / np.sqrt(3)))
    assert tq.vertical_alpha_ms(3, alpha_sa_ms=sa, sigma_bias=b, sigma_scale=s, psi=psi) == \
        pytest.approx(1.5 * sa + 2 * (b / G0) ** 2 + s * s * (1 - 1 / 3))
    with pytest.raises(ValueError, match="accelerometers"):
        tq.vertical_alpha_ms(1, alpha_sa_ms=sa, sigma_bias=b)


# ----------------------------------------------------------------- 3.3 gyrocompassing
def test_westward_speed_cancels_horizontal_earth_rate():
    """§3.3.1: 'a westward speed of approximately 1040 cos(lat) mph cancels omega_IE'."""
    assert round(EARTH_RATE * EARTH_RADIUS / MPH, -1) == 1040


def test_one_arc_minute_per_0_3_mph():
    """§3.3.1: 'Uncompensated northerly groundspeed deflects omega_IE at the rate of
    1 arc-minute per 0.3 miles per hour'."""
    assert round(gyrocompass_beta(0.3 * MPH, 0.3 * MPH) / ARCMIN, 1) == 1.0


def test_300_mph_plane_with_doppler():
    """§3.3.1: 'In a 300 mph plane using 0.1% speed measurement, beta has at least a one
    arc-minute value for northerly flight' (sigma_da1 = 0.001)."""
    assert round(np.sqrt(gyrocompass_beta_ms(0.0, 1e-3, 300 * MPH)) / ARCMIN, 1) == 1.0


def test_eq_3_3_3_exact_for_north_and_its_1_percent_range():
    """3.3-3 equals the exact 3.3-2 for due-north motion; documented: at 45 deg latitude and
    V_N = 100 m/s it stays within 1 % for |V_E| <= 8 m/s (tracks within ~5 deg of north)."""
    lat = np.deg2rad(np.array([0.0, 30.0, 60.0]))
    vn = np.array([50.0, -200.0, 300.0])
    np.testing.assert_allclose(gyrocompass_beta(vn, np.abs(vn)),
                               np.sign(vn) * tq.gyrocompass_beta_exact(vn, 0.0, lat),
                               rtol=1e-12)
    for ve, ok in ((7.0, True), (10.0, False)):
        r = gyrocompass_beta(100.0, np.hypot(100.0, ve)) / tq.gyrocompass_beta_exact(
            100.0, ve, np.deg2rad(45))
        assert bool(abs(r - 1) < 0.01) is ok


def test_eq_3_3_5_monte_carlo_of_velocity_reference_errors(rng):
    """Velocity reference with bias (north and east, sigma_a0) and scale error sigma_da1:
    the residual transport rate deflects omega_ID; exact angle at the equator (where an east
    error does not deflect), mean square against 3.3-5."""
    vn, ve, sb, ss = 150.0, 80.0, 0.3, 2e-3
    d1 = rng.normal(0, ss, N)
    dvn = rng.normal(0, sb, N) + d1 * vn
    dve = rng.normal(0, sb, N) + d1 * ve
    beta = tq.gyrocompass_beta_exact(dvn, dve, 0.0)
    assert_agrees(beta ** 2, gyrocompass_beta_ms(sb, ss, vn), "3.3-5")


def test_gyrocompass_alpha_eqs_3_3_6_to_3_3_8():
    sa, b, s, lat = 1e-8, 0.01 * DEG / 3600, 1e-4, 40 * DEG
    assert tq.gyrocompass_alpha_ms(2, alpha_sa_ms=sa, sigma_bias=b) == pytest.approx(
        2 * (sa + (b / EARTH_RATE) ** 2))
    v8 = tq.gyrocompass_alpha_ms_enu(lat, alpha_sa_ms=sa, sigma_bias=b, sigma_scale=s)
    assert v8 == pytest.approx(1.5 * sa + 2 * (b / EARTH_RATE) ** 2
                               + s * s * (1 - np.cos(lat) ** 4 - np.sin(lat) ** 4))


def test_one_gyro_eq_3_3_10_monte_carlo(rng):
    """A level-nulling gyro, nominally east, tilted by theta_Vn about north and turned by delta
    in azimuth until it reads zero: b + omega_IE . s = 0 solved exactly for delta."""
    lat, sb, sv = 50 * DEG, 0.005 * DEG / 3600, 2e-4
    b = rng.normal(0, sb, N)
    th = rng.normal(0, sv, N)
    W = EARTH_RATE
    # s = (-sin d cos th, cos d cos th, sin th) in NED, omega = W (cos lat, 0, -sin lat)
    sin_d = (b - W * np.sin(lat) * np.sin(th)) / (W * np.cos(lat) * np.cos(th))
    delta = np.arcsin(sin_d)
    assert_agrees(delta ** 2, tq.one_gyro_alpha_t_ms(sb, lat, sv ** 2), "3.3-10")
    assert tq.one_gyro_azimuth_ms(1e-8, 2e-8, 3e-8) == pytest.approx(6e-8)  # 3.3-11


@pytest.mark.parametrize("lat_deg", [20.0, 60.0])
def test_one_gyro_sensitive_axis_cone_model(rng, lat_deg):
    """The gyro's input axis on a cone about its nominal east direction (perfect transducer,
    level platform); the platform turns by delta about down until omega_IE . s = 0."""
    lat, a = lat_deg * DEG, 1e-3
    s = on_cone(rng, np.broadcast_to([0.0, 1.0, 0.0], (N, 3)), np.full(N, a))  # NED
    # cos(lat)(s_n cos d - s_e sin d) = sin(lat) s_d  ->  d = atan2(A, B) - asin(C / r)
    A, B, C = np.cos(lat) * s[:, 0], np.cos(lat) * s[:, 1], np.sin(lat) * s[:, 2]
    delta = np.arctan2(A, B) - np.arcsin(C / np.hypot(A, B))
    x = delta ** 2
    cones = tq.one_gyro_azimuth_ms(a * a, 0.0, 0.0, latitude=lat, sensitive_axis_model="cones")
    assert_agrees(x, cones, "one-gyro cones")
    assert_excluded(x, tq.one_gyro_azimuth_ms(a * a, 0.0, 0.0), "3.3-11 published")


# ----------------------------------------------------------------- 3.4 star tracking
def test_star_tracking_beta_is_perpendicular_component(rng):
    phi = unit(rng.standard_normal((2000, 3))) * 2e-4
    los = unit(rng.standard_normal(3))
    beta = tq.star_tracking_beta(Rotation.from_rotvec(phi).as_matrix(), los)
    perp = np.linalg.norm(np.cross(phi, los), axis=-1)
    np.testing.assert_allclose(beta, perp, rtol=1e-3)
    # isotropic axis: E beta^2 = 2/3 Phi^2 (rotation about the LOS is of no consequence)
    assert np.mean(beta ** 2) == pytest.approx(2 / 3 * 4e-8, rel=0.06)  # 2000 draws: SE ~ 2 %
    assert tq.star_tracking_gamma_ms(1e-10, 3e-10) == pytest.approx(4e-10)


# ----------------------------------------------------------------- 3.5 fix-monitored azimuth
def test_fma_two_estimates_statement():
    """§3.5: 'In the face of a 10% proportional measurement error, a 10 deg initial azimuth
    error is reduced to 6 arc-minutes after only two estimates' (n = 3 checkpoints)."""
    assert fma_residual(10 * DEG, 0.1, 3) / ARCMIN == pytest.approx(6.0)
    seq = tq.fma_sequence(10 * DEG, [50e3, 80e3], scale_error=0.1)
    assert seq[-1] == pytest.approx(fma_residual(10 * DEG, 0.1, 3))


def test_fma_bias_floor_statement():
    """§3.5: 'on a 100 mile final leg, the bias error must be no greater than 150 feet to
    ensure azimuth alignment of 1 arc-minute'."""
    assert fma_bias_floor(150 * FT, 100 * MILE) <= ARCMIN < fma_bias_floor(160 * FT, 100 * MILE)


def test_fma_sequence_reaches_bias_floor():
    """With bias the recursion 3.5-2 converges to a0 / (R (1 - Delta a1)) ~ 3.5-7."""
    legs = np.full(12, 100e3)
    seq = tq.fma_sequence(10 * DEG, legs, bias=30.0, scale_error=0.1)
    # the transient left after n legs is 0.1^n * 10 deg = 1.7e-13 rad
    assert seq[-1] == pytest.approx(fma_bias_floor(30.0, 100e3) / (1 - 0.1), rel=1e-6)
    assert seq[0] > 10 * seq[-1]  # first estimate: 0.1 * 10 deg = 17 mrad


def test_runway_statement():
    """§3.5: 'On a 10,000 foot runway this amounts to approximately 20 sec per foot'."""
    assert round(tq.runway_azimuth_error(FT, 10_000 * FT) / ARCSEC, -1) == 20


def test_fma_drift_terms_against_kinematics():
    """3.5-8 / 3.5-9 against direct integration: heading drifts at D_v (lateral rate V D_v t);
    a tilt D_R t about the range vector gives a lateral acceleration g D_R t."""
    t = np.linspace(0, 600, 60001)
    V, Dv, Dr = 250.0, 0.1 * DEG / 3600, 0.05 * DEG / 3600
    lat_v = cumulative_trapezoid(V * Dv * t, t, initial=0)
    vel_r = cumulative_trapezoid(G0 * Dr * t, t, initial=0)
    lat_r = cumulative_trapezoid(vel_r, t, initial=0)
    np.testing.assert_allclose(tq.fma_drift_lateral_error(t[-1], speed=V, drift_vertical=Dv),
                               lat_v[-1], rtol=1e-6)
    np.testing.assert_allclose(tq.fma_drift_lateral_error(t[-1], speed=V, drift_range=Dr),
                               lat_r[-1], rtol=1e-6)
    assert tq.fma_model_valid(600.0, 1e-3, speed=V, drift_vertical=Dv, drift_range=Dr)
    assert not tq.fma_model_valid(600.0, 1e-6, speed=V, drift_vertical=Dv, drift_range=Dr)


# ----------------------------------------------------------------- 3.6 vector matching
def test_vector_match_monte_carlo_eqs_3_6_5_to_3_6_7(rng):
    """Master and slave indications of the match vector on independent cones."""
    V = np.broadcast_to([0.3, -0.2, 0.93], (N, 3))
    V = unit(V)
    am, as_ = 3e-4, 1e-3
    x = angle_between(on_cone(rng, V, np.full(N, am)), on_cone(rng, V, np.full(N, as_)))
    assert_agrees(x, vector_match_mean(am, as_), "3.6-6")
    assert_agrees(x ** 2, vector_match_ms(am ** 2, as_ ** 2), "3.6-7")
    q = mt.quality_factor(am ** 2, as_ ** 2)
    assert mt.vector_match_ms_q(q, am ** 2) == pytest.approx(vector_match_ms(am ** 2, as_ ** 2))


def test_quality_factor_ten_statement():
    """§3.6.5: with an order-of-magnitude poorer slave (q = 10) 'the contribution of the
    master system to the total misalignment is almost negligible' (+0.5 % rms)."""
    assert mt.vector_match_rms_ratio(10.0) / 10.0 == pytest.approx(1.005, abs=5e-4)


def test_vector_match_eq_3_6_3_worst_case():
    psi = np.linspace(0.01, np.pi / 2 - 0.01, 10001)
    best = np.minimum(1 / np.abs(np.sin(psi)), 1 / np.abs(np.cos(psi)))  # per unit dV/V
    assert best.max() == pytest.approx(mt.vector_match_max_error(1.0, 1.0), rel=1e-6)
    assert psi[np.argmax(best)] == pytest.approx(np.pi / 4, abs=1e-3)


def test_vector_match_exact_and_linear_eqs_3_6_1_to_3_6_4():
    """3.6-4 recovers phi exactly; documented: 3.6-2a within 1 % for phi <= 0.020 rad at
    psi = 45 deg (the error is cot(psi) phi / 2)."""
    V, psi = 3.0, np.pi / 4
    for phi in (1e-3, 0.019, 0.021, 0.3):
        m = V * np.array([np.cos(psi), np.sin(psi)])
        s = V * np.array([np.cos(psi + phi), np.sin(psi + phi)])
        assert mt.vector_match_angle(m, s) == pytest.approx(phi, rel=1e-12)
        dvx, _ = mt.vector_match_differences(V, psi, phi)
        lin = mt.vector_match_angle_linear(dvx, m[1])
        assert bool(abs(lin / phi - 1) < 0.01) is (phi < 0.02)


# ----------------------------------------------------------------- 3.7 gimbal angle matching
def test_gimbal_matching_eqs_3_7_11_to_3_7_13(rng):
    T3 = Rotation.from_rotvec([2e-3, -1e-3, 5e-4]).as_matrix()
    T1 = Rotation.random(50, random_state=1).as_matrix()
    # perfect attitude systems: whole angle = that of T3 whatever the gimbal angles (3.7-12)
    np.testing.assert_allclose(mt.gimbal_match_whole_angle(T1, T1, T3), whole_angle(T3),
                               rtol=1e-9)
    eps = Rotation.from_rotvec(unit(rng.standard_normal((50, 3))) * 3e-4).as_matrix()
    T2 = T1 @ eps
    tr = mt.gimbal_match_trace(T1, T2, T3)
    P = np.swapaxes(T1, -1, -2) @ T3 @ T2
    np.testing.assert_allclose(tr, np.trace(P, axis1=1, axis2=2), atol=1e-12)
    np.testing.assert_allclose(mt.gimbal_match_transform(T1, T2, T3), P, atol=1e-12)
    np.testing.assert_allclose(np.cos(mt.gimbal_match_whole_angle(T1, T2, T3)),
                               0.5 * (tr - 1), atol=1e-12)  # 3.7-13


# ----------------------------------------------------------------- 3.8 optical
def test_optical_per_axis_to_whole_angle():
    c = np.array([1.0, -2.0, 0.5]) * ARCSEC
    M = Rotation.from_euler("xyz", c).as_matrix()
    assert mt.optical_whole_angle(c) == pytest.approx(whole_angle(M), rel=1e-4)
    assert mt.optical_whole_angle_ms(ARCMIN ** 2) == pytest.approx(3 * ARCMIN ** 2)


def test_technique_validation():
    with pytest.raises(ValueError, match="exceeds speed"):
        gyrocompass_beta(10.0, 5.0)
    with pytest.raises(ValueError, match="sigma_v_bias.*negative"):
        gyrocompass_beta_ms(-1.0, 0.0, 10.0)
    with pytest.raises(ValueError, match="leg_range"):
        fma_bias_floor(10.0, 0.0)
    with pytest.raises(ValueError, match="n_checkpoints"):
        fma_residual(0.1, 0.1, 0)
    with pytest.raises(ValueError, match="non-zero"):
        vertical_deflection([0, 0, 0], [0, 0, 1])
    with pytest.raises(ValueError, match="latitude"):
        tq.coriolis_deflection_per_speed(2.0)
    with pytest.raises(ValueError, match="not a rotation"):
        mt.gimbal_match_whole_angle(np.eye(3), 2 * np.eye(3), np.eye(3))


def test_eq_3_3_4_against_exact_geometry_due_north():
    """3.3-4 for a due-north track is sin(beta) of the exact 3.3-2 with the residual velocity."""
    a0, d1, vn = np.array([0.5, -0.2]), np.array([1e-3, -2e-3]), 200.0
    comp = tq.gyrocompass_beta_compensated(a0, d1, vn, vn)
    exact = tq.gyrocompass_beta_exact(a0 + d1 * vn, 0.0, 0.7)
    np.testing.assert_allclose(np.abs(np.arcsin(comp)), exact, rtol=1e-10)  # exact: unsigned


def test_fma_lateral_error_terms():
    """3.5-1 and 3.5-10 at constant speed (R = V t)."""
    assert tq.fma_lateral_error(100e3, 1e-3) == pytest.approx(100.0)
    tot = tq.fma_lateral_error_total(400.0, 1e-3, speed=250.0, drift_vertical=1e-6)
    assert tot == pytest.approx(250.0 * 400.0 * 1e-3 + 0.5 * 250.0 * 1e-6 * 400.0 ** 2)


def test_vector_match_planar_eq_3_6_5_against_sphere(rng):
    am, as_, eta = 3e-4, 1e-3, rng.uniform(0, 2 * np.pi, 1000)
    V = np.array([0.0, 0.0, 1.0])
    p = np.stack([np.cos(eta), np.sin(eta), np.zeros_like(eta)], axis=-1)
    dm = np.cos(am) * V + np.sin(am) * np.array([1.0, 0.0, 0.0])
    ds = np.cos(as_) * V + np.sin(as_) * p
    np.testing.assert_allclose(mt.vector_match_angle_cones(am, as_, eta),
                               angle_between(np.broadcast_to(dm, ds.shape), ds), rtol=1e-5)
