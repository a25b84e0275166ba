"""Aircraft wrapper: trim, reset, determinism, seeding, divergence, configuration errors."""

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError, SimulationDiverged
from alignenv.sim.aircraft import (
    COL,
    N_RAW,
    Aircraft,
    AircraftConfig,
    Envelope,
    InitialConditions,
)
from alignenv.sim.autopilot import Command
from alignenv.sim.flight import Flight
from alignenv.sim.maneuvers import WingRock
from alignenv.units import FT


@pytest.mark.parametrize("name", ["f16", "c172p"])
def test_trimmed_start_holds_straight_and_level(name):
    """Trimmed controls alone (no autopilot) keep the aircraft near its start for 10 s."""
    ac = Aircraft(AircraftConfig(name))
    ac.reset(np.random.default_rng(1))
    first = ac.last.copy()
    rows = ac.run(int(10 * ac.config.sim_rate_hz))
    alt = rows[:, COL["geod-alt-ft"]] * FT
    vt = rows[:, COL["vtrue-fps"]] * FT
    assert np.abs(alt - first[COL["geod-alt-ft"]] * FT).max() < 20.0
    assert np.abs(vt - ac.config.ic.airspeed).max() < 3.0
    assert np.abs(rows[:, COL["phi-rad"]]).max() < math.radians(2.0)


def test_reset_reuses_trim_and_is_bit_identical(f16_flight):
    """Same seed and commands give bit-identical truth, whatever was flown in between."""
    fl = f16_flight
    out = []
    for amplitude in (25.0, 60.0, 25.0):
        fl.reset(np.random.default_rng(7))
        out.append(fl.fly(WingRock(math.radians(amplitude), 0.5), 5.0))
    a, _, b = out
    for field in ("omega_ib_b", "f_b", "euler", "v_n", "lat", "lon", "alt"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    # Heading and longitude do not change the trim key: no new trim is computed.
    n_trims = len(fl.aircraft._trims)
    ic = InitialConditions.for_aircraft("f16", heading=1.0, longitude=0.3)
    fl.reset(np.random.default_rng(7), ic)
    assert len(fl.aircraft._trims) == n_trims
    assert abs(fl.aircraft.last[COL["psi-rad"]] - 1.0) < 1e-9
    # Coming back to the first initial condition repeats its flight (JSBSim's
    # initial-condition setters leave round-off of ~1e-10, see docs/sim.md).
    fl.reset(np.random.default_rng(7))
    c = fl.fly(WingRock(math.radians(25.0), 0.5), 5.0)
    np.testing.assert_allclose(c.euler, a.euler, rtol=0, atol=1e-8)


def test_first_flight_equals_later_flights():
    """The flight right after the (expensive) first trim equals later cached resets."""
    ac = Aircraft(AircraftConfig("c172p"))
    ac.reset(np.random.default_rng(3))
    a = ac.run(240).copy()
    ac.reset(np.random.default_rng(3))
    b = ac.run(240).copy()
    assert np.array_equal(a, b)


def test_jsbsim_seed_comes_from_the_generator():
    ac = Aircraft(AircraftConfig("c172p"))
    ac.reset(np.random.default_rng(11))
    s1 = ac.property("simulation/randomseed")
    ac.reset(np.random.default_rng(11))
    s2 = ac.property("simulation/randomseed")
    ac.reset(np.random.default_rng(12))
    s3 = ac.property("simulation/randomseed")
    assert s1 == s2 and s1 != s3


def test_construction_prints_nothing(capfd):
    Aircraft(AircraftConfig("c172p")).reset(np.random.default_rng(0))
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_dive_into_ground_raises_then_reset_works():
    ic = InitialConditions.for_aircraft("f16", altitude=400.0)
    fl = Flight(AircraftConfig("f16", initial_conditions=ic))
    fl.reset(np.random.default_rng(0))
    with pytest.raises(SimulationDiverged) as exc:
        for _ in range(40 * 30):
            fl.step(Command(load_factor=-1.0))
    assert exc.value.reason == "ground_contact"
    fl.reset(np.random.default_rng(0))
    tb = fl.fly(lambda t: Command(), 5.0)
    assert np.abs(tb.alt - 400.0).max() < 10.0
    assert np.isfinite(tb.f_b).all()


def test_non_finite_state_is_a_typed_error():
    ac = Aircraft(AircraftConfig("c172p"))
    ac.reset(np.random.default_rng(0))
    rows = np.tile(ac.last, (3, 1))
    rows[1, COL["phi-rad"]] = np.nan
    with pytest.raises(SimulationDiverged) as exc:
        ac.check(rows)
    assert exc.value.reason == "non_finite_state"
    assert rows.shape[1] == N_RAW


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"name": "no-such-aircraft"}, "name"),
        ({"sim_rate_hz": 7.5}, "sim_rate_hz"),
        ({"sim_rate_hz": 0.0}, "sim_rate_hz"),
    ],
)
def test_bad_aircraft_config_names_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        AircraftConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"altitude": -5.0}, "altitude"),
        ({"airspeed": 1e4}, "airspeed"),
        ({"latitude": 2.0}, "latitude"),
        ({"heading": float("nan")}, "heading"),
    ],
)
def test_bad_initial_condition_names_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        InitialConditions(**kwargs)


def test_bad_envelope_names_the_field():
    with pytest.raises(ConfigError, match="max_altitude"):
        Envelope(min_altitude=1000.0, max_altitude=500.0)
    with pytest.raises(ValueError, match="max_load_factor"):
        Envelope(max_load_factor=0.5)
