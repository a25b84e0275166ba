"""Transfer-alignment error-state Kalman filter (vector matching, Lipton §3.6).

The unknown is the slave's mounting misalignment ``mu``: the true mounting is
``C_ms = C_ms_est exp([dmu x])`` with ``dmu`` a small rotation in slave axes
(the convention of :class:`alignenv.sensors.Mounting`, whose drawn
``misalignment`` is the rotation vector from the nominal mounting).  After
every update ``dmu`` is folded into ``C_ms_est`` and reset to zero
(error-state reset); the other states are total estimates.

States (``FilterConfig.states`` picks the optional blocks, in this order):

=================  ====  ==========================================================
block              size  model
=================  ====  ==========================================================
``misalignment``   3     random walk (``misalignment_random_walk``, default 0)
``accel_bias``     3     constant + first-order Gauss-Markov of the assumed model
``gyro_bias``      3     constant + first-order Gauss-Markov of the assumed model
``accel_scale``    3     constant (diagonal scale-factor errors)
``gyro_scale``     3     constant
``droop``          3     quasi-static flexure per g: angle ``d (n - 1)``, master axes
``flexure``        6     angle and rate per axis, second-order Gauss-Markov
``lever_arm``      3     constant residual of the lever arm [m]
=================  ====  ==========================================================

Measurements per filter interval T (``FilterConfig.measurements``):

* ``specific_force`` -- delta-v matching in slave axes (Lipton §3.6.3):
  ``z = dv_s - C_sm_est (dv_m + dv_lever)`` where ``dv_lever`` carries the
  master's delta-v to the slave station from the master's rates and angular
  acceleration with the same discrete kinematics as the truth
  (:mod:`alignenv.nav.kinematics`).  With ``u = C_sm_est (dv_m + dv_lever)``:
  ``z = [dv_s x] dmu + T b_a + diag(dv_s) s_a + [u x] C_sm theta_flex + C_sm_est A dr + v``,
  with the droop term ``sum_k [u_k x] C_sm d (n_k - 1)`` over the interval's samples
  where ``A`` maps a lever-arm error to delta-v.
* ``angular_rate`` -- delta-theta matching ("any angular velocity vector",
  §3.6.2): ``z = dth_s - C_sm_est dth_m = [dth_s x] dmu + T b_g + diag(dth_s) s_g
  + [w x] theta_flex + T theta_flex_dot + v``.

The lever-arm compensation needs the master's rate at the *end* of each
interval, i.e. the first IMU sample of the next interval; the filter therefore
processes an interval as soon as one more IMU sample has arrived (a lag of one
IMU sample).

Linearization: ``z = dv_s - u`` equals ``[u x] dmu`` and ``[dv_s x] dmu`` to
first order; the filter uses the *measured* slave vector ``dv_s`` (and
``dth_s``).  Its direction is fixed in the slave frame whatever the current
estimate, so a constant specific force gives no information about the
rotation about itself.  With the predicted ``u`` instead, the 1-deg initial
corrections of the level axes turn ``u`` by up to 17 mrad in the first
updates, and the filter wrongly learns the unobservable axis (its sigma about
f fell from 17.5 to 10 mrad in 20 s of level flight).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import FilterDiverged, require
from alignenv.estimation.kalman import update_diag as _kalman_update_diag
from alignenv.nav.kinematics import lever_arm_acceleration, step_delta_v
from alignenv.nav.rotations import rodrigues_coefficients, rotvec_from_dcm, skew
from alignenv.sensors import FlexureConfig, ImuErrorModel, navigation, tactical
from alignenv.sensors.flexure import gm2_discrete
from alignenv.sensors.mounting import DEFAULT_LEVER_ARM_M
from alignenv.units import G0

Array = NDArray[np.float64]

STATE_BLOCKS: dict[str, int] = {
    "misalignment": 3,
    "accel_bias": 3,
    "gyro_bias": 3,
    "accel_scale": 3,
    "gyro_scale": 3,
    "droop": 3,
    "flexure": 6,
    "lever_arm": 3,
}
MEASUREMENTS = ("specific_force", "angular_rate")


@dataclass(frozen=True)
class FilterConfig:
    """What the filter assumes (configured apart from the truth: mismatch is a configuration).

    Attributes
    ----------
    rate_hz, imu_rate_hz:
        Filter and IMU rates [Hz]; the filter rate must divide the IMU rate.
    measurements:
        Subset of ``("specific_force", "angular_rate")``.
    states:
        Optional state blocks besides ``misalignment`` (see the module table).
    prior_misalignment_sigma:
        1-sigma of the misalignment per slave axis [rad].
    slave_model, master_model:
        Assumed error models of the two IMUs (noise gives R, biases give priors).
    lever_arm_m:
        Nominal lever arm used for the compensation [m, master axes].
    lever_arm_sigma:
        Prior 1-sigma of the residual lever-arm states [m].
    flexure:
        Assumed flexure model for the ``flexure`` states.
    droop_sigma:
        Prior 1-sigma of the quasi-static droop coefficients [rad/g].
    misalignment_random_walk:
        [rad/sqrt(s)] process noise on the misalignment (0: constant).
    sf_noise_floor, rate_noise_floor:
        Lower bounds of the measurement 1-sigma per interval [m/s, rad] (keep R
        positive definite when the assumed sensors have no white noise).
    inflate_unmodelled:
        Add the variance of the error sources that have no state -- sensitive-axis
        uncertainty of both IMUs and scale factors without a state -- to R, in
        proportion to the measured increment: ``(sum of alpha^2 + sf^2) |dv|^2``
        per component (Lipton's sensitive-axis and transducer terms, §2.4.2),
        and the biases without a state (always the master's) as ``sigma_b^2 T^2``.
        These errors are constant, so the filter still averages them down over
        time; the inflation keeps a single update honest.
    """

    rate_hz: float = 10.0
    imu_rate_hz: float = 120.0
    measurements: tuple[str, ...] = MEASUREMENTS
    states: tuple[str, ...] = ("accel_bias", "gyro_bias", "droop")
    prior_misalignment_sigma: tuple[float, float, float] = (math.radians(1.0),) * 3
    slave_model: ImuErrorModel = field(default_factory=tactical)
    master_model: ImuErrorModel = field(default_factory=navigation)
    lever_arm_m: tuple[float, float, float] = DEFAULT_LEVER_ARM_M
    lever_arm_sigma: float = 0.05
    flexure: FlexureConfig = field(default_factory=FlexureConfig.flexible)
    droop_sigma: float = 2e-3
    misalignment_random_walk: float = 0.0
    sf_noise_floor: float = 1e-5
    rate_noise_floor: float = 1e-8
    inflate_unmodelled: bool = True

    def __post_init__(self) -> None:
        require(self.rate_hz > 0, "rate_hz", self.rate_hz, "> 0 Hz")
        ratio = self.imu_rate_hz / self.rate_hz
        require(abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1, "rate_hz", self.rate_hz,
                f"a divisor of imu_rate_hz={self.imu_rate_hz} Hz")
        require(len(self.measurements) > 0 and set(self.measurements) <= set(MEASUREMENTS),
                "measurements", self.measurements, f"a non-empty subset of {MEASUREMENTS}")
        opt = tuple(k for k in STATE_BLOCKS if k != "misalignment")
        require(set(self.states) <= set(opt), "states", self.states, f"a subset of {opt}")
        require(len(self.prior_misalignment_sigma) == 3
                and all(0 < s <= math.radians(30) for s in self.prior_misalignment_sigma),
                "prior_misalignment_sigma", self.prior_misalignment_sigma,
                "three values in (0, 30 deg] (rad)")
        require(0.0 <= self.lever_arm_sigma <= 5.0, "lever_arm_sigma", self.lever_arm_sigma,
                "[0, 5] m")
        require(self.misalignment_random_walk >= 0.0, "misalignment_random_walk",
                self.misalignment_random_walk, ">= 0 rad/sqrt(s)")
        require(self.sf_noise_floor > 0 and self.rate_noise_floor > 0, "sf_noise_floor",
                (self.sf_noise_floor, self.rate_noise_floor), "> 0 (both floors)")

    @property
    def samples_per_update(self) -> int:
        return int(round(self.imu_rate_hz / self.rate_hz))


@dataclass
class FilterUpdate:
    """What one update exposed (copies)."""

    time_index: int
    innovation: Array
    S: Array
    nis: float
    sigma: float
    f_m: Array  # master mean specific force over the interval [m/s^2], master axes
    omega_m: Array  # master mean angular rate over the interval [rad/s], master axes
    C_ms_est: Array  # mounting estimate after the update
    P_mu: Array  # misalignment covariance after the update (slave axes)


class TransferAlignmentFilter:
    """Vector-matching transfer-alignment filter.  See the module docstring.

    Feed IMU increments of both units with :meth:`add_samples`; the filter
    runs an update for every completed interval.
    """

    def __init__(self, config: FilterConfig | None = None,
                 C_ms_nominal: Array | None = None) -> None:
        self.config = cfg = config or FilterConfig()
        self.C_ms_nominal = np.eye(3) if C_ms_nominal is None else np.asarray(C_ms_nominal, float)
        self.blocks: dict[str, slice] = {}
        n = 0
        for name in ("misalignment",) + tuple(k for k in STATE_BLOCKS if k in cfg.states):
            self.blocks[name] = slice(n, n + STATE_BLOCKS[name])
            n += STATE_BLOCKS[name]
        self.n = n
        self.M = cfg.samples_per_update
        self.dt = 1.0 / cfg.imu_rate_hz
        self.T = self.M * self.dt
        self.r = np.asarray(cfg.lever_arm_m, dtype=float)
        self._build_model()
        self.reset()

    # ------------------------------------------------------------------ model
    def _build_model(self) -> None:
        cfg, T, n, b = self.config, self.T, self.n, self.blocks
        Phi = np.eye(n)
        Qd = np.zeros((n, n))
        P0 = np.zeros((n, n))
        m = b["misalignment"]
        P0[m, m] = np.diag(np.square(cfg.prior_misalignment_sigma))
        Qd[m, m] = np.eye(3) * cfg.misalignment_random_walk**2 * T
        for name, triad in (("accel_bias", cfg.slave_model.accel),
                            ("gyro_bias", cfg.slave_model.gyro)):
            if name not in b:
                continue
            s = b[name]
            const = triad.bias_sigma if triad.enabled("bias") else 0.0
            gm = triad.bias_instability_sigma if triad.enabled("bias_instability") else 0.0
            tau = triad.bias_correlation_time
            # Turn-on bias and bias instability lumped into one first-order
            # Gauss-Markov state whose stationary variance is gm^2 on top of
            # a constant: Phi = exp(-T/tau) on the GM part is approximated by
            # keeping the state constant and adding the GM's increment variance.
            var0 = const**2 + gm**2
            P0[s, s] = np.eye(3) * max(var0, 1e-30)
            if gm > 0:
                Qd[s, s] = np.eye(3) * gm**2 * (1.0 - math.exp(-2.0 * T / tau))
        for name, triad in (("accel_scale", cfg.slave_model.accel),
                            ("gyro_scale", cfg.slave_model.gyro)):
            if name in b:
                s = b[name]
                sf = triad.scale_factor_sigma if triad.enabled("scale_factor") else 0.0
                P0[s, s] = np.eye(3) * max(sf**2, 1e-30)
        if "droop" in b:
            s = b["droop"]
            P0[s, s] = np.eye(3) * max(cfg.droop_sigma**2, 1e-30)
        if "flexure" in b:
            s0 = b["flexure"].start
            fx = cfg.flexure
            for a in range(3):
                Ph, Q = gm2_discrete(fx.natural_frequency[a], fx.damping[a], fx.sigma[a], T)
                idx = [s0 + a, s0 + 3 + a]  # angle a, rate a
                Phi[np.ix_(idx, idx)] = Ph
                Qd[np.ix_(idx, idx)] = Q
                sig = fx.sigma[a]
                P0[idx[0], idx[0]] = max(sig**2, 1e-30)
                P0[idx[1], idx[1]] = max((fx.natural_frequency[a] * sig) ** 2, 1e-30)
        if "lever_arm" in b:
            s = b["lever_arm"]
            P0[s, s] = np.eye(3) * max(cfg.lever_arm_sigma**2, 1e-30)
        self.Phi, self.Qd, self.P0 = Phi, Qd, P0
        self.PhiT = Phi.T.copy()
        # Measurement noise per interval.
        s_acc, m_acc = cfg.slave_model.accel, cfg.master_model.accel
        s_gyr, m_gyr = cfg.slave_model.gyro, cfg.master_model.gyro

        def white(tr) -> float:
            return tr.noise_density if tr.enabled("noise") else 0.0

        var_v = (white(s_acc) ** 2 + white(m_acc) ** 2) * T + cfg.sf_noise_floor**2
        var_w = (white(s_gyr) ** 2 + white(m_gyr) ** 2) * T + cfg.rate_noise_floor**2
        def bias_var(tr_s, tr_m, bias_state: bool) -> float:
            if not cfg.inflate_unmodelled:
                return 0.0
            v = 0.0
            for tr, has_state in ((tr_s, bias_state), (tr_m, False)):
                if not has_state:
                    if tr.enabled("bias"):
                        v += tr.bias_sigma**2
                    if tr.enabled("bias_instability"):
                        v += tr.bias_instability_sigma**2
            return v * T**2

        var_v += bias_var(s_acc, m_acc, "accel_bias" in self.blocks)
        var_w += bias_var(s_gyr, m_gyr, "gyro_bias" in self.blocks)
        rows = []
        for meas in cfg.measurements:
            rows.append(np.full(3, var_v if meas == "specific_force" else var_w))
        self.R0 = np.diag(np.concatenate(rows))
        self._R0_diag = np.diag(self.R0).copy()
        self._Rd = self._R0_diag.copy()  # diagonal R of the last update

        def unmodelled(tr_s, tr_m, sf_state: bool) -> float:
            if not cfg.inflate_unmodelled:
                return 0.0
            k = 0.0
            for tr in (tr_s, tr_m):
                if tr.enabled("axis"):
                    k += tr.axis_rms**2
            if tr_m.enabled("scale_factor"):
                k += tr_m.scale_factor_sigma**2
            if tr_s.enabled("scale_factor") and not sf_state:
                k += tr_s.scale_factor_sigma**2
            return k

        self._k_sf = unmodelled(s_acc, m_acc, "accel_scale" in self.blocks)
        self._k_rate = unmodelled(s_gyr, m_gyr, "gyro_scale" in self.blocks)
        self.n_z = self.R0.shape[0]
        self.H = np.zeros((self.n_z, n))
        self._z = np.empty(self.n_z)
        # Constant blocks of H (the bias rows); the others are written per update.
        row = 0
        for meas in cfg.measurements:
            bias = "accel_bias" if meas == "specific_force" else "gyro_bias"
            if bias in b:
                self.H[row:row + 3, b[bias]] = np.eye(3) * T
            row += 3
        self._phi_identity = bool(np.array_equal(Phi, np.eye(n)))
        self._has_droop = "droop" in b
        self._has_lever = "lever_arm" in b
        self._a_before = np.empty((self.M, 3))
        self._d_before = np.empty((self.M, 3))

    @property
    def R(self) -> Array:
        """Measurement noise covariance of the last update (diagonal), (n_z, n_z)."""
        return np.diag(self._Rd)

    # ------------------------------------------------------------------ reset
    def reset(self, C_ms_nominal: Array | None = None) -> None:
        """Start a new alignment from the nominal mounting and the prior."""
        if C_ms_nominal is not None:
            self.C_ms_nominal = np.asarray(C_ms_nominal, dtype=float)
        self.C_ms_est = self.C_ms_nominal.copy()
        self.x = np.zeros(self.n)
        self.P = self.P0.copy()
        self._buf_m = np.zeros((4 * self.M + 8, 6))  # preallocated; rows [0, _n_buf) live
        self._buf_s = np.zeros((4 * self.M + 8, 6))
        self._n_buf = 0
        self._a_prev: Array | None = None
        self._dth_prev = np.zeros(3)
        self.n_updates = 0
        self.n_samples = 0
        self.last: FilterUpdate | None = None
        self.sigma0 = self.sigma

    # -------------------------------------------------------------- accessors
    @property
    def misalignment_estimate(self) -> Array:
        """Estimated misalignment rotation vector (slave axes) from the nominal mounting."""
        return rotvec_from_dcm(self.C_ms_nominal.T @ self.C_ms_est)

    @property
    def P_mu(self) -> Array:
        m = self.blocks["misalignment"]
        return self.P[m, m]

    @property
    def sigma(self) -> float:
        """Whole-angle 1-sigma of the misalignment, ``sqrt(trace P_mumu)`` [rad]."""
        P = self.P  # the misalignment block is P[:3, :3]
        return math.sqrt(max(float(P[0, 0] + P[1, 1] + P[2, 2]), 0.0))  # = np.trace (same order)

    @property
    def sigma_axes(self) -> Array:
        """Per-axis 1-sigma of the misalignment [rad]."""
        return np.sqrt(np.maximum(self.P[:3, :3].diagonal(), 0.0))

    def state(self, block: str) -> Array:
        """Estimate of a state block (e.g. ``"accel_bias"``)."""
        return self.x[self.blocks[block]].copy()

    # ------------------------------------------------------------------- feed
    def add_samples(self, dth_m: Array, dv_m: Array, dth_s: Array,
                    dv_s: Array) -> list[FilterUpdate]:
        """Add IMU samples (N, 3) of master and slave; returns the updates run."""
        k = dth_m.shape[0]
        nb = self._n_buf
        if nb + k > self._buf_m.shape[0]:
            grow = max(2 * self._buf_m.shape[0], nb + k)
            for name in ("_buf_m", "_buf_s"):
                old = getattr(self, name)
                new = np.zeros((grow, 6))
                new[:nb] = old[:nb]
                setattr(self, name, new)
        bm, bs = self._buf_m, self._buf_s
        bm[nb:nb + k, :3] = dth_m
        bm[nb:nb + k, 3:] = dv_m
        bs[nb:nb + k, :3] = dth_s
        bs[nb:nb + k, 3:] = dv_s
        nb += k
        self.n_samples += k
        done: list[FilterUpdate] = []
        M = self.M
        start = 0
        while nb - start >= M + 1:  # one sample of look-ahead
            self._interval(bm[start:start + M + 1], bs[start:start + M])
            start += M
            assert self.last is not None
            done.append(self.last)
        if start:
            rest = nb - start
            bm[:rest] = bm[start:nb].copy()
            bs[:rest] = bs[start:nb].copy()
            nb = rest
        self._n_buf = nb
        return done

    def _lever_dv(self, dth: Array, want_A: bool = True) -> tuple[Array, Array | None]:
        """Delta-v of the lever-arm acceleration over the interval and d(dv)/dr.

        *dth* holds M+1 master angle increments (the last starts the next
        interval).  Same discrete kinematics as
        :class:`alignenv.nav.kinematics.IncrementIntegrator`.  ``d(dv)/dr`` is
        only formed when *want_A* (the ``lever_arm`` states use it).
        """
        dt, r, M = self.dt, self.r, self.M
        w = dth / dt  # rate at the start of each step
        wdot = (w[1:] - w[:-1]) / dt  # (M, 3)
        w0 = w[:M]
        a = lever_arm_acceleration(w0, wdot, r)  # (M, 3)
        # The steps' "before" values: (a, dth) of the previous step, the first from the
        # previous interval; written into preallocated (M, 3) buffers.
        a_before, d_before = self._a_before, self._d_before
        a_before[0] = a[0] if self._a_prev is None else self._a_prev
        a_before[1:] = a[:-1]
        d_before[0] = self._dth_prev
        d_before[1:] = dth[: M - 1]
        dv = step_delta_v(a, a_before, d_before, dth[:M], dt)
        self._a_prev = a[-1]  # a is new every call (a view keeps it)
        self._dth_prev = dth[M - 1].copy()
        if not want_A:
            return dv, None
        # d(dv)/dr to first order: sum of ([wdot x] + [w x]^2) dt.
        # [w x]^2 = w w^T - |w|^2 I, summed over the steps.
        ww = (w0 * w0).sum(axis=1)
        S = skew(wdot.sum(axis=0) * dt) + w0.T @ w0 * dt
        S.flat[::4] -= float(ww.sum()) * dt
        return dv, S

    def _predict(self) -> Array:
        """Propagate the state (in place) and return the predicted covariance; Phi is
        the identity unless there are flexure states, and then only Qd is added."""
        if self._phi_identity:
            return self.P + self.Qd
        self.x = self.Phi @ self.x
        return self.Phi @ self.P @ self.PhiT + self.Qd

    def _interval(self, m: Array, s: Array) -> None:
        cfg, b, M, T = self.config, self.blocks, self.M, self.T
        dth_m, dv_m = m[:, :3], m[:, 3:]
        dv_lever_k, A = self._lever_dv(dth_m, self._has_lever)
        sums_m = m[:M].sum(axis=0)  # (sum dth_m, sum dv_m): one reduction, same order
        sum_dth_m, sum_dv_m = sums_m[:3], sums_m[3:]
        sums_s = s.sum(axis=0)
        sum_dth_s, sum_dv_s = sums_s[:3], sums_s[3:]
        droop = self._has_droop
        if droop:
            n_k = -dv_m[:, 2] / (G0 * self.dt)  # M+1 load factors
            c_k = n_k[:M] - 1.0

        P = self._predict()

        C_sm = self.C_ms_est.T
        # H keeps its fixed structure between updates: the constant blocks (bias
        # rows T I) are written once in _build_model; only the blocks that depend on
        # the measured vectors and the estimate are overwritten here.
        H = self.H
        z = self._z
        Rd = self._R0_diag.copy()
        p00, p11, p22 = P[0, 0], P[1, 1], P[2, 2]
        tr_mu = float(p00 + p11 + p22)  # = np.trace(P[:3, :3]) (same order)
        second = 0.1 * tr_mu * tr_mu
        row = 0
        for meas in cfg.measurements:
            r1 = row + 3
            if meas == "specific_force":
                u = C_sm @ (sum_dv_m + dv_lever_k.sum(axis=0))
                meas_s = sum_dv_s
                z[row:r1] = meas_s - u
                vx, vy, vz = meas_s.tolist()
                H[row:r1, :3] = ((0.0, -vz, vy), (vz, 0.0, -vx), (-vy, vx, 0.0))
                if "accel_scale" in b:
                    H[row:r1, b["accel_scale"]] = np.diag(meas_s)
                if "flexure" in b:
                    f0 = b["flexure"].start
                    H[row:r1, f0:f0 + 3] = skew(meas_s) @ C_sm
                if droop:
                    # sum_k c_k [u_k x] with u_k = C_sm (dv_m,k + dv_lever,k)
                    Hd = skew(C_sm @ ((dv_m[:M] + dv_lever_k).T @ c_k))
                    H[row:r1, b["droop"]] = Hd @ C_sm
                if A is not None:
                    H[row:r1, b["lever_arm"]] = C_sm @ A
                k = self._k_sf
            else:
                w = C_sm @ sum_dth_m
                meas_s = sum_dth_s
                z[row:r1] = meas_s - w
                vx, vy, vz = meas_s.tolist()
                H[row:r1, :3] = ((0.0, -vz, vy), (vz, 0.0, -vx), (-vy, vx, 0.0))
                if "gyro_scale" in b:
                    H[row:r1, b["gyro_scale"]] = np.diag(meas_s)
                if "flexure" in b:
                    f0 = b["flexure"].start
                    H[row:r1, f0:f0 + 3] = skew(meas_s) @ C_sm
                    H[row:r1, f0 + 3:f0 + 6] = C_sm * T
                if droop:
                    Hd = skew(C_sm @ (dth_m[:M].T @ c_k))
                    Hd.flat[::4] += n_k[M] - n_k[0]
                    H[row:r1, b["droop"]] = Hd @ C_sm
                k = self._k_rate
            # R of this update: white noise and unmodelled biases (R0), plus the
            # unmodelled constant errors in proportion to the measured vector, plus
            # the second-order term of the misalignment, 1/2 dmu x (dmu x v), whose
            # mean square per component is about 0.1 (tr P_mumu)^2 |v|^2 (isotropic
            # P: 1/4, 1/4 and 2 sigma^4 |v|^2 across and along v): large only in the
            # first updates from a 1-deg prior, where the first-order model is
            # overconfident.
            Rd[row:r1] += (k + second) * float(meas_s @ meas_s)
            row = r1
        self._Rd = Rd
        # kalman.update's checked arithmetic without its argument conversion (x, P, z,
        # H, Rd are float64 arrays of the right shapes here).  Its covariance floor
        # raises FilterDiverged on a non-finite P and its update on a non-finite x.
        x, P, y, S, nis = _kalman_update_diag(self.x, P, z, H, Rd)
        if P.diagonal().min() <= 0.0:
            raise FilterDiverged("not_positive_definite", "covariance lost positive diagonal")
        # Error-state reset of the misalignment.
        self.C_ms_est = self.C_ms_est @ _dcm_from_rotvec(x[:3])
        x[:3] = 0.0
        self.x, self.P = x, P
        self.n_updates += 1
        p00, p11, p22 = P[0, 0], P[1, 1], P[2, 2]
        sigma = math.sqrt(max(float(p00 + p11 + p22), 0.0))  # = self.sigma
        means_m = sums_m / T  # (mean rate, mean specific force) of the interval
        self.last = FilterUpdate(self.n_updates, y, S, nis, sigma, means_m[3:],
                                 means_m[:3], self.C_ms_est.copy(),
                                 P[:3, :3].copy())


def _dcm_from_rotvec(phi: Array) -> Array:
    """:func:`alignenv.nav.rotations.dcm_from_rotvec` (Rodrigues, same series below
    1e-6 rad) written out on Python floats: ``I + a [phi x] + b [phi x]^2``."""
    x, y, z = phi.tolist()
    th2 = x * x + y * y + z * z
    a, b = rodrigues_coefficients(th2)
    # [phi x]^2 = phi phi^T - th2 I
    return np.array([
        [1.0 + b * (x * x - th2), -a * z + b * x * y, a * y + b * x * z],
        [a * z + b * x * y, 1.0 + b * (y * y - th2), -a * x + b * y * z],
        [-a * y + b * x * z, a * x + b * y * z, 1.0 + b * (z * z - th2)],
    ])


def _skew_sum(V: Array, c: Array) -> Array:
    """``sum_k c_k [v_k x]`` for the columns v_k of *V* (3, M)."""
    return skew(V @ c)
