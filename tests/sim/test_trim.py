"""The trimmed start: the first seconds of level flight after a reset are level.

A straight-and-level flight must give the transfer-alignment filter ONE
specific-force vector (the unobservable case); a start that is not in
equilibrium hands it a second vector for free.  Before the propeller fix in
``Aircraft._restore`` the c172p started with its propeller at full-throttle
RPM: over the first 5 s its specific force turned by 5.7 deg (trimmed
controls) / 7.4 deg (autopilot), its pitch rate reached 1.06 / 0.56 deg/s and
its airspeed drifted 1.4 / 1.1 m/s.  The f16 was and is trimmed.
"""

import math

import numpy as np
import pytest

from alignenv.sim.aircraft import Aircraft, AircraftConfig
from alignenv.sim.flight import Flight
from alignenv.sim.maneuvers import StraightAndLevel, WingRock
from alignenv.sim.truth import TruthBatch

#: Seconds of level flight checked after the reset.
DURATION = 5.0
#: Bound on the turn of the body-frame specific force [deg].  In trimmed level
#: flight the specific force is the lift that balances gravity and stays fixed
#: in the body frame up to slow drifts (fuel burn, the holds' corrections, the
#: trim's residual of ~1e-5 ft/s^2).  0.1 deg (1.7 mrad) is far below a
#: usable second vector (the untrimmed c172p's 5.7 deg).
MAX_SPECIFIC_FORCE_TURN_DEG = 0.1
#: Bound on |pitch rate| [deg/s].  Holding a level flight path over the
#: ellipsoid needs a pitch rate of V/R (transport rate): 0.002 deg/s at
#: 220 m/s; 0.05 deg/s leaves room for the altitude hold's corrections and is
#: 10-20x below the untrimmed c172p.
MAX_PITCH_RATE_DEG_S = 0.05
#: Bound on the airspeed change [m/s]: zero longitudinal acceleration at trim;
#: 0.1 m/s in 5 s is a mean of 0.002 g (the untrimmed c172p: 0.09 g at t = 0).
MAX_AIRSPEED_CHANGE = 0.1


def _turn_deg(f_b: np.ndarray) -> np.ndarray:
    """Angle between each row of f_b and the first row [deg] (atan2 of |f0 x f|, f0 . f)."""
    f0 = f_b[0]
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(f0, f_b), axis=1), f_b @ f0))


def _assert_level(tb: TruthBatch) -> None:
    turn = _turn_deg(tb.f_b).max()
    q = np.degrees(np.abs(tb.omega_ib_b[:, 1])).max()
    dv = np.abs(tb.airspeed - tb.airspeed[0]).max()
    assert turn < MAX_SPECIFIC_FORCE_TURN_DEG, f"specific force turned by {turn:.3f} deg"
    assert q < MAX_PITCH_RATE_DEG_S, f"|pitch rate| reached {q:.3f} deg/s"
    assert dv < MAX_AIRSPEED_CHANGE, f"airspeed changed by {dv:.3f} m/s"


@pytest.mark.parametrize("name", ["f16", "c172p"])
def test_trimmed_controls_start_level(name):
    """The trimmed controls alone (no autopilot): the reset state is an equilibrium."""
    ac = Aircraft(AircraftConfig(name))
    ac.reset(np.random.default_rng(0))
    first = ac.last.copy()
    rows = ac.run(int(DURATION * ac.config.sim_rate_hz))
    _assert_level(TruthBatch.from_rows(np.vstack([first, rows])))


@pytest.mark.parametrize("name", ["f16", "c172p"])
def test_level_hold_starts_level(name):
    """The autopilot's level hold from the reset (what the env's episodes fly)."""
    fl = Flight(AircraftConfig(name))
    fl.reset(np.random.default_rng(0))
    _assert_level(fl.fly(StraightAndLevel(), DURATION))


def test_every_reset_starts_level():
    """A cached reset after a maneuvering flight starts level too (nothing leaks in)."""
    fl = Flight(AircraftConfig("c172p"))
    fl.reset(np.random.default_rng(0))
    fl.fly(WingRock(math.radians(25.0), 0.5), 3.0)
    fl.reset(np.random.default_rng(1))
    _assert_level(fl.fly(StraightAndLevel(), DURATION))
