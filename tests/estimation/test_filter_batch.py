"""FilterBatch: slot i of a batch is the N = 1 filter of that slot's stream, whatever N, the
slot index, the other slots and when they were reset; a failure stays in its slot."""

from __future__ import annotations

import numpy as np
import pytest

from alignenv.errors import FilterDiverged
from alignenv.estimation.filter import (
    STATE_BLOCKS,
    FilterBatch,
    FilterConfig,
    TransferAlignmentFilter,
)
from alignenv.nav.rotations import dcm_from_rotvec

K = 24  # samples per add_samples call (one agent step at 5 Hz, 120 Hz IMU)
N_CALLS = 6
RTOL = 1e-12

ALL_STATES = tuple(k for k in STATE_BLOCKS if k != "misalignment")
CONFIGS = {
    "v0": FilterConfig(),
    "all": FilterConfig(states=ALL_STATES),
    "rate": FilterConfig(states=("gyro_bias", "flexure"), measurements=("angular_rate",)),
}


def _stream(seed: int, n_calls: int = N_CALLS, k: int = K) -> np.ndarray:
    """A maneuvering flight's IMU increments (n_calls, 4, k, 3): master dth, dv and the
    misaligned, noisy slave dth, dv (synthetic, seeded)."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / 120.0
    n = n_calls * k
    t = np.arange(n) * dt
    w = np.stack([0.3 * np.sin(2 * np.pi * 0.5 * t + rng.uniform(0, 6)),
                  0.05 * np.cos(2 * np.pi * 0.2 * t), 0.02 * np.ones(n)], axis=1)
    w += 1e-3 * rng.standard_normal((n, 3))
    f = np.stack([0.5 * np.sin(t), 1.0 * np.cos(0.7 * t),
                  -9.81 * (1.0 + 0.5 * np.sin(2 * np.pi * 0.3 * t))], axis=1)
    C_ms = dcm_from_rotvec(rng.normal(0.0, 0.01, 3))
    dth_m, dv_m = w * dt, f * dt
    dth_s = dth_m @ C_ms + 1e-7 * rng.standard_normal((n, 3))
    dv_s = dv_m @ C_ms + 1e-5 * rng.standard_normal((n, 3))
    return np.stack([dth_m, dv_m, dth_s, dv_s]).reshape(4, n_calls, k, 3).swapaxes(0, 1)


def _single(cfg: FilterConfig, stream: np.ndarray) -> list[tuple[np.ndarray, ...]]:
    """(C_ms_est, x, P, n_updates) of the N = 1 filter after each call."""
    f = TransferAlignmentFilter(cfg)
    out = []
    for call in stream:
        f.add_samples(*call)
        out.append((f.C_ms_est, f.x, f.P, f.n_updates))
    return out


def _assert_slot(batch: FilterBatch, i: int, ref: tuple[np.ndarray, ...]) -> None:
    C, x, P, n_up = ref
    np.testing.assert_allclose(batch.C_ms_est[i], C, rtol=RTOL, atol=1e-15)
    np.testing.assert_allclose(batch.x[i], x, rtol=RTOL, atol=1e-18)
    np.testing.assert_allclose(batch.P[i], P, rtol=RTOL, atol=1e-12 * np.abs(P).max())
    assert batch.n_updates[i] == n_up


@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("n", [1, 3, 8])
def test_slot_equals_the_single_filter_of_its_seed(name: str, n: int) -> None:
    cfg = CONFIGS[name]
    seeds = np.random.default_rng(n).permutation(np.arange(100, 100 + n))  # shuffled slots
    refs = {int(s): _single(cfg, _stream(int(s))) for s in seeds}
    streams = np.stack([_stream(int(s)) for s in seeds], axis=2)  # (calls, 4, N, K, 3)
    batch = FilterBatch(cfg, None, n)
    for c, call in enumerate(streams):
        ups = batch.add_samples(*call)
        assert [u.slots.tolist() for u in ups] == ([[*range(n)]] if c == 0 else [[*range(n)]] * 2)
        for i, s in enumerate(seeds):
            _assert_slot(batch, i, refs[int(s)][c])
    assert batch.failed == [None] * n


def test_staggered_resets_have_their_own_fills_and_match_the_single_filter() -> None:
    """Slot i is reset before call i (calls of 18 samples, 1.5 intervals): the slots hold
    different fills, process different intervals per call, and each equals the N = 1 filter
    fed its stream from its reset."""
    cfg = CONFIGS["v0"]
    n = 4
    seeds = [7, 8, 9, 10]
    streams = [_stream(s, N_CALLS + n, 18) for s in seeds]
    batch = FilterBatch(cfg, None, n)
    single = [TransferAlignmentFilter(cfg) for _ in range(n)]
    junk = _stream(99, N_CALLS + n, 18)
    fills = set()
    for c in range(N_CALLS + n):
        if c < n:
            batch.reset([c])
        call = np.stack([streams[i][c - i] if c >= i else junk[c] for i in range(n)], axis=1)
        ups = batch.add_samples(*call)
        expected: dict[int, list] = {}
        for i in range(n):
            if c >= i:
                for u in single[i].add_samples(*streams[i][c - i]):
                    expected.setdefault(i, []).append(u)
        # BatchUpdate j holds the slots that completed their j-th interval of this call.
        got: dict[int, list] = {}
        for u in ups:
            for k, slot in enumerate(u.slots):
                if slot <= c:  # the slots not reset yet run on junk
                    got.setdefault(int(slot), []).append((u, k))
        assert sorted(got) == sorted(expected)
        for i, lst in expected.items():
            assert len(got[i]) == len(lst)
            for (u, k), ref in zip(got[i], lst, strict=True):
                assert u.time_index[k] == ref.time_index
                np.testing.assert_allclose(u.innovation[k], ref.innovation, rtol=RTOL, atol=1e-16)
                np.testing.assert_allclose(u.nis[k], ref.nis, rtol=1e-10)
                np.testing.assert_allclose(u.sigma[k], ref.sigma, rtol=RTOL)
                np.testing.assert_allclose(u.f_m[k], ref.f_m, rtol=RTOL)
                np.testing.assert_allclose(u.C_ms_est[k], ref.C_ms_est, rtol=RTOL, atol=1e-15)
        for i in range(min(c + 1, n)):
            f = single[i]
            _assert_slot(batch, i, (f.C_ms_est, f.x, f.P, f.n_updates))
        fills.add(tuple(batch._fill.tolist()))
    assert any(len(set(f)) > 1 for f in fills)  # the slots did hold different fills


def test_resetting_one_slot_leaves_the_others_unchanged() -> None:
    cfg = CONFIGS["all"]
    streams = np.stack([_stream(s) for s in (1, 2, 3)], axis=2)
    a, b = FilterBatch(cfg, None, 3), FilterBatch(cfg, None, 3)
    C_other = dcm_from_rotvec(np.array([0.0, 0.02, 0.0]))
    single = TransferAlignmentFilter(cfg, C_other)
    for c, call in enumerate(streams):
        if c == 3:
            b.reset([1], [C_other])
            assert np.array_equal(b.C_ms_est[1], C_other) and b.n_updates[1] == 0
            np.testing.assert_array_equal(b.P[1], b.P0)
        a.add_samples(*call)
        b.add_samples(*call)
        if c >= 3:
            single.add_samples(*call[:, 1])
        for i in (0, 2):
            assert np.array_equal(a.C_ms_est[i], b.C_ms_est[i])
            assert np.array_equal(a.P[i], b.P[i]) and np.array_equal(a.x[i], b.x[i])
    _assert_slot(b, 1, (single.C_ms_est, single.x, single.P, single.n_updates))
    np.testing.assert_allclose(b.misalignment_estimate[1], single.misalignment_estimate,
                               rtol=1e-9, atol=1e-15)


def test_a_failure_is_isolated_in_its_slot() -> None:
    """NaN samples in slot 1: that slot is marked ``non_finite`` (the FilterDiverged reason of
    the single filter), stops updating, and the others equal their single filters; after a
    reset it aligns again."""
    cfg = CONFIGS["v0"]
    seeds = (4, 5, 6)
    streams = np.stack([_stream(s) for s in seeds], axis=2)
    refs = [_single(cfg, _stream(s)) for s in seeds]
    batch = FilterBatch(cfg, None, 3)
    for c, call in enumerate(streams):
        if c == 2:
            call = call.copy()
            call[:, 1, 5:9] = np.nan
        ups = batch.add_samples(*call)
        if c >= 2:
            assert batch.failed == [None, "non_finite", None]
            assert 1 not in ups[-1].slots and (c == 2 or all(1 not in u.slots for u in ups))
        for i in (0, 2):
            _assert_slot(batch, i, refs[i][c])
    single = TransferAlignmentFilter(cfg)
    single.add_samples(*streams[0, :, 1])
    with pytest.raises(FilterDiverged) as exc:
        single.add_samples(*np.where(np.arange(K)[:, None] == 6, np.nan, streams[1, :, 1]))
    assert exc.value.reason == "non_finite"
    batch.reset([1])
    assert batch.failed == [None] * 3
    for c, call in enumerate(np.stack([_stream(s) for s in seeds], axis=2)[:3]):
        batch.add_samples(*call)
        _assert_slot(batch, 1, refs[1][c])


def test_accessors_have_the_slot_axis() -> None:
    cfg = CONFIGS["v0"]
    batch = FilterBatch(cfg, None, 5)
    stream = np.stack([_stream(s) for s in range(5)], axis=2)
    for call in stream[:2]:
        batch.add_samples(*call)
    n = batch.n_states
    assert batch.C_ms_est.shape == (5, 3, 3) and batch.x.shape == (5, n)
    assert batch.P.shape == (5, n, n) and batch.sigma.shape == (5,)
    assert batch.sigma_axes.shape == (5, 3) and batch.P_mu.shape == (5, 3, 3)
    assert batch.misalignment_estimate.shape == (5, 3) and batch.n_updates.shape == (5,)
    assert batch.state("droop").shape == (5, 3)
    np.testing.assert_allclose(batch.sigma, np.sqrt(np.trace(batch.P_mu, axis1=1, axis2=2)))
