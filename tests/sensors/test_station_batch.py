"""The batched increments, mounting, flexure and slave station (issue 14): slot i of a batch
is the N = 1 run of its seed whatever N and slot, resetting a slot leaves the others alone,
a non-finite slot stays in its slot, and the station's corrected flexure rate is the
forward difference of the flexure angles."""

from __future__ import annotations

import numpy as np
import pytest

from alignenv.sensors import (
    Flexure,
    FlexureConfig,
    Mounting,
    MountingConfig,
    slave_truth_samples,
)
from alignenv.sensors.flexure import FlexureBatch
from alignenv.sensors.mounting import MountingBatch

from .helpers import ATOL, DT, RTOL, K, Pipeline, random_truth, stack_truths


def _layout(n: int) -> list[int]:
    """Seeds 10.. placed in shuffled slots: seeds[slot]."""
    return list(np.random.default_rng(n).permutation(n) + 10)


@pytest.mark.parametrize("flexure", [FlexureConfig(), FlexureConfig.flexible()],
                         ids=["rigid", "flexible"])
@pytest.mark.parametrize("n", [1, 3, 8])
def test_slot_of_a_batch_is_the_single_run_of_its_seed(n: int, flexure: FlexureConfig) -> None:
    seeds = _layout(n)
    batch = Pipeline(n, flexure)
    batch.reset(list(range(n)), seeds)
    singles = {s: Pipeline(1, flexure) for s in seeds}
    for s, p in singles.items():
        p.reset([0], [s])
    for step in range(3):
        parts = [random_truth(100 * step + s, K) for s in seeds]
        got = batch.flat(stack_truths(parts))
        for i, s in enumerate(seeds):
            want = singles[s].flat(stack_truths([parts[i]]))[0]
            np.testing.assert_allclose(got[i], want, rtol=RTOL, atol=ATOL)
            np.testing.assert_allclose(batch.station.flex_angle[i],
                                       singles[s].station.flex_angle[0], rtol=RTOL, atol=0)
    for i, s in enumerate(seeds):
        np.testing.assert_array_equal(batch.mount.C_ms_true[i], singles[s].mount.C_ms_true[0])


def test_single_classes_are_the_n1_batch() -> None:
    """Mounting and Flexure (single) hold a batch of one: same draws as the batch slot."""
    cfg = FlexureConfig.flexible()
    mb, fb = MountingBatch(MountingConfig(), 3), FlexureBatch(cfg, 3, DT)
    rngs = [np.random.default_rng(s) for s in (4, 5, 6)]
    mb.reset([2, 0, 1], rngs, [None, (0.01, 0.0, 0.0), None])
    fb.reset([2, 0, 1], rngs)
    rng = np.random.default_rng(4)
    m = Mounting(MountingConfig(), rng)  # the same stream, in the same order
    f = Flexure(cfg, rng, DT)
    np.testing.assert_array_equal(mb.C_ms_true[2], m.C_ms_true)
    np.testing.assert_array_equal(mb.misalignment[0], [0.01, 0.0, 0.0])  # fixed, draws taken
    nz = 1.0 + 0.3 * np.random.default_rng(0).standard_normal((3, 25))
    np.testing.assert_allclose(fb.angles(nz)[2], f.angles(nz[2]), rtol=RTOL, atol=1e-18)
    np.testing.assert_allclose(fb.x[2], f.x, rtol=RTOL, atol=1e-18)


@pytest.mark.parametrize("flexure", [FlexureConfig(), FlexureConfig.flexible()],
                         ids=["rigid", "flexible"])
def test_resetting_one_slot_leaves_the_others(flexure: FlexureConfig) -> None:
    seeds = [3, 4, 5, 6]
    a, b = Pipeline(4, flexure), Pipeline(4, flexure)
    for p in (a, b):
        p.reset([0, 1, 2, 3], seeds)
    tb = stack_truths([random_truth(s, K) for s in seeds])
    a.flat(tb)
    b.flat(tb)
    b.reset([2], [99])  # slot 2 starts over in b only
    tb2 = stack_truths([random_truth(50 + s, K) for s in seeds])
    ga, gb = a.flat(tb2), b.flat(tb2)
    for i in (0, 1, 3):
        np.testing.assert_array_equal(ga[i], gb[i])
    assert not np.allclose(ga[2], gb[2])


def test_reset_slot_equals_fresh_single_run() -> None:
    cfg = FlexureConfig.flexible()
    b = Pipeline(3, cfg)
    b.reset([0, 1, 2], [7, 8, 9])
    b.flat(stack_truths([random_truth(s, K) for s in (7, 8, 9)]))
    b.reset([1], [99])
    parts = [random_truth(60 + s, K) for s in range(3)]
    got = b.flat(stack_truths(parts))
    one = Pipeline(1, cfg)
    one.reset([0], [99])
    np.testing.assert_allclose(got[1], one.flat(stack_truths([parts[1]]))[0], rtol=RTOL, atol=ATOL)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the bad slot's own arithmetic
def test_non_finite_slot_is_isolated() -> None:
    cfg = FlexureConfig.flexible()
    a, b = Pipeline(3, cfg), Pipeline(3, cfg)
    for p in (a, b):
        p.reset([0, 1, 2], [1, 2, 3])
    parts = [random_truth(s, K) for s in (1, 2, 3)]
    bad = stack_truths(parts)
    bad.nz[1, 5] = np.nan
    bad.omega_ib_b[1, 7] = np.inf
    for _ in range(2):
        ga, gb = a.flat(stack_truths(parts)), b.flat(bad)
        for i in (0, 2):
            np.testing.assert_array_equal(ga[i], gb[i])
        assert not np.all(np.isfinite(gb[1]))


def test_corrected_rate_is_the_forward_difference_of_the_angles() -> None:
    """Over three batches the slave rates the integrator integrates (the station's samples
    with each batch's last row replaced by its correction) are slave_truth_samples with the
    flexure rate (theta_{j+1} - theta_j) / dt of the whole angle series."""
    cfg = FlexureConfig.flexible()
    p = Pipeline(1, cfg)
    p.reset([0], [5])
    first = random_truth(1005, 1)
    w_rows = []
    parts = [random_truth(200 + j, K) for j in range(3)]
    thetas = [p.station.flex_angle[0].copy()]
    for part in parts:
        tb = stack_truths([part])
        w_s, _ = p.station.samples(tb, tb.nz)
        if w_rows:
            w_rows[-1][-1] = p.station.previous_rate[0]
        w_rows.append(w_s[0].copy())
    # the angles of all rows from a twin flexure drawing as the station's did (the
    # mounting consumed 3 normals of the seed's stream first)
    twin = FlexureBatch(cfg, 1, DT)
    rng = np.random.default_rng(5)
    rng.standard_normal(3)
    twin.reset([0], [rng])
    nz_all = np.concatenate([first.nz] + [q.nz for q in parts])
    theta = twin.angles(nz_all[None])[0]
    np.testing.assert_allclose(theta[0], thetas[0], rtol=RTOL, atol=1e-18)
    rate = np.diff(theta, axis=0) / DT  # row j's rate: theta_{j+1} - theta_j
    w = np.concatenate([q.omega_ib_b for q in parts])
    wd = np.concatenate([q.omegadot_ib_b for q in parts])
    f = np.concatenate([q.f_b for q in parts])
    m = p.mount
    want, _ = slave_truth_samples(w, wd, f, m.C_ms_true[0], m.lever_arm_m, theta[1:],
                                  np.vstack([rate[1:], rate[-1:]]))
    got = np.concatenate(w_rows)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_slave_truth_samples_with_a_mounting_per_slot() -> None:
    """(N, K, 3) truth with C (N, 3, 3): each slot is the (K, 3) call with its own C."""
    rng = np.random.default_rng(8)
    mb = MountingBatch(MountingConfig(), 4)
    mb.reset(range(4), [np.random.default_rng(s) for s in range(4)])
    w, wd, f = rng.standard_normal((3, 4, K, 3))
    th, thd = rng.standard_normal((2, 4, K, 3)) * 1e-3
    for flex in ((), (th, thd)):
        got = slave_truth_samples(w, wd, f, mb.C_ms_true, mb.lever_arm_m, *flex)
        for i in range(4):
            one = slave_truth_samples(w[i], wd[i], f[i], mb.C_ms_true[i], mb.lever_arm_m,
                                      *(x[i] for x in flex))
            for g, o in zip(got, one, strict=True):
                np.testing.assert_allclose(g[i], o, rtol=RTOL, atol=ATOL)
