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
         "--set", "eval_freq=128", "--set", "eval_episodes=1", *extra],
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
