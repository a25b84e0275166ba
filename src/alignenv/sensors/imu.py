"""The IMU: draws an episode's instrument errors once and corrupts batches of increments.

See :mod:`alignenv.sensors.model` for the measurement equation.  Randomness:
the :class:`numpy.random.Generator` passed to :meth:`Imu.reset` seeds five
independent child streams (per-episode constants, gyro noise, gyro
instability, accel noise, accel instability).  All constants are always drawn
(scaled by their sigma), and each stream is used only by its own term, so
switching a term off leaves every other term's realization bit-for-bit
unchanged -- convenient for Monte Carlo studies that isolate one error source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

from alignenv.errors import require

from .model import ImuErrorModel, TriadErrors

Array = NDArray[np.float64]

__all__ = ["Imu", "ImuErrors", "TriadDraw", "cone_axes", "draw_cone_half_angles"]

# Reference directions p_i (azimuth zero) and q_i = e_i x p_i for nominal axes e_i = x, y, z.
#: Largest batch whose Gauss-Markov recursion is unrolled into a matrix product.
_GM_UNROLL_MAX = 64

_Gen, _PCG = np.random.Generator, np.random.PCG64  # Generator(PCG64(s)) = default_rng(s)
_E = np.eye(3)
_P = _E[[1, 2, 0]]
_Q = _E[[2, 0, 1]]
_E_L, _P_L, _Q_L = _E.tolist(), _P.tolist(), _Q.tolist()


def cone_axes(alpha: Array, eta: Array) -> Array:
    """True sensitive axes (rows) on cones of half-angle *alpha* at azimuth *eta*.

    ``u_i = cos(alpha_i) e_i + sin(alpha_i) (cos(eta_i) p_i + sin(eta_i) q_i)``
    with ``(e, p, q)`` cyclic (Lipton Fig. 2-13b); the angle between ``u_i``
    and ``e_i`` is exactly ``alpha_i``.
    """
    a = np.asarray(alpha, dtype=float)
    e = np.asarray(eta, dtype=float)
    if a.shape == (3,) and e.shape == (3,):
        # The same products and sums per element on Python floats (the 0/1 entries of
        # e, p, q included, so even the signs of zeros agree).
        ca, sa, ce, se = (np.cos(a).tolist(), np.sin(a).tolist(), np.cos(e).tolist(),
                          np.sin(e).tolist())
        return np.array([[ca[i] * _E_L[i][j] + sa[i] * (ce[i] * _P_L[i][j] + se[i] * _Q_L[i][j])
                          for j in range(3)] for i in range(3)])
    a, e = a[:, None], e[:, None]
    return np.cos(a) * _E + np.sin(a) * (np.cos(e) * _P + np.sin(e) * _Q)


def draw_cone_half_angles(rng: np.random.Generator, rms: float, distribution: str,
                          size: int = 3) -> Array:
    """Draw cone half-angles ``alpha_sa >= 0`` with ``E[alpha^2] = rms^2``.

    The underlying standard draws are the same for every *rms* (two normals
    per instrument), so changing *rms* scales a realization without
    reshuffling it.
    """
    z = rng.standard_normal((size, 2))
    if distribution == "rayleigh":
        return rms / math.sqrt(2.0) * np.hypot(z[:, 0], z[:, 1])
    if distribution == "half_normal":
        return rms * np.abs(z[:, 0])
    if distribution == "uniform":
        # Phi(z) is U(0,1); scale so that E[alpha^2] = rms^2.
        from scipy.special import ndtr

        return math.sqrt(3.0) * rms * ndtr(z[:, 0])
    if distribution == "fixed":
        return np.full(size, float(rms))
    require(False, "axis_distribution", distribution, "rayleigh|half_normal|uniform|fixed")
    raise AssertionError  # pragma: no cover


@dataclass(frozen=True)
class TriadDraw:
    """One episode's drawn constants of a triad (all in the sensor case frame).

    Attributes
    ----------
    bias: (3,) turn-on bias a0 [rad/s | m/s^2].
    scale_factor: (3,) Delta a1 [-].
    axis_tilt: (3,) cone half-angle alpha_sa of each instrument [rad].
    axis_azimuth: (3,) cone azimuth eta in [0, 2 pi) [rad].
    axes: (3, 3) true unit sensitive axes, row i for instrument i.
    """

    bias: Array
    scale_factor: Array
    axis_tilt: Array
    axis_azimuth: Array
    axes: Array


@dataclass(frozen=True)
class ImuErrors:
    """The drawn per-episode errors of an :class:`Imu` (``imu.errors``)."""

    gyro: TriadDraw
    accel: TriadDraw

    @property
    def gyro_bias(self) -> Array:
        return self.gyro.bias

    @property
    def accel_bias(self) -> Array:
        return self.accel.bias

    @property
    def gyro_scale_factor(self) -> Array:
        return self.gyro.scale_factor

    @property
    def accel_scale_factor(self) -> Array:
        return self.accel.scale_factor

    @property
    def gyro_axes(self) -> Array:
        return self.gyro.axes

    @property
    def accel_axes(self) -> Array:
        return self.accel.axes


class _TriadChannel:
    """Per-triad running state: Gauss-Markov bias and quantizer residual."""

    def __init__(self, cfg: TriadErrors, draw: TriadDraw, dt: float,
                 noise_rng: np.random.Generator, gm_rng: np.random.Generator) -> None:
        self.cfg, self.draw, self.dt = cfg, draw, dt
        self.noise_rng, self.gm_rng = noise_rng, gm_rng
        self.phi = math.exp(-dt / cfg.bias_correlation_time)
        self.gm_gain = cfg.bias_instability_sigma * math.sqrt(-math.expm1(-2.0 * dt /
                                                                         cfg.bias_correlation_time))
        # Stationary start: b_0 ~ N(0, sigma^2).
        self.gm = cfg.bias_instability_sigma * gm_rng.standard_normal(3)
        self.residual = np.zeros(3)
        self._gm_cache: dict[int, tuple[Array, Array]] = {}
        self.proj = draw.axes.T * (1.0 + draw.scale_factor)  # x @ proj == (1+sf) * (u_i . x)
        self.const = draw.bias * dt
        self.noise_std = cfg.noise_density * math.sqrt(dt)
        self.sat = cfg.saturation * dt

    def _gm_matrices(self, n: int) -> tuple[Array, Array]:
        m = self._gm_cache.get(n)
        if m is None:
            k = np.arange(n)
            lag = k[:, None] - k[None, :]
            T = np.where(lag >= 0, self.gm_gain * self.phi ** np.maximum(lag, 0), 0.0)
            m = (T, (self.phi ** (k + 1.0))[:, None])
            if len(self._gm_cache) < 16:
                self._gm_cache[n] = m
        return m

    def measure(self, x: Array) -> Array:
        cfg = self.cfg
        y = x @ self.proj + self.const
        n = x.shape[0]
        if n == 0:
            return y
        if cfg.bias_instability_sigma > 0.0:
            w = self.gm_rng.standard_normal((n, 3))
            # b_k = phi b_{k-1} + g w_k (exact discretization of the first-order GM).
            if n <= _GM_UNROLL_MAX:
                # Unrolled for the small batches of the per-step path:
                # b_k = sum_{i<=k} g phi^(k-i) w_i + phi^(k+1) b_{-1}, one small matrix
                # product (cached per batch size) instead of lfilter's call overhead.
                T, pw = self._gm_matrices(n)
                b = T @ w + pw * self.gm
            else:
                b, _ = lfilter([self.gm_gain], [1.0, -self.phi], w, axis=0,
                               zi=(self.phi * self.gm)[None, :])
            self.gm = b[-1].copy()
            y += b * self.dt
        if cfg.noise_density > 0.0:
            y += self.noise_std * self.noise_rng.standard_normal((n, 3))
        if math.isfinite(self.sat):
            np.minimum(np.maximum(y, -self.sat, out=y), self.sat, out=y)  # = np.clip
        if cfg.quantization > 0.0:
            q = cfg.quantization
            s = np.cumsum(y, axis=0)
            s += self.residual
            emitted = np.round(s / q) * q
            self.residual = s[-1] - emitted[-1]
            y = np.diff(emitted, axis=0, prepend=np.zeros((1, 3)))
        return y


class Imu:
    """One strapdown IMU (gyro triad + accelerometer triad) with drawn truth errors.

    Parameters
    ----------
    model: the error magnitudes (a preset from :mod:`alignenv.sensors.presets`).
    rng: the Generator the episode's errors are drawn from (see :meth:`reset`).
    rate_hz: IMU output rate [Hz] (default 120); the interval is ``1 / rate_hz``.

    Attributes
    ----------
    errors: :class:`ImuErrors`, the drawn constants (bias, scale factor, axes).
    """

    def __init__(self, model: ImuErrorModel, rng: np.random.Generator,
                 rate_hz: float = 120.0) -> None:
        require(isinstance(model, ImuErrorModel), "model", model, "an ImuErrorModel")
        require(isinstance(rng, np.random.Generator), "rng", rng, "a numpy.random.Generator")
        require(math.isfinite(rate_hz) and rate_hz > 0.0, "rate_hz", rate_hz, "finite > 0 [Hz]")
        self.model = model
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.reset(rng)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw a new episode: constants, initial Gauss-Markov states, zero quantizer residual."""
        require(isinstance(rng, np.random.Generator), "rng", rng, "a numpy.random.Generator")
        # The four words as a uint32 array: the entropy words of the list of Python ints
        # (each below 2**32), so the same streams, without the per-int coercion that numpy
        # repeats in every spawned child (see scenario.run._streams).
        ss = np.random.SeedSequence(
            rng.integers(0, 2**32, size=4, dtype=np.uint64).astype(np.uint32))
        const, g_noise, g_gm, a_noise, a_gm = (_Gen(_PCG(c)) for c in ss.spawn(5))
        gd = self._draw(self.model.gyro, const)
        ad = self._draw(self.model.accel, const)
        self.errors = ImuErrors(gyro=gd, accel=ad)
        self._gyro = _TriadChannel(self.model.gyro, gd, self.dt, g_noise, g_gm)
        self._accel = _TriadChannel(self.model.accel, ad, self.dt, a_noise, a_gm)
        g, a = self._gyro, self._accel
        # Both triads with the same chain (Gauss-Markov bias, white noise, no quantizer,
        # both saturated or neither): measured as one stacked (2, N, 3) batch.
        self._paired = (g.cfg.bias_instability_sigma > 0.0 and a.cfg.bias_instability_sigma > 0.0
                        and g.cfg.noise_density > 0.0 and a.cfg.noise_density > 0.0
                        and g.cfg.quantization <= 0.0 and a.cfg.quantization <= 0.0
                        and math.isfinite(g.sat) == math.isfinite(a.sat))
        if self._paired:
            # each (3, 3) block keeps the memory order of its triad's proj (F order:
            # numpy's product of a single row takes a layout-dependent BLAS path)
            self._proj2 = np.array([g.proj.T, a.proj.T]).transpose(0, 2, 1) \
                if g.proj.flags.f_contiguous and a.proj.flags.f_contiguous \
                else np.array([g.proj, a.proj])
            self._paired = bool(g.proj.flags.f_contiguous == a.proj.flags.f_contiguous)
            self._const2 = np.array([g.const, a.const])[:, None, :]
            self._std2 = np.array([g.noise_std, a.noise_std])[:, None, None]
            self._sat2 = np.array([g.sat, a.sat])[:, None, None]
            self._nsat2 = -self._sat2
            self._clip2 = math.isfinite(g.sat)
            self._gm_pair_cache: dict[int, tuple[Array, Array]] = {}
            self._gain2 = np.array([g.gm_gain, a.gm_gain])
            self._phi2 = np.array([g.phi, a.phi])

    @staticmethod
    def _draw(cfg: TriadErrors, rng: np.random.Generator) -> TriadDraw:
        zb = rng.standard_normal(3)
        zs = rng.standard_normal(3)
        alpha = draw_cone_half_angles(rng, cfg.axis_rms, cfg.axis_distribution)
        eta = rng.uniform(0.0, 2.0 * math.pi, 3)
        axes = cone_axes(alpha, eta) if cfg.axis_rms > 0.0 else np.eye(3)
        return TriadDraw(bias=cfg.bias_sigma * zb, scale_factor=cfg.scale_factor_sigma * zs,
                         axis_tilt=alpha, axis_azimuth=eta, axes=axes)

    @property
    def gyro_bias_instability(self) -> Array:
        """Current Gauss-Markov gyro bias state (3,) [rad/s]."""
        return self._gyro.gm.copy()

    @property
    def accel_bias_instability(self) -> Array:
        """Current Gauss-Markov accelerometer bias state (3,) [m/s^2]."""
        return self._accel.gm.copy()

    def measure(self, dtheta_true: Array, dv_true: Array) -> tuple[Array, Array]:
        """Measured increments ``(N, 3)`` from true increments ``(N, 3)`` in the case frame.

        Consecutive calls continue the same episode (Gauss-Markov states and
        the quantizer residual carry over), so one call with ``N`` rows equals
        successive calls with the rows split in any way, up to float rounding.
        """
        dth = np.asarray(dtheta_true, dtype=float)
        dv = np.asarray(dv_true, dtype=float)
        require(dth.ndim == 2 and dth.shape[1] == 3, "dtheta_true.shape", dth.shape, "(N, 3)")
        if dv.shape != dth.shape:
            require(False, "dv_true.shape", dv.shape, f"{dth.shape}")
        if (self._paired and 0 < dth.shape[0] <= _GM_UNROLL_MAX and dth.flags.c_contiguous
                and dv.flags.c_contiguous):  # (C-order inputs: the layout of the stack)
            return self._measure_pair(dth, dv)
        return self._gyro.measure(dth), self._accel.measure(dv)

    def _measure_pair(self, dth: Array, dv: Array) -> tuple[Array, Array]:
        """:meth:`_TriadChannel.measure` of both triads in one stacked pass (same draws from
        the same streams, the same operations per element, in the same order)."""
        g, a = self._gyro, self._accel
        n = dth.shape[0]
        x = np.empty((2, n, 3))
        x[0] = dth
        x[1] = dv
        y = x @ self._proj2 + self._const2
        w = np.empty((2, n, 3))
        g.gm_rng.standard_normal(out=w[0])
        a.gm_rng.standard_normal(out=w[1])
        m = self._gm_pair_cache.get(n)
        if m is None:
            (Tg, pg), (Ta, pa) = g._gm_matrices(n), a._gm_matrices(n)
            m = (np.array([Tg, Ta]), np.array([pg, pa]))
            if len(self._gm_pair_cache) < 16:
                self._gm_pair_cache[n] = m
        gm = np.empty((2, 1, 3))
        gm[0, 0] = g.gm
        gm[1, 0] = a.gm
        # b_k = phi b_{k-1} + g w_k, unrolled (see _TriadChannel.measure)
        b = m[0] @ w + m[1] * gm
        g.gm = b[0, -1].copy()
        a.gm = b[1, -1].copy()
        y += b * self.dt
        e = np.empty((2, n, 3))
        g.noise_rng.standard_normal(out=e[0])
        a.noise_rng.standard_normal(out=e[1])
        y += self._std2 * e
        if self._clip2:
            np.minimum(np.maximum(y, self._nsat2, out=y), self._sat2, out=y)  # = np.clip
        return y[0], y[1]
