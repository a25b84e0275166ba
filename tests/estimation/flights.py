"""Recorded JSBSim flights for the estimation Monte Carlo tests.

A flight does not depend on the sensors, so each study flies once and
replays the recorded truth for every seed (`AlignmentRun.reset_sensors` +
`process_rows`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from alignenv.sim.aircraft import N_RAW, AircraftConfig
from alignenv.sim.flight import Flight
from alignenv.sim.maneuvers import (
    CoordinatedTurn,
    Sequence,
    StraightAndLevel,
    STurn,
    WingRock,
)

SCHEDULES = {
    "straight": StraightAndLevel(),
    "wing_rock": WingRock(math.radians(20.0), 0.5),
    "s_turn": STurn(math.radians(45.0), 20.0),
    "rock_turn_sturn": Sequence(((WingRock(math.radians(20.0), 0.5), 30.0),
                                 (CoordinatedTurn(math.radians(60.0)), 45.0),
                                 (STurn(math.radians(45.0), 20.0), 45.0))),
}


@functools.cache
def record(name: str, duration: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(first_row, rows) of an f16 flight of *duration* s along schedule *name*."""
    fl = Flight(AircraftConfig("f16"))
    first = fl.reset(np.random.default_rng(seed)).copy()
    sched = SCHEDULES[name]
    n = int(round(duration * fl.autopilot.config.rate_hz))
    rows = np.empty((n * fl.substeps, N_RAW))
    t0 = fl.aircraft.time
    for i in range(n):
        rows[i * fl.substeps:(i + 1) * fl.substeps] = fl.step(sched(fl.aircraft.time - t0))
    rows.setflags(write=False)
    first.setflags(write=False)
    return first, rows
