"""The checks users run on the registered environments, and more."""

from __future__ import annotations

import copy
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import alignenv  # noqa: F401  (registers the ids)
from alignenv.envs import ALL_ENV_IDS, ENV_IDS, TransferAlignEnv

IDS = sorted(ENV_IDS)
#: The checkers run on every registered id (v1 too).
CHECKED_IDS = sorted(ALL_ENV_IDS)
SHORT = {"duration": 4.0}  # keeps the many-episode tests fast; the dynamics are the same

#: Warnings gymnasium's checker may raise that are expected here (none so far).
ALLOWED_WARNINGS: tuple[str, ...] = ()


@pytest.mark.parametrize("env_id", CHECKED_IDS)
def test_gymnasium_check_env_without_warnings(env_id):
    env = gym.make(env_id, **SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped)
    bad = [str(w.message) for w in caught
           if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]
    assert not bad, bad


@pytest.mark.parametrize("env_id", CHECKED_IDS)
def test_sb3_check_env(env_id):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, **SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_env_checker.check_env(env.unwrapped, warn=True)
    msgs = [str(w.message) for w in caught if "alignenv" in str(w.filename)
            or "check_env" in str(w.message).lower() or w.category is UserWarning]
    assert not msgs, msgs


def _rollout(env, seed, n=None, actions=None):
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), 0.0, info)]
    rng = np.random.default_rng(123)
    k = 0
    while True:
        a = actions[k] if actions is not None else rng.uniform(-1, 1, env.action_space.shape)
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.copy(), r, info))
        k += 1
        if term or trunc or (n is not None and k >= n):
            return out


def _same(a, b):
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        assert np.array_equal(oa, ob) and ra == rb
        assert ia.keys() == ib.keys()
        for key in ia:
            if isinstance(ia[key], np.ndarray):
                assert np.array_equal(ia[key], ib[key]), key
            else:
                assert ia[key] == ib[key], key


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode_different_seed_differs(env_id):
    a = _rollout(gym.make(env_id, duration=10.0).unwrapped, seed=3)
    b = _rollout(gym.make(env_id, duration=10.0).unwrapped, seed=3)
    _same(a, b)
    c = _rollout(gym.make(env_id, duration=10.0).unwrapped, seed=4)
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_same_seed_repeats_within_one_env_after_other_episodes():
    env = gym.make("alignenv/TransferAlign-v0", duration=6.0).unwrapped
    a = _rollout(env, seed=11)
    _rollout(env, seed=12)
    _same(a, _rollout(env, seed=11))


def test_heading_jitter_repeats_to_round_off():
    env = gym.make("alignenv/TransferAlign-v0", duration=6.0, heading_jitter=math.pi).unwrapped
    a = _rollout(env, seed=11)
    _rollout(env, seed=12)
    b = _rollout(env, seed=11)
    assert abs(a[0][2]["time"] - b[0][2]["time"]) == 0.0
    # JSBSim's initial-condition object keeps round-off of ~1e-10 of the previous
    # headings (docs/sim.md); the observations agree far below their resolution.
    for (oa, _, _), (ob, _, _) in zip(a, b, strict=True):
        np.testing.assert_allclose(oa, ob, rtol=0, atol=1e-6)
    twin = gym.make("alignenv/TransferAlign-v0", duration=6.0, heading_jitter=math.pi).unwrapped
    _same(_rollout(twin, seed=11), a)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_copy_mid_episode_continues_identically(how):
    env = gym.make("alignenv/TransferAlign-v0", duration=10.0).unwrapped
    _rollout(env, seed=1, n=5)  # an earlier episode, so the IC history is not trivial
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(7):
        env.step(rng.uniform(-1, 1, 3))
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    actions = rng.uniform(-1, 1, (20, 3))
    for a in actions:
        o1, r1, t1, u1, i1 = env.step(a)
        o2, r2, t2, u2, i2 = twin.step(a)
        assert np.array_equal(o1, o2) and r1 == r2 and (t1, u1) == (t2, u2)
        assert i1["misalignment"] == i2["misalignment"]


def test_reward_is_exactly_the_sum_of_its_terms():
    env = gym.make("alignenv/TransferAlign-v0", duration=20.0).unwrapped
    for _, r, info in _rollout(env, seed=5)[1:]:
        assert r == sum(info["reward_terms"].values())


@pytest.mark.parametrize("mode", ["sigma", "error", "log_sigma", "log_error"])
def test_alignment_term_telescopes(mode):
    env = gym.make("alignenv/TransferAlign-v0", duration=20.0, reward_mode=mode).unwrapped
    steps = _rollout(env, seed=6)
    total = sum(info["reward_terms"]["alignment"] for _, _, info in steps[1:])
    first, last = steps[0][2], steps[-1][2]
    if mode == "sigma":
        expected = 1.0 - last["misalignment_sigma"] / first["misalignment_sigma"]
    elif mode == "error":
        expected = 1.0 - last["misalignment"] / first["misalignment"]
    elif mode == "log_error":
        e0, e1 = first["misalignment"], last["misalignment"]
        expected = math.log(e0 / e1) / math.log(e0 / 1e-4)
    else:
        s0, s1 = first["misalignment_sigma"], last["misalignment_sigma"]
        expected = math.log(s0 / s1) / math.log(s0 / 1e-4)
    assert total == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_final_error_mode_scores_the_last_step_only():
    env = gym.make("alignenv/TransferAlign-v0", duration=4.0, reward_mode="final_error",
                   reward={"error_scale": 2e-4}).unwrapped
    steps = _rollout(env, seed=6)
    terms = [info["reward_terms"]["alignment"] for _, _, info in steps[1:]]
    assert all(t == 0.0 for t in terms[:-1]) and len(terms) == 20
    assert terms[-1] == pytest.approx(-(steps[-1][2]["misalignment"] / 2e-4) ** 2, rel=1e-12)
    with pytest.raises(ValueError, match="reward.error_scale"):
        gym.make("alignenv/TransferAlign-v0", reward={"error_scale": 0.0})


def test_info_keys_and_observation_never_true_misalignment():
    env = gym.make("alignenv/TransferAlign-v0", duration=4.0).unwrapped
    obs, info = env.reset(seed=0, options={"misalignment": [0.01, -0.02, 0.015]})
    for key in ("misalignment", "misalignment_axes", "misalignment_sigma", "lipton_reference",
                "total_misalignment", "reward_terms"):
        assert key in info
    assert info["misalignment"] == pytest.approx(math.sqrt(0.01**2 + 0.02**2 + 0.015**2),
                                                 rel=1e-9)
    obs2, _ = env.reset(seed=0, options={"misalignment": [-0.03, 0.01, 0.0]})
    # Different true misalignment, same everything else: the observation cannot tell.
    assert np.array_equal(obs, obs2)
    pickle.dumps(info)


def test_fixed_heading_option():
    env = gym.make("alignenv/TransferAlign-v0", duration=4.0).unwrapped
    env.reset(seed=0, options={"heading_rad": 1.0})
    assert env.run.truth.euler[0, 2] == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"bogus": 1})


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"aircraft": "no-such-plane"}, "aircraft"),
    ({"imu_rate_hz": 50.0}, "imu_rate_hz"),
    ({"filter_rate_hz": 7.0}, "rate_hz"),
    ({"agent_rate_hz": 3.0}, "agent_rate_hz"),
    ({"misalignment_sigma": -0.01}, "misalignment_sigma"),
    ({"lever_arm": (100.0, 0.0, 0.0)}, "lever_arm"),
    ({"duration": 0.05}, "duration"),
    ({"reward_mode": "fun"}, "reward.mode"),
    ({"slave": "no-such-preset"}, "slave"),
    ({"flexure": "wobbly"}, "flexure"),
])
def test_bad_configuration_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TransferAlignEnv(**kwargs)


def test_bad_actions():
    env = gym.make("alignenv/TransferAlign-v0", duration=4.0).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4))
    env.step(np.array([5.0, -5.0, 5.0]))  # clipped, documented


@pytest.mark.parametrize("env_id", IDS)
def test_many_random_episodes_are_clean(env_id):
    env = gym.make(env_id, duration=2.0).unwrapped
    rng = np.random.default_rng(0)
    for ep in range(200):
        obs, _ = env.reset(seed=ep)
        assert np.isfinite(obs).all()
        while True:
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
            assert np.isfinite(obs).all() and math.isfinite(r)
            assert env.observation_space.contains(obs)
            if term:
                assert isinstance(info.get("termination_reason"), str)
            if term or trunc:
                break


def test_forced_dive_terminates_cleanly_and_next_reset_is_normal():
    env = gym.make("alignenv/TransferAlign-v0", altitude=800.0, duration=60.0).unwrapped
    env.reset(seed=0)
    for _ in range(300):
        obs, r, term, trunc, info = env.step(np.array([0.0, -1.0, 1.0]))
        assert np.isfinite(obs).all() and math.isfinite(r)
        if term:
            break
    assert term and not trunc
    assert info["termination_reason"] in ("ground_contact", "altitude_deviation",
                                          "load_factor_envelope", "airspeed_envelope")
    assert info["reward_terms"]["termination"] < 0
    obs, info = env.reset(seed=1)
    obs, r, term, trunc, _ = env.step(np.zeros(3))
    assert not term and np.isfinite(obs).all()


def test_time_limit_is_truncation_not_termination():
    env = gym.make("alignenv/TransferAlign-v0", duration=2.0).unwrapped
    env.reset(seed=0)
    flags = [env.step(np.zeros(3))[2:4] for _ in range(10)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_standard_wrappers_and_vector_envs():
    env = gym.make("alignenv/TransferAlign-v0", duration=60.0, max_episode_steps=5)
    env = gym.wrappers.RecordEpisodeStatistics(gym.wrappers.FlattenObservation(env))
    env.reset(seed=0)
    for _ in range(5):
        *_, term, trunc, info = env.step(env.action_space.sample())
    assert trunc and "episode" in info
    venv = gym.make_vec("alignenv/TransferAlign-v0", num_envs=2, vectorization_mode="sync",
                        duration=2.0)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2, 16)
    venv.step(venv.action_space.sample())
    venv.close()


def test_sb3_subproc_vec_env():
    env_util = pytest.importorskip("stable_baselines3.common.env_util")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id" makes every worker process import alignenv (and so register the ids).
    venv = env_util.make_vec_env("alignenv:alignenv/TransferAlign-v0", n_envs=2, seed=0,
                                 vec_env_cls=SubprocVecEnv, env_kwargs={"duration": 2.0})
    obs = venv.reset()
    assert obs.shape == (2, 16)
    obs, r, done, info = venv.step(np.zeros((2, 3), dtype=np.float32))
    assert np.isfinite(r).all()
    venv.close()


def test_render_rgb_array_and_none():
    env = gym.make("alignenv/TransferAlign-v0", duration=4.0, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0
    plain = gym.make("alignenv/TransferAlign-v0", duration=4.0)
    plain.reset(seed=0)
    assert plain.render() is None


def test_registration_is_idempotent():
    from alignenv.envs import register_envs

    register_envs()
    register_envs()
    assert all(i in gym.registry for i in IDS)
