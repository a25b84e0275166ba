"""The env's observation vector: one layout, its encoding and its decoding.

:class:`~alignenv.envs.transfer_align.TransferAlignEnv` builds its observation with
:func:`encode`; policies that read physical values back from it (the baselines of
:mod:`alignenv.baselines`) use :func:`decode` or the one-field readers
(:func:`airspeed_change`, :func:`altitude_change`, :func:`time_fraction`) -- so the
indices and scalings exist once, here.  The module needs numpy only (no gymnasium, no layer of the
package): the baselines sit below the envs and may not import them.

Layout (``OBS_LAYOUT``; element ``i`` of the float32 vector; each value clipped to
``[-OBS_BOUND, OBS_BOUND]``, NaN -> 0):

====  =======================  ===================================================
 i    name                     value
====  =======================  ===================================================
0-1   sin_cos_roll             ``sin(phi), cos(phi)`` of the master's roll
2-3   sin_cos_pitch            ``sin(theta), cos(theta)``
4-5   sin_cos_heading_change   ``sin(dpsi), cos(dpsi)``, ``dpsi = psi - psi_0``
6-8   body_rates               ``p, q, r`` [rad/s]
9     airspeed_change          ``(V - V_0) / AIRSPEED_SCALE`` (50 m/s)
10    altitude_change          ``(h - h_0) / ALTITUDE_SCALE`` (500 m)
11    load_factor              ``(n - 1) / LOAD_FACTOR_SCALE`` (3 g)
12-14 log_sigma_axes           ``ln(max(sigma_i, SIGMA_FLOOR) / prior_i) / LOG_SIGMA_SCALE``
                               (``ln 1000``): the filter's per-axis 1-sigma
15    time_fraction            agent steps taken / steps per episode
16-18 estimate (optional)      the filter's misalignment estimate / prior
                               (``include_estimate=True`` only)
====  =======================  ===================================================

The subscript 0 marks the values at reset.  The optional block comes last, so every
other field has the same index in both sizes (16 and 19).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Every element of the observation lies in [-OBS_BOUND, OBS_BOUND].
OBS_BOUND = 10.0
AIRSPEED_SCALE = 50.0  # m/s
ALTITUDE_SCALE = 500.0  # m
LOAD_FACTOR_SCALE = 3.0  # g
LOG_SIGMA_SCALE = math.log(1000.0)  # ln of the sigma ratio that maps to 1
SIGMA_FLOOR = 1e-12  # rad, keeps ln finite

#: (name, size) of the always-present fields, in order.
OBS_FIELDS: tuple[tuple[str, int], ...] = (
    ("sin_cos_roll", 2), ("sin_cos_pitch", 2), ("sin_cos_heading_change", 2),
    ("body_rates", 3), ("airspeed_change", 1), ("altitude_change", 1),
    ("load_factor", 1), ("log_sigma_axes", 3), ("time_fraction", 1),
)
#: (name, size) of the field appended with ``include_estimate=True``.
ESTIMATE_FIELD: tuple[str, int] = ("estimate", 3)


def _slices(fields: Sequence[tuple[str, int]]) -> dict[str, slice]:
    out, i = {}, 0
    for name, n in fields:
        out[name] = slice(i, i + n)
        i += n
    return out


#: name -> slice of the observation vector (both sizes: the estimate comes last).
OBS_LAYOUT: dict[str, slice] = _slices((*OBS_FIELDS, ESTIMATE_FIELD))
OBS_SIZE = sum(n for _, n in OBS_FIELDS)  # 16
OBS_SIZE_WITH_ESTIMATE = OBS_SIZE + ESTIMATE_FIELD[1]  # 19
_I_AIRSPEED = OBS_LAYOUT["airspeed_change"].start
_I_ALTITUDE = OBS_LAYOUT["altitude_change"].start
_I_LOAD = OBS_LAYOUT["load_factor"].start
_I_TIME = OBS_LAYOUT["time_fraction"].start


def obs_size(include_estimate: bool) -> int:
    """Length of the observation vector (16, or 19 with the estimate)."""
    return OBS_SIZE_WITH_ESTIMATE if include_estimate else OBS_SIZE


# ------------------------------------------------------------------- encoding
def bounded_float32(vals: ArrayLike, bound: float = OBS_BOUND) -> NDArray[np.float32]:
    """The float64 *vals* (any shape) as float32, NaN -> 0, clipped to [-bound, bound].

    Equal to casting first, then ``np.nan_to_num(nan=0, posinf=bound, neginf=-bound)``
    and ``np.clip`` on the float32 array: the cast is monotonic and *bound* is a float32,
    so clipping and casting commute, and a float64 beyond the float32 range (inf after
    the cast, then *bound*) is clipped to *bound* here.
    """
    x = np.asarray(vals, dtype=float)
    return np.where(np.isnan(x), 0.0, np.clip(x, -bound, bound)).astype(np.float32)


def encode(*, roll: ArrayLike, pitch: ArrayLike, heading_change: ArrayLike,
           body_rates: ArrayLike, airspeed_change: ArrayLike, altitude_change: ArrayLike,
           load_factor: ArrayLike, sigma_axes: ArrayLike, prior_sigma: ArrayLike,
           time_fraction: ArrayLike, estimate: ArrayLike | None = None) -> NDArray[np.float32]:
    """The observation vector (see the module docstring) from physical values.

    Angles [rad], rates [rad/s], airspeed change [m/s], altitude change [m], load factor
    [g], the filter's per-axis 1-sigma and its prior [rad], the elapsed fraction of the
    episode, and optionally the filter's misalignment estimate [rad] (appended).

    One observation: scalars and (3,) vectors -> (size,).  A batch of N: (N,) scalars
    and (N, 3) vectors (a (3,) ``prior_sigma`` is shared) -> (N, size).  Then one bounded
    cast to float32 (:func:`bounded_float32`).
    """
    roll = np.asarray(roll, dtype=float)
    L = OBS_LAYOUT
    out = np.empty((*roll.shape, obs_size(estimate is not None)))
    prior = np.asarray(prior_sigma, dtype=float)
    for name, angle in (("sin_cos_roll", roll), ("sin_cos_pitch", pitch),
                        ("sin_cos_heading_change", heading_change)):
        i = L[name].start
        out[..., i], out[..., i + 1] = np.sin(angle), np.cos(angle)
    out[..., L["body_rates"]] = body_rates
    out[..., _I_AIRSPEED] = np.divide(airspeed_change, AIRSPEED_SCALE)
    out[..., _I_ALTITUDE] = np.divide(altitude_change, ALTITUDE_SCALE)
    out[..., _I_LOAD] = np.subtract(load_factor, 1.0) / LOAD_FACTOR_SCALE
    out[..., L["log_sigma_axes"]] = np.log(np.maximum(sigma_axes, SIGMA_FLOOR) / prior) \
        / LOG_SIGMA_SCALE
    out[..., _I_TIME] = time_fraction
    if estimate is not None:
        out[..., L["estimate"]] = np.divide(estimate, prior)
    return bounded_float32(out)


# ------------------------------------------------------------------- decoding
@dataclass(frozen=True)
class DecodedObservation:
    """The physical values of one observation (as far as float32 and the clip keep them).

    ``roll``, ``pitch``, ``heading_change`` [rad] from their sine and cosine;
    ``body_rates`` [rad/s]; ``airspeed_change`` [m/s], ``altitude_change`` [m] since
    reset; ``load_factor`` [g]; ``sigma_ratio`` ``sigma_i / prior_i``;
    ``time_fraction``; ``estimate_ratio`` (estimate / prior) or None.
    """

    roll: float
    pitch: float
    heading_change: float
    body_rates: Array
    airspeed_change: float
    altitude_change: float
    load_factor: float
    sigma_ratio: Array
    time_fraction: float
    estimate_ratio: Array | None


def _vector(obs: object) -> Array:
    o = np.asarray(obs, dtype=float).reshape(-1)
    if o.size not in (OBS_SIZE, OBS_SIZE_WITH_ESTIMATE):
        raise ValueError(f"obs has {o.size} elements; expected {OBS_SIZE} or "
                         f"{OBS_SIZE_WITH_ESTIMATE} (include_estimate=True)")
    return o


def decode(obs: object) -> DecodedObservation:
    """Physical values of one observation vector (16 or 19 elements)."""
    o = _vector(obs)
    L = OBS_LAYOUT
    sc = [o[L[k]] for k in ("sin_cos_roll", "sin_cos_pitch", "sin_cos_heading_change")]
    return DecodedObservation(
        roll=math.atan2(sc[0][0], sc[0][1]), pitch=math.atan2(sc[1][0], sc[1][1]),
        heading_change=math.atan2(sc[2][0], sc[2][1]),
        body_rates=o[L["body_rates"]].copy(),
        airspeed_change=float(o[_I_AIRSPEED]) * AIRSPEED_SCALE,
        altitude_change=float(o[_I_ALTITUDE]) * ALTITUDE_SCALE,
        load_factor=float(o[_I_LOAD]) * LOAD_FACTOR_SCALE + 1.0,
        sigma_ratio=np.exp(o[L["log_sigma_axes"]] * LOG_SIGMA_SCALE),
        time_fraction=float(o[_I_TIME]),
        estimate_ratio=o[L["estimate"]].copy() if o.size == OBS_SIZE_WITH_ESTIMATE else None)


def airspeed_change(obs: object) -> float:
    """Airspeed change since reset [m/s] of one observation."""
    return float(_vector(obs)[_I_AIRSPEED]) * AIRSPEED_SCALE


def altitude_change(obs: object) -> float:
    """Altitude change since reset [m] of one observation."""
    return float(_vector(obs)[_I_ALTITUDE]) * ALTITUDE_SCALE


def time_fraction(obs: object) -> Array:
    """Elapsed fraction of the episode of each observation row: shape ``obs.shape[:-1]``
    (a 0-d array for one observation); rows of 16 or 19 elements."""
    o = np.asarray(obs, dtype=float)
    if o.ndim == 0 or o.shape[-1] not in (OBS_SIZE, OBS_SIZE_WITH_ESTIMATE):
        raise ValueError(f"obs has shape {o.shape}; expected (..., {OBS_SIZE}) or "
                         f"(..., {OBS_SIZE_WITH_ESTIMATE})")
    return o[..., _I_TIME]


__all__ = ["AIRSPEED_SCALE", "ALTITUDE_SCALE", "DecodedObservation", "ESTIMATE_FIELD",
           "LOAD_FACTOR_SCALE", "LOG_SIGMA_SCALE", "OBS_BOUND", "OBS_FIELDS", "OBS_LAYOUT",
           "OBS_SIZE", "OBS_SIZE_WITH_ESTIMATE", "SIGMA_FLOOR", "airspeed_change",
           "altitude_change", "bounded_float32", "decode", "encode", "obs_size",
           "time_fraction"]
