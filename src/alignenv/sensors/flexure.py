"""Wing flexure between the master (CG) and the slave (pylon): Lipton's base motion.

The thesis (§3.7.1, the matrix T3) splits flexure into a *quasi-static* part
("the droop of an aircraft wing as a function of fuel load, speed, etc.") and
a *dynamic* part; in vector matching it is one source of the residual angle
beta between the vectors the two systems see (§2.4.4).

* **Quasi-static**: ``theta_qs = droop_per_g * (n_z - 1)`` per master axis
  [rad], with ``n_z`` the load factor [g] (zero at 1 g: the 1-g shape is part
  of the mounting).  Its rate ``droop_per_g * dn_z/dt`` is included.
* **Dynamic**: per master axis an independent second-order Gauss-Markov
  process ``theta'' = -omega_n^2 theta - 2 zeta omega_n theta' + w`` with the
  white-noise intensity ``q = 4 zeta omega_n^3 sigma^2`` that makes the
  stationary ``std(theta) = sigma`` (and ``std(theta') = omega_n sigma``).
  It is propagated with the *exact* discrete transition ``Phi = expm(A dt)``
  and process covariance ``Q_d`` (Van Loan), and starts stationary.

The total flexure angle ``theta_m = theta_qs + theta_dyn`` rotates the slave,
``C_ms(t) = exp([theta_m x]) C_ms_true``, and its rate adds to the slave's
angular rate (see :func:`alignenv.sensors.mounting.slave_truth_samples`).

Configurations: ``FlexureConfig()`` is rigid (every term zero);
:meth:`FlexureConfig.flexible` is the documented flexible wing:

* ``droop_per_g = (-1.0e-3, 0, 0)`` rad/g: about 1 mrad/g about the roll
  axis; negative for a right-wing pylon because the wing bends up under load,
  which turns the local y axis up, a negative rotation about +x (flip the sign
  for a left-wing store);
* ``natural_frequency = (2.5, 2.0, 0.1)`` rad/s and ``damping = (1, 1, 1)``:
  the PSINS transfer-alignment demo's model ``theta'' = -beta^2 theta -
  2 beta theta' + w`` (critically damped, ``beta = 1/tau``) with
  ``tau = [0.5, 0.4, 10]`` s given in PSINS' right-forward-up body axes,
  i.e. 0.4 s about roll, 0.5 s about pitch and 10 s about yaw in our
  forward-right-down axes;
* ``sigma = (1.0, 0.5, 0.2)`` mrad: *assumed* (anchors.md gives PSINS'
  correlation times but not its flexure sigma): wing bending about roll
  dominates, torsion (pitch) and in-plane (yaw) motion are smaller.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from alignenv.errors import require

Array = NDArray[np.float64]

__all__ = ["Flexure", "FlexureConfig", "gm2_discrete"]

_CHUNK = 128
#: Discrete models (Phi, L) per (config, dt): a new episode's Flexure reuses them.
_MODELS: dict[tuple[object, float], tuple[Array, Array]] = {}


@dataclass(frozen=True)
class FlexureConfig:
    """Flexure magnitudes per master axis (x roll, y pitch, z yaw); default rigid."""

    droop_per_g: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)
    natural_frequency: tuple[float, float, float] = (2.5, 2.0, 0.1)
    damping: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        for name, lo, hi, unit in (
            ("droop_per_g", -0.05, 0.05, "rad/g"),
            ("sigma", 0.0, 0.1, "rad"),
            ("natural_frequency", 1e-4, 1e4, "rad/s"),
            ("damping", 1e-3, 1e2, "-"),
        ):
            v = np.asarray(getattr(self, name), dtype=float)
            ok = v.shape == (3,) and bool(np.all(np.isfinite(v)))
            ok = ok and bool(np.all(v >= lo)) and bool(np.all(v <= hi))
            require(ok, name, getattr(self, name), f"3 values in [{lo}, {hi}] {unit}")

    @classmethod
    def flexible(cls) -> FlexureConfig:
        """The documented flexible-wing configuration (module docstring)."""
        return cls(droop_per_g=(-1.0e-3, 0.0, 0.0), sigma=(1.0e-3, 0.5e-3, 0.2e-3),
                   natural_frequency=(2.5, 2.0, 0.1), damping=(1.0, 1.0, 1.0))

    @property
    def is_rigid(self) -> bool:
        """True when every term is zero (the slave then stays on the rigid mounting)."""
        return not (any(self.droop_per_g) or any(self.sigma))


def gm2_discrete(omega_n: float, zeta: float, sigma: float, dt: float) -> tuple[Array, Array]:
    """Exact ``(Phi, Q_d)`` of the 2nd-order Gauss-Markov state ``(theta, theta')`` over *dt*.

    Van Loan: ``expm([[-A, G q G^T], [0, A^T]] dt)`` gives ``Phi = E22^T`` and
    ``Q_d = Phi E12``.  Results are memoized per argument tuple (a new episode's
    :class:`Flexure` costs no matrix exponential); fresh copies are returned.
    """
    Phi, Qd = _gm2_cached(float(omega_n), float(zeta), float(sigma), float(dt))
    return Phi.copy(), Qd.copy()


@functools.lru_cache(maxsize=256)
def _gm2_cached(omega_n: float, zeta: float, sigma: float, dt: float) -> tuple[Array, Array]:
    A = np.array([[0.0, 1.0], [-omega_n**2, -2.0 * zeta * omega_n]])
    q = 4.0 * zeta * omega_n**3 * sigma**2
    M = np.zeros((4, 4))
    M[:2, :2] = -A
    M[1, 3] = q
    M[2:, 2:] = A.T
    E = expm(M * dt)
    Phi = E[2:, 2:].T
    Qd = Phi @ E[:2, 2:]
    return Phi, 0.5 * (Qd + Qd.T)


class Flexure:
    """Flexure state of one slave station; ``Flexure(config, rng, dt)``.

    *dt* is the step at which samples are produced (the simulation step, or
    the IMU interval).  :meth:`sample` takes the load factor at the current
    time and the next K steps and returns the angle and rate at those K+1
    times, the first being the current state (so consecutive batches that
    share their boundary sample, as in
    :func:`~alignenv.sensors.increments.integrate_increments`, line up).
    """

    def __init__(self, config: FlexureConfig, rng: np.random.Generator, dt: float) -> None:
        require(isinstance(config, FlexureConfig), "config", config, "FlexureConfig")
        require(math.isfinite(dt) and dt > 0.0, "dt", dt, "finite > 0 [s]")
        self.config, self.dt = config, float(dt)
        key = (config, self.dt)
        model = _MODELS.get(key)
        if model is None:
            phis, chols = [], []
            for a in range(3):
                Phi, Qd = gm2_discrete(config.natural_frequency[a], config.damping[a],
                                       config.sigma[a], self.dt)
                phis.append(Phi)
                chols.append(_psd_sqrt(Qd))
            model = (np.array(phis), np.array(chols))
            if len(_MODELS) < 64:
                _MODELS[key] = model
        self.Phi = model[0].copy()  # (3, 2, 2)
        self.L = model[1].copy()  # (3, 2, 2), L L^T = Q_d
        self._droop = np.asarray(config.droop_per_g, dtype=float)
        self._cache: dict[int, tuple[Array, Array]] = {}
        self._static = not any(config.sigma)
        self.reset(rng)

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode from the stationary distribution of the dynamic part."""
        require(isinstance(rng, np.random.Generator), "rng", rng, "a numpy.random.Generator")
        self._rng = np.random.Generator(np.random.PCG64(rng.integers(0, 2**63)))  # = default_rng
        s = np.asarray(self.config.sigma, dtype=float)
        wn = np.asarray(self.config.natural_frequency, dtype=float)
        z = self._rng.standard_normal((3, 2))
        self.x = np.stack([s * z[:, 0], wn * s * z[:, 1]], axis=1)  # (3, 2): theta, theta'

    def sample(self, nz: Array, nz_rate: Array | None = None) -> tuple[Array, Array]:
        """Flexure angle and rate ``(K+1, 3)`` (master axes) at the times of *nz*.

        Parameters
        ----------
        nz: ``(K+1,)`` load factor [g] at the current time and the next K steps.
        nz_rate: optional ``(K+1,)`` d(nz)/dt [g/s]; by default
            ``numpy.gradient(nz, dt)`` (zero for a single sample).
        """
        nz = np.atleast_1d(np.asarray(nz, dtype=float))
        require(nz.ndim == 1 and nz.size >= 1 and bool(np.all(np.isfinite(nz))), "nz",
                nz.shape, "(K+1,) finite load factors [g]")
        k = nz.size - 1
        if nz_rate is None:
            nzd = _gradient(nz, self.dt)
        else:
            nzd = np.asarray(nz_rate, dtype=float)
            require(nzd.shape == nz.shape, "nz_rate.shape", nzd.shape, f"{nz.shape}")
        angle = (nz - 1.0)[:, None] * self._droop
        rate = nzd[:, None] * self._droop
        if self._static:
            # No dynamic part (every sigma is zero): its state is exactly zero forever.
            return angle, rate
        dyn = self._dynamic(k)
        return dyn[:, :, 0] + angle, dyn[:, :, 1] + rate

    def angles(self, nz: Array) -> Array:
        """The angle of :meth:`sample` alone (same values and state update), without the
        rate: for callers that take the rate from the angles (the alignment pipeline)."""
        nz = np.asarray(nz, dtype=float)
        if nz.ndim != 1 or nz.size < 1 or not math.isfinite(float(nz.sum())):
            return self.sample(nz)[0]  # validates (and raises) like sample
        angle = (nz - 1.0)[:, None] * self._droop
        if self._static:
            return angle
        return self._dynamic(nz.size - 1)[:, :, 0] + angle

    def _dynamic(self, k: int) -> Array:
        """Dynamic state (K+1, 3, 2) at the current time and the next *k* steps (advances)."""
        dyn = np.empty((k + 1, 3, 2))
        dyn[0] = self.x
        done = 0
        while done < k:
            n = min(_CHUNK, k - done)
            dyn[done + 1: done + 1 + n] = self._propagate(dyn[done], n)
            done += n
        self.x = dyn[-1].copy()
        return dyn

    def _propagate(self, x0: Array, n: int) -> Array:
        # x_j = Phi^j x0 + sum_{i=1..j} Phi^(j-i) L w_i, j = 1..n, as one block-Toeplitz
        # matrix product per axis: (3, 2n, 2n) @ (3, 2n) (cached per n).
        if n not in self._cache:
            pw = np.empty((n + 1, 3, 2, 2))
            pw[0] = np.eye(2)
            for j in range(1, n + 1):
                pw[j] = self.Phi @ pw[j - 1]
            pl = pw[:n] @ self.L  # Phi^m L, m = 0..n-1
            jj, ii = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            lag = jj - ii
            T = np.where((lag >= 0)[:, :, None, None, None], pl[np.clip(lag, 0, None)], 0.0)
            # (j, i, a, x, y) -> (a, j x, i y)
            T = np.ascontiguousarray(T.transpose(2, 0, 3, 1, 4).reshape(3, 2 * n, 2 * n))
            F = np.ascontiguousarray(pw[1:].transpose(1, 0, 2, 3).reshape(3, 2 * n, 2))
            self._cache[n] = (F, T)
        F, T = self._cache[n]
        # Time-major draws, so splitting a run into batches consumes the same normals.
        w = self._rng.standard_normal((n, 3, 2)).transpose(1, 0, 2).reshape(3, 2 * n, 1)
        x = F @ x0[:, :, None] + T @ w  # (3, 2n, 1)
        return x.reshape(3, n, 2).transpose(1, 0, 2)


def _gradient(f: Array, dt: float) -> Array:
    """``numpy.gradient(f, dt)`` of a 1-D array (same formulas; zero for one sample)."""
    n = f.shape[0]
    if n < 2:
        return np.zeros(n)
    out = np.empty(n)
    out[1:-1] = (f[2:] - f[:-2]) / (2.0 * dt)
    out[0] = (f[1] - f[0]) / dt
    out[-1] = (f[-1] - f[-2]) / dt
    return out


def _psd_sqrt(Q: Array) -> Array:
    """A square root ``L`` with ``L L^T = Q`` for a symmetric PSD 2x2 (robust to singularity)."""
    vals, vecs = np.linalg.eigh(Q)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))
