"""The observation codec (alignenv.observation): one layout for the env and the baselines."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import alignenv  # noqa: F401
from alignenv import observation as ob


def test_layout_is_contiguous_and_the_estimate_comes_last() -> None:
    i = 0
    for name, n in (*ob.OBS_FIELDS, ob.ESTIMATE_FIELD):
        assert ob.OBS_LAYOUT[name] == slice(i, i + n)
        i += n
    assert (ob.OBS_SIZE, ob.OBS_SIZE_WITH_ESTIMATE) == (16, 19) == (ob.obs_size(False),
                                                                    ob.obs_size(True))


def test_encode_then_decode_gives_the_values_back() -> None:
    prior = np.full(3, 0.0175)
    sig = np.array([1e-3, 2e-4, 5e-3])
    est = np.array([0.01, -0.02, 0.003])
    o = ob.encode(roll=0.4, pitch=-0.1, heading_change=2.5, body_rates=(0.1, -0.2, 0.03),
                  airspeed_change=-12.5, altitude_change=250.0, load_factor=2.2,
                  sigma_axes=sig, prior_sigma=prior, time_fraction=0.35, estimate=est)
    assert o.dtype == np.float32 and o.shape == (19,)
    d = ob.decode(o)
    assert d.roll == pytest.approx(0.4, abs=1e-6)
    assert d.pitch == pytest.approx(-0.1, abs=1e-6)
    assert d.heading_change == pytest.approx(2.5, abs=1e-6)
    np.testing.assert_allclose(d.body_rates, [0.1, -0.2, 0.03], rtol=1e-6)
    assert d.airspeed_change == pytest.approx(-12.5, rel=1e-6)
    assert d.altitude_change == pytest.approx(250.0, rel=1e-6)
    assert d.load_factor == pytest.approx(2.2, rel=1e-6)
    np.testing.assert_allclose(d.sigma_ratio, sig / prior, rtol=1e-5)
    assert d.time_fraction == pytest.approx(0.35, rel=1e-6)
    np.testing.assert_allclose(d.estimate_ratio, est / prior, rtol=1e-6)
    # the same field at the same index without the estimate
    o16 = ob.encode(roll=0.4, pitch=-0.1, heading_change=2.5, body_rates=(0.1, -0.2, 0.03),
                    airspeed_change=-12.5, altitude_change=250.0, load_factor=2.2,
                    sigma_axes=sig, prior_sigma=prior, time_fraction=0.35)
    assert o16.tobytes() == o[:16].tobytes() and ob.decode(o16).estimate_ratio is None
    assert ob.time_fraction(np.stack([o, o]))[1] == ob.time_fraction(o16) == o[15]
    assert ob.altitude_change(o16) == d.altitude_change
    assert ob.airspeed_change(o16) == d.airspeed_change


def test_bounds_and_bad_sizes() -> None:
    o = ob.encode(roll=0.0, pitch=0.0, heading_change=0.0, body_rates=(math.nan, 1e9, -1e9),
                  airspeed_change=1e4, altitude_change=0.0, load_factor=1.0,
                  sigma_axes=np.zeros(3), prior_sigma=np.ones(3), time_fraction=0.0)
    assert o[6] == 0.0 and o[7] == ob.OBS_BOUND and o[8] == -ob.OBS_BOUND
    assert o[9] == ob.OBS_BOUND
    # sigma = 0 is floored at SIGMA_FLOOR: ln(1e-12) / ln(1000) = -4
    np.testing.assert_allclose(o[12:15], math.log(ob.SIGMA_FLOOR) / ob.LOG_SIGMA_SCALE, rtol=1e-6)
    with pytest.raises(ValueError, match="expected 16 or 19"):
        ob.decode(np.zeros(17))
    with pytest.raises(ValueError, match=r"expected \(\.\.\., 16\)"):
        ob.time_fraction(np.zeros((2, 5)))


@pytest.mark.parametrize("include_estimate", [False, True])
def test_the_env_observation_decodes_to_the_truth(include_estimate: bool) -> None:
    env = gym.make("alignenv/TransferAlign-v0", duration=2.0, include_estimate=include_estimate)
    obs, _ = env.reset(seed=4)
    base = env.unwrapped
    assert env.observation_space.shape == (ob.obs_size(include_estimate),)
    for k in range(3):
        obs, *_ = env.step(np.array([0.8, 0.3, 0.5], dtype=np.float32))
        tb, start = base.run.truth, base._start
        d = ob.decode(obs)
        assert d.roll == pytest.approx(float(tb.euler[-1, 0]), abs=1e-5)
        assert d.pitch == pytest.approx(float(tb.euler[-1, 1]), abs=1e-5)
        assert d.altitude_change == pytest.approx(float(tb.alt[-1] - start.alt[0]), abs=1e-3)
        assert d.airspeed_change == pytest.approx(float(tb.airspeed[-1] - start.airspeed[0]),
                                                  abs=1e-4)
        assert d.load_factor == pytest.approx(float(tb.load_factor[-1]), abs=1e-5)
        assert d.time_fraction == pytest.approx((k + 1) / base.max_steps, abs=1e-7)
        np.testing.assert_allclose(d.sigma_ratio, base.run.filter.sigma_axes / base._prior,
                                   rtol=1e-4)
        assert (d.estimate_ratio is not None) == include_estimate
    env.close()
