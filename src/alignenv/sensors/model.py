"""Truth error model of one strapdown IMU (a gyro triad and an accelerometer triad).

Each instrument ``i`` of a triad has a true sensitive axis ``u_i`` (a unit
vector in the sensor case frame) and reads, over one IMU interval ``T``
(Lipton eq. 2.4-55 extended by the stochastic terms of modern specifications):

    y_i = (1 + Delta a1_i) * (u_i . x) + (a0_i + b_i(t)) * T + N * sqrt(T) * w_i

where ``x`` is the true increment vector (delta-theta or delta-v in the case
frame), ``a0_i`` the turn-on bias (normal, sigma ``bias_sigma``),
``Delta a1_i`` the scale-factor error (normal, sigma ``scale_factor_sigma``),
``b_i`` a first-order Gauss-Markov bias instability (steady-state sigma
``bias_instability_sigma``, correlation time ``bias_correlation_time``),
``N`` the white-noise density (angle / velocity random walk) and ``w_i`` unit
white noise.  ``y`` is then saturated (``saturation``, the rate range) and
quantized (``quantization``, one increment LSB, with the residual carried to
the next interval).

**Sensitive-axis uncertainty** (Lipton §2.4.2.1, Fig. 2-13b): the true axis
``u_i`` lies on a right circular cone of half-angle ``alpha_sa`` about the
nominal axis ``e_i``, at an azimuth ``eta ~ U[0, 2 pi)`` measured from a fixed
reference ``p_i`` perpendicular to ``e_i``:

    u_i = cos(alpha_sa) e_i + sin(alpha_sa) (cos(eta) p_i + sin(eta) q_i),
    (e, p, q) = (x, y, z), (y, z, x), (z, x, y) for i = x, y, z.

``alpha_sa`` is drawn from ``axis_distribution`` with RMS ``axis_rms``
(Lipton works with mean-square values, §2.4.2.5):

* ``"rayleigh"`` (default) -- the magnitude of two independent normal tilts of
  sigma ``axis_rms / sqrt(2)`` each;
* ``"half_normal"`` -- ``|N(0, axis_rms^2)|``;
* ``"uniform"`` -- ``U[0, sqrt(3) axis_rms]``;
* ``"fixed"`` -- ``alpha_sa = axis_rms`` exactly (Lipton's deterministic cone).

Every term can be switched off on its own (:meth:`ImuErrorModel.without`),
which keeps the random draws of the other terms unchanged.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from alignenv.errors import ConfigError, require

__all__ = ["AXIS_DISTRIBUTIONS", "TERMS", "ImuErrorModel", "TriadErrors"]

#: Names of the individually switchable error terms.
TERMS = (
    "bias",
    "scale_factor",
    "axis",
    "noise",
    "bias_instability",
    "quantization",
    "saturation",
)
#: Allowed values of :attr:`TriadErrors.axis_distribution`.
AXIS_DISTRIBUTIONS = ("rayleigh", "half_normal", "uniform", "fixed")

# term -> (field, value meaning "off")
_OFF: dict[str, tuple[str, float]] = {
    "bias": ("bias_sigma", 0.0),
    "scale_factor": ("scale_factor_sigma", 0.0),
    "axis": ("axis_rms", 0.0),
    "noise": ("noise_density", 0.0),
    "bias_instability": ("bias_instability_sigma", 0.0),
    "quantization": ("quantization", 0.0),
    "saturation": ("saturation", math.inf),
}


@dataclass(frozen=True)
class TriadErrors:
    """Error magnitudes of one triad of equal-quality instruments (SI units).

    Units below are for ``kind="gyro"`` / ``kind="accel"``.

    Attributes
    ----------
    kind: ``"gyro"`` or ``"accel"`` (names the fields in error messages).
    bias_sigma: turn-on bias a0, 1-sigma [rad/s | m/s^2].
    scale_factor_sigma: scale-factor error Delta a1, 1-sigma [-].
    axis_rms: RMS sensitive-axis cone half-angle alpha_sa [rad].
    axis_distribution: distribution of alpha_sa (see module docstring).
    noise_density: white noise, ARW [rad/sqrt(s)] | VRW [m/s/sqrt(s)].
    bias_instability_sigma: Gauss-Markov bias, steady-state 1-sigma [rad/s | m/s^2].
    bias_correlation_time: Gauss-Markov correlation time [s].
    quantization: increment LSB [rad | m/s]; 0 = off.
    saturation: measurement range, +-[rad/s | m/s^2]; inf = off.
    """

    kind: Literal["gyro", "accel"]
    bias_sigma: float = 0.0
    scale_factor_sigma: float = 0.0
    axis_rms: float = 0.0
    axis_distribution: str = "rayleigh"
    noise_density: float = 0.0
    bias_instability_sigma: float = 0.0
    bias_correlation_time: float = 3600.0
    quantization: float = 0.0
    saturation: float = math.inf

    def __post_init__(self) -> None:
        k = self.kind
        require(k in ("gyro", "accel"), "kind", k, "'gyro' or 'accel'")
        rate, inc = ("rad/s", "rad") if k == "gyro" else ("m/s^2", "m/s")
        nd = "rad/sqrt(s)" if k == "gyro" else "m/s/sqrt(s)"
        for name, unit in (
            ("bias_sigma", rate),
            ("scale_factor_sigma", "-"),
            ("noise_density", nd),
            ("bias_instability_sigma", rate),
            ("quantization", inc),
        ):
            v = getattr(self, name)
            require(_finite(v) and v >= 0.0, f"{k}.{name}", v, f"finite >= 0 [{unit}]")
        require(
            _finite(self.scale_factor_sigma) and self.scale_factor_sigma < 0.2,
            f"{k}.scale_factor_sigma", self.scale_factor_sigma, "[0, 0.2)",
        )
        require(
            _finite(self.axis_rms) and 0.0 <= self.axis_rms <= 0.1,
            f"{k}.axis_rms", self.axis_rms, "[0, 0.1] rad (small-angle cone)",
        )
        require(
            self.axis_distribution in AXIS_DISTRIBUTIONS,
            f"{k}.axis_distribution", self.axis_distribution, f"one of {AXIS_DISTRIBUTIONS}",
        )
        require(
            _finite(self.bias_correlation_time) and self.bias_correlation_time > 0.0,
            f"{k}.bias_correlation_time", self.bias_correlation_time, "finite > 0 [s]",
        )
        s = self.saturation
        require(
            isinstance(s, numbers.Real) and not math.isnan(s) and s > 0.0,
            f"{k}.saturation", s, f"> 0 [{rate}] or inf (off)",
        )

    def without(self, *terms: str) -> TriadErrors:
        """Copy with the named terms (see :data:`TERMS`) switched off."""
        changes: dict[str, Any] = {}
        for t in terms:
            require(t in _OFF, "term", t, f"one of {TERMS}")
            name, off = _OFF[t]
            changes[name] = off
        return replace(self, **changes)

    def enabled(self, term: str) -> bool:
        """Whether *term* contributes (non-zero magnitude / finite range)."""
        require(term in _OFF, "term", term, f"one of {TERMS}")
        name, off = _OFF[term]
        return getattr(self, name) != off


@dataclass(frozen=True)
class ImuErrorModel:
    """Truth error model of an IMU: one gyro triad and one accelerometer triad.

    Frozen; derive variants with :func:`dataclasses.replace`, :meth:`without`
    or :meth:`only`.  ``name`` and ``source`` document where the numbers come
    from (see :mod:`alignenv.sensors.presets`).
    """

    gyro: TriadErrors = field(default_factory=lambda: TriadErrors("gyro"))
    accel: TriadErrors = field(default_factory=lambda: TriadErrors("accel"))
    name: str = "custom"
    source: str = ""

    def __post_init__(self) -> None:
        require(isinstance(self.gyro, TriadErrors) and self.gyro.kind == "gyro",
                "gyro", self.gyro, "TriadErrors(kind='gyro', ...)")
        require(isinstance(self.accel, TriadErrors) and self.accel.kind == "accel",
                "accel", self.accel, "TriadErrors(kind='accel', ...)")

    def without(self, *terms: str) -> ImuErrorModel:
        """Copy with terms off.  ``"noise"`` acts on both triads, ``"gyro.noise"`` on one."""
        g, a = self.gyro, self.accel
        for t in terms:
            triad, _, term = t.rpartition(".")
            if triad in ("", "gyro"):
                g = g.without(term)
            if triad in ("", "accel"):
                a = a.without(term)
            if triad not in ("", "gyro", "accel"):
                raise ConfigError(f"term={t!r} is invalid; allowed: TERM, gyro.TERM or accel.TERM")
        return replace(self, gyro=g, accel=a, name=f"{self.name}-without-{'-'.join(terms)}")

    def only(self, *terms: str) -> ImuErrorModel:
        """Copy with every term off except the named ones (for one-source Monte Carlo)."""
        keep = {t.rpartition(".")[2] for t in terms}
        for t in keep:
            require(t in _OFF, "term", t, f"one of {TERMS}")
        return replace(self.without(*(t for t in TERMS if t not in keep)),
                       name=f"{self.name}-only-{'-'.join(terms)}")

    def perfect(self) -> ImuErrorModel:
        """Copy with every term off: the IMU then reproduces the truth increments exactly."""
        return replace(self.without(*TERMS), name="perfect")



def _finite(v: object) -> bool:
    return isinstance(v, numbers.Real) and math.isfinite(v)
