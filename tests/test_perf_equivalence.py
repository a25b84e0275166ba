"""The fast paths of issue 8 (docs/performance.md) against the plain formulas they replace.

Each optimized routine must give the *same bits* as the straightforward numpy
code it stands for (same operations per element, in the same order), so that
seeded episodes stay bit-identical; the comparisons below are exact
(``np.array_equal``) wherever that is the claim.  The autopilot law is batched
(issue 14) and compared to the plain formulas to rounding.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from alignenv.errors import ConfigError, FilterDiverged
from alignenv.estimation.kalman import floor_covariance, update
from alignenv.nav import rotations
from alignenv.nav.kinematics import IncrementIntegrator, cross, paired_increments
from alignenv.sensors import TERMS, Imu, preset
from alignenv.sensors.flexure import Flexure, FlexureConfig
from alignenv.sensors.mounting import rotate_back_coefficients, rotate_back_pair
from alignenv.sim.aircraft import COL, N_RAW, AircraftConfig
from alignenv.sim.autopilot import (
    Autopilot,
    AutopilotBatch,
    AutopilotConfig,
    Command,
    CommandBatch,
    LoopState,
)
from alignenv.units import FT, G0


def _cross_ref(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


@pytest.mark.parametrize("sa,sb", [((12, 3), (12, 3)), ((2, 24, 3), (2, 24, 3)),
                                   ((24, 3), (2, 24, 3)), ((3,), (3,)), ((5, 3), (3,))])
def test_cross_is_the_component_formula(sa: tuple[int, ...], sb: tuple[int, ...]) -> None:
    rng = np.random.default_rng(0)
    a = rng.standard_normal(sa) * 10.0 ** rng.uniform(-6, 3, sa)
    b = rng.standard_normal(sb) * 10.0 ** rng.uniform(-6, 3, sb)
    assert np.array_equal(cross(a, b), _cross_ref(a, b))
    assert np.array_equal(cross(a, b), np.cross(a, b))


def test_cross_of_integer_arrays_is_float() -> None:
    out = cross(np.array([[1, 0, 0]]), np.array([[0, 1, 0]]))
    assert out.dtype == np.float64 and np.array_equal(out, [[0.0, 0.0, 1.0]])


@pytest.mark.parametrize("substeps", [1, 4])
def test_paired_increments_equal_two_integrators(substeps: int) -> None:
    rng = np.random.default_rng(1)
    dt = 1.0 / 120.0
    sep = [IncrementIntegrator(dt, substeps), IncrementIntegrator(dt, substeps)]
    par = [IncrementIntegrator(dt, substeps), IncrementIntegrator(dt, substeps)]
    w0, f0 = rng.standard_normal((2, 3)), rng.standard_normal((2, 3))
    for i in range(2):
        sep[i].reset(w0[i], f0[i])
        par[i].reset(w0[i], f0[i])
    for _ in range(4):
        w = rng.standard_normal((2, 24, 3))
        f = rng.standard_normal((2, 24, 3)) * 9.8
        ref = [sep[i](w[i], f[i]) for i in range(2)]
        got = paired_increments(par[0], par[1], w[0], f[0], w[1], f[1])
        for i in range(2):
            assert np.array_equal(got[i][0], ref[i][0])
            assert np.array_equal(got[i][1], ref[i][1])
        sep[1].set_previous_rate(w[1, -1] * 1.01)
        par[1].set_previous_rate(w[1, -1] * 1.01)


def test_paired_increments_fall_back_for_different_batches() -> None:
    a, b = IncrementIntegrator(0.01), IncrementIntegrator(0.01)
    a2, b2 = IncrementIntegrator(0.01), IncrementIntegrator(0.01)
    w = np.ones((6, 3))
    got = paired_increments(a, b, w, w, w[:3], w[:3])
    assert np.array_equal(got[0][1], a2(w, w)[1]) and np.array_equal(got[1][1], b2(w[:3], w[:3])[1])


@pytest.mark.parametrize("cfg", [FlexureConfig(droop_per_g=(-1e-3, 0.0, 0.0)),
                                 FlexureConfig.flexible()])
def test_flexure_angles_equal_sample(cfg: FlexureConfig) -> None:
    a = Flexure(cfg, np.random.default_rng(3), 1.0 / 120.0)
    b = Flexure(cfg, np.random.default_rng(3), 1.0 / 120.0)
    rng = np.random.default_rng(4)
    for _ in range(3):
        nz = 1.0 + rng.standard_normal(25)
        assert np.array_equal(a.angles(nz), b.sample(nz)[0])
        assert np.array_equal(a.x, b.x)
    with pytest.raises(ConfigError):
        a.angles(np.array([1.0, np.nan]))


def _rotate_back(phi: np.ndarray, a: np.ndarray, b: np.ndarray, th2: np.ndarray,
                 v: np.ndarray) -> np.ndarray:
    """The numpy oracle: ``exp([phi x])^T v`` row-wise,
    ``v - a phi x v + b (phi (phi . v) - v |phi|^2)``, one batch at a time."""
    pv = (phi * v).sum(axis=1)
    return v - a[:, None] * cross(phi, v) + b[:, None] * (phi * pv[:, None]
                                                          - v * th2[:, None])


def test_rotate_back_pair_equals_one_batch_at_a_time() -> None:
    rng = np.random.default_rng(5)
    Cc = rotations.dcm_from_rotvec(np.array([0.01, -0.02, 0.03]))
    for scale, k, C in ((1e-3, 24, Cc), (1e-7, 24, Cc), (1e-3, 1, Cc), (1e-3, 1, Cc.T),
                        (1e-3, 5, np.asfortranarray(Cc))):  # 1e-7: below the series threshold
        th = rng.standard_normal((k, 3)) * scale
        th[0] = 0.0
        v1, v2 = rng.standard_normal((2, k, 3)) * 10.0 ** rng.uniform(-3, 2)
        t2 = (th * th).sum(axis=1)
        a, b = rotations.rodrigues_coefficients(t2)
        r1, r2 = rotate_back_pair(th, rotate_back_coefficients(th), v1, v2, C)
        assert np.array_equal(r1, _rotate_back(th, a, b, t2, v1) @ C)
        assert np.array_equal(r2, _rotate_back(th, a, b, t2, v2) @ C)


def test_update_with_a_diagonal_R_as_a_vector_is_the_full_R_update() -> None:
    rng = np.random.default_rng(6)
    n, m = 12, 6
    A = rng.standard_normal((n, n))
    P = A @ A.T + n * np.eye(n)
    x, z, H = rng.standard_normal(n), rng.standard_normal(m), rng.standard_normal((m, n))
    Rd = rng.uniform(0.1, 1.0, m)
    diag = update(x, P, z, H, Rd)
    full = update(x, P, z, H, np.diag(Rd))
    np.testing.assert_allclose(full.P, diag.P, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(full.x, diag.x, rtol=1e-12, atol=1e-14)
    assert np.array_equal(diag.innovation, z - H @ x) and np.array_equal(diag.S, diag.S.T)


@pytest.mark.parametrize("bad", [np.full((2, 2), np.nan), np.array([[1.0, np.nan], [np.nan, 1.0]]),
                                 np.array([[np.inf, 0.0], [0.0, 1.0]]),
                                 np.array([[1.0, np.inf], [np.inf, 1.0]])])
def test_floor_covariance_raises_on_non_finite(bad: np.ndarray) -> None:
    with pytest.raises(FilterDiverged):
        floor_covariance(bad)


@pytest.mark.parametrize("name", ["tactical", "navigation", "consumer", "lipton1967"])
def test_imu_triads_are_independent_and_batch_split_invariant(name: str) -> None:
    """The IMU measures both triads in one stacked pass (issue 14 removed the per-triad
    path): each triad's output equals that of an IMU whose other triad is perfect, and a
    sequence of batches (single rows, more than one Gauss-Markov block of 64, more than one
    pre-drawn block of 256 normals) equals one call with all rows (to rounding)."""
    model = preset(name)
    lengths = (24, 24, 1, 70, 24, 1, 2, 3, 12, 300)
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        xs = [(rng.standard_normal((n, 3)) * 1e-3,
               rng.standard_normal((n, 3)) * 10.0 ** rng.uniform(-3, 1)) for n in lengths]
        a = Imu(model, np.random.default_rng(seed))
        gyro_only = Imu(replace(model, accel=model.accel.without(*TERMS)),
                        np.random.default_rng(seed))
        accel_only = Imu(replace(model, gyro=model.gyro.without(*TERMS)),
                         np.random.default_rng(seed))
        parts = []
        for dth, dv in xs:
            ga, aa = a.measure(dth, dv)
            parts.append((ga, aa))
            np.testing.assert_allclose(ga, gyro_only.measure(dth, dv)[0], rtol=1e-13, atol=0)
            np.testing.assert_allclose(aa, accel_only.measure(dth, dv)[1], rtol=1e-13, atol=0)
        one = Imu(model, np.random.default_rng(seed))
        g1, a1 = one.measure(np.vstack([x[0] for x in xs]), np.vstack([x[1] for x in xs]))
        np.testing.assert_allclose(np.vstack([p[0] for p in parts]), g1, rtol=1e-12, atol=1e-20)
        np.testing.assert_allclose(np.vstack([p[1] for p in parts]), a1, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(a.gyro_bias_instability, one.gyro_bias_instability,
                                   rtol=1e-12, atol=0)


def _whole_angle_ref(C: np.ndarray) -> float:
    c = 0.5 * (C[0, 0] + C[1, 1] + C[2, 2] - 1.0)
    w = np.array([C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1]])
    return math.atan2(0.5 * float(np.linalg.norm(w)), c)


def test_rotations_on_floats_equal_the_array_formulas() -> None:
    rng = np.random.default_rng(10)
    for _ in range(200):
        u = rng.standard_normal(3)
        phi = u / np.linalg.norm(u) * 10.0 ** rng.uniform(-8, 0.4)  # |phi| < 2.6 rad
        C = rotations.dcm_from_rotvec(phi)
        K = rotations.skew(phi)
        th2 = float(phi @ phi)
        if th2 >= 1e-12:
            th = math.sqrt(th2)
            ref = np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th2 * (K @ K)
            assert np.array_equal(C, ref)
        assert rotations.whole_angle(C) == _whole_angle_ref(C)
        np.testing.assert_allclose(rotations.rotvec_from_dcm(C), phi, rtol=1e-6, atol=1e-15)


# ------------------------------------------------------------------ round 3
def _bits(values: object) -> bytes:
    return np.asarray(values, dtype=float).tobytes()  # -0.0 != 0.0, NaN == NaN


def _controls_ref(ap: Autopilot, s: LoopState, cmd: Command,
                  row: Any) -> tuple[float, float, float, float]:
    """``Autopilot.controls`` before round 3 (attribute reads, ``min``/``max`` limits)."""
    g, c, dt = ap.gains, ap.config, ap.dt
    phi, theta = row[COL["phi-rad"]], row[COL["theta-rad"]]
    p, q, r = row[COL["pi-rad_sec"]], row[COL["qi-rad_sec"]], row[COL["ri-rad_sec"]]
    vt = row[COL["vtrue-fps"]] * FT
    beta = row[COL["beta-rad"]]
    h = row[COL["geod-alt-ft"]] * FT
    hdot = -row[COL["v-down-fps"]] * FT
    n = -row[COL["fbz-total-lbs"]] / row[COL["mass-slugs"]] \
        * (4.4482216152605 / 14.593902937206364) / G0
    bank = min(c.max_bank, max(-c.max_bank, cmd.bank))
    p_cmd = g.k_phi * ((bank - phi + math.pi) % (2.0 * math.pi) - math.pi) + cmd.bank_rate
    p_cmd = min(c.max_roll_rate, max(-c.max_roll_rate, p_cmd))
    aileron = ap.trim["fcs/aileron-cmd-norm"] + g.k_p_ff * p_cmd + g.k_p * (p_cmd - p)
    if cmd.load_factor is None:
        cphi = max(math.cos(phi), 0.2)
        a_v = g.k_h * (s.h_ref - h) - g.k_hdot * hdot
        a_v = min(g.max_level_accel, max(-g.max_level_accel, a_v))
        if cmd.load_factor_offset != 0.0:
            s.h_ref = h
            a_v = 0.0
        n_c = math.cos(theta) / cphi + a_v / G0 + cmd.load_factor_offset
    else:
        n_c = cmd.load_factor
    n_c = min(c.max_load_factor, max(c.min_load_factor, n_c))
    e_n = n_c - n
    s.int_n = min(5.0, max(-5.0, s.int_n + e_n * dt))
    elevator = ap.trim["fcs/elevator-cmd-norm"] - (g.k_n * e_n + g.ki_n * s.int_n) + g.k_q * q
    r_turn = G0 * math.sin(phi) * math.cos(theta) / max(vt, 1.0)
    rudder = ap.trim["fcs/rudder-cmd-norm"] + g.k_beta * beta + g.k_r * (r - r_turn) \
        + g.k_r_ff * r_turn
    if cmd.throttle is not None:
        throttle = cmd.throttle
    else:
        v_c = (s.v_ref if cmd.airspeed is None else cmd.airspeed) + cmd.airspeed_offset
        e_v = v_c - vt
        s.int_v = min(50.0, max(-50.0, s.int_v + e_v * dt))
        throttle = ap.trim["fcs/throttle-cmd-norm"] + g.k_v * e_v + g.ki_v * s.int_v
    return aileron, elevator, rudder, throttle


_TRIM = {"fcs/aileron-cmd-norm": 0.01, "fcs/elevator-cmd-norm": -0.07,
         "fcs/rudder-cmd-norm": -0.002, "fcs/throttle-cmd-norm": 0.6}
_COMMANDS = [Command(), Command(bank=0.5), Command(bank=2.0, bank_rate=0.3),
             Command(load_factor=2.0), Command(load_factor=-5.0), Command(load_factor=20.0),
             Command(airspeed=200.0), Command(throttle=0.7), Command(airspeed_offset=-10.0),
             Command(load_factor_offset=1.0), Command(load_factor_offset=-0.5, bank=-1.0),
             Command(bank=-3.0, airspeed=50.0, airspeed_offset=3.0), Command(bank=-0.0)]


def _rows(rng: np.random.Generator, n: int) -> np.ndarray:
    """Rows around a cruise state, widely scattered, with NaN, infinities and signed zeros."""
    base = np.zeros(N_RAW)
    base[COL["geod-alt-ft"]], base[COL["vtrue-fps"]] = 16400.0, 720.0
    base[COL["fbz-total-lbs"]], base[COL["mass-slugs"]] = -20000.0, 620.0
    rows = base + rng.standard_normal((n, N_RAW)) * np.maximum(np.abs(base), 1.0) \
        * 10.0 ** rng.uniform(-3, 0.5, (n, N_RAW))
    special = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, 0.2])
    mask = rng.random((n, N_RAW)) < 0.03
    rows[mask] = rng.choice(special, mask.sum())
    return rows


@pytest.mark.parametrize("name", ["f16", "c172p"])
def test_batched_autopilot_law_is_the_plain_controls(name: str) -> None:
    """The batched law (numpy on (N,) arrays, issue 14) against the plain formulas on Python
    floats above, slot by slot, over many intervals: equal to rounding (it replaced the
    hand-inlined float law, which was bit-identical to them)."""
    rng = np.random.default_rng(11)
    cfg = AutopilotConfig.for_aircraft(name)
    n = len(_COMMANDS)
    ap = AutopilotBatch(name, 120.0, cfg, n)
    rows = _rows(rng, 400 * n)
    rows = rows[np.isfinite(rows).all(axis=1) & (rows[:, COL["mass-slugs"]] != 0.0)]
    trim = np.array([_TRIM[k] for k in ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm",
                                        "fcs/rudder-cmd-norm", "fcs/throttle-cmd-norm")])
    ap.reset(range(n), rows[:n], np.tile(trim, (n, 1)))
    ref = [LoopState(0.0, 0.0, float(ap.h_ref[i]), float(ap.v_ref[i])) for i in range(n)]
    single = Autopilot(name, dict(_TRIM), 120.0, cfg)
    cmd = CommandBatch.from_commands(_COMMANDS)
    for k in range(n, rows.shape[0] - n, n):
        block = rows[k:k + n]
        got = ap.controls(cmd, block)
        for i, c in enumerate(_COMMANDS):
            want = _controls_ref(single, ref[i], c, block[i].tolist())
            np.testing.assert_allclose(got[i], want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ap.int_n, [s.int_n for s in ref], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ap.int_v, [s.int_v for s in ref], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(ap.h_ref, [s.h_ref for s in ref])


def test_set_controls_clips_to_the_control_ranges() -> None:
    from alignenv.sim.aircraft import Aircraft

    ac = Aircraft(AircraftConfig("f16"))
    got: list[float] = []
    ac._ctrl_setters = (got.append,) * 4  # type: ignore[assignment]
    r = float(ac.control_max[2])
    values = [np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 1.5, -1.5, r, -r, 2 * r,
              1e-300, -1e-300]
    rng = np.random.default_rng(12)
    for _ in range(300):
        a, e, u, t = rng.choice(values, 4)
        ac.set_controls(a, e, u, t)
        assert got == [min(1.0, max(-1.0, a)), min(1.0, max(-1.0, e)), min(r, max(-r, u)),
                       min(1.0, max(0.0, t))]
        got.clear()


def _special_floats(rng: np.random.Generator, n: int) -> list[float]:
    """float64 values around every edge of a float32 cast and of the bounds +-1, +-10."""
    f32 = np.finfo(np.float32)
    edges = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 10.0, -10.0, float(f32.max),
             -float(f32.max), float(f32.max) * (1 + 2.0 ** -25), 1e39, -1e39, 1e-46, -1e-46,
             float(f32.tiny), float(f32.smallest_subnormal) / 2, 1e308, -1e308]
    x = list(rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 1.5, n))
    # float64 values halfway (and next to halfway) between two float32 neighbours
    lo = rng.uniform(-12, 12, n).astype(np.float32)
    hi = np.nextafter(lo, np.float32(np.inf))
    mid = (lo.astype(float) + hi.astype(float)) / 2
    x += list(mid) + list(np.nextafter(mid, np.inf)) + list(np.nextafter(mid, -np.inf))
    x += edges * 3
    rng.shuffle(x)
    return [float(v) for v in x]


def test_bounded_float32_is_cast_nan_to_num_clip() -> None:
    from alignenv.envs.transfer_align import OBS_BOUND, _bounded_float32

    rng = np.random.default_rng(13)
    vals = _special_floats(rng, 3000)
    for k in (16, 19, len(vals)):
        for start in range(0, len(vals) - k + 1, k):
            v = vals[start:start + k]
            o = np.zeros(k, dtype=np.float32)
            with np.errstate(all="ignore"):  # overflow in the cast (1e39 -> inf)
                for i, x in enumerate(v):  # item assignment, as the observation was filled
                    o[i] = x
                if not np.isfinite(o).all():
                    np.nan_to_num(o, copy=False, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
            np.minimum(np.maximum(o, -OBS_BOUND, out=o), OBS_BOUND, out=o)
            got = _bounded_float32(v)
            assert got.dtype == np.float32 and got.tobytes() == o.tobytes()
    # the slice assignment of a float64 array (the log-sigma block) casts alike
    arr = np.array(vals[:999])
    o = np.zeros(999, dtype=np.float32)
    with np.errstate(all="ignore"):
        o[:] = arr
        assert np.array(arr.tolist(), dtype=np.float32).tobytes() == o.tobytes()


@pytest.mark.parametrize("lim", [5.0, 0.0, -0.0, 150.0, 1e-300])
def test_reward_mean_excess_is_np_mean(lim: float) -> None:
    from alignenv.envs.rewards import _mean_excess, _mean_shortfall

    rng = np.random.default_rng(15)
    for n in (0, 1, 3, 7, 8, 9, 24, 25, 64, 200):
        for scale in (0.5, 1.0, 1.02, 3.0):
            for signs in (False, True):
                x = np.abs(rng.standard_normal(n)) * scale * (lim if lim else 1.0)
                if signs:
                    x = np.where(rng.random(n) < 0.5, -x, x)
                if n > 2 and scale == 1.02:
                    x[1] = lim  # exactly at the limit
                    x[2] = np.nan if signs else x[2]
                for y in (x, np.abs(x), -x, x * 0.0, -(x * 0.0)):
                    with np.errstate(all="ignore"), warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)
                        want = float(np.mean(np.maximum(y - lim, 0.0)))
                        want_s = float(np.mean(np.maximum(lim - y, 0.0)))
                        got, got_s = _mean_excess(y, lim), _mean_shortfall(y, lim)
                    assert _bits(got) == _bits(want) and _bits(got_s) == _bits(want_s)


def test_seed_words_as_uint32_array_give_the_same_streams() -> None:
    """scenario.run._streams and Imu.reset seed from a uint32 array of the four drawn words."""
    from alignenv.scenario.run import _streams

    rng = np.random.default_rng(16)
    cases = [[0, 0, 0, 0], [2**32 - 1] * 4, [0, 1, 0, 2**31]]
    cases += [rng.integers(0, 2**32, size=4).tolist() for _ in range(200)]
    for words in cases:
        a = np.random.SeedSequence(words)
        b = np.random.SeedSequence(np.array(words, dtype=np.uint32))
        assert np.array_equal(a.pool, b.pool)
        for ca, cb in zip(a.spawn(6), b.spawn(6), strict=True):
            assert np.array_equal(ca.generate_state(4, np.uint64),
                                  cb.generate_state(4, np.uint64))
            ga, gb = np.random.default_rng(ca), np.random.default_rng(cb)
            assert ga.bit_generator.state == gb.bit_generator.state
            assert ga.standard_normal(5).tobytes() == gb.standard_normal(5).tobytes()
    # the helper itself against the list form, from the same parent stream
    for seed in range(20):
        r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
        ref = [np.random.default_rng(s) for s in
               np.random.SeedSequence(r1.integers(0, 2**32, size=4).tolist()).spawn(6)]
        got = _streams(r2)
        assert [g.bit_generator.state for g in got] == [g.bit_generator.state for g in ref]
        assert r1.bit_generator.state == r2.bit_generator.state
