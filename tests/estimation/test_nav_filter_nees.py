"""Seeded Monte Carlo consistency of the v1 filter (NEES) on a straight-and-level + turn
truth: the average NEES of N runs inside the two-sided chi-square interval of N x dof
(Bar-Shalom et al. 2001, §5.4), at checkpoints before and after the turn."""

from __future__ import annotations

import numpy as np

from alignenv.estimation.kalman import chi2_interval, nees
from alignenv.estimation.nav_filter import NAV_STATE_BLOCKS, NavFilterBatch, NavFilterConfig
from alignenv.nav.rotations import dcm_from_rotvec_batch, rotvec_from_dcm_batch

from .test_nav_filter import (
    H0,
    LAT0,
    LON0,
    SlaveErrors,
    body_motion_at_grid,
    make_truth,
    messages,
    truth_step,
)


def draw_slave(rng: np.random.Generator, cfg: NavFilterConfig, tr: dict):
    """One slot's mounting and slave IMU, drawn from *rng* in this order: the mounting
    C_ms from its prior, then the slave's errors (SlaveErrors of cfg.slave_model).  Returns
    (C_ms, errors, dth, dv): the truth's increments seen through both."""
    C_ms = dcm_from_rotvec_batch(rng.normal(0, cfg.prior_mounting_sigma))
    e = SlaveErrors(rng, cfg.slave_model)
    dth, dv = e.measure(tr["dth"] @ C_ms, tr["dv"] @ C_ms, tr["dt"])
    return C_ms, e, dth, dv


def step_chunk(nf: NavFilterBatch, tr: dict, dth: np.ndarray, dv: np.ndarray, k0: int,
               k1: int, msgs) -> None:
    """Step every slot over the grid samples k0..k1 - 1 with the messages *msgs*; no slot
    may fail."""
    nf.step(np.tile(tr["t"][k0:k1], (dth.shape[0], 1)), dth[:, k0:k1], dv[:, k0:k1], msgs)
    assert all(f is None for f in nf.failed)


def core_errors(nf: NavFilterBatch, tr: dict, k1: int, C_ms: np.ndarray, errs) -> np.ndarray:
    """The errors (N, 12) of attitude (rotvec of C_true C_est^T), velocity, accel_bias and
    gyro_bias (truth minus estimate) at grid point *k1*."""
    b = nf.blocks
    C_true = tr["C"][k1][None] @ C_ms
    psi = rotvec_from_dcm_batch(C_true @ np.swapaxes(nf.attitude, 1, 2))
    dvv = nf.velocity - tr["v"][k1][None]
    ba = np.array([e.b_a for e in errs]) - nf.x[:, b["accel_bias"]]
    bg = np.array([e.b_g for e in errs]) - nf.x[:, b["gyro_bias"]]
    return np.concatenate([psi, dvv, ba, bg], axis=1)


def monte_carlo(cfg: NavFilterConfig, seeds, duration: float, t_turn: float,
                checkpoints, every: int = 10, t_end: float | None = None):
    """Run one slot per seed on the turn truth; returns {checkpoint: (errors (N, 12),
    P (N, 12, 12))} of the 12 states attitude, velocity, accel_bias, gyro_bias."""
    tr = make_truth(duration, cfg.imu_rate_hz, t_turn=t_turn, t_end=t_end)
    N, K, dt = len(seeds), tr["t"].size, tr["dt"]
    nf = NavFilterBatch(cfg, np.eye(3), N)
    dth = np.zeros((N, K, 3))
    dv = np.zeros((N, K, 3))
    C_ms = np.zeros((N, 3, 3))
    errs = []
    vel_msgs = np.zeros((N, K // every, 3))
    for i, s in enumerate(seeds):
        rng = np.random.default_rng(s)
        C_ms[i], e, dth[i], dv[i] = draw_slave(rng, cfg, tr)
        vel_msgs[i] = tr["v"][every::every] + rng.normal(0, cfg.velocity_noise,
                                                          (K // every, 3))
        e0 = rng.normal(0, cfg.prior_velocity_sigma, 3)
        nf.reset([i], tr["C"][:1], (tr["v"][0] + e0)[None], [LAT0], [LON0], [H0])
        errs.append(e)
    out = {}
    k0 = 0
    for tc in checkpoints:
        k1 = int(round(tc / dt))
        cols = np.arange(k0 // every, k1 // every)
        tags = np.tile(tr["t"][(cols + 1) * every - 1], (N, 1))
        step_chunk(nf, tr, dth, dv, k0, k1, messages(tags, velocity=vel_msgs[:, cols]))
        out[tc] = (core_errors(nf, tr, k1, C_ms, errs), nf.P.copy())
        k0 = k1
    return out


def test_nees_of_the_12_state_filter_on_level_flight_and_a_turn_is_consistent():
    """30 runs of NavFilterConfig.anchors() (1 mg, 1 deg/h, VRW, ARW, 0.05 m/s velocity
    messages at 10 Hz, 1 deg prior): 8 s level (heading unobservable, at its prior),
    then a 30 deg coordinated turn (from 8 s).  The average NEES of the 12 states and of
    the attitude alone lie inside the 99 % chi-square interval of the sample at every checkpoint."""
    cfg = NavFilterConfig.anchors()
    seeds = list(range(100, 130))
    res = monte_carlo(cfg, seeds, duration=20.0, t_turn=8.0, checkpoints=(4.0, 8.0, 14.0, 20.0))
    lo12, hi12 = chi2_interval(12, len(seeds), 0.99)
    lo3, hi3 = chi2_interval(3, len(seeds), 0.99)
    for tc, (e, P) in res.items():
        a = nees(e, P).mean()
        a3 = nees(e[:, :3], P[:, :3, :3]).mean()
        print(f"t = {tc:4.1f} s: mean NEES 12 states {a:6.2f} [{lo12:.2f}, {hi12:.2f}], "
              f"attitude {a3:5.2f} [{lo3:.2f}, {hi3:.2f}], "
              f"heading sigma {np.sqrt(P[:, 2, 2]).mean() * 1e3:.2f} mrad")
        assert lo12 <= a <= hi12, (tc, a)
        assert lo3 <= a3 <= hi3, (tc, a3)


def monte_carlo_matching(cfg: NavFilterConfig, seeds, duration: float, t_turn: float,
                         checkpoints, r_nominal=(2.0, 4.0, 0.5), link_hz: float = 20.0,
                         t_end: float | None = None):
    """Velocity + attitude matching with a lever arm, an unknown latency (receive time
    tags ``s + L``) and the master's own attitude and velocity errors, one slot per seed.
    The kinematic profile is the slave station's; the master's CG velocity is the station's
    minus ``C_nm (w_em x r)``.  Returns {checkpoint: (errors (N, 19), P (N, 19, 19))} of
    attitude, velocity, accel_bias, gyro_bias, mounting, latency, lever_arm."""
    from alignenv.nav import earth

    tr = make_truth(duration, cfg.imu_rate_hz, t_turn=t_turn, t_end=t_end)
    N, K, dt = len(seeds), tr["t"].size, tr["dt"]
    every = int(round(cfg.imu_rate_hz / link_hz))
    r_nom = np.asarray(r_nominal, dtype=float)
    nf = NavFilterBatch(cfg, np.eye(3), N, r_nom)
    # the body rate at each grid point (the mean of the two intervals around it), w.r.t. Earth
    w_grid, _ = body_motion_at_grid(tr)
    w_ie = earth.earth_rate_n(tr["lat"])
    w_eb = w_grid - np.einsum("kji,kj->ki", tr["C"], w_ie)
    send = np.arange(every, K + 1, every)  # grid indices of the send times
    M = send.size
    dth = np.zeros((N, K, 3))
    dv = np.zeros((N, K, 3))
    C_ms, L, r_true, errs = np.zeros((N, 3, 3)), np.zeros(N), np.zeros((N, 3)), []
    tags = np.zeros((N, M))
    vel = np.zeros((N, M, 3))
    att = np.zeros((N, M, 3, 3))
    for i, s in enumerate(seeds):
        rng = np.random.default_rng(s)
        C_ms[i], e, dth[i], dv[i] = draw_slave(rng, cfg, tr)
        L[i] = cfg.nominal_latency_s + rng.normal(0, cfg.latency_sigma)
        r_true[i] = r_nom + rng.normal(0, cfg.lever_arm_sigma, 3)
        psi_m = rng.normal(0, cfg.master_attitude_sigma)
        dv_m0 = rng.normal(0, cfg.master_velocity_sigma, 3)
        # the master's velocity error grows by f_n x psi_m (its tilt)
        dv_m = dv_m0 + np.concatenate([[np.zeros(3)],
                                       np.cumsum(np.cross(tr["f_n"], psi_m) * dt, axis=0)])
        v_m = tr["v"] - np.einsum("kij,kj->ki", tr["C"], np.cross(w_eb, r_true[i]))
        tags[i] = send * dt + L[i]
        vel[i] = (v_m + dv_m)[send] + rng.normal(0, cfg.velocity_noise, (M, 3))
        noise = dcm_from_rotvec_batch(rng.normal(0, cfg.attitude_noise, (M, 3)))
        att[i] = noise @ dcm_from_rotvec_batch(-psi_m)[None] @ tr["C"][send]
        # the first message (at t = 0) initialises the slave INS
        C0 = dcm_from_rotvec_batch(-psi_m) @ tr["C"][0]
        nf.reset([i], C0[None], (v_m + dv_m)[0][None], [LAT0], [LON0], [H0],
                 omega_m0=w_eb[:1])
        errs.append(e)
    out = {}
    k0 = 0
    b = nf.blocks
    for tc in checkpoints:
        k1 = int(round(tc / dt))
        t_hi = k1 * dt
        # the messages sent in the chunk (each slot's latency differs: a message tagged
        # after the chunk's last sample waits in the filter for the next call)
        cols = np.flatnonzero((send * dt > (k0 * dt) - 1e-9) & (send * dt <= t_hi + 1e-9))
        step_chunk(nf, tr, dth, dv, k0, k1,
                   messages(tags[:, cols], velocity=vel[:, cols], attitude=att[:, cols]))
        dmu = rotvec_from_dcm_batch(np.swapaxes(nf.C_ms_est, 1, 2) @ C_ms)
        dL = (L - nf.latency)[:, None]
        dr = r_true - nf.lever_arm
        e = np.concatenate([core_errors(nf, tr, k1, C_ms, errs), dmu, dL, dr], axis=1)
        names = ("attitude", "velocity", "accel_bias", "gyro_bias", "mounting", "latency",
                 "lever_arm")
        keep = np.concatenate([np.arange(b[nm].start, b[nm].stop) for nm in names if nm in b])
        ek = np.concatenate([e[:, i0:i0 + NAV_STATE_BLOCKS[nm]] for nm, i0 in
                             zip(names, (0, 3, 6, 9, 12, 15, 16), strict=True) if nm in b],
                            axis=1)
        out[tc] = (ek, nf.P[:, keep][:, :, keep].copy())
        k0 = k1
    return out


def test_nees_of_attitude_matching_with_latency_lever_arm_and_master_errors():
    """30 runs of velocity + attitude matching (20 Hz) with mounting, latency and lever-arm
    states and the master's errors as Schmidt consider states: the 19-state average NEES
    and the attitude, mounting and latency NEES inside the 99 % chi-square intervals."""
    cfg = NavFilterConfig(states=("attitude", "velocity", "accel_bias", "gyro_bias", "mounting",
                                  "latency", "lever_arm"),
                          consider=("master_attitude", "master_velocity"),
                          measurements=("velocity", "attitude"), imu_rate_hz=100.0,
                          nominal_latency_s=0.0115, latency_sigma=0.005)
    seeds = list(range(200, 230))
    res = monte_carlo_matching(cfg, seeds, duration=12.0, t_turn=4.0,
                               checkpoints=(4.0, 8.0, 12.0))
    n_runs = len(seeds)
    for tc, (e, P) in res.items():
        for name, sl in (("all", slice(0, 19)), ("attitude", slice(0, 3)),
                         ("mounting", slice(12, 15)), ("latency", slice(15, 16)),
                         ("lever_arm", slice(16, 19))):
            a = nees(e[:, sl], P[:, sl, sl]).mean()
            dof = sl.stop - sl.start
            lo, hi = chi2_interval(dof, n_runs, 0.99)
            print(f"t = {tc:4.1f} s {name:9s}: mean NEES {a:6.2f} [{lo:.2f}, {hi:.2f}]")
            assert lo <= a <= hi, (tc, name, a)
        print(f"   latency sigma {np.sqrt(P[:, 15, 15]).mean() * 1e3:.2f} ms, "
              f"case heading sigma {np.sqrt(P[:, 2, 2]).mean() * 1e3:.3f} mrad")


def slave_truth(tr: dict, C_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact slave increments (N, K, 3) for the slave attitudes *C_ns* (N, K + 1, 3, 3) along
    the truth's velocity (no lever arm), from a batched truth strapdown (as make_truth);
    returns (dth, dv, C_true (N, K + 1, 3, 3) the truth strapdown's attitude)."""
    from alignenv.nav.strapdown import StrapdownBatch

    N, K, dt = C_ns.shape[0], tr["t"].size, tr["dt"]
    ins = StrapdownBatch(N, dt)
    ins.reset(np.arange(N), C_ns[:, 0], np.repeat(tr["v"][:1], N, 0), np.full(N, LAT0),
              np.full(N, LON0), np.full(N, H0))
    dth = np.zeros((N, K, 3))
    dv = np.zeros((N, K, 3))
    C_out = np.zeros_like(C_ns)
    C_out[:, 0] = C_ns[:, 0]
    for k in range(K):
        dth[:, k], dv[:, k] = truth_step(ins, C_ns[:, k + 1], tr["v"][k + 1])
        C_out[:, k + 1] = ins.C_nb
    return dth, dv, C_out


def test_nees_of_the_v1_filter_with_instrument_errors_and_flexure():
    """25 runs of NavFilterConfig.v1(): see :func:`v1_monte_carlo`."""
    for tc, checks in v1_monte_carlo(list(range(300, 325))).items():
        for name, (a, lo, hi) in checks.items():
            print(f"t = {tc:4.1f} s {name:11s}: mean NEES {a:6.2f} [{lo:.2f}, {hi:.2f}]")
            assert lo <= a <= hi, (tc, name, a)


def v1_monte_carlo(seeds, times=(5.0, 12.0), **overrides):
    """Runs of NavFilterConfig.v1() (without the lever-arm block: the truth is at the
    station) at 100 Hz with 20 Hz velocity + attitude messages: the slave's scale factors
    and cross-coupling drawn from its model, a GM2 flexure of the filter's own model, the
    master's errors, an unknown latency.  The average NEES of the case-frame and
    instrument-frame errors (error_covariance) and of the attitude, mounting, biases and
    instrument-error blocks inside the 99 % chi-square intervals, before and after a turn.
    Returns {time: {name: (mean NEES, lo, hi)}}."""
    from alignenv.nav.rotations import instrument_rotation
    from alignenv.sensors.flexure import gm2_discrete

    from .test_nav_filter import cross_matrix

    kw = dict(states=tuple(s for s in NavFilterConfig.v1().states if s != "lever_arm"),
              imu_rate_hz=100.0)
    kw.update(overrides)
    cfg = NavFilterConfig.v1(**kw)
    N = len(seeds)
    tr = make_truth(max(times), cfg.imu_rate_hz, t_turn=5.0)
    K, dt = tr["t"].size, tr["dt"]
    every = 5
    fx = cfg.flexure
    C_ms = np.zeros((N, 3, 3))
    theta = np.zeros((N, K + 1, 3))
    L = np.zeros(N)
    errs, psi_m, dv_m0 = [], np.zeros((N, 3)), np.zeros((N, 3))
    rngs = [np.random.default_rng(s) for s in seeds]
    for i, rng in enumerate(rngs):
        C_ms[i] = dcm_from_rotvec_batch(rng.normal(0, cfg.prior_mounting_sigma))
        for a in range(3):
            # the GM2 flexure from its stationary distribution, exact discrete steps
            Phi, Qd = gm2_discrete(fx.natural_frequency[a], fx.damping[a], fx.sigma[a], dt)
            Lq = np.linalg.cholesky(Qd + 1e-30 * np.eye(2))
            x = rng.normal(0, [fx.sigma[a], fx.natural_frequency[a] * fx.sigma[a]])
            w = rng.standard_normal((K + 1, 2)) @ Lq.T
            for k in range(K + 1):
                theta[i, k, a] = x[0]
                x = Phi @ x + w[k]
        L[i] = cfg.nominal_latency_s + rng.normal(0, cfg.latency_sigma)
        psi_m[i] = rng.normal(0, cfg.master_attitude_sigma)
        dv_m0[i] = rng.normal(0, cfg.master_velocity_sigma, 3)
    C_ns = tr["C"][None] @ dcm_from_rotvec_batch(theta) @ C_ms[:, None]
    dth_t, dv_t, C_true = slave_truth(tr, C_ns)
    dth = np.zeros_like(dth_t)
    dv = np.zeros_like(dv_t)
    send = np.arange(every, K + 1, every)
    M = send.size
    vel = np.zeros((N, M, 3))
    att = np.zeros((N, M, 3, 3))
    nf = NavFilterBatch(cfg, np.eye(3), N)
    # the master's body rate and specific force in its messages (the truth's, at the
    # master's reference point: no lever arm)
    w_grid, f_grid = body_motion_at_grid(tr)
    rate = np.tile(w_grid[send], (N, 1, 1))
    sf = np.tile(f_grid[send], (N, 1, 1))
    for i, rng in enumerate(rngs):
        e = SlaveErrors(rng, cfg.slave_model, scale=True, cross=True)
        dth[i], dv[i] = e.measure(dth_t[i], dv_t[i], dt)
        errs.append(e)
        dv_m = dv_m0[i] + np.concatenate([[np.zeros(3)], np.cumsum(
            np.cross(tr["f_n"], psi_m[i]) * dt, axis=0)])
        vel[i] = (tr["v"] + dv_m)[send] + rng.normal(0, cfg.velocity_noise, (M, 3))
        att[i] = dcm_from_rotvec_batch(rng.normal(0, cfg.attitude_noise, (M, 3))) @ \
            dcm_from_rotvec_batch(-psi_m[i])[None] @ tr["C"][send]
        C0 = dcm_from_rotvec_batch(-psi_m[i]) @ tr["C"][0]
        nf.reset([i], C0[None], (tr["v"][0] + dv_m0[i])[None], [LAT0], [LON0], [H0])
    tags = send[None] * dt + L[:, None]
    b = nf.blocks
    k0 = 0
    out = {}
    for tc in times:
        k1 = int(round(tc / dt))
        cols = np.flatnonzero((send > k0) & (send <= k1))
        step_chunk(nf, tr, dth, dv, k0, k1,
                   messages(tags[:, cols], velocity=vel[:, cols], attitude=att[:, cols],
                            rate=rate[:, cols], specific_force=sf[:, cols]))
        k0 = k1
        Ct = C_true[:, k1]
        E_a = np.array([np.diag(e.s_a) + cross_matrix(e.c_a) for e in errs])
        C_ni = Ct @ dcm_from_rotvec_batch(instrument_rotation(E_a))
        checks = {
            "case": (rotvec_from_dcm_batch(np.swapaxes(nf.frame_attitude("case"), 1, 2) @ Ct),
                     nf.error_covariance("case")),
            "instrument": (rotvec_from_dcm_batch(
                np.swapaxes(nf.frame_attitude("instrument"), 1, 2) @ C_ni),
                nf.error_covariance("instrument")),
        }
        truth = {
            "mounting": rotvec_from_dcm_batch(np.swapaxes(nf.C_ms_est, 1, 2) @ C_ms),
            "accel_bias": np.array([e.b_a for e in errs]) - nf.x[:, b["accel_bias"]],
            "gyro_bias": np.array([e.b_g for e in errs]) - nf.x[:, b["gyro_bias"]],
            "accel_scale": np.array([e.s_a for e in errs]) - nf.x[:, b["accel_scale"]],
            "gyro_scale": np.array([e.s_g for e in errs]) - nf.x[:, b["gyro_scale"]],
            "accel_cross": np.array([e.c_a for e in errs]) - nf.x[:, b["accel_cross"]],
            "gyro_cross": np.array([e.c_g for e in errs]) - nf.x[:, b["gyro_cross"]],
            "latency": (L - nf.latency)[:, None],
        }
        if "flexure" in b:
            truth["flexure"] = theta[:, k1] - nf.x[:, b["flexure"]][:, :3]
        for name, err in truth.items():
            s = b[name]
            if name == "flexure":
                s = slice(s.start, s.start + 3)
            checks[name] = (err, nf.P[:, s, s])
        out[tc] = {}
        for name, (err, P) in checks.items():
            lo, hi = chi2_interval(err.shape[1], N, 0.99)
            out[tc][name] = (float(nees(err, P).mean()), lo, hi)
    return out
