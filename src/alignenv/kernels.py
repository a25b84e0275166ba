"""Optional compiled kernels (numba) for the per-agent-step hot spots (issue 8, round 4).

The default is the pure-numpy code, bit for bit.  The compiled path is opt-in:

    pip install "alignenv[fast]"          # numba
    ALIGNENV_KERNELS=numba python ...     # read once, when alignenv.kernels is imported

Allowed values of ``ALIGNENV_KERNELS``: unset (or empty) or ``"numpy"`` (default,
the reference implementation) and ``"numba"``.  Any other value raises
:class:`~alignenv.errors.ConfigError`; ``"numba"`` without numba installed raises
:class:`KernelsUnavailableError` (an :class:`ImportError`).  :data:`ACTIVE` holds the
choice; objects read it when they are built (a :class:`TransferAlignmentFilter`
at construction), so :func:`select` (for tests and benchmarks) affects only
objects built after it.

The kernels are compiled with ``cache=True`` (once per machine and numba
version, into ``__pycache__``; the first import compiles them, a few seconds)
and without ``fastmath``: IEEE arithmetic, but loops instead of numpy/BLAS
calls, so sums are taken in a different order and results differ from the
numpy path in the last bits (relative ~1e-15 per operation).  The numpy
functions next to each caller stay the reference; ``tests/test_kernels.py``
compares each kernel with its reference.

No gymnasium here (and numba is imported only when selected).
"""

from __future__ import annotations

import os
from typing import Any

from alignenv.errors import ConfigError

__all__ = ["ACTIVE", "ENV_VAR", "ALLOWED", "KernelsUnavailableError", "select", "numba_available",
           "load"]

ENV_VAR = "ALIGNENV_KERNELS"
ALLOWED = ("numpy", "numba")


class KernelsUnavailableError(ImportError):
    """``ALIGNENV_KERNELS=numba`` (or ``select("numba")``) without numba installed."""


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


_impl: Any = None


def load() -> Any:
    """The compiled kernel module (:mod:`alignenv._numba_kernels`), imported on first use."""
    global _impl
    if _impl is None:
        try:
            from alignenv import _numba_kernels
        except ImportError as exc:
            if numba_available():
                raise
            raise KernelsUnavailableError(
                f"{ENV_VAR}=numba needs numba, which is not installed "
                f"(pip install 'alignenv[fast]', or unset {ENV_VAR} for the numpy path)"
            ) from exc
        _impl = _numba_kernels
    return _impl


def _parse(value: str | None) -> str:
    if value is None or value == "" or value == "numpy":
        return "numpy"
    if value == "numba":
        return "numba"
    raise ConfigError(f"{ENV_VAR}={value!r} is invalid; allowed: unset, 'numpy' or 'numba'")


def select(name: str) -> str:
    """Set :data:`ACTIVE` (``"numpy"`` or ``"numba"``) for objects built afterwards; returns
    the previous choice.  For tests and benchmarks; normal use is the environment variable."""
    global ACTIVE
    choice = _parse(name)
    if choice == "numba":
        load()
    previous, ACTIVE = ACTIVE, choice
    return previous


ACTIVE: str = _parse(os.environ.get(ENV_VAR))
if ACTIVE == "numba":
    load()
