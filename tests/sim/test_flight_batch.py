"""FlightBatch: a slot's flight depends on its seed, initial condition and commands only
(not on N, its slot index or the other slots); per-slot reset; per-slot failure."""

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError, SimulationDiverged
from alignenv.sim.aircraft import COL, N_RAW, AircraftConfig, InitialConditions
from alignenv.sim.autopilot import Autopilot, AutopilotBatch, Command, CommandBatch
from alignenv.sim.flight import Flight, FlightBatch
from alignenv.sim.truth import TruthBatch

CONFIG = AircraftConfig("c172p")
SEEDS = [3, 11, 4, 27, 8, 15, 1, 20]
#: Slot results against the N = 1 flight of the same seed: the batched law may round
#: differently in the last bit (numpy's vector loops), and the closed loop amplifies
#: 1e-16 to ~1e-12 relative over these few seconds.
RTOL, ATOL = 1e-9, 1e-9
INTERVALS = 60  # 1.5 s at 40 Hz, in two calls


def _ic(seed: int) -> InitialConditions:
    return InitialConditions.for_aircraft("c172p", heading=0.1 * seed)


def _cmd(seed: int) -> Command:
    return Command(bank=math.radians(2.0 * seed - 15.0), load_factor_offset=0.01 * seed,
                   airspeed_offset=0.2 * seed - 1.0)


@pytest.fixture(scope="module")
def single_rows() -> dict[int, np.ndarray]:
    """Each seed flown alone by a fresh Flight."""
    out = {}
    for seed in SEEDS:
        fl = Flight(CONFIG)
        fl.reset(np.random.default_rng(seed), _ic(seed))
        half = INTERVALS // 2
        out[seed] = np.vstack([fl.step(_cmd(seed), half), fl.step(_cmd(seed), half)])
    return out


@pytest.mark.parametrize("n", [1, 3, 8])
def test_slot_equals_the_single_flight_of_its_seed(n, single_rows):
    rng = np.random.default_rng(n)
    seeds = SEEDS[:n]
    slots = rng.permutation(n).tolist()  # seed j flies in slot slots[j]
    fb = FlightBatch(CONFIG, None, n)
    first = fb.reset(slots, [np.random.default_rng(s) for s in seeds], [_ic(s) for s in seeds])
    assert first.shape == (n, N_RAW)
    order = np.argsort(slots)
    cmd = CommandBatch.from_commands([_cmd(seeds[j]) for j in order])
    half = INTERVALS // 2
    rows = np.concatenate([fb.step(cmd, half), fb.step(cmd, half)], axis=1)
    assert rows.shape == (n, INTERVALS * fb.substeps, N_RAW)
    assert fb.failed == [None] * n
    for j, seed in enumerate(seeds):
        np.testing.assert_allclose(rows[slots[j]], single_rows[seed], rtol=RTOL, atol=ATOL)
        np.testing.assert_array_equal(fb.last[slots[j]], rows[slots[j], -1])


def test_resetting_one_slot_leaves_the_others_unchanged():
    cmd = CommandBatch.from_commands([_cmd(s) for s in SEEDS[:3]])
    runs = []
    for reset_middle in (False, True):
        fb = FlightBatch(CONFIG, None, 3)
        fb.reset([0, 1, 2], [np.random.default_rng(s) for s in SEEDS[:3]])
        a = fb.step(cmd, 10)
        if reset_middle:
            fb.reset([1], [np.random.default_rng(99)])
        runs.append(np.concatenate([a, fb.step(cmd, 10)], axis=1))
    plain, reset = runs
    np.testing.assert_array_equal(reset[[0, 2]], plain[[0, 2]])
    assert not np.allclose(reset[1, 30:], plain[1, 30:])


def test_a_failure_is_isolated_and_the_failed_slot_is_not_stepped():
    low = InitialConditions.for_aircraft("f16", altitude=400.0)
    cfg = AircraftConfig("f16")
    fb = FlightBatch(cfg, None, 3)
    fb.reset([0, 1, 2], [np.random.default_rng(s) for s in (0, 1, 2)], [None, low, None])
    cmd = CommandBatch([0.0, 0.0, 0.3], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [np.nan, -1.0, np.nan])
    rows = [fb.step(cmd, 40) for _ in range(30)]
    assert fb.failed == [None, "ground_contact", None]
    assert isinstance(fb.errors[1], SimulationDiverged)
    all_rows = np.concatenate(rows, axis=1)
    assert np.isfinite(all_rows).all()
    # The healthy slots fly as if alone.
    ref = Flight(cfg)
    ref.reset(np.random.default_rng(2))
    want = np.vstack([ref.step(Command(bank=0.3), 40) for _ in range(30)])
    np.testing.assert_allclose(all_rows[2], want, rtol=RTOL, atol=ATOL)
    # The failed slot repeats its last good row (above the ground) and is not stepped.
    alt = all_rows[1, :, COL["geod-alt-ft"]] * 0.3048
    k = int(np.argmax(np.diff(all_rows[1, :, COL["sim-time-sec"]]) == 0.0))
    assert (all_rows[1, k + 1:] == fb.last[1]).all() and alt.min() >= 50.0
    steps = fb.aircraft[1].steps
    again = fb.step(cmd, 4)
    assert fb.aircraft[1].steps == steps and (again[1] == fb.last[1]).all()
    # Resetting the failed slot flies it again.
    fb.reset([1], [np.random.default_rng(1)], [low])
    assert fb.failed == [None, None, None]
    level = CommandBatch(np.zeros(3), np.zeros(3), np.zeros(3))
    out = fb.step(level, 40)
    assert np.abs(out[1, :, COL["geod-alt-ft"]] * 0.3048 - 400.0).max() < 10.0


def test_single_flight_raises_the_slot_failure():
    ic = InitialConditions.for_aircraft("f16", altitude=400.0)
    fl = Flight(AircraftConfig("f16", initial_conditions=ic))
    fl.reset(np.random.default_rng(0))
    last_good = None
    with pytest.raises(SimulationDiverged, match="ground_contact"):
        for _ in range(40 * 30):
            fl.step(Command(load_factor=-1.0))
            last_good = fl.aircraft.last.copy()
    assert np.array_equal(fl.aircraft.last, last_good)  # the failing interval is not kept
    with pytest.raises(SimulationDiverged, match="ground_contact"):
        fl.step(Command())  # not stepped again until reset


def test_step_controls_equals_the_aircraft_stick():
    fb = FlightBatch(CONFIG, None, 2)
    fb.reset([1, 0], [np.random.default_rng(5), np.random.default_rng(6)])
    trim = np.array([list(fb.trim_controls(i).values())[:4] for i in range(2)])
    u = trim + np.array([[0.05, -0.02, 0.0, 0.1], [-0.1, 0.01, 0.02, 5.0]])  # throttle > 1
    rows = fb.step_controls(u, 30)
    ref = Flight(CONFIG).aircraft
    ref.reset(np.random.default_rng(6))
    ref.set_controls(*u[0])
    np.testing.assert_array_equal(rows[0], ref.run(30))
    assert fb.aircraft[1].property("fcs/throttle-cmd-norm") == 1.0  # clipped


def test_truth_batch_of_a_batch_is_the_stack_of_the_slots():
    fb = FlightBatch(CONFIG, None, 2)
    fb.reset([0, 1], [np.random.default_rng(1), np.random.default_rng(2)])
    rows = fb.step(CommandBatch([0.3, -0.2], 0.0, 0.0), 4)
    tb = TruthBatch.from_rows(rows)
    assert tb.shape == (2, 12) and len(tb) == 2
    assert tb.C_nb.shape == (2, 12, 3, 3) and tb.load_factor.shape == (2, 12)
    r_b = np.array([1.0, 2.0, 0.5])
    for i in range(2):
        one = TruthBatch.from_rows(rows[i])
        for name in ("t", "f_b", "C_nb", "v_n", "alt", "load_factor"):
            np.testing.assert_array_equal(getattr(tb, name)[i], getattr(one, name))
        np.testing.assert_allclose(tb.earth_rate_b()[i], one.earth_rate_b(), rtol=1e-15)
        np.testing.assert_allclose(tb.transport_rate_n()[i], one.transport_rate_n(),
                                   rtol=1e-15)
        p, q = tb.at_point(r_b), one.at_point(r_b)
        np.testing.assert_allclose(p.f_b[i], q.f_b, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(p.v_n[i], q.v_n, rtol=1e-14, atol=1e-14)
        np.testing.assert_array_equal(tb.slot(i).f_b, one.f_b)


def test_command_batch_from_commands():
    cb = CommandBatch.from_commands([Command(bank=0.1), Command(load_factor=2.0, throttle=0.4,
                                                                airspeed=50.0, bank_rate=0.2)])
    assert len(cb) == 2
    assert np.isnan(cb.load_factor[0]) and cb.load_factor[1] == 2.0
    assert np.isnan(cb.airspeed[0]) and np.isnan(cb.throttle[0]) and cb.throttle[1] == 0.4
    assert cb.bank_rate.tolist() == [0.0, 0.2]
    with pytest.raises(ConfigError, match="bank"):
        CommandBatch(0.0)


def test_single_autopilot_is_slot_zero_of_the_batch():
    fl = Flight(CONFIG)
    row = fl.reset(np.random.default_rng(0)).copy()
    trim = fl.aircraft.trim_controls()
    ap = Autopilot("c172p", trim, 120.0, fl.autopilot.config)
    ap.reset(row)
    batch = AutopilotBatch("c172p", 120.0, fl.autopilot.config, 2)
    batch.reset([1], row[None], np.array([[trim[k] for k in list(trim)[:4]]]))
    cmds = [Command(bank=0.3), Command(load_factor=1.5), Command(throttle=0.7)]
    for c in cmds:
        u = ap.controls(c, row)
        v = batch.controls(CommandBatch.from_commands([Command(), c]), np.stack([row, row]))
        np.testing.assert_allclose(u, v[1], rtol=1e-15, atol=1e-15)
    assert ap.state.int_n == batch.int_n[1] and ap.state.v_ref == batch.v_ref[1]
