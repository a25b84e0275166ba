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
  axes), ``R = velocity_noise^2 I``.  ``w_em`` is the message's body rate less the Earth
  rate, ``w_msg - C_mn w_ie`` (``master_motion="message"``, v1), or the slave gyro's
  ``exp([th_hat x]) C_ms_est (w - C_sn w_ie) - th_dot_hat`` (``"slave"``);
* attitude: ``z_a = rotvec(C_ns_hat(t') (C_nm_msg exp([th_hat x]) C_ms_est)^T)``,
  ``R = attitude_noise^2 I`` (H's rotations from the INS, not the noisy message).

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
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from alignenv.batching import SingleView
from alignenv.errors import FilterDiverged, require
from alignenv.estimation.kalman import symmetrize, update_batch
from alignenv.nav import earth
from alignenv.nav.rotations import (
    CROSS_COUPLING_INDEX,
    dcm_from_rotvec_batch,
    rotvec_from_dcm_batch,
    skew_batch,
    slerp_dcm_batch,
)
from alignenv.nav.strapdown import StrapdownBatch
from alignenv.sensors import (
    FlexureConfig,
    ImuErrorModel,
    TriadErrors,
    VibrationConfig,
    navigation,
    tactical,
)
from alignenv.sensors.flexure import gm2_discrete
from alignenv.units import G0, deg_per_h, deg_per_sqrt_h, micro_g_per_sqrt_hz, milli_g

Array = NDArray[np.float64]

__all__ = ["NAV_STATE_BLOCKS", "NAV_MEASUREMENTS", "FRAMES", "NavFilterConfig",
           "NavFilterBatch", "NavFilter", "NavUpdate", "state_blocks", "initial_covariance",
           "process_noise_density", "integrated_dynamics", "discretize", "discretize_rows",
           "propagate_covariance",
           "velocity_residual", "velocity_rows", "attitude_residual", "attitude_rows",
           "master_rate_n", "MASTER_MOTION", "measurement_noise", "vibration_variance",
           "VelocityContext"]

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
    ``z_v = dv - [v_l x] psi + C_nm ([u x] (C_ms dmu + dth) + [w x] dr) + a_m dL - dv_m``
    with ``u = w x r`` (``v_l`` the lever-arm velocity, ``w``, ``r`` the master rate and
    lever arm), plus, when the master rate is the slave gyro's (``ctx.w_em`` None), its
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
        H[:, :, b["latency"]] = ctx.a_m[:, :, None]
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

    def _frame_J(self, frame: str) -> Array:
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
        J = self._frame_J(frame)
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
        motion = cfg.master_motion == "message" and not self._cov_only
        ctx = self._context(rows, t_valid, vals if motion else None)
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

