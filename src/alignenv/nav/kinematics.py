"""Rigid-body kinematics shared by the simulation, sensor and estimation layers (numpy only).

* :func:`lever_arm_specific_force`: the specific force at a body-fixed point;
* :func:`step_delta_v`: the velocity increment of one step of JSBSim's discrete flight;
* :class:`IncrementIntegrator`: ideal IMU increments of JSBSim's discrete flight.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def cross(a: Array, b: Array) -> Array:
    """Row-wise cross product of (..., 3) arrays (a fast ``numpy.cross`` for 3-vectors).

    ``numpy.cross`` spends most of its time on axis handling for the small
    batches of the per-step hot path; this writes the three components directly.
    """
    if (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == np.float64
            and b.dtype == np.float64 and a.ndim and b.ndim):
        # Both rolled products in one gather per operand: columns 0-2 of p hold
        # (a1 b2, a2 b0, a0 b1), columns 3-5 (a2 b1, a0 b2, a1 b0); their difference is the
        # per-element arithmetic below (two gathers, one product, one difference: four
        # numpy calls where the rolled form took seven).
        p = a.take(_IA, axis=-1) * b.take(_IB, axis=-1)
        return p[..., :3] - p[..., 3:]
    sa, sb = np.shape(a), np.shape(b)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(sa if sa == sb else np.broadcast_shapes(sa, sb))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


_IA = np.array([1, 2, 0, 2, 0, 1])
_IB = np.array([2, 0, 1, 1, 2, 0])


#: [r x] per lever arm (x cross r == x @ [r x] for rows x), built once per point.
_SKEW_R: dict[tuple[float, float, float], Array] = {}


def _skew_r(r: Array) -> Array:
    key = (float(r[0]), float(r[1]), float(r[2]))
    Sr = _SKEW_R.get(key)
    if Sr is None:
        Sr = np.array([[0.0, -key[2], key[1]], [key[2], 0.0, -key[0]],
                       [-key[1], key[0], 0.0]])
        if len(_SKEW_R) < 64:
            _SKEW_R[key] = Sr
    return Sr


def lever_arm_specific_force(f: Array | float, omega: Array, omegadot: Array, r: Array) -> Array:
    """Specific force at body point *r*: ``f + omegadot x r + omega x (omega x r)``.

    All arguments in body axes; *f*, *omega*, *omegadot* may be (3,) or (N, 3).
    *omega* must be the inertial rate omega_ib (thesis §3.6.3: the slave
    accelerometers sense the master's motion plus the lever-arm terms).
    """
    r = np.asarray(r, dtype=float)
    w = np.asarray(omega, dtype=float)
    wd = np.asarray(omegadot, dtype=float)
    f = np.asarray(f, dtype=float)
    if r.shape == (3,) and w.ndim == 2 and wd.shape == w.shape:
        # One point for the whole batch: x cross r == x @ [r x], and
        # w x (w x r) == w (w . r) - r |w|^2 (no per-row cross products).
        ww = (w * w).sum(axis=1)
        return f + wd @ _skew_r(r) + (w @ r)[:, None] * w - ww[:, None] * r
    r = np.broadcast_to(r, np.shape(f))
    return f + cross(wd, r) + cross(w, cross(w, r))


def lever_arm_acceleration(omega: Array, omegadot: Array, r: Array) -> Array:
    """Acceleration of body point *r* relative to the origin,
    ``omegadot x r + omega x (omega x r)``: :func:`lever_arm_specific_force` with ``f = 0``."""
    return lever_arm_specific_force(0.0, omega, omegadot, r)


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


class IncrementIntegrator:
    """Ideal IMU increments (delta-theta, delta-v) consistent with JSBSim's discrete flight.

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
      step's rotation, which is below 1e-2 rad at 120 Hz),

    and the increments of an IMU interval of *substeps* steps are their sums
    (what the instruments integrate; coning and sculling are the strapdown's
    job).  The integrator carries the previous step across calls.
    """

    def __init__(self, dt: float, substeps: int = 1) -> None:
        if substeps < 1:
            raise ValueError(f"substeps={substeps} must be >= 1")
        self.dt = float(dt)
        self.substeps = int(substeps)
        self._omega_prev = np.zeros(3)
        self._f_prev = np.zeros(3)
        self._f_prev2 = np.zeros(3)
        self._dth_prev = np.zeros(3)

    def reset(self, omega0: Array, f0: Array) -> None:
        """Start after a reset: *omega0*, *f0* are the truth of the first state."""
        self._omega_prev = np.array(omega0, dtype=float)
        self._f_prev = np.array(f0, dtype=float)
        self._f_prev2 = np.array(f0, dtype=float)
        self._dth_prev = self._omega_prev * self.dt

    def set_previous_rate(self, omega: Array) -> None:
        """Correct the rate of the last state seen (the start of the next step)."""
        self._omega_prev = np.array(omega, dtype=float)

    def step_increments(self, omega: Array, f: Array) -> tuple[Array, Array]:
        """Per-step increments for the steps that end at the N states *omega*, *f* (N, 3)."""
        n = omega.shape[0]
        dt = self.dt
        w = np.empty((n + 1, 3))
        w[0] = self._omega_prev
        w[1:] = omega
        fa = np.empty((n + 2, 3))
        fa[0] = self._f_prev2
        fa[1] = self._f_prev
        fa[2:] = f
        dth = w[:-1] * dt  # step j uses the rate at its start
        dth_before = np.empty_like(dth)
        dth_before[0] = self._dth_prev
        dth_before[1:] = dth[:-1]
        f_start = fa[1:-1]
        f_before = fa[:-2]
        dv = step_delta_v(f_start, f_before, dth_before, dth, dt)
        self._omega_prev = w[-1].copy()
        self._f_prev2 = fa[-2].copy()
        self._f_prev = fa[-1].copy()
        self._dth_prev = dth[-1].copy()
        return dth, dv

    def _state(self) -> tuple[Array, Array, Array, Array]:
        return self._omega_prev, self._f_prev2, self._f_prev, self._dth_prev

    def __call__(self, omega: Array, f: Array) -> tuple[Array, Array]:
        """IMU-interval increments (N / substeps, 3) for N new states."""
        dth, dv = self.step_increments(omega, f)
        m = self.substeps
        if dth.shape[0] % m:
            raise ValueError(
                f"the number of steps ({dth.shape[0]}) must be a multiple of substeps={m}")
        if m == 1:
            return dth, dv
        return dth.reshape(-1, m, 3).sum(axis=1), dv.reshape(-1, m, 3).sum(axis=1)


def paired_increments(ia: IncrementIntegrator, ib: IncrementIntegrator, omega_a: Array,
                      f_a: Array, omega_b: Array,
                      f_b: Array) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
    """``(ia(omega_a, f_a), ib(omega_b, f_b))`` computed as one stacked batch.

    Two integrators of the same step and substeps (the master and the slave of
    the alignment pipeline) fed the same number of states: the arithmetic per
    element is that of :meth:`IncrementIntegrator.step_increments` (one pass of
    numpy operations on ``(2, N, 3)`` arrays instead of two on ``(N, 3)``).
    """
    if (ia.dt != ib.dt or ia.substeps != ib.substeps or omega_a.shape != omega_b.shape
            or f_a.shape != omega_a.shape or f_b.shape != omega_b.shape):
        return ia(omega_a, f_a), ib(omega_b, f_b)
    n = omega_a.shape[0]
    m = ia.substeps
    if n % m:
        raise ValueError(f"the number of steps ({n}) must be a multiple of substeps={m}")
    dt = ia.dt
    w = np.empty((2, n + 1, 3))
    fa = np.empty((2, n + 2, 3))
    dth_before = np.empty((2, n, 3))
    for i, (integ, om, f) in enumerate(((ia, omega_a, f_a), (ib, omega_b, f_b))):
        omega_prev, f_prev2, f_prev, dth_prev = integ._state()
        w[i, 0] = omega_prev
        w[i, 1:] = om
        fa[i, 0] = f_prev2
        fa[i, 1] = f_prev
        fa[i, 2:] = f
        dth_before[i, 0] = dth_prev
    dth = w[:, :-1] * dt  # step j uses the rate at its start
    dth_before[:, 1:] = dth[:, :-1]
    f_start = fa[:, 1:-1]
    f_before = fa[:, :-2]
    dv = step_delta_v(f_start, f_before, dth_before, dth, dt)
    for i, integ in enumerate((ia, ib)):
        integ._omega_prev = w[i, -1].copy()
        integ._f_prev2 = fa[i, -2].copy()
        integ._f_prev = fa[i, -1].copy()
        integ._dth_prev = dth[i, -1].copy()
    if m != 1:
        dth = dth.reshape(2, -1, m, 3).sum(axis=2)
        dv = dv.reshape(2, -1, m, 3).sum(axis=2)
    return (dth[0], dv[0]), (dth[1], dv[1])
