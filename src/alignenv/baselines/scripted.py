"""Scripted maneuver baselines on the autopilot action space (numpy only, no gymnasium).

Every policy here flies one of the schedules of :mod:`alignenv.sim.maneuvers`
through the env's autopilot actions ``[bank, load, speed]`` in [-1, 1]
(``alignenv/TransferAlign-v0``: bank command ``bank * max_bank`` (60 deg),
load factor ``n_level(bank) + load * max_load_factor_offset`` (2 g),
airspeed ``v0 + speed * max_airspeed_offset`` (30 m/s)).

Time
----
The observation's ``time_fraction`` element (index 15, see
:mod:`alignenv.observation`) is the fraction of the episode elapsed at the
start of the agent step, so the schedule time is
``t = time_fraction * duration + lead``.  ``duration`` must be the env's episode
length (``make_baseline(name, env=env)`` reads it, and the action scaling,
from the env); ``lead`` (default half an agent step, 0.1 s) evaluates the
schedule in the middle of the interval over which the env holds the action.

Mapping a :class:`~alignenv.sim.autopilot.Command` to an action
---------------------------------------------------------------
``bank / max_bank``; an absolute ``load_factor`` n becomes the offset
``n - 1 / cos(bank)`` over the level-turn value (the autopilot adds the
offset to ``cos(theta) / cos(phi)``; ``theta ~ 0``); ``load_factor_offset``
and ``airspeed_offset`` are scaled directly.  The bank-rate feed-forward of
:class:`~alignenv.sim.maneuvers.WingRock` cannot be expressed in the action
space and is dropped (``lead`` compensates part of the autopilot's lag).
Actions are clipped to [-1, 1].

All policies are frozen dataclasses: their fields are the tunable
parameters, whose defaults are tuned on ``alignenv/TransferAlign-v0`` by
``studies/tune_baselines.py`` (results in ``docs/baselines.md``);
:func:`alignenv.baselines.make_baseline` builds them by name.
The interface is stable-baselines3's ``predict(obs, state=None,
episode_start=None, deterministic=True) -> (action, state)``, for one
observation (16,) or a batch (n, 16); ``state`` is returned unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.errors import require
from alignenv.observation import time_fraction
from alignenv.sim import maneuvers
from alignenv.sim.autopilot import Command

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ScheduledPolicy:
    """Base class: a maneuver schedule flown through the autopilot action space.

    Attributes
    ----------
    duration:
        The env's episode length [s] (to turn the observation's time fraction into time).
    lead:
        Added to the schedule time [s] (default: half of a 5 Hz agent step).
    max_bank, max_load_factor_offset, max_airspeed_offset:
        The env's action scaling (``ActionConfig``) [rad, g, m/s].
    """

    duration: float = 60.0
    lead: float = 0.1
    max_bank: float = math.radians(60.0)
    max_load_factor_offset: float = 2.0
    max_airspeed_offset: float = 30.0

    def __post_init__(self) -> None:
        require(math.isfinite(self.duration) and self.duration > 0, "duration", self.duration,
                "> 0 s (the env's episode length)")
        require(math.isfinite(self.lead) and abs(self.lead) <= 5.0, "lead", self.lead,
                "[-5, 5] s")
        require(self.max_bank > 0, "max_bank", self.max_bank, "> 0 rad")
        require(self.max_load_factor_offset >= 0, "max_load_factor_offset",
                self.max_load_factor_offset, ">= 0 g")
        require(self.max_airspeed_offset >= 0, "max_airspeed_offset", self.max_airspeed_offset,
                ">= 0 m/s")

    # -- to be provided by subclasses
    def schedule(self) -> maneuvers.Schedule:
        raise NotImplementedError

    # -- the SB3 interface
    def time_of(self, obs: Array) -> Array:
        """Schedule time [s] for each observation row (its time fraction,
        :func:`alignenv.observation.time_fraction`)."""
        return time_fraction(obs) * self.duration + self.lead

    def action_of(self, cmd: Command) -> Array:
        """The [-1, 1] action that asks the env's autopilot for *cmd* (see the module docs)."""
        bank = cmd.bank / self.max_bank
        if cmd.load_factor is not None:
            offset = cmd.load_factor - 1.0 / max(math.cos(cmd.bank), 0.2)
        else:
            offset = cmd.load_factor_offset
        load = offset / self.max_load_factor_offset if self.max_load_factor_offset > 0 else 0.0
        speed = (cmd.airspeed_offset / self.max_airspeed_offset
                 if self.max_airspeed_offset > 0 else 0.0)
        return np.clip(np.array([bank, load, speed]), -1.0, 1.0)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        o = np.asarray(obs, dtype=float)
        if o.ndim not in (1, 2):
            raise ValueError(f"obs has shape {o.shape}; expected (obs_dim,) or (n_envs, obs_dim)")
        sched = self.schedule()
        times = np.atleast_1d(self.time_of(o))
        acts = np.stack([self.action_of(sched(float(t))) for t in times]).astype(np.float32)
        return (acts[0] if o.ndim == 1 else acts), state

    def __call__(self, obs: Any) -> NDArray[np.float32]:
        return self.predict(obs)[0]


@dataclass(frozen=True)
class StraightAndLevel(ScheduledPolicy):
    """Wings level, altitude and airspeed held (the unobservable-heading case)."""

    def schedule(self) -> maneuvers.Schedule:
        return maneuvers.StraightAndLevel()


@dataclass(frozen=True)
class CoordinatedTurnPolicy(ScheduledPolicy):
    """A coordinated level turn at *bank* [rad] entered at *start* [s]."""

    bank: float = math.radians(60.0)
    start: float = 0.0

    def schedule(self) -> maneuvers.Schedule:
        return maneuvers.CoordinatedTurn(bank=self.bank, start=self.start)


@dataclass(frozen=True)
class STurnPolicy(ScheduledPolicy):
    """Level turns alternating between +bank and -bank every half *period* [s]."""

    bank: float = math.radians(60.0)
    period: float = 40.0

    def schedule(self) -> maneuvers.Schedule:
        return maneuvers.STurn(bank=self.bank, period=self.period)


@dataclass(frozen=True)
class WingRockPolicy(ScheduledPolicy):
    """Sinusoidal bank ``amplitude sin(2 pi frequency t)`` about wings level."""

    amplitude: float = math.radians(45.0)
    frequency: float = 0.25

    def schedule(self) -> maneuvers.Schedule:
        return maneuvers.WingRock(amplitude=self.amplitude, frequency=self.frequency)


@dataclass(frozen=True)
class PullUpPushOverPolicy(ScheduledPolicy):
    """Load pulses: *high* g then *low* g, *pulse* s each, every *period* s from *start*."""

    high: float = 2.0
    low: float = 0.5
    pulse: float = 2.0
    period: float = 10.0
    start: float = 1.0

    def schedule(self) -> maneuvers.Schedule:
        return maneuvers.PullUpPushOver(high=self.high, low=self.low, duration=self.pulse,
                                        period=self.period, start=self.start)


@dataclass(frozen=True)
class SpeedChangePolicy(ScheduledPolicy):
    """Airspeed step of *delta* [m/s] at *start* [s], back after *hold* [s] (None: never)."""

    delta: float = -30.0
    start: float = 1.0
    hold: float | None = None

    def schedule(self) -> maneuvers.Schedule:
        return maneuvers.SpeedChange(delta=self.delta, start=self.start, hold=self.hold)


@dataclass(frozen=True)
class WingRockThenTurnPolicy(ScheduledPolicy):
    """Wing rock (*amplitude*, *frequency*) for *rock_time* s, then a turn at *bank*."""

    amplitude: float = math.radians(30.0)
    frequency: float = 0.25
    rock_time: float = 5.0
    bank: float = math.radians(60.0)

    def schedule(self) -> maneuvers.Schedule:
        return maneuvers.wing_rock_then_turn(amplitude=self.amplitude,
                                             frequency=self.frequency,
                                             rock_time=self.rock_time, bank=self.bank)
