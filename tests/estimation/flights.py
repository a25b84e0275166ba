"""Recorded JSBSim flights for the estimation Monte Carlo tests.

A flight does not depend on the sensors, so each study flies once and
replays the recorded truth for every seed (`AlignmentRun.reset_sensors` +
`process_rows`).
"""

from __future__ import annotations

import math

import numpy as np

from alignenv.sim.maneuvers import (
    CoordinatedTurn,
    Sequence,
    StraightAndLevel,
    STurn,
    WingRock,
)

from .recorded import record_schedule

SCHEDULES = {
    "straight": StraightAndLevel(),
    "wing_rock": WingRock(math.radians(20.0), 0.5),
    "s_turn": STurn(math.radians(45.0), 20.0),
    "rock_turn_sturn": Sequence(((WingRock(math.radians(20.0), 0.5), 30.0),
                                 (CoordinatedTurn(math.radians(60.0)), 45.0),
                                 (STurn(math.radians(45.0), 20.0), 45.0))),
}


def record(name: str, duration: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(first_row, rows) of an f16 flight of *duration* s along schedule *name*."""
    return record_schedule(SCHEDULES[name], duration, seed)
