"""One per-agent-step telemetry recorder (alignenv.telemetry) behind the env's render
history, the evaluation's series and the export's custom properties."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import alignenv  # noqa: F401
from alignenv.baselines import make_baseline
from alignenv.evaluation.episodes import SERIES_KEYS, run_episode
from alignenv.nav.earth import local_north_east
from alignenv.telemetry import RENDER_KEYS, Telemetry


def test_env_records_what_info_says_at_every_step() -> None:
    env = gym.make("alignenv/TransferAlign-v0", duration=2.0)
    base = env.unwrapped
    assert base.telemetry.series() == {k: [] for k in SERIES_KEYS} and base._history == {}
    _, info = env.reset(seed=2)
    start = base.run.truth
    infos, truths = [info], [start]
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.array([0.7, 0.2, -0.3], dtype=np.float32))
        infos.append(info)
        truths.append(base.run.truth)
        done = term or trunc
    s = base.telemetry.series()
    assert tuple(s) == SERIES_KEYS and all(len(v) == len(infos) == 11 for v in s.values())
    assert s["t"] == [i["time"] for i in infos]
    assert s["misalignment"] == [i["misalignment"] for i in infos]
    assert s["sigma"] == [i["misalignment_sigma"] for i in infos]
    assert s["lipton"] == [i["lipton_reference"] for i in infos]
    lat0, lon0 = float(start.lat[0]), float(start.lon[0])
    for k, tb in enumerate(truths):
        n, e = local_north_east(float(tb.lat[-1]), float(tb.lon[-1]), lat0, lon0)
        assert (s["north"][k], s["east"][k]) == (n, e)
        assert s["altitude"][k] == float(tb.alt[-1]) - float(start.alt[0])
        assert s["bank"][k] == float(tb.euler[-1, 0])
        assert s["load_factor"][k] == float(tb.load_factor[-1])
        assert s["airspeed"][k] == float(tb.airspeed[-1])
    h = base._history  # the render's view: its keys, the bank in degrees
    assert tuple(h) == RENDER_KEYS
    assert h["bank"] == [math.degrees(b) for b in s["bank"]]
    assert all(h[k] == s[k] for k in RENDER_KEYS if k != "bank")
    # a reset starts new lists: a series handed out before stays as it was
    env.reset(seed=3)
    assert len(s["t"]) == 11 and len(base.telemetry) == 1
    env.close()


def test_evaluation_series_is_the_env_telemetry() -> None:
    env = gym.make("alignenv/TransferAlign-v0", duration=2.0)
    res = run_episode(env, make_baseline("s_turn", env=env), 5)
    assert res.series == env.unwrapped.telemetry.series()
    assert res.series["misalignment"][0] == res.initial_misalignment
    assert res.series["misalignment"][-1] == res.final_misalignment
    env.close()


def test_recorder_reads_the_run_when_values_are_not_given() -> None:
    env = gym.make("alignenv/TransferAlign-v0", duration=2.0)
    env.reset(seed=1)
    run = env.unwrapped.run
    tel = Telemetry()
    with pytest.raises(RuntimeError, match="before start"):
        tel.record(run)
    tel.start(run)
    env.step(np.zeros(3, dtype=np.float32))
    tel.record(run)
    assert tel.series() == env.unwrapped.telemetry.series()
    env.close()
