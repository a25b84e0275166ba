"""The v1 filter's measurement noise: the message noise plus the station vibration the
master's message does not hold (``measurement_noise``, ``vibration_variance``)."""

from __future__ import annotations

import math

import numpy as np

from alignenv.estimation.nav_filter import (
    NavFilterConfig,
    measurement_noise,
    vibration_variance,
)
from alignenv.nav.rotations import dcm_from_rotvec_batch
from alignenv.sensors.flexure import VibrationBatch, VibrationConfig


def test_without_vibration_R_is_the_message_noise():
    cfg = NavFilterConfig()
    C = dcm_from_rotvec_batch(np.random.default_rng(0).normal(0, 1, (5, 3)))
    np.testing.assert_array_equal(measurement_noise(cfg, C, "velocity"),
                                  np.full((5, 3), cfg.velocity_noise ** 2))
    np.testing.assert_array_equal(measurement_noise(cfg, C, "attitude"),
                                  np.full((5, 3), cfg.attitude_noise ** 2))


def test_vibration_adds_its_variance_rotated_to_ned():
    vib = VibrationConfig.fighter_pylon()
    cfg = NavFilterConfig(vibration=vib)
    ang, vel = vibration_variance(vib)
    # the preset's sums, written out: roll 0.2 and 0.05 mrad, velocity linear_rms / omega_n
    np.testing.assert_allclose(ang[0], 0.2e-3 ** 2 + 0.05e-3 ** 2, rtol=1e-12)
    np.testing.assert_allclose(vel[2], (1.0 / (2 * math.pi * 5.0)) ** 2
                               + (0.5 / (2 * math.pi * 8.0)) ** 2, rtol=1e-12)
    # heading 90 deg: master x (roll) points east, y (pitch) south
    C = dcm_from_rotvec_batch(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2]]))
    Ra = measurement_noise(cfg, C, "attitude")
    np.testing.assert_allclose(Ra[0], cfg.attitude_noise ** 2 + ang, rtol=1e-12)
    np.testing.assert_allclose(Ra[1], cfg.attitude_noise ** 2 + ang[[1, 0, 2]], rtol=1e-9)
    Rv = measurement_noise(cfg, C, "velocity")
    np.testing.assert_allclose(Rv[1], cfg.velocity_noise ** 2 + vel[[1, 0, 2]], rtol=1e-9)


def test_vibration_variance_is_the_truths_stationary_variance():
    """The truth's vibration bank (sensors.flexure.VibrationBatch), 64 stations for 40 s at
    120 Hz: the sample variance of the angle and velocity per axis against
    :func:`vibration_variance`.  The modes' correlation time is 1 / (zeta omega_n) = 1.06 s
    (5 Hz) and 1.0 s (8 Hz), so about 64 x 40 / 2 = 1280 independent samples per axis:
    sampling error of a variance sqrt(2 / 1280) = 4 %; the tolerance is 4 sigma."""
    vib = VibrationConfig.fighter_pylon()
    n, dt = 64, 1.0 / 120.0
    bank = VibrationBatch(vib, n, dt)
    bank.reset(list(range(n)), [np.random.default_rng(500 + i) for i in range(n)])
    ang, vel = [], []
    for _ in range(40 * 5):
        a, _f = bank.sample(24)
        ang.append(a)
        vel.append(np.broadcast_to(bank.velocity[:, None], a.shape).copy())
    A = np.concatenate(ang, axis=1).reshape(-1, 3)
    var_a, var_v = vibration_variance(vib)
    np.testing.assert_allclose(A.var(axis=0), var_a, rtol=4 * math.sqrt(2 / 1280))
    V = np.concatenate([v[:, -1] for v in vel], axis=0)  # one per 0.2 s: the same ~1280
    np.testing.assert_allclose(V.var(axis=0), var_v, rtol=4 * math.sqrt(2 / 1280))
