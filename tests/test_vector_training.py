"""Training, search and evaluation on the vector env (issue 14, Deliver 2): a seed's
episode flown as one slot of a batch equals the same seed flown alone on the single env."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.search import Actor, Evaluator, _rollout, batch_actor  # noqa: E402

import alignenv  # noqa: E402, F401 - registers the ids
from alignenv.baselines import make_baseline  # noqa: E402
from alignenv.evaluation.episodes import (  # noqa: E402
    fly_batch,
    make_vector_env,
    run_episode,
    run_episodes,
)

ENV_ID = "alignenv/TransferAlign-v0"
#: short episodes; pull_up_push_over leaves the altitude band at step 12 of 20, the
#: S-turn flies to the time limit: slots of one batch end at different steps
KW = {"duration": 4.0, "reward_mode": "final_error", "max_altitude_deviation": 5.0}
RTOL = 1e-12


def _actor() -> tuple[Actor, list[np.ndarray]]:
    rng = np.random.default_rng(3)
    shapes = [((8, 16), (8,)), ((3, 8), (3,))]
    actor = Actor(shapes, rng.normal(0.0, 1.0, 16), rng.uniform(0.5, 2.0, 16), 10.0, 1e-8,
                  -np.ones(3), np.ones(3))
    return actor, [0.5 * rng.standard_normal(actor.size) for _ in range(2)]


def test_actor_batch_is_the_mlp_of_each_slot():
    """Actor.batch: one product per layer over the slots' weight stacks equals the MLP of
    each slot's own parameters (the oracle: W @ x per slot)."""
    actor, thetas = _actor()
    obs = np.random.default_rng(0).normal(0.0, 1.0, (2, 16))
    got = actor.batch(np.stack(thetas), obs)
    for theta, o, a in zip(thetas, obs, got, strict=True):
        x = np.clip((o - actor.obs_mean) / np.sqrt(actor.obs_var + actor.epsilon), -10, 10)
        (w1, b1), (w2, b2) = actor.layers(theta)
        assert np.allclose(a, np.clip(w2 @ np.tanh(w1 @ x + b1) + b2, -1, 1), rtol=RTOL,
                           atol=1e-15)
        assert np.array_equal(actor(theta, o), actor.batch(theta[None], o[None])[0])


def _candidates(thetas: list[np.ndarray]) -> list:
    # shuffled seeds; two parameter candidates, two baselines ending at different steps
    return [(thetas[0], [60003, 60000], None), (thetas[1], [60000], None),
            (None, [60001], "pull_up_push_over"), (None, [60003, 60001], "s_turn")]


def _reference(actor: Actor, candidates: list) -> list:
    env = gym.make(ENV_ID, **KW)
    try:
        return [[_rollout(env, actor, th, s, base) for s in seeds]
                for th, seeds, base in candidates]
    finally:
        env.close()


def _close(got: list, ref: list) -> None:
    assert [len(c) for c in got] == [len(c) for c in ref]
    for cg, cr in zip(got, ref, strict=True):
        for (r, e, t), (r0, e0, t0) in zip(cg, cr, strict=True):
            assert np.isclose(r, r0, rtol=RTOL, atol=0) and np.isclose(e, e0, rtol=RTOL, atol=0)
            assert t == t0


def test_search_batch_equals_the_single_env_rollouts():
    """All candidates and seeds of a run in one batch (serial) and split over two
    sub-batches: each (candidate, seed) equals _rollout on the single env."""
    actor, thetas = _actor()
    cands = _candidates(thetas)
    ref = _reference(actor, cands)
    assert ref[2][0][2] and not ref[3][0][2]  # one baseline terminates, the other does not
    for workers in (1, 2):
        ev = Evaluator(ENV_ID, KW, actor, workers=workers, backend_name="serial")
        try:
            if workers == 2:  # two sub-batches in this process
                ev.workers = 2
            _close(ev.run(cands), ref)
        finally:
            ev.close()


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_fly_batch_in_both_autoreset_modes(mode):
    """The episode ends are read from the step that ended them in either autoreset mode."""
    from gymnasium.vector import AutoresetMode

    actor, thetas = _actor()
    cands = _candidates(thetas)
    slots = [(k, s) for k, (_, seeds, _) in enumerate(cands) for s in seeds]
    venv = gym.make_vec(ENV_ID, num_envs=len(slots), vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode(mode)}, **KW)
    try:
        act = batch_actor(venv, actor, [(th, b) for th, _, b in cands], [k for k, _ in slots])
        eps = fly_batch(venv, act, [s for _, s in slots])
    finally:
        venv.close()
    got: list[list] = [[] for _ in cands]
    for (k, _), e in zip(slots, eps, strict=True):
        got[k].append((e.episode_return, e.final_info["misalignment"], e.terminated))
    _close(got, _reference(actor, cands))
    assert len({e.steps for e in eps}) > 1 and any(e.terminated for e in eps)
    for e in eps:  # the ended slot's own info, not its autoreset episode's
        assert e.final_info.get("termination_reason") == (
            "altitude_deviation" if e.terminated else None)
        assert e.final_info["time"] == pytest.approx(0.2 * e.steps)


def _same_result(a, b, rtol: float = RTOL) -> None:
    da, db = a.to_dict(), b.to_dict()
    assert da.keys() == db.keys()
    for k in da:
        if isinstance(da[k], float):
            assert np.isclose(da[k], db[k], rtol=rtol, atol=0), k
        else:
            assert da[k] == db[k], k
    assert a.series.keys() == b.series.keys()
    for k in a.series:
        assert np.allclose(a.series[k], b.series[k], rtol=rtol, atol=0), k


def test_evaluation_batch_equals_run_episode():
    """run_episodes (a chunk of seeds as one batch) gives every seed run_episode's result:
    a scripted baseline (slots ending early) to 1e-12, and an SB3 model.  torch's float32
    forward pass of a batch differs from that of one row by ~1e-9 in the action (a
    different matmul kernel), which the flight carries to ~1e-6 relative in the results of
    this untrained policy: rtol 1e-4 there, exact steps and termination."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from alignenv.evaluation.policies import SB3Policy

    env = gym.make(ENV_ID, **KW)
    seeds = [100002, 100000, 100001]
    model = PPO("MlpPolicy", DummyVecEnv([lambda: gym.make(ENV_ID, **KW)]), seed=0,
                device="cpu", n_steps=16, batch_size=16)
    try:
        for policy, rtol in ((make_baseline("pull_up_push_over", env=env), RTOL),
                             (SB3Policy(model), 1e-4)):
            ref = [run_episode(env, policy, s) for s in seeds]
            venv = make_vector_env(ENV_ID, len(seeds), KW)
            try:
                got = run_episodes(venv, policy, seeds)
            finally:
                venv.close()
            assert [g.seed for g in got] == seeds
            for a, b in zip(ref, got, strict=True):
                _same_result(a, b, rtol=rtol)
    finally:
        env.close()


def test_training_slots_are_seeded_seed_plus_i():
    """The training VecEnv: slot i starts as the single env seeded seed + i, and PPO
    learns on it (a few steps)."""
    from agents.train import training_vec_env
    from stable_baselines3 import PPO

    venv = training_vec_env(ENV_ID, 3, KW, seed=7)
    try:
        obs = venv.reset()
        env = gym.make(ENV_ID, **KW)
        for i in range(3):
            assert np.array_equal(obs[i], env.reset(seed=7 + i)[0])
        env.close()
        model = PPO("MlpPolicy", venv, seed=0, device="cpu", n_steps=8, batch_size=24)
        model.learn(24)
        assert model.num_timesteps >= 24
    finally:
        venv.close()


def test_training_env_split_over_workers_is_the_same_env():
    """training_vec_env(workers=2) (the slots over two processes, here with the paired
    reward's per-slot wrappers, which must reach the workers) flies what workers=1 flies:
    the same observations, rewards and dones for the same actions."""
    from agents.train import paired_wrapper, training_vec_env

    wrappers = [paired_wrapper({"baseline": "s_turn", "params": {}})]
    runs = []
    for workers in (1, 2):
        venv = training_vec_env(ENV_ID, 3, KW, seed=7, wrappers=wrappers, workers=workers)
        try:
            rng = np.random.default_rng(0)
            out = [venv.reset()]
            for _ in range(22):
                venv.step_async(rng.uniform(-1, 1, (3, 3)).astype(np.float32))
                obs, rewards, dones, _ = venv.step_wait()
                out += [obs, rewards, dones]
            runs.append(out)
        finally:
            venv.close()
    assert any(d.any() for d in runs[0][3::3])
    for a, b in zip(*runs, strict=True):
        assert np.allclose(a, b, rtol=1e-6, atol=1e-7)


def test_demonstrations_are_the_per_episode_flights():
    """pretrain.collect (all episodes one batch, the paired reward's shadow in it too)
    equals the episodes flown one after the other through PairedBaselineReward."""
    from agents.pretrain import PretrainConfig, collect

    from alignenv.envs.wrappers import PairedBaselineReward

    kw = {"duration": 4.0, "reward_mode": "final_error"}  # no early ends
    cfg = PretrainConfig(baseline="s_turn", episodes=2, noise=0.3, seed=70000)
    paired = {"baseline": "s_turn", "params": {}}
    got = collect(ENV_ID, kw, cfg, gamma=0.9, progress=False, paired=paired)
    env = PairedBaselineReward(gym.make(ENV_ID, **kw), **paired)
    policy = make_baseline("s_turn", env=env)
    rng = np.random.default_rng(cfg.seed)
    obs_l, returns = [], []
    for k in range(cfg.episodes):
        obs, _ = env.reset(seed=cfg.seed + k)
        rewards, done = [], False
        while not done:
            a = policy.predict(obs)[0]
            obs_l.append(obs)
            noisy = np.clip(a + cfg.noise * rng.standard_normal(a.shape), -1, 1)
            obs, r, term, trunc, _ = env.step(noisy.astype(np.float32))
            rewards.append(r)
            done = term or trunc
        returns.append(sum(rewards))
    env.close()
    assert np.array_equal(got.obs, np.stack(obs_l))
    assert np.allclose(got.episode_returns, returns, rtol=RTOL, atol=1e-15)
