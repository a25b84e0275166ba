"""The v1 filter's model (:mod:`alignenv.estimation.nav_filter` runs it): its
configuration, error states, error dynamics, discretisation and measurement rows.

Error states (order :data:`NAV_STATE_BLOCKS`; the errors are *true minus estimate*
except where the spec fixes otherwise):

=====================  ====  ===============================================================
block                  size  meaning
=====================  ====  ===============================================================
``attitude``           3     ``psi = rotvec(C_ns_true C_ns_hat^T)`` (NED)
``velocity``           3     ``dv = v_hat - v_true`` (NED, slave station)
``accel_bias``         3     slave accelerometer bias (slave axes) [m/s^2]
``gyro_bias``          3     slave gyro bias [rad/s]
``mounting``           3     ``C_ms_true = C_ms_est exp([dmu x])`` (slave axes)
``latency``            1     ``L``: a message tagged ``tag`` holds the master's solution at
                             ``tag - nominal_latency_s - L`` [s]
``flexure``            6     GM2 flexure angle (3) and rate (3), master axes (filter's model)
``lever_arm``          3     residual of the lever arm, master axes [m]
``accel_scale``        3     ``diag(E_a)`` of ``y = (I + E) x + b T``
``gyro_scale``         3     ``diag(E_g)``
``accel_cross``        6     off-diagonal ``E_a`` (``CROSS_COUPLING_INDEX`` order)
``gyro_cross``         6     off-diagonal ``E_g``
``droop``              3     quasi-static flexure per g ``d`` [rad/g], master axes: the angle
                             ``d (n - 1)`` with ``n`` the master's load factor (v0's block)
``master_attitude``    3     the master's ``psi_m = rotvec(C_nm_true C_nm_msg^T)`` (NED)
``master_velocity``    3     the master's ``dv_m = v_msg - v_true`` (NED)
=====================  ====  ===============================================================

Error dynamics (psi-angle form, Titterton & Weston §12.3.2, Groves eq. 14.48/14.64 short
term: the position-error, gravity-error and transport-rate-error couplings are dropped;
over minutes of alignment they are below 1e-7 rad/s and 1e-4 m/s^2).  With the compensated
increments ``x_c = (I + E_hat)^-1 (y - b_hat dt)`` the instrument error of a rate or specific
force is ``dx = db + dE x`` to first order, so

    psi_dot = -[w_in x] psi - C_ns_hat (db_g + diag(w) ds_g + X(w) dc_g + n_g)
    dv_dot  = [f_n x] psi - [(2 w_ie + w_en) x] dv
              + C_ns_hat (db_a + diag(f) ds_a + X(f) dc_a + n_a)
    dv_m_dot = [f_n x] psi_m        (the master's own tilt coupling, sensors/master.py)

with ``w`` the compensated slave rate, ``f`` the compensated specific force (slave axes),
``f_n`` the strapdown's mean NED specific force, ``X(v)`` the cross-coupling rows
(``d(offdiag(E) v)/dc``).  The biases are random walks with the bias instability's
increment variance (``2 sigma_bi^2 / tau`` per second, v0's lumped model), the flexure
is the filter's own second-order Gauss-Markov model (:func:`~alignenv.sensors.flexure.gm2_discrete`,
exact), every other block is constant.  Over a propagation interval ``tau`` (at most
``max_propagation_s``, always ending at an update) the filter accumulates
``A = int F dt`` sample by sample along its own INS solution and uses
``Phi = I + A + A^2 / 2`` and ``Qd = (Phi Qc Phi^T + Qc) tau / 2`` (trapezoidal);
``Qc`` holds ARW^2 (attitude), VRW^2 (velocity) and the bias random walks.

Measurements (derivations in docs/estimation.md, "The v1 filter"): a message tagged
``tag`` is applied after the first IMU sample at or after ``tag``, against the INS
solution at the message's validity time ``t' = tag - nominal_latency_s - L_hat``,
interpolated from a short history of the INS (linear in velocity, slerp in attitude;
closed-loop corrections are applied to the history too).

* velocity: ``z_v = v_hat(t') - (v_msg + C_nm_p (w_em x r))`` with the predicted master
  attitude ``C_nm_p = C_ns_hat C_sm_est exp(-[th_hat x])``, the master's rate relative to
  the Earth ``w_em`` (master axes) and the lever arm ``r = r_nominal + dr_hat`` (master
  axes), ``R = velocity_noise^2 I`` plus the station vibration (:func:`measurement_noise`).
  ``w_em`` is the message's body rate less the Earth rate, ``w_msg - C_mn w_ie``
  (``master_motion="message"``, v1), or the slave gyro's
  ``exp([th_hat x]) C_ms_est (w - C_sn w_ie) - th_dot_hat`` (``"slave"``);
* attitude: ``z_a = rotvec(C_ns_hat(t') (C_nm_msg exp([th_hat x]) C_ms_est)^T)``,
  ``R = attitude_noise^2 I`` plus the vibration (H's rotations from the INS, not the
  noisy message).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import require
from alignenv.estimation.kalman import symmetrize
from alignenv.nav.rotations import (
    CROSS_COUPLING_INDEX,
    dcm_from_rotvec_batch,
    rotvec_from_dcm_batch,
    skew_batch,
)
from alignenv.sensors import (
    FlexureConfig,
    ImuErrorModel,
    TriadErrors,
    VibrationConfig,
    navigation,
    tactical,
)
from alignenv.sensors.flexure import gm2_discrete
from alignenv.units import deg_per_h, deg_per_sqrt_h, micro_g_per_sqrt_hz, milli_g

Array = NDArray[np.float64]

__all__ = ["NAV_STATE_BLOCKS", "NAV_MEASUREMENTS", "FRAMES", "MASTER_MOTION",
           "NavFilterConfig", "state_blocks", "initial_covariance", "process_noise_density",
           "integrated_dynamics", "discretize", "discretize_rows", "propagate_covariance",
           "VelocityContext", "master_rate_n", "velocity_residual", "velocity_rows",
           "attitude_residual", "attitude_rows", "vibration_variance", "measurement_noise"]

NAV_STATE_BLOCKS: dict[str, int] = {
    "attitude": 3,
    "velocity": 3,
    "accel_bias": 3,
    "gyro_bias": 3,
    "mounting": 3,
    "latency": 1,
    "flexure": 6,
    "lever_arm": 3,
    "accel_scale": 3,
    "gyro_scale": 3,
    "accel_cross": 6,
    "gyro_cross": 6,
    "droop": 3,
    "master_attitude": 3,
    "master_velocity": 3,
}
NAV_MEASUREMENTS = ("velocity", "attitude")
#: Where the master's body rate, acceleration and load factor come from
#: (:attr:`NavFilterConfig.master_motion`).
MASTER_MOTION = ("message", "slave")
#: The message fields of ``master_motion="message"`` (sensors/link.py FIELDS).
_MOTION_FIELDS = {"rate": (3,), "specific_force": (3,)}
#: The frames whose alignment error the filter reports (v1 spec): the slave's case and
#: its accelerometer triad's instrument frame ``C_ni = C_ns exp([phi(E_a) x])``.
FRAMES = ("case", "instrument")
#: The blocks whose totals are plain sums (``x += dx`` at a correction).
_ADDITIVE = ("accel_bias", "gyro_bias", "latency", "flexure", "lever_arm", "accel_scale",
             "gyro_scale", "accel_cross", "gyro_cross", "droop")

_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def _matvec(A: Array, v: Array) -> Array:
    """``A v`` per slot for stacks A (..., p, q), v (..., q)."""
    return (A @ v[..., None])[..., 0]


def _cross_rows(v: Array) -> Array:
    """``d (offdiag(E) v) / dc`` (..., 3, 6) for the off-diagonal entries c of E in the
    order CROSS_COUPLING_INDEX: row i, column k = (i, j) holds ``v_j`` (as filter.py)."""
    out = np.zeros(v.shape[:-1] + (3, 6))
    for k, (i, j) in enumerate(CROSS_COUPLING_INDEX):
        out[..., i, k] = v[..., j]
    return out


# ----------------------------------------------------------------------------- config
def _anchor_slave() -> ImuErrorModel:
    """The slave of anchors.md's table: 1 mg, VRW 100 micro-g/sqrt(Hz), 1 deg/h, ARW
    0.1 deg/sqrt(h), nothing else."""
    return ImuErrorModel(
        gyro=TriadErrors("gyro", bias_sigma=deg_per_h(1.0), noise_density=deg_per_sqrt_h(0.1)),
        accel=TriadErrors("accel", bias_sigma=milli_g(1.0),
                          noise_density=micro_g_per_sqrt_hz(100.0)),
        name="anchors", source="anchors.md, 'How the table was computed'")


@dataclass(frozen=True)
class NavFilterConfig:
    """What the v1 filter assumes (validated at construction; SI units).

    Attributes
    ----------
    states: the carried blocks (estimated), a subset of :data:`NAV_STATE_BLOCKS` that holds
        ``"attitude"`` and ``"velocity"``; laid out in the order of NAV_STATE_BLOCKS.
    consider: Schmidt consider blocks (carried in P and H, never updated); not in *states*.
    measurements: a non-empty subset of ``("velocity", "attitude")``.
    velocity_noise: 1-sigma of a velocity message's error per NED axis [m/s].
    attitude_noise: 1-sigma of an attitude message's error per axis [rad] (1 arcmin).
    prior_mounting_sigma: 1-sigma of the mounting error per slave axis [rad]; the INS starts
        from ``C_nm0 C_ms_nominal``, so it is also the attitude prior (rotated to NED).
    prior_velocity_sigma: 1-sigma of the initial velocity error per NED axis [m/s].
    latency_sigma: prior 1-sigma of the latency residual L [s].
    lever_arm_sigma: prior 1-sigma of the lever-arm residual per master axis [m].
    master_attitude_sigma: prior 1-sigma (N, E, D) of the master's attitude error [rad]
        (sensors/master.py defaults: level 0.05 mrad, heading 0.5 mrad).
    master_velocity_sigma: prior 1-sigma of the master's velocity error per axis [m/s].
    mounting_random_walk: process noise of the mounting [rad/sqrt(s)] (0: constant).
    imu_rate_hz: the slave IMU's rate [Hz].
    slave_model, master_model: the assumed error models (noise -> Qc, biases, scale factor
        and axis_rms -> priors; v0's FilterConfig.honest reading).
    flexure: the filter's flexure model (GM2 per master axis; ``sigma`` its prior).
    droop_sigma: prior 1-sigma of the quasi-static droop ``d`` per master axis [rad/g]
        (zero mean; v0's ``FilterConfig.droop_sigma``, 2 mrad/g, covers the flexible
        wing's 1 mrad/g ``FlexureConfig.droop_per_g``).
    max_propagation_s: the covariance is propagated at most this far apart [s] (and at
        every update).
    nominal_latency_s: the latency the filter compensates before its latency state [s].
    history_s: length of the INS history the validity times are looked up in [s].
    coning: the strapdown's coning option (``"none"`` or ``"two_sample"``).
    rate_lag_samples: the instant an IMU interval's mean rate stands for, in samples before
        the interval's end, when the lever-arm velocity needs the rate at a message's
        validity time (interpolated between those instants; a message waits until the
        history brackets its validity time).  0.5 (default): the middle, right for an
        exactly integrating IMU (and for :mod:`alignenv.estimation.profiles`, and the
        scenario's station truth since b/timing: ``SlaveStation._lever_increments``).
        1.5 reproduced the scenario's earlier AB2 station truth (docs/estimation.md).
    vibration: the structural vibration the filter assumes at the slave station (its
        modes' spectrum, e.g. from a ground vibration test; default none).  Not states:
        its angle and velocity enter R (:func:`measurement_noise`).
    master_motion: where the master's own motion at a message's validity time comes from
        -- its body rate (the lever-arm velocity ``w_em x r``, the attitude rows' latency
        column ``w_nm``), its NED acceleration ``a_m`` (the velocity rows' latency column)
        and its load factor (the droop):

        * ``"message"`` (v1): the message's ``rate`` and ``specific_force`` fields, the
          master IMU's body rate and specific force at the validity time (an IRS sends
          body rates and accelerations on the bus beside its velocity and attitude;
          sensors/link.py).  No lag and none of the pylon's vibration.  In
          covariance-only mode (predictions without values) the ``"slave"`` estimate.
        * ``"slave"``: estimated from the slave's own INS (its gyro less the flexure-rate
          estimate; ``a_m`` the rate of ``v_hat - lever`` over the history interval).
          Right for a rigid, quiet mount (anchors.md's table); on a vibrating pylon the
          slave's gyro carries the vibration's rate into the lever arm and the latency
          column, and the filter takes information that is not there
          (docs/estimation.md, "The master's motion").
    """

    states: tuple[str, ...] = ("attitude", "velocity", "accel_bias", "gyro_bias")
    consider: tuple[str, ...] = ()
    measurements: tuple[str, ...] = ("velocity",)
    velocity_noise: float = 0.05
    attitude_noise: float = math.radians(1.0 / 60.0)
    prior_mounting_sigma: tuple[float, float, float] = (math.radians(1.0),) * 3
    prior_velocity_sigma: float = 0.1
    latency_sigma: float = 0.005
    lever_arm_sigma: float = 0.05
    master_attitude_sigma: tuple[float, float, float] = (0.05e-3, 0.05e-3, 0.5e-3)
    master_velocity_sigma: float = 0.02
    mounting_random_walk: float = 0.0
    imu_rate_hz: float = 120.0
    slave_model: ImuErrorModel = field(default_factory=tactical)
    master_model: ImuErrorModel = field(default_factory=navigation)
    flexure: FlexureConfig = field(default_factory=FlexureConfig.flexible)
    droop_sigma: float = 2e-3
    max_propagation_s: float = 0.02
    nominal_latency_s: float = 0.0
    history_s: float = 0.1
    coning: str = "none"
    rate_lag_samples: float = 0.5
    master_motion: str = "slave"
    vibration: VibrationConfig = field(default_factory=VibrationConfig.off)

    def __post_init__(self) -> None:
        names = tuple(NAV_STATE_BLOCKS)
        require(set(self.states) <= set(names) and {"attitude", "velocity"} <= set(self.states),
                "states", self.states, f"a subset of {names} holding 'attitude' and 'velocity'")
        require(set(self.consider) <= set(names) - {"attitude", "velocity"}, "consider",
                self.consider, "a subset of the blocks other than attitude and velocity")
        both = sorted(set(self.states) & set(self.consider))
        require(not both, "consider", self.consider, f"blocks not also in states (both: {both})")
        require(len(self.measurements) > 0 and set(self.measurements) <= set(NAV_MEASUREMENTS),
                "measurements", self.measurements, f"a non-empty subset of {NAV_MEASUREMENTS}")
        if "attitude" not in self.measurements:
            require("mounting" not in self.states, "states", self.states,
                    "no 'mounting' block without attitude matching (it is unobservable)")
        require(0.0 < self.velocity_noise <= 10.0, "velocity_noise", self.velocity_noise,
                "(0, 10] m/s")
        require(0.0 < self.attitude_noise <= 0.1, "attitude_noise", self.attitude_noise,
                "(0, 0.1] rad")
        for name in ("prior_mounting_sigma", "master_attitude_sigma"):
            v = getattr(self, name)
            require(len(v) == 3 and all(0.0 <= s <= math.radians(30.0) for s in v), name, v,
                    "three values in [0, 30 deg] (rad)")
        require(all(s > 0.0 for s in self.prior_mounting_sigma), "prior_mounting_sigma",
                self.prior_mounting_sigma, "> 0 per axis")
        for name, hi, unit in (("prior_velocity_sigma", 100.0, "m/s"),
                               ("latency_sigma", 1.0, "s"), ("lever_arm_sigma", 5.0, "m"),
                               ("master_velocity_sigma", 100.0, "m/s"),
                               ("droop_sigma", 0.05, "rad/g"),
                               ("mounting_random_walk", 1.0, "rad/sqrt(s)")):
            v = getattr(self, name)
            require(0.0 <= v <= hi, name, v, f"[0, {hi}] {unit}")
        require(self.prior_velocity_sigma > 0.0, "prior_velocity_sigma",
                self.prior_velocity_sigma, "> 0 m/s")
        require(self.imu_rate_hz > 0.0 and math.isfinite(self.imu_rate_hz), "imu_rate_hz",
                self.imu_rate_hz, "finite > 0 Hz")
        require(self.max_propagation_s >= 1.0 / self.imu_rate_hz * (1 - 1e-9)
                and self.max_propagation_s <= 1.0, "max_propagation_s",
                self.max_propagation_s, f"[1 / imu_rate_hz = {1.0 / self.imu_rate_hz:g}, 1] s")
        require(0.0 <= self.nominal_latency_s <= 0.5, "nominal_latency_s",
                self.nominal_latency_s, "[0, 0.5] s")
        require(0.0 <= self.rate_lag_samples <= 3.0, "rate_lag_samples",
                self.rate_lag_samples, "[0, 3] samples")
        need = self.nominal_latency_s + 4.0 * self.latency_sigma + (
            2.0 + self.rate_lag_samples) / self.imu_rate_hz
        require(need <= self.history_s <= 2.0, "history_s", self.history_s,
                f"[nominal_latency_s + 4 latency_sigma + 2 + rate_lag_samples samples = "
                f"{need:.4g}, 2] s")
        require(self.coning in ("none", "two_sample"), "coning", self.coning,
                "'none' or 'two_sample'")
        require(self.master_motion in MASTER_MOTION, "master_motion", self.master_motion,
                " | ".join(map(repr, MASTER_MOTION)))
        require(isinstance(self.vibration, VibrationConfig), "vibration", self.vibration,
                "a VibrationConfig")

    @classmethod
    def anchors(cls, **overrides) -> NavFilterConfig:
        """The 12-state filter of anchors.md's linear-covariance table: attitude, velocity,
        accelerometer and gyro bias; slave 1 mg, 1 deg/h, VRW 100 micro-g/sqrt(Hz), ARW
        0.1 deg/sqrt(h); velocity matching with 0.05 m/s; prior 1 deg per axis, velocity
        0.1 m/s, biases at their 1-sigma; propagation at 50 Hz (100 Hz IMU); perfect master,
        no latency."""
        kw: dict = dict(states=("attitude", "velocity", "accel_bias", "gyro_bias"),
                        measurements=("velocity",), velocity_noise=0.05,
                        prior_mounting_sigma=(math.radians(1.0),) * 3,
                        prior_velocity_sigma=0.1, imu_rate_hz=100.0,
                        slave_model=_anchor_slave(), master_model=ImuErrorModel().perfect(),
                        max_propagation_s=0.02, nominal_latency_s=0.0)
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def v1(cls, **overrides) -> NavFilterConfig:
        """v1's default estimator: velocity + attitude matching with every slave error a
        state (biases, mounting, latency, flexure, droop, lever arm, scale, cross) and the
        master's attitude and velocity errors as consider states; nominal latency at the
        middle of the v1 link's 3-20 ms with a 5 ms prior; the master's motion from the
        messages' rate and specific force (``master_motion="message"``)."""
        kw: dict = dict(states=("attitude", "velocity", "accel_bias", "gyro_bias", "mounting",
                                "latency", "flexure", "lever_arm", "accel_scale", "gyro_scale",
                                "accel_cross", "gyro_cross", "droop"),
                        consider=("master_attitude", "master_velocity"),
                        measurements=("velocity", "attitude"), nominal_latency_s=0.0115,
                        latency_sigma=0.005, master_motion="message")
        kw.update(overrides)
        return cls(**kw)


# ----------------------------------------------------------------------------- model
def state_blocks(config: NavFilterConfig) -> tuple[dict[str, slice], int, NDArray[np.bool_]]:
    """The layout of the carried blocks (states and consider, NAV_STATE_BLOCKS order):
    ``(blocks, n, consider_mask)``."""
    carried = set(config.states) | set(config.consider)
    blocks: dict[str, slice] = {}
    k = 0
    for name, size in NAV_STATE_BLOCKS.items():
        if name in carried:
            blocks[name] = slice(k, k + size)
            k += size
    mask = np.zeros(k, dtype=bool)
    for name in config.consider:
        mask[blocks[name]] = True
    return blocks, k, mask


def _bias_variance(tr: TriadErrors) -> tuple[float, float]:
    """(prior variance, random-walk intensity per second) of a lumped bias state:
    turn-on plus instability, ``2 sigma_bi^2 / tau`` (v0's lumped model)."""
    const = tr.bias_sigma if tr.enabled("bias") else 0.0
    gm = tr.bias_instability_sigma if tr.enabled("bias_instability") else 0.0
    return const**2 + gm**2, 2.0 * gm**2 / tr.bias_correlation_time


def process_noise_density(config: NavFilterConfig, blocks: dict[str, slice], n: int) -> Array:
    """The diagonal of the white process noise ``Qc`` (n,) [state units^2 / s]: ARW^2 on
    the attitude, VRW^2 on the velocity (Groves eq. 14.83), the bias random walks, the
    mounting random walk; zero elsewhere (the flexure is discretised exactly apart)."""
    q = np.zeros(n)
    g, a = config.slave_model.gyro, config.slave_model.accel
    q[blocks["attitude"]] = g.noise_density**2 if g.enabled("noise") else 0.0
    q[blocks["velocity"]] = a.noise_density**2 if a.enabled("noise") else 0.0
    for name, tr in (("accel_bias", a), ("gyro_bias", g)):
        if name in blocks:
            q[blocks[name]] = _bias_variance(tr)[1]
    if "mounting" in blocks:
        q[blocks["mounting"]] = config.mounting_random_walk**2
    return q


def initial_covariance(config: NavFilterConfig, blocks: dict[str, slice], n: int,
                       C_ns0: Array) -> Array:
    """P0 (k, n, n) of slots whose INS starts at ``C_ns_hat0 = C_nm_msg0 C_ms_nominal``
    (*C_ns0* (k, 3, 3)) and ``v_hat0 = v_msg0 + lever``.

    The initial INS errors are the mounting error and the master's:
    ``psi0 = C_ns0 dmu0 + psi_m0 + C_nm0 theta0`` and ``dv0 = dv_m0 + e_v`` with
    ``e_v ~ N(0, prior_velocity_sigma^2 I)``, so P0 holds ``P_psi = C P_mu C^T + P_psi_m
    + C_nm P_theta C_nm^T`` and the cross-covariances with the carried ``mounting``,
    ``master_attitude``, ``flexure`` and ``master_velocity`` blocks
    (``C_nm0 = C_ns0 C_sm_nominal``; the reset's mounting estimate is the nominal)."""
    cfg, b = config, blocks
    C = np.asarray(C_ns0, dtype=float)
    k = C.shape[0]
    P = np.zeros((k, n, n))
    pa, pv = b["attitude"], b["velocity"]
    P_mu = np.diag(np.square(cfg.prior_mounting_sigma))
    P_psi = C @ P_mu @ np.swapaxes(C, 1, 2)
    if "mounting" in b:
        P[:, b["mounting"], b["mounting"]] = P_mu
        P[:, pa, b["mounting"]] = C @ P_mu
    P_m = np.diag(np.square(cfg.master_attitude_sigma))
    P_psi = P_psi + P_m
    if "master_attitude" in b:
        P[:, b["master_attitude"], b["master_attitude"]] = P_m
        P[:, pa, b["master_attitude"]] = P_m
    P[:, pv, pv] = np.eye(3) * cfg.prior_velocity_sigma**2
    P_vm = np.eye(3) * cfg.master_velocity_sigma**2
    P[:, pv, pv] += P_vm
    if "master_velocity" in b:
        P[:, b["master_velocity"], b["master_velocity"]] = P_vm
        P[:, pv, b["master_velocity"]] = P_vm
    fx = cfg.flexure
    if "flexure" in b:
        s0 = b["flexure"].start
        P_th = np.diag(np.square(fx.sigma))
        ang, rate = slice(s0, s0 + 3), slice(s0 + 3, s0 + 6)
        P[:, ang, ang] = P_th
        P[:, rate, rate] = np.diag(np.square(np.asarray(fx.natural_frequency) * fx.sigma))
        # psi0 carries C_nm0 theta0 (the first message's slave attitude ignores the flexure)
        # -- C_nm0 ~ C_ns0 here (mounting small against the flexure's own size).
        P_psi = P_psi + C @ P_th @ np.swapaxes(C, 1, 2)
        P[:, pa, ang] = C @ P_th
    P[:, pa, pa] = P_psi
    for name, tr in (("accel_bias", cfg.slave_model.accel), ("gyro_bias", cfg.slave_model.gyro)):
        if name in b:
            P[:, b[name], b[name]] = np.eye(3) * max(_bias_variance(tr)[0], 1e-30)
    for name, tr in (("accel_scale", cfg.slave_model.accel),
                     ("gyro_scale", cfg.slave_model.gyro)):
        if name in b:
            sf = tr.scale_factor_sigma if tr.enabled("scale_factor") else 0.0
            P[:, b[name], b[name]] = np.eye(3) * max(sf**2, 1e-30)
    for name, tr in (("accel_cross", cfg.slave_model.accel),
                     ("gyro_cross", cfg.slave_model.gyro)):
        if name in b:
            # the cone model's off-diagonal entries: variance axis_rms^2 / 2 (filter.py)
            ax = tr.axis_rms if tr.enabled("axis") else 0.0
            P[:, b[name], b[name]] = np.eye(6) * max(ax**2 / 2.0, 1e-30)
    if "latency" in b:
        P[:, b["latency"], b["latency"]] = max(cfg.latency_sigma**2, 1e-30)
    if "lever_arm" in b:
        P[:, b["lever_arm"], b["lever_arm"]] = np.eye(3) * max(cfg.lever_arm_sigma**2, 1e-30)
    if "droop" in b:
        # the reset's droop angle d (n0 - 1) is taken as zero (trimmed flight, n0 ~ 1)
        P[:, b["droop"], b["droop"]] = np.eye(3) * max(cfg.droop_sigma**2, 1e-30)
    # the upper blocks were written; mirror them
    upper = np.triu(np.ones((n, n), dtype=bool), 1)
    P = np.where(upper[None], P, np.swapaxes(P, 1, 2)) if n > 1 else P
    P[:, np.arange(n), np.arange(n)] = np.maximum(np.diagonal(P, axis1=1, axis2=2), 1e-30)
    return P


#: The names of the accumulated integrals of the F blocks over a propagation interval.
_ACC = ("win", "cor", "fx", "C", "Cw", "Cwx", "Cf", "Cfx")


def integrated_dynamics(blocks: dict[str, slice], n: int, acc: dict[str, Array]) -> Array:
    """``A = int F dt`` (S, n, n) over one propagation interval from the accumulated
    integrals (each (S, 3, 3) or (S, 3, 6)): ``win = int [w_in x]``, ``cor =
    int [(2 w_ie + w_en) x]``, ``fx = int [f_n x]``, ``C = int C_ns``, ``Cw = int C diag(w)``,
    ``Cwx = int C X(w)``, ``Cf``, ``Cfx`` likewise with the specific force (module
    docstring's error dynamics)."""
    b = blocks
    S = acc["C"].shape[0]
    A = np.zeros((S, n, n))
    pa, pv = b["attitude"], b["velocity"]
    A[:, pa, pa] = -acc["win"]
    A[:, pv, pa] = acc["fx"]
    A[:, pv, pv] = -acc["cor"]
    for blk, row, key, sign in (("gyro_bias", pa, "C", -1.0), ("gyro_scale", pa, "Cw", -1.0),
                                ("gyro_cross", pa, "Cwx", -1.0), ("accel_bias", pv, "C", 1.0),
                                ("accel_scale", pv, "Cf", 1.0), ("accel_cross", pv, "Cfx", 1.0)):
        if blk in b:
            A[:, row, b[blk]] = sign * acc[key]
    if "master_attitude" in b and "master_velocity" in b:
        A[:, b["master_velocity"], b["master_attitude"]] = acc["fx"]
    return A


def _moving_rows(blocks: dict[str, slice]) -> NDArray[np.intp]:
    """The rows of Phi that differ from the identity: the INS errors, the master's velocity
    error (coupled to its tilt) and the flexure."""
    rows: list[int] = []
    for name in ("attitude", "velocity", "flexure", "master_velocity"):
        if name in blocks:
            rows += list(range(blocks[name].start, blocks[name].stop))
    return np.array(sorted(rows), dtype=np.intp)


def _flexure_model(config: NavFilterConfig, m: int, dt: float) -> tuple[Array, Array]:
    """``(Phi, Qd)`` (6, 6) of the flexure block (angles 0:3, rates 3:6) over m samples."""
    fx = config.flexure
    Phi, Qd = np.zeros((6, 6)), np.zeros((6, 6))
    for a in range(3):
        Ph, Q = gm2_discrete(fx.natural_frequency[a], fx.damping[a], fx.sigma[a], m * dt)
        idx = [a, 3 + a]
        Phi[np.ix_(idx, idx)] = Ph
        Qd[np.ix_(idx, idx)] = Q
    return Phi, Qd


def discretize_rows(config: NavFilterConfig, blocks: dict[str, slice], n: int, A_R: Array,
                    tau: Array, m: NDArray[np.intp] | None = None
                    ) -> tuple[NDArray[np.intp], Array, Array, Array]:
    """The discrete model of one interval in compact form (what the filter uses).

    *A_R* (S, |R|, n): the rows ``R`` (:func:`_moving_rows`) of ``A = int F dt`` (A's other
    rows are zero).  Returns ``(R, Phi_R, Q_R, q)``: the rows of ``Phi = I + A + A^2 / 2``
    (S, |R|, n); the rows R of ``Qd = (Phi Qc Phi^T + Qc) / 2`` (S, |R|, n), with
    ``Qc = diag(process_noise_density) tau`` (trapezoidal); and ``q`` (S, n) the diagonal of
    Qd outside R (``Qc`` itself: Phi is the identity there).  The flexure rows and noise are
    :func:`gm2_discrete` over the *m* samples of *tau* (``m dt = tau``).  The full Qd is
    Q_R in the rows R, its transpose in the columns R, q on the other diagonal entries
    (:func:`discretize`)."""
    R = _moving_rows(blocks)
    ar = np.arange(R.size)
    Phi_R = A_R + 0.5 * (A_R[:, :, R] @ A_R)
    Phi_R[:, ar, R] += 1.0
    qc = process_noise_density(config, blocks, n)
    Qc = qc[None, :] * tau[:, None]  # (S, n)
    # (Phi Qc Phi^T)[R, j] = Phi_R[:, j] Qc_j outside R, Phi_R Qc Phi_R^T on R
    W = Phi_R * Qc[:, None, :]
    Q_R = W.copy()
    Q_R[:, :, R] = W @ np.swapaxes(Phi_R, 1, 2)
    Q_R *= 0.5
    Q_R[:, ar, R] += 0.5 * Qc[:, R]
    Q_R[:, :, R] = 0.5 * (Q_R[:, :, R] + np.swapaxes(Q_R[:, :, R], 1, 2))
    if "flexure" in blocks:
        s0 = blocks["flexure"].start
        f = slice(s0, s0 + 6)
        fr = np.flatnonzero((R >= s0) & (R < s0 + 6))
        for mm in np.unique(m):
            sel = np.flatnonzero(m == mm)
            Phi_f, Qd_f = _flexure_model(config, int(mm), 1.0 / config.imu_rate_hz)
            blk = Phi_R[sel][:, fr]
            blk[:, :, f] = Phi_f
            Phi_R[np.ix_(sel, fr)] = blk
            qb = Q_R[sel][:, fr]
            qb[:, :, f] = Qd_f
            Q_R[np.ix_(sel, fr)] = qb
    q = Qc.copy()
    q[:, R] = 0.0
    return R, Phi_R, Q_R, q


def discretize(config: NavFilterConfig, blocks: dict[str, slice], n: int, A: Array,
               tau: Array, m: NDArray[np.intp] | None = None) -> tuple[Array, Array, Array]:
    """:func:`discretize_rows` from the full ``A`` (S, n, n) with the full ``Qd`` (S, n, n):
    ``(R, Phi_R, Qd)`` (studies; the filter uses the compact form)."""
    R = _moving_rows(blocks)
    R, Phi_R, Q_R, q = discretize_rows(config, blocks, n, A[:, R], tau, m)
    S = A.shape[0]
    Qd = np.zeros((S, n, n))
    Qd[:, np.arange(n), np.arange(n)] = q
    Qd[:, R, :] = Q_R
    Qd[:, :, R] = np.swapaxes(Q_R, 1, 2)
    return R, Phi_R, Qd


def propagate_covariance(P: Array, R: NDArray[np.intp], Phi_R: Array, Qd: Array) -> Array:
    """``Phi P Phi^T + Qd`` for a Phi that is the identity outside the rows *R*
    (per-slot stacked products, O(|R| n^2)); *Qd* full (S, n, n)."""
    P = P.copy()
    P[:, R, :] = Phi_R @ P
    P[:, :, R] = P @ np.swapaxes(Phi_R, 1, 2)
    return symmetrize(P + Qd)


def _propagate_rows(P: Array, R: NDArray[np.intp], Phi_R: Array, Q_R: Array,
                    q: Array) -> Array:
    """:func:`propagate_covariance` with the compact Qd of :func:`discretize_rows` (the
    filter's): only the rows and columns R and the other diagonal entries change; the
    columns R are the exact mirror of the rows (symmetric by construction)."""
    n = P.shape[-1]
    out = np.zeros(n, dtype=bool)
    out[R] = True
    other = np.flatnonzero(~out)
    P = P.copy()
    P[:, R, :] = Phi_R @ P  # rows R of Phi P
    PRR = (P[:, R, :] @ np.swapaxes(Phi_R, 1, 2)) + Q_R[:, :, R]  # (Phi P Phi^T + Qd)[R, R]
    P[:, R, :] += Q_R  # rows R outside the R columns are now final
    P[:, np.ix_(R, R)[0], np.ix_(R, R)[1]] = 0.5 * (PRR + np.swapaxes(PRR, 1, 2))
    P[:, other[:, None], R[None, :]] = np.swapaxes(P[:, R[:, None], other[None, :]], 1, 2)
    P[:, other, other] += q[:, other]
    return P


# ----------------------------------------------------------------------------- measurements
@dataclass
class VelocityContext:
    """What the velocity and attitude rows are linearised at (per slot, leading S): the INS
    at the validity time and the current estimates."""

    C_ns: Array  # (S, 3, 3) C_ns_hat at t'
    v_n: Array  # (S, 3) v_hat at t'
    w_s: Array  # (S, 3) compensated slave rate omega_is (slave axes) [rad/s]
    w_ie_n: Array  # (S, 3) Earth rate in NED [rad/s]
    w_in_n: Array  # (S, 3) navigation-frame rate in NED [rad/s]
    C_ms: Array  # (S, 3, 3) mounting estimate
    r_m: Array  # (S, 3) lever arm estimate (master axes) [m]
    theta: Array  # (S, 3) flexure angle estimate (master axes) [rad]
    theta_dot: Array  # (S, 3) flexure rate estimate [rad/s]
    a_m: Array  # (S, 3) the master's NED acceleration at t' [m/s^2]
    #: (S,) ``n - 1``, the master's load factor less one (the droop's factor); None: 0.
    #: *theta* is then the total flexure angle estimate, GM2 plus ``d_hat (n - 1)``.
    droop_load: Array | None = None
    #: (S, 3) the master's body rate relative to the Earth, ``w_em = w_im - C_mn w_ie``
    #: (master axes) at t', from the message (``master_motion="message"``); None: from
    #: the slave's gyro, ``exp([th x]) C_ms (w_s - C_sn w_ie) - th_dot``.
    w_em: Array | None = None
    #: (S, 3) the master's angular acceleration (master axes) [rad/s^2] with *w_em* from
    #: the message: the lever-arm velocity is then the master's at the validity time while
    #: the INS is read at the estimated one, so a latency error ``dL`` also delays the
    #: lever arm's rate by ``C_nm (alpha x r) dL`` (:func:`velocity_rows`).  None: zero.
    alpha_em: Array | None = None


def _left_jacobian(theta: Array) -> Array:
    """``exp([(th + d) x]) = exp([(J d) x]) exp([th x])`` to first order in d:
    ``J = I + [th x] / 2`` (S, 3, 3) (small th; the flexure angle's Jacobian)."""
    return _EYE3 + 0.5 * skew_batch(theta)


def _lever(ctx: VelocityContext) -> tuple[Array, Array, Array]:
    """The lever-arm velocity ``C_nm_p (w_em x r)`` (S, 3), the predicted master attitude
    ``C_nm_p = C_ns C_sm exp(-[th x])`` and the master rate ``w_em`` (master axes: the
    message's, or the slave gyro's rotated to master axes less the flexure rate)."""
    E = dcm_from_rotvec_batch(ctx.theta)
    C_sm = np.swapaxes(ctx.C_ms, 1, 2)
    C_nm = ctx.C_ns @ C_sm @ np.swapaxes(E, 1, 2)
    if ctx.w_em is not None:
        w_m = ctx.w_em
    else:
        w_es = ctx.w_s - _matvec(np.swapaxes(ctx.C_ns, 1, 2), ctx.w_ie_n)
        w_m = _matvec(E @ ctx.C_ms, w_es) - ctx.theta_dot
    return _matvec(C_nm, np.cross(w_m, ctx.r_m)), C_nm, w_m


def master_rate_n(ctx: VelocityContext) -> Array:
    """The master's NED rate relative to the navigation frame, ``w_nm = C_nm_p w_em +
    w_ie - w_in`` (S, 3) [rad/s] (the attitude rows' latency column; with the slave's
    rate it is ``C_ns w_s - w_in - C_nm th_dot``)."""
    _, C_nm, w_m = _lever(ctx)
    return _matvec(C_nm, w_m) + ctx.w_ie_n - ctx.w_in_n


def velocity_residual(ctx: VelocityContext, v_msg: Array) -> Array:
    """``z_v = v_hat(t') - (v_msg + C_nm_p (w_em x r))`` (S, 3) [m/s]."""
    lev, _, _ = _lever(ctx)
    return ctx.v_n - (v_msg + lev)


def velocity_rows(ctx: VelocityContext, blocks: dict[str, slice], n: int) -> Array:
    """``H_v`` (S, 3, n) of :func:`velocity_residual` (first order; docs/estimation.md):
    ``z_v = dv - [v_l x] psi + C_nm ([u x] (C_ms dmu + dth) + [w x] dr) + a_L dL - dv_m``
    with ``u = w x r`` (``v_l`` the lever-arm velocity, ``w``, ``r`` the master rate and
    lever arm) and ``a_L = a_m``, or ``a_m + C_nm (alpha x r)`` when the rate is the
    message's (``ctx.alpha_em`` the master's angular acceleration), plus, when the master
    rate is the slave gyro's (``ctx.w_em`` None), its
    errors ``C_nm ([r x][w' x] (C_ms dmu + dth) + [r x] dth_dot + [r x] C_ms dw_s)`` with
    ``dw_s = db_g + diag(w_s) ds_g + X(w_s) dc_g`` and ``w'`` the rate without the
    flexure rate."""
    b = blocks
    S = ctx.C_ns.shape[0]
    H = np.zeros((S, 3, n))
    lev, C_nm, w_m = _lever(ctx)
    wx, rx = skew_batch(w_m), skew_batch(ctx.r_m)
    C_ms_now = dcm_from_rotvec_batch(ctx.theta) @ ctx.C_ms  # exp([th x]) C_ms_est
    H[:, :, b["attitude"]] = -skew_batch(lev)
    H[:, :, b["velocity"]] = _EYE3
    # the rotation errors of C_nm (mounting, flexure angle) turn u = w_m x r and, with the
    # slave's rate, the master rate w' = exp([th x]) C_ms w_es: [u x] (+ [r x][w' x])
    slave_rate = ctx.w_em is None
    Cwr = C_nm @ skew_batch(np.cross(w_m, ctx.r_m))
    if slave_rate:
        Cwr = Cwr + C_nm @ rx @ skew_batch(w_m + ctx.theta_dot)
    if "mounting" in b:
        H[:, :, b["mounting"]] = Cwr @ C_ms_now
    if "flexure" in b:
        s0 = b["flexure"].start
        H[:, :, s0:s0 + 3] = Cwr @ _left_jacobian(ctx.theta)
        if slave_rate:
            H[:, :, s0 + 3:s0 + 6] = C_nm @ rx
    if "droop" in b and ctx.droop_load is not None:
        # the angle d (n - 1) rotates the lever arm as the flexure angle does (its rate
        # d dn/dt, ~1e-3 rad/s at 1 g/s, is not modelled: 4 mm/s at 4 m)
        H[:, :, b["droop"]] = (Cwr @ _left_jacobian(ctx.theta)) * ctx.droop_load[:, None, None]
    if "lever_arm" in b:
        H[:, :, b["lever_arm"]] = C_nm @ wx
    if slave_rate:
        Crg = C_nm @ rx @ C_ms_now
        if "gyro_bias" in b:
            H[:, :, b["gyro_bias"]] = Crg
        if "gyro_scale" in b:
            H[:, :, b["gyro_scale"]] = Crg * ctx.w_s[:, None, :]
        if "gyro_cross" in b:
            H[:, :, b["gyro_cross"]] = Crg @ _cross_rows(ctx.w_s)
    if "latency" in b:
        # the message (velocity and rate) is dL older than the INS reading: the master's
        # acceleration, plus with the message's rate the lever-arm velocity's own rate
        # C_nm (alpha x r) (up to 10 m/s^2 in a wing rock: 3.5 rad/s^2 at 2.9 m)
        col = ctx.a_m
        if ctx.w_em is not None and ctx.alpha_em is not None:
            col = col + _matvec(C_nm, np.cross(ctx.alpha_em, ctx.r_m))
        H[:, :, b["latency"]] = col[:, :, None]
    if "master_velocity" in b:
        H[:, :, b["master_velocity"]] = -_EYE3
    return H


def attitude_residual(ctx: VelocityContext, C_nm_msg: Array) -> Array:
    """``z_a = rotvec(C_ns_hat(t') (C_nm_msg exp([th x]) C_ms_est)^T)`` (S, 3) [rad, NED]."""
    pred = C_nm_msg @ dcm_from_rotvec_batch(ctx.theta) @ ctx.C_ms
    return rotvec_from_dcm_batch(ctx.C_ns @ np.swapaxes(pred, 1, 2))


def attitude_rows(ctx: VelocityContext, C_nm_msg: Array, blocks: dict[str, slice],
                  n: int) -> Array:
    """``H_a`` (S, 3, n) of :func:`attitude_residual`: ``z_a = -psi + C_nm (C_ms dmu + dth)
    + w_nm dL + psi_m`` (first order) with ``w_nm`` the master's NED rate
    (:func:`master_rate_n`: the message's, or the slave's from its INS less the flexure
    rate estimate), ``C_nm C_ms = C_ns_hat`` and ``C_nm`` the INS's prediction
    (*C_nm_msg* is not used in H: see the comment).  The flexure angle enters through
    the left Jacobian of ``exp([(th + d) x])``."""
    b = blocks
    S = ctx.C_ns.shape[0]
    H = np.zeros((S, 3, n))
    H[:, :, b["attitude"]] = -_EYE3
    # C_nm from the INS, C_ns_hat C_sm_est exp(-[th x]), not from the (noisy) message: a
    # message-rotated H makes the unobservable psi + C dmu look observable (a 0.3 mrad
    # noise turns a 17 mrad prior into 1e-5 rad of spurious signal per update)
    C_nm = ctx.C_ns @ np.swapaxes(ctx.C_ms, 1, 2) @ np.swapaxes(
        dcm_from_rotvec_batch(ctx.theta), 1, 2)
    if "mounting" in b:
        H[:, :, b["mounting"]] = ctx.C_ns
    if "flexure" in b:
        s0 = b["flexure"].start
        H[:, :, s0:s0 + 3] = C_nm @ _left_jacobian(ctx.theta)
    if "droop" in b and ctx.droop_load is not None:
        # the droop angle d (n - 1) enters as the flexure angle does (v0's "droop" block)
        H[:, :, b["droop"]] = (C_nm @ _left_jacobian(ctx.theta)) * ctx.droop_load[:, None, None]
    if "latency" in b:
        # the master's NED rate (the message is the master's: with the slave's rate, its
        # flexure rate estimate is taken out, else L gets spurious information in level
        # flight)
        H[:, :, b["latency"]] = master_rate_n(ctx)[:, :, None]
    if "master_attitude" in b:
        H[:, :, b["master_attitude"]] = _EYE3
    return H


def vibration_variance(vibration: VibrationConfig) -> tuple[Array, Array]:
    """The stationary variances (3,) of the station's vibration angle [rad^2] and velocity
    [(m/s)^2] per master axis: the modes' sums, ``sum angular_rms^2`` and ``sum
    (linear_rms / omega_n)^2`` (a mode's velocity has the rms ``linear_rms / omega_n``,
    :class:`~alignenv.sensors.flexure.VibrationMode`)."""
    ang, vel = np.zeros(3), np.zeros(3)
    for m in vibration.modes:
        ang += np.asarray(m.angular_rms, dtype=float) ** 2
        vel += (np.asarray(m.linear_rms, dtype=float) / m.omega_n) ** 2
    return ang, vel


def measurement_noise(config: NavFilterConfig, C_nm: Array, kind: str) -> Array:
    """The diagonal of R (S, 3) of a velocity or attitude residual: the message's noise
    plus the station's vibration (velocity, angle) that the master's message does not
    hold, ``noise^2 + diag(C_nm diag(s_vib^2) C_mn)`` (master axes rotated to NED; the
    vibration's off-diagonal NED terms are dropped).

    The vibration is narrow-band (5-10 Hz, lightly damped), not white: as R it is an
    approximation.  Without it the attitude residual's vibration (0.2 mrad against the
    0.29 mrad message noise) drove every closed-loop correction, and the reset Jacobian
    turned those corrections into heading information that was not there
    (docs/estimation.md, "The pylon's vibration in R")."""
    ang, vel = vibration_variance(config.vibration)
    if kind == "velocity":
        noise, var = config.velocity_noise, vel
    else:
        noise, var = config.attitude_noise, ang
    return noise ** 2 + np.einsum("sij,j,sij->si", C_nm, var, C_nm)
