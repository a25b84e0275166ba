"""Autopilot acceptance: the step responses and turns the foundation issue specifies."""

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError
from alignenv.sim.autopilot import Autopilot, AutopilotConfig, Command
from alignenv.sim.maneuvers import CoordinatedTurn, SpeedChange


def _bank_step(flight, target_deg, duration=20.0):
    flight.reset(np.random.default_rng(0))
    tb = flight.fly(lambda t: Command(bank=math.radians(target_deg)), duration)
    t = tb.t - tb.t[0]
    roll = np.degrees(tb.euler[:, 0])
    return t, roll, tb


@pytest.mark.parametrize(("fixture", "target", "t90_max"), [("f16_flight", 45.0, 3.0),
                                                            ("c172_flight", 30.0, 5.0)])
def test_bank_step(request, fixture, target, t90_max):
    t, roll, _ = _bank_step(request.getfixturevalue(fixture), target)
    t90 = t[np.argmax(roll >= 0.9 * target)]
    assert roll.max() >= 0.9 * target
    assert t90 <= t90_max, f"90 % at {t90:.2f} s"
    assert roll.max() <= 1.15 * target, "overshoot over 15 %"
    assert abs(roll[t > 15.0].mean() - target) < 2.0


@pytest.mark.parametrize(("fixture", "bank"), [("f16_flight", 60.0), ("c172_flight", 30.0)])
def test_coordinated_level_turn(request, fixture, bank):
    fl = request.getfixturevalue(fixture)
    fl.reset(np.random.default_rng(0))
    tb = fl.fly(CoordinatedTurn(math.radians(bank)), 30.0)
    t = tb.t - tb.t[0]
    assert np.abs(tb.alt - tb.alt[0]).max() < 50.0
    settled = t > 5.0
    assert np.degrees(np.abs(tb.beta[settled])).max() < 2.0
    # It really turns: heading change of a level turn at that bank.
    assert abs(np.degrees(tb.euler[settled, 0]).mean() - bank) < 2.0
    n_expected = 1.0 / math.cos(math.radians(bank))
    assert abs(tb.load_factor[settled].mean() - n_expected) < 0.1


def test_f16_load_factor_step(f16_flight):
    fl = f16_flight
    fl.reset(np.random.default_rng(0))
    tb = fl.fly(lambda t: Command(load_factor=3.0 if t >= 1.0 else None), 5.0)
    t = tb.t - tb.t[0]
    after = t >= 3.0  # 2 s after the step
    assert np.abs(tb.load_factor[after] - 3.0).max() < 0.2


def test_speed_change_is_tracked(f16_flight):
    fl = f16_flight
    fl.reset(np.random.default_rng(0))
    v0 = fl.aircraft.config.ic.airspeed
    tb = fl.fly(SpeedChange(delta=20.0, start=1.0), 40.0)
    assert abs(tb.airspeed[-1] - (v0 + 20.0)) < 3.0


def test_rate_must_divide_sim_rate():
    with pytest.raises(ConfigError, match="rate_hz"):
        Autopilot("f16", {}, 120.0, AutopilotConfig(rate_hz=50.0))


def test_bank_command_is_limited(f16_flight):
    fl = f16_flight
    fl.reset(np.random.default_rng(0))
    cfg = fl.autopilot.config
    tb = fl.fly(lambda t: Command(bank=math.radians(89.0)), 8.0)
    assert np.abs(tb.euler[:, 0]).max() < cfg.max_bank + math.radians(3.0)
