"""Recorded JSBSim flights for schedules that ``flights.SCHEDULES`` does not name.

The recorder behind :func:`tests.estimation.flights.record`: the library's
:func:`alignenv.sim.flight.record_flight` (f16), cached per (schedule, duration,
seed) and read-only, so every test replays one flight per schedule for all its
seeds and any :mod:`alignenv.sim.maneuvers` schedule (hashable) can be flown.
"""

from __future__ import annotations

import functools

import numpy as np

from alignenv.sim.flight import record_flight
from alignenv.sim.maneuvers import Schedule


@functools.cache
def record_schedule(schedule: Schedule, duration: float,
                    seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(first_row, rows) of an f16 flight of *duration* s along *schedule* (hashable)."""
    first, rows = record_flight(schedule, duration, seed)
    rows.setflags(write=False)
    first.setflags(write=False)
    return first, rows
