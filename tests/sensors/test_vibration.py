"""Structural vibration at the slave station (issue 16, Deliver 3, truth side).

Off is bit for bit the station without vibration; a slot of a batch is the N = 1 run of its
seed; the stationary rms of each mode's angle and specific force is the configured one
within a sampling tolerance from the effective number of independent samples; the spectra
peak at the configured frequency; the slave's ideal increments carry the vibration angle's
change and the vibration velocity's change (no drift); bad configurations raise one-line
errors naming the field.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from alignenv.errors import ConfigError
from alignenv.sensors import (
    FlexureBatch,
    FlexureConfig,
    MountingBatch,
    MountingConfig,
    SlaveStation,
    VibrationBatch,
    VibrationConfig,
    VibrationMode,
)

from .helpers import ATOL, DT, RTOL, K, Pipeline, random_truth, stack_truths

PYLON = VibrationConfig.fighter_pylon()


def _still(k: int, omega: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> SimpleNamespace:
    """A base that turns at a constant rate (master axes) with no specific force."""
    return SimpleNamespace(omega_ib_b=np.tile(omega, (k, 1)), omegadot_ib_b=np.zeros((k, 3)),
                           f_b=np.zeros((k, 3)), nz=np.ones(k))


# ------------------------------------------------------------------------- off and batch
@pytest.mark.parametrize("flexure", [FlexureConfig(), FlexureConfig.flexible()],
                         ids=["rigid", "flexible"])
def test_off_is_bitwise_the_station_without_vibration(flexure: FlexureConfig) -> None:
    seeds = [3, 4, 5]
    ref = Pipeline(3, flexure, None)
    off = Pipeline(3, flexure, VibrationConfig.off())
    zero = Pipeline(3, flexure, VibrationConfig(modes=(VibrationMode(5.0, 0.03),)))
    for p in (ref, off, zero):
        p.reset([0, 1, 2], seeds)
    assert off.station.vibration is None and zero.station.vibration is None
    assert off.station.rigid == ref.station.rigid == flexure.is_rigid
    for step in range(3):
        tb = stack_truths([random_truth(100 * step + s, K) for s in seeds])
        want = ref.flat(tb)
        np.testing.assert_array_equal(off.flat(tb), want)
        np.testing.assert_array_equal(zero.flat(tb), want)
        np.testing.assert_array_equal(off.station.flex_angle, ref.station.flex_angle)


def test_off_draws_nothing() -> None:
    rng = np.random.default_rng(1)
    before = rng.bit_generator.state
    VibrationBatch(VibrationConfig.off(), 1, DT).reset([0], [rng])
    assert rng.bit_generator.state == before


@pytest.mark.parametrize("flexure", [FlexureConfig(), FlexureConfig.flexible()],
                         ids=["rigid", "flexible"])
@pytest.mark.parametrize("n", [1, 3, 8])
def test_slot_of_a_batch_is_the_single_run_of_its_seed(n: int, flexure: FlexureConfig) -> None:
    seeds = list(np.random.default_rng(n).permutation(n) + 10)
    batch = Pipeline(n, flexure, PYLON)
    batch.reset(list(range(n)), seeds)
    singles = {s: Pipeline(1, flexure, PYLON) for s in seeds}
    for s, p in singles.items():
        p.reset([0], [s])
    for step in range(3):
        parts = [random_truth(100 * step + s, K if step != 1 else 150) for s in seeds]
        got = batch.flat(stack_truths(parts))
        for i, s in enumerate(seeds):
            one = singles[s]
            np.testing.assert_allclose(got[i], one.flat(stack_truths([parts[i]]))[0],
                                       rtol=RTOL, atol=ATOL)
            for name in ("flex_angle", "vibration_angle", "vibration_velocity",
                         "vibration_accel"):
                np.testing.assert_allclose(getattr(batch.station, name)[i],
                                           getattr(one.station, name)[0], rtol=RTOL, atol=1e-18)


def test_resetting_one_slot_leaves_the_others() -> None:
    cfg = FlexureConfig.flexible()
    seeds = [3, 4, 5, 6]
    a, b = Pipeline(4, cfg, PYLON), Pipeline(4, cfg, PYLON)
    for p in (a, b):
        p.reset([0, 1, 2, 3], seeds)
    tb = stack_truths([random_truth(s, K) for s in seeds])
    a.flat(tb)
    b.flat(tb)
    b.reset([2], [99])
    tb2 = stack_truths([random_truth(50 + s, K) for s in seeds])
    ga, gb = a.flat(tb2), b.flat(tb2)
    for i in (0, 1, 3):
        np.testing.assert_array_equal(ga[i], gb[i])
    one = Pipeline(1, cfg, PYLON)
    one.reset([0], [99], first=stack_truths([random_truth(1099, 1)]))
    # slot 2 restarted: it is the fresh single run of seed 99 (its first row: random_truth(1099))
    one_out = one.flat(stack_truths([random_truth(55, K)]))[0]  # slot 2 (seed 5) rows
    np.testing.assert_allclose(gb[2], one_out, rtol=RTOL, atol=ATOL)


# ------------------------------------------------------------------------- statistics
MODES = [VibrationMode(5.0, 0.03, angular_rms=(0.2e-3, 0.05e-3, 0.1e-3),
                       linear_rms=(0.1, 0.2, 1.0)),
         VibrationMode(8.0, 0.02, angular_rms=(0.05e-3, 0.2e-3, 0.05e-3),
                       linear_rms=(0.3, 0.1, 0.5))]
N_MC, T_MC = 32, 60.0


def _run(mode: VibrationMode, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Angle and specific force (N_MC, K, 3) of one mode over T_MC, stationary start."""
    vb = VibrationBatch(VibrationConfig(modes=(mode,)), N_MC, DT)
    vb.reset(range(N_MC), [np.random.default_rng([seed, i]) for i in range(N_MC)])
    k = int(T_MC / DT)
    angle, accel = vb.sample(k)
    return angle[:, :-1], accel[:, :-1]


def _rms_tolerance(mode: VibrationMode, n_samples: float) -> float:
    """Relative 4-sigma tolerance of an rms estimated from Gaussian stationary samples of
    a lightly damped mode: var(s^2) = 2 sigma^4 / n_eff with n_eff = T / int(rho^2) and
    int rho^2 dtau = 1 / (2 zeta omega_n) for rho = exp(-zeta w t) cos(w_d t); so
    std(s) / sigma = 1 / sqrt(2 n_eff)."""
    n_eff = n_samples * DT * 2.0 * mode.damping * mode.omega_n
    return 4.0 / math.sqrt(2.0 * n_eff)


@pytest.mark.parametrize("mode", MODES, ids=["5Hz", "8Hz"])
def test_stationary_rms_matches_the_configured_amplitudes(mode: VibrationMode) -> None:
    angle, accel = _run(mode)
    tol = _rms_tolerance(mode, N_MC * angle.shape[1])
    assert tol < 0.06
    rms_angle = np.sqrt((angle**2).mean(axis=(0, 1)))
    np.testing.assert_allclose(rms_angle, mode.angular_rms, rtol=tol)
    # The specific force is the forward difference of the velocity channel: its exact
    # stationary rms is sqrt(2 (1 - Phi_00)) / (omega_n dt) times linear_rms, to leading
    # order 1 - zeta omega_n dt / 3 - (omega_n dt)^2 / 24 (0.5 % and 1.0 % low at 5 and
    # 8 Hz, 120 Hz) -- checked against both.
    vb = VibrationBatch(VibrationConfig(modes=(mode,)), 1, DT)
    phi00 = vb._bank.Phi[3, 0, 0]
    factor = math.sqrt(2.0 * (1.0 - phi00)) / (mode.omega_n * DT)
    x = mode.omega_n * DT
    assert 0.985 < factor < 1.0
    assert abs(factor - (1.0 - mode.damping * x / 3.0 - x**2 / 24.0)) < 5e-4
    rms_accel = np.sqrt((accel**2).mean(axis=(0, 1)))
    np.testing.assert_allclose(rms_accel, factor * np.asarray(mode.linear_rms), rtol=tol)
    np.testing.assert_allclose(rms_accel, mode.linear_rms, rtol=tol + (1.0 - factor))


def test_modes_add_and_axes_are_independent() -> None:
    """Two modes together: the variances add; different axes are uncorrelated."""
    vb = VibrationBatch(VibrationConfig(modes=tuple(MODES)), N_MC, DT)
    vb.reset(range(N_MC), [np.random.default_rng([5, i]) for i in range(N_MC)])
    angle, _ = vb.sample(int(T_MC / DT))
    want = np.sqrt(sum(np.asarray(m.angular_rms) ** 2 for m in MODES))
    tol = _rms_tolerance(MODES[0], N_MC * angle.shape[1])
    np.testing.assert_allclose(np.sqrt((angle**2).mean(axis=(0, 1))), want, rtol=tol)
    c = np.corrcoef(angle.reshape(-1, 3).T)
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 0.1)


@pytest.mark.parametrize("mode", MODES, ids=["5Hz", "8Hz"])
def test_spectrum_peaks_at_the_configured_frequency(mode: VibrationMode) -> None:
    signal = pytest.importorskip("scipy.signal")
    angle, accel = _run(mode, seed=1)
    nperseg = 2048
    df = 1.0 / (nperseg * DT)  # 0.059 Hz resolution
    f, p_angle = signal.welch(angle, fs=1.0 / DT, nperseg=nperseg, axis=1)
    _, p_accel = signal.welch(accel, fs=1.0 / DT, nperseg=nperseg, axis=1)
    # the angle (a displacement) peaks at f_n sqrt(1 - 2 zeta^2), the specific force
    # (a derivative of the velocity channel) at f_n; within two bins (the Hann window's
    # main lobe; the half-power half-width zeta f_n is 0.15-0.16 Hz)
    peak_angle = f_peak = mode.frequency_hz * math.sqrt(1.0 - 2.0 * mode.damping**2)
    for a in range(3):
        assert abs(f[np.argmax(p_angle[..., a].mean(axis=0))] - peak_angle) <= 2 * df
        assert abs(f[np.argmax(p_accel[..., a].mean(axis=0))] - mode.frequency_hz) <= 2 * df
    # and the PSD integrates to the variance (one-sided Welch)
    var = p_angle.mean(axis=0).sum(axis=0) * (f[1] - f[0])
    np.testing.assert_allclose(np.sqrt(var), mode.angular_rms, rtol=0.1)
    assert f_peak < mode.frequency_hz


# ------------------------------------------------------------------------- consistency
ANGULAR_ONLY = VibrationConfig(modes=tuple(
    VibrationMode(m.frequency_hz, m.damping, angular_rms=m.angular_rms) for m in MODES))
LINEAR_ONLY = VibrationConfig(modes=tuple(
    VibrationMode(m.frequency_hz, m.damping, linear_rms=m.linear_rms) for m in MODES))


@pytest.mark.parametrize("omega", [(0.0, 0.0, 0.0), (0.3, -0.1, 0.05)], ids=["still", "turn"])
def test_angular_increments_are_the_angle_change_plus_the_base_rotation(omega) -> None:
    """Per step (substeps 1) the slave's ideal dtheta is C_sm (omega dt + theta_{j+1} -
    theta_j) to first order in the mrad-sized angle (the neglected rotation of the step's
    vector by -theta_j is bounded by |theta_j| |omega dt + d theta_j|), across batch
    boundaries (the station's rate correction); over the whole run the sum is
    C_sm (omega T + theta_end - theta_0)."""
    seed, batches, k = 4, 10, K
    p = Pipeline(1, FlexureConfig(), ANGULAR_ONLY, sub=1, lever_arm=False)
    p.reset([0], [seed], first=stack_truths([_still(1, omega)]))
    theta = [p.station.flex_angle[0].copy()]
    dth = []
    for _ in range(batches):
        _, _, d_s, _, _, _ = p.step(stack_truths([_still(k, omega)]))
        dth.append(d_s[0])
        theta.append(p.station.flex_angle[0].copy())
    dth = np.concatenate(dth)
    # every row's angle from a twin of the slot's vibration (the same stream, one call)
    twin = VibrationBatch(ANGULAR_ONLY, 1, DT)
    twin.reset([0], [np.random.default_rng([seed, 7])])
    th, _ = twin.sample(batches * k)
    th = th[0]
    np.testing.assert_allclose(th[::k], np.array(theta), rtol=1e-12, atol=1e-18)
    C = p.mount.C_ms_true[0]
    w = np.asarray(omega)
    step = w * DT + np.diff(th, axis=0)  # (batches k, 3) master axes
    bound = np.linalg.norm(th[:-1], axis=1) * np.linalg.norm(step, axis=1)
    err = np.linalg.norm(dth - step @ C, axis=1)
    assert np.all(err <= 1.001 * bound + 1e-15)
    assert np.max(np.linalg.norm(np.diff(th, axis=0), axis=1)) > 20 * np.max(err)
    total = (w * batches * k * DT + th[-1] - th[0]) @ C
    np.testing.assert_allclose(dth.sum(axis=0), total, rtol=0, atol=1.001 * bound.sum() + 1e-15)


def test_delta_v_carries_the_vibration_velocity_change_without_drift() -> None:
    """No base motion: at every batch end over 60 s the slave's summed ideal dv is
    exactly C_sm (u_now - u_0) plus the Adams-Bashforth boundary term
    C_sm (a_{K-1} - a_0) dt / 2 (the specific force of the second-to-last and the first
    row), so it never drifts from the vibration velocity's change by more than
    dt max|a| (a random walk from sampling a white-noise-driven acceleration would)."""
    p = Pipeline(1, FlexureConfig(), LINEAR_ONLY, sub=2, lever_arm=False)
    p.reset([0], [11], first=stack_truths([_still(1)]))
    assert not np.any(p.station.vibration_angle)
    u0 = p.station.vibration_velocity[0].copy()
    C = p.mount.C_ms_true[0]
    a0_s = p.station.vibration_accel[0] @ C
    dv_sum, a_max = np.zeros(3), np.linalg.norm(a0_s)
    worst, moved = 0.0, 0.0
    for _ in range(int(60.0 / (K * DT))):
        _, _, _, dv, _, f_s = p.step(stack_truths([_still(K)]))
        dv_sum += dv[0].sum(axis=0)
        a_max = max(a_max, float(np.linalg.norm(f_s[0], axis=1).max()))
        du_s = (p.station.vibration_velocity[0] - u0) @ C
        np.testing.assert_allclose(dv_sum, du_s + 0.5 * DT * (f_s[0, -2] - a0_s),
                                   rtol=0, atol=1e-13)
        worst = max(worst, float(np.linalg.norm(dv_sum - du_s)))
        moved = max(moved, float(np.linalg.norm(du_s)))
    assert worst <= DT * a_max
    assert moved > 3 * worst


def test_vibration_rotates_the_slave_and_adds_to_the_flexure_angle() -> None:
    """With flexure and vibration on, flex_angle is the flexure's angle plus the
    vibration's (twins of both streams)."""
    flex = FlexureConfig.flexible()
    p = Pipeline(1, flex, PYLON)
    p.reset([0], [21])
    parts = [random_truth(300 + j, K) for j in range(3)]
    for part in parts:
        p.step(stack_truths([part]))
    rng = np.random.default_rng(21)
    MountingBatch(MountingConfig(), 1).reset([0], [rng])
    fb = FlexureBatch(flex, 1, DT)
    fb.reset([0], [rng])
    vb = VibrationBatch(PYLON, 1, DT)
    vb.reset([0], [np.random.default_rng([21, 7])])
    nz = np.concatenate([random_truth(1021, 1).nz] + [q.nz for q in parts])
    want = fb.angles(nz[None])[0, -1] + vb.sample(3 * K)[0][0, -1]
    np.testing.assert_allclose(p.station.flex_angle[0], want, rtol=1e-12, atol=1e-18)


# ------------------------------------------------------------------------- validation
@pytest.mark.parametrize("make, field", [
    (lambda: VibrationMode(0.0, 0.03), "frequency_hz"),
    (lambda: VibrationMode(float("nan"), 0.03), "frequency_hz"),
    (lambda: VibrationMode(5.0, 0.0), "damping"),
    (lambda: VibrationMode(5.0, 2.0), "damping"),
    (lambda: VibrationMode(5.0, 0.03, angular_rms=(1e-3, 0.0)), "angular_rms"),
    (lambda: VibrationMode(5.0, 0.03, angular_rms=(-1e-3, 0.0, 0.0)), "angular_rms"),
    (lambda: VibrationMode(5.0, 0.03, angular_rms=(0.1, 0.0, 0.0)), "angular_rms"),
    (lambda: VibrationMode(5.0, 0.03, linear_rms=("1", 0.0, 0.0)), "linear_rms"),
    (lambda: VibrationMode(5.0, 0.03, linear_rms=(float("inf"), 0.0, 0.0)), "linear_rms"),
    (lambda: VibrationConfig(modes=[VibrationMode(5.0, 0.03)]), "modes"),
    (lambda: VibrationConfig(modes=(5.0,)), "modes"),
    (lambda: VibrationConfig(modes=(VibrationMode(5.0, 0.03),) * 17), "modes"),
    (lambda: VibrationBatch(VibrationConfig(modes=(VibrationMode(40.0, 0.03, (1e-4,) * 3),)),
                            1, DT), "frequency_hz"),
    (lambda: VibrationBatch(PYLON, 0, DT), "n"),
    (lambda: VibrationBatch(PYLON, 1, -1.0), "dt"),
    (lambda: VibrationBatch(FlexureConfig(), 1, DT), "config"),
])
def test_bad_configs_raise_one_line_errors(make, field: str) -> None:
    with pytest.raises(ConfigError) as exc:
        make()
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{field}=") and "allowed:" in msg


def test_presets() -> None:
    assert VibrationConfig.off().is_off and VibrationConfig().is_off
    assert not PYLON.is_off
    for m in PYLON.modes:
        assert 1.0 <= m.frequency_hz <= 10.0 and 0.02 <= m.damping <= 0.05
    with pytest.raises(ValueError, match="vibration.n"):
        SlaveStation(MountingBatch(MountingConfig(), 2), None, DT, VibrationBatch(PYLON, 3, DT))
