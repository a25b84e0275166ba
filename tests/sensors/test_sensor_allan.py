"""Allan deviation of a long stationary IMU output recovers the configured noise terms.

Design: rate 10 Hz, 30 000 s (3e5 samples, 3 axes).  The terms are separated
in cluster time so each is identifiable: white noise dominates below 1 s, the
Gauss-Markov bias (correlation time T) has its ADEV peak at 1.89 T.  The two
magnitudes are recovered by a weighted linear least-squares fit of
AVAR(tau) = N^2 / tau + s^2 g(tau / T) (linear in N^2 and s^2) over
tau <= 20 T.  Precision: at cluster time tau the overlapping AVAR of a run of
length L has relative standard error about sqrt(2 tau / L) (fewer than L/tau
independent clusters); at the GM peak (tau = 38 s for T = 20 s) that is
sqrt(76 / 3e4) = 5 % per axis, 2.9 % averaged over 3 axes, i.e. 1.5 % on the
deviation -- a 10 % tolerance is more than 6 standard errors.  (Checked
empirically: over 12 seeds the fitted gyro sigma scatters by 1.4 % rms, mean
bias < 0.1 %.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignenv.sensors import (
    Imu,
    ImuErrorModel,
    TriadErrors,
    allan_deviation,
    gauss_markov_avar,
    white_noise_avar,
)
from alignenv.sensors.allan import GM_PEAK_ADEV_RATIO, GM_PEAK_TAU_RATIO

RATE = 10.0
N = 300_000


def _fit(tau: np.ndarray, avar: np.ndarray, corr_time: float) -> tuple[float, float]:
    A = np.stack([1.0 / tau, gauss_markov_avar(1.0, corr_time, tau)], axis=1)
    w = 1.0 / avar  # relative-error weights
    coef, *_ = np.linalg.lstsq(A * w[:, None], avar * w, rcond=None)
    return math.sqrt(coef[0]), math.sqrt(coef[1])


@pytest.fixture(scope="module")
def stationary_run() -> tuple[ImuErrorModel, np.ndarray, np.ndarray]:
    model = ImuErrorModel(
        gyro=TriadErrors("gyro", noise_density=1e-4, bias_instability_sigma=8e-5,
                         bias_correlation_time=20.0, bias_sigma=1e-3),
        accel=TriadErrors("accel", noise_density=3e-4, bias_instability_sigma=2e-4,
                          bias_correlation_time=15.0, bias_sigma=1e-2),
    )
    imu = Imu(model, np.random.default_rng(2024), rate_hz=RATE)
    z = np.zeros((N, 3))
    g, a = imu.measure(z, z)
    return model, g, a


@pytest.mark.parametrize("family", ["gyro", "accel"])
def test_allan_recovers_noise_density_and_bias_instability(stationary_run, family) -> None:
    model, g, a = stationary_run
    cfg = getattr(model, family)
    y = g if family == "gyro" else a
    tau, adev = allan_deviation(y, 1.0 / RATE)
    avar = (adev**2).mean(axis=1)
    keep = tau <= 20 * cfg.bias_correlation_time
    nd, s = _fit(tau[keep], avar[keep], cfg.bias_correlation_time)
    assert nd == pytest.approx(cfg.noise_density, rel=0.10)
    assert s == pytest.approx(cfg.bias_instability_sigma, rel=0.10)
    # ARW / VRW read directly off the curve at tau = 1 s, where the GM part is
    # below 1 % of the variance: ADEV(1 s) = N.
    i1 = int(np.argmin(np.abs(tau - 1.0)))
    assert adev[i1].mean() == pytest.approx(cfg.noise_density, rel=0.10)
    # The measured curve follows the model within 10 % up to tau = 5 T, where the
    # ADEV's relative standard error is at most sqrt(2 * 5T / L / 3) / 2 = 2.4 % (T = 20 s):
    # 10 % is 4 standard errors.  (Beyond, at 20 T, it grows to 4.7 %: not checked point-wise.)
    near = tau <= 5 * cfg.bias_correlation_time
    model_adev = np.sqrt(white_noise_avar(cfg.noise_density, tau[near])
                         + gauss_markov_avar(cfg.bias_instability_sigma,
                                             cfg.bias_correlation_time, tau[near]))
    assert np.all(np.abs(np.sqrt(avar[near]) / model_adev - 1) < 0.10)


def test_constant_bias_is_invisible_and_white_noise_slope() -> None:
    imu = Imu(ImuErrorModel(gyro=TriadErrors("gyro", bias_sigma=1.0, noise_density=1e-3)),
              np.random.default_rng(1), rate_hz=100.0)
    g, _ = imu.measure(np.zeros((100_000, 3)), np.zeros((100_000, 3)))
    tau, adev = allan_deviation(g, 0.01, m=np.array([1, 10, 100]))
    # white noise: ADEV = N / sqrt(tau) regardless of the (large) constant bias;
    # relative standard error at m=100: sqrt(2*100/1e5)/2 = 2.2 % per axis
    np.testing.assert_allclose(adev.mean(axis=1), 1e-3 / np.sqrt(tau), rtol=0.05)


def test_gauss_markov_peak_constants() -> None:
    x = np.linspace(0.5, 5.0, 200_001)
    ad = np.sqrt(gauss_markov_avar(1.0, 1.0, x))
    i = int(np.argmax(ad))
    assert x[i] == pytest.approx(GM_PEAK_TAU_RATIO, abs=1e-4)
    assert ad[i] == pytest.approx(GM_PEAK_ADEV_RATIO, abs=1e-9)
