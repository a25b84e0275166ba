"""MasterInsBatch's navigation error dynamics, integrated along the flight (issue 16, v1).

(1) v0's draws and v0's indicated states (no errors given) are unchanged: dv_m0 is drawn
after them; (2) slot i of a batch equals the N = 1 master of its seed, however the samples
are split into calls; (3) with a constant attitude and specific force :meth:`propagate`
is the closed form ``psi_m0 - eps t``, ``dv_m0 + (f x psi_m0 + beta) t - 1/2 (f x eps)
t^2`` (the oracle: the trapezoid is exact there) and matches a strapdown integration of
the biased master IMU; (4) in a turn (rotating C_nm and f_n) it matches a fine-step
integration of the same equations and, to second order in the errors, a strapdown
integration through the turn, where a heading error grows the velocity error with the
turn's horizontal specific force; (5) the indicated states carry the errors given;
(6) :meth:`body_motion` extrapolates the interval means to the sample times with the
documented ``-x'' dt^2 / 3``; (7) bad inputs raise one-line errors, a bad time stays in
its slot.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError
from alignenv.nav.rotations import (
    dcm_from_euler,
    dcm_from_rotvec_batch,
    rotvec_from_dcm_batch,
)
from alignenv.sensors import ImuBatch, MasterIns, MasterInsBatch, MasterInsConfig, preset
from alignenv.units import G0

#: a master with every error term visible over a minute: tactical IMU (1 deg/h, 1 mg)
TACTICAL = MasterInsConfig(level_sigma=2e-4, heading_sigma=2e-3, imu=preset("tactical"),
                           initial_velocity_sigma=0.05)
G_N = np.array([0.0, 0.0, G0])


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-12, atol: float = 1e-18) -> None:
    np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)


def _references(n: int, seed: int = 9) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    C = np.array([dcm_from_euler(*a) for a in rng.uniform(-1.0, 1.0, (n, 3)) * [0.5, 0.2, 3]])
    f = np.array([0.0, 0.0, -G0]) + rng.normal(0.0, 3.0, (n, 3))
    return C, f


def _closed_form(ins: MasterInsBatch, C0: np.ndarray, f0: np.ndarray,
                 t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The oracle for a constant attitude *C0* (N, 3, 3) and NED specific force *f0*
    (N, 3): ``psi = psi_m0 - eps t``, ``dv = dv_m0 + (f x psi_m0 + beta) t - 1/2 (f x eps)
    t^2`` with ``eps = C0 b_g``, ``beta = C0 b_a`` (the closed form of v1 before the
    path integration), at *t* (N, K)."""
    eps = np.einsum("nij,nj->ni", C0, ins.gyro_bias_m)
    beta = np.einsum("nij,nj->ni", C0, ins.accel_bias_m)
    t1 = t[..., None]
    psi = ins.attitude_error_n[:, None] - eps[:, None] * t1
    rate = np.cross(f0, ins.attitude_error_n) + beta
    curv = -np.cross(f0, eps)
    dv = ins.velocity_error_0[:, None] + rate[:, None] * t1 + 0.5 * curv[:, None] * t1**2
    return psi, dv


def _propagate_in_calls(ins: MasterInsBatch, t: np.ndarray, C: np.ndarray, f: np.ndarray,
                        splits: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`propagate` over (N, K) samples fed in calls of *splits* lengths."""
    psi, dv, k = [], [], 0
    for m in splits:
        p, d = ins.propagate(t[:, k:k + m], C[:, k:k + m], f[:, k:k + m])
        psi.append(p)
        dv.append(d)
        k += m
    assert k == t.shape[1]
    return np.concatenate(psi, axis=1), np.concatenate(dv, axis=1)


def _tile(x: np.ndarray, k: int) -> np.ndarray:
    return np.repeat(x[:, None], k, axis=1)


# ------------------------------------------------------------------ v0 path
def test_v0_draws_come_first_and_dv0_after_them() -> None:
    cfg = MasterInsConfig()
    for seed in (0, 1, 77):
        ins = MasterInsBatch(cfg, 1)
        ins.reset([0], [np.random.default_rng(seed)])
        # v0's reset, by hand: the IMU, six normals, the velocity-noise seed; then dv_m0
        rng = np.random.default_rng(seed)
        ImuBatch(cfg.imu, 1, cfg.imu_rate_hz).reset([0], [rng])
        z = rng.standard_normal(6)
        vel = np.random.default_rng(rng.integers(0, 2**63))
        z_v = rng.standard_normal(3)
        sig = np.array([cfg.level_sigma, cfg.level_sigma, cfg.heading_sigma])
        assert np.array_equal(ins.attitude_error_n[0], sig * z[:3])
        assert np.array_equal(ins.position_error_n[0], cfg.position_sigma * z[3:])
        assert np.array_equal(ins.velocity_error_0[0], cfg.initial_velocity_sigma * z_v)
        # the errors start at the t = 0 draws
        assert np.array_equal(ins.psi_m, ins.attitude_error_n)
        assert np.array_equal(ins.dv_m, ins.velocity_error_0)
        assert ins.error_time.tolist() == [0.0]
        v = np.zeros((1, 5, 3))
        # without errors: white noise only, from the same stream as v0
        assert np.array_equal(ins.indicated_velocity(v)[0],
                              cfg.velocity_noise_sigma * vel.standard_normal((5, 3)))
        C = dcm_from_euler(0.2, -0.1, 1.0)[None]
        assert np.array_equal(ins.indicated_attitude(C),
                              dcm_from_rotvec_batch(-ins.attitude_error_n) @ C)


def test_the_time_zero_errors_give_v0s_indicated_attitude() -> None:
    ins = MasterIns(TACTICAL, np.random.default_rng(4))
    C = dcm_from_euler(0.3, 0.1, -2.0)
    _close(ins.indicated_attitude(C, ins.psi_m), ins.indicated_attitude(C), rtol=0,
           atol=1e-16)


# ----------------------------------------------------------------- batching
@pytest.mark.parametrize("n", [1, 3, 6])
def test_slot_equals_the_single_master_of_its_seed(n: int) -> None:
    seeds = np.random.default_rng(n).permutation(np.arange(50, 50 + n))  # shuffled slots
    C0, f0 = _references(n)
    batch = MasterInsBatch(TACTICAL, n)
    batch.reset(range(n), [np.random.default_rng(int(s)) for s in seeds], C_nm0=C0, f_n0=f0)
    singles = [MasterIns(TACTICAL, np.random.default_rng(int(s)), C0[i], f0[i])
               for i, s in enumerate(seeds)]
    rng = np.random.default_rng(1)
    k = 20
    t = np.cumsum(rng.uniform(0.0, 3.0, (n, k)), axis=1)
    C = np.linalg.qr(rng.standard_normal((n, k, 3, 3)))[0]
    f = rng.standard_normal((n, k, 3)) * 10.0
    v = rng.standard_normal((n, k, 3)) * 100.0
    dth, dvm = rng.standard_normal((n, k, 3)) * 1e-3, rng.standard_normal((n, k, 3)) * 0.1
    psi, dv = _propagate_in_calls(batch, t, C, f, (7, 1, 12))
    w, fm = batch.body_motion(dth, dvm)
    CA, VA = batch.indicated_attitude(C, psi), batch.indicated_velocity(v, dv)
    for i, m in enumerate(singles):
        p1, d1 = m.propagate(t[i], C[i], f[i])  # one call: the split does not matter
        _close(psi[i], p1)
        _close(dv[i], d1)
        _close(m.psi_m, psi[i, -1])
        w1, f1 = m.body_motion(dth[i], dvm[i])
        _close(w[i], w1)
        _close(fm[i], f1)
        _close(CA[i], m.indicated_attitude(C[i], p1))
        _close(VA[i], m.indicated_velocity(v[i], d1))
    # resetting one slot leaves the others
    before = (batch.psi_m.copy(), batch.dv_m.copy(), batch.error_time.copy())
    batch.reset([0], [np.random.default_rng(999)])
    for a, b in zip(before, (batch.psi_m, batch.dv_m, batch.error_time), strict=True):
        _close(a[1:], b[1:], rtol=0, atol=0)
    fresh = MasterIns(TACTICAL, np.random.default_rng(999))
    _close(batch.dv_m[0], fresh.dv_m, rtol=0, atol=0)
    assert batch.error_time[0] == 0.0


def test_set_start_redraws_nothing_and_is_the_resets_start() -> None:
    C0, f0 = _references(2)
    a = MasterInsBatch(TACTICAL, 2)
    a.reset([0, 1], [np.random.default_rng(3), np.random.default_rng(4)], C_nm0=C0, f_n0=f0)
    b = MasterInsBatch(TACTICAL, 2)
    b.reset([0, 1], [np.random.default_rng(3), np.random.default_rng(4)])
    b.set_start([1, 0], C_nm0=C0[::-1], f_n0=f0[::-1])
    t = np.array([[10.0, 60.0]] * 2)
    pa, da = a.propagate(t, _tile(C0, 2), _tile(f0, 2))
    pb, db = b.propagate(t, _tile(C0, 2), _tile(f0, 2))
    _close(pa, pb, rtol=0, atol=0)
    _close(da, db, rtol=0, atol=0)
    with pytest.raises(ConfigError, match="^slots="):  # not after propagating
        b.set_start([0], C_nm0=C0[:1])


# ------------------------------------------------- constant motion: the oracle
@pytest.mark.parametrize("splits", [(1,) * 9, (9,), (2, 4, 3)])
def test_constant_motion_is_the_closed_form(splits: tuple[int, ...]) -> None:
    """With constant C_nm and f_n psi is linear in t and so is f x psi: the trapezoid is
    exact, at any sample times and however the samples are split."""
    n = 5
    C0, f0 = _references(n, seed=3)
    ins = MasterInsBatch(TACTICAL, n)
    ins.reset(range(n), [np.random.default_rng(s) for s in range(20, 20 + n)], C_nm0=C0,
              f_n0=f0)
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.0, 20.0, (n, 9)), axis=1)  # uneven, up to ~3 min
    t[:, 3] = t[:, 2]  # a repeated time: a zero interval
    psi, dv = _propagate_in_calls(ins, t, _tile(C0, 9), _tile(f0, 9), splits)
    psi_ref, dv_ref = _closed_form(ins, C0, f0, t)
    _close(psi, psi_ref, rtol=1e-12, atol=1e-15)
    _close(dv, dv_ref, rtol=1e-12, atol=1e-12)
    assert np.abs(dv - ins.velocity_error_0[:, None]).max() > 1.0  # the terms are visible
    _close(ins.error_time, t[:, -1], rtol=0, atol=0)


def _strapdown_errors(ins: MasterInsBatch, C0: np.ndarray, w_b: np.ndarray,
                      V: float, t_end: float, h: float = 0.005
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Attitude and velocity errors (N, 3) at *t_end* of the master INS started from its
    indicated state at t = 0 and integrated with its biased IMU in a flat, non-rotating
    NED frame, for a body turning at the constant body rate *w_b* (N, 3) from *C0* while
    flying a level circle at speed *V* about the NED z axis at the rate ``w = (C0 w_b)_D``
    (``w_b = C0^T (0, 0, w)``; *w* = 0: straight, constant velocity).  Exact attitudes
    ``C(t) = C0 exp([w_b t x])``, ``C_hat(t) = C_hat0 exp([(w_b + b_g) t x])``; the true
    velocity ``V (cos wt, sin wt, 0)``; ``v_hat - v`` by composite Simpson on an *h* grid."""
    w = np.einsum("nij,nj->ni", C0, w_b)[:, 2]
    m = max(2, 2 * math.ceil(t_end / (2 * h)))
    tau = np.linspace(0.0, t_end, m + 1)
    C = C0[:, None] @ dcm_from_rotvec_batch(w_b[:, None] * tau[:, None])
    C_hat0 = dcm_from_rotvec_batch(-ins.attitude_error_n) @ C0
    C_hat = C_hat0[:, None] @ dcm_from_rotvec_batch(
        (w_b + ins.gyro_bias_m)[:, None] * tau[:, None])
    wt = w[:, None] * tau
    a_n = V * w[:, None, None] * np.stack([-np.sin(wt), np.cos(wt), 0.0 * wt], -1)
    f_b = np.einsum("nkji,nkj->nki", C, a_n - G_N)
    # d(v_hat - v)/dt = C_hat (f_b + b_a) + g - a_n = C_hat (f_b + b_a) - C f_b
    rate = (np.einsum("nkij,nkj->nki", C_hat, f_b + ins.accel_bias_m[:, None])
            - np.einsum("nkij,nkj->nki", C, f_b))
    wts = np.ones(m + 1)
    wts[1:-1:2], wts[2:-1:2] = 4.0, 2.0
    dv = ins.velocity_error_0 + (t_end / (3.0 * m)) * np.einsum("k,nki->ni", wts, rate)
    psi = rotvec_from_dcm_batch(C[:, -1] @ np.swapaxes(C_hat[:, -1], -1, -2))
    return psi, dv


def _turn(n: int, bank: float, V: float) -> tuple[np.ndarray, np.ndarray, float]:
    """A coordinated level turn's start attitudes (N, 3, 3) (bank, zero pitch, headings
    spread), its body rate (N, 3) and its turn rate ``g tan(bank) / V`` [rad/s]."""
    w = G0 * math.tan(bank) / V
    C0 = np.array([dcm_from_euler(bank, 0.0, y) for y in np.linspace(0.0, 5.0, n)])
    w_b = np.einsum("nji,j->ni", C0, [0.0, 0.0, w])
    return C0, w_b, w


def _turn_truth(C0: np.ndarray, w_b: np.ndarray, V: float,
                t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The true C_nm (N, K, 3, 3), f_n (N, K, 3) and v_n (N, K, 3) of :func:`_turn` at *t*
    (N, K) (``w`` = 0: constant velocity)."""
    w = np.einsum("nij,nj->ni", C0, w_b)[:, 2:3]
    C = C0[:, None] @ dcm_from_rotvec_batch(w_b[:, None] * t[..., None])
    wt = w * t
    a_n = V * w[..., None] * np.stack([-np.sin(wt), np.cos(wt), 0.0 * wt], -1)
    v_n = V * np.stack([np.cos(wt), np.sin(wt), 0.0 * wt], -1)
    return C, a_n - G_N, v_n


@pytest.mark.parametrize("motion", ["level", "turn"])
def test_propagate_matches_the_strapdown_integration(motion: str) -> None:
    """Straight and level (the closed form) and a 60 deg, 200 m/s coordinated turn against
    the biased master IMU's strapdown: what is left is second order in the errors."""
    n, V, t_end = 4, 200.0, 60.0
    C0, w_b, w = _turn(n, math.radians(60.0), V)
    if motion == "level":
        C0 = np.array([dcm_from_euler(0.0, 0.0, y) for y in (0.0, 0.7, -2.0, 3.0)])
        w_b = np.zeros((n, 3))
    ins = MasterInsBatch(TACTICAL, n)
    tk = np.tile(np.arange(1, int(t_end * 120) + 1) / 120.0, (n, 1))  # 120 Hz samples
    C, f, _ = _turn_truth(C0, w_b, V, tk)
    ins.reset(range(n), [np.random.default_rng(s) for s in range(10, 10 + n)],
              C_nm0=C0, f_n0=_turn_truth(C0, w_b, V, np.zeros((n, 1)))[1][:, 0])
    psi, dv = ins.propagate(tk, C, f)
    psi_ref, dv_ref = _strapdown_errors(ins, C0, w_b, V, t_end)
    growth = np.abs(dv[:, -1] - ins.velocity_error_0).max()
    assert growth > 0.5  # the tilt, heading, bias and gyro terms are all visible
    drift = np.linalg.norm(ins.gyro_bias_m, axis=1)[:, None] * t_end
    psi_max = np.linalg.norm(ins.attitude_error_n, axis=1)[:, None] + drift
    # the attitude: exact up to the product of the error and the drift (d(C C_hat^T)/dt
    # = -[C b_g x] C C_hat^T holds in the turn too)
    second = drift * psi_max
    assert np.all(np.abs(psi[:, -1] - psi_ref) <= second + 1e-15)
    # the velocity: the tilt acting on the accel bias (|psi| |b_a| t) and the attitude's
    # second order acting on f (|f| (that residual) t)
    b_a = np.linalg.norm(ins.accel_bias_m, axis=1)[:, None]
    f_max = np.linalg.norm(f, axis=-1).max(axis=1)[:, None]
    bound = (psi_max * b_a + f_max * (second + psi_max**2)) * t_end
    assert np.all(np.abs(dv[:, -1] - dv_ref) <= bound + 1e-12)
    assert np.abs(dv[:, -1] - dv_ref).max() < 5e-3 * growth
    if motion == "level":  # and there it is the closed form
        psi_c, dv_c = _closed_form(ins, C0, f[:, 0], tk[:, -1:])
        _close(psi[:, -1:], psi_c, rtol=1e-10, atol=1e-15)
        _close(dv[:, -1:], dv_c, rtol=1e-10, atol=1e-12)


def _rk4_reference(ins: MasterInsBatch, C0: np.ndarray, w_b: np.ndarray, V: float,
                   t_end: float, h: float = 1.0 / 480.0) -> tuple[np.ndarray, np.ndarray]:
    """The module's equations ``psi' = -C b_g``, ``dv' = f x psi + C b_a`` along the turn
    of :func:`_turn_truth`, by classical RK4 on an *h* grid (a fine-step reference; the
    truth at the half steps computed at once)."""
    n, steps = C0.shape[0], int(round(t_end / h))
    C, f, _ = _turn_truth(C0, w_b, V, np.tile(np.arange(2 * steps + 1) * (h / 2), (n, 1)))
    psi_dot = -np.einsum("nkij,nj->nki", C, ins.gyro_bias_m)  # at the half steps
    acc = np.einsum("nkij,nj->nki", C, ins.accel_bias_m)
    psi, dv = ins.attitude_error_n.copy(), ins.velocity_error_0.copy()
    for s in range(steps):
        i0, i1, i2 = 2 * s, 2 * s + 1, 2 * s + 2
        k1p, k2p, k4p = psi_dot[:, i0], psi_dot[:, i1], psi_dot[:, i2]
        k1v = np.cross(f[:, i0], psi) + acc[:, i0]
        k2v = np.cross(f[:, i1], psi + h / 2 * k1p) + acc[:, i1]
        k3v = np.cross(f[:, i1], psi + h / 2 * k2p) + acc[:, i1]  # k3p = k2p
        k4v = np.cross(f[:, i2], psi + h * k2p) + acc[:, i2]
        psi = psi + h / 6 * (k1p + 4 * k2p + k4p)
        dv = dv + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return psi, dv


def test_a_turn_matches_a_fine_step_integration_and_differs_from_the_closed_form() -> None:
    n, V, t_end = 3, 200.0, 30.0
    C0, w_b, w = _turn(n, math.radians(60.0), V)
    ins = MasterInsBatch(TACTICAL, n)
    f0 = _turn_truth(C0, w_b, V, np.zeros((n, 1)))[1][:, 0]
    ins.reset(range(n), [np.random.default_rng(s) for s in range(30, 30 + n)], C_nm0=C0,
              f_n0=f0)
    tk = np.tile(np.arange(1, int(t_end * 120) + 1) / 120.0, (n, 1))
    C, f, _ = _turn_truth(C0, w_b, V, tk)
    psi, dv = _propagate_in_calls(ins, tk, C, f, (24,) * 150)
    psi_ref, dv_ref = _rk4_reference(ins, C0, w_b, V, t_end)
    # the trapezoid's error: h^2 / 12 x (the integrand's second derivative ~ w^2 |f| |psi|)
    # x t = 5e-8 m/s here
    # (and h^2 / 12 |C' b_g| = 1e-11 rad on psi)
    _close(psi[:, -1], psi_ref, rtol=0, atol=5e-11)
    _close(dv[:, -1], dv_ref, rtol=0, atol=3e-7)
    # the closed form at the reset's attitude and specific force is off by the turn's
    # horizontal specific force acting on the heading error: the fix of this change
    _, dv_c = _closed_form(ins, C0, f0, tk[:, -1:])
    assert np.abs(dv[:, -1] - dv_c[:, 0]).max() > 0.5


def test_a_heading_error_in_a_turn_grows_the_velocity_error() -> None:
    """No biases, a heading error psi_D only (constant then): ``dv(t) = dv0 + int f_n dt x
    psi = dv0 + (v(t) - v(0) - g_n t) x psi``.  The default master's 0.5 mrad in 30 s of a
    60 deg, 200 m/s turn: |v(t) - v(0)| = 2 V sin(w t / 2) = 382 m/s, so 0.19 m/s."""
    n, V = 2, 200.0
    C0, w_b, w = _turn(n, math.radians(60.0), V)
    ins = MasterInsBatch(None, n)
    ins.reset(range(n), [np.random.default_rng(s) for s in (1, 2)], C_nm0=C0,
              f_n0=_turn_truth(C0, w_b, V, np.zeros((n, 1)))[1][:, 0])
    ins.gyro_bias_m[:] = 0.0
    ins.accel_bias_m[:] = 0.0
    ins.psi_m[:] = psi = np.array([0.0, 0.0, 0.5e-3])
    tk = np.tile(np.arange(1, 3601) / 120.0, (n, 1))
    C, f, v = _turn_truth(C0, w_b, V, tk)
    _, dv = ins.propagate(tk, C, f)
    v0 = _turn_truth(C0, w_b, V, np.zeros((n, 1)))[2]
    want = ins.velocity_error_0[:, None] + np.cross(v - v0 - G_N * tk[..., None], psi)
    _close(dv, want, rtol=0, atol=2e-8)
    growth = np.linalg.norm(dv[:, -1] - ins.velocity_error_0, axis=1)
    _close(growth, 2 * V * math.sin(w * 30.0 / 2) * 0.5e-3, rtol=1e-6)
    assert np.all((0.18 < growth) & (growth < 0.2))


def test_the_attitude_error_drifts_against_the_gyro_bias() -> None:
    """psi = rotvec(C C_hat^T) with the gyros reading +b_g: d psi / dt = -C_nm b_g."""
    cfg = MasterInsConfig(level_sigma=0.0, heading_sigma=0.0, initial_velocity_sigma=0.0,
                          imu=preset("tactical"))
    ins = MasterIns(cfg, np.random.default_rng(2))
    t = 100.0
    b_g = ins.batch.gyro_bias_m[0]
    psi, _ = ins.propagate([t], np.eye(3)[None], np.array([[0.0, 0.0, -G0]]))
    _close(psi[0], -b_g * t)
    C_hat = dcm_from_rotvec_batch(b_g * t)  # C_hat0 = I = C_nm
    _close(rotvec_from_dcm_batch(np.eye(3) @ C_hat.T), psi[0], rtol=1e-9)


# ----------------------------------------------------------- indicated states
def test_indicated_states_carry_the_errors_given() -> None:
    n = 3
    C0, f0 = _references(n, seed=5)
    a = MasterInsBatch(TACTICAL, n)
    b = MasterInsBatch(TACTICAL, n)
    for ins in (a, b):
        ins.reset(range(n), [np.random.default_rng(s) for s in (1, 2, 3)], C_nm0=C0, f_n0=f0)
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.0, 1.0, (n, 24)), axis=1)
    C = np.linalg.qr(rng.standard_normal((n, 24, 3, 3)))[0]
    v = rng.standard_normal((n, 24, 3)) * 200.0
    psi, dv = a.propagate(t, C, _tile(f0, 24))
    C_ind = a.indicated_attitude(C, psi)
    _close(rotvec_from_dcm_batch(C @ np.swapaxes(C_ind, -1, -2)), psi, rtol=1e-7, atol=1e-12)
    # the same white noise as without errors (the same stream), plus dv
    _close(a.indicated_velocity(v, dv) - dv, b.indicated_velocity(v), rtol=1e-13, atol=1e-9)
    # one error per slot for (N, 3) states
    _close(a.indicated_attitude(C[:, 0], psi[:, 0]), C_ind[:, 0], rtol=0, atol=0)


# ------------------------------------------------------------------ statistics
def test_navigation_grade_default_numbers() -> None:
    """Default master (navigation preset, 0.02 m/s dv0), 60 s of level flight: the spread
    of the level velocity error over the draws is sqrt(0.02^2 + (g 0.05 mrad 60 s)^2 +
    (sigma_a 60 s)^2 + (g sigma_g 60^2 / 2)^2) ~ 0.039 m/s, the down one sqrt(0.02^2 +
    (sigma_a 60 s)^2); psi level ~0.05 mrad."""
    n, t = 4000, 60.0
    cfg = MasterInsConfig()
    assert cfg.initial_velocity_sigma == 0.02
    ins = MasterInsBatch(cfg, n)
    ins.reset(range(n), [np.random.default_rng(s) for s in range(n)])
    psi, dv = ins.propagate(np.full((n, 1), t), np.tile(np.eye(3), (n, 1, 1, 1)),
                            np.tile([0.0, 0.0, -G0], (n, 1, 1)))
    sig_a = math.hypot(cfg.imu.accel.bias_sigma, cfg.imu.accel.bias_instability_sigma)
    sig_g = math.hypot(cfg.imu.gyro.bias_sigma, cfg.imu.gyro.bias_instability_sigma)
    level = math.sqrt(0.02**2 + (G0 * 0.05e-3 * t) ** 2 + (sig_a * t) ** 2
                      + (0.5 * G0 * sig_g * t**2) ** 2)
    assert 0.035 < level < 0.045
    tol = 4.5 / math.sqrt(2 * n)  # the relative standard error of a standard deviation
    sd = dv[:, 0].std(axis=0)
    assert np.all(np.abs(sd[:2] / level - 1.0) < tol)
    assert abs(sd[2] / math.hypot(0.02, sig_a * t) - 1.0) < tol
    assert np.all(np.abs(psi[:, 0, :2].std(axis=0) / 0.05e-3 - 1.0) < tol)


# ------------------------------------------------------------------ body motion
def test_body_motion_extrapolates_the_interval_means_to_the_sample_times() -> None:
    """x(t) = a + b t + c t^2 + d t^3 per axis: the interval means of the IMU's exact
    increments, extrapolated, are ``x(t_j) - x''(t_j) dt^2 / 3 + x''' dt^3 / 4`` (exact
    for a cubic); the first sample after a reset is the first mean."""
    n, k = 2, 40
    ins = MasterInsBatch(TACTICAL, n)
    ins.reset(range(n), [np.random.default_rng(s) for s in (1, 2)])
    dt = ins.imu.dt
    rng = np.random.default_rng(4)
    co = rng.standard_normal((2, n, 4, 3)) * np.array([1.0, 3.0, 2.0, 5.0])[:, None]

    def integral(t: np.ndarray) -> np.ndarray:  # int_0^t x, (2, N, K, 3)
        p = np.stack([t, t**2 / 2, t**3 / 3, t**4 / 4], -1)
        return np.einsum("nkp,snpi->snki", p, co)

    t = np.tile(np.arange(k + 1) * dt, (n, 1))
    inc = np.diff(integral(t), axis=2)  # the increments over [t_{j-1}, t_j]
    w, f = ins.body_motion(inc[0, :, :10], inc[1, :, :10])
    w2, f2 = ins.body_motion(inc[0, :, 10:], inc[1, :, 10:])  # across calls
    got = np.stack([np.concatenate([w, w2], 1), np.concatenate([f, f2], 1)])
    te = t[:, 1:, None]
    x = co[:, :, None, 0] + co[:, :, None, 1] * te + co[:, :, None, 2] * te**2 \
        + co[:, :, None, 3] * te**3
    x2 = 2 * co[:, :, None, 2] + 6 * co[:, :, None, 3] * te
    x3 = 6 * co[:, :, None, 3]
    _close(got[:, :, 1:], (x - x2 * dt**2 / 3 + x3 * dt**3 / 4)[:, :, 1:], rtol=1e-10,
           atol=1e-10)
    assert np.abs(got[:, :, 1:] - x[:, :, 1:]).max() > 1e-4  # the error is visible
    _close(got[:, :, 0], inc[:, :, 0] / dt, rtol=1e-12, atol=1e-15)  # x_{-1} := x_0
    # a reset restarts the extrapolation of its slot only
    ins.reset([1], [np.random.default_rng(7)])
    w3, _ = ins.body_motion(inc[0, :, :1], inc[1, :, :1])
    _close(w3[1, 0], inc[0, 1, 0] / dt, rtol=1e-12)
    _close(w3[0, 0], 1.5 * inc[0, 0, 0] / dt - 0.5 * inc[0, 0, -1] / dt, rtol=1e-12)


def test_body_motion_of_measured_increments_is_near_the_truth() -> None:
    """The master IMU measuring a 20 deg, 0.5 Hz roll rock's rate: the extrapolated rate
    at the sample times is the true rate within the documented ``|x''| dt^2 / 3`` plus
    the navigation-grade IMU's errors (noise x 1.58, scale factor) and ``|x'''| dt^3 / 4``
    (5e-6 rad/s)."""
    ins = MasterIns(None, np.random.default_rng(3))
    dt, om, amp = ins.batch.imu.dt, math.pi, math.radians(20.0)
    t = np.arange(241) * dt
    ang = amp * np.sin(om * t)  # roll angle: the increments are its differences
    dth = np.zeros((240, 3))
    dth[:, 0] = np.diff(ang)
    dv = np.tile([0.0, 0.0, -G0 * dt], (240, 1))
    mdth, mdv = ins.measure(dth, dv)
    w, f = ins.body_motion(mdth, mdv)
    rate = amp * om * np.cos(om * t[1:])
    bound = amp * om**3 * dt**2 / 3
    assert 2e-4 < bound < 3e-4  # the module docstring's 2.5e-4 rad/s
    assert np.abs(w[1:, 0] - rate[1:]).max() < bound + 5e-5
    # the specific force: the accelerometers' white noise (x 1.58) about -g
    assert abs(np.mean(f[:, 2] + G0)) < 1e-3 and np.abs(f[:, 2] + G0).max() < 2e-2


# ------------------------------------------------------------------- errors
def test_bad_inputs_raise_one_line_errors() -> None:
    ins = MasterInsBatch(None, 2)
    ins.reset([0, 1], [np.random.default_rng(0), np.random.default_rng(1)])
    C, v, f = np.tile(np.eye(3), (2, 4, 1, 1)), np.zeros((2, 4, 3)), np.zeros((2, 4, 3))
    t = np.tile(np.arange(1.0, 5.0), (2, 1))
    cases = [
        (lambda: MasterInsConfig(initial_velocity_sigma=-0.1), "initial_velocity_sigma="),
        (lambda: MasterInsConfig(initial_velocity_sigma=float("nan")),
         "initial_velocity_sigma="),
        (lambda: ins.propagate(np.zeros(3), C, f), "t.shape="),
        (lambda: ins.propagate(t, C[:, :3], f), "C_nm.shape="),
        (lambda: ins.propagate(t, C, f[..., :2]), "f_n.shape="),
        (lambda: ins.propagate(t[:, ::-1], C, f), "t[0]="),
        (lambda: ins.body_motion(v[0], v[0]), "dth_m.shape="),
        (lambda: ins.body_motion(v, v[:, :2]), "dv_m.shape="),
        (lambda: ins.indicated_attitude(C, np.zeros((2, 5, 3))), "psi.shape="),
        (lambda: ins.indicated_velocity(v, np.zeros((2, 3))), "dv.shape="),
        (lambda: ins.set_start([0], C_nm0=np.eye(3)), "C_nm0.shape="),
        (lambda: ins.reset([0], [np.random.default_rng(0)], f_n0=np.zeros(3)), "f_n0.shape="),
    ]
    before = ins.velocity_error_0.copy()
    for make, prefix in cases:
        with pytest.raises(ConfigError) as info:
            make()
        assert str(info.value).startswith(prefix) and "\n" not in str(info.value)
    # a refused call draws and changes nothing
    assert np.array_equal(ins.velocity_error_0, before)
    assert np.array_equal(ins.dv_m, before) and ins.error_time.tolist() == [0.0, 0.0]


def test_a_non_finite_time_stays_in_its_slot() -> None:
    ins = MasterInsBatch(TACTICAL, 2)
    ins.reset([0, 1], [np.random.default_rng(0), np.random.default_rng(1)])
    t = np.array([[1.0, np.nan, 3.0], [1.0, 2.0, 3.0]])
    C, f = np.tile(np.eye(3), (2, 3, 1, 1)), np.tile([0.0, 0.0, -G0], (2, 3, 1))
    psi, dv = ins.propagate(t, C, f)
    C_ind = ins.indicated_attitude(C, psi)
    assert np.isnan(dv[0, 1]).all() and np.isfinite(dv[0, 0]).all()
    assert np.isfinite(dv[1]).all() and np.isfinite(psi[1]).all() and np.isfinite(C_ind[1]).all()
