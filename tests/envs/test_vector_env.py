"""The native vector env (alignenv.envs.vector) and its SB3 adapter (alignenv.envs.sb3).

Gymnasium 1.x ships no checker for vector envs (``gymnasium.utils.env_checker`` and
``env_match`` take single envs) and neither does SB3 (``common.env_checker`` checks a
``gym.Env``).  So the contract is tested here: against the single env slot by slot
(seeds in shuffled slots, N = 1, 3, 8, every id), against gymnasium's own
``SyncVectorEnv`` of the single env (the info convention, masks, NEXT_STEP autoreset),
and the spaces, dtypes, partial resets, failures and determinism directly.

Tolerance: float64 values (rewards, info) ``rtol=1e-12, atol=1e-14``; float32
observations ``atol=1e-6`` (about one float32 ulp at the bound 10).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import alignenv  # noqa: F401  (registers the ids)
from alignenv.envs import ENV_IDS
from alignenv.envs.sb3 import unbatch_info
from alignenv.envs.transfer_align import ResetNeeded
from alignenv.envs.vector import TransferAlignVectorEnv
from alignenv.errors import ConfigError

IDS = sorted(ENV_IDS)
SHORT = {"duration": 2.0}  # 10 agent steps: episodes end (and autoreset) within a test
RTOL, ATOL, OBS_ATOL = 1e-12, 1e-14, 1e-6
SEEDS = [11, 3, 42, 7, 1234, 0, 99, 5]


def make_vec(env_id: str, n: int, **kw):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        **{**SHORT, **kw})


def _actions(seed: int, steps: int, shape: tuple[int, ...]) -> np.ndarray:
    """A seed's own action sequence (the same whatever slot it runs in), some beyond +-1."""
    return np.random.default_rng(1000 + seed).uniform(-1.2, 1.2, (steps, *shape))


def _close(a, b, what):
    if isinstance(a, dict):
        assert set(a) == set(b), what
        for k in a:
            _close(a[k], b[k], f"{what}.{k}")
    elif isinstance(a, str) or a is None:
        assert a == b, what
    else:
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL, err_msg=what)


def _single_episodes(env_id: str, seed: int, actions: np.ndarray, **kw):
    """The single env's outputs for *seed*: reset(seed), then the actions, and a plain
    reset() (NEXT_STEP: the vector env restarts the slot the step after the episode ended,
    ignoring that step's action) whenever an episode ends."""
    env = gym.make(env_id, **{**SHORT, **kw}).unwrapped
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    done = False
    for a in actions:
        if done:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
            done = False
            continue
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, info))
        done = te or tr
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_make_vec_returns_the_native_vector_env(env_id):
    env = make_vec(env_id, 2)
    assert isinstance(env.unwrapped, TransferAlignVectorEnv)
    assert env.num_envs == 2
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    single = gym.make(env_id, **SHORT)
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    assert env.observation_space == batch_space(single.observation_space, 2)
    assert env.action_space == batch_space(single.action_space, 2)
    env.close()


@pytest.mark.parametrize("n", [1, 3, 8])
@pytest.mark.parametrize("env_id", IDS)
def test_each_slot_is_the_single_env_of_its_seed(env_id, n):
    """Slot i seeded with s == the single env reset(seed=s), same actions, whatever N and
    slot -- through truncation and one NEXT_STEP autoreset (14 steps of 10-step episodes)."""
    seeds = list(np.random.default_rng(n).permutation(SEEDS)[:n])
    env = make_vec(env_id, n)
    steps = 14
    shape = env.single_action_space.shape
    acts = np.stack([_actions(s, steps, shape) for s in seeds], axis=1)  # (steps, N, k)
    got = [env.reset(seed=[int(s) for s in seeds])]
    for t in range(steps):
        got.append(env.step(acts[t].astype(np.float32)))
    for i, s in enumerate(seeds):
        want = _single_episodes(env_id, int(s), acts[:, i].astype(np.float32))
        for t, w in enumerate(want):
            g = got[t]
            obs, info = (g[0], g[1]) if t == 0 else (g[0], g[4])
            where = f"{env_id} N={n} slot {i} seed {s} step {t}"
            np.testing.assert_allclose(obs[i], w[0], rtol=0, atol=OBS_ATOL, err_msg=where)
            if t:
                np.testing.assert_allclose(g[1][i], w[1], rtol=RTOL, atol=ATOL, err_msg=where)
                assert (bool(g[2][i]), bool(g[3][i])) == (w[2], w[3]), where
            _close(unbatch_info(info, i), w[-1], where)
    env.close()


@pytest.mark.parametrize("mode", ["sigma", "log_sigma", "log_error", "final_error"])
def test_every_reward_mode_matches_the_single_env(mode):
    env_id, seeds, steps = "alignenv/TransferAlign-v0", [9, 2], 12
    env = make_vec(env_id, 2, reward_mode=mode)
    acts = np.stack([_actions(s, steps, (3,)) for s in seeds], axis=1).astype(np.float32)
    env.reset(seed=seeds)
    got = [env.step(acts[t]) for t in range(steps)]
    for i, s in enumerate(seeds):
        want = _single_episodes(env_id, s, acts[:, i], reward_mode=mode)[1:]
        for t in range(steps):
            np.testing.assert_allclose(got[t][1][i], want[t][1], rtol=RTOL, atol=ATOL)
            _close(unbatch_info(got[t][4], i), want[t][-1], f"{mode} slot {i} step {t}")
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_matches_gymnasiums_sync_vector_env(env_id):
    """Same outputs and the same info layout (keys, masks, shapes) as gymnasium's own
    SyncVectorEnv of the single env, autoreset included."""
    n, steps = 3, 13
    ours = make_vec(env_id, n)
    ref = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **SHORT)
    rng = np.random.default_rng(5)
    o1, i1 = ours.reset(seed=21)
    o2, i2 = ref.reset(seed=21)
    pairs = [((o1, i1), (o2, i2))]
    for _ in range(steps):
        a = rng.uniform(-1, 1, ours.action_space.shape).astype(np.float32)
        pairs.append((ours.step(a), ref.step(a)))
    for t, (g, w) in enumerate(pairs):
        assert len(g) == len(w)
        np.testing.assert_allclose(g[0], w[0], rtol=0, atol=OBS_ATOL, err_msg=f"step {t}")
        for x, y in zip(g[1:-1], w[1:-1], strict=True):
            assert np.asarray(x).dtype == np.asarray(y).dtype
            np.testing.assert_allclose(x, y, rtol=RTOL, atol=ATOL, err_msg=f"step {t}")
        gi, wi = g[-1], w[-1]
        _same_layout(gi, wi, f"step {t}")
    ours.close()
    ref.close()


def _same_layout(g, w, what):
    assert set(g) == set(w), (what, sorted(set(g) ^ set(w)))
    for k in w:
        if isinstance(w[k], dict):
            _same_layout(g[k], w[k], f"{what}.{k}")
            continue
        assert g[k].shape == w[k].shape and g[k].dtype == w[k].dtype, (what, k)
        if k.startswith("_") or w[k].dtype == object:
            assert (g[k] == w[k]).all(), (what, k)
        else:
            np.testing.assert_allclose(g[k], w[k], rtol=RTOL, atol=ATOL, err_msg=f"{what}.{k}")


def test_contract_spaces_dtypes_and_determinism():
    env = make_vec("alignenv/TransferAlign-v0", 4)
    with pytest.raises(ResetNeeded):
        env.step(env.action_space.sample())
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=8)
        out = [obs.copy()]
        assert obs.dtype == np.float32 and obs in env.observation_space
        assert all(info[f"_{k}"].all() for k in ("misalignment", "time", "reward_terms"))
        assert "termination_reason" not in info
        env.action_space.seed(3)
        for _ in range(12):
            obs, r, te, tr, info = env.step(env.action_space.sample())
            assert obs.dtype == np.float32 and obs in env.observation_space
            assert r.dtype == np.float64 and r.shape == (4,)
            assert te.dtype == np.bool_ and tr.dtype == np.bool_ and te.shape == (4,)
            assert np.isfinite(r).all()
            out += [obs.copy(), r.copy(), te.copy(), tr.copy(), info["misalignment"].copy()]
        runs.append(out)
    for x, y in zip(*runs, strict=True):
        assert np.array_equal(x, y)
    # the step after the truncation autoresets: reward 0, time 0, not done
    assert runs[0][2 + 5 * 10].tolist() == [0.0] * 4  # reward of step 11 (0-based 10)
    env.close()


def test_bad_arguments_name_the_field():
    with pytest.raises(ConfigError, match=r"^durration=3 is invalid .*did you mean 'duration'"):
        TransferAlignVectorEnv(2, durration=3)
    with pytest.raises(ConfigError, match=r"^num_envs=0 is invalid"):
        TransferAlignVectorEnv(0)
    with pytest.raises(ConfigError, match=r"^duration="):
        TransferAlignVectorEnv(2, duration=-1.0)
    with pytest.raises(ConfigError, match=r"^render_mode="):
        TransferAlignVectorEnv(2, render_mode="rgb_array")
    env = TransferAlignVectorEnv(2, **SHORT)
    with pytest.raises(ConfigError, match=r"^seed="):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ConfigError, match=r"^options.misalignment="):
        env.reset(seed=1, options={"misalignment": [1.0, 0, 0]})
    env.reset(seed=1)
    for bad in (np.zeros((3, 3)), np.full((2, 3), np.nan), [["a", "b", "c"]] * 2):
        with pytest.raises(ConfigError, match=r"^actions=.* shape \(2, 3\)"):
            env.step(bad)
    env.close()


def test_reset_mask_resets_only_those_slots():
    env = make_vec("alignenv/TransferAlign-v0", 3)
    ref = make_vec("alignenv/TransferAlign-v0", 3)
    env.reset(seed=[4, 5, 6])
    ref.reset(seed=[4, 5, 6])
    a = np.full((3, 3), 0.3, dtype=np.float32)
    for _ in range(3):
        env.step(a)
        ref.step(a)
    obs, info = env.reset(seed=[None, 77, None],
                          options={"reset_mask": np.array([False, True, False])})
    assert info["_misalignment"].tolist() == [False, True, False]
    assert info["time"][1] == 0.0
    fresh = make_vec("alignenv/TransferAlign-v0", 1)
    o77, _ = fresh.reset(seed=77)
    np.testing.assert_allclose(obs[1], o77[0], atol=OBS_ATOL)
    o_ref, *_ = ref.step(a)
    o_env, *_ = env.step(a)
    np.testing.assert_array_equal(o_env[[0, 2]], o_ref[[0, 2]])
    o_fresh, *_ = fresh.step(a[:1])
    np.testing.assert_allclose(o_env[1], o_fresh[0], atol=OBS_ATOL)
    for e in (env, ref, fresh):
        e.close()


def test_a_crash_in_one_slot_leaves_the_others_alone():
    """Stick mode at 150 m: slot 1 pushes the nose down and hits the ground; slots 0 and 2
    fly on unchanged, each equal to the single env of its seed; slot 1 equals the single
    env up to its crash, terminates at the same step with the same reason, and restarts
    the next step as the single env's next reset().  At the crash step the slot reports its
    last good step's values, as the single env does (compared too)."""
    kw = {"action_mode": "stick", "altitude": 150.0, "duration": 10.0}
    env_id = "alignenv/TransferAlignStick-v0"
    env = make_vec(env_id, 3, **kw)
    seeds = [1, 2, 3]
    env.reset(seed=seeds)
    steps = 16
    acts = np.zeros((steps, 3, 4), dtype=np.float32)
    acts[:, 1, 1] = 1.0  # full nose-down elevator in slot 1
    got = [env.step(acts[t]) for t in range(steps)]
    ended = [t for t in range(steps) if got[t][2][1]]
    assert ended, "slot 1 did not crash"
    t_end = ended[0]
    assert got[t_end][4]["termination_reason"][1] == "ground_contact"
    assert got[t_end][4]["_termination_reason"].tolist() == [False, True, False]
    assert not got[t_end + 1][2][1] and got[t_end + 1][4]["time"][1] == 0.0  # restarted
    for i, s in enumerate(seeds):
        want = _single_episodes(env_id, s, acts[:, i], **kw)[1:]
        for t in range(steps):
            w = want[t]
            assert bool(got[t][2][i]) == w[2]
            info = unbatch_info(got[t][4], i)
            if i == 1 and t == t_end:
                assert info["termination_reason"] == w[-1]["termination_reason"]
            np.testing.assert_allclose(got[t][0][i], w[0], atol=OBS_ATOL)
            np.testing.assert_allclose(got[t][1][i], w[1], rtol=RTOL, atol=ATOL)
            _close(info, w[-1], f"slot {i} step {t}")
    env.close()


# ------------------------------------------------------------------------ SB3
def test_sb3_adapter_terminal_observation_and_time_limit():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecMonitor

    from alignenv.envs.sb3 import Sb3VecEnv

    n = 3
    venv = Sb3VecEnv(make_vec("alignenv/TransferAlign-v0", n))
    assert venv.num_envs == n and venv.observation_space == venv.venv.single_observation_space
    venv.seed(40)
    obs = venv.reset()
    assert obs.shape == (n, 16) and venv.reset_infos[0]["time"] == 0.0
    single = gym.make("alignenv/TransferAlign-v0", **SHORT).unwrapped
    o1, _ = single.reset(seed=41)
    np.testing.assert_allclose(obs[1], o1, atol=OBS_ATOL)
    a = np.zeros((n, 3), dtype=np.float32)
    for t in range(10):
        obs, rew, dones, infos = venv.step(a)
        w = single.step(a[1])
        assert rew.dtype == np.float32 and dones.dtype == np.bool_ and len(infos) == n
        if t < 9:
            assert not dones.any() and "terminal_observation" not in infos[1]
            np.testing.assert_allclose(obs[1], w[0], atol=OBS_ATOL)
    assert dones.all()  # truncated at the duration
    assert infos[1]["TimeLimit.truncated"] is True
    np.testing.assert_allclose(infos[1]["terminal_observation"], w[0], atol=OBS_ATOL)
    o_next, _ = single.reset()
    np.testing.assert_allclose(obs[1], o_next, atol=OBS_ATOL)  # restarted in the same step
    assert venv.reset_infos[1]["time"] == 0.0
    obs, rew, dones, infos = venv.step(a)  # no step spent on the autoreset
    assert not dones.any() and infos[1]["time"] == pytest.approx(0.2)
    assert venv.get_attr("num_envs") == [n] * n
    assert venv.env_method("render") == [None] * n
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * n
    with pytest.raises(ValueError, match="set it for all slots"):
        venv.set_attr("max_steps", 5, indices=[0])
    mon = VecMonitor(venv)
    mon.reset()
    for _ in range(10):
        _, _, dones, infos = mon.step(a)
    assert all("episode" in infos[i] and infos[i]["episode"]["l"] == 10 for i in range(n))
    mon.close()


def test_sb3_ppo_trains_a_few_hundred_steps():
    sb3 = pytest.importorskip("stable_baselines3")
    from alignenv.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("alignenv/TransferAlign-v0", 4, seed=0, **SHORT)
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0,
                    device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4, 3)
    venv.close()
