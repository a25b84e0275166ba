"""N transfer alignments at once: the batched composition root (no gymnasium).

:class:`AlignmentBatch` is the batched form of :class:`~alignenv.scenario.run.AlignmentRun`:
N slots (aircraft / episodes) of one :class:`~alignenv.scenario.config.ScenarioConfig`,
each with its own flight, sensors, filter and (optionally) Lipton reference.  Per-slot
values have a leading axis of length N.  What :class:`~alignenv.envs.vector.TransferAlignVectorEnv`
drives.

Slots are independent:

* ``reset(slots, rngs, ics, misalignments)`` resets only the given slots; slot i's
  results depend on the Generator handed to it only (not on N, its index or the other
  slots): each Generator is consumed exactly as :meth:`AlignmentRun.reset` consumes it.
* A slot that fails numerically (the flight's ``SimulationDiverged`` -- crash or
  envelope -- or the filter's ``FilterDiverged``) is recorded in :attr:`failed` and not
  advanced again until it is reset; the other slots carry on.  Its rows repeat the last
  row its aircraft reached; its values are undefined until the reset.

``failed[i]`` is None or the reason: the flight's ``SimulationDiverged.reason``, or
``"filter_" + FilterDiverged.reason`` (the strings of the single env's
``info["termination_reason"]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import FilterDiverged, SimulationDiverged
from alignenv.estimation.lipton_reference import LiptonReference
from alignenv.scenario.config import ScenarioConfig
from alignenv.scenario.run import AlignmentRun
from alignenv.sim.aircraft import InitialConditions
from alignenv.sim.autopilot import Command
from alignenv.sim.truth import TruthBatch

Array = NDArray[np.float64]

try:  # the batched command of alignenv.sim (issue 14, branch b/sim)
    from alignenv.sim.autopilot import CommandBatch  # type: ignore[attr-defined]
except ImportError:  # INTERIM until sim's CommandBatch lands: the same fields
    @dataclass(frozen=True)
    class CommandBatch:  # type: ignore[no-redef]
        """The batched :class:`~alignenv.sim.autopilot.Command`: (N,) arrays."""

        bank: Array
        load_factor_offset: Array
        airspeed_offset: Array
        load_factor: Array | None = None


class _TruthStack:
    """INTERIM (until ``TruthBatch.from_rows`` takes (N, K, N_RAW)): the truth of rows
    (N, K, N_RAW), each field with the leading N axis ((N, K, 3), (N, K))."""

    def __init__(self, rows: Array) -> None:
        self._shape = rows.shape[:2]
        self._flat = TruthBatch.from_rows(rows.reshape(-1, rows.shape[-1]))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        value = getattr(self._flat, name)
        if not isinstance(value, np.ndarray):
            raise AttributeError(name)
        out = value.reshape(*self._shape, *value.shape[1:])
        self.__dict__[name] = out
        return out


def _truth(rows: Array) -> Any:
    """The truth of rows (N, K, N_RAW): fields (N, K, ...)."""
    return _TruthStack(rows)


class AlignmentBatch:
    """N alignments of one scenario: flights, sensors, filters and Lipton references.

    Parameters
    ----------
    config:
        The scenario of every slot.
    n:
        Number of slots.
    reference:
        Track the Lipton reference (:class:`LiptonReference` with the scenario's master
        and slave models and the filter's prior) in every slot.

    Attributes (N leading)
    ----------------------
    ``truth`` the truth of the last advance (fields (N, K, ...)); ``last_rows`` (N, N_RAW)
    each slot's last raw JSBSim row; ``failed`` per slot None or the reason; and the
    properties ``misalignment_error`` (N,), ``misalignment_error_axes`` (N, 3),
    ``misalignment_estimate`` (N, 3), ``sigma`` (N,), ``sigma_axes`` (N, 3),
    ``total_misalignment`` (N,), ``lipton`` (N,), ``time`` (N,).
    """

    def __init__(self, config: ScenarioConfig, n: int, reference: bool = True) -> None:
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n={n!r} is invalid; allowed: an integer >= 1")
        self.config = config
        self.n = int(n)
        self.reference = bool(reference)
        # ---- INTERIM (until the batched layers land): one AlignmentRun per slot.  All
        # per-slot loops of this class are here and in the methods marked INTERIM.
        prior = config.filter.prior_misalignment_sigma
        self._runs = [
            AlignmentRun(config, reference=(
                LiptonReference(config.master.imu, config.slave, prior_sigma=prior)
                if reference else None))
            for _ in range(self.n)]
        first = self._runs[0].flight
        self.substeps = first.substeps
        self.dt = first.aircraft.dt
        self.failed: list[str | None] = [None] * self.n
        self.last_rows = np.zeros((self.n, first.aircraft.last.shape[0]))
        self.truth: Any = _truth(self.last_rows[:, None, :])

    # ------------------------------------------------------------------ reset
    def reset(self, slots: Sequence[int], rngs: Sequence[np.random.Generator],
              ics: Sequence[InitialConditions | None],
              misalignments: Sequence[Array | None]) -> Array:
        """New episodes in *slots*: slot ``slots[j]`` draws everything from ``rngs[j]``
        (as :meth:`AlignmentRun.reset`), starts at ``ics[j]`` (None: the scenario's) with
        the misalignment ``misalignments[j]`` (None: drawn).  Returns the first rows
        (len(slots), N_RAW).  The other slots are untouched."""
        slots = [int(i) for i in slots]
        if not (len(rngs) == len(ics) == len(misalignments) == len(slots)):
            raise ValueError("reset: slots, rngs, ics and misalignments must have one "
                             "entry per slot")
        for i, rng, ic, mis in zip(slots, rngs, ics, misalignments, strict=True):  # INTERIM
            self._runs[i].reset(rng, ic, misalignment=mis)
            self.failed[i] = None
            self.last_rows[i] = self._runs[i].flight.aircraft.last
        return self.last_rows[slots].copy()

    # ---------------------------------------------------------------- advance
    def advance(self, cmd: Any, n_intervals: int) -> Any:
        """Fly *n_intervals* autopilot intervals holding the per-slot commands *cmd*
        (a :class:`CommandBatch` of (N,) arrays) in every slot that has not failed, and
        process their rows; returns :attr:`truth` (N, n_intervals * substeps, ...)."""
        bank = np.broadcast_to(np.asarray(cmd.bank, dtype=float), (self.n,))
        dn = np.broadcast_to(np.asarray(cmd.load_factor_offset, dtype=float), (self.n,))
        dv = np.broadcast_to(np.asarray(cmd.airspeed_offset, dtype=float), (self.n,))
        nz = getattr(cmd, "load_factor", None)
        nz = None if nz is None else np.broadcast_to(np.asarray(nz, dtype=float), (self.n,))

        def fly(i: int) -> Array:
            c = Command(bank=float(bank[i]), load_factor=None if nz is None else float(nz[i]),
                        load_factor_offset=float(dn[i]), airspeed_offset=float(dv[i]))
            return self._runs[i].flight.step(c, n_intervals)

        return self._fly(fly, n_intervals * self.substeps)

    def advance_controls(self, controls: Array, n_steps: int) -> Any:
        """Hold absolute controls (N, 4) (aileron, elevator, rudder, throttle) for
        *n_steps* simulation steps in every slot that has not failed (stick mode; trim
        offsets are the caller's business, see :meth:`trim_controls`)."""
        controls = np.asarray(controls, dtype=float).reshape(self.n, 4)

        def fly(i: int) -> Array:
            ac = self._runs[i].flight.aircraft
            ac.set_controls(*(float(c) for c in controls[i]))
            return ac.run(n_steps)

        return self._fly(fly, n_steps)

    def _fly(self, fly: Any, k: int) -> Any:
        """INTERIM: fly every live slot with *fly(i) -> rows (k, N_RAW)*, then process."""
        rows = np.repeat(self.last_rows[:, None, :], k, axis=1)
        live = np.zeros(self.n, dtype=bool)
        for i in range(self.n):
            if self.failed[i] is not None:
                continue
            try:
                rows[i] = fly(i)
                live[i] = True
            except SimulationDiverged as exc:
                self.failed[i] = exc.reason
                rows[i] = self._runs[i].flight.aircraft.last  # the row it stopped at
        self._process(rows, live)
        return self.truth

    def process_rows(self, rows: Array) -> Any:
        """Run sensors, filters and references over raw rows (N, K, N_RAW) (flown or
        recorded) of the slots that have not failed; returns :attr:`truth`."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 3 or rows.shape[0] != self.n:
            raise ValueError(f"rows has shape {rows.shape}; expected ({self.n}, K, N_RAW)")
        live = np.array([f is None for f in self.failed])
        rows = rows.copy()
        rows[~live] = self.last_rows[~live, None, :]
        self._process(rows, live)
        return self.truth

    def _process(self, rows: Array, live: Array) -> None:
        for i in np.flatnonzero(live):  # INTERIM: the per-slot sensors, filter, reference
            try:
                self._runs[i].process_rows(rows[i])
            except FilterDiverged as exc:
                self.failed[i] = f"filter_{exc.reason}"
        self.last_rows = rows[:, -1, :].copy()
        self.truth = _truth(rows)

    # -------------------------------------------------------------- per slot
    def trim_controls(self, slot: int) -> dict[str, float]:
        """The trim of slot *slot*'s aircraft (after its reset)."""
        return self._runs[slot].flight.aircraft.trim_controls()

    def run(self, slot: int) -> AlignmentRun:
        """INTERIM: slot *slot*'s :class:`AlignmentRun` (gone once the layers are batched)."""
        return self._runs[slot]

    def _each(self, fn: Any) -> Array:  # INTERIM: per-slot values stacked
        return np.array([fn(r) for r in self._runs], dtype=float)

    @property
    def misalignment_error(self) -> Array:
        """Whole angle of each estimate's error against its true mounting (N,) [rad]."""
        return self._each(lambda r: r.misalignment_error)

    @property
    def misalignment_error_axes(self) -> Array:
        """Error rotation vectors (slave axes) (N, 3) [rad]."""
        return self._each(lambda r: r.misalignment_error_axes)

    @property
    def misalignment_estimate(self) -> Array:
        """The filters' misalignment estimates (N, 3) [rad]."""
        return self._each(lambda r: r.filter.misalignment_estimate)

    @property
    def sigma(self) -> Array:
        """The filters' whole-angle 1-sigma (N,) [rad]."""
        return self._each(lambda r: r.filter.sigma)

    @property
    def sigma_axes(self) -> Array:
        """The filters' per-axis 1-sigma (N, 3) [rad]."""
        return self._each(lambda r: r.filter.sigma_axes)

    @property
    def total_misalignment(self) -> Array:
        """Slave attitude error in the navigation frame, master memory error included (N,)."""
        return self._each(lambda r: r.total_misalignment)

    @property
    def lipton(self) -> Array:
        """The Lipton reference's whole angle (N,) [rad] (NaN without the reference)."""
        return self._each(lambda r: r.reference.value().whole_angle
                          if r.reference is not None else np.nan)

    @property
    def time(self) -> Array:
        """Simulated time since each slot's reset (N,) [s]."""
        return self._each(lambda r: r.time)


__all__ = ["AlignmentBatch", "CommandBatch"]
