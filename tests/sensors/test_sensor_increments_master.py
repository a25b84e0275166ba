"""Increment integration, rate bookkeeping, the master INS and the alignment-error metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError
from alignenv.nav.earth import radii
from alignenv.nav.rotations import dcm_from_euler, dcm_from_rotvec, whole_angle
from alignenv.sensors import (
    MasterIns,
    MasterInsConfig,
    Mounting,
    MountingConfig,
    integrate_increments,
    mounting_error,
    navigation,
    substeps_per_interval,
    tactical,
    total_alignment_error,
    transfer_alignment_error,
)

# ---------------------------------------------------------------- increments


def test_trapezoid_exact_for_linear_and_known_error_for_quadratic() -> None:
    dt, m, n = 1 / 240, 2, 5
    t = np.arange(n * m + 1) * dt
    a, b, c = np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, -3.0]), np.array([5.0, 0.0, -1.0])
    lin = a + np.outer(t, b)
    dth, dv = integrate_increments(lin, 2 * lin, dt, m)
    T = m * dt
    t0 = t[::m][:-1]
    exact = a * T + np.outer(t0 * T + T**2 / 2, b)
    np.testing.assert_allclose(dth, exact, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(dv, 2 * exact, rtol=1e-13, atol=1e-16)
    # x = c t^2: trapezoid over-estimates each sub-interval by c h^3 / 6
    quad = np.outer(t**2, c)
    dth, _ = integrate_increments(quad, quad, dt, m)
    exact_q = np.outer(((t0 + T) ** 3 - t0**3) / 3, c)
    np.testing.assert_allclose(dth - exact_q, np.broadcast_to(m * c * dt**3 / 6, dth.shape),
                               rtol=1e-6, atol=1e-18)


def test_consecutive_batches_sharing_boundaries_equal_one_batch() -> None:
    rng = np.random.default_rng(0)
    w, f = rng.normal(size=(2, 4 * 3 + 1, 3))
    one = integrate_increments(w, f, 0.01, 3)
    two = [integrate_increments(w[i:i + 7], f[i:i + 7], 0.01, 3) for i in (0, 6)]
    np.testing.assert_allclose(np.vstack([p[0] for p in two]), one[0], rtol=1e-15)


def test_rates_must_be_integer_multiples() -> None:
    assert substeps_per_interval(240.0, 120.0) == 2
    assert substeps_per_interval(120.0, 120.0) == 1
    with pytest.raises(ValueError, match="imu_rate_hz"):
        substeps_per_interval(250.0, 120.0)
    with pytest.raises(ValueError, match="imu_rate_hz"):
        substeps_per_interval(120.0, 240.0)
    with pytest.raises(ConfigError, match="omega_samples.shape"):
        integrate_increments(np.zeros((6, 3)), np.zeros((6, 3)), 0.01, 2)
    with pytest.raises(ConfigError, match="f_samples.shape"):
        integrate_increments(np.zeros((5, 3)), np.zeros((4, 3)), 0.01, 2)


# ---------------------------------------------------------------- master INS

def test_master_memory_error_statistics() -> None:
    """Over 2000 seeds the constant attitude error has the level / heading sigmas."""
    cfg = MasterInsConfig(level_sigma=1e-4, heading_sigma=1e-3, position_sigma=2.0)
    ins = MasterIns(cfg, np.random.default_rng(0))
    psi, pos = [], []
    for s in range(2000):
        ins.reset(np.random.default_rng(s))
        psi.append(ins.attitude_error_n)
        pos.append(ins.position_error_n)
    psi, pos = np.array(psi), np.array(pos)
    n = psi.shape[0]
    sig = np.array([1e-4, 1e-4, 1e-3])
    bound = 4.5 * math.sqrt(2 / (n - 1))
    assert np.all(np.abs(psi.var(0, ddof=1) / sig**2 - 1) < bound)
    assert np.all(np.abs(pos.var(0, ddof=1) / 4.0 - 1) < bound)
    assert np.all(np.abs(psi.mean(0)) < 4.5 * sig / math.sqrt(n))


def test_indicated_states() -> None:
    ins = MasterIns(MasterInsConfig(velocity_noise_sigma=0.05), np.random.default_rng(3))
    C_nm = dcm_from_euler(0.3, -0.1, 2.0)
    C_ind = ins.indicated_attitude(C_nm)
    # the indicated frame is off by exactly the memory error
    assert whole_angle(C_ind @ C_nm.T) == pytest.approx(np.linalg.norm(ins.attitude_error_n),
                                                        rel=1e-9)
    np.testing.assert_allclose(C_ind, dcm_from_rotvec(-ins.attitude_error_n) @ C_nm, atol=1e-16)
    v = np.tile([200.0, -10.0, 3.0], (20000, 1))
    dv = ins.indicated_velocity(v) - v
    n = dv.size
    assert abs(dv.var() / 0.05**2 - 1) < 4.5 * math.sqrt(2 / n)
    lat, lon, alt = 0.7, -1.2, 5000.0
    li, loi, ai = ins.indicated_position(lat, lon, alt)
    rm, rn = radii(lat)
    dn, de, dd = ins.position_error_n
    assert (li - lat) * (rm + alt) == pytest.approx(dn, rel=1e-9)
    assert (loi - lon) * (rn + alt) * math.cos(lat) == pytest.approx(de, rel=1e-9)
    assert alt - ai == pytest.approx(dd, rel=1e-9)


def test_master_imu_defaults_to_navigation_grade() -> None:
    ins = MasterIns(rng=np.random.default_rng(1))
    assert ins.imu.model == navigation()
    z = np.zeros((24, 3))
    g, a = ins.measure(z, z)
    assert g.shape == (24, 3) and np.any(g != 0)
    ins2 = MasterIns(MasterInsConfig(imu=tactical().perfect()), np.random.default_rng(1))
    x = np.random.default_rng(2).normal(size=(24, 3))
    g2, a2 = ins2.measure(x, x)
    assert np.array_equal(g2, x) and np.array_equal(a2, x)


def test_same_seed_same_master() -> None:
    a = MasterIns(rng=np.random.default_rng(5))
    b = MasterIns(rng=np.random.default_rng(5))
    c = MasterIns(rng=np.random.default_rng(6))
    assert np.array_equal(a.attitude_error_n, b.attitude_error_n)
    assert np.array_equal(a.imu.errors.gyro_bias, b.imu.errors.gyro_bias)
    v = np.zeros(3)
    assert np.array_equal(a.indicated_velocity(v), b.indicated_velocity(v))
    assert not np.array_equal(a.attitude_error_n, c.attitude_error_n)


# ---------------------------------------------------------------- error metrics

def test_transfer_and_total_error_superpose_as_lipton_says() -> None:
    """Lipton §3.6.1: total = master memory (+) transfer misalignment, as whole angles."""
    ins = MasterIns(MasterInsConfig(level_sigma=1e-3, heading_sigma=5e-3),
                    np.random.default_rng(11))
    mount = Mounting(MountingConfig(), np.random.default_rng(12))
    C_nm = dcm_from_euler(0.2, 0.05, -1.0)
    C_nm_ind = ins.indicated_attitude(C_nm)
    # 1) slave aligned perfectly to the master: zero transfer error, total = memory error
    C_ns = C_nm_ind @ mount.C_ms_true
    assert transfer_alignment_error(C_ns, C_nm_ind, mount.C_ms_true) < 1e-12
    assert total_alignment_error(C_ns, C_nm, mount.C_ms_true) == pytest.approx(
        np.linalg.norm(ins.attitude_error_n), rel=1e-9)
    # 2) slave using the nominal mounting: transfer error = the misalignment angle
    C_ns = C_nm_ind @ mount.C_ms_nominal
    phi_t = transfer_alignment_error(C_ns, C_nm_ind, mount.C_ms_true)
    assert phi_t == pytest.approx(np.linalg.norm(mount.misalignment), rel=1e-9)
    assert phi_t == pytest.approx(mounting_error(mount.C_ms_nominal, mount.C_ms_true), rel=1e-12)
    # 3) total error is bounded by the triangle inequality of the two rotations
    tot = total_alignment_error(C_ns, C_nm, mount.C_ms_true)
    mem = np.linalg.norm(ins.attitude_error_n)
    assert abs(phi_t - mem) - 1e-12 <= tot <= phi_t + mem + 1e-12
    # and a perfect master makes total == transfer
    assert total_alignment_error(C_ns, C_nm, mount.C_ms_true) != pytest.approx(phi_t, rel=1e-6)
    assert total_alignment_error(C_ns, C_nm_ind, mount.C_ms_true) == pytest.approx(phi_t)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"level_sigma": -1.0}, "level_sigma"), ({"heading_sigma": 1.0}, "heading_sigma"),
     ({"velocity_noise_sigma": float("nan")}, "velocity_noise_sigma"),
     ({"imu_rate_hz": 0.0}, "imu_rate_hz"), ({"imu": "navigation"}, "imu")],
)
def test_bad_master_config_names_the_field(kwargs, field) -> None:
    with pytest.raises(ConfigError, match=field):
        MasterInsConfig(**kwargs)
