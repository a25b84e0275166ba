"""One transfer alignment on a JSBSim flight: truth -> sensors -> filter (no gymnasium).

The composition root: :class:`AlignmentRun` assembles the flight
(:mod:`alignenv.sim`), the sensors (:mod:`alignenv.sensors`) and the filter
(:mod:`alignenv.estimation`) of a :class:`~alignenv.scenario.config.ScenarioConfig`;
none of those layers imports this one.  It is what the environment, the baselines,
the evaluation and the estimation studies all drive.  Per call of
:meth:`AlignmentRun.advance` it flies autopilot intervals, turns the truth of every
simulation step into the master's and the slave's IMU increments, and feeds them to
the :class:`~alignenv.estimation.filter.TransferAlignmentFilter` and, when given,
the Lipton reference tracker.

Randomness: :meth:`AlignmentRun.reset` takes one Generator and hands
independent child streams to the aircraft, the mounting, both IMUs, the
master INS memory error and the flexure, in a fixed order.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.estimation.filter import TransferAlignmentFilter
from alignenv.nav.kinematics import IncrementIntegrator, paired_increments
from alignenv.nav.rotations import dcm_from_rotvec, rotvec_from_dcm, whole_angle
from alignenv.scenario.config import ScenarioConfig
from alignenv.sensors import Flexure, Imu, MasterIns, Mounting
from alignenv.sensors.station import SlaveStation
from alignenv.sim.aircraft import InitialConditions
from alignenv.sim.autopilot import Command
from alignenv.sim.flight import Flight
from alignenv.sim.truth import TruthBatch

Array = NDArray[np.float64]


def _generator(seed: np.random.SeedSequence) -> np.random.Generator:
    """``numpy.random.default_rng(seed)`` (which is ``Generator(PCG64(seed))``) without
    its argument dispatch."""
    return np.random.Generator(np.random.PCG64(seed))


def _streams(rng: np.random.Generator) -> list[np.random.Generator]:
    """The six independent child streams of an episode, from four words drawn from *rng*.

    The words go into the SeedSequence as a uint32 array: the same entropy words as the
    list of Python ints ``rng.integers(0, 2**32, size=4).tolist()`` (each is below 2**32,
    one word), so the same pool and the same streams, without numpy's per-int coercion
    in the SeedSequence and again in each spawned child (about 15 us per reset).
    """
    ss = np.random.SeedSequence(rng.integers(0, 2**32, size=4).astype(np.uint32))
    return [_generator(s) for s in ss.spawn(6)]


class AlignmentRun:
    """A flight with a master INS, a misaligned slave IMU and the alignment filter."""

    def __init__(self, config: ScenarioConfig | None = None, reference: Any | None = None) -> None:
        self.config = cfg = config or ScenarioConfig()
        self.flight = Flight(cfg.aircraft, cfg.autopilot)
        self.dt_sim = self.flight.aircraft.dt
        self.imu_sub = int(round(cfg.aircraft.sim_rate_hz / cfg.imu_rate_hz))
        self.filter = TransferAlignmentFilter(cfg.filter, np.asarray(cfg.mounting.C_ms_nominal))
        self.reference = reference
        self._m_integ = IncrementIntegrator(self.dt_sim, self.imu_sub)
        self._s_integ = IncrementIntegrator(self.dt_sim, self.imu_sub)
        self.updates: list = []
        self._err_cache: tuple[Array, Array, Array] | None = None
        #: Optional recorder of the truth and both IMUs' increments (off: None); see
        #: :class:`alignenv.evaluation.export.IncrementRecorder`.  Nothing else reads it.
        self.recorder: Any = None

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator, ic: InitialConditions | None = None,
              misalignment: Array | None = None) -> None:
        """New episode: draw all truth errors from *rng*, trim, start the filter."""
        streams = _streams(rng)
        row = self.flight.reset(streams[4], ic)
        self._start(streams, row, misalignment)

    def reset_sensors(self, rng: np.random.Generator, first_row: Array,
                      misalignment: Array | None = None) -> None:
        """New sensor errors, mounting and filter for a *recorded* flight starting at
        *first_row* (a raw JSBSim row); feed its rows with :meth:`process_rows`.

        Monte Carlo studies fly once and replay the truth for every seed: the
        flight does not depend on the sensors.
        """
        streams = _streams(rng)
        self._start(streams, np.asarray(first_row, dtype=float), misalignment)

    def _start(self, streams: list[np.random.Generator], row: Array,
               misalignment: Array | None) -> None:
        cfg = self.config
        mcfg = cfg.mounting
        if misalignment is not None:
            mcfg = replace(mcfg, misalignment=tuple(float(v) for v in misalignment))
        self.mounting = Mounting(mcfg, streams[0])
        self.slave_imu = Imu(cfg.slave, streams[1], cfg.imu_rate_hz)
        self.master = MasterIns(cfg.master, streams[2])
        self.flexure = Flexure(cfg.flexure, streams[3], self.dt_sim)
        self._rigid = cfg.flexure.is_rigid
        tb = TruthBatch.from_rows(row[None, :])
        self.truth = tb
        self.station = SlaveStation(self.mounting.batch, self.flexure.batch, self.dt_sim)
        w_s, f_s = self._slave_samples(tb, tb.load_factor, first=True)
        self._m_integ.reset(tb.omega_ib_b[0], tb.f_b[0])
        self._s_integ.reset(w_s[0], f_s[0])
        self.filter.reset(np.asarray(mcfg.C_ms_nominal))
        if self.reference is not None:
            self.reference.reset()
        self.time = 0.0
        self.updates = []
        if self.recorder is not None:
            self.recorder.start(self)

    def _slave_samples(self, tb: TruthBatch, nz: Array, first: bool = False) -> tuple[Array, Array]:
        """Slave truth per row from the slave station (:class:`~alignenv.sensors.station.
        SlaveStation`, N = 1): *first* starts it at the reset row; otherwise the station
        also corrects the previous batch's provisional last flexure rate in the slave's
        increment integrator."""
        st = self.station
        if first:
            w_s, f_s = st.reset([0], tb, nz)
        else:
            w_s, f_s = st.samples(tb, nz)
            st.correct(self._s_integ)
        self.flex_angle = st.flex_angle[0]
        return w_s, f_s

    # ---------------------------------------------------------------- advance
    def advance(self, cmd: Command, n_intervals: int) -> TruthBatch:
        """Fly *n_intervals* autopilot intervals holding *cmd*; returns their truth."""
        return self.process_rows(self.flight.step(cmd, n_intervals))

    def process_rows(self, rows: Array) -> TruthBatch:
        """Run sensors and filter over raw JSBSim rows (flown or recorded)."""
        tb = TruthBatch.from_rows(rows)
        nz = tb.load_factor
        w_s, f_s = self._slave_samples(tb, nz)
        (dth_mt, dv_mt), (dth_st, dv_st) = paired_increments(
            self._m_integ, self._s_integ, tb.omega_ib_b, tb.f_b, w_s, f_s)
        dth_m, dv_m = self.master.measure(dth_mt, dv_mt)
        dth_s, dv_s = self.slave_imu.measure(dth_st, dv_st)
        if self.recorder is not None:
            self.recorder.add(tb, (dth_m, dv_m, dth_mt, dv_mt), (dth_s, dv_s, dth_st, dv_st))
        self.updates = self.filter.add_samples(dth_m, dv_m, dth_s, dv_s)
        if self.reference is not None:
            for u in self.updates:
                self.reference.update(u.f_m, u.omega_m)
        self.truth = tb
        self.time += rows.shape[0] * self.dt_sim
        return tb

    # -------------------------------------------------------------- metrics
    @property
    def C_ms_true_now(self) -> Array:
        """True mounting including the current flexure angle."""
        C = self.mounting.C_ms_true
        if self._rigid:
            return C
        return dcm_from_rotvec(self.flex_angle) @ C

    def _error_dcm(self) -> Array:
        """``C_ms_est^T C_ms_true``, kept until the estimate or the mounting changes (the
        env asks for its angle and its axes every step)."""
        C_est, C_true = self.filter.C_ms_est, self.mounting.C_ms_true
        cache = self._err_cache
        if cache is None or cache[0] is not C_est or cache[1] is not C_true:
            cache = self._err_cache = (C_est, C_true, C_est.T @ C_true)
        return cache[2]

    @property
    def misalignment_error(self) -> float:
        """Whole angle of the estimate's error against the true mounting [rad]."""
        return whole_angle(self._error_dcm())

    @property
    def misalignment_error_axes(self) -> Array:
        """Error rotation vector (slave axes) of the estimate [rad]."""
        return rotvec_from_dcm(self._error_dcm())

    @property
    def total_misalignment(self) -> float:
        """Slave attitude (master's indicated attitude x mounting estimate) against the true
        slave attitude in the navigation frame: master memory error included [rad]."""
        C_nm = _dcm_from_euler_row(self.truth.euler[-1])  # the last row's C_nb
        C_ns_est = self.master.indicated_attitude(C_nm) @ self.filter.C_ms_est
        C_ns_true = C_nm @ self.C_ms_true_now
        return whole_angle(C_ns_est.T @ C_ns_true)

    @property
    def initial_error(self) -> float:
        """Whole angle of the true misalignment (the error of the nominal mounting) [rad]."""
        return whole_angle(self.mounting.C_ms_nominal.T @ self.mounting.C_ms_true)


def _dcm_from_euler_row(eul: Array) -> Array:
    """:func:`alignenv.sim.truth.dcm_from_euler_batch` of one row (same operations in the
    same order, the products on Python floats)."""
    cf, ct, cp = np.cos(eul).tolist()
    sf, st, sp = np.sin(eul).tolist()
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])

