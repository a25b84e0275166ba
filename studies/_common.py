"""Scaffolding shared by the studies: named recorded flights and the Lipton scenario.

A flight does not depend on the sensors, so a study flies each schedule once
(:func:`alignenv.sim.flight.record_flight`, cached here) and replays the rows for
every seed (:func:`replay`).  The schedules, the scenario and the seeds are the
ones of the estimation tests (``tests/estimation/flights.py``), whose bounds the
studies measure; the tests keep their own copy (studies never import ``tests/``).

Import it from a study run as ``python studies/<name>.py`` (``studies/`` is then
on ``sys.path``): ``from _common import record, lipton_scenario``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from alignenv.estimation.filter import FilterConfig
from alignenv.scenario import AlignmentRun, ScenarioConfig
from alignenv.sensors import (
    FlexureConfig,
    ImuErrorModel,
    MasterInsConfig,
    MountingConfig,
    lipton1967,
)
from alignenv.sim.flight import record_flight
from alignenv.sim.maneuvers import CoordinatedTurn, Sequence, StraightAndLevel, STurn, WingRock
from alignenv.theory import direction_error_ms

SCHEDULES = {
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
def record(name: str, duration: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(first_row, rows) of an f16 flight of *duration* s along ``SCHEDULES[name]``
    (read-only, flown once per arguments)."""
    first, rows = record_flight(SCHEDULES[name], duration, seed)
    first.setflags(write=False)
    rows.setflags(write=False)
    return first, rows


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
    vector *f_b* (Tables 2-2/2-3; "cones": the sensitive-axis model the simulation draws,
    "thesis": Table 2-2 as published)."""
    acc = model.accel
    u = f_b / np.linalg.norm(f_b)
    psi = np.arccos(np.clip(np.abs(u), -1.0, 1.0))
    return float(direction_error_ms(
        "magnitude", 3, sigma_bias=acc.bias_sigma, sigma_scale=acc.scale_factor_sigma,
        magnitude=float(np.linalg.norm(f_b)), alpha_sa_ms=acc.axis_rms ** 2, psi=psi,
        sensitive_axis_model=sensitive_axis_model))
