"""Typed, validated configuration of the transfer-alignment environments (no YAML here)."""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

from alignenv.errors import ConfigError, require

REWARD_MODES = ("sigma", "error", "log_sigma", "log_error", "final_error", "final_bound")
ACTION_MODES = ("autopilot", "stick")
#: The frames of the alignment error the env can report and reward (keyword argument
#: ``error_frame``): the slave's case (its mounting, v0) or its instrument frame (the
#: accelerometer triad's axes); :data:`alignenv.estimation.filter.FRAMES`.
ERROR_FRAMES = ("case", "instrument")
#: The filter configurations of keyword argument ``estimator``: ``"v0"`` (the v0 filter:
#: misalignment, biases and droop states, constant instrument errors in R) or
#: ``"honest"`` (``FilterConfig.honest()``: cross-coupling and scale-factor states, the
#: master's constant errors as consider states).
ESTIMATORS = ("v0", "honest")
#: The estimators of a navigation link (keyword argument ``link``; ``TransferAlign-v1``):
#: ``"v1"``, the slave's strapdown navigation aligned by velocity and attitude matching
#: (``NavFilterConfig.v1()``, alignenv.estimation.nav_filter).
NAV_ESTIMATORS = ("v1",)
#: The data links of keyword argument ``link``: ``"ideal"`` (v0: the master's raw IMU
#: increments of every sample, on time) or ``"v1"`` (``LinkConfig.v1()``: the master
#: INS's navigation solution at 50 Hz, 3-20 ms late, time-tagged at arrival).
LINK_PRESETS = ("ideal", "v1")
#: The structural vibration presets of keyword argument ``vibration``.
VIBRATION_PRESETS = ("off", "fighter_pylon")

_C = TypeVar("_C")


# ------------------------------------------------------------ validation helpers
def is_number(value: object) -> bool:
    """A real number (int, float, numpy scalar) that is not a bool; never a string."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _interval(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool,
              unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"
    if lo is not None:
        return f"a number {'>' if lo_open else '>='} {lo:g}{u}"
    if hi is not None:
        return f"a number {'<' if hi_open else '<='} {hi:g}{u}"
    return f"a finite number{u}"


def check_number(field: str, value: object, lo: float | None = None, hi: float | None = None,
                 *, lo_open: bool = False, hi_open: bool = False, unit: str = "",
                 allowed: str | None = None) -> None:
    """Refuse anything but a finite real number (no strings, no bools) inside the interval.

    The message is ``field=value is invalid; allowed: a number in (lo, hi] unit`` (or
    *allowed* if given).
    """
    text = allowed or _interval(lo, hi, lo_open, hi_open, unit)
    ok = is_number(value) and math.isfinite(value)  # type: ignore[arg-type]
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo  # type: ignore[operator]
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi  # type: ignore[operator]
    require(bool(ok), field, value, text)


def check_keys(given: Mapping[Any, Any], allowed: Iterable[str], prefix: str = "",
               what: str = "key", shown: str | None = None) -> None:
    """Refuse a key of *given* not in *allowed*: the message names ``prefix + key``, suggests
    the closest allowed name and lists them all (or *shown*)."""
    names = list(allowed)
    for key in given:
        if key in names:
            continue
        close = difflib.get_close_matches(str(key), names, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{prefix}{key}={given[key]!r} is invalid (unknown {what}{hint}); "
                          f"allowed: {shown or ', '.join(names)}")


def config_from(cls: type[_C], value: object, field: str, **base: Any) -> _C:
    """*value* as a *cls* (one of the config dataclasses): an instance as it is, ``None`` as
    the defaults (with *base*), a dict as its fields over *base*; unknown fields and other
    types are refused with the list of the fields."""
    if isinstance(value, cls):
        return value
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    if value is None:
        value = {}
    if not isinstance(value, Mapping):
        raise ConfigError(f"{field}={value!r} is invalid; allowed: None, a {cls.__name__} or a "
                          f"dict of its fields {', '.join(names)}")
    check_keys(value, names, prefix=f"{field}.", what=f"{cls.__name__} field")
    return cls(**{**base, **value})


@dataclass(frozen=True)
class ActionConfig:
    """How the agent's Box(-1, 1) actions map to commands.

    Attributes
    ----------
    mode:
        ``"autopilot"``: (bank, load factor, airspeed) commands through the
        autopilot; ``"stick"``: raw normalized (aileron, elevator, rudder,
        throttle) held over the agent step.
    max_bank:
        Bank command at action +-1 [rad].
    max_load_factor_offset:
        Load factor added to the level-flight value at action +-1 [g].
    max_airspeed_offset:
        Airspeed change from the start at action +-1 [m/s].
    """

    mode: str = "autopilot"
    max_bank: float = math.radians(60.0)
    max_load_factor_offset: float = 2.0
    max_airspeed_offset: float = 30.0

    def __post_init__(self) -> None:
        require(self.mode in ACTION_MODES, "action.mode", self.mode, f"one of {ACTION_MODES}")
        check_number("action.max_bank", self.max_bank, 0.0, math.radians(80.0), lo_open=True,
                     allowed="a number in (0, 80 deg], in rad")
        check_number("action.max_load_factor_offset", self.max_load_factor_offset, 0.0, 5.0,
                     unit="g")
        check_number("action.max_airspeed_offset", self.max_airspeed_offset, 0.0, 100.0,
                     unit="m/s")


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms (their sum is the reward).

    Attributes
    ----------
    mode:
        Alignment term: ``"sigma"`` (decrease of the filter's whole-angle 1-sigma
        over its initial value), ``"error"`` (decrease of the true whole-angle error
        over the initial error), ``"log_sigma"`` (decrease of ln sigma over
        ``ln(sigma_0 / sigma_ref)``) or ``"log_error"`` (decrease of ln e over
        ``ln(e_0 / sigma_ref)``: every halving of the true error is worth the same,
        whether from 20 to 10 mrad or from 0.8 to 0.4 mrad).  Each telescopes over an
        episode to the total reduction.  ``"final_error"``: ``-(e_T / error_scale)^2``
        at the last step of the episode, zero before (the evaluation's statistic;
        meant for training with ``PairedBaselineReward``, which removes the part the
        episode's sensor errors explain).  ``"final_bound"``: ``-(b_T / error_scale)^2``
        with the information bound ``b_T`` of the flight at the last step (v1 with
        ``information_bound=True``; docs/estimation.md): the flight's worth without the
        noise of the error's realisation.
    alignment_weight:
        Scale of the alignment term.
    sigma_ref:
        Reference angle of the ``log_sigma`` and ``log_error`` normalizations [rad].
    error_scale:
        Angle that scores -1 in modes ``final_error`` and ``final_bound`` [rad].
    load_factor_limit, load_factor_weight:
        Penalty ``weight * (|n| - limit)`` per second above the limit [g].
    altitude_band, altitude_weight:
        Penalty ``weight * (|h - h0| - band) / band`` per second outside the band [m].
    min_airspeed, airspeed_weight:
        Penalty ``weight * (v_min - v) / v_min`` per second below the minimum [m/s].
    effort_weight:
        Penalty ``weight * |a|^2`` per second (0: off).
    termination_penalty:
        Subtracted once on termination (crash, divergence, envelope breach).
    """

    mode: str = "error"
    alignment_weight: float = 1.0
    sigma_ref: float = 1e-4
    error_scale: float = 3e-4
    load_factor_limit: float = 5.0
    load_factor_weight: float = 0.1
    altitude_band: float = 500.0
    altitude_weight: float = 0.1
    min_airspeed: float = 150.0
    airspeed_weight: float = 0.1
    effort_weight: float = 0.0
    termination_penalty: float = 1.0

    def __post_init__(self) -> None:
        require(self.mode in REWARD_MODES, "reward.mode", self.mode, f"one of {REWARD_MODES}")
        for name in ("alignment_weight", "load_factor_weight", "altitude_weight",
                     "airspeed_weight", "effort_weight", "termination_penalty"):
            check_number(f"reward.{name}", getattr(self, name), 0.0)
        check_number("reward.sigma_ref", self.sigma_ref, 0.0, 0.1, lo_open=True, hi_open=True,
                     unit="rad")
        check_number("reward.error_scale", self.error_scale, 0.0, 0.1, lo_open=True,
                     hi_open=True, unit="rad")
        check_number("reward.load_factor_limit", self.load_factor_limit, 1.0, 9.0,
                     lo_open=True, unit="g")
        check_number("reward.altitude_band", self.altitude_band, 0.0, lo_open=True, unit="m")
        check_number("reward.min_airspeed", self.min_airspeed, 0.0, unit="m/s")


@dataclass(frozen=True)
class EpisodeConfig:
    """Timing and termination.

    Its fields are keyword arguments of the env of the same names, and its messages name
    them so (``duration=...``, not ``episode.duration=...``).

    Attributes
    ----------
    agent_rate_hz:
        Agent decision rate [Hz]; the filter rate must be a multiple of... (the
        agent interval must hold a whole number of autopilot and filter intervals).
    duration:
        Episode length [s] (truncation).
    max_altitude_deviation:
        Terminate when the altitude leaves ``h0 +- this`` [m].
    heading_jitter:
        Initial heading drawn uniformly in ``heading +- jitter`` [rad].
    include_estimate:
        Add the filter's misalignment estimate to the observation.
    error_frame:
        The frame of the alignment error that ``info["misalignment"]``,
        ``misalignment_axes``, ``misalignment_sigma``, ``misalignment_covariance``, the
        reward's alignment term and the observation's sigma entries use: ``"case"``
        (default, v0: the mounting of the slave's case) or ``"instrument"`` (the slave's
        accelerometer triad's axes, which its INS navigates with).
    """

    agent_rate_hz: float = 5.0
    duration: float = 60.0
    max_altitude_deviation: float = 2000.0
    heading_jitter: float = 0.0
    include_estimate: bool = False
    error_frame: str = "case"

    def __post_init__(self) -> None:
        check_number("agent_rate_hz", self.agent_rate_hz, 0.0, 40.0, lo_open=True, unit="Hz")
        check_number("duration", self.duration, 0.0, 3600.0, lo_open=True, unit="s")
        check_number("max_altitude_deviation", self.max_altitude_deviation, 0.0, lo_open=True,
                     unit="m")
        check_number("heading_jitter", self.heading_jitter, 0.0, math.pi,
                     allowed="a number in [0, pi] rad")
        require(isinstance(self.include_estimate, bool), "include_estimate",
                self.include_estimate, "True or False")
        require(isinstance(self.error_frame, str) and self.error_frame in ERROR_FRAMES,
                "error_frame", self.error_frame, f"one of {', '.join(map(repr, ERROR_FRAMES))}")


@dataclass(frozen=True)
class EnvOptions:
    """Everything that is not the scenario (the truth and filter models)."""

    action: ActionConfig = field(default_factory=ActionConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
