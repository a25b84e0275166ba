"""The committed v1 model (models/v1, issue 17): its run record says how it was made, it
loads and is deterministic on TransferAlign-v1, and (slow) it beats the S-turn there on
held-out seeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "models" / "v1"
V1 = "alignenv/TransferAlign-v1"


def test_v1_model_record():
    meta = json.loads((MODEL / "run.json").read_text())
    assert meta["env_id"] == V1 and meta["normalize"] is True
    assert meta["env_kwargs"] == {"reward_mode": "final_error", "error_frame": "instrument"}
    assert meta["pretrain"]["baseline"] == "s_turn"
    s = meta["search"]
    assert s["selected_iteration"] == max(
        s["validation"], key=lambda v: v["validation"]["mean_return"])["iteration"]
    assert s["selected_validation"]["terminated"] == 0
    # it was better than the S-turn on the validation seeds it was selected on
    assert (s["selected_validation"]["rms_final_misalignment"]
            < s["baseline_validation"]["rms_final_misalignment"])


def test_v1_model_is_deterministic_through_the_evaluation_loader():
    import gymnasium as gym

    import alignenv  # noqa: F401
    from alignenv.evaluation.policies import build_policy, parse_policy

    env = gym.make(V1, duration=2.0, error_frame="instrument")
    a = build_policy(parse_policy(str(MODEL)), env)
    b = build_policy(parse_policy(str(MODEL)), env)
    obs, _ = env.reset(seed=100_000)
    for _ in range(10):
        act_a = a.predict(obs, deterministic=True)[0]
        assert np.array_equal(act_a, b.predict(obs, deterministic=True)[0])
        assert act_a.shape == (3,) and np.all(np.abs(act_a) <= 1.0)
        obs, *_ = env.step(act_a)


@pytest.mark.slow
def test_v1_model_beats_the_s_turn_on_held_out_seeds():
    """Issue 17's criterion on the README's evaluation seeds 100000-100099 (instrument
    frame): the mean of e_sturn^2 - e_model^2 above two of its standard errors (the README's
    run measured 2.6).  About 12 min."""
    from alignenv.evaluation.episodes import paired_differences
    from alignenv.evaluation.runner import run_policies

    data, _ = run_policies([str(MODEL), "baseline:s_turn"], V1,
                           env_kwargs={"error_frame": "instrument"}, episodes=100,
                           seed=100_000, progress=False, chunk_size=100)
    p = paired_differences(data)["s_turn"]
    assert p["n"] == 100
    assert p["d_ms"] > 2.0 * p["d_ms_se"]
