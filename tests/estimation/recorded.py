"""Recorded JSBSim flights for schedules that ``flights.SCHEDULES`` does not name.

The recorder behind :func:`tests.estimation.flights.record` (f16, one flight per
schedule, replayed for every seed), keyed by the schedule object itself, so a
test can fly any :mod:`alignenv.sim.maneuvers` schedule.
"""

from __future__ import annotations

import functools

import numpy as np

from alignenv.sim.aircraft import N_RAW, AircraftConfig
from alignenv.sim.flight import Flight
from alignenv.sim.maneuvers import Schedule


@functools.cache
def record_schedule(schedule: Schedule, duration: float,
                    seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(first_row, rows) of an f16 flight of *duration* s along *schedule* (hashable)."""
    fl = Flight(AircraftConfig("f16"))
    first = fl.reset(np.random.default_rng(seed)).copy()
    n = int(round(duration * fl.autopilot.config.rate_hz))
    rows = np.empty((n * fl.substeps, N_RAW))
    t0 = fl.aircraft.time
    for i in range(n):
        rows[i * fl.substeps:(i + 1) * fl.substeps] = fl.step(schedule(fl.aircraft.time - t0))
    rows.setflags(write=False)
    first.setflags(write=False)
    return first, rows
