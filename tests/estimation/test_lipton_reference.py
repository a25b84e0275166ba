"""The Lipton reference along a flight, on synthetic match vectors (no JSBSim): the per-vector
alphas against direct calls of alignenv.theory, straight and level gives the one-vector answer,
two vectors give the composite, monotonicity, the pool against brute force, the thesis' worked
numbers, thresholds, and cost per update."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from alignenv.errors import ConfigError
from alignenv.estimation.lipton_reference import LiptonReference, fibonacci_axes
from alignenv.sensors import lipton1967, navigation, tactical
from alignenv.theory import (
    composite_misalignment_ms,
    direction_error_ms,
    total_error_ms,
    vector_match_ms,
)
from alignenv.theory.composite import COMPOSITE_MODELS
from alignenv.units import G0

MRAD = 1e-3
DEG = math.pi / 180.0
# Every reference value is a few float64 operations away from the direct theory calls it is
# compared with; the only approximation is the affine split of E alpha^2 into (c0, c1, c2),
# exact in real arithmetic, whose cancellation costs at most ~1e-15 / 1e-5 relative for the
# smallest terms.  1e-9 relative is therefore a safe bound for "equal".
REL = 1e-9
EARTH_RATE = 7.292115e-5


def theory_alpha_ms(triad, u: np.ndarray, V: float, model: str) -> float:
    """E alpha^2 of a magnitude-measuring triad by a direct call (Tables 2-2 + 2-3)."""
    b = math.hypot(triad.bias_sigma, triad.bias_instability_sigma)
    return float(direction_error_ms("magnitude", 3, sigma_bias=b,
                                    sigma_scale=triad.scale_factor_sigma, magnitude=V,
                                    alpha_sa_ms=triad.axis_rms ** 2,
                                    psi=np.arccos(np.clip(np.abs(u), 0.0, 1.0)),
                                    sensitive_axis_model=model))


def theory_phi_ms(master, slave, kind: str, v_m: np.ndarray, model: str,
                  C_ms: np.ndarray | None = None, beta_ms: float = 0.0) -> float:
    """gamma^2 = E alpha_m^2 + E alpha_s^2 (3.6-7) + beta^2 (2.4-99) by direct theory calls."""
    V = float(np.linalg.norm(v_m))
    u = v_m / V
    us = u if C_ms is None else C_ms.T @ u
    tm = master.accel if kind == "f" else master.gyro
    ts = slave.accel if kind == "f" else slave.gyro
    phi = vector_match_ms(theory_alpha_ms(tm, u, V, model), theory_alpha_ms(ts, us, V, model))
    return float(total_error_ms(phi, beta_ms))


def run(ref: LiptonReference, fs: np.ndarray, ws: np.ndarray) -> list:
    vals = []
    for f, w in zip(fs, ws, strict=True):
        ref.update(f, w)
        vals.append(ref.value())
    return vals


def wing_rock(n: int = 600, amp: float = 20 * DEG, freq: float = 0.5, dt: float = 0.1,
              rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Master-frame interval means of a rolling aircraft: f ~ lift along -z with a lateral part,
    omega ~ roll rate about x plus a little pitch / yaw (synthetic, not a flight model)."""
    t = np.arange(n) * dt
    p = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t)
    phi = amp * np.sin(2 * np.pi * freq * t)
    f = np.stack([0.3 * np.ones(n), -1.5 * np.sin(phi), -G0 * np.ones(n)], axis=1)
    w = np.stack([p, 0.02 * np.ones(n), 0.05 * np.sin(phi)], axis=1)
    if rng is not None:
        f += 0.05 * rng.standard_normal(f.shape)
        w += 0.002 * rng.standard_normal(w.shape)
    return f, w


# ----------------------------------------------------------------- per-vector alphas
@pytest.mark.parametrize("model", ["cones", "thesis"])
def test_alphas_equal_direct_theory_calls(model: str) -> None:
    """E alpha_m^2, E alpha_s^2 for random directions and magnitudes (and a rotated slave mount)
    equal direction_error_ms('magnitude', 3, ...) with each triad's own psi."""
    rng = np.random.default_rng(21)
    C = Rotation.random(random_state=rng).as_matrix()
    for master, slave in ((navigation(), tactical()), (lipton1967(), lipton1967())):
        ref = LiptonReference(master, slave, sensitive_axis_model=model, C_ms_nominal=C)
        for kind, scale in (("f", 20.0), ("omega", 2.0)):
            for _ in range(30):
                v = rng.standard_normal(3) * rng.uniform(0.05, 1.0) * scale
                V, u = np.linalg.norm(v), v / np.linalg.norm(v)
                am, as_ = ref.alpha_ms(kind, v)
                tm = master.accel if kind == "f" else master.gyro
                ts = slave.accel if kind == "f" else slave.gyro
                assert am == pytest.approx(theory_alpha_ms(tm, u, V, model), rel=REL)
                assert as_ == pytest.approx(theory_alpha_ms(ts, C.T @ u, V, model), rel=REL)


# ----------------------------------------------------------------- one vector
def test_straight_and_level_gives_the_one_vector_answer() -> None:
    """600 intervals of straight and level flight: f = (0, 0, -g) with small noise, the master
    sees Earth rate only (below min_rate, skipped).  The reference perpendicular to f is
    sqrt(alpha_m^2 + alpha_s^2) (3.6-7) and the component about f is the yaw prior; per axis
    (Phi/sqrt 2, Phi/sqrt 2, prior_z); the whole angle is sqrt(Phi^2 + prior_z^2)."""
    rng = np.random.default_rng(22)
    prior = np.array([0.5, 0.7, 1.0]) * DEG
    master, slave = navigation(), tactical()
    ref = LiptonReference(master, slave, prior_sigma=prior)
    f = np.array([0.0, 0.0, -G0]) + 1e-3 * rng.standard_normal((600, 3))
    w = np.tile(EARTH_RATE * np.array([0.6, 0.0, -0.8]), (600, 1)) + 1e-4 * rng.standard_normal(
        (600, 3))
    val = run(ref, f, w)[-1]
    assert val.mode == "one_vector" and len(val.pair) == 1 and val.pair[0].kind == "f"
    assert val.n_vectors == 600 and val.n_skipped == 600
    phi2 = theory_phi_ms(master, slave, "f", f[val.pair[0].index], "cones")
    along, perp = val.split(val.unbounded_axis)
    assert perp == pytest.approx(math.sqrt(phi2), rel=REL)
    assert along == pytest.approx(prior[2], rel=1e-6)  # f is vertical to 1e-4 rad
    assert val.whole_angle == pytest.approx(math.sqrt(phi2 + along ** 2), rel=REL)
    assert np.trace(val.covariance) == pytest.approx(val.whole_angle ** 2, rel=1e-12)
    # perpendicular to f the match beats the prior; about f nothing does
    assert perp < math.hypot(prior[0], prior[1])
    # per axis in master axes, with f exactly vertical: half of Phi^2 on x and y, the prior on
    # z.  (With the noisy f above, a tilt eps moves prior^2 eps^2 = 3e-12 rad^2 into x and y,
    # a few 1e-6 of Phi^2 / 2, so the exact check needs the exact direction.)
    ref0 = LiptonReference(master, slave, prior_sigma=prior)
    run(ref0, np.tile([0.0, 0.0, -G0], (10, 1)), w[:10])
    v0 = ref0.value()
    p0 = theory_phi_ms(master, slave, "f", np.array([0.0, 0.0, -G0]), "cones")
    np.testing.assert_allclose(v0.per_axis, [math.sqrt(p0 / 2), math.sqrt(p0 / 2), prior[2]],
                               rtol=REL)


def test_no_vectors_gives_the_prior() -> None:
    ref = LiptonReference(navigation(), tactical(), prior_sigma=(1e-3, 2e-3, 3e-3))
    ref.update([0.0, 0.0, -0.1], [0.0, 0.0, 1e-4])  # free fall, Earth rate: both skipped
    val = ref.value()
    assert val.mode == "prior" and val.n_vectors == 0 and val.n_skipped == 2
    np.testing.assert_allclose(val.per_axis, [1e-3, 2e-3, 3e-3])
    assert val.whole_angle == pytest.approx(math.sqrt(14e-6))


# ----------------------------------------------------------------- two vectors
@pytest.mark.parametrize("model", ["cones", "thesis"])
def test_two_orthogonal_vectors_give_the_composite(model: str) -> None:
    """f along -z and a roll rate along x (theta = 90 deg): the whole-angle mean square is
    eq. 2.4-95 of the two vector matches, 1/2 (Phi_f^2 + Phi_w^2)(1 + csc^2 90) =
    Phi_f^2 + Phi_w^2, with each Phi from direct theory calls."""
    master, slave = navigation(), tactical()
    ref = LiptonReference(master, slave, sensitive_axis_model=model)
    f, w = np.array([0.0, 0.0, -G0]), np.array([0.6, 0.0, 0.0])
    ref.update(f, w)
    val = ref.value()
    pf = theory_phi_ms(master, slave, "f", f, model)
    pw = theory_phi_ms(master, slave, "omega", w, model)
    expected = composite_misalignment_ms(pf, pw, np.pi / 2)
    assert val.mode == "two_vector" and {p.kind for p in val.pair} == {"f", "omega"}
    assert val.angle_between == pytest.approx(np.pi / 2, abs=1e-12)
    assert val.whole_angle ** 2 == pytest.approx(expected, rel=REL)
    assert val.whole_angle ** 2 == pytest.approx(pf + pw, rel=REL)
    assert np.trace(val.covariance) == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(val.gamma ** 2, [p.gamma_ms for p in val.pair])


@pytest.mark.parametrize("composite_model", COMPOSITE_MODELS)
def test_agreement_with_direct_theory_calls_with_beta(composite_model: str) -> None:
    """A non-orthogonal pair (theta = 50 deg, from a pull-up f and a yaw-roll rate) with a
    residual base-motion beta: whole angle^2 = composite(total_error_ms(vector_match_ms(...),
    beta)) from direct calls, for every composite model (triad: the better order)."""
    master, slave, beta = navigation(), tactical(), (0.3 * MRAD) ** 2
    ref = LiptonReference(master, slave, beta_ms=beta, composite_model=composite_model)
    f = 2.0 * G0 * np.array([0.0, 0.0, -1.0])
    th = 50 * DEG
    w = 0.4 * np.array([np.sin(th), 0.0, -np.cos(th)])
    ref.update(f, w)
    val = ref.value()
    gf = theory_phi_ms(master, slave, "f", f, "cones", beta_ms=beta)
    gw = theory_phi_ms(master, slave, "omega", w, "cones", beta_ms=beta)
    exp = min(composite_misalignment_ms(gf, gw, th, model=composite_model),
              composite_misalignment_ms(gw, gf, th, model=composite_model))
    assert val.whole_angle ** 2 == pytest.approx(exp, rel=REL)
    assert val.angle_between == pytest.approx(th, rel=1e-12)
    # beta only adds: the same pair without beta is smaller
    ref0 = LiptonReference(master, slave, composite_model=composite_model)
    ref0.update(f, w)
    assert ref0.value().whole_angle < val.whole_angle


def test_pair_covariance_shape_is_the_least_squares_combination() -> None:
    """With composite_model='optimal' no scaling is applied: P must equal the inverse of the
    information sum_k 2/gamma_k^2 (I - u_k u_k^T) of the two matches (computed directly)."""
    rng = np.random.default_rng(23)
    master, slave = navigation(), tactical()
    for _ in range(20):
        ref = LiptonReference(master, slave, composite_model="optimal")
        f = rng.standard_normal(3) * 10
        w = rng.standard_normal(3)
        ref.update(f, w)
        val = ref.value()
        if val.mode != "two_vector":
            continue
        J = sum(2.0 / p.gamma_ms * (np.eye(3) - np.outer(p.direction, p.direction))
                for p in val.pair)
        np.testing.assert_allclose(val.covariance, np.linalg.inv(J), rtol=1e-9,
                                   atol=1e-12 * np.trace(val.covariance))


# ----------------------------------------------------------------- monotonicity and the pool
def test_monotone_adding_vectors_never_increases_the_value() -> None:
    """Along a noisy synthetic wing rock followed by random vectors the whole angle never
    increases from one update to the next, and a flight that adds vectors to another ends at
    or below it."""
    rng = np.random.default_rng(24)
    f, w = wing_rock(300, rng=rng)
    f2 = rng.standard_normal((200, 3)) * 8
    w2 = rng.standard_normal((200, 3)) * 0.3
    F, W = np.vstack([f, f2]), np.vstack([w, w2])
    for model in ("thesis", "triad"):
        ref = LiptonReference(navigation(), tactical(), composite_model=model)
        vals = np.array([v.whole_angle for v in run(ref, F, W)])
        assert np.all(np.diff(vals) <= 0.0)
        short = LiptonReference(navigation(), tactical(), composite_model=model)
        run(short, f, w)
        assert vals[-1] <= short.value().whole_angle
        assert vals[-1] < vals[0]


def _brute_force(ref: LiptonReference, F: np.ndarray, W: np.ndarray) -> float:
    """Exact minimum over the prior, every single vector and every pair (direct theory calls)."""
    vecs = []
    for f, w in zip(F, W, strict=True):
        for kind, v, vmin in (("f", f, ref.min_specific_force), ("omega", w, ref.min_rate)):
            if np.linalg.norm(v) >= vmin:
                vecs.append((np.asarray(v) / np.linalg.norm(v),
                             theory_phi_ms(ref.master_model, ref.slave_model, kind, v, "cones")))
    best = float(np.trace(ref.P0))
    for u, g in vecs:
        best = min(best, g + float(u @ ref.P0 @ u))
    for (u1, g1), (u2, g2) in itertools.combinations(vecs, 2):
        c = abs(float(u1 @ u2))
        if c < 1 - 1e-12:
            best = min(best, composite_misalignment_ms(g1, g2, np.arccos(c)))
    return best


def test_pool_against_brute_force() -> None:
    """The binned pool is never below the exact minimum over all pairs (it evaluates a subset of
    the same configurations), and equals it when every vector has its own bin (six vectors
    along well separated directions, one per bin)."""
    rng = np.random.default_rng(25)
    master, slave = navigation(), tactical()
    F, W = wing_rock(80, rng=rng)
    ref = LiptonReference(master, slave)
    run(ref, F, W)
    exact = _brute_force(ref, F, W)
    got = ref.value().whole_angle ** 2
    assert got >= exact * (1 - REL)
    # distinct bins: the six vectors' nearest pool axes differ
    axes = fibonacci_axes(64)
    dirs = axes[[0, 9, 20, 33, 47, 60]]
    assert len({int(np.argmax(np.abs(axes @ d))) for d in dirs}) == 6
    F2 = np.vstack([dirs[:3] * 9.0])
    W2 = np.vstack([dirs[3:] * 0.5])
    ref2 = LiptonReference(master, slave)
    run(ref2, F2, W2)
    assert ref2.value().whole_angle ** 2 == pytest.approx(_brute_force(ref2, F2, W2), rel=REL)


# ----------------------------------------------------------------- the thesis' numbers
def test_lipton_1967_worked_example() -> None:
    """§2.4.2.5: the 'accelerometer chosen at random' (alpha_sa = 0.1 mr, sigma_a0 = 5e-5 g,
    sigma_da1 = 1e-4) finds the direction of g with a triad to 0.141 mr (vector on an axis, the
    minimum) up to 0.163 mr (at the triad's centre) with Table 2-2 as published; 0.122 / 0.135
    mr with the cone model (docs/errata.md).  With the same instruments in master and slave
    (q = 1), eq. 3.6-10b gives RMS Phi = sqrt(2) RMS alpha_m for straight and level flight."""
    ex = lipton1967()
    g_axis = np.array([0.0, 0.0, -G0])
    g_centre = -G0 * np.ones(3) / math.sqrt(3.0)
    for model, lo, hi in (("thesis", 0.141, 0.163), ("cones", 0.122, 0.135)):
        ref = LiptonReference(ex, ex, sensitive_axis_model=model, use_rates=False)
        am_axis, as_axis = ref.alpha_ms("f", g_axis)
        am_c, _ = ref.alpha_ms("f", g_centre)
        assert round(math.sqrt(am_axis) / MRAD, 3) == lo
        assert round(math.sqrt(am_c) / MRAD, 3) == hi
        assert am_axis == pytest.approx(as_axis, rel=1e-15)
        for _ in range(5):
            ref.update(g_axis, np.zeros(3))
        _, perp = ref.value().split(g_axis)
        assert perp == pytest.approx(math.sqrt(2.0) * math.sqrt(am_axis), rel=REL)
        # the published alpha is rounded to 0.0005 mr, so sqrt 2 times it is good to 0.0007 mr
        assert abs(perp / MRAD - math.sqrt(2.0) * lo) <= math.sqrt(2.0) * 0.0005


# ----------------------------------------------------------------- options, thresholds, cost
def test_use_rates_false_ignores_angular_rates() -> None:
    f, w = wing_rock(200)
    ref = LiptonReference(navigation(), tactical(), use_rates=False)
    run(ref, f, w)
    val = ref.value()
    # the synthetic wing rock's f tilts by at most atan(1.5/9.8) = 8.7 deg: a poor second vector
    assert all(p.kind == "f" for p in val.pair)
    ref_all = LiptonReference(navigation(), tactical())
    run(ref_all, f, w)
    assert ref_all.value().mode == "two_vector"
    assert ref_all.value().whole_angle < val.whole_angle


def test_thresholds_skip_small_vectors() -> None:
    ref = LiptonReference(navigation(), tactical(), min_rate=0.05)
    ref.update([0.0, 0.0, -G0], [0.04, 0.0, 0.0])
    assert ref.value().mode == "one_vector" and ref.value().n_skipped == 1
    ref.update([0.0, 0.0, -G0], [0.06, 0.0, 0.0])
    assert ref.value().mode == "two_vector" and ref.value().n_skipped == 1


def test_validation_names_the_field() -> None:
    with pytest.raises(ConfigError, match="prior_sigma"):
        LiptonReference(navigation(), tactical(), prior_sigma=(1.0, 0.0, 1.0))
    with pytest.raises(ConfigError, match="sensitive_axis_model"):
        LiptonReference(navigation(), tactical(), sensitive_axis_model="x")
    with pytest.raises(ConfigError, match="beta_ms"):
        LiptonReference(navigation(), tactical(), beta_ms=-1.0)
    with pytest.raises(ConfigError, match="C_ms_nominal"):
        LiptonReference(navigation(), tactical(), C_ms_nominal=2 * np.eye(3))
    ref = LiptonReference(navigation(), tactical())
    with pytest.raises(ConfigError):
        ref.update([0.0, 0.0], [0.0, 0.0, 0.0])


def test_reset_and_cost_per_update() -> None:
    """600 updates of a noisy wing rock (one 60 s episode at 10 Hz) including value() each
    step; reset() starts over.  The cost bound, 1 ms per update, is ~20x the measured cost on
    a loaded 2-core box, so only a gross regression (e.g. an O(n) history scan) trips it."""
    rng = np.random.default_rng(26)
    f, w = wing_rock(600, rng=rng)
    ref = LiptonReference(navigation(), tactical())
    t0 = time.perf_counter()
    run(ref, f, w)
    per = (time.perf_counter() - t0) / 600
    assert per < 1e-3, f"{per * 1e6:.0f} us per update"
    assert ref.value().mode == "two_vector"
    ref.reset()
    assert ref.value().mode == "prior" and ref.value().n_vectors == 0
