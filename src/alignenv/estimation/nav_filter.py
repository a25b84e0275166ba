"""The v1 estimator: a closed-loop error-state EKF on the slave's strapdown INS, aligned
by velocity and attitude matching against the master's navigation messages (issue 16).

The slave runs its own strapdown navigation (:class:`alignenv.nav.strapdown.StrapdownBatch`)
on its IMU increments, compensated with the current instrument estimates.  The filter
estimates the errors of that navigation solution and of the instrument, mounting, latency,
lever-arm and flexure models, and feeds every estimate back at once (closed loop, Groves
§14.1.1): after an update the INS is corrected, the instrument estimates are added to the
totals, and the error state is zero again.  So the state *vector* the filter propagates is
always zero between updates and only its covariance P moves; the totals live in
:attr:`NavFilterBatch.x` (biases, scale, cross, latency, lever arm, flexure), in the INS
(attitude, velocity) and in ``C_ms_est`` (mounting).

The error states, their dynamics and the measurements are
:mod:`alignenv.estimation.nav_model`'s (its module docstring has the equations).

After the Joseph update (:func:`~alignenv.estimation.kalman.update_batch`, Schmidt consider
mask) the correction is applied and P is mapped with the reset Jacobian of the rotation
errors, ``G = diag(I + [dpsi x] / 2, I - [dmu x] / 2)`` (Sola 2017, §7.2); without it the
unobservable ``psi + C dmu`` leaks into the attitude match.  ``step(..., covariance_only=
True)`` runs P only (zero residuals: the linear-covariance runs of anchors.md).

Batches: :class:`NavFilterBatch` holds N slots (leading axis N, per-slot arithmetic only);
a slot whose update goes bad numerically is marked in :attr:`NavFilterBatch.failed` and
stops; the others go on.  :class:`NavFilter` is the N = 1 view.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from alignenv.batching import SingleView
from alignenv.errors import FilterDiverged, require
from alignenv.estimation.kalman import symmetrize, update_batch
from alignenv.estimation.nav_model import (
    _ACC,
    _ADDITIVE,
    _EYE3,
    _MOTION_FIELDS,
    FRAMES,
    MASTER_MOTION,
    NAV_MEASUREMENTS,
    NAV_STATE_BLOCKS,
    NavFilterConfig,
    VelocityContext,
    _cross_rows,
    _lever,
    _matvec,
    _moving_rows,
    _propagate_rows,
    attitude_residual,
    attitude_rows,
    discretize,
    discretize_rows,
    initial_covariance,
    integrated_dynamics,
    master_rate_n,
    measurement_noise,
    process_noise_density,
    propagate_covariance,
    state_blocks,
    velocity_residual,
    velocity_rows,
    vibration_variance,
)
from alignenv.nav import earth
from alignenv.nav.rotations import (
    CROSS_COUPLING_INDEX,
    dcm_from_rotvec_batch,
    rotvec_from_dcm_batch,
    skew_batch,
    slerp_dcm_batch,
)
from alignenv.nav.strapdown import StrapdownBatch
from alignenv.units import G0

Array = NDArray[np.float64]

__all__ = ["NAV_STATE_BLOCKS", "NAV_MEASUREMENTS", "FRAMES", "NavFilterConfig",
           "NavFilterBatch", "NavFilter", "NavUpdate", "state_blocks", "initial_covariance",
           "process_noise_density", "integrated_dynamics", "discretize", "discretize_rows",
           "propagate_covariance",
           "velocity_residual", "velocity_rows", "attitude_residual", "attitude_rows",
           "master_rate_n", "MASTER_MOTION", "measurement_noise", "vibration_variance",
           "VelocityContext"]


def _phi_rows(block: slice | None, n: int) -> Array:
    """``d phi(E) / d x`` (3, n) of a triad's instrument-frame rotation
    ``phi = (E_yz, -E_xz, E_xy)`` from its cross block (filter.py's ``_phi_rows``)."""
    J = np.zeros((3, n))
    if block is not None:
        k = block.start
        J[0, k + 3], J[1, k + 1], J[2, k + 0] = 1.0, -1.0, 1.0
    return J


def _error_matrix(x: Array, blocks: dict[str, slice], kind: str) -> Array:
    """``E_hat`` (N, 3, 3) of a triad from the totals *x* (N, n): diag(scale) + offdiag(cross)."""
    N = x.shape[0]
    E = np.zeros((N, 3, 3))
    if f"{kind}_scale" in blocks:
        s = x[:, blocks[f"{kind}_scale"]]
        E[:, [0, 1, 2], [0, 1, 2]] = s
    if f"{kind}_cross" in blocks:
        c = x[:, blocks[f"{kind}_cross"]]
        for k, (i, j) in enumerate(CROSS_COUPLING_INDEX):
            E[:, i, j] = c[:, k]
    return E


# ----------------------------------------------------------------------------- batch
@dataclass
class NavUpdate:
    """One message update of a :class:`NavFilterBatch`: the slots that applied a message
    after the same IMU sample (and did not fail in it), aligned with *slots*."""

    slots: NDArray[np.intp]  # (S,)
    time: Array  # (S,) the sample time the update was applied at [s]
    time_tag: Array  # (S,) the messages' time tags [s]
    z: Array  # (S, m) the residuals
    H: Array  # (S, m, n)
    R: Array  # (S, m) diagonal
    S: Array  # (S, m, m) innovation covariance
    nis: Array  # (S,)
    dx: Array  # (S, n) the applied correction


class NavFilterBatch:
    """N closed-loop v1 filters (slots); see the module docstring.

    Parameters
    ----------
    config: the filter's assumptions (:class:`NavFilterConfig`; None = the defaults).
    C_ms_nominal: (3, 3) nominal mounting (slave to master axes).
    n: number of slots.
    lever_arm_m: (3,) nominal lever arm from the master to the slave, master axes [m].

    Per-slot state (leading axis N): the INS (:attr:`ins`, a :class:`StrapdownBatch`),
    ``C_ms_est`` (N, 3, 3), totals ``x`` (N, n), ``P`` (N, n, n), ``time`` (N,) the slot's
    clock (the last sample's end time).
    """

    def __init__(self, config: NavFilterConfig | None, C_ms_nominal: Array, n: int = 1,
                 lever_arm_m: Array | Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.config = cfg = config or NavFilterConfig()
        require(isinstance(cfg, NavFilterConfig), "config", cfg, "a NavFilterConfig")
        require(isinstance(n, (int, np.integer)) and n >= 1, "n", n, "an integer >= 1")
        C = np.asarray(C_ms_nominal, dtype=float)
        require(C.shape == (3, 3) and np.allclose(C @ C.T, _EYE3, atol=1e-9), "C_ms_nominal",
                C.shape, "a (3, 3) rotation matrix")
        r = np.asarray(lever_arm_m, dtype=float).reshape(-1)
        require(r.shape == (3,) and bool(np.all(np.isfinite(r))), "lever_arm_m", lever_arm_m,
                "3 finite values [m, master axes]")
        self.n = self.n_slots = N = int(n)
        self.C_ms_nominal = C
        self.lever_arm_nominal = r
        self.blocks, self.n_states, mask = state_blocks(cfg)
        self.consider_mask: NDArray[np.bool_] | None = mask if mask.any() else None
        self.dt = 1.0 / cfg.imu_rate_hz
        self._m_prop = max(1, int(math.floor(cfg.max_propagation_s / self.dt + 1e-9)))
        self.ins = StrapdownBatch(N, self.dt, cfg.coning)
        ns = self.n_states
        self.x = np.zeros((N, ns))
        self.P = np.tile(np.eye(ns), (N, 1, 1))
        self.C_ms_est = np.tile(C, (N, 1, 1))
        self.time = np.zeros(N)
        self.n_updates = np.zeros(N, dtype=np.int64)
        self._failed = np.full(N, "not_reset", dtype=object)
        # the accumulated integrals of F since the last propagation, and their samples
        self._acc = {k: np.zeros((N, 3, 6) if k in ("Cwx", "Cfx") else (N, 3, 3)) for k in _ACC}
        self._acc_m = np.zeros(N, dtype=np.intp)
        # INS history (oldest first): end times, attitude, velocity, compensated rate
        self._B = int(math.ceil(cfg.history_s / self.dt)) + 2
        B = self._B
        self._h_t = np.full((N, B), -1e9)
        self._h_C = np.tile(np.eye(3), (N, B, 1, 1))
        self._h_v = np.zeros((N, B, 3))
        self._h_w = np.zeros((N, B, 3))
        # messages that arrived but whose time tag is not reached yet
        self._pend_tag = np.zeros((N, 0))
        self._pend_val: dict[str, Array] = {}
        self._pend_n = np.zeros(N, dtype=np.intp)
        self._cov_only = False
        self._motion_known = True
        # the last applied message's master rate and time tag per slot (the master's
        # angular acceleration, master_motion "message"; NaN tag: none since the reset)
        self._msg_rate = np.zeros((N, 3))
        self._msg_tag = np.full(N, np.nan)
        #: whether the velocity residual needs the rate at the validity time (a lever arm)
        self._needs_rate = "velocity" in cfg.measurements and (
            bool(np.any(r != 0.0)) or "lever_arm" in self.blocks)

    # ------------------------------------------------------------------ reset
    def reset(self, slots: Sequence[int] | NDArray[np.intp], C_nm0: Array, v_m0: Array,
              lat: Array, lon: Array, h: Array, omega_m0: Array | None = None,
              rate_n0: Array | None = None, accel_n0: Array | None = None) -> None:
        """Start *slots* (k,) from the master's first message: ``C_ns_hat = C_nm0
        C_ms_nominal``, ``v_hat = v_m0 + C_nm0 (omega_m0 x r)`` (*omega_m0* (k, 3) the
        master's body rate, master axes, default zero), position (lat, lon, h) (k,), the
        prior P0 of :func:`initial_covariance`, the slot's clock at 0.

        Without *rate_n0* / *accel_n0* the message is taken as valid at the reset instant.
        With them -- the master's NED rate ``w_n`` [rad/s] and acceleration ``a_n``
        [m/s^2] (k, 3) at the message (from the message stream, or the slave's first gyro
        sample for the rate) -- the message is the first *arrived* one, ``L =
        nominal_latency_s + dL`` old: the master has moved on by ``exp([w_n L x])`` and
        ``a_n L`` since.  Then (1) the INS is carried forward by the nominal latency, the
        closed-loop correction with ``psi = w_n L_nom``, ``dv = -a_n L_nom``, and P0's
        attitude rows are rotated with it (``R = exp([w_n L_nom x])``: the mounting
        correlation becomes ``C_ns' P_mu`` of the carried INS); (2) P0 gets the part of the
        initial error the latency state explains, ``psi0 += w_n dL``, ``dv0 += -a_n dL``
        (``P += J s_L^2 J^T`` and the cross terms with ``dL``).  (studies/latency.py,
        docs/v1_validation.md "Latency": without it the first-arrived reset biases the
        latency estimate.)"""
        idx = np.asarray(slots, dtype=np.intp).reshape(-1)
        k = idx.size
        C_nm0 = np.asarray(C_nm0, dtype=float).reshape(k, 3, 3)
        v_m0 = np.asarray(v_m0, dtype=float).reshape(k, 3)
        w0 = np.zeros((k, 3)) if omega_m0 is None else np.asarray(omega_m0, float).reshape(k, 3)
        C_ns0 = C_nm0 @ self.C_ms_nominal
        v0 = v_m0 + _matvec(C_nm0, np.cross(w0, self.lever_arm_nominal))
        self.ins.reset(idx, C_ns0, v0, lat, lon, h)
        self.C_ms_est[idx] = self.C_ms_nominal
        self.x[idx] = 0.0
        self.P[idx] = initial_covariance(self.config, self.blocks, self.n_states, C_ns0)
        self.time[idx] = 0.0
        self.n_updates[idx] = 0
        self._failed[idx] = None
        for a in self._acc.values():
            a[idx] = 0.0
        self._acc_m[idx] = 0
        self._h_t[idx] = -1e9
        self._h_t[idx, -1] = 0.0
        self._h_C[idx] = C_ns0[:, None]
        self._h_v[idx] = v0[:, None]
        self._h_w[idx] = _matvec(np.swapaxes(self.C_ms_nominal, 0, 1)[None], w0)[:, None]
        self._pend_n[idx] = 0
        self._msg_tag[idx] = np.nan
        if rate_n0 is not None or accel_n0 is not None:
            self._reset_from_arrived(
                idx, np.zeros((k, 3)) if rate_n0 is None else np.asarray(
                    rate_n0, float).reshape(k, 3),
                np.zeros((k, 3)) if accel_n0 is None else np.asarray(
                    accel_n0, float).reshape(k, 3))

    def _reset_from_arrived(self, idx: NDArray[np.intp], w_n: Array, a_n: Array) -> None:
        """:meth:`reset`'s compensation of a first-arrived message (its docstring)."""
        b, L0 = self.blocks, self.config.nominal_latency_s
        dx = np.zeros((idx.size, self.n_states))
        dx[:, b["attitude"]] = w_n * L0
        dx[:, b["velocity"]] = -a_n * L0
        self._correct(idx, dx)
        # psi' = rotvec(exp([w L x]) exp([u x]) exp(-[w L0 x])) = R u + w dL + O(dL |u|),
        # u = C_ns0 dmu0 + ...: P0's psi rows become R P[psi, .] (R = exp([w L0 x]))
        R = dcm_from_rotvec_batch(w_n * L0)
        pa = b["attitude"]
        P = self.P[idx]
        P[:, pa, :] = R @ P[:, pa, :]
        P[:, :, pa] = P[:, :, pa] @ np.swapaxes(R, 1, 2)
        if "latency" in b:
            # x = x_other0 + Jn dL: P += s_L^2 (Jn Jn^T + Jn e_L^T + e_L Jn^T)
            iL = b["latency"].start
            Jn = np.zeros((idx.size, self.n_states))
            Jn[:, pa] = w_n
            Jn[:, b["velocity"]] = -a_n
            eL = np.zeros(self.n_states)
            eL[iL] = 1.0
            sL2 = P[:, iL, iL].copy()
            add = Jn[:, :, None] * Jn[:, None, :] + Jn[:, :, None] * eL[None, None, :] \
                + eL[None, :, None] * Jn[:, None, :]
            P = P + sL2[:, None, None] * add
        self.P[idx] = symmetrize(P)

    # -------------------------------------------------------------- accessors
    @property
    def failed(self) -> list[str | None]:
        """Per slot None, or the reason it stopped (``"not_reset"`` before its reset)."""
        return self._failed.tolist()

    @property
    def attitude(self) -> Array:
        """``C_ns_hat`` (N, 3, 3), the slave INS's attitude."""
        return self.ins.C_nb.copy()

    @property
    def velocity(self) -> Array:
        """``v_hat`` (N, 3), the slave INS's NED velocity [m/s]."""
        return self.ins.v_n.copy()

    @property
    def latency(self) -> Array:
        """The latency estimate ``nominal_latency_s + L_hat`` (N,) [s]."""
        L = self.x[:, self.blocks["latency"]][:, 0] if "latency" in self.blocks else 0.0
        return self.config.nominal_latency_s + L * np.ones(self.n)

    @property
    def lever_arm(self) -> Array:
        """The lever-arm estimate (N, 3) [m, master axes]."""
        r = np.tile(self.lever_arm_nominal, (self.n, 1))
        return r + self.x[:, self.blocks["lever_arm"]] if "lever_arm" in self.blocks else r

    @property
    def mounting_estimate(self) -> Array:
        """The rotation vector (N, 3) from the nominal mounting to ``C_ms_est`` (slave axes)."""
        return rotvec_from_dcm_batch(self.C_ms_nominal.T[None] @ self.C_ms_est)

    def state(self, block: str) -> Array:
        """The estimate (N, size) of a block: the totals (zero for attitude and velocity,
        whose estimates are in the INS; the mounting's rotation vector from the nominal)."""
        require(block in self.blocks, "block", block, f"one of {tuple(self.blocks)}")
        if block == "mounting":
            return self.mounting_estimate
        return self.x[:, self.blocks[block]].copy()

    def frame_jacobian(self, frame: str) -> Array:
        """``de / dx`` (N, 3, n) of the frame's error rotation vector (frame axes):
        case ``e = C_sn psi``; instrument ``e = C_sn psi + phi(dE_a)`` (first order)."""
        require(frame in FRAMES, "frame", frame, f"one of {FRAMES}")
        J = np.zeros((self.n, 3, self.n_states))
        J[:, :, self.blocks["attitude"]] = np.swapaxes(self.ins.C_nb, 1, 2)
        if frame == "instrument":
            J = J + _phi_rows(self.blocks.get("accel_cross"), self.n_states)[None]
        return J

    def frame_attitude(self, frame: str = "case") -> Array:
        """The estimated ``C_n<frame>`` (N, 3, 3): the case ``C_ns_hat``, or the instrument
        frame ``C_ns_hat exp([phi(E_a_hat) x])``."""
        require(frame in FRAMES, "frame", frame, f"one of {FRAMES}")
        C = self.ins.C_nb.copy()
        if frame == "case" or "accel_cross" not in self.blocks:
            return C
        phi = _matvec(_phi_rows(self.blocks["accel_cross"], self.n_states)[None], self.x)
        return C @ dcm_from_rotvec_batch(phi)

    def error_covariance(self, frame: str = "case") -> Array:
        """Covariance (N, 3, 3) of the frame's error rotation vector in the frame's axes,
        ``C_est^T C_true = exp([e x])``: case ``C_sn P_psi C_ns``; instrument ``J P J^T``."""
        J = self.frame_jacobian(frame)
        return symmetrize(J @ self.P @ np.swapaxes(J, 1, 2))

    @property
    def _J_gyro(self) -> Array:
        n = self.n_states
        return _phi_rows(self.blocks.get("gyro_cross"), n) - _phi_rows(
            self.blocks.get("accel_cross"), n)

    @property
    def gyro_frame_estimate(self) -> Array:
        """``phi(E_g_hat) - phi(E_a_hat)`` (N, 3): the gyro triad's frame relative to the
        instrument frame [rad] (zeros without cross states), as v0."""
        return _matvec(self._J_gyro[None], self.x)

    @property
    def gyro_frame_covariance(self) -> Array:
        """Covariance (N, 3, 3) of the error of :attr:`gyro_frame_estimate`."""
        J = self._J_gyro
        return symmetrize(J @ self.P @ J.T)

    @property
    def sigma(self) -> Array:
        """Whole-angle 1-sigma of the case-frame error, ``sqrt(tr P_psi)`` (N,) [rad]."""
        pa = self.blocks["attitude"]
        return np.sqrt(np.maximum(np.trace(self.P[:, pa, pa], axis1=1, axis2=2), 0.0))

    # ------------------------------------------------------------------- step
    def step(self, t: Array, dth_s: Array, dv_s: Array, messages=None,
             covariance_only: bool = False) -> list[NavUpdate]:
        """Run K slave IMU samples of every slot and apply the messages.

        *t* (N, K): each sample's end time on the slot's clock [s]; *dth_s*, *dv_s*
        (N, K, 3) the slave's increments (slave axes, measured); *messages*: a
        :class:`alignenv.sensors.link.LinkMessages` (or None) with ``time_tag`` and the
        ``"velocity"`` / ``"attitude"`` values the measurements need.  A message is applied
        after the first sample whose end time reaches its tag (one not reached by the
        last sample waits for a later call).  Returns one :class:`NavUpdate` per
        (sample, message column) that some slot applied.  Failed slots are skipped.

        *covariance_only*: the linear-covariance mode of studies (anchors.md's table): the
        messages need their time tags only, every residual is taken as zero, so P runs the
        updates and propagations of these times along the INS solution while the state is
        never corrected (with exact increments and an exact start the INS is the truth).
        """
        t = np.asarray(t, dtype=float)
        dth_s = np.asarray(dth_s, dtype=float)
        dv_s = np.asarray(dv_s, dtype=float)
        N = self.n
        K = t.shape[1] if t.ndim == 2 else 0
        require(t.shape == (N, K), "t", t.shape, f"({N}, K)")
        require(dth_s.shape == (N, K, 3) and dv_s.shape == (N, K, 3), "dth_s/dv_s",
                (dth_s.shape, dv_s.shape), f"({N}, {K}, 3) each")
        self._cov_only = bool(covariance_only)
        # covariance-only runs use the master's motion when their messages carry it (the
        # information bound), else the slave's (the greedy policy's predictions)
        self._motion_known = not self._cov_only or (messages is not None and all(
            f in messages.values for f in _MOTION_FIELDS))
        tag, vals, valid = self._merge(messages)
        done = np.zeros_like(valid)
        out: list[NavUpdate] = []
        # the first sample at or after each message's tag (K: not in this call) and, when
        # the lever-arm velocity needs the rate at the validity time, after the sample
        # whose rate instant follows it (the history then brackets it)
        need = tag
        if self._needs_rate:
            wait = self.latency[:, None] - self.config.rate_lag_samples * self.dt
            need = np.maximum(tag, tag - wait + 1e-9)
        k_due = np.full(tag.shape, K, dtype=np.intp)
        for i in range(N):
            k_due[i] = np.searchsorted(t[i] + 1e-9, need[i], side="left")
        k_due[~valid] = K
        for k in range(K):
            live = np.equal(self._failed, None)
            self._sample(live, t[:, k], dth_s[:, k], dv_s[:, k])
            due_k = (k_due == k) if k else (k_due == 0)
            if not due_k.any():
                due_cols: NDArray[np.intp] = np.zeros(0, dtype=np.intp)
            else:
                due_cols = np.flatnonzero(due_k.any(axis=0))
            for c in due_cols:  # in send order
                due = due_k[:, c] & ~done[:, c] & np.equal(self._failed, None)
                if not due.any():
                    continue
                rows = np.flatnonzero(due)
                up = self._update(rows, tag[rows, c], {nm: v[rows, c] for nm, v in vals.items()})
                done[rows, c] = True
                if up is not None:
                    out.append(up)
            live = np.equal(self._failed, None)
            full = live & (self._acc_m >= self._m_prop)
            if full.any():
                self._propagate(np.flatnonzero(full))
        self._keep_pending(tag, vals, valid & ~done)
        return out

    def _merge(self, messages) -> tuple[Array, dict[str, Array], NDArray[np.bool_]]:
        """The pending messages followed by the new ones (N, M) (tags, values, valid): the
        values the measurements need, and with ``master_motion="message"`` the master's
        ``rate`` and ``specific_force`` (zeros in covariance-only mode when absent)."""
        shape = {"velocity": (3,), "attitude": (3, 3), **_MOTION_FIELDS}
        need = list(self.config.measurements)
        if self.config.master_motion == "message":
            need += list(_MOTION_FIELDS)
        N = self.n
        if messages is None or messages.receive_time.shape[1] == 0:
            new_tag = np.zeros((N, 0))
            new_vals = {nm: np.zeros((N, 0) + shape[nm]) for nm in need}
            new_valid = np.zeros((N, 0), dtype=bool)
        else:
            new_tag = np.asarray(messages.time_tag, dtype=float)
            for nm in need:
                require(nm in messages.values or self._cov_only, "messages",
                        sorted(messages.values), f"the values {need} of the configured "
                        "measurements and master_motion")
            fill = {"attitude": _EYE3}
            new_vals = {nm: np.asarray(messages.values[nm], dtype=float)
                        if nm in messages.values else np.broadcast_to(
                            fill.get(nm, np.zeros(shape[nm])), new_tag.shape + shape[nm]).copy()
                        for nm in need}
            new_valid = np.asarray(messages.valid)
        if self._pend_tag.shape[1] == 0:
            return new_tag, new_vals, new_valid
        p_valid = np.arange(self._pend_tag.shape[1]) < self._pend_n[:, None]
        tag = np.concatenate([self._pend_tag, new_tag], axis=1)
        vals = {nm: np.concatenate([self._pend_val[nm], new_vals[nm]], axis=1) for nm in need}
        return tag, vals, np.concatenate([p_valid, new_valid], axis=1)

    def _keep_pending(self, tag: Array, vals: dict[str, Array], left: NDArray[np.bool_]) -> None:
        """Keep the messages *left* (N, M) (compacted to the front) for the next call."""
        cnt = left.sum(axis=1)
        m = int(cnt.max()) if cnt.size else 0
        order = np.argsort(~left, axis=1, kind="stable")[:, :m]
        self._pend_tag = np.take_along_axis(tag, order, axis=1)
        self._pend_val = {nm: np.take_along_axis(
            v, order.reshape(order.shape + (1,) * (v.ndim - 2)), axis=1)
            for nm, v in vals.items()}
        self._pend_n = cnt.astype(np.intp)

    def _compensate(self, rows: slice | NDArray[np.intp], dth: Array, dv: Array
                    ) -> tuple[Array, Array]:
        """``x_c = (I + E_hat)^-1 (y - b_hat dt)`` for both triads of the *rows*."""
        x, b, dt = self.x[rows], self.blocks, self.dt
        out = []
        for kind, y in (("gyro", dth), ("accel", dv)):
            if f"{kind}_bias" in b:
                y = y - x[:, b[f"{kind}_bias"]] * dt
            if f"{kind}_scale" in b or f"{kind}_cross" in b:
                E = _error_matrix(x, b, kind)
                y = np.linalg.solve(E + _EYE3, y[..., None])[..., 0]
            out.append(y)
        return out[0], out[1]

    def _sample(self, live: NDArray[np.bool_], t: Array, dth: Array, dv: Array) -> None:
        """One IMU sample of the *live* slots: compensation, strapdown, F integrals, history."""
        rows = np.flatnonzero(live)
        if rows.size == 0:
            return
        r: slice | NDArray[np.intp] = slice(None) if rows.size == self.n else rows
        dth_c = np.zeros((self.n, 3))
        dv_c = np.zeros((self.n, 3))
        dth_c[r], dv_c[r] = self._compensate(r, dth[r], dv[r])
        ins = self.ins
        C0 = ins.C_nb[r].copy()
        ins.update(dth_c, dv_c, rows=rows)
        bad = [i for i in rows.tolist() if ins.failed[i] is not None]
        for i in bad:
            self._failed[i] = f"ins_{ins.failed[i]}"
        dt = self.dt
        C = 0.5 * (C0 + ins.C_nb[r])
        lat, h, v = ins.lat[r], ins.h[r], ins.v_n[r]
        w_ie = earth.earth_rate_n(lat)
        w_en = earth.transport_rate_n(lat, h, v)
        w_s, f_s = dth_c[r] / dt, dv_c[r] / dt
        acc = self._acc
        acc["win"][r] += skew_batch(w_ie + w_en) * dt
        acc["cor"][r] += skew_batch(2.0 * w_ie + w_en) * dt
        acc["fx"][r] += skew_batch(ins.f_n[r]) * dt
        acc["C"][r] += C * dt
        b = self.blocks
        if "gyro_scale" in b:
            acc["Cw"][r] += C * w_s[:, None, :] * dt
        if "gyro_cross" in b:
            acc["Cwx"][r] += C @ _cross_rows(w_s) * dt
        if "accel_scale" in b:
            acc["Cf"][r] += C * f_s[:, None, :] * dt
        if "accel_cross" in b:
            acc["Cfx"][r] += C @ _cross_rows(f_s) * dt
        self._acc_m[r] += 1
        self.time[r] = t[r]
        for buf, val in ((self._h_t, t[r]), (self._h_C, ins.C_nb[r]), (self._h_v, v),
                         (self._h_w, w_s)):
            buf[r, :-1] = buf[r, 1:]
            buf[r, -1] = val

    def _propagate(self, rows: NDArray[np.intp]) -> None:
        """Propagate P (and the flexure estimate) of the *rows* over their accumulated
        intervals and restart the integrals."""
        rows = rows[self._acc_m[rows] > 0]
        if rows.size == 0:
            return
        acc = {k: a[rows] for k, a in self._acc.items()}
        m = self._acc_m[rows]
        b, n = self.blocks, self.n_states
        A = integrated_dynamics(b, n, acc)
        R, Phi_R, Q_R, q = discretize_rows(self.config, b, n, A[:, _moving_rows(b)],
                                           m * self.dt, m)
        self.P[rows] = _propagate_rows(self.P[rows], R, Phi_R, Q_R, q)
        if "flexure" in b:
            f = b["flexure"]
            fr = np.flatnonzero((R >= f.start) & (R < f.stop))
            self.x[rows, f] = _matvec(Phi_R[:, fr][:, :, f], self.x[rows, f])
        for a in self._acc.values():
            a[rows] = 0.0
        self._acc_m[rows] = 0

    def _context(self, rows: NDArray[np.intp], t_valid: Array,
                 vals: dict[str, Array] | None = None) -> VelocityContext:
        """The INS at the validity times *t_valid* (S,) from the history, the estimates and
        the master's motion there (:attr:`NavFilterConfig.master_motion`: from the
        messages' ``rate`` and ``specific_force`` in *vals* when given, else from the INS)."""
        ht = self._h_t[rows]
        B = self._B
        # j: the last entry at or before t_valid (clamped to [0, B - 2])
        j = np.clip((ht <= t_valid[:, None]).sum(axis=1) - 1, 0, B - 2)
        s = np.arange(rows.size)
        t0, t1 = ht[s, j], ht[s, j + 1]
        w = np.clip((t_valid - t0) / np.maximum(t1 - t0, 1e-12), 0.0, 1.0)
        C0, C1 = self._h_C[rows, j], self._h_C[rows, j + 1]
        v0, v1 = self._h_v[rows, j], self._h_v[rows, j + 1]
        w_s = self._rate_at(rows, t_valid)
        C = slerp_dcm_batch(C0, C1, w)
        v = v0 + w[:, None] * (v1 - v0)
        ins = self.ins
        lat, hgt = ins.lat[rows], ins.h[rows]
        w_ie = earth.earth_rate_n(lat)
        w_in = w_ie + earth.transport_rate_n(lat, hgt, v)
        x, b = self.x[rows], self.blocks
        S = rows.size
        if "flexure" in b:
            f0 = b["flexure"].start
            th, thd = x[:, f0:f0 + 3], x[:, f0 + 3:f0 + 6]
        else:
            th = thd = np.zeros((S, 3))
        r_m = self.lever_arm[rows]
        ctx = VelocityContext(C, v, w_s, w_ie, w_in, self.C_ms_est[rows], r_m, th, thd,
                              np.zeros((S, 3)))
        C_nm = _lever(ctx)[1]  # the predicted master attitude (before the droop's share)
        # the specific force -> acceleration: a = f_n + g_n - (2 w_ie + w_en) x v (Groves
        # eq. 5.54; v the slave's, 1e-4 m/s^2 from the master's at 4 m/s of lever velocity)
        g_n = earth.gravity_n(lat, ins.lon[rows], hgt)
        cor = np.cross(w_ie + w_in, v)
        if vals is not None and "rate" in vals:
            # the master's own motion from its message (body rate and specific force)
            f_m = vals["specific_force"]
            ctx.w_em = vals["rate"] - _matvec(np.swapaxes(C_nm, 1, 2), w_ie)
            ctx.a_m = _matvec(C_nm, f_m) + g_n - cor
        else:
            # from the INS: the rate of (v_hat - lever) over the history interval
            c0 = VelocityContext(C0, v0, self._rate_at(rows, t0), w_ie, w_in, ctx.C_ms, r_m,
                                 th, thd, ctx.a_m)
            c1 = VelocityContext(C1, v1, self._rate_at(rows, t1), w_ie, w_in, ctx.C_ms, r_m,
                                 th, thd, ctx.a_m)
            l0, l1 = _lever(c0)[0], _lever(c1)[0]
            dtj = np.maximum(t1 - t0, 1e-12)[:, None]
            ctx.a_m = np.where(t1[:, None] - t0[:, None] > 0.5 * self.dt,
                               ((v1 - l1) - (v0 - l0)) / dtj, 0.0)
            f_m = _matvec(np.swapaxes(C_nm, 1, 2), ctx.a_m - g_n + cor)
        if "droop" in b:
            # the master's load factor n = -f_z / g0 (master axes)
            load = -f_m[:, 2] / G0 - 1.0
            ctx.droop_load = load
            ctx.theta = th + x[:, b["droop"]] * load[:, None]
        return ctx

    def _master_angular_acceleration(self, rows: NDArray[np.intp], tag: Array,
                                     rate: Array) -> Array:
        """The master's angular acceleration (S, 3) [rad/s^2] (master axes) from the rates of
        the slot's last two messages, ``(w_k - w_k-1) / (tag_k - tag_k-1)`` (the mean over
        the message interval: its value half an interval, 10 ms at 50 Hz, before the
        validity time; zero at a slot's first message after its reset); remembers this
        message's rate and tag."""
        dt = tag - self._msg_tag[rows]
        ok = np.isfinite(dt) & (dt > 0.0)
        alpha = np.where(ok[:, None], (rate - self._msg_rate[rows])
                         / np.where(ok, dt, 1.0)[:, None], 0.0)
        self._msg_rate[rows] = rate
        self._msg_tag[rows] = tag
        return alpha

    def _rate_at(self, rows: NDArray[np.intp], tau: Array) -> Array:
        """The compensated slave rate (S, 3) at the times *tau* (S,): each history entry's
        rate is its interval's mean, the rate ``rate_lag_samples`` before the interval's end
        (0.5: its middle); interpolated linearly between those instants (held beyond the
        newest: :meth:`step` lets a message wait until the history brackets it)."""
        mid = self._h_t[rows] - self.config.rate_lag_samples * self.dt
        B = self._B
        i = np.clip((mid <= tau[:, None]).sum(axis=1) - 1, 0, B - 2)
        s = np.arange(rows.size)
        m0, m1 = mid[s, i], mid[s, i + 1]
        w = np.clip((tau - m0) / np.maximum(m1 - m0, 1e-12), 0.0, 1.0)[:, None]
        w0, w1 = self._h_w[rows, i], self._h_w[rows, i + 1]
        return w0 + w * (w1 - w0)

    def _update(self, rows: NDArray[np.intp], tag: Array, vals: dict[str, Array]
                ) -> NavUpdate | None:
        """Apply one message per slot of *rows*: propagate to now, z/H/R, Joseph update
        (Schmidt consider mask), closed-loop correction."""
        self._propagate(rows)
        cfg, b, n = self.config, self.blocks, self.n_states
        t_valid = tag - self.latency[rows]
        motion = cfg.master_motion == "message" and self._motion_known
        ctx = self._context(rows, t_valid, vals if motion else None)
        if motion:
            ctx.alpha_em = self._master_angular_acceleration(rows, tag, vals["rate"])
        zs, Hs, Rs = [], [], []
        C_nm = _lever(ctx)[1]  # the predicted master attitude (rotates the vibration)
        if "velocity" in cfg.measurements:
            zs.append(velocity_residual(ctx, vals["velocity"]))
            Hs.append(velocity_rows(ctx, b, n))
            Rs.append(measurement_noise(cfg, C_nm, "velocity"))
        if "attitude" in cfg.measurements:
            zs.append(attitude_residual(ctx, vals["attitude"]))
            Hs.append(attitude_rows(ctx, vals["attitude"], b, n))
            Rs.append(measurement_noise(cfg, C_nm, "attitude"))
        z = np.concatenate(zs, axis=1)
        if self._cov_only:
            z = np.zeros_like(z)
        H = np.concatenate(Hs, axis=1)
        R = np.concatenate(Rs, axis=1)
        bad_in = ~np.isfinite(z).all(axis=1)
        z = np.where(bad_in[:, None], 0.0, z)
        res = update_batch(np.zeros((rows.size, n)), self.P[rows], z, H, R,
                           consider=self.consider_mask)
        failed = res.failed
        failed[bad_in & np.equal(failed, None)] = "non_finite_message"
        d_min = np.diagonal(res.P, axis1=1, axis2=2).min(axis=1)
        failed[np.equal(failed, None) & ~(d_min > 0.0)] = "not_positive_definite"
        ok = np.equal(failed, None)
        self._failed[rows[~ok]] = failed[~ok]
        good = rows[ok]
        if good.size == 0:
            return None
        dx = res.x[ok]
        self.P[good] = self._reset_covariance(res.P[ok], dx)
        self._correct(good, dx)
        self.n_updates[good] += 1
        return NavUpdate(good, self.time[good].copy(), tag[ok], z[ok], H[ok], R[ok], res.S[ok],
                         res.nis[ok], dx)

    def _reset_covariance(self, P: Array, dx: Array) -> Array:
        """``G P G^T`` with the reset Jacobian G of the rotation errors (Sola 2017, §7.2):
        the closed-loop correction maps ``psi -> rotvec(exp([psi x]) exp(-[dpsi x]))``, i.e.
        ``d psi' / d psi = I + [dpsi x] / 2``, and ``dmu -> rotvec(exp(-[dmu_hat x])
        exp([dmu x]))``, ``I - [dmu_hat x] / 2``.  Without it the second-order terms
        ``|psi| |dx|`` leak the unobservable ``psi + C dmu`` (a 17 mrad prior) into the
        attitude match, which is only ~0.01 mrad wide: the filter then 'learns' the
        unobservable direction (the NEES test of attitude matching caught it)."""
        b = self.blocks
        G = {"attitude": _EYE3 + 0.5 * skew_batch(dx[:, b["attitude"]])}
        if "mounting" in b:
            G["mounting"] = _EYE3 - 0.5 * skew_batch(dx[:, b["mounting"]])
        P = P.copy()
        for name, g in G.items():
            s = b[name]
            P[:, s, :] = g @ P[:, s, :]
            P[:, :, s] = P[:, :, s] @ np.swapaxes(g, 1, 2)
        return symmetrize(P)

    def _correct(self, rows: NDArray[np.intp], dx: Array) -> None:
        """Closed-loop correction of the *rows* with the error estimates *dx* (S, n): the INS
        (and its history), ``C_ms_est <- C_ms_est exp([dmu x])``, the totals."""
        b = self.blocks
        psi, dv = dx[:, b["attitude"]], dx[:, b["velocity"]]
        self.ins.correct(rows, psi, dv)
        E = dcm_from_rotvec_batch(psi)
        self._h_C[rows] = E[:, None] @ self._h_C[rows]
        self._h_v[rows] = self._h_v[rows] - dv[:, None]
        if "mounting" in b:
            self.C_ms_est[rows] = self.C_ms_est[rows] @ dcm_from_rotvec_batch(dx[:, b["mounting"]])
        for name in _ADDITIVE:
            if name in b:
                self.x[rows, b[name]] += dx[:, b[name]]


class NavFilter(SingleView):
    """The v1 filter of one slot: the N = 1 :class:`NavFilterBatch` (``self.batch``);
    :meth:`step` raises :class:`~alignenv.errors.FilterDiverged` when the slot fails."""

    _BATCH = NavFilterBatch

    def __init__(self, config: NavFilterConfig | None, C_ms_nominal: Array,
                 lever_arm_m: Array | Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self._attach(NavFilterBatch(config, C_ms_nominal, 1, lever_arm_m))

    def _attach(self, batch: NavFilterBatch) -> None:
        self.batch = batch
        self.config = batch.config
        self.blocks = batch.blocks

    def reset(self, C_nm0: Array, v_m0: Array, lat: float, lon: float, h: float,
              omega_m0: Array | None = None, rate_n0: Array | None = None,
              accel_n0: Array | None = None) -> None:
        def one(a: Array | None) -> Array | None:
            return None if a is None else np.asarray(a, dtype=float)[None]

        self.batch.reset([0], np.asarray(C_nm0)[None], np.asarray(v_m0)[None], [lat], [lon],
                         [h], one(omega_m0), one(rate_n0), one(accel_n0))

    def step(self, t: Array, dth_s: Array, dv_s: Array, messages=None,
             covariance_only: bool = False) -> list[NavUpdate]:
        """K samples (K,), (K, 3) and the slot's messages (a one-slot LinkMessages)."""
        ups = self.batch.step(np.asarray(t, float)[None], np.asarray(dth_s, float)[None],
                              np.asarray(dv_s, float)[None], messages, covariance_only)
        reason = self.batch.failed[0]
        if reason is not None:
            raise FilterDiverged(reason, "the v1 filter went bad")
        return ups

    @property
    def attitude(self) -> Array:
        return self.batch.attitude[0]

    @property
    def velocity(self) -> Array:
        return self.batch.velocity[0]

    @property
    def P(self) -> Array:
        return self.batch.P[0].copy()

    @property
    def latency(self) -> float:
        return float(self.batch.latency[0])

    def state(self, block: str) -> Array:
        return self.batch.state(block)[0]

    def frame_attitude(self, frame: str = "case") -> Array:
        return self.batch.frame_attitude(frame)[0]

    def error_covariance(self, frame: str = "case") -> Array:
        return self.batch.error_covariance(frame)[0]

