"""The optional numba kernels (alignenv.kernels, ALIGNENV_KERNELS=numba) against the numpy
reference they stand for.

The kernels are loops where numpy calls BLAS and ufunc reductions: the same
arithmetic in a different summation order (and BLAS may block or use FMA), so the
results agree to rounding, not bit for bit.  Per operation that is ~1e-16
relative; through the ~n = 12 term sums, a Cholesky solve and the Joseph form of
an update it stays below ~1e-13 of each array's scale.  The tolerance below is
therefore *relative to the largest entry of the array* (entries that cancel to
near zero carry the absolute rounding of the large ones), at 1e-12: two orders
above what is observed, far below any physical effect.

Whole seeded episodes with kernels on and off run in subprocesses (the switch is
read at import) and compare the final misalignment error and sigma at 1e-10
relative: the filter is contractive, so rounding differences do not grow (observed
with every kernel on: <= 4.2e-13 for the error, a small difference of estimate and
truth (~0.2-0.5 mrad out of a ~17 mrad mounting rotation, so the last-bit differences of
the DCMs are amplified ~100x), and <= 3.4e-16 for sigma, over 245-300 steps per episode).

Without numba these tests skip (``pytest.importorskip``), except the checks of the
switch itself.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from alignenv import kernels
from alignenv.estimation import kalman
from alignenv.estimation.filter import FilterConfig, TransferAlignmentFilter
from alignenv.sensors import FlexureConfig

RTOL = 1e-12
EPISODE_RTOL = 1e-10
SRC = str(Path(kernels.__file__).resolve().parents[1])


def _close(a, b, rtol: float = RTOL, scale: float | None = None) -> None:
    """max |a - b| <= rtol * scale, scale the largest |b| unless given."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape
    if scale is None:
        scale = float(np.max(np.abs(b))) if b.size else 0.0
    err = float(np.max(np.abs(a - b))) if b.size else 0.0
    assert err <= rtol * max(scale, 1e-300), (err, scale)


@pytest.fixture()
def nk():
    pytest.importorskip("numba")
    return kernels.load()


@pytest.fixture()
def numba_selected():
    pytest.importorskip("numba")
    prev = kernels.select("numba")
    yield
    kernels.select(prev)


def nk_module():
    return kernels.load()


def _run(env: dict[str, str], code: str) -> subprocess.CompletedProcess:
    e = dict(os.environ)
    e.pop(kernels.ENV_VAR, None)
    e.update(env)
    e["PYTHONPATH"] = SRC + os.pathsep + e.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,
                          timeout=600)


# ------------------------------------------------------------------ the switch
def test_default_is_numpy_when_unset():
    r = _run({}, "import alignenv.kernels as k; print(k.ACTIVE)")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "numpy"
    r = _run({kernels.ENV_VAR: "numpy"}, "import alignenv.kernels as k; print(k.ACTIVE)")
    assert r.stdout.strip() == "numpy"


def test_invalid_value_names_variable_and_allowed_values():
    # registration is lazy, so the variable is read where the kernels are first needed:
    # making an env (a bare ``import alignenv`` stays light and reads nothing)
    r = _run({kernels.ENV_VAR: "cuda"},
             "import gymnasium as gym, alignenv; gym.make('alignenv/TransferAlign-v0')")
    assert r.returncode != 0
    assert "ConfigError" in r.stderr and "ALIGNENV_KERNELS='cuda'" in r.stderr
    assert "'numpy'" in r.stderr and "'numba'" in r.stderr
    with pytest.raises(ValueError, match="ALIGNENV_KERNELS"):
        kernels.select("fortran")


def test_numba_requested_without_numba_raises_import_error():
    code = ("import sys; sys.modules['numba'] = None\n"
            "try:\n    import alignenv.kernels\n"
            "except ImportError as e:\n"
            "    print(type(e).__name__, isinstance(e, ImportError), e)\n")
    r = _run({kernels.ENV_VAR: "numba"}, code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("KernelsUnavailableError True")
    assert "ALIGNENV_KERNELS=numba needs numba" in r.stdout


def test_select_switches_new_filters_only(numba_selected):
    f = TransferAlignmentFilter()
    assert f._kern is not None
    kernels.select("numpy")
    assert TransferAlignmentFilter()._kern is None
    assert f._kern is not None


def test_filter_and_run_with_kernels_copy_and_pickle(numba_selected):
    """The choice is a flag (the kernel module itself does not pickle): a deepcopy or a
    pickle of a filter or an IMU keeps using the kernels (the greedy baseline deep-copies
    the filter)."""
    import copy
    import pickle

    from alignenv.sensors import Imu, preset

    f = TransferAlignmentFilter()
    imu = Imu(preset("tactical"), np.random.default_rng(0))
    for g in (copy.deepcopy(f), pickle.loads(pickle.dumps(f))):
        assert g._use_kernels and g._kern is kernels.load()
    for i in (copy.deepcopy(imu), pickle.loads(pickle.dumps(imu))):
        assert i._use_kernels


# ----------------------------------------------------------------- kernels
def _spd(rng, n, cond=1e6):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = np.logspace(0, -np.log10(cond), n) * rng.uniform(0.5, 2.0)
    d = np.diag(10.0 ** rng.uniform(-8, 0, n))  # mixed units
    P = d @ (Q * lam) @ Q.T @ d
    return 0.5 * (P + P.T)


def _update_problem(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 28))
    m = int(rng.choice([3, 6]))
    P = _spd(rng, n)
    H = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-3, 1, n)
    x = rng.standard_normal(n) * 1e-3
    z = rng.standard_normal(m) * 1e-2
    Rd = 10.0 ** rng.uniform(-8, -2, m)
    return x, P, z, H, Rd


def _update_errors(nk, seed):
    x, P, z, H, Rd = _update_problem(seed)
    ref = kalman.update_diag(x, P, z, H, Rd)
    got = nk.update_diag(x, P, z, H, Rd, kalman.DEFAULT_MIN_REL_EIG)
    assert got[5] == nk.OK
    assert np.array_equal(got[1], got[1].T)
    errs = [float(np.max(np.abs(g - r)) / np.max(np.abs(r)))
            for g, r in zip(got[:5], ref[:5], strict=True)]
    return errs, float(np.linalg.cond(ref[3]))


@pytest.mark.parametrize("seed", range(40))
def test_update_diag_matches_numpy(nk, seed):
    """Relative 1e-12 for y and S always, and for x, P and NIS (which go through
    S^-1) while S is conditioned like the filter's (cond(S) <= 1e3, see
    test_filter_intervals_match_numpy).  With a worse S their forward error is that of
    a linear solve, ~cond(S) * eps for *both* paths (observed up to 1.2e-11 at
    cond(S) = 2.6e5 on these random problems, whose P has condition numbers of
    1e15-1e19 from the mixed units; the error grows with cond(S), checked over 40
    seeds): bounded there by ``100 eps cond(S)``, the textbook bound with a margin."""
    errs, cond_s = _update_errors(nk, seed)
    x_err, p_err, y_err, s_err, nis_err = errs
    assert y_err <= RTOL and s_err <= RTOL, errs  # no solve in these
    bound = max(RTOL, 100 * np.finfo(float).eps * cond_s)
    for e in (x_err, p_err, nis_err):  # through S^-1
        assert e <= bound, (errs, cond_s)
        if cond_s <= 1e3:
            assert e <= RTOL, (errs, cond_s)


def test_update_diag_reports_s_not_positive_definite(nk):
    n = 6
    P = np.eye(n)
    H = np.zeros((3, n))
    H[:, 0] = 1.0  # three equal rows, zero R: S singular
    got = nk.update_diag(np.zeros(n), P, np.zeros(3), H, np.zeros(3), 1e-12)
    assert got[5] == nk.S_NOT_PD
    assert kalman.lapack.dpotrf(H @ P @ H.T, lower=1)[1] != 0  # numpy's potrf agrees


def test_update_diag_reports_floor_needed(nk):
    rng = np.random.default_rng(1)
    n = 5
    v = rng.standard_normal(n)
    P = np.outer(v, v) + 1e-20 * np.eye(n)  # correlation matrix far below the floor
    H = np.zeros((3, n))
    H[:, :3] = np.eye(3)
    got = nk.update_diag(np.zeros(n), P, np.zeros(3), H, np.ones(3), 1e-12)
    assert got[5] == nk.FLOOR_NEEDED
    ref = kalman.update_diag(np.zeros(n), P, np.zeros(3), H, np.ones(3))
    _close(kalman.floor_covariance(got[1]), ref[1], 1e-9)  # floored through eigh: looser
    assert not nk.floor_ok(np.array([[1.0, np.nan], [np.nan, 1.0]]), 1e-12)
    assert nk.floor_ok(np.array([[1.0, 2.0], [2.0, 1.0]]), 0.0)  # floor off


@pytest.mark.parametrize("has_prev", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_lever_dv_matches_numpy(nk, seed, has_prev):
    rng = np.random.default_rng(100 + seed)
    f = TransferAlignmentFilter(FilterConfig(lever_arm_m=tuple(rng.uniform(-3, 3, 3))))
    M = f.M
    dth = rng.standard_normal((M + 1, 3)) * 0.3 * f.dt
    if has_prev:
        f._a_prev = rng.standard_normal(3)
        f._dth_prev = rng.standard_normal(3) * 0.3 * f.dt
    a_prev = np.zeros(3) if f._a_prev is None else f._a_prev.copy()
    dth_prev = f._dth_prev.copy()
    dv_ref, A_ref = f._lever_dv(dth, True)
    dv, A = np.empty((M, 3)), np.empty((3, 3))
    nk.lever_dv(dth, f.dt, f.r, a_prev, has_prev, dth_prev, True, dv, A)
    _close(dv, dv_ref)
    _close(A, A_ref)
    _close(a_prev, f._a_prev)
    assert np.array_equal(dth_prev, f._dth_prev)


CONFIGS = {
    "default": FilterConfig(),
    "all_states": FilterConfig(states=("accel_bias", "gyro_bias", "accel_scale", "gyro_scale",
                                       "droop", "flexure", "lever_arm"),
                               flexure=FlexureConfig.flexible()),
    "flexure_lever": FilterConfig(states=("flexure", "lever_arm"),
                                  lever_arm_m=(-1.05, 2.9, 0.4)),
    "sf_only": FilterConfig(measurements=("specific_force",), states=("accel_bias",)),
    "rate_only_20hz": FilterConfig(measurements=("angular_rate",), rate_hz=20.0,
                                   states=("gyro_bias", "gyro_scale", "droop")),
    "none": FilterConfig(states=(), inflate_unmodelled=False),
}


def _samples(rng, k, dt):
    t = np.arange(k) * dt
    rate = np.stack([0.3 * np.sin(0.7 * t), 0.1 * np.cos(0.3 * t), 0.05 + 0.0 * t], axis=1)
    dth_m = rate * dt + rng.standard_normal((k, 3)) * 1e-6
    f = np.stack([2.0 * np.sin(0.5 * t), 1.0 + 0.0 * t, -9.80665 * (1.0 + 0.5 * np.sin(t))],
                 axis=1)
    dv_m = f * dt + rng.standard_normal((k, 3)) * 1e-4
    C = np.array([[1.0, -0.01, 0.005], [0.01, 1.0, -0.008], [-0.005, 0.008, 1.0]])
    dth_s = dth_m @ C + rng.standard_normal((k, 3)) * 1e-6
    dv_s = dv_m @ C + rng.standard_normal((k, 3)) * 1e-4
    return dth_m, dv_m, dth_s, dv_s


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_filter_intervals_match_numpy(name, numba_selected):
    """The compiled interval (lever arm, measurement, update) against the numpy one,
    update by update: state, covariance, estimate, innovation, S, NIS, H and R."""
    cfg = CONFIGS[name]
    fk = TransferAlignmentFilter(cfg)
    kernels.select("numpy")
    fn = TransferAlignmentFilter(cfg)
    assert fk._kern is nk_module() and fn._kern is None
    rng = np.random.default_rng(7)
    n_up = 0
    sf, rate = "specific_force" in cfg.measurements, "angular_rate" in cfg.measurements
    for batch in (1, 7, 12, 24, 3, 40, 24, 24, 60, 5, 120):
        samples = _samples(rng, batch, fn.dt)
        un = fn.add_samples(*samples)
        uk = fk.add_samples(*samples)
        assert len(un) == len(uk)
        for a, b in zip(uk, un, strict=True):
            n_up += 1
            # The innovation z - H x is a difference of nearly equal increments (slave
            # minus predicted): its rounding is relative to the increments, not to z.
            y_scale = fn.T * max(float(np.max(np.abs(b.f_m))) if sf else 0.0,
                                 float(np.max(np.abs(b.omega_m))) if rate else 0.0)
            _close(a.innovation, b.innovation, scale=y_scale)
            _close(a.S, b.S)
            # NIS = y' S^-1 y carries twice the relative error of y, which is relative to
            # y_scale (above), not to |y|.
            y_max = float(np.max(np.abs(b.innovation)))
            _close(a.nis, b.nis, rtol=RTOL * max(1.0, 2.0 * y_scale / y_max))
            _close(a.sigma, b.sigma)
            _close(a.f_m, b.f_m)
            _close(a.omega_m, b.omega_m)
            _close(a.C_ms_est, b.C_ms_est)
            _close(a.P_mu, b.P_mu)
        _close(fk.x, fn.x)
        _close(fk.P, fn.P)
        _close(fk.H, fn.H)
        _close(fk._Rd, fn._Rd)
        _close(fk.misalignment_estimate, fn.misalignment_estimate)
    assert n_up > 20


def test_filter_falls_back_on_singular_s(numba_selected):
    """Zero R floors (S singular in exact arithmetic) go through numpy's floored update."""
    cfg = FilterConfig(states=(), inflate_unmodelled=False, sf_noise_floor=1e-300,
                       rate_noise_floor=1e-300, slave_model=FilterConfig().slave_model)
    fk = TransferAlignmentFilter(cfg)
    kernels.select("numpy")
    fn = TransferAlignmentFilter(cfg)
    samples = tuple(np.zeros((40, 3)) for _ in range(4))
    un, uk = fn.add_samples(*samples), fk.add_samples(*samples)
    assert len(un) == len(uk) > 0
    _close(fk.P, fn.P)


# ----------------------------------------------------------------- episodes
EPISODE = """
import json, numpy as np, gymnasium as gym, alignenv, alignenv.kernels as K
out = {"active": K.ACTIVE, "runs": []}
for seed, kw in ((0, {}), (11, {}), (5, {"flexure": "rigid"})):
    env = gym.make("alignenv/TransferAlign-v0", **kw)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    done, n = False, 0
    while not done:
        _, r, term, trunc, info = env.step(env.action_space.sample())
        done, n = term or trunc, n + 1
    out["runs"].append({"n": n, "misalignment": float(info["misalignment"]),
                        "sigma": float(info["misalignment_sigma"]), "term": bool(term)})
    env.close()
print(json.dumps(out))
"""


def test_seeded_episodes_agree_with_kernels_on_and_off():
    pytest.importorskip("numba")
    res = {}
    for mode in ("numpy", "numba"):
        r = _run({kernels.ENV_VAR: mode}, EPISODE)
        assert r.returncode == 0, r.stderr[-2000:]
        res[mode] = json.loads(r.stdout.strip().splitlines()[-1])
        assert res[mode]["active"] == mode
    for a, b in zip(res["numba"]["runs"], res["numpy"]["runs"], strict=True):
        assert a["n"] == b["n"] and a["term"] == b["term"]
        for key in ("misalignment", "sigma"):
            assert abs(a[key] - b[key]) <= EPISODE_RTOL * abs(b[key]), (key, a, b)


# ----------------------------------------------------------------- sensors
@pytest.mark.parametrize("name", ["navigation", "tactical", "psins_tactical", "consumer",
                                  "lipton1967", "perfect"])
def test_imu_pair_matches_numpy(name, nk):
    """The compiled arithmetic of the paired triads against Imu._measure_pair: the same
    draws (same streams, same order), the Gauss-Markov bias by its recursion instead of
    the unrolled matrix product (a different rounding of the same sum, ~n eps of the
    bias), so relative 1e-12 of each output's scale; saturation and NaN as np.clip."""
    from alignenv.sensors import Imu, preset

    model = preset(name)
    ref = Imu(model, np.random.default_rng(3))
    got = Imu(model, np.random.default_rng(3))
    if not ref._paired:
        pytest.skip(f"{name}: triads not paired (the per-triad numpy path in both modes)")
    got._use_kernels = True
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 12, 24, 64, 5, 24):
        dth = rng.standard_normal((n, 3)) * 0.01
        dv = rng.standard_normal((n, 3)) * 0.1
        if n == 5:  # beyond saturation, inf and NaN
            dth[0, 0], dth[1, 1], dv[2, 2], dv[3, 0] = 1e3, -np.inf, np.nan, -1e4
        a_ref, b_ref = ref.measure(dth, dv)
        a_got, b_got = got.measure(dth, dv)
        for g, r in ((a_got, a_ref), (b_got, b_ref)):
            assert np.array_equal(np.isnan(g), np.isnan(r))
            fin = np.isfinite(r)
            assert np.array_equal(g[~fin], r[~fin], equal_nan=True)
            _close(g[fin], r[fin])
        _close(got.gyro_bias_instability, ref.gyro_bias_instability)
        _close(got.accel_bias_instability, ref.accel_bias_instability)


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-7, 1e-3, 0.3])
def test_slave_truth_matches_numpy(scale, nk):
    """The compiled slave truth (lever-arm specific force, Rodrigues coefficients of the
    flexure angles, both vectors rotated back and into slave axes) against the numpy
    functions AlignmentRun._slave_samples calls; angles around the 1e-6 rad switch to the
    series included.  Relative 1e-12 (summation order)."""
    from alignenv.nav.kinematics import lever_arm_specific_force
    from alignenv.sensors.mounting import rotate_back_coefficients, rotate_back_pair

    rng = np.random.default_rng(int(scale * 1e9) % 1000)
    K = 24
    phi = rng.standard_normal((K, 3)) * scale
    flex_r = rng.standard_normal((K, 3)) * scale
    w = rng.standard_normal((K, 3)) * 0.3
    wdot = rng.standard_normal((K, 3))
    f = rng.standard_normal((K, 3)) * 3.0 + np.array([0.0, 0.0, -9.8])
    r = rng.uniform(-3, 3, 3)
    C = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    f_r = lever_arm_specific_force(f, w, wdot, r)
    coef = rotate_back_coefficients(phi)
    w_ref, f_ref = rotate_back_pair(phi, coef, w + flex_r, f_r, C)
    w_s, f_s, last = nk.slave_truth(phi, flex_r, w, wdot, f, r, C)
    _close(w_s, w_ref)
    _close(f_s, f_ref)
    _close(last, [float(c[-1, 0]) for c in coef])


@pytest.mark.parametrize("substeps", [1, 3])
def test_paired_increments_match_numpy(substeps, nk):
    """The compiled paired increment integrators against paired_increments over batches
    of several sizes (the state carried across calls), relative 1e-12 (summation order
    of the sub-step sums); the carried state bit for bit (copied values)."""
    from alignenv.nav.kinematics import (
        IncrementIntegrator,
        paired_increments,
        paired_increments_compiled,
    )

    rng = np.random.default_rng(substeps)
    dt = 1.0 / 120.0
    ref = [IncrementIntegrator(dt, substeps) for _ in range(2)]
    got = [IncrementIntegrator(dt, substeps) for _ in range(2)]
    w0, f0 = rng.standard_normal(3), rng.standard_normal(3)
    for integ in ref + got:
        integ.reset(w0, f0)
    for n in (1, 2, 24, 7, 3, 48):
        n *= substeps
        args = [rng.standard_normal((n, 3)) * s for s in (0.3, 9.0, 0.3, 9.0)]
        (a_r, b_r), (c_r, d_r) = paired_increments(ref[0], ref[1], *args)
        (a_g, b_g), (c_g, d_g) = paired_increments_compiled(nk, got[0], got[1], *args)
        for g, r in ((a_g, a_r), (b_g, b_r), (c_g, c_r), (d_g, d_r)):
            _close(g, r)
        for ir, ig in zip(ref, got, strict=True):
            for sr, sg in zip(ir._state(), ig._state(), strict=True):
                _close(sg, sr)
        ref[0].set_previous_rate(args[0][-1] * 1.01)
        got[0].set_previous_rate(args[0][-1] * 1.01)
