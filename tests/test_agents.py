"""Training entry point: smoke run through the real CLI, reload, errors, no overwrite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
TRAIN = ROOT / "agents" / "train.py"
pytest.importorskip("stable_baselines3")


def _train(tmp: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(TRAIN), "--n-timesteps", "256", "--n-envs", "1", "--out", str(tmp),
         "--name", "smoke", "--no-progress", "--set", "hyperparams.n_steps=128",
         "--set", "hyperparams.batch_size=64", "--set", "env_kwargs.duration=4.0",
         "--set", "eval_freq=128", "--set", "eval_episodes=1",
         "--set", "pretrain.baseline=s_turn", "--set", "pretrain.episodes=2",
         "--set", "pretrain.epochs=2", "--set", "paired_baseline=s_turn",
         "--set", "search.iterations=0", *extra],
        capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("runs")
    res = _train(tmp)
    assert res.returncode == 0, res.stderr[-2000:]
    return tmp / "smoke"


def test_run_directory_contents(smoke_run):
    for name in ("model.zip", "vecnormalize.pkl", "config.yaml", "command.txt",
                 "versions.json", "run.json"):
        assert (smoke_run / name).is_file(), name
    meta = json.loads((smoke_run / "run.json").read_text())
    assert meta["algo"] == "PPO" and meta["env_id"] == "alignenv/TransferAlign-v0"
    assert meta["train_seeds"] == [0, 0] and meta["timesteps"] >= 256
    assert "agents/train.py" in (smoke_run / "command.txt").read_text()
    assert any((smoke_run / "tb").rglob("events.out.tfevents*"))
    assert meta["paired_baseline"] == {"baseline": "s_turn", "params": {}}
    pre = meta["pretrain"]
    assert pre["baseline"] == "s_turn" and pre["seeds"] == [70000, 70001]
    assert pre["samples"] == 2 * 20  # two 4 s episodes at 5 Hz
    assert np.isfinite(pre["action_mse"]) and np.isfinite(pre["value_mse"])


def test_saved_model_reloads_with_identical_actions(smoke_run):
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import alignenv  # noqa: F401

    a = PPO.load(str(smoke_run / "model.zip"), device="cpu")
    b = PPO.load(str(smoke_run / "model.zip"), device="cpu")
    norm = VecNormalize.load(str(smoke_run / "vecnormalize.pkl"),
                             DummyVecEnv([lambda: gym.make("alignenv/TransferAlign-v0",
                                                           duration=4.0)]))
    norm.training = False
    env = gym.make("alignenv/TransferAlign-v0", duration=4.0)
    obs, _ = env.reset(seed=100_000)
    for _ in range(5):
        o = norm.normalize_obs(obs[None])
        act_a, _ = a.predict(o, deterministic=True)
        act_b, _ = b.predict(o, deterministic=True)
        assert np.array_equal(act_a, act_b)
        obs, *_ = env.step(act_a[0])


def test_run_directory_is_never_overwritten(smoke_run):
    res = _train(smoke_run.parent)
    assert res.returncode != 0 and "already exists" in res.stderr


def test_missing_and_corrupt_config_give_clear_errors(tmp_path):
    res = _train(tmp_path, "--config", str(tmp_path / "nope.yaml"))
    assert res.returncode != 0 and "config file not found" in res.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("alignenv/TransferAlign-v0: [unclosed\n")
    res = _train(tmp_path, "--config", str(bad))
    assert res.returncode != 0 and "invalid YAML" in res.stderr
    res = _train(tmp_path, "--set", "algo=DQN")
    assert res.returncode != 0 and "algo" in res.stderr


def test_resume_from_missing_checkpoint_is_clear(tmp_path):
    res = _train(tmp_path, "--resume", str(tmp_path / "missing.zip"))
    assert res.returncode != 0 and "not found" in res.stderr


def test_zero_timesteps_needs_another_stage(tmp_path):
    res = _train(tmp_path, "--n-timesteps", "0", "--set", "pretrain=null", "--set", "search=null")
    assert res.returncode != 0 and "n_timesteps=0 trains nothing" in res.stderr
    res = _train(tmp_path, "--set", "algo=SAC", "--set", "search.iterations=3")
    assert res.returncode != 0 and "allowed: algo PPO with policy MlpPolicy" in res.stderr
    res = _train(tmp_path, "--set", "search.sigma=2")
    assert res.returncode != 0 and "search.sigma=2.0; allowed: float in (0, 1]" in res.stderr


def test_bad_paired_baseline_is_refused(tmp_path):
    res = _train(tmp_path, "--set", "paired_baseline=loop")
    assert res.returncode != 0 and "paired_baseline.baseline='loop'" in res.stderr


def test_pretrain_config_errors_name_the_field():
    from agents.pretrain import PretrainConfig

    with pytest.raises(ValueError, match="pretrain.baseline"):
        PretrainConfig.from_dict({"baseline": "loop"})
    with pytest.raises(ValueError, match=r"pretrain.noise=-0.1; allowed: float in \[0, 2\]"):
        PretrainConfig.from_dict({"baseline": "s_turn", "noise": -0.1})
    with pytest.raises(ValueError, match="unknown key"):
        PretrainConfig.from_dict({"baseline": "s_turn", "epoch": 3})
    assert PretrainConfig.from_dict({"baseline": "s_turn", "noise": 0}).noise == 0.0


def test_behaviour_cloning_imitates_the_baseline():
    """After fitting, the policy's mean action is close to the S-turn's on its states."""
    import torch
    from agents.pretrain import PretrainConfig, collect, fit
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    kw = {"duration": 12.0}
    venv = VecNormalize(make_vec_env("alignenv/TransferAlign-v0", n_envs=1, seed=0,
                                     env_kwargs=kw), norm_obs=True, norm_reward=False)
    model = PPO("MlpPolicy", venv, seed=0, device="cpu")
    cfg = PretrainConfig.from_dict({"baseline": "s_turn", "episodes": 2, "epochs": 60,
                                    "batch_size": 32, "noise": 0.2,
                                    "params": {"period": 8.0}})
    demos = collect("alignenv/TransferAlign-v0", kw, cfg, gamma=0.99, progress=False)
    assert demos.obs.shape == (120, 16) and demos.actions.shape == (120, 3)
    label_var = float(np.mean((demos.actions - demos.actions.mean(0)) ** 2))
    o = torch.as_tensor(venv.normalize_obs(demos.obs), dtype=torch.float32)
    with torch.no_grad():
        before = float(torch.mean((model.policy.get_distribution(o).distribution.mean
                                   - torch.as_tensor(demos.actions)) ** 2))
    stats = fit(model, venv, demos, cfg, progress=False)
    assert label_var > 0.05  # the S-turn reverses its bank within the episodes
    assert stats["action_mse"] < 0.1 * label_var < before


# -- direct policy search (agents/search.py) ------------------------------------------------

def test_search_config_errors_name_the_field():
    from agents.search import SearchConfig

    with pytest.raises(ValueError, match=r"search.sigma=0.0; allowed: float in \(0, 1\]"):
        SearchConfig.from_dict({"sigma": 0.0})
    with pytest.raises(ValueError, match="unknown key"):
        SearchConfig.from_dict({"iteration": 3})
    with pytest.raises(ValueError, match=r"search.top=9; allowed: <= search.directions"):
        SearchConfig.from_dict({"directions": 8, "top": 9})
    with pytest.raises(ValueError, match="overlap the validation seeds"):
        SearchConfig.from_dict({"seed": 79_990, "episodes": 4, "iterations": 10})
    with pytest.raises(ValueError, match="evaluation seeds"):
        SearchConfig.from_dict({"validation_seed": 99_990})
    assert SearchConfig.from_dict({"step": 1}).step == 1.0


def test_ars_step_climbs_a_quadratic_with_common_random_numbers():
    """Augmented random search on -|theta - t|^2 plus noise shared by each +- pair (the
    common random numbers of the search): 200 updates bring theta from 0 to within 10 %
    of the target's distance, and the noise of the pair cancels."""
    from agents.search import ars_step

    rng = np.random.default_rng(3)
    target = rng.standard_normal(20)
    theta = np.zeros(20)
    sigma = 0.05
    for _ in range(200):
        deltas = rng.standard_normal((8, 20))
        common = rng.standard_normal() * 5.0  # large, but the same for every candidate
        r_plus = -np.sum((theta + sigma * deltas - target) ** 2, axis=1) + common
        r_minus = -np.sum((theta - sigma * deltas - target) ** 2, axis=1) + common
        theta, _ = ars_step(theta, deltas, r_plus, r_minus, step=0.02, top=8)
    assert np.linalg.norm(theta - target) < 0.1 * np.linalg.norm(target)
    same = ars_step(theta, deltas, np.ones(8), np.ones(8), step=0.02, top=4)
    assert same[1] == 0.0 and np.array_equal(same[0], theta)


def test_numpy_actor_matches_the_saved_sb3_policy(tmp_path):
    """The search evaluates the actor in numpy; the saved SB3 model must be the same
    function: actions agree to float32 precision, and parameters round-trip."""
    import gymnasium as gym
    from agents.search import actor_of, load_into
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    import alignenv  # noqa: F401

    venv = VecNormalize(make_vec_env("alignenv/TransferAlign-v0", n_envs=1, seed=0,
                                     env_kwargs={"duration": 4.0}), norm_obs=True,
                        norm_reward=False)
    model = PPO("MlpPolicy", venv, seed=0, device="cpu")
    env = gym.make("alignenv/TransferAlign-v0", duration=4.0)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=5)
    rows = [obs]
    for _ in range(15):
        obs, *_ = env.step(env.action_space.sample())
        rows.append(obs)
    venv.obs_rms.update(np.array(rows, dtype=np.float64))
    actor, theta = actor_of(model, venv)
    assert theta.size == actor.size == 16 * 64 + 64 + 64 * 64 + 64 + 64 * 3 + 3
    theta = theta + 0.3 * np.random.default_rng(0).standard_normal(theta.size)
    load_into(model, actor, theta)
    assert np.allclose(actor_of(model, venv)[1], theta, rtol=0, atol=1e-6)
    venv.training = False
    for o in rows:
        sb3, _ = model.predict(venv.normalize_obs(o[None]), deterministic=True)
        assert np.allclose(sb3[0], actor(theta, o), rtol=0, atol=1e-5)
    # not vacuous: clipped outputs agree trivially, but 65 % of these are inside the bounds
    outputs = np.array([actor(theta, o) for o in rows])
    assert np.mean(np.abs(outputs) < 1.0) > 0.5
    from agents.search import searched_slice

    head = searched_slice(actor, "head")
    assert (head.start, head.stop) == (actor.size - 64 * 3 - 3, actor.size)
    w, b = actor.layers(theta)[-1]
    assert np.array_equal(theta[head], np.concatenate([w.ravel(), b]))
    assert searched_slice(actor, "actor") == slice(0, actor.size)


def test_training_with_search_records_its_selection(tmp_path):
    res = subprocess.run(
        [sys.executable, str(TRAIN), "--n-timesteps", "0", "--n-envs", "1", "--out",
         str(tmp_path), "--name", "search", "--no-progress", "--set", "env_kwargs.duration=3.0",
         "--set", "pretrain.episodes=1", "--set", "pretrain.epochs=2",
         "--set", "search.iterations=2", "--set", "search.directions=2",
         "--set", "search.top=1", "--set", "search.episodes=1", "--set", "search.workers=1",
         "--set", "search.validate_every=1", "--set", "search.validation_episodes=2"],
        capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    run = tmp_path / "search"
    meta = json.loads((run / "run.json").read_text())
    s = meta["search"]
    assert meta["timesteps"] == 0 and s["parameters"] == 5443
    assert meta["seed_ranges"] == {"training": [0, 0], "eval_callback": [50000, 50000],
                                   "pretrain": [70000, 70000], "search": [60000, 60001],
                                   "validation": [80000, 80001]}
    assert [v["iteration"] for v in s["validation"]] == [0, 1, 2]
    best = max(s["validation"], key=lambda v: v["validation"]["mean_return"])
    assert s["selected_iteration"] == best["iteration"]
    assert s["baseline_validation"]["rms_final_misalignment"] > 0
    lines = (run / "search.jsonl").read_text().splitlines()
    assert sum('"train_mean_return"' in line for line in lines) == 2
    assert (run / "model.zip").is_file() and not (run / "model_before_search.zip").exists()
    assert any((run / "tb" / "search").glob("events.out.tfevents*"))
    assert (run / "search.png").stat().st_size > 0
