"""IMU error model: per-episode draws, measurement equation, reproducibility, validation.

Statistical checks use n independent episodes (seeds); bounds are 4.5 standard
errors of the statistic for that n (two-sided false-alarm probability about
7e-6 per check), derived in the comment next to each bound.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from alignenv.errors import ConfigError
from alignenv.sensors import (
    PRESETS,
    TERMS,
    Imu,
    ImuErrorModel,
    TriadErrors,
    cone_axes,
    lipton1967,
    navigation,
    perfect,
    preset,
    tactical,
)

N_SEEDS = 2000
Z = 4.5  # standard errors allowed


def _draws(model: ImuErrorModel, n: int = N_SEEDS, seed0: int = 0) -> list[Imu]:
    return [Imu(model, np.random.default_rng(seed0 + s)) for s in range(n)]


@pytest.fixture(scope="module")
def tactical_imus() -> list[Imu]:
    return _draws(tactical())


def _rng_inc(n: int = 24, seed: int = 99) -> tuple[np.ndarray, np.ndarray]:
    r = np.random.default_rng(seed)
    return r.normal(0.0, 5e-3, (n, 3)), r.normal(0.0, 0.1, (n, 3))


# ---------------------------------------------------------------- exactness

@pytest.mark.parametrize("name", sorted(PRESETS))
def test_all_errors_off_reproduces_truth_exactly(name: str) -> None:
    imu = Imu(preset(name).perfect(), np.random.default_rng(3))
    dth, dv = _rng_inc()
    g, a = imu.measure(dth, dv)
    assert np.array_equal(g, dth) and np.array_equal(a, dv)


def test_measurement_equation_term_by_term() -> None:
    """Each deterministic term enters exactly as eq. 2.4-55 and the cone model say."""
    base = tactical()
    dth, dv = _rng_inc()
    dt = 1.0 / 120.0
    # bias only: y = x + a0 dt
    imu = Imu(base.only("bias"), np.random.default_rng(5))
    g, a = imu.measure(dth, dv)
    np.testing.assert_allclose(g - dth, np.broadcast_to(imu.errors.gyro_bias * dt, g.shape),
                               rtol=0, atol=1e-18)
    np.testing.assert_allclose(a - dv, np.broadcast_to(imu.errors.accel_bias * dt, a.shape),
                               rtol=0, atol=1e-16)
    # scale factor only: y = (1 + Delta a1) x
    imu = Imu(base.only("scale_factor"), np.random.default_rng(5))
    g, a = imu.measure(dth, dv)
    np.testing.assert_allclose(g, dth * (1.0 + imu.errors.gyro_scale_factor), rtol=1e-15)
    np.testing.assert_allclose(a, dv * (1.0 + imu.errors.accel_scale_factor), rtol=1e-15)
    # axis only: y_i = u_i . x
    imu = Imu(base.only("axis"), np.random.default_rng(5))
    g, a = imu.measure(dth, dv)
    np.testing.assert_allclose(g, dth @ imu.errors.gyro_axes.T, rtol=1e-14, atol=1e-20)
    np.testing.assert_allclose(a, dv @ imu.errors.accel_axes.T, rtol=1e-14, atol=1e-18)
    # all constants together, in the order the model states
    imu = Imu(base.only("bias", "scale_factor", "axis"), np.random.default_rng(5))
    e = imu.errors
    g, _ = imu.measure(dth, dv)
    expect = (dth @ e.gyro_axes.T) * (1 + e.gyro_scale_factor) + e.gyro_bias * dt
    np.testing.assert_allclose(g, expect, rtol=1e-13, atol=1e-18)


# ---------------------------------------------------------------- statistics

def test_bias_and_scale_factor_statistics(tactical_imus: list[Imu]) -> None:
    m = tactical()
    for fam, cfg in (("gyro", m.gyro), ("accel", m.accel)):
        b = np.array([getattr(i.errors, fam).bias for i in tactical_imus]).ravel()
        s = np.array([getattr(i.errors, fam).scale_factor for i in tactical_imus]).ravel()
        n = b.size  # 3 independent instruments per seed
        for x, sig in ((b, cfg.bias_sigma), (s, cfg.scale_factor_sigma)):
            # mean of n normals: std sigma/sqrt(n); sample variance: rel. std sqrt(2/(n-1)).
            assert abs(x.mean()) < Z * sig / math.sqrt(n)
            assert abs(x.var(ddof=1) / sig**2 - 1.0) < Z * math.sqrt(2.0 / (n - 1))
            # and the draws are normal
            assert stats.kstest(x / sig, "norm").pvalue > 1e-4


@pytest.mark.parametrize("dist", ["rayleigh", "half_normal", "uniform", "fixed"])
def test_sensitive_axis_tilt_rms_and_distribution(dist: str) -> None:
    rms = 0.5e-3
    model = ImuErrorModel(gyro=TriadErrors("gyro", axis_rms=rms, axis_distribution=dist),
                          accel=TriadErrors("accel", axis_rms=rms, axis_distribution=dist))
    imus = _draws(model)
    alpha = np.array([[i.errors.gyro.axis_tilt, i.errors.accel.axis_tilt] for i in imus]).ravel()
    n = alpha.size
    a2 = (alpha / rms) ** 2
    # Var(alpha^2)/rms^4: rayleigh -> Exp(1): 1; half-normal -> chi2_1: 2; uniform 3U^2: 0.8.
    var_a2 = {"rayleigh": 1.0, "half_normal": 2.0, "uniform": 0.8, "fixed": 0.0}[dist]
    if dist == "fixed":
        assert np.array_equal(alpha, np.full(n, rms))
    else:
        assert abs(a2.mean() - 1.0) < Z * math.sqrt(var_a2 / n)
        ref = {"rayleigh": stats.rayleigh(scale=rms / math.sqrt(2)),
               "half_normal": stats.halfnorm(scale=rms),
               "uniform": stats.uniform(0, math.sqrt(3) * rms)}[dist]
        assert stats.kstest(alpha, ref.cdf).pvalue > 1e-4
    assert np.all(alpha >= 0)


def test_cone_geometry_is_exact_and_azimuth_uniform(tactical_imus: list[Imu]) -> None:
    e, p, q = np.eye(3), np.eye(3)[[1, 2, 0]], np.eye(3)[[2, 0, 1]]
    tilt_err, az_err, az = 0.0, 0.0, []
    for imu in tactical_imus:
        for d in (imu.errors.gyro, imu.errors.accel):
            u = d.axes
            assert np.allclose(np.linalg.norm(u, axis=1), 1.0, rtol=0, atol=2e-16)
            # angle between true and nominal axis, precise for small angles
            ang = np.arctan2(np.linalg.norm(np.cross(u, e), axis=1), np.sum(u * e, axis=1))
            tilt_err = max(tilt_err, float(np.max(np.abs(ang - d.axis_tilt) / d.axis_tilt)))
            rec = np.mod(np.arctan2(np.sum(u * q, axis=1), np.sum(u * p, axis=1)), 2 * np.pi)
            dif = np.abs(np.angle(np.exp(1j * (rec - d.axis_azimuth))))
            az_err = max(az_err, float(np.max(dif * d.axis_tilt)))
            az.extend(rec)
    assert tilt_err < 1e-12  # the drawn alpha_sa IS the angle (to rounding)
    assert az_err < 1e-15  # azimuth recovered (times alpha: tangential displacement)
    assert stats.kstest(np.array(az) / (2 * np.pi), "uniform").pvalue > 1e-4


def test_cone_axes_known_values() -> None:
    a = np.array([0.1, 0.2, 0.3])
    u = cone_axes(a, np.array([0.0, math.pi / 2, math.pi]))
    # x axis tilted towards +y, y axis towards +x (q_y = x), z axis towards -x (p_z = x)
    np.testing.assert_allclose(u[0], [math.cos(0.1), math.sin(0.1), 0.0], atol=1e-16)
    np.testing.assert_allclose(u[1], [math.sin(0.2), math.cos(0.2), 0.0], atol=1e-16)
    np.testing.assert_allclose(u[2], [-math.sin(0.3), 0.0, math.cos(0.3)], atol=1e-16)


# ---------------------------------------------------------------- noise / GM / quantization

def test_white_noise_increment_std() -> None:
    m = tactical().only("noise")
    imu = Imu(m, np.random.default_rng(11), rate_hz=100.0)
    n = 200_000
    g, a = imu.measure(np.zeros((n, 3)), np.zeros((n, 3)))
    for y, nd in ((g, m.gyro.noise_density), (a, m.accel.noise_density)):
        s2 = y.var(axis=0) / (nd**2 * 0.01)  # expect 1, rel. std sqrt(2/n)
        assert np.all(np.abs(s2 - 1.0) < Z * math.sqrt(2.0 / n))


def test_gauss_markov_bias_stationary_and_correlated() -> None:
    """Across seeds: Var(b_k) = sigma^2 and Corr(b_0, b_k) = exp(-k dt / tau)."""
    cfg = TriadErrors("gyro", bias_instability_sigma=2e-5, bias_correlation_time=0.5)
    model = ImuErrorModel(gyro=cfg)
    k = 60  # 0.5 s at 120 Hz -> rho = exp(-1)
    b0, bk = [], []
    for s in range(N_SEEDS):
        imu = Imu(model, np.random.default_rng(s))
        b0.append(imu.gyro_bias_instability)
        g, _ = imu.measure(np.zeros((k, 3)), np.zeros((k, 3)))
        bk.append(g[-1] * 120.0)  # the last interval's increment / dt is b_k
    b0, bk = np.array(b0).ravel(), np.array(bk).ravel()
    n = b0.size
    assert abs(bk.var() / cfg.bias_instability_sigma**2 - 1) < Z * math.sqrt(2.0 / n)
    rho = float(np.mean(b0 * bk) / cfg.bias_instability_sigma**2)
    # std of the mean of products of unit normals with correlation rho: sqrt((1+rho^2)/n)
    expect = math.exp(-k / 120.0 / 0.5)
    assert abs(rho - expect) < Z * math.sqrt((1 + expect**2) / n)


def test_quantization_carries_the_residual() -> None:
    q = 1e-5
    model = ImuErrorModel(gyro=TriadErrors("gyro", quantization=q),
                          accel=TriadErrors("accel", quantization=1e-3))
    imu = Imu(model, np.random.default_rng(2))
    r = np.random.default_rng(8)
    total_in, total_out, total_naive = np.zeros(3), np.zeros(3), np.zeros(3)
    for _ in range(50):
        x = r.normal(0, 3e-5, (24, 3))
        g, _ = imu.measure(x, x)
        assert np.allclose(g / q, np.round(g / q), rtol=0, atol=1e-6)  # whole LSBs
        total_in += x.sum(0)
        total_out += g.sum(0)
        total_naive += (np.round(x / q) * q).sum(0)
    # with the carry the accumulated error never exceeds half an LSB (plus rounding) ...
    assert np.all(np.abs(total_out - total_in) <= 0.5 * q + 1e-12)
    # ... whereas rounding each sample alone random-walks: std sqrt(1200/12) q = 10 q
    assert np.max(np.abs(total_naive - total_in)) > 2 * q


def test_empty_batch_is_a_no_op() -> None:
    imu = Imu(tactical(), np.random.default_rng(0))
    ref = Imu(tactical(), np.random.default_rng(0))
    g, a = imu.measure(np.zeros((0, 3)), np.zeros((0, 3)))
    assert g.shape == (0, 3) and a.shape == (0, 3)
    x = np.ones((3, 3)) * 1e-3
    assert np.array_equal(imu.measure(x, x)[0], ref.measure(x, x)[0])


@pytest.mark.parametrize("name", ["navigation", "tactical", "psins_tactical", "consumer"])
def test_preset_noise_density_on_the_allan_curve(name: str) -> None:
    """ADEV at tau = 1 s equals ARW / VRW for every preset (white noise dominates there).

    600 s at 120 Hz: the overlapping AVAR at m = 120 has relative standard error about
    sqrt(2 * 1 / 600) = 5.8 % per axis, 3.3 % over 3 axes -> 1.7 % on the deviation;
    the bias-instability contribution at 1 s is below 0.5 % of the variance for all
    presets (K tau / 3 with K^2 = 2 sigma^2 / T).  10 % is > 5 standard errors.
    """
    from alignenv.sensors import allan_deviation

    m = preset(name).only("noise", "bias", "bias_instability")
    imu = Imu(m, np.random.default_rng(17))
    n = 120 * 600
    g, a = imu.measure(np.zeros((n, 3)), np.zeros((n, 3)))
    for y, cfg in ((g, m.gyro), (a, m.accel)):
        _, ad = allan_deviation(y, 1 / 120, m=np.array([120]))
        assert float(np.sqrt(np.mean(ad[0] ** 2))) == pytest.approx(cfg.noise_density, rel=0.10)


def test_saturation_clips_to_range() -> None:
    sat = math.radians(100.0)
    imu = Imu(ImuErrorModel(gyro=TriadErrors("gyro", saturation=sat)), np.random.default_rng(0))
    x = np.array([[math.radians(300) / 120, -math.radians(300) / 120, 0.001]])
    g, _ = imu.measure(x, x)
    np.testing.assert_allclose(g[0], [sat / 120, -sat / 120, 0.001], rtol=1e-15)


# ---------------------------------------------------------------- reproducibility

def _run(model: ImuErrorModel, seed: int) -> tuple[np.ndarray, ...]:
    imu = Imu(model, np.random.default_rng(seed))
    dth, dv = _rng_inc(48)
    g1, a1 = imu.measure(dth[:24], dv[:24])
    g2, a2 = imu.measure(dth[24:], dv[24:])
    return (imu.errors.gyro.axes, imu.errors.accel.bias, g1, a1, g2, a2)


def test_same_seed_same_bits_different_seed_different_errors() -> None:
    for model in (tactical(), navigation(), lipton1967()):
        a, b, c = _run(model, 7), _run(model, 7), _run(model, 8)
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        assert not np.array_equal(a[1], c[1]) or not np.array_equal(a[2], c[2])
    e7 = Imu(tactical(), np.random.default_rng(7)).errors
    e8 = Imu(tactical(), np.random.default_rng(8)).errors
    assert not np.array_equal(e7.gyro_bias, e8.gyro_bias)
    assert not np.array_equal(e7.accel_axes, e8.accel_axes)


def test_reset_draws_a_new_episode_reproducibly() -> None:
    imu = Imu(tactical(), np.random.default_rng(1))
    first = imu.errors.gyro_bias.copy()
    imu.reset(np.random.default_rng(2))
    assert not np.array_equal(first, imu.errors.gyro_bias)
    imu.reset(np.random.default_rng(1))
    assert np.array_equal(first, imu.errors.gyro_bias)


def test_batch_split_invariance() -> None:
    dth, dv = _rng_inc(96)
    one = Imu(tactical(), np.random.default_rng(4)).measure(dth, dv)
    imu = Imu(tactical(), np.random.default_rng(4))
    parts = [imu.measure(dth[i:i + 24], dv[i:i + 24]) for i in range(0, 96, 24)]
    np.testing.assert_allclose(np.vstack([p[0] for p in parts]), one[0], rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(np.vstack([p[1] for p in parts]), one[1], rtol=1e-12, atol=1e-18)


def test_switching_a_term_off_keeps_the_other_realizations() -> None:
    full = Imu(tactical(), np.random.default_rng(21))
    no_noise = Imu(tactical().without("noise"), np.random.default_rng(21))
    assert np.array_equal(full.errors.gyro_bias, no_noise.errors.gyro_bias)
    assert np.array_equal(full.errors.accel_axes, no_noise.errors.accel_axes)
    assert np.array_equal(full.gyro_bias_instability, no_noise.gyro_bias_instability)
    z = np.zeros((24, 3))
    only_noise = Imu(tactical().only("noise"), np.random.default_rng(21))
    g_full, _ = full.measure(z, z)
    g_nn, _ = no_noise.measure(z, z)
    g_on, _ = only_noise.measure(z, z)
    np.testing.assert_allclose(g_full, g_nn + g_on, rtol=1e-12, atol=1e-20)


def test_without_only_and_term_names() -> None:
    m = tactical()
    assert not m.without("noise").gyro.enabled("noise")
    assert not m.without("noise").accel.enabled("noise")
    assert m.without("gyro.noise").accel.enabled("noise")
    only = m.only("bias")
    for t in TERMS:
        assert only.gyro.enabled(t) == (t == "bias")
    for t in TERMS:
        assert not m.perfect().gyro.enabled(t) and not perfect().accel.enabled(t)
    with pytest.raises(ConfigError, match="term"):
        m.without("drift")
    with pytest.raises(ConfigError, match="term"):
        m.without("baro.noise")


def test_lipton1967_preset_numbers() -> None:
    m = lipton1967()
    assert m.accel.bias_sigma == pytest.approx(5e-5 * 9.80665)
    assert m.accel.scale_factor_sigma == 1e-4 and m.accel.axis_rms == 1e-4
    assert not m.accel.enabled("noise") and not m.gyro.enabled("noise")


# ---------------------------------------------------------------- validation

@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"bias_sigma": -1.0}, "gyro.bias_sigma"),
        ({"noise_density": float("nan")}, "gyro.noise_density"),
        ({"scale_factor_sigma": 0.5}, "gyro.scale_factor_sigma"),
        ({"axis_rms": 0.2}, "gyro.axis_rms"),
        ({"axis_distribution": "gaussian"}, "gyro.axis_distribution"),
        ({"bias_correlation_time": 0.0}, "gyro.bias_correlation_time"),
        ({"quantization": -1e-6}, "gyro.quantization"),
        ({"saturation": 0.0}, "gyro.saturation"),
    ],
)
def test_bad_config_names_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")) as ei:
        TriadErrors("gyro", **kwargs)
    assert "allowed" in str(ei.value)
    with pytest.raises(ValueError):  # ConfigError is a ValueError
        replace(tactical().gyro, **kwargs)


def test_bad_imu_arguments() -> None:
    with pytest.raises(ConfigError, match="rate_hz"):
        Imu(tactical(), np.random.default_rng(0), rate_hz=0.0)
    with pytest.raises(ConfigError, match="rng"):
        Imu(tactical(), 0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="accel"):
        ImuErrorModel(accel=TriadErrors("gyro"))
    with pytest.raises(ConfigError, match="preset"):
        preset("hg1700")
    imu = Imu(tactical(), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="dv_true.shape"):
        imu.measure(np.zeros((4, 3)), np.zeros((5, 3)))
