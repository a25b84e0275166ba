"""The v1 filter's model (alignenv.estimation.nav_filter): every H block against a finite
difference of the filter's own residual, Phi against finite differences of the strapdown
error propagation, batch equivalence, the closed-loop correction, config validation.

The truth helpers here (a strapdown-integrated kinematic profile, a simple slave IMU, the
master's messages) are shared with test_nav_filter_nees.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError
from alignenv.estimation.nav_filter import (
    MASTER_MOTION,
    NAV_STATE_BLOCKS,
    NavFilter,
    NavFilterBatch,
    NavFilterConfig,
    VelocityContext,
    attitude_residual,
    attitude_rows,
    discretize,
    integrated_dynamics,
    state_blocks,
    velocity_residual,
    velocity_rows,
)
from alignenv.nav import earth
from alignenv.nav.rotations import (
    CROSS_COUPLING_INDEX,
    dcm_from_euler,
    dcm_from_rotvec_batch,
    rotvec_from_dcm_batch,
)
from alignenv.nav.strapdown import StrapdownBatch
from alignenv.sensors.link import LinkMessages

G = 9.80665
LAT0, LON0, H0 = math.radians(45.0), math.radians(7.0), 3000.0

ALL_BLOCKS = tuple(NAV_STATE_BLOCKS)


# ----------------------------------------------------------------------------- truth
def turn_profile(t: np.ndarray, v0: float = 200.0, t_turn: float = 20.0,
                 roll_deg: float = 30.0, ramp: float = 2.0, t_end: float | None = None):
    """Straight and level north, then a coordinated turn (roll ramped over *ramp* s, held
    until *t_end*, ramped back): heading, roll (rad) at times *t*."""
    phi_max = math.radians(roll_deg)
    s = np.clip((t - t_turn) / ramp, 0.0, 1.0)
    if t_end is not None:
        s = s * np.clip((t_end + ramp - t) / ramp, 0.0, 1.0)
    roll = phi_max * (3 * s**2 - 2 * s**3)
    # psi_dot = g tan(phi) / V, integrated by the trapezoid rule on the grid
    rate = G * np.tan(roll) / v0
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    return psi, roll


def make_truth(duration: float, rate_hz: float, profile=turn_profile, v0: float = 200.0,
               **kw):
    """Exact body increments of a kinematic profile and their strapdown solution (the
    truth is the strapdown's own integration of these increments, so that the filter's
    INS reproduces it exactly with perfect sensors).  Returns a dict: t (K,) sample end
    times, dth, dv (K, 3) body increments, f_n (K, 3) the mean NED specific force, C
    (K + 1, 3, 3) C_nb, v (K + 1, 3), lat, lon, h (K + 1,).  Memoized (read-only use)."""
    key = (float(duration), float(rate_hz), profile, float(v0), tuple(sorted(kw.items())))
    if key not in _TRUTHS:
        _TRUTHS[key] = make_truths(duration, rate_hz, [dict(kw, v0=v0)], profile)[0]
    return _TRUTHS[key]


_TRUTHS: dict = {}


def truth_step(ins: StrapdownBatch, C_next: np.ndarray, v_next: np.ndarray):
    """One step of the truth strapdown *ins* (S slots) onto the attitudes *C_next* (S, 3, 3)
    and velocities *v_next* (S, 3) or (3,): the exact body increments (dth, dv) (S, 3) that
    take it there, which it then integrates."""
    dt = ins.dt
    # body rate: the relative rotation plus the navigation-frame rate
    w_ie = earth.earth_rate_n(ins.lat)
    w_en = earth.transport_rate_n(ins.lat, ins.h, ins.v_n)
    C_now = ins.C_nb.copy()
    dth = rotvec_from_dcm_batch(np.swapaxes(C_now, 1, 2) @ dcm_from_rotvec_batch(
        (w_ie + w_en) * dt) @ C_next)
    # specific force: the profile's velocity change minus gravity and Coriolis
    g = earth.gravity_n(ins.lat, ins.lon, ins.h)
    f_n = (v_next - ins.v_n) / dt - g + np.cross(2 * w_ie + w_en, ins.v_n)
    C_mid = C_now @ dcm_from_rotvec_batch(0.5 * dth)
    dv = np.einsum("sji,sj->si", C_mid, f_n) * dt
    ins.update(dth, dv)
    return dth, dv


def make_truths(duration: float, rate_hz: float, kws: list[dict], profile=turn_profile):
    """:func:`make_truth` of several turn profiles (keyword dicts *kws*) in one batched
    strapdown run."""
    dt = 1.0 / rate_hz
    K = int(round(duration * rate_hz))
    S = len(kws)
    tt = np.arange(K + 1) * dt
    C = np.zeros((S, K + 1, 3, 3))
    vel = np.zeros((S, K + 1, 3))
    for i, kw in enumerate(kws):
        kw = dict(kw)
        v0 = kw.pop("v0", 200.0)
        psi, roll = turn_profile(tt, v0, **kw) if profile is turn_profile else profile(tt)
        C[i] = [dcm_from_euler(r, 0.0, p) for r, p in zip(roll, psi, strict=True)]
        vel[i] = v0 * np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=1)
    ins = StrapdownBatch(S, dt)
    ins.reset(np.arange(S), C[:, 0], vel[:, 0], [LAT0] * S, [LON0] * S, [H0] * S)
    out_C, out_v = np.zeros_like(C), np.zeros_like(vel)
    out_C[:, 0], out_v[:, 0] = C[:, 0], vel[:, 0]
    pos = np.zeros((S, K + 1, 3))
    pos[:, 0] = (LAT0, LON0, H0)
    dths, dvs, f_ns = np.zeros((S, K, 3)), np.zeros((S, K, 3)), np.zeros((S, K, 3))
    for k in range(K):
        dths[:, k], dvs[:, k] = truth_step(ins, C[:, k + 1], vel[:, k + 1])
        f_ns[:, k] = ins.f_n
        out_C[:, k + 1], out_v[:, k + 1] = ins.C_nb, ins.v_n
        pos[:, k + 1] = np.stack([ins.lat, ins.lon, ins.h], axis=1)
    return [dict(t=tt[1:], dt=dt, dth=dths[i], dv=dvs[i], f_n=f_ns[i], C=out_C[i],
                 v=out_v[i], lat=pos[i, :, 0], lon=pos[i, :, 1], h=pos[i, :, 2])
            for i in range(S)]


def cross_matrix(c: np.ndarray) -> np.ndarray:
    """offdiag(E) (..., 3, 3) from the 6 cross entries (CROSS_COUPLING_INDEX order)."""
    E = np.zeros(c.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(CROSS_COUPLING_INDEX):
        E[..., i, j] = c[..., k]
    return E


class SlaveErrors:
    """A slave IMU's errors for one slot: ``y = (I + E) x + b dt + N sqrt(dt) w``."""

    def __init__(self, rng: np.random.Generator, model, scale=False, cross=False):
        g, a = model.gyro, model.accel
        self.b_g = rng.normal(0, g.bias_sigma, 3)
        self.b_a = rng.normal(0, a.bias_sigma, 3)
        self.s_g = rng.normal(0, g.scale_factor_sigma, 3) if scale else np.zeros(3)
        self.s_a = rng.normal(0, a.scale_factor_sigma, 3) if scale else np.zeros(3)
        self.c_g = rng.normal(0, g.axis_rms / math.sqrt(2), 6) if cross else np.zeros(6)
        self.c_a = rng.normal(0, a.axis_rms / math.sqrt(2), 6) if cross else np.zeros(6)
        self.n_g, self.n_a = g.noise_density, a.noise_density
        self.rng = rng

    def measure(self, dth: np.ndarray, dv: np.ndarray, dt: float):
        E_g = np.diag(self.s_g) + cross_matrix(self.c_g)
        E_a = np.diag(self.s_a) + cross_matrix(self.c_a)
        K = dth.shape[0]
        y_g = dth + dth @ E_g.T + self.b_g * dt + self.n_g * math.sqrt(dt) * \
            self.rng.standard_normal((K, 3))
        y_a = dv + dv @ E_a.T + self.b_a * dt + self.n_a * math.sqrt(dt) * \
            self.rng.standard_normal((K, 3))
        return y_g, y_a


def messages(tags: np.ndarray, velocity: np.ndarray | None = None,
             attitude: np.ndarray | None = None, rate: np.ndarray | None = None,
             specific_force: np.ndarray | None = None) -> LinkMessages:
    """LinkMessages of N slots, M messages each (tags (N, M))."""
    N, M = tags.shape
    vals = {}
    for name, v in (("velocity", velocity), ("attitude", attitude), ("rate", rate),
                    ("specific_force", specific_force)):
        if v is not None:
            vals[name] = v
    return LinkMessages(count=np.full(N, M, dtype=np.intp), receive_time=tags.copy(),
                        time_tag=tags.copy(), send_time=tags.copy(), values=vals)


def body_motion_at_grid(tr: dict) -> tuple[np.ndarray, np.ndarray]:
    """The body rate and specific force (K + 1, 3) at the truth's grid points (the mean of
    the two intervals around each point, the end intervals' own at the ends)."""
    dt = tr["dt"]

    def grid(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[:1], 0.5 * (x[1:] + x[:-1]), x[-1:]], axis=0)

    return grid(tr["dth"] / dt), grid(tr["dv"] / dt)


# ----------------------------------------------------------------------------- H blocks
def _random_context(rng: np.random.Generator, S: int = 4) -> VelocityContext:
    C = dcm_from_rotvec_batch(rng.normal(0, 1.0, (S, 3)))
    w_ie = earth.earth_rate_n(np.full(S, LAT0))
    return VelocityContext(
        C_ns=C, v_n=rng.normal(0, 100.0, (S, 3)), w_s=rng.normal(0, 0.8, (S, 3)),
        w_ie_n=w_ie, w_in_n=w_ie + rng.normal(0, 3e-5, (S, 3)),
        C_ms=dcm_from_rotvec_batch(rng.normal(0, 0.5, (S, 3))),
        r_m=rng.normal(0, 3.0, (S, 3)), theta=rng.normal(0, 2e-3, (S, 3)),
        theta_dot=rng.normal(0, 5e-3, (S, 3)), a_m=rng.normal(0, 5.0, (S, 3)),
        droop_load=rng.normal(0, 1.5, S))


def _truth_messages(ctx: VelocityContext, X: np.ndarray, b: dict[str, slice]):
    """The master's messages (velocity, attitude) at the validity time t' when the true
    errors are *X* (S, n) (the filter's estimates in *ctx* fixed); written from the truth's
    definitions, independently of the filter's rows."""
    S = X.shape[0]

    def blk(name: str) -> np.ndarray:
        return X[:, b[name]] if name in b else np.zeros((S, NAV_STATE_BLOCKS[name]))

    psi, dv = blk("attitude"), blk("velocity")
    C_true = dcm_from_rotvec_batch(psi) @ ctx.C_ns
    v_true = ctx.v_n - dv
    C_ms_true = ctx.C_ms @ dcm_from_rotvec_batch(blk("mounting"))
    flex = blk("flexure")
    # the droop: the true angle d (n - 1), n - 1 the context's load (ctx.theta holds the
    # estimate's share; the error d - d_hat adds the rest)
    th = ctx.theta + flex[:, :3] + blk("droop") * ctx.droop_load[:, None]
    th_dot = ctx.theta_dot + flex[:, 3:]
    r = ctx.r_m + blk("lever_arm")
    # the instrument error of the compensated rate: dw = db + dE w (true minus estimate)
    dE = np.zeros((S, 3, 3))
    dE[:, [0, 1, 2], [0, 1, 2]] = blk("gyro_scale")
    dE += cross_matrix(blk("gyro_cross"))
    w_true = ctx.w_s - blk("gyro_bias") - np.einsum("sij,sj->si", dE, ctx.w_s)
    Eth = dcm_from_rotvec_batch(th)
    C_ms_now = Eth @ C_ms_true
    C_nm_true = C_true @ np.swapaxes(C_ms_now, 1, 2)
    C_mn = np.swapaxes(C_nm_true, 1, 2)
    dL = blk("latency")[:, 0]
    if ctx.w_em is None:  # the master's rate is the slave gyro's (master_motion "slave")
        w_im = np.einsum("sij,sj->si", C_ms_now, w_true) - th_dot
        w_em = w_now = w_im - np.einsum("sij,sj->si", C_mn, ctx.w_ie_n)
    else:  # the message's rate is the master's true rate ("message") at the validity
        # time, dL before the INS reading: the rate at the reading is w + alpha dL
        w_em = ctx.w_em
        w_im = w_em + np.einsum("sij,sj->si", C_mn, ctx.w_ie_n)
        w_now = w_em + ctx.alpha_em * dL[:, None]
    v_m = v_true - np.einsum("sij,sj->si", C_nm_true, np.cross(w_now, r))
    v_msg = v_m - ctx.a_m * dL[:, None] + blk("master_velocity")
    # the master's NED rate (the latency delays the master's attitude)
    w_nm = np.einsum("sij,sj->si", C_nm_true, w_im) - ctx.w_in_n
    C_old = dcm_from_rotvec_batch(-w_nm * dL[:, None]) @ C_nm_true
    C_msg = dcm_from_rotvec_batch(-blk("master_attitude")) @ C_old
    return v_msg, C_msg


def _fd_rows(ctx, blocks, n, kind: str, h: float = 1e-6) -> np.ndarray:
    S = ctx.C_ns.shape[0]
    J = np.zeros((S, 3, n))
    for k in range(n):
        X = np.zeros((S, n))
        X[:, k] = h
        vp, Cp = _truth_messages(ctx, X, blocks)
        X[:, k] = -h
        vm, Cm = _truth_messages(ctx, X, blocks)
        if kind == "velocity":
            J[:, :, k] = (velocity_residual(ctx, vp) - velocity_residual(ctx, vm)) / (2 * h)
        else:
            J[:, :, k] = (attitude_residual(ctx, Cp) - attitude_residual(ctx, Cm)) / (2 * h)
    return J


@pytest.mark.parametrize("motion", MASTER_MOTION)
def test_every_velocity_and_attitude_H_block_matches_a_finite_difference(motion: str):
    """Each block of H_v and H_a against the central difference of the filter's own
    residual with messages generated from the truth's definitions (block by block, so a
    wrong sign or factor names its block); the master's rate from the slave's gyro or
    from the message (then the slave gyro's errors, the flexure rate and the rotation of
    the rate by the mounting drop out of H_v: their columns must be zero)."""
    rng = np.random.default_rng(11)
    cfg = NavFilterConfig(states=("attitude", "velocity") + ALL_BLOCKS[2:13],
                          consider=("master_attitude", "master_velocity"),
                          measurements=("velocity", "attitude"), master_motion=motion)
    b, n, _ = state_blocks(cfg)
    ctx = _random_context(rng)
    if motion == "message":
        ctx.w_em = rng.normal(0, 0.8, (4, 3))
        ctx.alpha_em = rng.normal(0, 3.0, (4, 3))
        Hv = velocity_rows(ctx, b, n)
        for name in ("gyro_bias", "gyro_scale", "gyro_cross"):
            assert np.all(Hv[:, :, b[name]] == 0.0), name
        assert np.all(Hv[:, :, b["flexure"].start + 3:b["flexure"].stop] == 0.0)
    # the messages at X = 0 (the linearisation point: the INS exactly right)
    v0, C0 = _truth_messages(ctx, np.zeros((4, n)), b)
    for kind, rows, res in (("velocity", velocity_rows(ctx, b, n), velocity_residual(ctx, v0)),
                            ("attitude", attitude_rows(ctx, C0, b, n),
                             attitude_residual(ctx, C0))):
        np.testing.assert_allclose(res, 0.0, atol=1e-9)
        J = _fd_rows(ctx, b, n, kind)
        for name, s in b.items():
            scale = max(np.abs(J[:, :, s]).max(), 1e-3)
            err = np.abs(rows[:, :, s] - J[:, :, s]).max()
            # the residual Earth-rate and flexure-angle cross terms are second order
            assert err <= 2e-4 * scale + 1e-7, (kind, name, err, scale)


# ----------------------------------------------------------------------------- Phi
def test_phi_matches_finite_differences_of_the_strapdown_error_propagation():
    """The filter's ``Phi = I + A + A^2 / 2`` (A the integral of F along its own INS) over a
    0.02 s and a 0.2 s interval of a rolling, turning, accelerating flight against the
    central differences of two strapdown integrations: the INS (compensated increments)
    and a truth started at ``exp([psi x]) C, v - dv`` driven by the increments minus the
    instrument error ``db dt + dE x``."""
    dt = 0.01
    cfg = NavFilterConfig(states=("attitude", "velocity", "accel_bias", "gyro_bias",
                                  "accel_scale", "gyro_scale", "accel_cross", "gyro_cross"),
                          imu_rate_hz=100.0, max_propagation_s=1.0)
    b, n, _ = state_blocks(cfg)
    for m, tol in ((2, 2e-4), (20, 1e-2)):
        t = np.arange(m) * dt
        w = np.array([0.6, -0.3, 0.2]) + 0.2 * np.sin(3.0 * t)[:, None]
        dth = w * dt
        f = np.array([1.5, 2.0, -14.0]) + np.cos(2.0 * t)[:, None]
        dv = f * dt
        C0 = dcm_from_euler(0.3, -0.2, 1.0)
        v0 = np.array([150.0, 60.0, -5.0])
        nf = NavFilterBatch(cfg, np.eye(3), 1)
        nf.reset([0], C0[None], v0[None], [LAT0], [LON0], [H0])
        for k in range(m):
            nf._sample(np.array([True]), np.array([(k + 1) * dt]), dth[k][None], dv[k][None])
        acc = {key: a.copy() for key, a in nf._acc.items()}
        A = integrated_dynamics(b, n, acc)
        R, Phi_R, _ = discretize(cfg, b, n, A, np.array([m * dt]), np.array([m]))
        Phi = np.eye(n)
        Phi[R] = Phi_R[0]
        # finite differences: the INS is row 0 of a batch, the perturbed truths the rest
        h = 1e-6
        ins = StrapdownBatch(1 + 2 * n, dt)
        X = np.zeros((1 + 2 * n, n))
        for k in range(n):
            X[1 + 2 * k, k], X[2 + 2 * k, k] = h, -h
        C_start = dcm_from_rotvec_batch(X[:, b["attitude"]]) @ C0
        v_start = v0 - X[:, b["velocity"]]
        N = 1 + 2 * n
        ins.reset(np.arange(N), C_start, v_start, np.full(N, LAT0), np.full(N, LON0),
                  np.full(N, H0))
        Eg = np.zeros((N, 3, 3))
        Ea = np.zeros((N, 3, 3))
        Eg[:, [0, 1, 2], [0, 1, 2]] = X[:, b["gyro_scale"]]
        Ea[:, [0, 1, 2], [0, 1, 2]] = X[:, b["accel_scale"]]
        Eg += cross_matrix(X[:, b["gyro_cross"]])
        Ea += cross_matrix(X[:, b["accel_cross"]])
        for k in range(m):
            # the truth's increments: the INS's minus the (true - estimated) instrument error
            x_g = dth[k] - X[:, b["gyro_bias"]] * dt - np.einsum("nij,j->ni", Eg, dth[k])
            x_a = dv[k] - X[:, b["accel_bias"]] * dt - np.einsum("nij,j->ni", Ea, dv[k])
            ins.update(x_g, x_a)
        psi = rotvec_from_dcm_batch(ins.C_nb @ ins.C_nb[0].T)
        dvv = ins.v_n[0] - ins.v_n
        Y = np.concatenate([psi, dvv], axis=1)  # (N, 6) the INS errors after m samples
        J = (Y[1::2] - Y[2::2]).T / (2 * h)  # (6, n)
        np.testing.assert_allclose(nf.ins.C_nb[0], ins.C_nb[0], atol=1e-12)
        scale = np.abs(J).max(axis=1, keepdims=True)
        err = np.abs(Phi[:6] - J)
        print(f"Phi FD over {m} samples: max |Phi - J| / row scale = {(err / scale).max():.2e}")
        assert (err <= tol * scale).all(), (m, np.unravel_index(np.argmax(err / scale),
                                                                err.shape), err.max())


# ----------------------------------------------------------------------------- runs
def _run(seeds, duration=6.0, cfg=None, truth=None, every=10):
    """Run NavFilterBatch on the turn truth, one slot per seed; returns (filter, truths)."""
    cfg = cfg or NavFilterConfig.anchors()
    tr = truth or make_truth(duration, cfg.imu_rate_hz, t_turn=2.0)
    N = len(seeds)
    K = tr["t"].size
    nf = NavFilterBatch(cfg, np.eye(3), N)
    dth = np.zeros((N, K, 3))
    dv = np.zeros((N, K, 3))
    mus, errs, v_noise = [], [], []
    for i, s in enumerate(seeds):
        rng = np.random.default_rng(s)
        mu = rng.normal(0, cfg.prior_mounting_sigma)
        C_sm = dcm_from_rotvec_batch(-mu)
        e = SlaveErrors(rng, cfg.slave_model)
        dth[i], dv[i] = e.measure(tr["dth"] @ C_sm.T, tr["dv"] @ C_sm.T, tr["dt"])
        v_noise.append(rng.normal(0, cfg.velocity_noise, (K // every, 3)))
        mus.append(mu)
        errs.append(e)
        e0 = rng.normal(0, cfg.prior_velocity_sigma, 3)
        nf.reset([i], tr["C"][:1], (tr["v"][0] + e0)[None], [LAT0], [LON0], [H0])
        errs[-1].dv0 = e0
    idx = np.arange(every, K + 1, every)
    tags = np.tile(tr["t"][idx - 1], (N, 1))
    vel = tr["v"][idx][None] + np.array(v_noise)
    msgs = messages(tags, velocity=vel)
    ups = nf.step(np.tile(tr["t"], (N, 1)), dth, dv, msgs)
    return nf, tr, mus, errs, ups


def test_perfect_sensors_reproduce_the_truth_and_keep_the_error_at_zero():
    """With a perfect slave, no mounting error and exact messages the INS follows the truth
    (the same mechanization) and every residual is zero."""
    cfg = NavFilterConfig.anchors(slave_model=NavFilterConfig.anchors().slave_model.perfect(),
                                  prior_velocity_sigma=0.1)
    tr = make_truth(3.0, cfg.imu_rate_hz, t_turn=1.0)
    nf = NavFilterBatch(cfg, np.eye(3), 1)
    nf.reset([0], tr["C"][:1], tr["v"][:1], [LAT0], [LON0], [H0])
    idx = np.arange(10, tr["t"].size + 1, 10)
    ups = nf.step(tr["t"][None], tr["dth"][None], tr["dv"][None],
                  messages(tr["t"][idx - 1][None], velocity=tr["v"][idx][None]))
    assert len(ups) == idx.size
    assert max(np.abs(u.z).max() for u in ups) < 1e-9
    np.testing.assert_allclose(nf.attitude[0], tr["C"][-1], atol=1e-12)
    np.testing.assert_allclose(nf.velocity[0], tr["v"][-1], atol=1e-9)


def test_a_slot_of_a_batch_equals_the_single_run_of_its_seed():
    seeds = [5, 6, 7]
    cfg = NavFilterConfig.anchors()
    tr = make_truth(3.0, cfg.imu_rate_hz, t_turn=1.0)
    nf3, *_ = _run(seeds, cfg=cfg, truth=tr)
    for i, s in enumerate(seeds):
        nf1, *_ = _run([s], cfg=cfg, truth=tr)
        np.testing.assert_array_equal(nf3.P[i], nf1.P[0])
        np.testing.assert_array_equal(nf3.attitude[i], nf1.attitude[0])
        np.testing.assert_array_equal(nf3.x[i], nf1.x[0])


def test_closed_loop_correction_leaves_the_posterior_residual():
    """After an update the corrected INS, re-measured against the same message, gives the
    posterior residual ``z - H dx`` (to second order), and the totals moved by dx."""
    cfg = NavFilterConfig.anchors()
    tr = make_truth(1.0, cfg.imu_rate_hz, t_turn=0.2)
    nf, *_ = _run([1, 2], cfg=cfg, truth=tr)
    x_before = nf.x.copy()
    rows = np.array([0, 1])
    tag = nf.time[rows].copy()
    v_msg = tr["v"][-1][None].repeat(2, axis=0) + 0.3
    nf._propagate(rows)
    z0 = velocity_residual(nf._context(rows, tag), v_msg)
    up = nf._update(rows, tag, {"velocity": v_msg})
    np.testing.assert_allclose(up.z, z0, atol=1e-12)
    z1 = velocity_residual(nf._context(rows, tag), v_msg)
    post = up.z - np.einsum("sij,sj->si", up.H, up.dx)
    np.testing.assert_allclose(z1, post, atol=1e-6 * np.abs(up.z).max())
    b = nf.blocks
    for name in ("accel_bias", "gyro_bias"):
        np.testing.assert_allclose(nf.x[:, b[name]], x_before[:, b[name]] + up.dx[:, b[name]])


def test_single_view_and_config_validation():
    cfg = NavFilterConfig.anchors()
    tr = make_truth(1.0, cfg.imu_rate_hz, t_turn=0.5)
    f = NavFilter(cfg, np.eye(3))
    f.reset(tr["C"][0], tr["v"][0], LAT0, LON0, H0)
    idx = np.arange(10, tr["t"].size + 1, 10)
    ups = f.step(tr["t"], tr["dth"], tr["dv"],
                 messages(tr["t"][idx - 1][None], velocity=tr["v"][idx][None]))
    assert len(ups) == idx.size and f.P.shape == (12, 12)
    assert f.error_covariance("case").shape == (3, 3)
    with pytest.raises(ConfigError, match="states"):
        NavFilterConfig(states=("velocity",))
    with pytest.raises(ConfigError, match="consider"):
        NavFilterConfig(consider=("gyro_bias",))
    with pytest.raises(ConfigError, match="measurements"):
        NavFilterConfig(measurements=("position",))
    with pytest.raises(ConfigError, match="history_s"):
        NavFilterConfig(nominal_latency_s=0.3)
    v1 = NavFilterConfig.v1()
    b, n, mask = state_blocks(v1)
    assert n == 52 and mask.sum() == 6 and list(b)[:4] == ["attitude", "velocity",
                                                           "accel_bias", "gyro_bias"]


def test_covariance_only_mode_reproduces_the_anchor_table_rows():
    """anchors.md's linear-covariance table with NavFilterConfig.anchors() in the
    covariance-only mode (exact increments, time tags only): heading 1-sigma of the
    coordinated 60 deg turn 0.76 / 0.59 mrad at 10 / 30 s, straight and level at its
    1 deg prior (17.5 mrad; only the Earth rate turns it, -0.06 mrad in 30 s) with the
    level axes at sigma_bias / g = 1.0 mrad.  The INS is never corrected."""
    cfg = NavFilterConfig.anchors()
    truths = make_truths(30.0, cfg.imu_rate_hz,
                         [dict(t_turn=1e9), dict(t_turn=0.0, roll_deg=60.0, ramp=1e-6)])
    nf = NavFilterBatch(cfg, np.eye(3), 2)
    nf.reset([0, 1], np.stack([tr["C"][0] for tr in truths]),
             np.stack([tr["v"][0] for tr in truths]), [LAT0] * 2, [LON0] * 2, [H0] * 2)
    dth = np.stack([tr["dth"] for tr in truths])
    dv = np.stack([tr["dv"] for tr in truths])
    t = np.tile(truths[0]["t"], (2, 1))
    heading = []
    k0 = 0
    for tc in (10.0, 30.0):
        k1 = int(round(tc * cfg.imu_rate_hz))
        tags = np.tile(np.arange(k0 + 10, k1 + 1, 10) / cfg.imu_rate_hz, (2, 1))
        m = LinkMessages(count=np.full(2, tags.shape[1]), receive_time=tags, time_tag=tags,
                         send_time=tags, values={})
        ups = nf.step(t[:, k0:k1], dth[:, k0:k1], dv[:, k0:k1], m, covariance_only=True)
        assert len(ups) == tags.shape[1] and all(np.all(u.dx == 0.0) for u in ups)
        heading.append(np.sqrt(nf.P[:, 2, 2]) * 1e3)
        k0 = k1
    heading = np.array(heading)  # (time, slot)
    np.testing.assert_allclose(heading[:, 1], [0.76, 0.59], atol=0.006)
    np.testing.assert_allclose(heading[:, 0], [17.45, 17.40], atol=0.03)
    np.testing.assert_allclose(np.sqrt(nf.P[0, [0, 1], [0, 1]]) * 1e3, 1.0, atol=0.01)
    for i, tr in enumerate(truths):
        np.testing.assert_allclose(nf.attitude[i], tr["C"][-1], atol=1e-12)


def test_a_lever_arm_message_waits_for_the_rate_at_its_validity_time():
    """With a lever arm the velocity residual needs the rate at the validity time, which a
    message tagged at the newest sample does not have yet (the interval after it): the
    message waits one sample and the residual of a perfect slave is zero (6e-11 m/s: the
    truth's rate at a grid point is the mean of the two intervals around it, as the
    filter's midpoint interpolation; holding the newest rate instead gives 0.047 m/s in
    this roll-in)."""
    cfg = NavFilterConfig.anchors(slave_model=NavFilterConfig.anchors().slave_model.perfect())
    tr = make_truth(4.0, cfg.imu_rate_hz, t_turn=1.0, ramp=1.0)
    r = np.array([2.0, 4.0, 0.5])
    dt = tr["dt"]
    w_b = tr["dth"] / dt
    w_grid = np.concatenate([w_b[:1], 0.5 * (w_b[1:] + w_b[:-1]), w_b[-1:]], axis=0)
    w_eb = w_grid - np.einsum("kji,kj->ki", tr["C"], earth.earth_rate_n(tr["lat"]))
    v_m = tr["v"] - np.einsum("kij,kj->ki", tr["C"], np.cross(w_eb, r))
    nf = NavFilterBatch(cfg, np.eye(3), 1, r)
    nf.reset([0], tr["C"][:1], v_m[:1], [LAT0], [LON0], [H0], omega_m0=w_eb[:1])
    idx = np.arange(10, tr["t"].size + 1, 10)
    ups = nf.step(tr["t"][None], tr["dth"][None], tr["dv"][None],
                  messages(tr["t"][idx - 1][None], velocity=v_m[idx][None]))
    assert len(ups) == idx.size - 1  # the last one waits for the next sample
    np.testing.assert_allclose(ups[0].time - ups[0].time_tag, dt)
    z = np.array([u.z[0] for u in ups])
    assert np.abs(z).max() < 1e-6, np.abs(z).max()


def test_the_filters_compact_propagation_equals_the_dense_products():
    """The filter's compact propagation (rows R of Phi and Qd only) against the dense
    ``Phi P Phi^T + Qd`` of the full model (v1's 49 states, flexure included), to rounding,
    exactly symmetric."""
    from alignenv.estimation.nav_filter import discretize_rows, propagate_covariance
    from alignenv.estimation.nav_model import _ACC, _moving_rows, _propagate_rows

    cfg = NavFilterConfig.v1()
    b, n, _ = state_blocks(cfg)
    rng = np.random.default_rng(0)
    S = 5
    acc = {k: rng.normal(0, 0.01, (S, 3, 6) if k in ("Cwx", "Cfx") else (S, 3, 3))
           for k in _ACC}
    A = integrated_dynamics(b, n, acc)
    L = rng.normal(size=(S, n, n))
    P = L @ np.swapaxes(L, 1, 2)
    m = np.array([2, 2, 3, 2, 1])
    tau = m / cfg.imu_rate_hz
    R, Phi_R, Qd = discretize(cfg, b, n, A, tau, m)
    Phi = np.tile(np.eye(n), (S, 1, 1))
    Phi[:, R] = Phi_R
    dense = Phi @ P @ np.swapaxes(Phi, 1, 2) + Qd
    np.testing.assert_allclose(propagate_covariance(P, R, Phi_R, Qd), dense,
                               atol=1e-13 * np.abs(dense).max())
    P2 = _propagate_rows(P, *discretize_rows(cfg, b, n, A[:, _moving_rows(b)], tau, m))
    np.testing.assert_allclose(P2, dense, atol=1e-13 * np.abs(dense).max())
    np.testing.assert_array_equal(P2, np.swapaxes(P2, 1, 2))
    np.testing.assert_allclose(Qd, np.swapaxes(Qd, 1, 2), atol=0)


def test_a_slot_reset_mid_run_equals_a_fresh_single_run():
    """Slots on their own clocks: slot 1 is reset after 1 s while slot 0 goes on; its next
    second (clock from 0, its own messages, one waiting across the calls) equals a fresh
    N = 1 filter fed the same, bit for bit."""
    cfg = NavFilterConfig.anchors()
    tr = make_truth(2.0, cfg.imu_rate_hz, t_turn=0.3)
    K = tr["t"].size // 2
    rng = np.random.default_rng(9)
    e = SlaveErrors(rng, cfg.slave_model)
    dth, dv = e.measure(tr["dth"], tr["dv"], tr["dt"])
    tags = tr["t"][np.arange(9, 2 * K, 10)] + 0.004  # off the sample grid: each one waits
    vel = tr["v"][np.arange(10, 2 * K + 1, 10)]

    def msgs(sel, shift):
        return messages((tags[sel] - shift)[None], velocity=vel[sel][None])

    first, second = np.arange(tags.size) < tags.size // 2, np.arange(tags.size) >= tags.size // 2
    nf = NavFilterBatch(cfg, np.eye(3), 2)
    nf.reset([0, 1], np.repeat(tr["C"][:1], 2, 0), np.repeat(tr["v"][:1], 2, 0), [LAT0] * 2,
             [LON0] * 2, [H0] * 2)
    both = np.stack
    m0 = msgs(first, 0.0)
    nf.step(both([tr["t"][:K]] * 2), both([dth[:K]] * 2), both([dv[:K]] * 2),
            messages(np.repeat(m0.time_tag, 2, 0), velocity=np.repeat(m0["velocity"], 2, 0)))
    # slot 1 starts again at the truth's state after 1 s, on a clock from 0
    nf.reset([1], tr["C"][K:K + 1], tr["v"][K:K + 1], [tr["lat"][K]], [tr["lon"][K]],
             [tr["h"][K]])
    shift = tr["t"][K - 1]
    ma, mb = msgs(second, 0.0), msgs(second, shift)
    nf.step(both([tr["t"][K:], tr["t"][K:] - shift]), both([dth[K:]] * 2), both([dv[K:]] * 2),
            messages(np.concatenate([ma.time_tag, mb.time_tag]),
                     velocity=np.concatenate([ma["velocity"], mb["velocity"]])))
    one = NavFilterBatch(cfg, np.eye(3), 1)
    one.reset([0], tr["C"][K:K + 1], tr["v"][K:K + 1], [tr["lat"][K]], [tr["lon"][K]],
              [tr["h"][K]])
    one.step((tr["t"][K:] - shift)[None], dth[None, K:], dv[None, K:], mb)
    np.testing.assert_array_equal(nf.P[1], one.P[0])
    np.testing.assert_array_equal(nf.attitude[1], one.attitude[0])
    np.testing.assert_array_equal(nf.x[1], one.x[0])
    assert nf.n_updates[1] == one.n_updates[0] > 0
