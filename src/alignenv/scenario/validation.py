"""The estimator's validation scenarios: named recorded flights, the Lipton scenario, replay.

A flight does not depend on the sensors, so a Monte Carlo study flies each schedule once
(:func:`recorded_flight`, cached and read-only) and replays the recorded truth for every
sensor seed (:func:`replay`).  The estimation tests (``tests/estimation``) and the studies
(``studies/filter_validation_numbers.py``) use these, so the bounds the tests assert and
the numbers the studies print come from the same flights, scenario and seeds.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from alignenv.estimation.filter import FilterConfig
from alignenv.sensors import (
    FlexureConfig,
    ImuErrorModel,
    MasterInsConfig,
    MountingConfig,
    lipton1967,
)
from alignenv.sim.flight import record_flight
from alignenv.sim.maneuvers import (
    CoordinatedTurn,
    Schedule,
    Sequence,
    StraightAndLevel,
    STurn,
    WingRock,
)
from alignenv.theory import direction_error_ms

from .config import ScenarioConfig
from .run import AlignmentRun

#: The named validation flights (f16).
SCHEDULES: dict[str, Schedule] = {
    "straight": StraightAndLevel(),
    "wing_rock": WingRock(math.radians(20.0), 0.5),
    "s_turn": STurn(math.radians(45.0), 20.0),
    "rock_turn_sturn": Sequence(((WingRock(math.radians(20.0), 0.5), 30.0),
                                 (CoordinatedTurn(math.radians(60.0)), 45.0),
                                 (STurn(math.radians(45.0), 20.0), 45.0))),
}

CHUNK = 240
"""Rows per ``process_rows`` call (2 s of the f16's 120 Hz simulation)."""


@functools.cache
def recorded_flight(schedule: Schedule, duration: float,
                    seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(first_row, rows) of an f16 flight of *duration* s along *schedule* (hashable),
    flown once per arguments and read-only."""
    first, rows = record_flight(schedule, duration, seed)
    first.setflags(write=False)
    rows.setflags(write=False)
    return first, rows


def record(name: str, duration: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`recorded_flight` of the named schedule ``SCHEDULES[name]``."""
    return recorded_flight(SCHEDULES[name], duration, seed)


def replay(run: AlignmentRun, first: np.ndarray, rows: np.ndarray, seed: int,
           chunk: int = CHUNK) -> None:
    """New sensor errors and mounting from ``default_rng(seed)``, then the whole flight."""
    run.reset_sensors(np.random.default_rng(seed), first)
    for k in range(0, rows.shape[0], chunk):
        run.process_rows(rows[k:k + chunk])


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


def accel_triad_alpha_ms(model: ImuErrorModel, f_b: np.ndarray,
                         sensitive_axis_model: str = "cones") -> float:
    """E(alpha^2) [rad^2] of *model*'s triad of magnitude-measuring accelerometers for the
    vector *f_b* (Tables 2-2/2-3; ``"cones"``: the sensitive-axis model the simulation
    draws, ``"thesis"``: Table 2-2 as published)."""
    acc = model.accel
    u = f_b / np.linalg.norm(f_b)
    psi = np.arccos(np.clip(np.abs(u), -1.0, 1.0))
    return float(direction_error_ms(
        "magnitude", 3, sigma_bias=acc.bias_sigma, sigma_scale=acc.scale_factor_sigma,
        magnitude=float(np.linalg.norm(f_b)), alpha_sa_ms=acc.axis_rms ** 2, psi=psi,
        sensitive_axis_model=sensitive_axis_model))


__all__ = ["CHUNK", "SCHEDULES", "accel_triad_alpha_ms", "lipton_scenario", "record",
           "recorded_flight", "replay"]
