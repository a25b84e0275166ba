"""Mounting, lever arm and slave truth against finite differences of a rigid-body trajectory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError
from alignenv.nav.rotations import (
    dcm_from_euler,
    dcm_from_rotvec,
    dcm_from_rotvec_batch,
    rotvec_from_dcm,
    skew,
)
from alignenv.sensors import (
    DEFAULT_LEVER_ARM_M,
    Mounting,
    MountingConfig,
    integrate_increments,
    lever_arm_specific_force,
    slave_true_increments,
    slave_truth_samples,
)

G_I = np.array([0.0, 0.0, 9.80665])  # uniform gravity in a flat inertial frame (NED-like)


def _C(t: float) -> np.ndarray:
    """Attitude C_ib(t): a wing rock with turning and pitching (smooth, large rates)."""
    return dcm_from_euler(0.35 * math.sin(3.1 * t), 0.1 + 0.2 * math.sin(1.7 * t + 0.3),
                          0.4 * t + 0.3 * math.cos(2.3 * t))


def _p(t: float) -> np.ndarray:
    """CG position in the inertial frame [m]."""
    return np.array([40.0 * t + 3.0 * math.sin(0.9 * t), 5.0 * math.cos(1.3 * t),
                     -2.0 * t + 1.5 * math.sin(2.1 * t)])


def _d1(f, t: float, h: float):
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def _d2(f, t: float, h: float):
    return (-f(t + 2 * h) + 16 * f(t + h) - 30 * f(t) + 16 * f(t - h) - f(t - 2 * h)) / (12 * h * h)


def _omega(t: float, h: float = 1e-4) -> np.ndarray:
    W = _C(t).T @ _d1(_C, t, h)  # [omega x] = C^T C'
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2


def test_lever_arm_specific_force_matches_finite_differences() -> None:
    """f at a body point = C^T (d^2/dt^2 (p + C r) - g): 4th-order central differences.

    Error budget (h = 1e-3 s for the position, nested 1e-4 / 1e-3 for the
    rates): truncation ~ h^4 |x^(6)| / 90 < 1e-9 m/s^2; round-off
    ~ 5 eps |p| / h^2 ~ 1e-7 m/s^2 for |p| ~ 100 m; the nested rate derivative
    adds ~ eps / h1 / h2 * |r| ~ 1e-8.  Tolerance 2e-6 m/s^2 against lever-arm
    terms of 1-10 m/s^2.
    """
    r = np.array(DEFAULT_LEVER_ARM_M)
    h = 1e-3
    worst, smallest_term = 0.0, np.inf
    for t in np.linspace(0.3, 6.0, 13):
        C = _C(t)
        a_cg = _d2(_p, t, h)
        a_sl = _d2(lambda s: _p(s) + _C(s) @ r, t, h)
        f_cg = C.T @ (a_cg - G_I)
        f_sl_fd = C.T @ (a_sl - G_I)
        w = _omega(t)
        wd = _d1(_omega, t, h)
        f_sl = lever_arm_specific_force(f_cg, w, wd, r)
        worst = max(worst, float(np.max(np.abs(f_sl - f_sl_fd))))
        smallest_term = min(smallest_term, float(np.linalg.norm(f_sl - f_cg)))
    assert worst < 2e-6
    assert smallest_term > 0.5  # the lever-arm terms really are being tested


def test_lever_arm_batched_equals_single() -> None:
    rng = np.random.default_rng(0)
    f, w, wd = rng.normal(size=(3, 10, 3))
    r = np.array([1.0, -2.0, 0.5])
    batch = lever_arm_specific_force(f, w, wd, r)
    for k in range(10):
        one = f[k] + np.cross(wd[k], r) + skew(w[k]) @ skew(w[k]) @ r
        np.testing.assert_allclose(batch[k], one, rtol=1e-14, atol=1e-14)


def test_slave_truth_rigid_and_flexed() -> None:
    rng = np.random.default_rng(1)
    w, wd, f = rng.normal(size=(3, 7, 3))
    C_ms = dcm_from_rotvec(np.array([0.01, -0.02, 0.03]))
    r = np.array(DEFAULT_LEVER_ARM_M)
    ws, fs = slave_truth_samples(w, wd, f, C_ms, r)
    f_r = lever_arm_specific_force(f, w, wd, r)
    np.testing.assert_allclose(ws, (C_ms.T @ w.T).T, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(fs, (C_ms.T @ f_r.T).T, rtol=1e-14, atol=1e-15)
    th = rng.normal(0, 1e-3, (7, 3))
    thd = rng.normal(0, 1e-2, (7, 3))
    ws2, fs2 = slave_truth_samples(w, wd, f, C_ms, r, th, thd)
    for k in range(7):
        Ck = dcm_from_rotvec(th[k]) @ C_ms
        np.testing.assert_allclose(ws2[k], Ck.T @ (w[k] + thd[k]), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(fs2[k], Ck.T @ f_r[k], rtol=1e-13, atol=1e-15)


def test_slave_true_increments_wires_mounting_and_integration() -> None:
    rng = np.random.default_rng(2)
    w, wd, f = rng.normal(size=(3, 2 * 4 + 1, 3))
    m = Mounting(MountingConfig(), np.random.default_rng(3))
    dth, dv = slave_true_increments(w, wd, f, 1 / 240, 2, m)
    ws, fs = slave_truth_samples(w, wd, f, m.C_ms_true, m.lever_arm_m)
    e_th, e_v = integrate_increments(ws, fs, 1 / 240, 2)
    assert np.array_equal(dth, e_th) and np.array_equal(dv, e_v)
    assert dth.shape == (4, 3)


def test_misalignment_draw_statistics_and_fixed() -> None:
    """Over 2000 seeds the true misalignment has the configured sigma per axis."""
    cfg = MountingConfig(misalignment_sigma=(math.radians(1.0), math.radians(2.0), 0.01))
    m = Mounting(cfg, np.random.default_rng(0))
    mus = []
    for s in range(2000):
        m.reset(np.random.default_rng(s))
        mus.append(m.misalignment)
        np.testing.assert_allclose(rotvec_from_dcm(m.C_ms_true), m.misalignment, rtol=1e-9)
    mus = np.array(mus)
    n = mus.shape[0]
    sig = np.array(cfg.misalignment_sigma)
    assert np.all(np.abs(mus.mean(0)) < 4.5 * sig / math.sqrt(n))
    assert np.all(np.abs(mus.var(0, ddof=1) / sig**2 - 1) < 4.5 * math.sqrt(2 / (n - 1)))
    fixed = Mounting(MountingConfig(misalignment=(0.01, 0.0, -0.02)), np.random.default_rng(5))
    np.testing.assert_array_equal(fixed.misalignment, [0.01, 0.0, -0.02])


def test_nominal_mounting_composes_in_slave_axes() -> None:
    Cn = dcm_from_euler(0.0, 0.0, math.pi / 2)  # slave yawed 90 deg on its pylon
    mu = (0.0, 0.001, 0.0)
    m = Mounting(MountingConfig(C_ms_nominal=tuple(map(tuple, Cn)), misalignment=mu),
                 np.random.default_rng(0))
    np.testing.assert_allclose(m.C_ms_true, Cn @ dcm_from_rotvec(np.array(mu)), atol=1e-16)


def test_same_seed_same_mounting() -> None:
    a = Mounting(MountingConfig(), np.random.default_rng(9))
    b = Mounting(MountingConfig(), np.random.default_rng(9))
    c = Mounting(MountingConfig(), np.random.default_rng(10))
    assert np.array_equal(a.C_ms_true, b.C_ms_true)
    assert not np.array_equal(a.misalignment, c.misalignment)


def test_batch_rodrigues_small_and_large_angles() -> None:
    phi = np.array([[0.0, 0.0, 0.0], [1e-9, -2e-9, 0.0], [0.3, -1.2, 2.0], [3.0, 0.0, 0.1]])
    for k, C in enumerate(dcm_from_rotvec_batch(phi)):
        np.testing.assert_allclose(C, dcm_from_rotvec(phi[k]), rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"lever_arm_m": (1.0, 2.0)}, "lever_arm_m"),
        ({"lever_arm_m": (1e3, 0.0, 0.0)}, "lever_arm_m"),
        ({"misalignment_sigma": (-0.1, 0.0, 0.0)}, "misalignment_sigma"),
        ({"misalignment": (4.0, 0.0, 0.0)}, "misalignment"),
        ({"C_ms_nominal": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0))}, "C_ms_nominal"),
    ],
)
def test_bad_mounting_config_names_the_field(kwargs, field) -> None:
    with pytest.raises(ConfigError, match=field):
        MountingConfig(**kwargs)
