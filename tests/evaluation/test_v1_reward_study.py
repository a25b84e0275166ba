"""studies/v1_reward.py: the candidate rewards of one episode and the ranking / paired-z
arithmetic, on synthetic scores with known answers (no simulation)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies"))
import v1_reward as vr  # noqa: E402


def _episode(err: list[float], t1: float | None, bound: float, sigma: float) -> SimpleNamespace:
    t = list(np.linspace(0.0, 60.0, len(err)))
    return SimpleNamespace(series={"t": t, "misalignment": err},
                           time_to_threshold={"time_to_1mrad": t1},
                           information_bound=bound, final_sigma=sigma)


def test_episode_rewards_are_the_documented_formulas() -> None:
    s = vr.SCALE
    r = vr.episode_rewards(_episode([3e-3, 1.2e-3, 0.6e-3], 30.0, 0.5e-3, 0.7e-3))
    assert set(r) == set(vr.REWARDS)
    assert r["final_error"] == pytest.approx(-(0.6e-3 / s) ** 2)
    assert r["log_final"] == pytest.approx(-math.log(0.6e-3 / s))
    assert r["time_weighted"] == pytest.approx(-(1.2e-3 + 0.6e-3) / 2 / s)
    assert r["time_to_1mrad"] == pytest.approx(-0.5)
    assert r["final_bound"] == pytest.approx(-(0.5e-3 / s) ** 2)
    assert r["final_sigma"] == pytest.approx(-(0.7e-3 / s) ** 2)
    # never under 1 mrad: the whole episode
    assert vr.episode_rewards(_episode([3e-3, 2e-3], None, 1e-3, 1e-3))["time_to_1mrad"] == -1.0


def test_analyse_ranks_and_pairs() -> None:
    """Three policies, 400 seeds: 'a' better than 'b' better than 'c' by known offsets
    with unit per-seed noise in the target; a noiseless reward with the same order has
    tau 1 and infinite z, a reversed one tau -1."""
    rng = np.random.default_rng(5)
    n = 400
    base = rng.normal(size=n)
    offs = {"a": 0.0, "b": -0.5, "c": -1.0}
    scores = {p: {"final_error": base + o + rng.normal(size=n),
                  "final_bound": np.full(n, o),
                  "final_sigma": np.full(n, -o)} for p, o in offs.items()}
    res = vr.analyse(scores)
    assert res["final_error"]["kendall_tau"] == pytest.approx(1.0)
    assert res["final_bound"]["kendall_tau"] == pytest.approx(1.0)
    assert res["final_sigma"]["kendall_tau"] == pytest.approx(-1.0)
    assert res["final_bound"]["median_abs_z"] == math.inf
    # the target's pairs: d = 0.5 or 1.0 with per-seed SD sqrt(2); z = d / (sqrt(2/n))
    # is 7.1 or 14.1, so every pair is separated and the noiseless same-order reward
    # orders all of them alike, the reversed one none
    assert res["final_error"]["separated"] == 3
    assert res["final_bound"]["agree_on_target_separated"] == 3
    assert res["final_sigma"]["agree_on_target_separated"] == 0
    # the median pair's z is 0.5 / sqrt(2 / n) = 7.07; an estimated z scatters by about 1
    # (its mean's error in units of its SE): 3 of those
    assert res["final_error"]["median_abs_z"] == pytest.approx(0.5 / math.sqrt(2 / n), abs=3.0)
