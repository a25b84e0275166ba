"""The information bound (issue 17, Deliver 3): a covariance-only copy of the v1 filter with
the truth's message noise, run along the true flight beside the estimator."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from tests.estimation.test_nav_filter import H0, LAT0, LON0, make_truths

import alignenv.envs  # noqa: F401  (registers the ids)
from alignenv.baselines import make_baseline
from alignenv.cli import main
from alignenv.envs import TransferAlignEnv
from alignenv.errors import ConfigError
from alignenv.estimation.nav_filter import NavFilterBatch, NavFilterConfig
from alignenv.evaluation.episodes import bound_comparison
from alignenv.sensors.link import LinkMessages

V1 = "alignenv/TransferAlign-v1"
BOUND_KEYS = ("information_bound", "information_bound_case", "information_bound_instrument")


def _fly(information_bound: bool, seed: int = 3, duration: float = 4.0) -> list[dict]:
    env = gym.make(V1, duration=duration, information_bound=information_bound)
    policy = make_baseline("s_turn", env)
    obs, info = env.reset(seed=seed)
    infos = [info]
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return infos


def test_the_bound_never_touches_the_estimator_and_lies_below_its_sigma():
    """The same seed with and without the bound: every info value of the filter is
    bit-identical; the bound's keys exist only with it, are finite and below the filter's
    1-sigma at the end (same states and priors, smaller R)."""
    off, on = _fly(False), _fly(True)
    assert len(off) == len(on)
    for a, b in zip(off, on, strict=True):
        for key in ("misalignment", "misalignment_sigma", "misalignment_case",
                    "misalignment_instrument", "latency_estimate"):
            assert a[key] == b[key], key
        np.testing.assert_array_equal(a["misalignment_covariance"], b["misalignment_covariance"])
        assert not any(k in a for k in BOUND_KEYS)
        assert all(np.isfinite(b[k]) and b[k] > 0 for k in BOUND_KEYS)
    end = on[-1]
    assert end["information_bound"] == end["information_bound_case"]  # error_frame "case"
    assert end["information_bound_case"] < end["misalignment_sigma_case"]
    assert end["information_bound_instrument"] < end["misalignment_sigma_instrument"]


def test_a_smaller_r_gives_a_smaller_covariance_on_the_same_flight():
    """The bound's premise, in covariance-only mode on identical inputs (the same H, Phi,
    Q): R1 <= R2 gives P1 <= P2 (the Riccati recursion is monotone in R): every
    eigenvalue of P2 - P1 is >= 0 after 20 s of a 60 deg turn."""
    base = NavFilterConfig.anchors()
    cfgs = [replace(base, velocity_noise=0.01), base]
    tr = make_truths(20.0, base.imu_rate_hz, [dict(t_turn=0.0, roll_deg=60.0, ramp=1e-6)])[0]
    k = tr["dth"].shape[0]
    tags = (np.arange(10, k + 1, 10) / base.imu_rate_hz)[None]
    msgs = LinkMessages(count=np.full(1, tags.shape[1]), receive_time=tags, time_tag=tags,
                        send_time=tags, values={})
    P = []
    for cfg in cfgs:
        nf = NavFilterBatch(cfg, np.eye(3), 1)
        nf.reset([0], tr["C"][:1], tr["v"][:1], [LAT0], [LON0], [H0])
        nf.step(tr["t"][None], tr["dth"][None], tr["dv"][None], msgs, covariance_only=True)
        P.append(nf.P[0])
    assert np.linalg.eigvalsh(P[1] - P[0]).min() >= -1e-12 * np.abs(P[1]).max()
    assert np.trace(P[0][:3, :3]) < 0.9 * np.trace(P[1][:3, :3])


def test_the_vector_env_reports_the_bound_per_slot():
    venv = gym.make_vec(V1, num_envs=2, vectorization_mode="vector_entry_point",
                        duration=1.0, information_bound=True)
    _, info = venv.reset(seed=[5, 6])
    for k in BOUND_KEYS:
        assert info[k].shape == (2,) and np.all(np.isfinite(info[k])) and info[f"_{k}"].all()
    venv.close()


def test_bad_information_bound_values_name_the_field():
    with pytest.raises(ConfigError, match="information_bound.*estimator='v1'"):
        TransferAlignEnv(information_bound=True)  # v0's defaults
    with pytest.raises(ConfigError, match="information_bound"):
        gym.make(V1, information_bound="yes")


def _entry(name: str, kind: str, rows: list[tuple[int, float, float]]) -> dict:
    return {"name": name, "kind": kind, "episodes": [
        {"seed": s, "final_misalignment": e, "information_bound": b,
         "ratio_to_bound": e / b if b > 0 else None} for s, e, b in rows]}


def test_bound_comparison_arithmetic():
    """Per policy: RMS bound, RMS error / RMS bound, the median per-episode ratio and the
    median of its flight's bound over the best baseline flight's bound on the same seed."""
    data = {"policies": [
        _entry("a", "baseline", [(1, 2.0, 1.0), (2, 3.0, 2.0)]),
        _entry("b", "baseline", [(1, 1.0, 2.0), (2, 1.0, 1.0)]),
        _entry("m", "model", [(1, 1.0, 0.5), (2, 2.0, 4.0), (3, 1.0, math.nan)])]}
    out = bound_comparison(data)
    assert out["a"]["rms_bound"] == pytest.approx(math.sqrt(2.5))
    assert out["a"]["rms_error_to_rms_bound"] == pytest.approx(math.sqrt(6.5 / 2.5))
    assert out["a"]["median_ratio_to_bound"] == pytest.approx(1.75)
    # best baseline bound per seed: seed 1 -> 1.0 (a), seed 2 -> 1.0 (b)
    assert out["a"]["median_bound_to_best_baseline"] == pytest.approx(1.5)
    assert out["b"]["median_bound_to_best_baseline"] == pytest.approx(1.5)
    assert out["m"]["n"] == 2 and out["m"]["n_paired"] == 2
    assert out["m"]["median_bound_to_best_baseline"] == pytest.approx(2.25)
    assert bound_comparison({"policies": [_entry("x", "baseline", [(1, 1.0, math.nan)])]}) == {}


def test_compare_reports_the_bound(tmp_path: Path):
    out = tmp_path / "cmp"
    rc = main(["compare", "--policies", "baseline:s_turn", "baseline:wing_rock",
               "--env", V1, "--env-kwargs", '{"duration": 2, "information_bound": true}',
               "--episodes", "2", "--backend", "serial", "--out", str(out), "--no-progress"])
    assert rc == 0
    data = json.loads((out / "report.json").read_text())
    for p in data["policies"]:
        for e in p["episodes"]:
            assert e["information_bound"] > 0
            assert e["ratio_to_bound"] == pytest.approx(
                e["final_misalignment"] / e["information_bound"])
        assert p["summary"]["rms_information_bound"] > 0
    md = (out / "report.md").read_text()
    assert "RMS error / RMS bound" in md and "bound.png" in md
    assert (out / "bound.png").stat().st_size > 10_000


def test_the_final_bound_reward_is_the_flights_bound_at_the_end():
    """reward_mode "final_bound": zero before the last step, then -(b_T / error_scale)^2
    (the S-turn keeps to the envelope: no penalty terms); refused without the bound."""
    env = gym.make(V1, duration=2.0, information_bound=True, reward_mode="final_bound")
    policy = make_baseline("s_turn", env)
    obs, _ = env.reset(seed=4)
    rewards = []
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, r, terminated, truncated, info = env.step(action)
        rewards.append(r)
        if terminated or truncated:
            break
    assert all(r == 0.0 for r in rewards[:-1])
    assert rewards[-1] == pytest.approx(-(info["information_bound"] / 3e-4) ** 2, rel=1e-12)
    with pytest.raises(ConfigError, match="reward_mode.*final_bound.*information_bound=True"):
        gym.make(V1, reward_mode="final_bound")


def test_the_bound_keeps_the_unobservable_heading_in_straight_and_level_flight():
    """No heading change: the heading stays unobservable, and the bound keeps the 1 deg
    prior (17.45 mrad; the whole angle is the heading once the tilt is resolved).  With
    the slave's vibrating increments as its INS, the vibration's angle in H took heading
    information from the noise (13.0 mrad after 18 s on this seed)."""
    env = gym.make(V1, duration=8.0, information_bound=True)
    policy = make_baseline("straight_and_level", env)
    obs, _ = env.reset(seed=7)
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert 17.2e-3 < info["information_bound_case"] < 17.6e-3
