"""Typed exceptions shared by the inner layers (no gymnasium here)."""

from __future__ import annotations


class AlignEnvError(Exception):
    """Base class of alignenv's own exceptions."""


class ConfigError(ValueError, AlignEnvError):
    """A configuration value is invalid; the message names the field and the allowed range."""


class SimulationDiverged(AlignEnvError):
    """The flight simulation left its valid domain.

    Attributes
    ----------
    reason:
        Short machine-readable reason, e.g. ``"non_finite_state"``,
        ``"ground_contact"``, ``"altitude_envelope"``.
    """

    def __init__(self, reason: str, message: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {message}" if message else reason)


class FilterDiverged(AlignEnvError):
    """The estimator's covariance or state became non-finite or lost positive definiteness."""

    def __init__(self, reason: str, message: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {message}" if message else reason)


def require(condition: bool, field: str, value: object, allowed: str) -> None:
    """Raise :class:`ConfigError` naming *field*, its *value* and the *allowed* range."""
    if not condition:
        raise ConfigError(f"{field}={value!r} is invalid; allowed: {allowed}")
