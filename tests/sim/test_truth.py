"""Truth kinematics: strapdown consistency in maneuvering flight, lever arm, gravity."""

import math

import numpy as np
import pytest

from alignenv.nav import earth
from alignenv.nav.rotations import whole_angle
from alignenv.nav.strapdown import NavState, Strapdown
from alignenv.sim.maneuvers import CoordinatedTurn, PullUpPushOver, Sequence, WingRock
from alignenv.sim.truth import IncrementIntegrator, lever_arm_specific_force
from alignenv.units import FT


@pytest.fixture(scope="module")
def maneuvering_flight(f16_flight):
    """60 s on the f16: wing rock, then a 60 deg coordinated turn, then a pull-up."""
    fl = f16_flight
    fl.reset(np.random.default_rng(5))
    sched = Sequence((
        (WingRock(math.radians(30.0), 0.5), 20.0),
        (CoordinatedTurn(math.radians(60.0)), 25.0),
        (PullUpPushOver(high=3.0, low=0.5, duration=2.0, period=15.0, start=2.0), 15.0),
    ))
    return fl.fly(sched, 60.0), fl.aircraft.dt


def test_the_flight_really_maneuvers(maneuvering_flight):
    tb, _ = maneuvering_flight
    t = tb.t - tb.t[0]
    assert np.degrees(np.abs(tb.euler[t < 20, 0])).max() > 25.0
    turn = (t > 28) & (t < 44)
    assert abs(np.degrees(tb.euler[turn, 0]).mean() - 60.0) < 2.0
    assert tb.load_factor[t > 45].max() > 2.7
    assert np.abs(tb.omega_ib_b[:, 0]).max() > 0.5  # rad/s of roll rate


@pytest.mark.parametrize("r_b", [np.zeros(3), np.array([0.0, 3.0, 0.0])],
                         ids=["reference point", "3 m lever arm"])
def test_strapdown_reproduces_jsbsim(maneuvering_flight, r_b):
    """Error-free truth increments at 120 Hz through the strapdown match JSBSim after 60 s:
    attitude within 0.2 mrad (whole angle), velocity within 0.5 m/s."""
    tb, dt = maneuvering_flight
    p = tb.at_point(r_b)
    integ = IncrementIntegrator(dt)
    integ.reset(p.omega_ib_b[0], p.f_b[0])
    dth, dv = integ(p.omega_ib_b[1:], p.f_b[1:])
    sd = Strapdown(NavState(tb.C_nb[0], p.v_n[0], tb.lat[0], tb.lon[0], tb.alt[0]), dt)
    att, vel = [], []
    for k in range(dth.shape[0]):
        s = sd.update(dth[k], dv[k])
        if k % 600 == 599:
            att.append(whole_angle(s.C_nb.T @ tb.C_nb[k + 1]))
            vel.append(np.linalg.norm(s.v_n - p.v_n[k + 1]))
    assert max(att) < 0.2e-3, att
    assert max(vel) < 0.5, vel


def test_lever_arm_velocity_against_finite_differences(maneuvering_flight):
    """v_r = v + C_nb (omega_eb x r) against central differences of JSBSim positions of r."""
    tb, dt = maneuvering_flight
    r_b = np.array([-1.0, 3.0, 0.5])
    p = tb.at_point(r_b)
    # ECEF position of the point r from JSBSim's geodetic position and attitude.
    pos = np.array([earth.ecef_from_geodetic(la, lo, h) + earth.dcm_en(la, lo) @ off
                    for la, lo, h, off in zip(tb.lat, tb.lon, tb.alt, p.offset_n, strict=True)])
    v_fd = (pos[2:] - pos[:-2]) / (2 * dt)
    v_e = np.array([earth.dcm_en(la, lo) @ v for la, lo, v in
                    zip(tb.lat[1:-1], tb.lon[1:-1], p.v_n[1:-1], strict=True)])
    rel = v_e - np.array([earth.dcm_en(la, lo) @ v for la, lo, v in
                          zip(tb.lat[1:-1], tb.lon[1:-1], tb.v_n[1:-1], strict=True)])
    v_cg = np.array([earth.dcm_en(la, lo) @ v for la, lo, v in
                     zip(tb.lat[1:-1], tb.lon[1:-1], tb.v_n[1:-1], strict=True)])
    # JSBSim turns the body by omega_k dt over step k, so the central difference
    # over steps k-1 and k sees the mean of their rotation terms.
    rel_all = np.array([earth.dcm_en(la, lo) @ v for la, lo, v in
                        zip(tb.lat, tb.lon, p.v_n - tb.v_n, strict=True)])
    expected = v_cg + 0.5 * (rel_all[:-2] + rel_all[1:-1])
    err = np.linalg.norm(v_fd - expected, axis=1)
    # The lever-arm velocity reaches |omega| |r| ~ 5 m/s here; the check is to 1 % of it
    # (JSBSim's first-order attitude step and AB3 position step leave ~0.5 %).
    rel_mag = np.linalg.norm(rel, axis=1).max()
    assert rel_mag > 1.0
    assert err.max() < 0.01 * rel_mag, (err.argmax(), err.max())


def test_lever_arm_specific_force_against_finite_differences(maneuvering_flight):
    """f_r - f = d^2/dt^2 (C_nb r) in NED up to the Earth-rate terms (below 1e-3 m/s^2 here)."""
    tb, dt = maneuvering_flight
    r_b = np.array([-1.0, 3.0, 0.5])
    off = np.einsum("nij,j->ni", tb.C_nb, r_b)
    acc_fd = (off[2:] - 2 * off[1:-1] + off[:-2]) / dt**2
    # JSBSim's rate update omega_k = omega_{k-1} + omegadot_{k-1} dt puts the
    # angular acceleration that the second difference at k sees at row k-1.
    d_b = lever_arm_specific_force(np.zeros(3), tb.omega_ib_b[1:-1], tb.omegadot_ib_b[:-2], r_b)
    d_n = np.einsum("nij,nj->ni", tb.C_nb[1:-1], d_b)
    err = np.linalg.norm(acc_fd - d_n, axis=1)
    mag = np.linalg.norm(d_n, axis=1)
    assert mag.max() > 3.0  # m/s^2: the lever-arm term is large in the wing rock
    assert err.max() < 0.01 * mag.max(), (err.argmax(), err.max())


def test_gravity_matches_jsbsim(f16_flight):
    ac = f16_flight.aircraft
    f16_flight.reset(np.random.default_rng(0))
    r_e = np.array([ac.property(f"position/ecef-{c}-ft") for c in "xyz"]) * FT
    g = np.linalg.norm(earth.gravitation_ecef(r_e))
    assert abs(g - ac.property("accelerations/gravity-ft_sec2") * FT) < 1e-6 * g


def test_increments_of_longer_imu_intervals_are_sums():
    rng = np.random.default_rng(0)
    w, f = rng.normal(size=(12, 3)), rng.normal(size=(12, 3))
    one, four = IncrementIntegrator(0.01, 1), IncrementIntegrator(0.01, 4)
    for integ in (one, four):
        integ.reset(np.zeros(3), np.zeros(3))
    d1, v1 = one(w, f)
    d4, v4 = four(w, f)
    np.testing.assert_allclose(d4, d1.reshape(3, 4, 3).sum(axis=1))
    np.testing.assert_allclose(v4, v1.reshape(3, 4, 3).sum(axis=1))
    with pytest.raises(ValueError, match="substeps"):
        four(w[:5], f[:5])


def test_earth_and_transport_rates(maneuvering_flight):
    tb, _ = maneuvering_flight
    w = tb.earth_rate_b()
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), earth.OMEGA_IE, rtol=1e-12)
    rho = tb.transport_rate_n()
    # Transport rate magnitude ~ v / R for a 220 m/s flight.
    assert 2e-5 < np.linalg.norm(rho, axis=1).mean() < 5e-5
