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
``info["termination_reason"]``; on the v1 path the navigation filter's reason).

Two paths, chosen by the scenario's link (:attr:`ScenarioConfig.link`):

* **v0** (``LinkConfig.ideal()``, payload ``"increments"``, the default): both IMUs'
  increments of every sample go to the vector-matching :class:`FilterBatch`; unchanged
  from before issue 16, bit for bit.
* **v1** (payload ``"navigation"``, issue 16): per call, the truth rows -> the master
  INS's indicated navigation solution at each IMU sample time (its errors integrated
  along the true attitude and specific force at the sample times,
  :meth:`MasterInsBatch.propagate`, then :meth:`MasterInsBatch.indicated_velocity` /
  ``indicated_attitude`` with them, at the master's reference point, the CG) and its body
  rate and specific force from its IMU's measured increments
  (:meth:`MasterInsBatch.body_motion`) -> the data link
  (:class:`~alignenv.sensors.link.LinkBatch`: rate, latency, time tags) -> the slave's
  strapdown navigation and its velocity / attitude matching filter
  (:class:`~alignenv.estimation.nav_filter.NavFilterBatch`), fed the slave IMU's
  measured increments of the same truth path as v0 (station, flexure, vibration,
  :class:`ImuBatch`).  The slave INS starts at reset from the master's indicated
  solution at t = 0.  The errors are the slave INS's (module docs of the properties;
  docs/envs.md): case frame ``e_s = rotvec(C_ns_hat^T C_ns_true)`` with ``C_ns_true =
  C_nm_true C_ms_true_now``, the instrument frame ``C_ns exp([phi(E_a) x])``.  The Lipton
  reference is fed the truth's master specific force and rate, averaged over each
  autopilot interval, with the base-motion angle beta of eq. 2.4-99
  (:func:`lipton_beta_ms`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import require
from alignenv.estimation.filter import (
    FRAMES,
    FilterBatch,
    rotation_sigma,
    rotation_sigma_axes,
)
from alignenv.estimation.lipton_reference import LiptonReferenceBatch
from alignenv.nav.kinematics import IncrementIntegrator, _interval_sums, paired_increments
from alignenv.nav.rotations import (
    dcm_from_rotvec_batch,
    instrument_rotation,
    rotvec_from_dcm_batch,
    whole_angle,
)
from alignenv.scenario.config import ScenarioConfig
from alignenv.sensors.flexure import FlexureBatch, VibrationBatch
from alignenv.sensors.imu import ImuBatch
from alignenv.sensors.link import LinkBatch
from alignenv.sensors.master import MasterInsBatch
from alignenv.sensors.mounting import MountingBatch
from alignenv.sensors.station import SlaveStation
from alignenv.sim.aircraft import InitialConditions
from alignenv.sim.autopilot import CommandBatch
from alignenv.sim.flight import FlightBatch
from alignenv.sim.truth import TruthBatch

Array = NDArray[np.float64]


def _generator(seed: np.random.SeedSequence) -> np.random.Generator:
    """``numpy.random.default_rng(seed)`` (which is ``Generator(PCG64(seed))``) without
    its argument dispatch."""
    return np.random.Generator(np.random.PCG64(seed))


def _streams(rng: np.random.Generator, n: int = 6) -> list[np.random.Generator]:
    """The six independent child streams of an episode, from four words drawn from *rng*:
    mounting, slave IMU, master INS, flexure, aircraft, structural vibration; ``n=7``
    adds the v1 data link's (a SeedSequence's first six children do not depend on how
    many are spawned, so v0's six streams are the same).

    The words go into the SeedSequence as a uint32 array: the same entropy words as the
    list of Python ints ``rng.integers(0, 2**32, size=4).tolist()`` (each is below 2**32,
    one word), so the same pool and the same streams, without numpy's per-int coercion
    in the SeedSequence and again in each spawned child (about 15 us per reset).
    """
    ss = np.random.SeedSequence(rng.integers(0, 2**32, size=4).astype(np.uint32))
    return [_generator(s) for s in ss.spawn(n)]


#: Index of the data link's child stream (v1 only).
LINK_STREAM = 6
#: The representative angular rate of the latency term of :func:`lipton_beta_ms` when
#: the navigation filter has no latency state [rad/s] (about the rms rate of a 20 deg,
#: 0.5 Hz wing rock, 0.78 rad/s, rounded down: assumed).
LATENCY_BETA_RATE = 0.5


def lipton_beta_ms(config: ScenarioConfig) -> float:
    """``E beta^2`` of the v1 scenario's residual base-motion angle per match vector
    [rad^2] (Lipton eq. 2.4-99, ``E gamma^2 = E alpha^2 + E beta^2``; §2.4.4 leaves beta
    to the scheme): the angle between what the master's and the slave's instruments see
    that the vector match does not compensate.

    * dynamic flexure and vibration (truth): a rotation theta of covariance
      ``diag(sigma^2)`` moves a vector of isotropically distributed direction u by
      ``|theta x u|``, of mean square ``(2/3) sum_i sigma_i^2``, with the flexure's
      ``sigma`` and the vibration modes' ``angular_rms`` (the quasi-static droop follows
      the load factor: left out, as a flight-dependent bias the filter states carry);
    * the link latency when the navigation filter has no ``"latency"`` state: a master
      vector L old is rotated by ``L |omega|``, mean square ``E L^2 omega^2`` with L
      uniform on the link's range (``E L^2 = (lo^2 + lo hi + hi^2) / 3``) and omega
      :data:`LATENCY_BETA_RATE`.

    0 for the v0 path (v0's reference is unchanged)."""
    if not config.is_v1:
        return 0.0
    var = float(np.sum(np.square(config.flexure.sigma)))
    for mode in config.vibration.modes:
        var += float(np.sum(np.square(mode.angular_rms)))
    beta = 2.0 / 3.0 * var
    states = tuple(getattr(config.nav_filter, "states", ()))
    if "latency" not in states:
        lo, hi = config.link.latency_range_s
        beta += (lo * lo + lo * hi + hi * hi) / 3.0 * LATENCY_BETA_RATE ** 2
    return beta



class AlignmentBatch:
    """N alignments of one scenario: flights, sensors, filters and Lipton references.

    Parameters
    ----------
    config:
        The scenario of every slot.
    n:
        Number of slots.
    reference:
        Track the Lipton reference in every slot: True (a :class:`LiptonReferenceBatch`
        with the scenario's master and slave models and the filter's prior), False (none)
        or a :class:`LiptonReferenceBatch` of *n* slots built with other options.

    Layers (each batched over the N slots): :class:`~alignenv.sim.flight.FlightBatch`
    (one JSBSim aircraft per slot, one batched autopilot), :class:`MountingBatch`,
    :class:`FlexureBatch` and :class:`SlaveStation` (the slave truth),
    :class:`IncrementIntegrator` (both IMUs' ideal increments in one stacked pass),
    :class:`MasterInsBatch` and :class:`ImuBatch` (the instruments' errors),
    :class:`FilterBatch` and :class:`LiptonReferenceBatch`.  The only per-slot Python
    loops are the RNG draws at reset and the per-aircraft JSBSim calls.

    Attributes (N leading)
    ----------------------
    ``truth`` the truth of the last advance (a :class:`TruthBatch`, fields (N, K, ...);
    a slot reset since holds its first row, repeated); ``last_rows`` (N, N_RAW) each
    slot's last raw JSBSim row; ``failed`` per slot None or the reason; ``time`` (N,)
    [s]; ``updates`` the filter's :class:`~alignenv.estimation.filter.BatchUpdate` list of
    the last call; ``recorders`` per slot None or a hook (``start()`` at the slot's
    reset, ``add(truth, master, slave)`` per call with the slot's truth (K rows) and its
    master's and slave's increments ``(dtheta, dv, dtheta_true, dv_true)`` (K/m, 3): what
    :class:`~alignenv.evaluation.export.IncrementRecorder` records through
    :attr:`AlignmentRun.recorder`); and the properties ``misalignment_error`` (N,),
    ``misalignment_error_axes`` (N, 3), ``misalignment_estimate`` (N, 3), ``sigma`` (N,),
    ``sigma_axes`` (N, 3), ``total_misalignment`` (N,), ``initial_error`` (N,),
    ``C_ms_true_now`` (N, 3, 3), ``flex_angle`` (N, 3), ``lipton`` (N,).

    The error in two frames (``frame`` one of :data:`~alignenv.estimation.filter.FRAMES`):
    ``"case"`` the slave's case (the mounting ``C_ms``: the ``misalignment_error*``
    properties above) and ``"instrument"`` the slave's instrument frame, the
    accelerometer triad's axes the slave INS navigates with, ``C_mi = C_ms exp([phi(E_a)
    x])`` (:func:`~alignenv.nav.rotations.instrument_rotation` of the accelerometer
    triad's error matrix ``slave_imu.error_matrix[1]``).  :meth:`error_dcm`,
    :meth:`error_axes`, :meth:`error` (the truth against the filter's
    :meth:`~alignenv.estimation.filter.FilterBatch.frame_estimate`), :meth:`covariance`,
    :meth:`sigma_of`, :meth:`sigma_axes_of` (the filter's); the gyro triad relative to the
    instrument frame: :attr:`true_gyro_frame` ``phi(E_g) - phi(E_a)``,
    :attr:`gyro_frame_error_axes`, :attr:`gyro_frame_error`, :attr:`gyro_frame_sigma`.
    Without cross-coupling states in the filter its instrument-frame estimate and
    covariance are the case frame's, so the instrument-frame error is the case error
    plus the truth's ``phi(E_a)`` (to first order).
    """

    def __init__(self, config: ScenarioConfig, n: int,
                 reference: bool | LiptonReferenceBatch = True) -> None:
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n={n!r} is invalid; allowed: an integer >= 1")
        self.config = cfg = config
        self.n = n = int(n)
        self.flight = FlightBatch(cfg.aircraft, cfg.autopilot, n)
        self.substeps = self.flight.substeps
        self.dt = dt = self.flight.dt
        self.imu_sub = imu_sub = int(round(cfg.aircraft.sim_rate_hz / cfg.imu_rate_hz))
        self.mounting = MountingBatch(cfg.mounting, n)
        self.flexure = FlexureBatch(cfg.flexure, n, dt)
        self.vibration = VibrationBatch(cfg.vibration, n, dt)
        self.station = SlaveStation(self.mounting, self.flexure, dt, self.vibration)
        self.master = MasterInsBatch(cfg.master, n)
        self.slave_imu = ImuBatch(cfg.slave, n, cfg.imu_rate_hz)
        self._m_integ = IncrementIntegrator(dt, imu_sub, n)
        self._s_integ = IncrementIntegrator(dt, imu_sub, n)
        #: The v1 path (a navigation link) or v0's (raw increments).
        self.v1 = cfg.is_v1
        C_ms_nom = np.asarray(cfg.mounting.C_ms_nominal, dtype=float)
        if self.v1:
            from alignenv.estimation.nav_filter import NavFilterBatch

            self.link: LinkBatch | None = LinkBatch(cfg.link, n, cfg.imu_rate_hz)
            #: The v1 estimator (also :attr:`filter`, the scenario's estimator).
            self.nav: Any = NavFilterBatch(cfg.nav_filter, C_ms_nom, n,
                                           np.asarray(cfg.mounting.lever_arm_m, dtype=float))
            self.filter: Any = self.nav
            #: The information bound (``config.information_bound``): a second filter in
            #: covariance-only mode on the slave's *true* increments, or None.
            self.bound: Any = (NavFilterBatch(cfg.bound_filter(), C_ms_nom, n, np.asarray(
                cfg.mounting.lever_arm_m, dtype=float)) if cfg.information_bound else None)
            self._C_sm_nominal = C_ms_nom.T
            self.full_rows = True  # the master's solution at every sample
            # per-slot sample clock of the link and the filter: advances in every call
            # (failed slots too, whose rows repeat: the link's samples stay contiguous)
            self._clock = np.zeros(n)
        else:
            self.link = None
            self.nav = None
            self.bound = None
            self.filter = FilterBatch(cfg.filter, C_ms_nom, n)
            self.full_rows = False
        if isinstance(reference, LiptonReferenceBatch):
            if reference.n != n:
                raise ValueError(f"reference has {reference.n} slots; expected {n}")
            self.reference: LiptonReferenceBatch | None = reference
        elif reference and self.v1:
            self.reference = LiptonReferenceBatch(
                cfg.master.imu, cfg.slave, n, prior_sigma=cfg.mounting.misalignment_sigma,
                beta_ms=lipton_beta_ms(cfg), C_ms_nominal=C_ms_nom)
        elif reference:
            self.reference = LiptonReferenceBatch(
                cfg.master.imu, cfg.slave, n, prior_sigma=cfg.filter.prior_misalignment_sigma)
        else:
            self.reference = None
        self.last_rows = self.flight.last.copy()
        self._set_truth(self.last_rows[:, None, :])
        self.time = np.zeros(n)
        self.updates: list[Any] = []
        self.recorders: list[Any] = [None] * n

    @property
    def failed(self) -> list[str | None]:
        """Per slot None or why it failed: the flight's ``SimulationDiverged`` reason, or
        ``"filter_" +`` the filter's ``FilterDiverged`` reason."""
        return [f if f is not None else (None if g is None else f"filter_{g}")
                for f, g in zip(self.flight.failed, self.filter.failed, strict=True)]

    @property
    def latency(self) -> Array:
        """The link's true transport latency per slot (N,) [s] (zeros on the v0 path)."""
        return np.zeros(self.n) if self.link is None else self.link.latency.copy()

    @property
    def latency_estimate(self) -> Array:
        """The navigation filter's latency estimate per slot (N,) [s] (zeros on the v0
        path)."""
        return np.zeros(self.n) if self.nav is None else np.asarray(
            self.nav.latency, dtype=float).reshape(self.n).copy()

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
        streams = [self._streams(rng) for rng in rngs]  # per-slot draws
        rows = self.flight.reset(idx, [s[4] for s in streams], ics)
        self._start(idx, streams, rows, misalignments)
        return rows.copy()

    def reset_sensors(self, slots: Sequence[int], rngs: Sequence[np.random.Generator],
                      first_rows: Array, misalignments: Sequence[Array | None]) -> None:
        """New sensor errors, mountings and filters in *slots* for *recorded* flights
        starting at ``first_rows[j]`` (raw JSBSim rows (len(slots), N_RAW)); feed their
        rows with :meth:`process_rows`.  ``rngs[j]`` is consumed as by :meth:`reset`
        (the aircraft's stream is drawn and left unused), so a slot's sensors are those
        of a flown episode of the same Generator.  Monte Carlo studies fly once and
        replay the truth for every seed: the flight does not depend on the sensors."""
        idx = np.asarray([int(i) for i in slots], dtype=np.intp)
        rows = np.asarray(first_rows, dtype=float).reshape(idx.size, -1)
        if not (len(rngs) == len(misalignments) == idx.size):
            raise ValueError("reset_sensors: slots, rngs, first_rows and misalignments must "
                             "have one entry per slot")
        self._start(idx, [self._streams(rng) for rng in rngs], rows, misalignments)

    def _streams(self, rng: np.random.Generator) -> list[np.random.Generator]:
        """A slot's child streams: v0's six, plus the link's on the v1 path."""
        return _streams(rng, 7 if self.v1 else 6)

    def _start(self, idx: NDArray[np.intp], streams: list[list[np.random.Generator]],
               rows: Array, misalignments: Sequence[Array | None]) -> None:
        """Draw the sensors of slots *idx* from their streams and start them (and the
        filters and references) at their first raw rows (len(idx), N_RAW)."""
        self.mounting.reset(idx, [s[0] for s in streams], misalignments)
        self.slave_imu.reset(idx, [s[1] for s in streams])
        self.master.reset(idx, [s[2] for s in streams])
        self.flexure.reset(idx, [s[3] for s in streams])
        self.vibration.reset(idx, [s[5] for s in streams])  # draws nothing when off
        tb = TruthBatch.from_rows(rows[:, None, :])
        w_s, f_s = self.station.reset(idx, tb, tb.load_factor, exact_lever=self.v1)
        self._m_integ.reset(idx, tb.omega_ib_b[:, 0], tb.f_b[:, 0])
        self._s_integ.reset(idx, w_s, f_s)
        if self.v1:
            self._start_v1(idx, streams, tb)
        else:
            self.filter.reset(idx)
        if self.reference is not None:
            self.reference.reset(idx)
        self.time[idx] = 0.0
        self.last_rows[idx] = rows
        if idx.size == self.n and np.array_equal(np.sort(idx), np.arange(self.n)):
            self._set_truth(rows[:, None, :])
        else:
            held = self._truth_rows.copy()
            held[idx] = rows[:, None, :]
            self._set_truth(held)
        for i in idx.tolist():
            if self.recorders[i] is not None:
                self.recorders[i].start()

    def _start_v1(self, idx: NDArray[np.intp], streams: list[list[np.random.Generator]],
                  tb: TruthBatch) -> None:
        """v1: the links' latencies and jitter from their own child streams (after v0's
        draws), and the slave INS initialised from the master's indicated solution at
        t = 0 (its error model's errors at t = 0, no white noise: deterministic, so the
        other slots' noise streams are untouched)."""
        assert self.link is not None and self.nav is not None
        self.link.reset(idx.tolist(), [s[LINK_STREAM] for s in streams])
        self._clock[idx] = 0.0
        # the master's error dynamics start from the reset's true attitude and NED
        # specific force (the trimmed flight's: (0, 0, -g) in level flight); no draws
        C_nm = tb.C_nb[:, 0]
        self.master.set_start(idx, C_nm, np.einsum("kij,kj->ki", C_nm, tb.f_b[:, 0]))
        psi = self.master.psi_m[idx]  # = psi_m0; C_true = exp([psi x]) C_ind
        dv = self.master.dv_m[idx]  # = dv_m0; v_ind - v_true
        C_nm0 = dcm_from_rotvec_batch(-psi) @ C_nm
        v_m0 = tb.v_n[:, 0] + dv
        lat, lon, h = self._indicated_position(tb.lat[:, 0], tb.lon[:, 0], tb.alt[:, 0], idx)
        self.nav.reset(idx, C_nm0, v_m0, lat, lon, h)
        if self.bound is not None:
            self.bound.reset(idx, C_nm0, v_m0, lat, lon, h)

    def _indicated_position(self, lat: Array, lon: Array, h: Array,
                            idx: NDArray[np.intp]) -> tuple[Array, Array, Array]:
        """The master's indicated geodetic position of slots *idx* from their true one
        (each (len(idx),)): the master's constant offset (computed for every slot, rows
        *idx* taken)."""
        full = [np.zeros(self.n) for _ in range(3)]
        for a, v in zip(full, (lat, lon, h), strict=True):
            a[idx] = v
        out = self.master.indicated_position(*full)
        return out[0][idx], out[1][idx], out[2][idx]

    def _set_truth(self, rows: Array) -> None:
        self.truth = TruthBatch.from_rows(rows)
        self._truth_rows = self.truth.__dict__["_rows"]  # the batch's own copy

    # ---------------------------------------------------------------- advance
    def advance(self, cmd: CommandBatch, n_intervals: int) -> TruthBatch:
        """Fly *n_intervals* autopilot intervals holding the per-slot commands *cmd*
        (failed slots are not flown: their rows repeat their last good row) and process
        the rows; returns :attr:`truth` (N, n_intervals * substeps, ...)."""
        self.flight.full_rows = self._full_rows()
        return self.process_rows(self.flight.step(cmd, n_intervals))

    def advance_controls(self, controls: Array, n_steps: int) -> TruthBatch:
        """Hold absolute controls (N, 4) (aileron, elevator, rudder, throttle) for
        *n_steps* simulation steps (stick mode; trim offsets are the caller's business,
        see :meth:`trim_controls`) and process the rows."""
        self.flight.full_rows = self._full_rows()
        return self.process_rows(self.flight.step_controls(controls, n_steps))

    def _full_rows(self) -> bool:
        """Every step's full truth for a recorder and on the v1 path (the master's
        navigation solution at every sample); else the flight reads attitude, velocity
        and position at the rate that uses them (see :class:`FlightBatch`)."""
        return self.full_rows or any(r is not None for r in self.recorders)

    def process_rows(self, rows: Array) -> TruthBatch:
        """Run the slave station, both IMUs, the filters and the references over raw
        rows (N, K, N_RAW) (flown or recorded); returns :attr:`truth`."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 3 or rows.shape[0] != self.n:
            raise ValueError(f"rows has shape {rows.shape}; expected ({self.n}, K, N_RAW)")
        live = np.array([f is None for f in self.failed])
        if self.v1:
            return self._process_v1(rows, live)
        tb = TruthBatch.from_rows(rows)
        w_s, f_s = self.station.samples(tb, tb.load_factor)
        self.station.correct(self._s_integ)
        (dth_mt, dv_mt), (dth_st, dv_st) = paired_increments(
            self._m_integ, self._s_integ, tb.omega_ib_b, tb.f_b, w_s, f_s)
        dth_m, dv_m = self.master.measure(dth_mt, dv_mt)
        dth_s, dv_s = self.slave_imu.measure(dth_st, dv_st)
        for i, rec in enumerate(self.recorders):
            if rec is not None:
                rec.add(tb.slot(i), (dth_m[i], dv_m[i], dth_mt[i], dv_mt[i]),
                        (dth_s[i], dv_s[i], dth_st[i], dv_st[i]))
        self.updates = self.filter.add_samples(dth_m, dv_m, dth_s, dv_s)
        if self.reference is not None:
            for u in self.updates:
                self.reference.update(u.slots, u.f_m, u.omega_m)
        self.truth, self._truth_rows = tb, tb.__dict__["_rows"]
        self.last_rows = rows[:, -1].copy()
        self.time[live] += rows.shape[1] * self.dt
        return tb

    def _process_v1(self, rows: Array, live: NDArray[np.bool_]) -> TruthBatch:
        """The v1 path of :meth:`process_rows` (module docstring)."""
        assert self.link is not None
        tb = TruthBatch.from_rows(rows)
        k = rows.shape[1]
        m = self.imu_sub
        if k % m:
            raise ValueError(f"the number of steps ({k}) must be a multiple of the IMU "
                             f"interval ({m} simulation steps)")
        # the slave: the truth path of v0 (station, flexure, vibration, IMU errors), with
        # the lever arm's velocity increments exact for JSBSim's rectangular rate steps
        # (SlaveStation._lever_increments; the filter's default rate_lag_samples fits them)
        w_s, f_s = self.station.samples(tb, tb.load_factor, exact_lever=True)
        self.station.correct(self._s_integ)
        # both IMUs' ideal increments; the master's measured ones give its body motion
        (dth_mt, dv_mt), (dth_st, dv_st) = paired_increments(
            self._m_integ, self._s_integ, tb.omega_ib_b, tb.f_b, w_s, f_s)
        dth_m, dv_m = self.master.measure(dth_mt, dv_mt)
        assert self.station.lever_dv is not None
        dv_st = dv_st + _interval_sums(self.station.lever_dv, m)
        dth_s, dv_s = self.slave_imu.measure(dth_st, dv_st)
        for i, rec in enumerate(self.recorders):
            if rec is not None:
                rec.add(tb.slot(i), (dth_m[i], dv_m[i], dth_mt[i], dv_mt[i]),
                        (dth_s[i], dv_s[i], dth_st[i], dv_st[i]))
        # the master's indicated solution at each IMU sample's end time t = (j + 1) / rate
        j = np.arange(m - 1, k, m)
        t = self._clock[:, None] + (np.arange(j.size) + 1.0) / self.config.imu_rate_hz
        # (the master's errors integrated along the truth at these times, master = body
        # axes at the CG: f_n = C_nm f_b)
        C_nm, v_n = tb.C_nb[:, j], tb.v_n[:, j]
        f_n = np.einsum("nkij,nkj->nki", C_nm, tb.f_b[:, j])
        psi, dv = self.master.propagate(t, C_nm, f_n)
        C_ind = self.master.indicated_attitude(C_nm, psi)
        v_ind = self.master.indicated_velocity(v_n, dv)
        rate, f_m = self.master.body_motion(dth_m, dv_m)
        lat, lon, h = tb.lat[:, j], tb.lon[:, j], tb.alt[:, j]
        ind = self.master.indicated_position(lat[:, -1], lon[:, -1], h[:, -1])
        pos = np.stack([lat + (ind[0] - lat[:, -1])[:, None],
                        lon + (ind[1] - lon[:, -1])[:, None],
                        h + (ind[2] - h[:, -1])[:, None]], axis=-1)
        messages = self.link.send(t[:, 0], velocity=v_ind, attitude=C_ind, position=pos,
                                  rate=rate, specific_force=f_m)
        self.updates = self.nav.step(t, dth_s, dv_s, messages)
        if self.bound is not None:
            # the bound's INS runs on the master's true increments in nominal slave axes:
            # its linearisation follows the aircraft's flight, without instrument errors
            # and without the station's vibration, whose 0.2 mrad in the INS attitude would
            # modulate H's mounting columns and take heading information from the noise
            C_sm = self._C_sm_nominal
            self.bound.step(t, dth_mt @ C_sm.T, dv_mt @ C_sm.T, messages,
                            covariance_only=True)
        self._clock += k * self.dt
        if self.reference is not None:
            self._feed_reference(tb, live)
        self.truth, self._truth_rows = tb, tb.__dict__["_rows"]
        self.last_rows = rows[:, -1].copy()
        self.time[live] += k * self.dt
        return tb

    def _feed_reference(self, tb: TruthBatch, live: NDArray[np.bool_]) -> None:
        """v1: the Lipton reference offered the truth's master-frame specific force and
        angular rate averaged over each autopilot interval (``substeps`` simulation steps;
        one mean over the call when its rows are not a whole number of intervals), for the
        live slots."""
        assert self.reference is not None
        slots = np.flatnonzero(live)
        if slots.size == 0:
            return
        f, w = tb.f_b[slots], tb.omega_ib_b[slots]
        k, m = f.shape[1], self.substeps
        c = k // m if k % m == 0 else 1
        f = f.reshape(slots.size, c, -1, 3).mean(axis=2)
        w = w.reshape(slots.size, c, -1, 3).mean(axis=2)
        for q in range(c):
            self.reference.update(slots, f[:, q], w[:, q])

    # -------------------------------------------------------------- per slot
    def trim_controls(self, slot: int) -> dict[str, float]:
        """The trim of slot *slot*'s aircraft (after its reset)."""
        return self.flight.trim_controls(slot)

    # --------------------------------------------------- error in two frames
    @staticmethod
    def _check_frame(frame: str) -> None:
        require(isinstance(frame, str) and frame in FRAMES, "frame", frame,
                f"one of {', '.join(map(repr, FRAMES))}")

    def true_frame(self, frame: str = "case") -> Array:
        """The true ``C_m<frame>`` per slot (N, 3, 3): the mounting ``C_ms_true``
        (``"case"``) or ``C_ms_true exp([phi(E_a) x])`` with ``phi`` the
        :func:`~alignenv.nav.rotations.instrument_rotation` of the slave accelerometer
        triad's error matrix (``"instrument"``).

        v1: the true attitude in the navigation frame, ``C_n<frame>``: ``C_ns_true =
        C_nm_true C_ms_true_now`` (the last row's attitude; flexure and vibration
        included) and ``C_ns_true exp([phi(E_a) x])``."""
        self._check_frame(frame)
        if self.v1:
            C = self.C_nm_true_now @ self.C_ms_true_now
        else:
            C = self.mounting.C_ms_true
        if frame == "case":
            return C
        return C @ dcm_from_rotvec_batch(instrument_rotation(self.slave_imu.error_matrix[1]))

    def estimated_frame(self, frame: str = "case") -> Array:
        """The filters' estimate of ``C_m<frame>`` (N, 3, 3)
        (:meth:`FilterBatch.frame_estimate`; ``"case"``: ``C_ms_est``).  v1: the slave
        INS's ``C_n<frame>`` (:meth:`NavFilterBatch.frame_attitude`; ``"case"``:
        ``C_ns_hat``)."""
        self._check_frame(frame)
        if self.v1:
            return np.asarray(self.nav.frame_attitude(frame), dtype=float)
        return self.filter.frame_estimate(frame)

    def error_dcm(self, frame: str = "case") -> Array:
        """``C_est^T C_true`` of *frame* per slot (N, 3, 3) (``"case"``: the mounting
        estimate against the true mounting, ``"instrument"``: the instrument frames').
        v1: the slave INS's attitude error in the frame's axes, ``C_ns_hat^T C_ns_true``
        (``rotvec`` of it is ``e_s = C_sn psi``)."""
        return np.swapaxes(self.estimated_frame(frame), 1, 2) @ self.true_frame(frame)

    def error_axes(self, frame: str = "case") -> Array:
        """The error rotation vectors ``e`` (``C_est^T C_true = exp([e x])``) of *frame*
        (N, 3) [rad, in the estimated *frame*'s axes]."""
        return rotvec_from_dcm_batch(self.error_dcm(frame))

    def error(self, frame: str = "case") -> Array:
        """Whole angle of the error of *frame* (N,) [rad] (Lipton eq. 2.4-15)."""
        return np.asarray(whole_angle(self.error_dcm(frame)), dtype=float)

    def covariance(self, frame: str = "case") -> Array:
        """The filters' covariance of :meth:`error_axes` of *frame* (N, 3, 3) [rad^2]
        (:meth:`FilterBatch.error_covariance`, symmetric; ``"case"``: ``P_mu``; v1:
        :meth:`NavFilterBatch.error_covariance`, ``"case"``: ``C_sn P_psi C_ns``)."""
        self._check_frame(frame)
        return self.filter.error_covariance(frame)

    def bound_covariance(self, frame: str = "case") -> Array:
        """The information bound's covariance of :meth:`error_axes` of *frame* (N, 3, 3)
        [rad^2] (``config.information_bound``; the bound filter's
        :meth:`NavFilterBatch.error_covariance`)."""
        self._check_frame(frame)
        require(self.bound is not None, "information_bound", False,
                "True in the ScenarioConfig to read the bound")
        return self.bound.error_covariance(frame)

    def sigma_of(self, frame: str = "case") -> Array:
        """Whole-angle 1-sigma ``sqrt(tr covariance(frame))`` (N,) [rad] (``"case"``: the
        filters' :attr:`sigma`)."""
        return rotation_sigma(self.covariance(frame))

    def sigma_axes_of(self, frame: str = "case") -> Array:
        """Per-axis 1-sigma of :meth:`error_axes` of *frame* (N, 3) [rad]."""
        return rotation_sigma_axes(self.covariance(frame))

    @property
    def true_gyro_frame(self) -> Array:
        """The gyro triad's instrument frame relative to the accelerometer triad's, the
        truth's ``phi(E_g) - phi(E_a)`` (N, 3) [rad]."""
        phi = instrument_rotation(self.slave_imu.error_matrix)
        return phi[0] - phi[1]

    @property
    def gyro_frame_error_axes(self) -> Array:
        """Truth minus estimate (:attr:`FilterBatch.gyro_frame_estimate`) of the gyro
        frame relative to the instrument frame (N, 3) [rad]."""
        return self.true_gyro_frame - self.filter.gyro_frame_estimate

    @property
    def gyro_frame_error(self) -> Array:
        """Norm of :attr:`gyro_frame_error_axes` (N,) [rad]."""
        return np.sqrt(np.sum(np.square(self.gyro_frame_error_axes), axis=-1))

    @property
    def gyro_frame_sigma(self) -> Array:
        """``sqrt(tr gyro_frame_covariance)`` of the filters (N,) [rad]."""
        return rotation_sigma(self.filter.gyro_frame_covariance)

    @property
    def misalignment_error(self) -> Array:
        """Whole angle of each estimate's error against its true mounting (N,) [rad]
        (Lipton eq. 2.4-15): ``error("case")``."""
        return self.error("case")

    @property
    def misalignment_error_axes(self) -> Array:
        """Error rotation vectors (slave axes) (N, 3) [rad]: ``error_axes("case")``."""
        return self.error_axes("case")

    @property
    def misalignment_estimate(self) -> Array:
        """The filters' misalignment estimates (N, 3) [rad].  v1: the navigation filter's
        ``"mounting"`` state (slave axes; zeros without it)."""
        if self.v1:
            states = tuple(getattr(self.nav.config, "states", ()))
            if "mounting" in states:
                return np.asarray(self.nav.state("mounting"), dtype=float).copy()
            return np.zeros((self.n, 3))
        return self.filter.misalignment_estimate

    @property
    def sigma(self) -> Array:
        """The filters' whole-angle 1-sigma (N,) [rad] (v1: ``sigma_of("case")``)."""
        if self.v1:
            return self.sigma_of("case")
        return self.filter.sigma

    @property
    def sigma_axes(self) -> Array:
        """The filters' per-axis 1-sigma (N, 3) [rad] (v1: ``sigma_axes_of("case")``)."""
        if self.v1:
            return self.sigma_axes_of("case")
        return self.filter.sigma_axes

    @property
    def C_nm_true_now(self) -> Array:
        """The master's true attitude ``C_nm`` of the last row per slot (N, 3, 3)."""
        return TruthBatch.from_rows(self.last_rows[:, None]).C_nb[:, 0]

    @property
    def C_ms_true_now(self) -> Array:
        """True mountings including the current flexure angle (N, 3, 3)."""
        C = self.mounting.C_ms_true
        return C if self.station.rigid else dcm_from_rotvec_batch(self.station.flex_angle) @ C

    @property
    def flex_angle(self) -> Array:
        """The flexure angles at the slaves after the last call (N, 3) [rad, master axes]."""
        return self.station.flex_angle.copy()

    @property
    def initial_error(self) -> Array:
        """Whole angle of each true misalignment (the error of the nominal mounting) (N,)
        [rad]."""
        C = self.mounting.C_ms_nominal.T @ self.mounting.C_ms_true
        return np.asarray(whole_angle(C), dtype=float)

    @property
    def total_misalignment(self) -> Array:
        """Slave attitude (master's indicated attitude x mounting estimate) against the true
        slave attitude in the navigation frame, master memory error included (N,) [rad].
        v1: the slave INS's attitude error, ``error("case")`` (the master's errors are
        in it)."""
        if self.v1:
            return self.error("case")
        C_nm = TruthBatch.from_rows(self.last_rows[:, None]).C_nb[:, 0]  # the last row's C_nb
        C_ns_est = self.master.indicated_attitude(C_nm) @ self.filter.C_ms_est
        C_ns_true = C_nm @ self.C_ms_true_now
        return np.asarray(whole_angle(np.swapaxes(C_ns_est, 1, 2) @ C_ns_true), dtype=float)

    @property
    def lipton(self) -> Array:
        """The Lipton reference's whole angle (N,) [rad] (NaN without the reference)."""
        if self.reference is None:
            return np.full(self.n, np.nan)
        return np.asarray(self.reference.whole_angle, dtype=float).copy()


__all__ = ["FRAMES", "LINK_STREAM", "AlignmentBatch", "CommandBatch", "lipton_beta_ms"]
