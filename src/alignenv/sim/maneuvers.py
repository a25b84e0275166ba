"""Maneuver schedules: deterministic functions of time returning autopilot commands.

Each schedule is a frozen dataclass (its parameters are tunable and
printable) that is called with the time since the maneuver's start [s] and
returns a :class:`~alignenv.sim.autopilot.Command`.  :class:`Sequence`
chains schedules.  These become the scripted baselines of the env.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from alignenv.errors import require
from alignenv.sim.autopilot import Command

Schedule = Callable[[float], Command]


@dataclass(frozen=True)
class StraightAndLevel:
    """Wings level, altitude and airspeed held."""

    def __call__(self, t: float) -> Command:
        return Command()


@dataclass(frozen=True)
class CoordinatedTurn:
    """A coordinated level turn at constant *bank* [rad] (positive right), entered at *start* s."""

    bank: float = math.radians(60.0)
    start: float = 0.0

    def __post_init__(self) -> None:
        require(abs(self.bank) < math.radians(85.0), "bank", self.bank, "|bank| < 85 deg (rad)")

    def __call__(self, t: float) -> Command:
        return Command(bank=self.bank if t >= self.start else 0.0)


@dataclass(frozen=True)
class STurn:
    """Level turns alternating between +bank and -bank every half *period* [s]."""

    bank: float = math.radians(45.0)
    period: float = 20.0

    def __post_init__(self) -> None:
        require(abs(self.bank) < math.radians(85.0), "bank", self.bank, "|bank| < 85 deg (rad)")
        require(self.period > 0, "period", self.period, "> 0 s")

    def __call__(self, t: float) -> Command:
        half = (t // (0.5 * self.period)) % 2
        return Command(bank=self.bank if half == 0 else -self.bank)


@dataclass(frozen=True)
class WingRock:
    """Sinusoidal bank ``amplitude sin(2 pi frequency t)`` about wings level, altitude held."""

    amplitude: float = math.radians(20.0)
    frequency: float = 0.5

    def __post_init__(self) -> None:
        require(0 <= self.amplitude < math.radians(85.0), "amplitude", self.amplitude,
                "[0, 85 deg) in rad")
        require(0 < self.frequency <= 2.0, "frequency", self.frequency, "(0, 2] Hz")

    def __call__(self, t: float) -> Command:
        w = 2.0 * math.pi * self.frequency
        return Command(bank=self.amplitude * math.sin(w * t),
                       bank_rate=self.amplitude * w * math.cos(w * t))


@dataclass(frozen=True)
class PullUpPushOver:
    """Load-factor pulses: *high* g for *duration* s, then *low* g for *duration* s, every *period*.

    Between pulses the altitude hold flies level.  The first pulse starts at *start*.
    """

    high: float = 2.5
    low: float = 0.2
    duration: float = 2.0
    period: float = 10.0
    start: float = 1.0

    def __post_init__(self) -> None:
        require(self.high > 1.0, "high", self.high, "> 1 g")
        require(self.low < 1.0, "low", self.low, "< 1 g")
        require(self.duration > 0, "duration", self.duration, "> 0 s")
        require(self.period >= 2 * self.duration, "period", self.period,
                f">= 2 * duration ({2 * self.duration} s)")

    def __call__(self, t: float) -> Command:
        if t < self.start:
            return Command()
        phase = (t - self.start) % self.period
        if phase < self.duration:
            return Command(load_factor=self.high)
        if phase < 2 * self.duration:
            return Command(load_factor=self.low)
        return Command()


@dataclass(frozen=True)
class SpeedChange:
    """Step the airspeed by *delta* [m/s] at *start* [s]; back after *hold* [s] if given.

    The step is relative to the airspeed the autopilot holds (the flight's start).
    """

    delta: float = 30.0
    start: float = 1.0
    hold: float | None = None

    def __post_init__(self) -> None:
        require(abs(self.delta) <= 150.0, "delta", self.delta, "[-150, 150] m/s")
        require(self.hold is None or self.hold > 0, "hold", self.hold, "None or > 0 s")

    def __call__(self, t: float) -> Command:
        on = t >= self.start and (self.hold is None or t < self.start + self.hold)
        return Command(airspeed_offset=self.delta if on else 0.0)


@dataclass(frozen=True)
class Sequence:
    """Schedules flown one after another: ``Sequence(((s1, 20.0), (s2, 30.0), ...))``.

    Each schedule sees the time since its own segment began; after the last
    segment the last schedule continues.
    """

    segments: tuple[tuple[Schedule, float], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        require(len(self.segments) > 0, "segments", self.segments, "at least one (schedule, "
                "duration) pair")
        for i, (_, d) in enumerate(self.segments):
            require(d > 0, f"segments[{i}].duration", d, "> 0 s")

    @property
    def duration(self) -> float:
        return sum(d for _, d in self.segments)

    def __call__(self, t: float) -> Command:
        t0 = 0.0
        for sched, d in self.segments:
            if t < t0 + d:
                return sched(t - t0)
            t0 += d
        sched, d = self.segments[-1]
        return sched(t - t0 + d)


def wing_rock_then_turn(amplitude: float = math.radians(20.0), frequency: float = 0.5,
                        rock_time: float = 20.0, bank: float = math.radians(60.0)) -> Sequence:
    """Wing rock for *rock_time* s, then a coordinated turn at *bank*."""
    return Sequence(((WingRock(amplitude, frequency), rock_time), (CoordinatedTurn(bank), 1e9)))
