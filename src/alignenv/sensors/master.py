"""The master INS: indicated navigation states, its own IMU, and the alignment-error metrics.

Lipton §3.6.1: the master is "assumed perfectly pre-aligned to an independent
reference frame"; any error in the master's *memory* of that frame is
transferred to the slave, and the total slave error is the superposition of
the master's memory error and the master-slave (transfer) misalignment.

**The memory error (v0).**  Per episode the master carries an attitude error
``psi_m0`` (rotation vector in NED; level components with sigma ``level_sigma``,
heading with ``heading_sigma``) and a constant position error (NED, sigma
``position_sigma``); its indicated velocity has white noise of sigma
``velocity_noise_sigma`` per axis on every sample.  The indicated attitude is

    C_nm_ind = exp(-[psi x]) @ C_nm      (~ (I - [psi x]) C_nm)

i.e. ``C_nm = exp([psi x]) C_nm_ind``, ``psi = rotvec(C_nm C_nm_ind^T)``: the
psi-angle convention of the slave INS (v1 spec), with ``psi`` the rotation from
the indicated to the true attitude.  Called without the errors, the indicated
attitude and velocity are exactly v0's (constant ``psi_m0``, no velocity error
besides the white noise).

**The navigation error dynamics (v1).**  Along the flight, the indicated states carry
the master's free-inertial error over the episode (tens of seconds to minutes), integrated
from the memory error at t = 0 along the *actual* attitude and specific force (the
psi-angle error equations of Titterton & Weston ch. 12 and Groves 2nd ed. ch. 14 in the
local-navigation frame, short term: the Earth-rate, transport-rate, Coriolis and
gravity-error couplings dropped).  The master IMU's errors are its biases as drawn for the
slot, held constant over the episode: ``b_g = a0_g + b_g,GM(0)``, ``b_a = a0_a +
b_a,GM(0)`` [rad/s, m/s^2] (turn-on bias plus the Gauss-Markov state at reset; measured
minus true), in master axes.  With the psi convention above the measured rate ``w + b_g``
gives ``d psi / dt = -C_nm b_g`` and the specific force ``f + b_a`` gives ``d dv / dt =
C_nm_ind (f_b + b_a) - C_nm f_b = f_n x psi + C_nm b_a`` (to first order in the errors),
with ``C_nm`` and ``f_n = C_nm f_b`` the true attitude and NED specific force at each
instant::

    d psi_m / dt = -C_nm(t) b_g,                      psi_m(0) = psi_m0
    d dv_m / dt  = f_n(t) x psi_m + C_nm(t) b_a,      dv_m(0)  = dv_m0

with ``dv_m0 ~ N(0, initial_velocity_sigma^2)`` per NED axis and ``dv := v_ind - v_true``.
:meth:`MasterInsBatch.propagate` integrates them by the trapezoidal rule over each
interval between the samples it is given (the first interval after a reset starts at t = 0
with the reset's ``C_nm`` and ``f_n``), which is exact for constant ``C_nm`` and ``f_n``
(``psi`` is then linear in t and ``f x psi`` with it); in a turn its error per interval h
is ``h^3 / 12`` times the second derivative of the integrand (h = 1/120 s: about 5e-8 m/s
over 30 s of a 60 deg turn).  (Issue 16's ``psi_m0 + C_nm eps_g t`` is this with ``eps_g =
-b_g``: a gyro reading ``+b_g`` turns the indicated frame ahead of the true one, so psi,
the rotation from indicated to true, drifts by ``-C_nm b_g``; the tests check the sign
against a strapdown integration.) The indicated velocity is ``v + dv_m(t) + white noise``.
In a 60 deg turn the heading error now matters: the horizontal specific force ``g tan 60
deg`` = 17 m/s^2 times psi_D = 0.5 mrad grows the velocity error by ~9 mm/s per second,
turning with the aircraft.

What the error model leaves out, for a navigation-grade master (0.0035 deg/h, 25 micro-g,
psi_m0 ~ 0.05 / 0.5 mrad) over 60 s at 200 m/s: the Earth- and transport-rate coupling
``-w_in x psi`` (at most ~1e-4 rad/s x 0.5 mrad x 60 s = 3 micro-rad, against the 50
micro-rad level sigma); Coriolis on dv (~1.5e-4 /s x 0.02 m/s x 60 s = 0.2 mm/s) and the
vertical-channel gravity error (2 g / R dh, ~0.3 mm/s after 100 s); the second order in
the errors (``|psi| |b_a| t`` = 7 micro-m/s and ``|f| |psi|^2 t / 2`` = 0.07 mm/s in level
flight, 0.15 mm/s in a 60 deg turn); the bias's Gauss-Markov wander after reset and the
IMU's noise (the increments the master measures carry them; its navigation errors use the
biases at reset); the Schuler loop (84 min).  The position error stays constant.
``psi_m0`` and the biases are drawn independently: a master aligned in level flight would
have a tilt near ``-b_a / g`` that cancels the level velocity growth, so the independent
draw is the conservative case.

**Body motion (v1).**  Real aircraft buses carry an IRS's body rates and body
accelerations beside its velocity and attitude.  :meth:`MasterInsBatch.body_motion` gives
them from the master IMU's *measured* increments (master axes): at the end time of each
IMU interval j, from the interval means ``x_j = d_j / dt`` extrapolated half an interval,
``x(t_j) ~ 1.5 x_j - 0.5 x_{j-1}`` (``x_{-1} := x_0`` right after a reset; the last
interval's mean is kept per slot across calls).  For a smooth signal the interval mean is
``x(t_j) - x' dt / 2 + x'' dt^2 / 6 - x''' dt^3 / 24``, so the extrapolation's error is
``-x'' dt^2 / 3 + x''' dt^3 / 4`` (``-3/8 x'' dt^2`` would be that of point samples at the
interval midpoints): 2.5e-4 rad/s for the roll rate of a 20 deg, 0.5 Hz wing rock at
120 Hz.  The IMU's white noise is amplified by ``sqrt(1.5^2 + 0.5^2)`` = 1.58.

The master IMU (at the CG, in master axes) is an :class:`~alignenv.sensors.imu.Imu`
with its own error model (navigation grade by default).  :class:`MasterInsBatch`
holds N masters (slots); :class:`MasterIns` is its N = 1 case.

Defaults are *assumed* (the thesis and anchors.md give no numbers for the
navigation solution): a navigation-grade INS in flight, level 0.05 mrad
(10 arcsec), heading 0.5 mrad (0.03 deg), velocity noise 0.01 m/s, position 1 m,
initial velocity error 0.02 m/s per axis.  The last is a GNSS-aided master: an
unaided one with a 0.05 mrad Schuler tilt has a velocity error of the order of
``g sigma_level / w_s`` = 9.8 x 5e-5 / 1.24e-3 = 0.4 m/s.  The IMU is the
``navigation`` preset (HG9900-class, anchors.md "Sensor grades").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from alignenv.batching import SingleView
from alignenv.errors import ConfigError, require
from alignenv.nav.earth import radii
from alignenv.nav.rotations import dcm_from_rotvec_batch, whole_angle
from alignenv.units import G0

from .imu import Imu, ImuBatch, slot_indices
from .model import ImuErrorModel
from .presets import navigation

Array = NDArray[np.float64]

__all__ = [
    "MasterIns",
    "MasterInsBatch",
    "MasterInsConfig",
    "mounting_error",
    "total_alignment_error",
    "transfer_alignment_error",
]


@dataclass(frozen=True)
class MasterInsConfig:
    """Master INS error magnitudes (SI) and its IMU model and rate.

    Attributes
    ----------
    level_sigma, heading_sigma: 1-sigma of the memory error psi_m0 (NED north/east, down)
        [rad].
    velocity_noise_sigma: white noise on every indicated velocity [m/s].
    position_sigma: constant NED position error per axis [m].
    imu: the master IMU's error model (navigation grade); its biases drive the error
        dynamics.
    imu_rate_hz: the master IMU's rate [Hz].
    initial_velocity_sigma: 1-sigma of the velocity error dv_m0 at t = 0 per NED axis
        [m/s] (default 0.02: assumed, a GNSS-aided navigation-grade master; see the module
        docstring).  Used only when the indicated velocity is asked with a time.
    """

    level_sigma: float = 0.05e-3
    heading_sigma: float = 0.5e-3
    velocity_noise_sigma: float = 0.01
    position_sigma: float = 1.0
    imu: ImuErrorModel = field(default_factory=navigation)
    imu_rate_hz: float = 120.0
    initial_velocity_sigma: float = 0.02

    def __post_init__(self) -> None:
        for name, hi, unit in (("level_sigma", 0.1, "rad"), ("heading_sigma", 0.5, "rad"),
                               ("velocity_noise_sigma", 100.0, "m/s"),
                               ("position_sigma", 1e4, "m"),
                               ("initial_velocity_sigma", 100.0, "m/s")):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) and 0.0 <= v <= hi,
                    name, v, f"[0, {hi}] {unit}")
        require(isinstance(self.imu, ImuErrorModel), "imu", self.imu, "an ImuErrorModel")
        require(math.isfinite(self.imu_rate_hz) and self.imu_rate_hz > 0.0, "imu_rate_hz",
                self.imu_rate_hz, "finite > 0 [Hz]")


class MasterInsBatch:
    """The master INS of N slots (episodes): ``MasterInsBatch(config, n)``, then
    :meth:`reset` the slots.

    Attributes
    ----------
    attitude_error_n: (N, 3) memory error psi_m0 (NED rotation vector) [rad]
        (also ``memory_error``); the attitude error at t = 0.
    velocity_error_0: (N, 3) velocity error dv_m0 at t = 0 (NED) [m/s].
    position_error_n: (N, 3) constant position error (NED) [m].
    gyro_bias_m, accel_bias_m: (N, 3) the master IMU's biases at reset (turn-on +
        Gauss-Markov state; master axes) that drive the error dynamics [rad/s, m/s^2].
    psi_m, dv_m: (N, 3) the attitude and velocity errors (NED) [rad, m/s] at
        ``error_time``, the last sample :meth:`propagate` reached (psi_m0 and dv_m0 at
        reset).
    error_time: (N,) the time of that sample [s since the slot's reset].
    imu: the masters' :class:`~alignenv.sensors.imu.ImuBatch`.
    """

    def __init__(self, config: MasterInsConfig | None, n: int) -> None:
        self.config = MasterInsConfig() if config is None else config
        require(isinstance(self.config, MasterInsConfig), "config", self.config,
                "MasterInsConfig")
        self.imu = ImuBatch(self.config.imu, n, self.config.imu_rate_hz)
        self.n = self.imu.n
        self.attitude_error_n = np.zeros((self.n, 3))
        self.velocity_error_0 = np.zeros((self.n, 3))
        self.position_error_n = np.zeros((self.n, 3))
        self.gyro_bias_m = np.zeros((self.n, 3))
        self.accel_bias_m = np.zeros((self.n, 3))
        self.psi_m = np.zeros((self.n, 3))
        self.dv_m = np.zeros((self.n, 3))
        self.error_time = np.zeros(self.n)
        # the last sample's true C_nm and f_n (the trapezoid's left node)
        self._C_last = np.tile(np.eye(3), (self.n, 1, 1))
        self._f_last = np.tile([0.0, 0.0, -G0], (self.n, 1))
        # the last IMU interval's mean rate and specific force (body_motion), per slot
        self._motion_last = np.zeros((self.n, 2, 3))
        self._motion_started = np.zeros(self.n, dtype=bool)
        self._C_ind_n = np.tile(np.eye(3), (self.n, 1, 1))  # C_{n_ind n} per slot
        self._vel_rngs: list[np.random.Generator | None] = [None] * self.n

    @property
    def memory_error(self) -> Array:
        """(N, 3) the master's memory error psi_n [rad] (= ``attitude_error_n``)."""
        return self.attitude_error_n

    def reset(self, slots: Sequence[int], rngs: Sequence[np.random.Generator],
              C_nm0: Array | None = None, f_n0: Array | None = None) -> None:
        """New episodes in *slots*: each slot's IMU errors, then its memory and position
        errors and its velocity-noise stream (v0's draws, in v0's order), then its initial
        velocity error dv_m0 (three normals), from its Generator in *rngs* only.  The
        errors restart at t = 0 (``psi_m = psi_m0``, ``dv_m = dv_m0``).

        *C_nm0* (k, 3, 3) and *f_n0* (k, 3) are the true attitude and NED specific force
        at t = 0, where :meth:`propagate`'s first interval starts (:meth:`set_start`; None
        = the identity and level flight, ``(0, 0, -G0)``)."""
        idx = slot_indices(slots, self.n)
        C_nm0, f_n0 = self._start_inputs(idx, C_nm0, f_n0)  # checked before any draw
        rngs = list(rngs)
        self.imu.reset(idx, rngs)  # checks the Generators; consumes each one's IMU draws first
        c = self.config
        z = np.array([rng.standard_normal(6) for rng in rngs]).reshape(idx.size, 6)
        for i, rng in zip(idx, rngs, strict=True):
            # = np.random.default_rng(seed)
            self._vel_rngs[i] = np.random.Generator(np.random.PCG64(rng.integers(0, 2**63)))
        # v1's draws come after v0's, so a slot's v0 draws are unchanged
        z_v = np.array([rng.standard_normal(3) for rng in rngs]).reshape(idx.size, 3)
        sigma = np.array([c.level_sigma, c.level_sigma, c.heading_sigma])
        self.attitude_error_n[idx] = sigma * z[:, :3]
        self.position_error_n[idx] = c.position_sigma * z[:, 3:]
        self.velocity_error_0[idx] = c.initial_velocity_sigma * z_v
        self._C_ind_n[idx] = dcm_from_rotvec_batch(-self.attitude_error_n[idx])
        self.gyro_bias_m[idx] = self.imu.gyro_bias[idx] + self.imu.gyro_bias_instability[idx]
        self.accel_bias_m[idx] = (self.imu.accel_bias[idx]
                                  + self.imu.accel_bias_instability[idx])
        self.psi_m[idx] = self.attitude_error_n[idx]
        self.dv_m[idx] = self.velocity_error_0[idx]
        self.error_time[idx] = 0.0
        self._C_last[idx] = np.eye(3)
        self._f_last[idx] = (0.0, 0.0, -G0)
        self._motion_started[idx] = False
        self.set_start(idx, C_nm0, f_n0)

    def set_start(self, slots: Sequence[int] | NDArray[np.intp], C_nm0: Array | None = None,
                  f_n0: Array | None = None) -> None:
        """Set the true attitude ``C_nm`` (k, 3, 3) and NED specific force ``f_n`` (k, 3)
        [m/s^2] at t = 0 of *slots* (reset, not yet propagated), the left node of
        :meth:`propagate`'s first interval; None keeps it.  No draws."""
        idx = slot_indices(slots, self.n)
        C_nm0, f_n0 = self._start_inputs(idx, C_nm0, f_n0)
        moved = self.error_time[idx] != 0.0
        if moved.any():
            i = int(idx[np.flatnonzero(moved)[0]])
            require(False, "slots", i, "slots reset and not yet propagated (error_time 0)")
        if C_nm0 is not None:
            self._C_last[idx] = C_nm0
        if f_n0 is not None:
            self._f_last[idx] = f_n0

    def _start_inputs(self, idx: NDArray[np.intp], C_nm0: Array | None,
                      f_n0: Array | None) -> tuple[Array | None, Array | None]:
        """*C_nm0* (k, 3, 3) and *f_n0* (k, 3) as float arrays, shapes checked (None kept)."""
        C = None if C_nm0 is None else np.asarray(C_nm0, dtype=float)
        f = None if f_n0 is None else np.asarray(f_n0, dtype=float)
        if C is not None:
            require(C.shape == (idx.size, 3, 3), "C_nm0.shape", C.shape,
                    f"({idx.size}, 3, 3), one per slot")
        if f is not None:
            require(f.shape == (idx.size, 3), "f_n0.shape", f.shape,
                    f"({idx.size}, 3), one per slot")
        return C, f

    # ---------------------------------------------------------- error dynamics
    def propagate(self, t: Array, C_nm: Array, f_n: Array) -> tuple[Array, Array]:
        """Advance each slot's errors to its K sample times; returns ``psi_m`` and
        ``dv_m`` (N, K, 3) [rad, m/s] (NED) at them.

        *t* (N, K) [s since the slot's reset, non-decreasing, after ``error_time``],
        *C_nm* (N, K, 3, 3) and *f_n* (N, K, 3) [m/s^2] the true attitude and NED specific
        force at those times.  Per interval ``h = t_k - t_{k-1}`` from the stored last
        sample (t = 0 and the reset's ``C_nm``, ``f_n`` after a reset), the trapezoidal
        rule on the module docstring's equations::

            psi_k = psi_{k-1} - h/2 (C_{k-1} + C_k) b_g
            dv_k  = dv_{k-1} + h/2 (g_{k-1} + g_k),   g = f_n x psi + C_nm b_a

        (exact for constant ``C_nm`` and ``f_n``).  The last sample becomes the next call's
        start.  A non-finite time or truth stays in its slot (which stays non-finite until
        its reset)."""
        tt = np.asarray(t, dtype=float)
        C = np.asarray(C_nm, dtype=float)
        f = np.asarray(f_n, dtype=float)
        require(tt.ndim == 2 and tt.shape[0] == self.n, "t.shape", tt.shape,
                f"({self.n}, K) [s since the slot's reset]")
        lead = tt.shape
        require(C.shape == lead + (3, 3), "C_nm.shape", C.shape, f"{lead + (3, 3)}")
        require(f.shape == lead + (3,), "f_n.shape", f.shape, f"{lead + (3,)}")
        h = np.diff(np.concatenate([self.error_time[:, None], tt], axis=1), axis=1)
        back = h < 0.0  # NaN compares False: a non-finite time stays in its slot
        if back.any():
            i = int(np.flatnonzero(back.any(axis=1))[0])
            require(False, f"t[{i}]", tt[i].tolist(), f"non-decreasing times from slot {i}'s "
                    f"last sample, {float(self.error_time[i])!r} s")
        if lead[1] == 0:
            return np.zeros(lead + (3,)), np.zeros(lead + (3,))
        # the nodes: the stored last sample, then the K samples (N, K + 1, ...)
        C_all = np.concatenate([self._C_last[:, None], C], axis=1)
        f_all = np.concatenate([self._f_last[:, None], f], axis=1)
        half_h = 0.5 * h[..., None]
        # d psi / dt = -C_nm b_g (per-slot matvec, no 2-D BLAS)
        psi_dot = -np.einsum("nkij,nj->nki", C_all, self.gyro_bias_m)
        psi = self.psi_m[:, None] + np.cumsum(half_h * (psi_dot[:, :-1] + psi_dot[:, 1:]),
                                              axis=1)
        # d dv / dt = f_n x psi + C_nm b_a
        psi_all = np.concatenate([self.psi_m[:, None], psi], axis=1)
        dv_dot = (np.cross(f_all, psi_all)
                  + np.einsum("nkij,nj->nki", C_all, self.accel_bias_m))
        dv = self.dv_m[:, None] + np.cumsum(half_h * (dv_dot[:, :-1] + dv_dot[:, 1:]), axis=1)
        self.psi_m = psi[:, -1].copy()
        self.dv_m = dv[:, -1].copy()
        self.error_time = tt[:, -1].copy()
        self._C_last = C[:, -1].copy()
        self._f_last = f[:, -1].copy()
        return psi, dv

    def body_motion(self, dth_m: Array, dv_m: Array) -> tuple[Array, Array]:
        """The master's body rate ``omega_ib`` [rad/s] and specific force [m/s^2] (N, K,
        3) (master axes) at the end time of each of the K IMU intervals, from its measured
        increments *dth_m*, *dv_m* (N, K, 3) over them: the interval means ``x_j = d_j /
        dt`` extrapolated half an interval, ``1.5 x_j - 0.5 x_{j-1}`` (``x_{-1} := x_0``
        right after a reset; the last interval's mean is kept per slot across calls).
        Error ``-x'' dt^2 / 3 + x''' dt^3 / 4`` for a smooth signal (module docstring)."""
        dth = np.asarray(dth_m, dtype=float)
        dv = np.asarray(dv_m, dtype=float)
        require(dth.ndim == 3 and dth.shape[0] == self.n and dth.shape[2] == 3,
                "dth_m.shape", dth.shape, f"({self.n}, K, 3)")
        require(dv.shape == dth.shape, "dv_m.shape", dv.shape, f"{dth.shape}")
        k = dth.shape[1]
        if k == 0:
            return np.zeros(dth.shape), np.zeros(dth.shape)
        x = np.stack([dth, dv], axis=2) / self.imu.dt  # (N, K, 2, 3) interval means
        last = np.where(self._motion_started[:, None, None], self._motion_last, x[:, 0])
        prev = np.concatenate([last[:, None], x[:, :-1]], axis=1)
        out = 1.5 * x - 0.5 * prev
        self._motion_last = x[:, -1].copy()
        self._motion_started[:] = True
        return out[:, :, 0], out[:, :, 1]

    # --------------------------------------------------------- indicated states
    def indicated_attitude(self, C_nm: Array, psi: Array | None = None) -> Array:
        """Indicated ``C_nm`` (N, 3, 3) or (N, K, 3, 3) from the true one:
        ``exp(-[psi x]) @ C_nm`` with the memory error psi_m0 (*psi* None: v0) or the
        attitude errors *psi* (N, 3) or (N, K, 3) [rad] (:meth:`propagate`'s)."""
        C = np.asarray(C_nm, dtype=float)
        require(C.ndim >= 3 and C.shape[0] == self.n and C.shape[-2:] == (3, 3),
                "C_nm.shape", C.shape, f"({self.n}, 3, 3) or ({self.n}, K, 3, 3)")
        if psi is None:
            return self._C_ind_n.reshape((self.n,) + (1,) * (C.ndim - 3) + (3, 3)) @ C
        p = np.asarray(psi, dtype=float)
        require(p.shape == C.shape[:-2] + (3,), "psi.shape", p.shape,
                f"{C.shape[:-2] + (3,)}, one per attitude")
        return dcm_from_rotvec_batch(-p) @ C

    def indicated_velocity(self, v_n: Array, dv: Array | None = None) -> Array:
        """Indicated NED velocity (N, 3) or (N, K, 3): truth + white noise (fresh draws per
        call, each slot's from its own stream), plus the velocity errors *dv* of the same
        shape [m/s] (:meth:`propagate`'s) when given (the noise draws are the same)."""
        v = np.asarray(v_n, dtype=float)
        require(v.ndim >= 2 and v.shape[0] == self.n and v.shape[-1] == 3, "v_n.shape",
                v.shape, f"({self.n}, 3) or ({self.n}, K, 3)")
        d = None if dv is None else np.asarray(dv, dtype=float)
        if d is not None:
            require(d.shape == v.shape, "dv.shape", d.shape, f"{v.shape}, one per velocity")
        e = np.empty(v.shape)
        for i, g in enumerate(self._vel_rngs):
            g.standard_normal(out=e[i])  # type: ignore[union-attr]
        out = v + self.config.velocity_noise_sigma * e
        return out if d is None else out + d

    def indicated_position(self, lat: Array, lon: Array, alt: Array) -> tuple[Array, Array, Array]:
        """Indicated geodetic positions (N,) [rad, rad, m]: truth + the constant NED offset."""
        lat, lon, alt = (np.asarray(v, dtype=float).reshape(self.n) for v in (lat, lon, alt))
        rm, rn = np.array([radii(float(p)) for p in lat]).T
        dn, de, dd = self.position_error_n.T
        return lat + dn / (rm + alt), lon + de / ((rn + alt) * np.cos(lat)), alt - dd

    def measure(self, dtheta_true_m: Array, dv_true_m: Array) -> tuple[Array, Array]:
        """The master IMUs' increments (N, K, 3) from the true CG increments in master axes."""
        return self.imu.measure(dtheta_true_m, dv_true_m)


class MasterIns(SingleView):
    """The master INS of one episode: ``MasterIns(config, rng[, C_nm0, f_n0])``;
    :meth:`reset` redraws.
    The N = 1 case of :class:`MasterInsBatch`.

    Attributes
    ----------
    attitude_error_n: (3,) memory error psi_m0 (NED rotation vector) [rad].
    velocity_error_0: (3,) velocity error dv_m0 at t = 0 (NED) [m/s].
    position_error_n: (3,) constant position error (NED) [m].
    psi_m, dv_m: (3,) the errors at ``error_time``, the last propagated sample.
    imu: the master's :class:`~alignenv.sensors.imu.Imu`.
    batch: the :class:`MasterInsBatch` of one slot that holds the state.
    """

    _BATCH = MasterInsBatch

    def __init__(self, config: MasterInsConfig | None = None,
                 rng: np.random.Generator | None = None, C_nm0: Array | None = None,
                 f_n0: Array | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng={rng!r} is invalid; allowed: a numpy.random.Generator")
        self._attach(MasterInsBatch(config, 1))
        self.reset(rng, C_nm0, f_n0)

    def _attach(self, batch: MasterInsBatch) -> None:
        self.batch = batch
        self.config = batch.config
        self.imu = Imu.of_batch(batch.imu)

    @staticmethod
    def _one(a: Array | None) -> Array | None:
        return None if a is None else np.asarray(a, dtype=float)[None]

    def reset(self, rng: np.random.Generator, C_nm0: Array | None = None,
              f_n0: Array | None = None) -> None:
        """Draw a new episode's errors (IMU, memory, position, dv_m0); *C_nm0* (3, 3) and
        *f_n0* (3,) the true attitude and NED specific force at t = 0
        (:meth:`MasterInsBatch.reset`)."""
        self.batch.reset([0], [rng], self._one(C_nm0), self._one(f_n0))

    def set_start(self, C_nm0: Array | None = None, f_n0: Array | None = None) -> None:
        """Set the true attitude (3, 3) and NED specific force (3,) at t = 0; no draws."""
        self.batch.set_start([0], self._one(C_nm0), self._one(f_n0))

    @property
    def attitude_error_n(self) -> Array:
        return self.batch.attitude_error_n[0].copy()

    @property
    def position_error_n(self) -> Array:
        return self.batch.position_error_n[0].copy()

    @property
    def velocity_error_0(self) -> Array:
        return self.batch.velocity_error_0[0].copy()

    @property
    def psi_m(self) -> Array:
        return self.batch.psi_m[0].copy()

    @property
    def dv_m(self) -> Array:
        return self.batch.dv_m[0].copy()

    @property
    def error_time(self) -> float:
        return float(self.batch.error_time[0])

    def propagate(self, t: Array, C_nm: Array, f_n: Array) -> tuple[Array, Array]:
        """``psi_m``, ``dv_m`` (K, 3) at the times *t* (K,) along the true attitude (K, 3, 3)
        and NED specific force (K, 3) (:meth:`MasterInsBatch.propagate`)."""
        psi, dv = self.batch.propagate(np.asarray(t, dtype=float)[None],
                                       np.asarray(C_nm, dtype=float)[None],
                                       np.asarray(f_n, dtype=float)[None])
        return psi[0], dv[0]

    def body_motion(self, dth_m: Array, dv_m: Array) -> tuple[Array, Array]:
        """Body rate and specific force (K, 3) from the measured increments (K, 3)
        (:meth:`MasterInsBatch.body_motion`)."""
        w, f = self.batch.body_motion(np.asarray(dth_m, dtype=float)[None],
                                      np.asarray(dv_m, dtype=float)[None])
        return w[0], f[0]

    def indicated_attitude(self, C_nm: Array, psi: Array | None = None) -> Array:
        """Indicated ``C_nm`` (3, 3) or (K, 3, 3) from the true one; *psi* (3,) or (K, 3)
        the attitude errors (None: the constant memory error, v0)."""
        return self.batch.indicated_attitude(np.asarray(C_nm, dtype=float)[None],
                                             self._one(psi))[0]

    def indicated_velocity(self, v_n: Array, dv: Array | None = None) -> Array:
        """Indicated NED velocity (3,) or (K, 3): truth + white noise (fresh draws per call)
        + the velocity errors *dv* (same shape) when given."""
        return self.batch.indicated_velocity(np.asarray(v_n, dtype=float)[None],
                                             self._one(dv))[0]

    def indicated_position(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """Indicated geodetic position [rad, rad, m]: truth + the constant NED offset."""
        la, lo, al = self.batch.indicated_position(lat, lon, alt)
        return float(la[0]), float(lo[0]), float(al[0])

    def measure(self, dtheta_true_m: Array, dv_true_m: Array) -> tuple[Array, Array]:
        """The master IMU's increments (K, 3) from the true CG increments in master axes."""
        return self.imu.measure(dtheta_true_m, dv_true_m)


def transfer_alignment_error(C_ns_slave: Array, C_nm_master: Array, C_ms_true: Array) -> float:
    """Whole angle of the slave's attitude relative to the one the master transfers [rad].

    ``Phi = whole_angle(C_ns_slave^T C_nm_master C_ms_true)`` with the
    master's *indicated* ``C_nm_master``: the master-slave misalignment
    (Lipton §3.6.1), blind to the master's own memory error.
    """
    return whole_angle(np.asarray(C_ns_slave).T @ np.asarray(C_nm_master) @ C_ms_true)


def total_alignment_error(C_ns_slave: Array, C_nm_true: Array, C_ms_true: Array) -> float:
    """Whole angle of the slave's attitude relative to the true NED frame [rad].

    ``whole_angle(C_ns_slave^T C_nm_true C_ms_true)``: the superposition of
    the master's memory error and the transfer misalignment (Lipton §3.6.1).
    """
    return whole_angle(np.asarray(C_ns_slave).T @ np.asarray(C_nm_true) @ C_ms_true)


def mounting_error(C_ms_est: Array, C_ms_true: Array) -> float:
    """Whole angle between an estimated and the true mounting [rad].

    Equals :func:`transfer_alignment_error` for ``C_ns_slave = C_nm_master @ C_ms_est``.
    """
    return whole_angle(np.asarray(C_ms_est).T @ np.asarray(C_ms_true))
