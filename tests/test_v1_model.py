"""The committed v1 models (issue 17): models/v1 and its second training seed
models/v1_seed1. Their run records say how they were made and that the two runs share no
seed. models/v1 beats the S-turn on held-out seeds of TransferAlign-v1 (slow).
models/v1's determinism is tested with the default model's in test_default_model.py."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "models" / "v1"
SEED1 = ROOT / "models" / "v1_seed1"
V1 = "alignenv/TransferAlign-v1"


@pytest.mark.parametrize("model", [MODEL, SEED1], ids=["v1", "v1_seed1"])
def test_v1_model_record(model):
    meta = json.loads((model / "run.json").read_text())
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


def test_the_second_training_seed_shares_no_seed_with_the_first():
    """models/v1_seed1 is the same configuration with other seeds: its demonstrations,
    search and validation seeds are disjoint from models/v1's (and both from the
    evaluation seeds, 100000..). Its torch seed is 1 instead of 0. (The "training" range is SB3's
    env seeding at model creation; the search pipeline never trains on those envs.)"""
    a = json.loads((MODEL / "run.json").read_text())
    b = json.loads((SEED1 / "run.json").read_text())
    assert (a["seed"], b["seed"]) == (0, 1)
    assert a["env_kwargs"] == b["env_kwargs"]
    for key in ("pretrain", "search", "validation"):
        (a0, a1), (b0, b1) = a["seed_ranges"][key], b["seed_ranges"][key]
        assert a1 < b0 or b1 < a0, key
        assert max(a1, b1) < 100_000, key


@pytest.mark.slow
@pytest.mark.parametrize(("model", "seed0"), [(MODEL, 100_000)], ids=["v1"])
def test_v1_model_beats_the_s_turn_on_held_out_seeds(model, seed0):
    """Issue 17's criterion (instrument frame): the mean of e_sturn^2 - e_model^2 above
    two of its standard errors, on the README's evaluation seeds 100000-100099 (the
    README's run measured 2.7; about 12 min). models/v1_seed1 is not here: on the next
    hundred seeds, 100100-100199, it ties the S-turn (0.1 SE; docs/agents.md)."""
    from alignenv.evaluation.episodes import paired_differences
    from alignenv.evaluation.runner import run_policies

    data, _ = run_policies([str(model), "baseline:s_turn"], V1,
                           env_kwargs={"error_frame": "instrument"}, episodes=100,
                           seed=seed0, progress=False, chunk_size=100)
    p = paired_differences(data)["s_turn"]
    assert p["n"] == 100
    assert p["d_ms"] > 2.0 * p["d_ms_se"]
