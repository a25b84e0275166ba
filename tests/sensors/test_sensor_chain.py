"""End to end: master truth -> flexure -> mounting/lever arm -> increments -> IMU."""

from __future__ import annotations

import math

import numpy as np

from alignenv.nav.rotations import dcm_from_rotvec
from alignenv.sensors import (
    Flexure,
    FlexureConfig,
    Imu,
    Mounting,
    MountingConfig,
    integrate_increments,
    slave_true_increments,
    tactical,
)

DT, M = 1.0 / 240.0, 2


def _truth(k: int, seed: int = 0):
    t = np.arange(k + 1) * DT
    w = np.stack([0.6 * np.sin(3.1 * t), 0.1 * np.cos(1.7 * t), 0.05 + 0.0 * t], axis=1)
    wd = np.stack([0.6 * 3.1 * np.cos(3.1 * t), -0.17 * np.sin(1.7 * t), 0.0 * t], axis=1)
    f = np.stack([1.0 + 0.0 * t, 0.3 * np.sin(t), -9.8 - 3.0 * np.sin(3.1 * t)], axis=1)
    return w, wd, f


def test_co_located_aligned_perfect_slave_equals_master() -> None:
    w, wd, f = _truth(48)
    m = Mounting(MountingConfig(misalignment=(0.0, 0.0, 0.0), lever_arm_m=(0.0, 0.0, 0.0)),
                 np.random.default_rng(0))
    imu = Imu(tactical().perfect(), np.random.default_rng(0))
    got = imu.measure(*slave_true_increments(w, wd, f, DT, M, m))
    ref = integrate_increments(w, f, DT, M)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])


def test_misalignment_and_constant_flexure_rotate_the_increments() -> None:
    w, wd, f = _truth(48)
    mu = np.array([0.01, -0.02, 0.005])
    m = Mounting(MountingConfig(misalignment=tuple(mu), lever_arm_m=(0.0, 0.0, 0.0)),
                 np.random.default_rng(0))
    theta = np.array([2e-3, 0.0, -1e-3])
    ang = np.tile(theta, (49, 1))
    dth, dv = slave_true_increments(w, wd, f, DT, M, m, ang, np.zeros((49, 3)))
    dth_m, dv_m = integrate_increments(w, f, DT, M)
    C_sm = (dcm_from_rotvec(theta) @ dcm_from_rotvec(mu)).T
    np.testing.assert_allclose(dth, dth_m @ C_sm.T, rtol=1e-12, atol=1e-17)
    np.testing.assert_allclose(dv, dv_m @ C_sm.T, rtol=1e-12, atol=1e-15)


def test_flexible_chain_is_reproducible_and_finite() -> None:
    def run(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        m = Mounting(MountingConfig(), rng)
        fl = Flexure(FlexureConfig.flexible(), rng, DT)
        imu = Imu(tactical(), rng)
        out = []
        for step in range(5):
            w, wd, f = _truth(48)
            nz = 1.0 + 0.5 * np.sin(np.arange(49) * DT + step)
            ang, rate = fl.sample(nz)
            out.append(np.hstack(imu.measure(*slave_true_increments(w, wd, f, DT, M, m,
                                                                    ang, rate))))
        return np.vstack(out)

    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.all(np.isfinite(a)) and a.shape == (5 * 24, 6)
    assert math.isfinite(float(np.abs(a).max()))
