import math

import pytest

from alignenv.errors import ConfigError
from alignenv.sim.maneuvers import (
    CoordinatedTurn,
    PullUpPushOver,
    Sequence,
    SpeedChange,
    StraightAndLevel,
    STurn,
    WingRock,
    wing_rock_then_turn,
)


def test_schedules_are_deterministic_functions_of_time():
    for s in (StraightAndLevel(), CoordinatedTurn(), STurn(), WingRock(), PullUpPushOver(),
              SpeedChange(), wing_rock_then_turn()):
        assert [s(t) for t in (0.0, 1.3, 7.7, 33.0)] == [s(t) for t in (0.0, 1.3, 7.7, 33.0)]


def test_s_turn_reverses_every_half_period():
    s = STurn(bank=math.radians(45), period=20.0)
    assert s(1.0).bank > 0 and s(11.0).bank < 0 and s(21.0).bank > 0


def test_wing_rock_amplitude_and_frequency():
    w = WingRock(amplitude=0.3, frequency=0.5)
    assert abs(w(0.5).bank - 0.3) < 1e-12 and abs(w(1.5).bank + 0.3) < 1e-12


def test_pull_up_push_over_pulses():
    p = PullUpPushOver(high=2.5, low=0.2, duration=2.0, period=10.0, start=1.0)
    assert p(0.5).load_factor is None
    assert p(2.0).load_factor == 2.5 and p(4.0).load_factor == 0.2
    assert p(7.0).load_factor is None and p(12.0).load_factor == 2.5


def test_sequence_hands_over_with_local_time():
    seq = Sequence(((WingRock(0.2, 0.5), 10.0), (CoordinatedTurn(0.5), 5.0)))
    assert seq.duration == 15.0
    assert seq(10.5).bank == 0.5
    assert abs(seq(0.5).bank - 0.2) < 1e-12
    assert seq(100.0).bank == 0.5  # the last schedule continues


def test_speed_change():
    s = SpeedChange(delta=20.0, start=1.0, hold=5.0)
    assert [s(t).airspeed_offset for t in (0.0, 2.0, 7.0)] == [0.0, 20.0, 0.0]


@pytest.mark.parametrize("make", [lambda: WingRock(frequency=0.0), lambda: STurn(period=-1),
                                  lambda: PullUpPushOver(high=0.5), lambda: Sequence(()),
                                  lambda: CoordinatedTurn(bank=2.0)])
def test_bad_parameters_raise(make):
    with pytest.raises(ConfigError):
        make()
