"""``alignenv/TransferAlign-v1`` (issue 16): registration, configuration, the env
checkers, the vector entry point, determinism and random episodes without NaN."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import alignenv  # noqa: F401 (registers the ids)
from alignenv.envs import ALL_ENV_IDS, ENV_IDS, V1_ENV_IDS, TransferAlignEnv
from alignenv.errors import ConfigError

nav_filter = pytest.importorskip("alignenv.estimation.nav_filter")

V1 = "alignenv/TransferAlign-v1"
SHORT = {"duration": 2.0}
V1_KEYS = ("latency", "latency_estimate")


def _make(**kw):
    return gym.make(V1, **{**SHORT, **kw})


def _quiet_make(env_id, **kw):
    """gym.make without gymnasium's "v0 is out of date, consider v1" notice."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return gym.make(env_id, **kw)


# ---------------------------------------------------------------- registration
def test_v1_is_registered_beside_the_unchanged_v0_ids():
    assert set(ENV_IDS) == {"alignenv/TransferAlign-v0", "alignenv/TransferAlignFlex-v0",
                            "alignenv/TransferAlignStick-v0"}
    assert list(V1_ENV_IDS) == [V1] and set(ALL_ENV_IDS) == set(ENV_IDS) | {V1}
    spec = gym.spec(V1)
    assert spec.kwargs == {"link": "v1", "estimator": "v1", "flexure": "flexible",
                           "vibration": "fighter_pylon"}
    assert spec.vector_entry_point == "alignenv.envs.vector:TransferAlignVectorEnv"
    for env_id in ENV_IDS:
        assert "link" not in gym.spec(env_id).kwargs


def test_v1_scenario_is_the_realistic_default():
    from alignenv.sensors import FlexureConfig, LinkConfig, VibrationConfig, navigation, tactical

    env = _make().unwrapped
    sc = env.scenario
    assert sc.is_v1 and sc.link == LinkConfig.v1()
    assert sc.link.rate_hz == 50.0 and sc.link.latency_range_s == (0.003, 0.020)
    assert sc.link.time_tag == "receive"
    assert sc.flexure == FlexureConfig.flexible()
    assert sc.vibration == VibrationConfig.fighter_pylon()
    assert sc.aircraft.name == "f16"
    assert sc.master.imu == navigation() and sc.slave == tactical()
    assert isinstance(sc.nav_filter, nav_filter.NavFilterConfig)
    assert "velocity" in sc.nav_filter.measurements and "attitude" in sc.nav_filter.measurements
    assert sc.nav_filter.imu_rate_hz == sc.imu_rate_hz


def test_v0_info_is_unchanged_and_v1_adds_the_latency():
    env0 = _quiet_make("alignenv/TransferAlign-v0", **SHORT)
    _, info0 = env0.reset(seed=0)
    env1 = _make()
    _, info1 = env1.reset(seed=0)
    assert not set(V1_KEYS) & set(info0)
    assert set(info1) == set(info0) | set(V1_KEYS)
    assert 0.003 <= info1["latency"] <= 0.020
    assert math.isfinite(info1["latency_estimate"])


@pytest.mark.parametrize("kw, field", [
    ({"estimator": "v0"}, "estimator"),
    ({"estimator": "honest"}, "estimator"),
    ({"link": "ideal"}, "estimator"),
    ({"link": "fast"}, "link"),
    ({"vibration": "loud"}, "vibration"),
    ({"nav_filter_config": "v1"}, "nav_filter_config"),
])
def test_bad_v1_kwargs_are_one_line_errors(kw, field):
    with pytest.raises(ConfigError) as e:
        TransferAlignEnv(**{**V1_ENV_IDS[V1], **SHORT, **kw})
    msg = str(e.value)
    assert msg.startswith(f"{field}=") and "\n" not in msg, msg


def test_v0_refuses_a_v1_link_or_nav_filter():
    with pytest.raises(ConfigError, match="^estimator="):
        TransferAlignEnv(link="v1", **SHORT)
    with pytest.raises(ConfigError, match="^nav_filter_config="):
        TransferAlignEnv(nav_filter_config=nav_filter.NavFilterConfig.v1(), **SHORT)


# ---------------------------------------------------------------- checkers
# (gymnasium's and SB3's checkers run on v1 in tests/envs/test_envs.py, every id)


# ---------------------------------------------------------------- vector env
def test_vector_entry_point_matches_the_single_env():
    venv = gym.make_vec(V1, num_envs=2, vectorization_mode="vector_entry_point", **SHORT)
    obs, info = venv.reset(seed=5)
    assert obs.shape == (2, 16) and info["_latency"].all()
    env = _make()
    o1, i1 = env.reset(seed=6)  # slot 1 of seed 5 is seed 6
    np.testing.assert_array_equal(obs[1], o1)
    assert info["latency"][1] == i1["latency"]
    rng = np.random.default_rng(0)
    for _ in range(3):
        a = rng.uniform(-1, 1, size=(2, 3)).astype(np.float32)
        obs, r, te, tr, info = venv.step(a)
        o1, r1, *_, i1 = env.step(a[1])
        np.testing.assert_array_equal(obs[1], o1)
        assert r[1] == r1 and info["misalignment"][1] == i1["misalignment"]
        assert info["latency_estimate"][1] == i1["latency_estimate"]
    venv.close()


# ---------------------------------------------------------------- determinism
def _episode(env, seed, n_steps, actions_seed=0):
    rng = np.random.default_rng(actions_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info["misalignment"], info["misalignment_sigma"], info["latency"])]
    for _ in range(n_steps):
        obs, r, te, tr, info = env.step(rng.uniform(-1, 1, size=3).astype(np.float32))
        out.append((obs, r, info["misalignment"], info["misalignment_sigma"],
                    info["latency_estimate"]))
        if te or tr:
            break
    return out


def test_same_seed_same_episode():
    a = _episode(_make(duration=4.0), 3, 20)
    b = _episode(_make(duration=4.0), 3, 20)
    c = _episode(_make(duration=4.0), 4, 20)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    assert a[-1][2] != c[-1][2]


def _random_episodes(n_episodes, num_envs, duration):
    """Random-action episodes on the vector env; every observation, reward and info float
    finite; returns the final case-frame errors and the termination reasons."""
    venv = gym.make_vec(V1, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        duration=duration)
    rng = np.random.default_rng(1)
    obs, info = venv.reset(seed=1000)
    finals, reasons, done = [], [], 0
    while done < n_episodes:
        obs, r, te, tr, info = venv.step(rng.uniform(-1, 1, size=(num_envs, 3)))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))
        for key in ("misalignment", "misalignment_sigma", "misalignment_instrument",
                    "misalignment_sigma_instrument", "lipton_reference", "latency_estimate"):
            assert np.all(np.isfinite(info[key])), key
        ended = te | tr
        for i in np.flatnonzero(ended):
            finals.append(float(info["misalignment"][i]))
            if te[i]:
                reasons.append(info["termination_reason"][i])
        done += int(ended.sum())
    venv.close()
    return np.array(finals), reasons


def test_a_few_random_episodes_without_nan():
    finals, reasons = _random_episodes(4, 2, 6.0)
    assert finals.size >= 4 and np.all(np.isfinite(finals))
    assert not [r for r in reasons if str(r).startswith("filter_")], reasons


@pytest.mark.slow
def test_200_random_episodes_without_nan():
    finals, reasons = _random_episodes(200, 8, 60.0)
    print(f"\n{finals.size} random-action v1 episodes: final case error median "
          f"{1e3 * np.median(finals):.3f} mrad, RMS {1e3 * np.sqrt(np.mean(finals**2)):.3f} "
          f"mrad, max {1e3 * finals.max():.3f} mrad; terminated: "
          f"{ {r: reasons.count(r) for r in set(reasons)} }")
    assert finals.size >= 200 and np.all(np.isfinite(finals))
    assert not [r for r in reasons if str(r).startswith("filter_")], reasons


def test_error_frames_on_v1():
    env = _make(error_frame="instrument")
    _, info = env.reset(seed=2)
    assert info["misalignment"] == info["misalignment_instrument"]
    env.step(np.zeros(3, dtype=np.float32))
    _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["misalignment_sigma"] == info["misalignment_sigma_instrument"]
    np.testing.assert_allclose(np.sqrt(np.trace(info["misalignment_covariance"])),
                               info["misalignment_sigma"], rtol=1e-12)


def test_a_copy_mid_episode_continues_identically():
    import copy
    import pickle

    env = TransferAlignEnv(**{**V1_ENV_IDS[V1], "duration": 3.0})
    env.reset(seed=8)
    rng = np.random.default_rng(2)
    for _ in range(4):
        env.step(rng.uniform(-1, 1, size=3).astype(np.float32))
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    a = rng.uniform(-1, 1, size=(3, 3)).astype(np.float32)
    want = [env.step(x) for x in a]
    for twin in twins:
        got = [twin.step(x) for x in a]
        for (o1, r1, *_, i1), (o2, r2, *_, i2) in zip(want, got, strict=True):
            np.testing.assert_array_equal(o1, o2)
            assert r1 == r2 and i1["misalignment"] == i2["misalignment"]
            assert i1["latency_estimate"] == i2["latency_estimate"]


def test_sb3_vec_env_adapter_on_v1():
    pytest.importorskip("stable_baselines3")
    from alignenv.envs.sb3 import Sb3VecEnv

    venv = gym.make_vec(V1, num_envs=2, vectorization_mode="vector_entry_point", **SHORT)
    sb3 = Sb3VecEnv(venv)
    obs = sb3.reset()
    assert obs.shape == (2, 16)
    obs, r, done, infos = sb3.step(np.zeros((2, 3), dtype=np.float32))
    assert obs.shape == (2, 16) and len(infos) == 2 and "latency" in infos[0]
