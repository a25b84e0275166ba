"""The committed v1 model (models/v1, issue 17): its run record says how it was made, it
beats the S-turn on TransferAlign-v1's held-out seeds (slow; its determinism is tested
with the default model's in test_default_model.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "models" / "v1"
V1 = "alignenv/TransferAlign-v1"


def test_v1_model_record():
    meta = json.loads((MODEL / "run.json").read_text())
    assert meta["env_id"] == V1 and meta["normalize"] is True
    # the reward study's choice: the flight's information bound (docs/agents.md)
    assert meta["env_kwargs"] == {"reward_mode": "final_bound", "error_frame": "instrument",
                                  "information_bound": True}
    assert meta["pretrain"]["baseline"] == "s_turn"
    s = meta["search"]
    assert s["selected_iteration"] == max(
        s["validation"], key=lambda v: v["validation"]["mean_return"])["iteration"]
    assert s["selected_validation"]["terminated"] == 0
    # better than the S-turn on the validation seeds it was selected on: its bound (the
    # return) and its true error
    for key in ("mean_return", "rms_final_misalignment"):
        sign = 1 if key == "mean_return" else -1
        assert sign * (s["selected_validation"][key] - s["baseline_validation"][key]) > 0, key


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
