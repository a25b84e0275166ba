"""LiptonReferenceBatch: slot i of a batch equals the single reference fed the same vectors
(whatever N, the slot and the other slots), per-slot reset, per-slot failure, and the N = 1
wrapper's API (no JSBSim)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from alignenv.errors import ConfigError
from alignenv.estimation.lipton_reference import (
    NON_FINITE_INPUT,
    LiptonReference,
    LiptonReferenceBatch,
)
from alignenv.sensors import navigation, tactical
from alignenv.units import G0

DEG = math.pi / 180.0
# The same float64 operations per slot, row for row; only the grouping of rows into one numpy
# call differs with N, which may change the last bit of a matmul.
RTOL = 1e-12


def flight(seed: int, n: int = 150) -> tuple[np.ndarray, np.ndarray]:
    """Master-frame interval means of a synthetic flight of one seed: straight and level, then
    a wing rock of a seed-dependent amplitude, then random vectors (some below the thresholds)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    amp = rng.uniform(5, 30) * DEG
    phi = amp * np.sin(np.pi * t) * (t > 3.0)
    f = np.stack([0.3 * np.ones(n), -G0 * np.sin(phi), -G0 * np.cos(phi)], axis=1)
    w = np.stack([amp * np.pi * np.cos(np.pi * t) * (t > 3.0), 0.02 * np.ones(n),
                  0.05 * np.sin(phi)], axis=1)
    f += 0.05 * rng.standard_normal(f.shape)
    w += 0.002 * rng.standard_normal(w.shape)
    k = n // 3
    f[-k:] = rng.standard_normal((k, 3)) * rng.uniform(0.1, 8.0, (k, 1))
    w[-k:] = rng.standard_normal((k, 3)) * rng.uniform(0.002, 0.3, (k, 1))
    return f, w


def single_run(seed: int, **options) -> list:
    ref = LiptonReference(navigation(), tactical(), **options)
    out = []
    for f, w in zip(*flight(seed), strict=True):
        ref.update(f, w)
        out.append(ref.value())
    return out


def assert_same(vb, vs) -> None:
    assert vb.mode == vs.mode
    assert [(p.kind, p.index) for p in vb.pair] == [(p.kind, p.index) for p in vs.pair]
    assert (vb.n_vectors, vb.n_skipped) == (vs.n_vectors, vs.n_skipped)
    assert vb.whole_angle == pytest.approx(vs.whole_angle, rel=RTOL)
    np.testing.assert_allclose(vb.covariance, vs.covariance, rtol=RTOL,
                               atol=RTOL * np.trace(vs.covariance))
    np.testing.assert_allclose(vb.gamma, vs.gamma, rtol=RTOL)
    if vs.mode == "two_vector":
        assert vb.angle_between == pytest.approx(vs.angle_between, rel=RTOL)


OPTIONS = [{}, {"composite_model": "triad"}, {"composite_model": "optimal", "beta_ms": 1e-8},
           {"composite_model": "cones", "use_rates": False},
           {"C_ms_nominal": Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix(),
            "prior_sigma": (0.5 * DEG, 1 * DEG, 2 * DEG), "pool_size": 16}]


@pytest.mark.parametrize("n", [1, 3, 8])
@pytest.mark.parametrize("options", OPTIONS)
def test_slot_equals_the_single_reference(n: int, options: dict) -> None:
    """Seeds in shuffled slots; each interval only a random subset of the slots completes one
    (as when slots were reset at different times): every slot's value after each of its updates
    equals the single reference's after the same update."""
    rng = np.random.default_rng(n)
    seeds = [int(s) for s in rng.permutation(20)[:n]]
    flights = [flight(s) for s in seeds]
    expected = [single_run(s, **options) for s in seeds]
    batch = LiptonReferenceBatch(navigation(), tactical(), n, **options)
    done = np.zeros(n, dtype=int)
    K = flights[0][0].shape[0]
    while (done < K).any():
        pending = np.flatnonzero(done < K)
        slots = rng.permutation(pending[rng.random(pending.size) < 0.7])
        if slots.size == 0:
            continue
        f = np.array([flights[i][0][done[i]] for i in slots])
        w = np.array([flights[i][1][done[i]] for i in slots])
        batch.update(slots, f, w)
        done[slots] += 1
        for i in slots:
            vb = batch.value(int(i))
            assert_same(vb, expected[i][done[i] - 1])
            assert batch.whole_angle[i] == vb.whole_angle
    assert batch.failed == [None] * n
    assert list(batch.n_updates) == [K] * n


def test_reset_of_one_slot_leaves_the_others() -> None:
    """Resetting slot 1 mid-flight: slots 0 and 2 carry on exactly as if nothing happened, slot 1
    restarts from the prior and then follows a fresh single reference."""
    flights = [flight(s) for s in (3, 4, 5)]
    batch = LiptonReferenceBatch(navigation(), tactical(), 3)
    slots = np.arange(3)
    K = flights[0][0].shape[0]
    for k in range(K):
        if k == 60:
            before = batch.whole_angle.copy()
            batch.reset([1])
            assert batch.whole_angle[0] == before[0] and batch.whole_angle[2] == before[2]
            v1 = batch.value(1)
            assert v1.mode == "prior" and v1.n_vectors == 0 and v1.n_skipped == 0
            assert batch.whole_angle[1] == pytest.approx(math.sqrt(3) * DEG, rel=1e-15)
        batch.update(slots, np.array([fl[0][k] for fl in flights]),
                     np.array([fl[1][k] for fl in flights]))
    exp0, exp2 = single_run(3)[-1], single_run(5)[-1]
    assert_same(batch.value(0), exp0)
    assert_same(batch.value(2), exp2)
    fresh = LiptonReference(navigation(), tactical())
    for f, w in zip(flights[1][0][60:], flights[1][1][60:], strict=True):
        fresh.update(f, w)
    assert_same(batch.value(1), fresh.value())


def test_a_non_finite_vector_fails_only_its_slot() -> None:
    """A NaN in slot 1's specific force: slot 1 is marked failed and keeps its state from before
    that update (no further updates until reset); slots 0 and 2 are unaffected; after a reset
    slot 1 works again."""
    flights = [flight(s) for s in (6, 7, 8)]
    batch = LiptonReferenceBatch(navigation(), tactical(), 3)
    slots = np.arange(3)
    K = flights[0][0].shape[0]
    for k in range(K):
        f = np.array([fl[0][k] for fl in flights])
        w = np.array([fl[1][k] for fl in flights])
        if k == 50:
            held = batch.value(1)
            f[1, 2] = np.nan
        batch.update(slots, f, w)
        if k >= 50:
            assert batch.failed == [None, NON_FINITE_INPUT, None]
            assert batch.value(1) is held and batch.n_updates[1] == 50
    assert_same(batch.value(0), single_run(6)[-1])
    assert_same(batch.value(2), single_run(8)[-1])
    batch.reset([1])
    assert batch.failed == [None, None, None]
    batch.update([1], flights[1][0][:1], flights[1][1][:1])
    assert_same(batch.value(1), single_run(7)[0])


def test_single_wrapper_raises_and_carries_on() -> None:
    """The N = 1 wrapper raises ConfigError on a non-finite vector (as before) and keeps its
    state: the next finite update continues the flight."""
    f, w = flight(9)
    ref = LiptonReference(navigation(), tactical())
    for k in range(20):
        ref.update(f[k], w[k])
    with pytest.raises(ConfigError):
        ref.update([np.inf, 0.0, 0.0], w[20])
    for k in range(20, len(f)):
        ref.update(f[k], w[k])
    assert_same(ref.value(), single_run(9)[-1])
    assert ref.n_updates == len(f)


def test_validation() -> None:
    batch = LiptonReferenceBatch(navigation(), tactical(), 4)
    with pytest.raises(ConfigError, match="slots"):
        batch.update([1, 1], np.ones((2, 3)), np.ones((2, 3)))
    with pytest.raises(ConfigError, match="slots"):
        batch.reset([4])
    with pytest.raises(ConfigError):
        batch.update([0, 2], np.ones((3, 3)), np.ones((2, 3)))
    with pytest.raises(ConfigError, match="n="):
        LiptonReferenceBatch(navigation(), tactical(), 0)
    batch.update(np.array([], dtype=int), np.zeros((0, 3)), np.zeros((0, 3)))
    assert list(batch.n_updates) == [0, 0, 0, 0]
    am, as_ = batch.alpha_ms("f", np.array([[0.0, 0.0, -G0], [1.0, 2.0, 3.0]]))
    single = LiptonReference(navigation(), tactical())
    assert am[0] == pytest.approx(single.alpha_ms("f", [0.0, 0.0, -G0])[0], rel=1e-15)
    assert as_[1] == pytest.approx(single.alpha_ms("f", [1.0, 2.0, 3.0])[1], rel=1e-15)
