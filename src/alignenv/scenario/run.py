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
from alignenv.nav.kinematics import (
    IncrementIntegrator,
    lever_arm_specific_force,
    paired_increments,
)
from alignenv.nav.rotations import dcm_from_rotvec, rotvec_from_dcm, whole_angle
from alignenv.scenario.config import ScenarioConfig
from alignenv.sensors import Flexure, Imu, MasterIns, Mounting, slave_truth_samples
from alignenv.sensors.mounting import rotate_back_coefficients, rotate_back_pair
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
        self._prev_nz = 1.0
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
        self._prev_nz = float(tb.load_factor[0])
        self.flex_angle = np.zeros(3)
        w_s, f_s = self._slave_samples(tb, np.array([self._prev_nz]), first=True)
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
        """Slave truth per row.  With flexure, the flexure rate of row j is the forward
        difference ``(theta_{j+1} - theta_j) / dt`` -- the rate JSBSim's rectangular step
        convention (and so :class:`IncrementIntegrator`) applies from row j to j+1 -- so the
        integrated slave rate matches the applied flexure rotation exactly.  The last row's
        rate is provisional (backward difference) and is corrected in the increment
        integrator when the next batch brings theta_{j+1}."""
        if self._rigid:
            return slave_truth_samples(tb.omega_ib_b, tb.omegadot_ib_b, tb.f_b,
                                       self.mounting.C_ms_true, self.mounting.lever_arm_m)
        nz_all = nz if first else np.concatenate([[self._prev_nz], nz])
        a = self.flexure.angles(nz_all)
        dt = self.dt_sim
        k = a.shape[0] - (0 if first else 1)
        if first:
            flex_a, flex_r = a, np.zeros_like(a)
        else:
            # fwd[j] = (a[j+1] - a[j]) / dt: rows prev .. K-1 (= np.diff(a, axis=0) / dt);
            # the last row's rate repeats the one before it (provisional).
            fwd = np.empty((k + 1, 3))
            np.subtract(a[1:], a[:-1], out=fwd[:k])
            fwd[:k] /= dt
            fwd[k] = fwd[k - 1]
            flex_a = a[1:]
            flex_r = fwd[1:]
        # slave_truth_samples' flexure branch, keeping the Rodrigues coefficients of the
        # last row for the correction of its provisional rate by the next batch.
        w = tb.omega_ib_b
        C = self.mounting.C_ms_true
        f_r = lever_arm_specific_force(tb.f_b, w, tb.omegadot_ib_b, self.mounting.lever_arm_m)
        coef = rotate_back_coefficients(flex_a)
        if not first:
            self._correct_previous_rate(fwd[0])
        self.flex_angle = flex_a[-1].copy()
        self._last_flex = (flex_a[-1].tolist(), w[-1].tolist(),
                           tuple(float(c[-1, 0]) for c in coef))
        return rotate_back_pair(flex_a, coef, w + flex_r, f_r, C)

    def _correct_previous_rate(self, rate: Array) -> None:
        """Replace the provisional flexure rate of the previous batch's last row:
        ``C_sm exp(-[theta x]) (omega + rate)`` for that row (slave_truth_samples' arithmetic)."""
        (p0, p1, p2), (o0, o1, o2), (a, b, t2) = self._last_flex
        r0, r1, r2 = rate.tolist()
        # The one-row arithmetic of rotate_back_pair on Python floats (same operations in
        # the same order; numpy sums a row left to right); the product with C in numpy.
        v0, v1, v2 = o0 + r0, o1 + r1, o2 + r2
        pv = p0 * v0 + p1 * v1 + p2 * v2
        c0, c1, c2 = p1 * v2 - p2 * v1, p2 * v0 - p0 * v2, p0 * v1 - p1 * v0
        out = np.array([[v0 - a * c0 + b * (p0 * pv - v0 * t2),
                         v1 - a * c1 + b * (p1 * pv - v1 * t2),
                         v2 - a * c2 + b * (p2 * pv - v2 * t2)]])
        self._s_integ.set_previous_rate((out @ self.mounting.C_ms_true)[0])

    # ---------------------------------------------------------------- advance
    def advance(self, cmd: Command, n_intervals: int) -> TruthBatch:
        """Fly *n_intervals* autopilot intervals holding *cmd*; returns their truth."""
        return self.process_rows(self.flight.step(cmd, n_intervals))

    def process_rows(self, rows: Array) -> TruthBatch:
        """Run sensors and filter over raw JSBSim rows (flown or recorded)."""
        tb = TruthBatch.from_rows(rows)
        nz = tb.load_factor
        w_s, f_s = self._slave_samples(tb, nz)
        self._prev_nz = float(nz[-1])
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

