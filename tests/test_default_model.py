"""The committed default model (models/default): it loads, it is deterministic, its run
record says how it was made, and it beats the S-turn on held-out seeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "models" / "default"


def test_default_model_record():
    meta = json.loads((MODEL / "run.json").read_text())
    assert meta["env_id"] == "alignenv/TransferAlign-v0" and meta["normalize"] is True
    assert meta["pretrain"]["baseline"] == "s_turn"
    s = meta["search"]
    assert s["selected_iteration"] == max(
        s["validation"], key=lambda v: v["validation"]["mean_return"])["iteration"]
    # the selected policy stayed inside the envelope on every validation episode
    assert s["selected_validation"]["terminated"] == 0
    # produced within the "about 30 minutes" on this 2-core machine
    assert meta["pretrain"]["wall_time_s"] + meta["wall_time_s"] < 1800


@pytest.mark.parametrize("model, env_id, kwargs", [
    (MODEL, "alignenv/TransferAlign-v0", {}),
    (ROOT / "models" / "v1", "alignenv/TransferAlign-v1", {"error_frame": "instrument"})],
    ids=["default", "v1"])
def test_committed_models_are_deterministic_through_the_evaluation_loader(model, env_id, kwargs):
    import gymnasium as gym

    import alignenv  # noqa: F401
    from alignenv.evaluation.policies import build_policy, parse_policy

    env = gym.make(env_id, duration=2.0, **kwargs)
    a = build_policy(parse_policy(str(model)), env)
    b = build_policy(parse_policy(str(model)), env)
    obs, _ = env.reset(seed=100_000)
    for _ in range(10):
        act_a = a.predict(obs, deterministic=True)[0]
        assert np.array_equal(act_a, b.predict(obs, deterministic=True)[0])
        assert act_a.shape == (3,) and np.all(np.abs(act_a) <= 1.0)
        obs, *_ = env.step(act_a)


def test_default_model_beats_the_s_turn_on_held_out_seeds():
    """Paired over evaluation seeds 100000-100031 (common random numbers): the mean of
    e_sturn^2 - e_model^2 is above two of its standard errors (one-sided 2.3 % level
    for a normal mean; the README's 100-seed run measured 7.5 standard errors)."""
    from alignenv.evaluation.episodes import paired_differences
    from alignenv.evaluation.runner import run_policies

    data, _ = run_policies([str(MODEL), "baseline:s_turn"], env_kwargs={}, episodes=32,
                           seed=100_000, progress=False)
    p = paired_differences(data)["s_turn"]
    assert p["n"] == 32
    assert p["d_ms"] > 2.0 * p["d_ms_se"]
