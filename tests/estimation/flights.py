"""Recorded JSBSim flights for the estimation Monte Carlo tests.

A flight does not depend on the sensors, so each study flies once and
replays the recorded truth for every seed (`AlignmentRun.reset_sensors` +
`process_rows`).
"""

from __future__ import annotations

import math

import numpy as np

from alignenv.estimation.filter import FilterConfig
from alignenv.scenario import ScenarioConfig
from alignenv.sensors import FlexureConfig, MasterInsConfig, MountingConfig, lipton1967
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


def lipton_scenario(measurements: tuple[str, ...] = ("specific_force",)) -> ScenarioConfig:
    """Constant errors only (the thesis' model), rigid, no lever arm, no bias states."""
    model = lipton1967()
    return ScenarioConfig(
        slave=model,
        master=MasterInsConfig(imu=model),
        mounting=MountingConfig(lever_arm_m=(0.0, 0.0, 0.0)),
        flexure=FlexureConfig(),
        filter=FilterConfig(measurements=measurements, states=(), slave_model=model,
                            master_model=model, lever_arm_m=(0.0, 0.0, 0.0)),
    )
