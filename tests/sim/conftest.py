import numpy as np
import pytest

from alignenv.sim.aircraft import AircraftConfig
from alignenv.sim.flight import Flight


@pytest.fixture(scope="module")
def f16_flight() -> Flight:
    """One f16 flight object per test module (resets are cheap; construction trims once)."""
    fl = Flight(AircraftConfig("f16"))
    fl.reset(np.random.default_rng(0))
    return fl


@pytest.fixture(scope="module")
def c172_flight() -> Flight:
    fl = Flight(AircraftConfig("c172p"))
    fl.reset(np.random.default_rng(0))
    return fl
