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
    """Row-wise cross product of (..., 3) arrays, broadcasting like ``numpy.cross``.

    Components ``(a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0)``: both rolled products
    in one gather per operand (columns 0-2 of ``p`` hold ``a1 b2, a2 b0, a0 b1``, columns
    3-5 ``a2 b1, a0 b2, a1 b0``), which for the small arrays of the per-step path costs a
    fraction of ``numpy.cross``'s axis handling.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    p = a.take(_IA, axis=-1) * b.take(_IB, axis=-1)
    return p[..., :3] - p[..., 3:]


_IA = np.array([1, 2, 0, 2, 0, 1])
_IB = np.array([2, 0, 1, 1, 2, 0])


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
    ``omegadot x r + omega x (omega x r)`` (shapes as :func:`lever_arm_specific_force`)."""
    r = np.asarray(r, dtype=np.float64)
    return cross(omegadot, r) + cross(omega, cross(omega, r))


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


def _prepend(first: Array, rows: Array) -> Array:
    """``first`` (..., 3) as row 0 before *rows* (..., K, 3) -> (..., K+1, 3)."""
    return np.concatenate([first[..., None, :], rows], axis=-2)


def discrete_increments(state: tuple[Array, Array, Array, Array], omega: Array, f: Array,
                        dt: float) -> tuple[Array, Array, tuple[Array, Array, Array, Array]]:
    """Per-step increments of JSBSim's discrete flight (:class:`IncrementIntegrator`).

    *state* ``(omega_prev, f_prev2, f_prev, dth_prev)`` (..., 3): the rate and specific
    force of the last state seen, the specific force of the state before it and the
    angle increment of the step that ended at the last state.  *omega*, *f* (..., K, 3):
    the K new states.  Step j runs from state j-1 to state j (state -1 the last one seen):

    * ``dtheta_j = omega_{j-1} dt`` (rectangular Euler: the rate at the step's start);
    * ``dv_j = step_delta_v(f_{j-1}, f_{j-2}, dtheta_{j-1}, dtheta_j, dt)`` (Adams-Bashforth 2).

    Returns ``(dtheta, dv)`` (..., K, 3) and the state after the K states.
    """
    omega_prev, f_prev2, f_prev, dth_prev = state
    w = _prepend(omega_prev, omega)  # (..., K+1, 3): the rates at the steps' starts, then last
    fa = _prepend(f_prev2, _prepend(f_prev, f))  # (..., K+2, 3)
    dth = w[..., :-1, :] * dt
    dth_before = _prepend(dth_prev, dth[..., :-1, :])
    dv = step_delta_v(fa[..., 1:-1, :], fa[..., :-2, :], dth_before, dth, dt)
    new_state = (w[..., -1, :], fa[..., -2, :], fa[..., -1, :], dth[..., -1, :])
    return dth, dv, tuple(np.array(x) for x in new_state)  # type: ignore[return-value]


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
    (state arrays (N, 3)).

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
        self._omega_prev = np.zeros((n, 3))
        self._f_prev2 = np.zeros((n, 3))
        self._f_prev = np.zeros((n, 3))
        self._dth_prev = np.zeros((n, 3))

    # The state as one tuple (what discrete_increments takes and returns).
    @property
    def state(self) -> tuple[Array, Array, Array, Array]:
        """``(omega_prev, f_prev2, f_prev, dth_prev)``, each (N, 3)."""
        return self._omega_prev, self._f_prev2, self._f_prev, self._dth_prev

    @state.setter
    def state(self, value: tuple[Array, Array, Array, Array]) -> None:
        self._omega_prev, self._f_prev2, self._f_prev, self._dth_prev = value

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
        self._omega_prev[idx] = omega0
        self._f_prev[idx] = f0
        self._f_prev2[idx] = f0
        self._dth_prev[idx] = omega0 * self.dt

    def set_previous_rate(self, omega: Array, slots: Any = None) -> None:
        """Correct the rate of the last state seen (the start of the next step): *omega*
        (N, 3) for every slot, (S, 3) for the given *slots*, or (3,) when N = 1."""
        omega = np.asarray(omega, dtype=np.float64)
        if slots is None:
            self._omega_prev = np.array(np.broadcast_to(omega, (self.n, 3)))
        else:
            self._omega_prev[np.asarray(slots, dtype=np.intp)] = omega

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
        dth, dv, self.state = discrete_increments(self.state, omega, f, self.dt)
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
    N = 1): their states and inputs are stacked to (2, N, ...) and go through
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
    state = tuple(np.stack(pair) for pair in zip(ia.state, ib.state, strict=True))
    dth, dv, new = discrete_increments(state, np.stack([wa, wb]), np.stack([fa, fb]),  # type: ignore[arg-type]
                                       ia.dt)
    ia.state = tuple(x[0] for x in new)  # type: ignore[assignment]
    ib.state = tuple(x[1] for x in new)  # type: ignore[assignment]
    dth, dv = _interval_sums(dth, m), _interval_sums(dv, m)
    if single:
        dth, dv = dth[:, 0], dv[:, 0]
    return (dth[0], dv[0]), (dth[1], dv[1])
