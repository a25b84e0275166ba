"""Input validation shared by the theory modules.

Every check raises :class:`alignenv.errors.ConfigError` (a ``ValueError``) whose
message names the argument, the offending value and the allowed range.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import ConfigError

Array = NDArray[np.float64]


def _show(x: Array) -> str:
    if x.ndim == 0:
        return repr(float(x))
    return np.array2string(x, precision=6, threshold=6)


def arr(x: Any, name: str) -> Array:
    """*x* as a float array; non-numeric or non-finite values are an error."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name}={x!r} is invalid; allowed: a real number or array") from exc
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}={_show(a)} is invalid; allowed: finite values")
    return a


def nonneg(x: Any, name: str) -> Array:
    """Finite and >= 0 (variances, mean squares, standard deviations, angles)."""
    a = arr(x, name)
    if np.any(a < 0):
        raise ConfigError(f"{name}={_show(a)} is invalid; allowed: >= 0 (it must not be negative)")
    return a


def positive(x: Any, name: str) -> Array:
    """Finite and > 0 (vector magnitudes, ranges, radii)."""
    a = arr(x, name)
    if np.any(a <= 0):
        raise ConfigError(f"{name}={_show(a)} is invalid; allowed: > 0")
    return a


def interval(x: Any, name: str, lo: float, hi: float, *, open_lo: bool = False,
             open_hi: bool = False, unit: str = "rad") -> Array:
    """Finite and inside [lo, hi] (ends open where asked)."""
    a = arr(x, name)
    bad_lo = a <= lo if open_lo else a < lo
    bad_hi = a >= hi if open_hi else a > hi
    if np.any(bad_lo | bad_hi):
        left = "(" if open_lo else "["
        right = ")" if open_hi else "]"
        raise ConfigError(
            f"{name}={_show(a)} is invalid; allowed: {left}{lo:g}, {hi:g}{right} {unit}".rstrip()
        )
    return a


def theta_open(x: Any, name: str = "theta") -> Array:
    """An angle between two vectors strictly inside (0, pi) [rad]."""
    return interval(x, name, 0.0, math.pi, open_lo=True, open_hi=True)


def choice(value: Any, name: str, allowed: tuple[str, ...]) -> str:
    """One of the *allowed* strings."""
    if value not in allowed:
        raise ConfigError(f"{name}={value!r} is invalid; allowed: {', '.join(map(repr, allowed))}")
    return str(value)


def rotation(R: Any, name: str = "R", tol: float = 1e-6) -> Array:
    """A (..., 3, 3) proper rotation matrix: R^T R = I and det R = +1 within *tol*."""
    a = arr(R, name)
    if a.shape[-2:] != (3, 3):
        raise ConfigError(f"{name} has shape {a.shape}; allowed: (..., 3, 3)")
    err = np.abs(np.swapaxes(a, -1, -2) @ a - np.eye(3)).max(axis=(-2, -1))
    det = np.linalg.det(a)
    if np.any(err > tol) or np.any(np.abs(det - 1.0) > tol):
        raise ConfigError(
            f"{name} is not a rotation matrix: max|R^T R - I| = {float(np.max(err)):.3g}, "
            f"det = {_show(np.asarray(det))}; allowed: orthogonal with det +1 within {tol:g}"
        )
    return a


def vec3(v: Any, name: str) -> Array:
    """A (..., 3) array of non-zero vectors."""
    a = arr(v, name)
    if a.shape[-1:] != (3,):
        raise ConfigError(f"{name} has shape {a.shape}; allowed: (..., 3)")
    if np.any(np.linalg.norm(a, axis=-1) == 0):
        raise ConfigError(f"{name}={_show(a)} is invalid; allowed: non-zero 3-vectors")
    return a


def out(x: Any) -> Any:
    """A 0-d result as a Python float, anything larger as an ndarray."""
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a
