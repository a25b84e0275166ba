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
  advanced again until it is reset; the other slots carry on.  Its rows repeat its last
  good row; its values are undefined until the reset.

``failed[i]`` is None or the reason: the flight's ``SimulationDiverged.reason``, or
``"filter_" + FilterDiverged.reason`` (the strings of the single env's
``info["termination_reason"]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import FilterDiverged
from alignenv.estimation.lipton_reference import LiptonReference
from alignenv.nav.kinematics import paired_increments
from alignenv.nav.rotations import whole_angle
from alignenv.scenario.config import ScenarioConfig
from alignenv.scenario.run import AlignmentRun, _streams
from alignenv.sensors.imu import ImuBatch
from alignenv.sensors.master import MasterInsBatch
from alignenv.sim.aircraft import InitialConditions
from alignenv.sim.autopilot import CommandBatch
from alignenv.sim.flight import FlightBatch
from alignenv.sim.truth import TruthBatch

Array = NDArray[np.float64]


class AlignmentBatch:
    """N alignments of one scenario: flights, sensors, filters and Lipton references.

    Parameters
    ----------
    config:
        The scenario of every slot.
    n:
        Number of slots.
    reference:
        Track the Lipton reference (:class:`LiptonReferenceBatch` with the scenario's
        master and slave models and the filter's prior) in every slot.

    Layers batched over the N slots: :class:`~alignenv.sim.flight.FlightBatch` (one
    JSBSim aircraft per slot, one batched autopilot), :class:`MasterInsBatch` and
    :class:`ImuBatch` (the instruments' errors).  INTERIM: the mounting, flexure,
    slave truth, increments, filter and Lipton reference run per slot
    (:class:`_SlotSensors`) until their batched forms land.

    Attributes (N leading)
    ----------------------
    ``truth`` the truth of the last advance (a :class:`TruthBatch`, fields (N, K, ...));
    ``last_rows`` (N, N_RAW) each slot's last raw JSBSim row; ``failed`` per slot None
    or the reason; ``time`` (N,) [s]; and the properties ``misalignment_error`` (N,),
    ``misalignment_error_axes`` (N, 3), ``misalignment_estimate`` (N, 3), ``sigma`` (N,),
    ``sigma_axes`` (N, 3), ``total_misalignment`` (N,), ``lipton`` (N,).
    """

    def __init__(self, config: ScenarioConfig, n: int, reference: bool = True) -> None:
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n={n!r} is invalid; allowed: an integer >= 1")
        self.config = cfg = config
        self.n = n = int(n)
        self.flight = FlightBatch(cfg.aircraft, cfg.autopilot, n)
        self.substeps = self.flight.substeps
        self.dt = dt = self.flight.dt
        imu_sub = int(round(cfg.aircraft.sim_rate_hz / cfg.imu_rate_hz))
        self.master = MasterInsBatch(cfg.master, n)
        self.slave_imu = ImuBatch(cfg.slave, n, cfg.imu_rate_hz)
        # INTERIM (until kin, filter, lipton land): mounting, flexure, slave truth,
        # increments, filter and Lipton reference per slot.
        self._slot = [_SlotSensors(cfg, dt, imu_sub, reference) for _ in range(n)]
        self._filter_failed: list[str | None] = [None] * n
        self.reference = reference
        self.last_rows = self.flight.last.copy()
        self.truth = TruthBatch.from_rows(self.last_rows[:, None, :])
        self.time = np.zeros(n)
        self.updates: list[Any] = []

    @property
    def failed(self) -> list[str | None]:
        """Per slot None or why it failed: the flight's ``SimulationDiverged`` reason, or
        ``"filter_" +`` the filter's ``FilterDiverged`` reason."""
        return [f if f is not None else (None if g is None else f"filter_{g}")
                for f, g in zip(self.flight.failed, self._filter_failed, strict=True)]

    # ------------------------------------------------------------------ reset
    def reset(self, slots: Sequence[int], rngs: Sequence[np.random.Generator],
              ics: Sequence[InitialConditions | None],
              misalignments: Sequence[Array | None]) -> Array:
        """New episodes in *slots*: slot ``slots[j]`` draws everything from ``rngs[j]``
        (as :meth:`AlignmentRun.reset`: six child streams, for the mounting, the slave
        IMU, the master INS, the flexure and the aircraft), starts at ``ics[j]`` (None:
        the scenario's) with the misalignment ``misalignments[j]`` (None: drawn).
        Returns the first rows (len(slots), N_RAW).  The other slots are untouched."""
        idx = np.asarray([int(i) for i in slots], dtype=np.intp)
        if not (len(rngs) == len(ics) == len(misalignments) == idx.size):
            raise ValueError("reset: slots, rngs, ics and misalignments must have one "
                             "entry per slot")
        streams = [_streams(rng) for rng in rngs]  # per-slot draws
        rows = self.flight.reset(idx, [s[4] for s in streams], ics)
        self.slave_imu.reset(idx, [s[1] for s in streams])
        self.master.reset(idx, [s[2] for s in streams])
        for j, i in enumerate(idx):  # INTERIM
            self._slot[i].start(streams[j], rows[j], misalignments[j])
            self._filter_failed[i] = None
        self.time[idx] = 0.0
        self.last_rows[idx] = rows
        return rows.copy()

    # ---------------------------------------------------------------- advance
    def advance(self, cmd: CommandBatch, n_intervals: int) -> TruthBatch:
        """Fly *n_intervals* autopilot intervals holding the per-slot commands *cmd*
        (failed slots are not flown: their rows repeat their last good row) and process
        the rows; returns :attr:`truth` (N, n_intervals * substeps, ...)."""
        return self.process_rows(self.flight.step(cmd, n_intervals))

    def advance_controls(self, controls: Array, n_steps: int) -> TruthBatch:
        """Hold absolute controls (N, 4) (aileron, elevator, rudder, throttle) for
        *n_steps* simulation steps (stick mode; trim offsets are the caller's business,
        see :meth:`trim_controls`) and process the rows."""
        return self.process_rows(self.flight.step_controls(controls, n_steps))

    def process_rows(self, rows: Array) -> TruthBatch:
        """Run the slave station, both IMUs, the filters and the references over raw
        rows (N, K, N_RAW) (flown or recorded); returns :attr:`truth`."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 3 or rows.shape[0] != self.n:
            raise ValueError(f"rows has shape {rows.shape}; expected ({self.n}, K, N_RAW)")
        live = np.array([f is None for f in self.failed])
        tb = TruthBatch.from_rows(rows)
        inc = [self._slot[i].increments(tb.slot(i)) for i in range(self.n)]  # INTERIM
        dth_m, dv_m = self.master.measure(np.stack([x[0] for x in inc]),
                                          np.stack([x[1] for x in inc]))
        dth_s, dv_s = self.slave_imu.measure(np.stack([x[2] for x in inc]),
                                             np.stack([x[3] for x in inc]))
        for i in np.flatnonzero(live):  # INTERIM: per-slot filter and reference
            try:
                self._slot[i].update(dth_m[i], dv_m[i], dth_s[i], dv_s[i])
            except FilterDiverged as exc:
                self._filter_failed[i] = exc.reason
        self.truth = tb
        self.last_rows = rows[:, -1].copy()
        self.time[live] += rows.shape[1] * self.dt
        return tb

    # -------------------------------------------------------------- per slot
    def trim_controls(self, slot: int) -> dict[str, float]:
        """The trim of slot *slot*'s aircraft (after its reset)."""
        return self.flight.trim_controls(slot)

    def _each(self, fn: Any) -> Array:  # INTERIM: per-slot values stacked
        return np.array([fn(r) for r in self._slot], dtype=float)

    @property
    def misalignment_error(self) -> Array:
        """Whole angle of each estimate's error against its true mounting (N,) [rad]
        (Lipton eq. 2.4-15)."""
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
        """Slave attitude (master's indicated attitude x mounting estimate) against the true
        slave attitude in the navigation frame, master memory error included (N,) [rad]."""
        C_nm = TruthBatch.from_rows(self.last_rows[:, None]).C_nb[:, 0]  # the last row's C_nb
        C_est = self._each(lambda r: r.filter.C_ms_est)
        C_ns_est = self.master.indicated_attitude(C_nm) @ C_est
        C_ns_true = C_nm @ self._each(lambda r: r.C_ms_true_now)
        return np.asarray(whole_angle(np.swapaxes(C_ns_est, 1, 2) @ C_ns_true), dtype=float)

    @property
    def lipton(self) -> Array:
        """The Lipton reference's whole angle (N,) [rad] (NaN without the reference)."""
        return self._each(lambda r: r.reference.value().whole_angle
                          if r.reference is not None else np.nan)


class _SlotSensors(AlignmentRun):
    """INTERIM (until the batched mounting/flexure/station, filter and reference land):
    one slot's mounting, flexure, slave truth, increment integrators, filter and
    reference -- :class:`AlignmentRun` without its flight (FlightBatch flies) and with
    its IMUs batched outside (its own two are built from throwaway streams)."""

    def __init__(self, config: ScenarioConfig, dt: float, imu_sub: int,
                 reference: bool) -> None:
        from alignenv.estimation.filter import TransferAlignmentFilter
        from alignenv.nav.kinematics import IncrementIntegrator

        self.config = cfg = config
        self.dt_sim, self.imu_sub = dt, imu_sub
        self.filter = TransferAlignmentFilter(cfg.filter, np.asarray(cfg.mounting.C_ms_nominal))
        self.reference = (LiptonReference(cfg.master.imu, cfg.slave,
                                          prior_sigma=cfg.filter.prior_misalignment_sigma)
                          if reference else None)
        self._m_integ = IncrementIntegrator(dt, imu_sub)
        self._s_integ = IncrementIntegrator(dt, imu_sub)
        self._prev_nz = 1.0
        self.updates: list[Any] = []
        self._err_cache = None
        self.recorder = None

    def start(self, streams: list[np.random.Generator], row: Array, mis: Array | None) -> None:
        spare = [np.random.default_rng(0), np.random.default_rng(1)]  # the batched IMUs'
        self._start([streams[0], *spare, *streams[3:]], row, mis)

    def increments(self, tb: TruthBatch) -> tuple[Array, Array, Array, Array]:
        nz = tb.load_factor
        w_s, f_s = self._slave_samples(tb, nz)
        self._prev_nz = float(nz[-1])
        (dth_mt, dv_mt), (dth_st, dv_st) = paired_increments(
            self._m_integ, self._s_integ, tb.omega_ib_b, tb.f_b, w_s, f_s)
        self.truth = tb
        return dth_mt, dv_mt, dth_st, dv_st

    def update(self, dth_m: Array, dv_m: Array, dth_s: Array, dv_s: Array) -> None:
        self.updates = self.filter.add_samples(dth_m, dv_m, dth_s, dv_s)
        if self.reference is not None:
            for u in self.updates:
                self.reference.update(u.f_m, u.omega_m)


__all__ = ["AlignmentBatch", "CommandBatch"]
