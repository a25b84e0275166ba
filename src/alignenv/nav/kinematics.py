"""Rigid-body kinematics shared by the simulation, sensor and estimation layers (numpy only).

* :func:`lever_arm_specific_force`: the specific force at a body-fixed point;
* :func:`step_delta_v`: the velocity increment of one step of JSBSim's discrete flight;
* :func:`discrete_increments`, :class:`IncrementIntegrator`: ideal IMU increments of
  JSBSim's discrete flight, batched over a leading slot axis N.

Everything broadcasts over leading axes: a single series is (K, 3), a batch of N slots
(N, K, 3).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def cross(a: Array, b: Array) -> Array:
    """Row-wise cross product of (..., 3) arrays, broadcasting like ``numpy.cross``:
    ``(a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0)`` (without ``numpy.cross``'s axis
    handling, which dominates for small arrays)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    c0 = a1 * b2 - a2 * b1
    out = np.empty(c0.shape + (3,))
    out[..., 0] = c0
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def lever_arm_specific_force(f: Array | float, omega: Array, omegadot: Array, r: Array) -> Array:
    """Specific force at body point *r*: ``f + omegadot x r + omega x (omega x r)``.

    All arguments in body axes, broadcasting over leading axes: *f*, *omega*,
    *omegadot* (3,), (K, 3) or (N, K, 3); *r* (3,) (one point for all) or per slot
    (N, 1, 3).  *omega* must be the inertial rate omega_ib (thesis §3.6.3: the slave
    accelerometers sense the master's motion plus the lever-arm terms).
    """
    return f + lever_arm_acceleration(omega, omegadot, r)


def lever_arm_acceleration(omega: Array, omegadot: Array, r: Array) -> Array:
    """Acceleration of body point *r* relative to the origin,
    ``omegadot x r + omega x (omega x r)`` (shapes as :func:`lever_arm_specific_force`),
    the centripetal term by the triple product ``omega x (omega x r) = omega (omega . r)
    - r |omega|^2``."""
    r = np.asarray(r, dtype=np.float64)
    w = np.asarray(omega, dtype=np.float64)
    w_r = (w * r).sum(axis=-1)[..., None]
    w_w = (w * w).sum(axis=-1)[..., None]
    return cross(omegadot, r) + w * w_r - r * w_w


def step_delta_v(f_start: Array, f_before: Array, dth_before: Array, dth: Array,
                 dt: float) -> Array:
    """Velocity increment of each step of JSBSim's discrete flight (:class:`IncrementIntegrator`)::

        F_k  = 1.5 f_k - 0.5 C_{b_k b_{k-1}} f_{k-1},   C_{b_k b_{k-1}} f ~= f - dtheta_{k-1} x f
        dv_k = (F_k - dtheta_k x F_k / 2) dt

    Row-wise on (..., 3) arrays: *f_start* the specific force at the start of the
    step, *f_before* and *dth_before* the specific force and angle increment of
    the step before, *dth* the step's angle increment.
    """
    F = 1.5 * f_start - 0.5 * (f_before - cross(dth_before, f_before))
    return (F - 0.5 * cross(dth, F)) * dt


#: Rows of an increment integrator's state (..., 4, 3).
OMEGA_PREV, F_PREV2, F_PREV, DTH_PREV = range(4)


def discrete_increments(w: Array, fa: Array, dth_prev: Array, dt: float) -> tuple[Array, Array]:
    """Per-step increments of JSBSim's discrete flight (:class:`IncrementIntegrator`).

    For K steps, step j running from state j-1 to state j: *w* (..., K+1, 3) the rates
    ``omega_{-1} .. omega_{K-1}`` at the steps' starts (then the last state's), *fa*
    (..., K+2, 3) the specific forces ``f_{-2} .. f_{K-1}``, *dth_prev* (..., 3) the
    angle increment of step -1 (the one that ended at state -1):

    * ``dtheta_j = omega_{j-1} dt`` (rectangular Euler: the rate at the step's start);
    * ``dv_j = step_delta_v(f_{j-1}, f_{j-2}, dtheta_{j-1}, dtheta_j, dt)`` (Adams-Bashforth 2).

    Returns ``(dtheta, dv)`` (..., K, 3).
    """
    dth = w[..., :-1, :] * dt
    dth_before = np.empty_like(dth)
    dth_before[..., 0, :] = dth_prev
    dth_before[..., 1:, :] = dth[..., :-1, :]
    return dth, step_delta_v(fa[..., 1:-1, :], fa[..., :-2, :], dth_before, dth, dt)


def _histories(state: Array, omega: Array, f: Array, w: Array, fa: Array) -> None:
    """Fill the histories *w* (..., K+1, 3), *fa* (..., K+2, 3) of
    :func:`discrete_increments` from a *state* (..., 4, 3) and the K new states."""
    w[..., 0, :] = state[..., OMEGA_PREV, :]
    w[..., 1:, :] = omega
    fa[..., :2, :] = state[..., F_PREV2:F_PREV + 1, :]
    fa[..., 2:, :] = f


def _advance(state: Array, w: Array, fa: Array, dth: Array) -> None:
    """The *state* (..., 4, 3) after the steps of :func:`discrete_increments` (in place)."""
    state[..., OMEGA_PREV, :] = w[..., -1, :]
    state[..., F_PREV2:F_PREV + 1, :] = fa[..., -2:, :]
    state[..., DTH_PREV, :] = dth[..., -1, :]


def _interval_sums(x: Array, substeps: int) -> Array:
    """Sums of consecutive blocks of *substeps* rows of (..., K, 3) -> (..., K/m, 3)."""
    if substeps == 1:
        return x
    return x.reshape(*x.shape[:-2], -1, substeps, 3).sum(axis=-2)


class IncrementIntegrator:
    """Ideal IMU increments (delta-theta, delta-v) consistent with JSBSim's discrete flight,
    for N slots at once: ``IncrementIntegrator(dt, substeps, n=1)``.

    JSBSim advances attitude by rectangular Euler with the rate at the start
    of each step and inertial velocity by 2nd-order Adams-Bashforth
    (``simulation/integrator/*`` defaults).  The body therefore turns at the
    constant rate ``omega_k`` over step k, and the inertial acceleration is
    the constant ``1.5 a_k - 0.5 a_{k-1}``.  The exact outputs of an ideal
    rate-integrating gyro and velocity-integrating accelerometer over that
    step are

    * ``dtheta_k = omega_k dt``
    * ``dv_k = (F_k - dtheta_k x F_k / 2) dt`` with
      ``F_k = 1.5 f_k - 0.5 C_{b_k b_{k-1}} f_{k-1}`` (first order in the
      step's rotation, which is below 1e-2 rad at 120 Hz; :func:`step_delta_v`),

    and the increments of an IMU interval of *substeps* steps are their sums
    (what the instruments integrate; coning and sculling are the strapdown's
    job).  The integrator carries the previous step of every slot across calls
    (:attr:`state` (N, 4, 3)).

    Shapes: ``reset(slots, omega0 (S, 3), f0 (S, 3))``, ``__call__(omega (N, K, 3),
    f (N, K, 3)) -> (N, K/substeps, 3)`` twice.  With ``n = 1`` the single forms
    ``reset(omega0 (3,), f0 (3,))`` and ``__call__((K, 3), (K, 3)) -> (K/substeps, 3)``
    are the same computation.
    """

    def __init__(self, dt: float, substeps: int = 1, n: int = 1) -> None:
        if substeps < 1:
            raise ValueError(f"substeps={substeps} must be >= 1")
        if n < 1:
            raise ValueError(f"n={n} must be >= 1")
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.n = int(n)
        #: (N, 4, 3) per slot: the rate, the specific forces of the last two states and the
        #: angle increment of the last step (rows OMEGA_PREV, F_PREV2, F_PREV, DTH_PREV).
        self.state = np.zeros((self.n, 4, 3))

    def reset(self, *args: Any) -> None:
        """Start after a reset: ``reset(slots, omega0 (S, 3), f0 (S, 3))`` with the truth
        of each reset slot's first state (``reset(omega0 (3,), f0 (3,))`` when N = 1).
        The other slots are unchanged."""
        if len(args) == 2:
            slots, omega0, f0 = [0], np.reshape(args[0], (1, 3)), np.reshape(args[1], (1, 3))
        else:
            slots, omega0, f0 = args
        idx = np.asarray(slots, dtype=np.intp)
        omega0 = np.asarray(omega0, dtype=np.float64)
        f0 = np.asarray(f0, dtype=np.float64)
        self.state[idx] = np.stack([omega0, f0, f0, omega0 * self.dt], axis=-2)

    def set_previous_rate(self, omega: Array, slots: Any = None) -> None:
        """Correct the rate of the last state seen (the start of the next step): *omega*
        (N, 3) for every slot, (S, 3) for the given *slots*, or (3,) when N = 1."""
        idx = slice(None) if slots is None else np.asarray(slots, dtype=np.intp)
        self.state[idx, OMEGA_PREV] = omega

    def _batched(self, omega: Array, f: Array) -> tuple[Array, Array, bool]:
        omega = np.asarray(omega, dtype=np.float64)
        f = np.asarray(f, dtype=np.float64)
        single = omega.ndim == 2
        if single:
            if self.n != 1:
                raise ValueError(f"(K, 3) states need n == 1, not n={self.n}: pass (N, K, 3)")
            omega, f = omega[None], f[None]
        if omega.shape[0] != self.n or f.shape != omega.shape:
            raise ValueError(f"omega {omega.shape} and f {f.shape} must both be "
                             f"(N={self.n}, K, 3)")
        return omega, f, single

    def step_increments(self, omega: Array, f: Array) -> tuple[Array, Array]:
        """Per-step increments (N, K, 3) for the steps that end at the K states *omega*,
        *f* (N, K, 3) of every slot (or (K, 3) when N = 1); advances the state."""
        omega, f, single = self._batched(omega, f)
        n, k = omega.shape[:2]
        w, fa = np.empty((n, k + 1, 3)), np.empty((n, k + 2, 3))
        _histories(self.state, omega, f, w, fa)
        dth, dv = discrete_increments(w, fa, self.state[:, DTH_PREV], self.dt)
        _advance(self.state, w, fa, dth)
        return (dth[0], dv[0]) if single else (dth, dv)

    def __call__(self, omega: Array, f: Array) -> tuple[Array, Array]:
        """IMU-interval increments (N, K / substeps, 3) for K new states (N, K, 3)
        (or (K / substeps, 3) for (K, 3) when N = 1)."""
        m = self.substeps
        k = np.shape(omega)[-2]
        if k % m:
            raise ValueError(f"the number of steps ({k}) must be a multiple of substeps={m}")
        dth, dv = self.step_increments(omega, f)
        return _interval_sums(dth, m), _interval_sums(dv, m)


def paired_increments(ia: IncrementIntegrator, ib: IncrementIntegrator, omega_a: Array,
                      f_a: Array, omega_b: Array,
                      f_b: Array) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
    """``(ia(omega_a, f_a), ib(omega_b, f_b))`` computed as one stacked batch.

    Two integrators of the same step, substeps and N (the master and the slave of
    the alignment pipeline) fed the same number of states (N, K, 3) (or (K, 3) when
    N = 1): their histories are stacked to (2, N, ...) and go through
    :func:`discrete_increments` once.  Anything else falls back to two calls.
    """
    same = (ia.dt == ib.dt and ia.substeps == ib.substeps and ia.n == ib.n
            and np.shape(omega_a) == np.shape(omega_b) == np.shape(f_a) == np.shape(f_b))
    if not same:
        return ia(omega_a, f_a), ib(omega_b, f_b)
    m = ia.substeps
    k = np.shape(omega_a)[-2]
    if k % m:
        raise ValueError(f"the number of steps ({k}) must be a multiple of substeps={m}")
    wa, fa, single = ia._batched(omega_a, f_a)
    wb, fb, _ = ib._batched(omega_b, f_b)
    n = ia.n
    w, f = np.empty((2, n, k + 1, 3)), np.empty((2, n, k + 2, 3))
    _histories(ia.state, wa, fa, w[0], f[0])
    _histories(ib.state, wb, fb, w[1], f[1])
    dth_prev = np.empty((2, n, 3))
    dth_prev[0], dth_prev[1] = ia.state[:, DTH_PREV], ib.state[:, DTH_PREV]
    dth, dv = discrete_increments(w, f, dth_prev, ia.dt)
    _advance(ia.state, w[0], f[0], dth[0])
    _advance(ib.state, w[1], f[1], dth[1])
    dth, dv = _interval_sums(dth, m), _interval_sums(dv, m)
    if single:
        dth, dv = dth[:, 0], dv[:, 0]
    return (dth[0], dv[0]), (dth[1], dv[1])
