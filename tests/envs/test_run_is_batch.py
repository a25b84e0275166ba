"""AlignmentRun is the N = 1 AlignmentBatch, and the single env the N = 1 episode core.

(1) A seed's AlignmentRun (flown, or replayed on a recorded flight with reset_sensors)
equals its slot of an AlignmentBatch of N = 3 (seeds in shuffled slots); (2) the run's
layers are views of its batch (shared state, not copies); (3) the export's recorder sees
the same increments through the batch's per-slot hook; (4) the single env's numbers are
its core's.  Tolerance: rtol 1e-12 (the same code; only the batch shapes differ).
"""

from __future__ import annotations

import numpy as np
import pytest

from alignenv.evaluation.export import IncrementRecorder
from alignenv.scenario import AlignmentRun, ScenarioConfig
from alignenv.scenario.batch import AlignmentBatch
from alignenv.sim.autopilot import Command, CommandBatch
from alignenv.sim.flight import record_flight

RTOL = 1e-12
SEEDS = [5, 17, 2]
CMD = Command(bank=0.4, load_factor=None, load_factor_offset=0.3, airspeed_offset=5.0)


def _values(obj, i=None):
    pick = (lambda v: v) if i is None else (lambda v: v[i])
    return {k: np.asarray(pick(getattr(obj, k))) for k in (
        "misalignment_error", "misalignment_error_axes", "total_misalignment",
        "initial_error", "C_ms_true_now", "time")}


def _close(a, b, what):
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=RTOL, atol=1e-15, err_msg=f"{what} {k}")


def test_a_flown_run_is_its_slot_of_a_batch():
    cfg = ScenarioConfig()
    batch = AlignmentBatch(cfg, 3, reference=False)
    slots = [2, 0, 1]
    batch.reset(slots, [np.random.default_rng(s) for s in SEEDS], [None] * 3, [None] * 3)
    runs = [AlignmentRun(cfg) for _ in SEEDS]
    for run, s in zip(runs, SEEDS, strict=True):
        run.reset(np.random.default_rng(s))
    for _ in range(3):
        batch.advance(CommandBatch.from_commands([CMD] * 3), 8)
        for run, i in zip(runs, slots, strict=True):
            run.advance(CMD, 8)
            _close(_values(run), _values(batch, i), f"slot {i}")
            np.testing.assert_allclose(run.filter.P, batch.filter.P[i], rtol=RTOL, atol=1e-18)
            np.testing.assert_allclose(run.truth.f_b, batch.truth.f_b[i], rtol=RTOL)


def test_reset_sensors_replays_a_recorded_flight_per_slot():
    first, rows = record_flight(lambda t: CMD, 4.0)
    cfg = ScenarioConfig()
    batch = AlignmentBatch(cfg, 3)
    batch.reset_sensors([1, 2, 0], [np.random.default_rng(s) for s in SEEDS],
                        np.stack([first] * 3), [None, np.array([0.01, -0.02, 0.005]), None])
    run = AlignmentRun(cfg)
    run.reset_sensors(np.random.default_rng(SEEDS[1]), first, np.array([0.01, -0.02, 0.005]))
    for k in range(0, rows.shape[0], 96):
        batch.process_rows(np.stack([rows[k:k + 96]] * 3))
        run.process_rows(rows[k:k + 96])
        _close(_values(run), _values(batch, 2), "slot 2")
    assert run.updates and batch.updates
    np.testing.assert_allclose(run.misalignment_error, batch.misalignment_error[2], rtol=RTOL)


def test_the_run_s_layers_are_views_of_its_batch():
    run = AlignmentRun(ScenarioConfig())
    run.reset(np.random.default_rng(3))
    b = run.batch
    assert run.flight.batch is b.flight and run.flight.aircraft is b.flight.aircraft[0]
    assert run.filter.batch is b.filter and run.mounting.batch is b.mounting
    assert run.flexure.batch is b.flexure and run.master.batch is b.master
    assert run.slave_imu.batch is b.slave_imu
    run.advance(CMD, 10)
    np.testing.assert_array_equal(run.filter.C_ms_est, b.filter.C_ms_est[0])
    np.testing.assert_array_equal(run.mounting.C_ms_true, b.mounting.C_ms_true[0])
    assert run.time == pytest.approx(10 * b.substeps * b.dt)


def test_the_recorder_hook_sees_the_run_s_increments():
    run = AlignmentRun(ScenarioConfig())
    rec = IncrementRecorder()
    run.recorder = rec
    run.reset(np.random.default_rng(1))
    for _ in range(2):
        run.advance(CMD, 8)
    rec.finish(run)
    inc = rec.increments("slave")
    assert inc["dtheta"].shape == (2 * 8 * run.flight.substeps // run.imu_sub, 3)
    assert len(rec.batches) == 3 and len(rec.flexure) == 2
    np.testing.assert_array_equal(rec.C_ms_est_final, run.filter.C_ms_est)
    run.recorder = None
    assert run.batch.recorders == [None]


def test_the_single_env_is_its_core():
    import gymnasium as gym

    env = gym.make("alignenv/TransferAlign-v0", duration=2.0).unwrapped
    env.reset(seed=8)
    assert env.run.batch is env.core.batch and env.core.n == 1
    for _ in range(3):
        obs, r, *_, info = env.step(np.array([0.9, 0.4, -0.2], dtype=np.float32))
        ro = env.core.readout
        assert info["misalignment"] == ro.error[0] == env.run.misalignment_error
        assert info["misalignment_sigma"] == ro.sigma[0] == env.run.filter.sigma
        np.testing.assert_array_equal(obs, env.core.observation()[0])
    env.close()
