"""Wing flexure: exact discretization, stationary statistics, autocorrelation, spectrum, droop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.signal import welch

from alignenv.errors import ConfigError
from alignenv.sensors import Flexure, FlexureConfig, gm2_discrete

Z = 4.5
DT = 1.0 / 240.0


def _A(wn: float, z: float) -> np.ndarray:
    return np.array([[0.0, 1.0], [-wn**2, -2 * z * wn]])


@pytest.mark.parametrize(("wn", "zeta"), [(2.5, 1.0), (0.1, 1.0), (2 * math.pi * 2, 0.1),
                                          (30.0, 0.7)])
def test_exact_discretization(wn: float, zeta: float) -> None:
    sigma = 1e-3
    Phi, Qd = gm2_discrete(wn, zeta, sigma, DT)
    np.testing.assert_allclose(Phi, expm(_A(wn, zeta) * DT), rtol=1e-12, atol=1e-15)
    # Q_d = int_0^dt e^{As} G q G^T e^{A^T s} ds by adaptive quadrature
    q = 4 * zeta * wn**3 * sigma**2
    Gq = np.array([[0.0, 0.0], [0.0, q]])
    A = _A(wn, zeta)
    ref, _ = quad_vec(lambda s: expm(A * s) @ Gq @ expm(A * s).T, 0.0, DT, epsabs=0,
                      epsrel=1e-12)
    np.testing.assert_allclose(Qd, ref, rtol=1e-8, atol=1e-30)
    # stationarity: P = Phi P Phi^T + Q_d with P = diag(sigma^2, wn^2 sigma^2)
    P = np.diag([sigma**2, (wn * sigma) ** 2])
    np.testing.assert_allclose(Phi @ P @ Phi.T + Qd, P, rtol=1e-9, atol=1e-12 * P.max())


def _ensemble(cfg: FlexureConfig, k: int, n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """Dynamic (angle, rate) at step 0 and step k for n independent episodes."""
    fl = Flexure(cfg, np.random.default_rng(0), DT)
    x0, xk = [], []
    for s in range(n):
        fl.reset(np.random.default_rng(s))
        ang, rate = fl.sample(np.ones(k + 1))
        x0.append(np.stack([ang[0], rate[0]]))
        xk.append(np.stack([ang[-1], rate[-1]]))
    return np.array(x0), np.array(xk)  # (n, 2, 3)


def test_stationary_variance_and_autocorrelation() -> None:
    """Across 3000 episodes: Var(theta) = sigma^2, Var(theta') = (wn sigma)^2, and
    Corr(theta_0, theta_k) = R(k dt) of the 2nd-order system.

    Bounds: sample variance rel. std sqrt(2/n); the mean of products of
    correlated unit normals has std sqrt((1 + rho^2)/n).
    """
    sig = np.array([1e-3, 0.5e-3, 2e-3])
    wn = np.array([2 * math.pi * 2, 3.0, 2.5])
    zeta = np.array([0.1, 0.5, 1.0])
    cfg = FlexureConfig(sigma=tuple(sig), natural_frequency=tuple(wn), damping=tuple(zeta))
    k = 30  # 0.125 s
    x0, xk = _ensemble(cfg, k)
    n = x0.shape[0]
    for name, std in (("angle", sig), ("rate", wn * sig)):
        i = 0 if name == "angle" else 1
        v = xk[:, i, :].var(axis=0) / std**2
        assert np.all(np.abs(v - 1) < Z * math.sqrt(2 / n)), (name, v)
    tau = k * DT
    wd = wn * np.sqrt(np.clip(1 - zeta**2, 0, None))
    under = np.exp(-zeta * wn * tau) * (np.cos(wd * tau)
                                        + zeta / np.sqrt(np.clip(1 - zeta**2, 1e-300, None))
                                        * np.sin(wd * tau))
    crit = np.exp(-wn * tau) * (1 + wn * tau)
    rho = np.where(zeta < 1, under, crit)
    est = np.mean(x0[:, 0, :] * xk[:, 0, :], axis=0) / sig**2
    assert np.all(np.abs(est - rho) < Z * np.sqrt((1 + rho**2) / n)), (est, rho)


def test_spectral_peak_near_natural_frequency() -> None:
    """Welch PSD of a long run peaks at the resonance f_n sqrt(1 - 2 zeta^2).

    f_n = 2 Hz, zeta = 0.1: resonance 1.980 Hz, half-power width 2 zeta f_n =
    0.4 Hz.  With 2000 s of data and 8192-point segments (0.029 Hz bins, ~117
    averages, 9 % PSD scatter), a bin 0.1 Hz off the peak is already 20 %
    lower, so the estimated peak lies within 0.1 Hz.  The integral of the PSD
    recovers the variance within 5 % (GM correlation time ~0.8 s: L/tau ~ 2500).
    """
    fn, zeta, sigma = 2.0, 0.1, 1e-3
    cfg = FlexureConfig(sigma=(sigma,) * 3, natural_frequency=(2 * math.pi * fn,) * 3,
                        damping=(zeta,) * 3)
    fl = Flexure(cfg, np.random.default_rng(42), DT)
    ang, _ = fl.sample(np.ones(int(2000 / DT) + 1))
    f, pxx = welch(ang, fs=1 / DT, nperseg=8192, axis=0)
    f_res = fn * math.sqrt(1 - 2 * zeta**2)
    for a in range(3):
        assert abs(f[np.argmax(pxx[:, a])] - f_res) < 0.1
        var = np.sum(pxx[:, a]) * (f[1] - f[0])
        assert var == pytest.approx(sigma**2, rel=0.05)


def test_quasi_static_droop_and_rate() -> None:
    cfg = FlexureConfig(droop_per_g=(-1e-3, 2e-4, 0.0))
    fl = Flexure(cfg, np.random.default_rng(0), DT)
    t = np.arange(241) * DT
    nz = 1.0 + 2.0 * np.sin(2 * math.pi * 0.5 * t)
    nzd = 2.0 * 2 * math.pi * 0.5 * np.cos(2 * math.pi * 0.5 * t)
    ang, rate = fl.sample(nz, nz_rate=nzd)
    np.testing.assert_allclose(ang, np.outer(nz - 1, cfg.droop_per_g), rtol=0, atol=1e-18)
    np.testing.assert_allclose(rate, np.outer(nzd, cfg.droop_per_g), rtol=0, atol=1e-18)
    assert np.all(ang[:, 2] == 0)
    # default rate: numpy.gradient of nz (central differences inside): error <= |k| max|nz'''|
    # dt^2 / 6 with max|nz'''| = 2 pi^3 for nz = 1 + 2 sin(pi t)
    _, rate2 = Flexure(cfg, np.random.default_rng(0), DT).sample(nz)
    bound = 1e-3 * 2 * math.pi**3 * DT**2 / 6
    np.testing.assert_allclose(rate2[1:-1, 0], rate[1:-1, 0], rtol=0, atol=1.01 * bound)


def test_rigid_default_and_flexible_config() -> None:
    assert FlexureConfig().is_rigid
    ang, rate = Flexure(FlexureConfig(), np.random.default_rng(0), DT).sample(np.full(25, 3.0))
    assert not ang.any() and not rate.any()
    flex = FlexureConfig.flexible()
    assert not flex.is_rigid
    assert flex.droop_per_g[0] == pytest.approx(-1e-3)
    # PSINS tau = [0.5, 0.4, 10] s in right-forward-up axes -> roll 0.4 s, pitch 0.5 s, yaw 10 s
    np.testing.assert_allclose(flex.natural_frequency, [1 / 0.4, 1 / 0.5, 1 / 10])
    assert flex.damping == (1.0, 1.0, 1.0)


def test_batches_line_up_and_same_seed_same_bits() -> None:
    cfg = FlexureConfig.flexible()
    nz = 1.0 + 0.5 * np.sin(np.arange(97) * 0.05)
    a = Flexure(cfg, np.random.default_rng(3), DT)
    ang_one, rate_one = a.sample(nz)
    b = Flexure(cfg, np.random.default_rng(3), DT)
    parts = [b.sample(nz[i:i + 25], nz_rate=np.gradient(nz, DT)[i:i + 25]) for i in (0, 24, 48, 72)]
    # shared boundary samples coincide, and the dynamic part is split-invariant
    for p, q in zip(parts[:-1], parts[1:], strict=True):
        np.testing.assert_array_equal(p[0][-1], q[0][0])
    dyn_one = ang_one - np.outer(nz - 1, cfg.droop_per_g)
    dyn_parts = np.vstack([parts[0][0]] + [p[0][1:] for p in parts[1:]]) - np.outer(
        nz - 1, cfg.droop_per_g)
    np.testing.assert_allclose(dyn_parts, dyn_one, rtol=1e-10, atol=1e-18)
    c = Flexure(cfg, np.random.default_rng(3), DT)
    assert np.array_equal(c.sample(nz)[0], ang_one)
    d = Flexure(cfg, np.random.default_rng(4), DT)
    assert not np.array_equal(d.sample(nz)[0], ang_one)
    del rate_one


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"damping": (0.0, 1.0, 1.0)}, "damping"), ({"sigma": (-1.0, 0.0, 0.0)}, "sigma"),
     ({"natural_frequency": (1.0, 1.0)}, "natural_frequency"),
     ({"droop_per_g": (float("inf"), 0.0, 0.0)}, "droop_per_g")],
)
def test_bad_flexure_config_names_the_field(kwargs, field) -> None:
    with pytest.raises(ConfigError, match=field):
        FlexureConfig(**kwargs)
    with pytest.raises(ConfigError, match="dt"):
        Flexure(FlexureConfig(), np.random.default_rng(0), 0.0)
