"""A flight: an :class:`Aircraft` flown by the :class:`Autopilot` along a schedule."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from alignenv.errors import require
from alignenv.sim.aircraft import N_RAW, Aircraft, AircraftConfig, InitialConditions
from alignenv.sim.autopilot import Autopilot, AutopilotConfig, Command
from alignenv.sim.truth import TruthBatch

Schedule = Callable[[float], Command]


class Flight:
    """Aircraft + autopilot, advanced in autopilot intervals.

    ``step(cmd, n_intervals)`` flies *n_intervals* autopilot intervals holding
    *cmd* and returns the raw JSBSim rows of every simulation step
    (``n_intervals * substeps`` rows, a view valid until the next call).
    """

    def __init__(self, config: AircraftConfig | None = None,
                 autopilot: AutopilotConfig | None = None) -> None:
        self.aircraft = Aircraft(config)
        name = self.aircraft.config.name
        self.autopilot = Autopilot(name, {}, self.aircraft.config.sim_rate_hz,
                                   autopilot or AutopilotConfig.for_aircraft(name))
        self._rows = np.zeros((0, N_RAW))

    @property
    def substeps(self) -> int:
        """Simulation steps per autopilot interval."""
        return self.autopilot.substeps

    def reset(self, rng: np.random.Generator, ic: InitialConditions | None = None) -> np.ndarray:
        row = self.aircraft.reset(rng, ic)
        self.autopilot.reset(row, self.aircraft.trim_controls())
        return row

    def step(self, cmd: Command, n_intervals: int = 1) -> np.ndarray:
        m = self.autopilot.substeps
        n = n_intervals * m
        if self._rows.shape[0] < n:
            self._rows = np.zeros((n, N_RAW))
        out = self._rows[:n]
        ac = self.aircraft
        # Python lists per step (no numpy per sub-step); one array copy per call.  The
        # command is held: its control law is set up once (Autopilot.law, = controls).
        rows: list[list[float]] = []
        last: object = ac.last
        if n_intervals > 0:
            law = self.autopilot.law(cmd)
            set_controls, run_rows = ac.set_controls, ac.run_rows
            for _ in range(n_intervals):
                set_controls(*law(last))  # type: ignore[arg-type]
                block = run_rows(m)
                rows += block
                last = block[-1]
        out[:] = rows
        return out

    def fly(self, schedule: Schedule, duration: float) -> TruthBatch:
        """Fly *schedule* (a function of time since the start) for *duration* seconds.

        Returns the truth of every simulation step including the initial state.
        """
        return TruthBatch.from_rows(self.fly_rows(schedule, duration))

    def fly_rows(self, schedule: Schedule, duration: float) -> np.ndarray:
        """The raw rows of :meth:`fly`: ``(n * substeps + 1, N_RAW)``, the current state
        first, then every simulation step of the *n* = duration / dt autopilot intervals."""
        require(duration > 0, "duration", duration, "> 0 s")
        dt_ap = self.autopilot.dt
        n = int(round(duration / dt_ap))
        rows = np.empty((n * self.substeps + 1, N_RAW))
        rows[0] = self.aircraft.last
        t0 = float(self.aircraft.time)
        for i in range(n):
            cmd = schedule(float(self.aircraft.time) - t0)
            rows[1 + i * self.substeps: 1 + (i + 1) * self.substeps] = self.step(cmd)
        return rows


def record_flight(schedule: Schedule, duration: float, seed: int = 0,
                  config: AircraftConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(first_row, rows)`` of a new flight of *duration* s along *schedule*.

    The aircraft (*config*, default the f16) is reset with ``default_rng(seed)``;
    *first_row* is its first raw row and *rows* ``(n * substeps, N_RAW)`` the raw rows
    of every simulation step after it.  A flight does not depend on the sensors, so a
    Monte Carlo study flies once and replays the rows for every sensor seed
    (``AlignmentRun.reset_sensors(rng, first_row)`` + ``process_rows(rows)``).
    """
    fl = Flight(config or AircraftConfig("f16"))
    fl.reset(np.random.default_rng(seed))
    rows = fl.fly_rows(schedule, duration)
    return rows[0], rows[1:]
