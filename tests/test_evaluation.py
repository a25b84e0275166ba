"""Evaluation: metrics, JSON schema, compare, SB3 model / run-directory loading and the errors
for missing or corrupt files and for evaluation seeds that overlap the training seeds."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import alignenv  # noqa: F401 - registers the env ids
from alignenv.baselines import make_baseline
from alignenv.cli import main
from alignenv.evaluation import (
    PolicyLoadError,
    parse_policy,
    run_episode,
    run_policies,
    summarize,
    time_to_threshold,
)

ENV_ID = "alignenv/TransferAlign-v0"
SHORT = json.dumps({"duration": 4.0})
EPISODE_KEYS = {"seed", "final_misalignment", "final_tilt", "final_heading", "final_sigma",
                "final_error_case", "final_error_instrument", "final_sigma_case",
                "final_sigma_instrument", "final_gyro_frame_error", "final_gyro_frame_sigma",
                "nees_final",
                "lipton_reference", "ratio_to_reference", "information_bound",
                "ratio_to_bound", "initial_misalignment",
                "time_to_2mrad", "time_to_1mrad", "time_to_0.5mrad", "time_to_0.4mrad",
                "return", "envelope_violations",
                "termination_reason", "steps", "duration"}


def test_time_to_threshold() -> None:
    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    assert time_to_threshold(t, [5, 1, 3, 1, 0.5], 2.0) == 3.0  # must stay below
    assert time_to_threshold(t, [5, 4, 3, 2, 3], 2.0) is None
    assert time_to_threshold(t, [1, 1, 1, 1, 1], 2.0) == 0.0
    assert time_to_threshold(t, [5, 4, 3, 2, 2], 2.0) == 3.0


def test_episode_metrics_are_consistent() -> None:
    env = gym.make(ENV_ID, duration=6.0)
    res = run_episode(env, make_baseline("straight_and_level", env=env), 100000,
                      thresholds=(2e-3, 1e-3, 0.5e-3))
    # The error rotation vector's norm is the whole angle; tilt and heading split it.
    assert math.hypot(res.final_tilt, res.final_heading) == pytest.approx(
        res.final_misalignment, rel=1e-9)
    # Straight and level: the heading (about the specific force ~ vertical) is unobservable.
    assert res.final_heading > 3 * res.final_tilt
    assert res.ratio_to_reference == pytest.approx(res.final_misalignment / res.lipton_reference)
    assert res.steps == 30 and res.termination_reason == "time_limit"
    assert set(res.time_to_threshold) == {"time_to_2mrad", "time_to_1mrad", "time_to_0.5mrad"}
    assert res.series["t"][0] == 0.0 and len(res.series["t"]) == 31
    s = summarize([res, res], thresholds=(2e-3,))
    assert s["rms_final_misalignment"] == pytest.approx(res.final_misalignment)
    env.close()


def _check_summary(summary: dict, episodes: list[dict]) -> None:
    finals = np.array([e["final_misalignment"] for e in episodes])
    assert summary["n_episodes"] == len(episodes)
    assert summary["rms_final_misalignment"] == pytest.approx(math.sqrt(np.mean(finals**2)))
    assert summary["mean_final_misalignment"] == pytest.approx(finals.mean())
    assert summary["median_final_misalignment"] == pytest.approx(np.median(finals))
    assert summary["p90_final_misalignment"] == pytest.approx(np.percentile(finals, 90))
    for metric in ("final_tilt", "final_heading", "final_sigma", "lipton_reference",
                   "ratio_to_reference", "return", "envelope_violations", "time_to_2mrad",
                   "time_to_1mrad"):
        for stat in ("mean", "rms", "median", "p90"):
            assert f"{stat}_{metric}" in summary
    assert sum(summary["termination_reasons"].values()) == len(episodes)
    assert set(summary["series"]) >= {"t", "misalignment", "sigma", "lipton"}


def test_evaluate_cli_json_schema(tmp_path: Path) -> None:
    out = tmp_path / "ev"
    rc = main(["evaluate", "--policy", "baseline:coordinated_turn", "--env", ENV_ID,
               "--env-kwargs", SHORT, "--episodes", "2", "--seed", "100000", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    data = json.loads((out / "report.json").read_text())
    assert data["env_id"] == ENV_ID and data["env_kwargs"] == {"duration": 4.0}
    assert data["seeds"] == [100000, 100001]
    assert data["policy"] == "baseline:coordinated_turn" and data["train_seeds"] is None
    assert len(data["episodes"]) == 2
    for e in data["episodes"]:
        assert set(e) == EPISODE_KEYS
        assert isinstance(e["final_misalignment"], float) and e["final_misalignment"] > 0
    assert [e["seed"] for e in data["episodes"]] == data["seeds"]
    _check_summary(data["summary"], data["episodes"])
    # A 60-deg turn makes the heading observable: far below the 1-deg prior within 4 s.
    assert data["summary"]["rms_final_misalignment"] < 2e-3
    for name in ("report.md", "misalignment_vs_time.png", "comparison.png",
                 "example_flight.png"):
        assert (out / name).stat().st_size > 0
    assert "RMS final [mrad]" in (out / "report.md").read_text()


def test_compare_two_baselines(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    rc = main(["compare", "--policies", "baseline:straight_and_level", "baseline:wing_rock",
               "--env-kwargs", SHORT, "--episodes", "2", "--out", str(out), "--no-progress"])
    assert rc == 0
    data = json.loads((out / "report.json").read_text())
    assert data["seeds"] == [100000, 100001]
    assert [p["name"] for p in data["policies"]] == ["straight_and_level", "wing_rock"]
    for p in data["policies"]:
        assert [e["seed"] for e in p["episodes"]] == data["seeds"]
        _check_summary(p["summary"], p["episodes"])
        assert data["summary"][p["name"]] == p["summary"]
    # Same seeds, same draws: the initial misalignment is identical across policies.
    init = [[e["initial_misalignment"] for e in p["episodes"]] for p in data["policies"]]
    assert init[0] == init[1]
    assert data["ranking"][0] == "wing_rock"
    fin = [np.array([e["final_misalignment"] for e in p["episodes"]]) for p in data["policies"]]
    d = fin[1] ** 2 - fin[0] ** 2
    pw = data["paired"]["wing_rock"]
    assert pw["reference"] == "straight_and_level" and pw["n"] == 2
    assert pw["d_ms"] == pytest.approx(d.mean()) and pw["d_ms"] < 0
    assert pw["d_ms_se"] == pytest.approx(abs(d[0] - d[1]) / 2)  # std(ddof=1)/sqrt(2)
    assert pw["wins"] == int(np.sum(fin[1] < fin[0]))
    assert data["paired"]["straight_and_level"]["d_ms"] == 0.0
    md = (out / "report.md").read_text()
    assert "`straight_and_level`" in md and "`wing_rock`" in md
    assert f"| `wing_rock` | {pw['d_ms'] * 1e6:+.4f} +- " in md
    for name in ("misalignment_vs_time.png", "comparison.png",
                 "example_flight_straight_and_level.png", "example_flight_wing_rock.png"):
        assert (out / name).stat().st_size > 0


# ------------------------------------------------------------------ the two frames
HONEST = {"duration": 4.0, "estimator": "honest", "error_frame": "instrument"}
FRAME_COLUMNS = {"final_error_case": "misalignment_case",
                 "final_error_instrument": "misalignment_instrument",
                 "final_sigma_case": "misalignment_sigma_case",
                 "final_sigma_instrument": "misalignment_sigma_instrument",
                 "final_gyro_frame_error": "gyro_frame_error",
                 "final_gyro_frame_sigma": "gyro_frame_sigma"}


def _fly(env: gym.Env, seed: int) -> tuple[dict, dict]:
    """The reset and the final info of the wing rock on *env* from seed *seed*."""
    pol = make_baseline("wing_rock", env=env)
    obs, first = env.reset(seed=seed)
    done, info = False, first
    while not done:
        a, _ = pol.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(np.asarray(a).reshape(-1))
        done = term or trunc
    return first, info


def test_frame_columns_are_the_final_info_single_and_batched() -> None:
    """estimator=honest, error_frame=instrument (4 s wing rock, seeds 100003-4): every
    frame column is the final info's value, nees_final is e^T P^-1 e of the chosen frame,
    the series end on the columns, and the batched flight gives the same (rel 1e-9)."""
    from alignenv.evaluation.episodes import make_vector_env, run_episodes

    env = gym.make(ENV_ID, **HONEST)
    seeds = [100003, 100004]
    single = [run_episode(env, make_baseline("wing_rock", env=env), s) for s in seeds]
    first, info = _fly(env, seeds[0])
    res = single[0]
    for col, key in FRAME_COLUMNS.items():
        assert getattr(res, col) == info[key], col
    e, P = info["misalignment_axes"], info["misalignment_covariance"]
    assert res.nees_final == pytest.approx(float(e @ np.linalg.inv(P) @ e), rel=1e-9)
    assert res.final_misalignment == info["misalignment_instrument"]  # the chosen frame
    assert res.final_sigma == info["misalignment_sigma_instrument"]
    # the honest filter's instrument frame differs from its case frame
    assert res.final_error_case != res.final_error_instrument
    assert res.final_gyro_frame_sigma > 0
    ser = res.series
    assert ser["misalignment_case"][0] == first["misalignment_case"]
    assert ser["misalignment_instrument"][-1] == res.final_error_instrument
    assert ser["sigma_case"][-1] == res.final_sigma_case
    assert ser["gyro_frame_error"][-1] == res.final_gyro_frame_error
    assert ser["nees"][-1] == res.nees_final
    assert ser["misalignment"] == ser["misalignment_instrument"]
    env.close()
    venv = make_vector_env(ENV_ID, len(seeds), HONEST)
    batched = run_episodes(venv, make_baseline("wing_rock", env=venv), seeds)
    venv.close()
    for a, b in zip(single, batched, strict=True):
        for col in (*FRAME_COLUMNS, "nees_final"):
            assert getattr(b, col) == pytest.approx(getattr(a, col), rel=1e-9, abs=1e-15), col
        for k in ("misalignment_case", "misalignment_instrument", "nees"):
            np.testing.assert_allclose(b.series[k], a.series[k], rtol=1e-9, atol=1e-15)


def test_telemetry_records_both_frames_as_info_says() -> None:
    """The env's telemetry: each frame series is the info's value at the reset and every
    step; a recorder reading the run (no values handed in) records the same."""
    from alignenv.telemetry import Telemetry, frame_values

    env = gym.make(ENV_ID, **{**HONEST, "duration": 1.0})
    _, info = env.reset(seed=7)
    run = env.unwrapped.run
    own = Telemetry(error_frame="instrument")
    own.start(run)
    infos = [info]
    for _ in range(5):
        infos.append(env.step(np.array([0.6, 0.1, 0.0], dtype=np.float32))[-1])
        own.record(run)
    s = env.unwrapped.telemetry.series()
    for k in ("misalignment_case", "misalignment_instrument", "sigma_case", "sigma_instrument",
              "gyro_frame_error", "gyro_frame_sigma", "nees"):
        assert s[k] == [frame_values(i)[k] for i in infos], k
        np.testing.assert_allclose(own.series()[k], s[k], rtol=1e-9, err_msg=k)
    env.close()


def test_evaluate_cli_honest_instrument_frame(tmp_path: Path) -> None:
    out = tmp_path / "honest"
    rc = main(["evaluate", "--policy", "baseline:wing_rock", "--env-kwargs", json.dumps(HONEST),
               "--episodes", "2", "--out", str(out), "--no-progress", "--backend", "serial"])
    assert rc == 0
    data = json.loads((out / "report.json").read_text())
    assert data["env_kwargs"] == HONEST
    s = data["summary"]
    nees = np.array([e["nees_final"] for e in data["episodes"]])
    assert s["mean_nees_final"] == pytest.approx(nees.mean())
    assert s["nees_dof"] == 3 and s["nees_n"] == 2
    assert s["nees_band"] == pytest.approx(list(chi2_band(2)))
    for col in (*FRAME_COLUMNS, "nees_final"):
        v = np.array([e[col] for e in data["episodes"]])
        assert s[f"rms_{col}"] == pytest.approx(math.sqrt(np.mean(v * v)))
    assert set(s["series"]) >= {"misalignment_case", "misalignment_instrument", "sigma_case",
                                "sigma_instrument", "gyro_frame_error", "nees"}
    md = (out / "report.md").read_text()
    assert "`error_frame` = `instrument`" in md and "RMS instrument [mrad]" in md
    assert f"{s['rms_final_error_instrument'] * 1e3:.3f}" in md
    assert (out / "frames_vs_time.png").stat().st_size > 10_000
    assert not (out / "nees_vs_time.png").exists()  # 2 episodes: too few for the band


def chi2_band(n: int) -> tuple[float, float]:
    from scipy.stats import chi2

    lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
    return float(lo), float(hi)


# ------------------------------------------------------------------ SB3 models
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    d = tmp_path_factory.mktemp("run")
    venv = VecNormalize(DummyVecEnv([lambda: gym.make(ENV_ID, duration=2.0)]))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0,
                device="cpu")
    model.learn(16)  # a few steps so the VecNormalize statistics are not the identity
    model.save(str(d / "model.zip"))
    venv.save(str(d / "vecnormalize.pkl"))
    (d / "run.json").write_text(json.dumps({
        "algo": "PPO", "env_id": ENV_ID, "env_kwargs": {"duration": 2.0}, "normalize": True,
        "seed": 0, "train_seeds": [0, 7]}))
    return d


def _copy_run(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def test_run_directory_evaluates_with_its_env_and_normalization(run_dir: Path) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from alignenv.evaluation import build_policy

    spec = parse_policy(str(run_dir))
    assert spec.kind == "sb3" and spec.train_seeds == (0, 7)
    assert spec.vecnormalize == run_dir / "vecnormalize.pkl"
    data, results = run_policies([str(run_dir)], episodes=1, seed=100000, progress=False)
    assert data["env_id"] == ENV_ID and data["env_kwargs"] == {"duration": 2.0}
    assert data["policies"][0]["train_seeds"] == (0, 7)
    (eps, summ) = results[run_dir.name]
    assert eps[0].steps == 10
    # The evaluation applied the normalization: same actions as model(normalize(obs)).
    env = gym.make(ENV_ID, duration=2.0)
    obs, _ = env.reset(seed=100000)
    model = PPO.load(str(run_dir / "model.zip"), device="cpu")
    vn = VecNormalize.load(str(run_dir / "vecnormalize.pkl"),
                           DummyVecEnv([lambda: gym.make(ENV_ID, duration=2.0)]))
    pol = build_policy(spec, env)
    a_eval, _ = pol.predict(obs)
    a_ref, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(a_eval, a_ref, rtol=0, atol=1e-6)
    env.close()


def test_zip_finds_its_run_json(run_dir: Path) -> None:
    spec = parse_policy(str(run_dir / "model.zip"))
    assert spec.run_json == run_dir / "run.json" and spec.name == run_dir.name


def test_seed_overlap_is_refused(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(PolicyLoadError, match=r"overlap the training seeds 0\.\.7"):
        run_policies([str(run_dir)], episodes=3, seed=5, progress=False)
    rc = main(["evaluate", "--policy", str(run_dir), "--episodes", "2", "--seed", "6",
               "--no-progress"])
    assert rc == 2
    assert "overlap the training seeds" in capsys.readouterr().err


def test_every_seed_range_the_model_saw_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """models/default saw demonstration, search and validation seeds besides its training
    envs' seeds: evaluating on any of them is refused, naming the range."""
    model = str(Path(__file__).resolve().parent.parent / "models" / "default")
    for seed, label in ((70_010, "pretrain seeds 70000..70031"),
                        (60_100, "search seeds 60000..60319"),
                        (80_000, "validation seeds 80000..80031"), (0, "training seeds 0..1")):
        with pytest.raises(PolicyLoadError, match=f"overlap the {label}"):
            run_policies([model], episodes=2, seed=seed, progress=False)
    spec = parse_policy(model)
    assert set(spec.seen_seeds) == {"training", "eval_callback", "pretrain", "search",
                                    "validation"}


def test_missing_and_corrupt_files(run_dir: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nothing.zip"
    with pytest.raises(PolicyLoadError, match="nothing.zip"):
        parse_policy(str(missing))
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip file")
    rc = main(["evaluate", "--policy", str(bad), "--episodes", "1", "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "bad.zip" in err and "corrupt" in err

    no_model = _copy_run(run_dir, tmp_path / "no_model")
    (no_model / "model.zip").unlink()
    with pytest.raises(PolicyLoadError, match="model.zip"):
        parse_policy(str(no_model))

    no_cfg = _copy_run(run_dir, tmp_path / "no_cfg")
    (no_cfg / "run.json").unlink()
    with pytest.raises(PolicyLoadError, match="run.json"):
        parse_policy(str(no_cfg))

    bad_cfg = _copy_run(run_dir, tmp_path / "bad_cfg")
    (bad_cfg / "run.json").write_text("{not json")
    with pytest.raises(PolicyLoadError, match=r"run.json is not valid JSON"):
        parse_policy(str(bad_cfg))

    no_vn = _copy_run(run_dir, tmp_path / "no_vn")
    (no_vn / "vecnormalize.pkl").unlink()
    with pytest.raises(PolicyLoadError, match="vecnormalize.pkl"):
        parse_policy(str(no_vn))

    bad_vn = _copy_run(run_dir, tmp_path / "bad_vn")
    (bad_vn / "vecnormalize.pkl").write_bytes(b"garbage")
    with pytest.raises(PolicyLoadError, match="vecnormalize.pkl"):
        run_policies([str(bad_vn)], episodes=1, progress=False)

    trunc = _copy_run(run_dir, tmp_path / "trunc")
    raw = (trunc / "model.zip").read_bytes()
    (trunc / "model.zip").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PolicyLoadError, match="model.zip"):
        run_policies([str(trunc)], episodes=1, progress=False)

    with pytest.raises(PolicyLoadError, match="unknown baseline"):
        parse_policy("baseline:barrel_roll")


def test_paired_differences_of_another_key_and_missing_values() -> None:
    """``key`` pairs any per-episode value (here the final 1-sigma); an episode whose
    value is missing (None or NaN) on either side is left out of both."""
    from alignenv.evaluation.episodes import paired_differences

    def policy(name, sigma, err):
        return {"name": name, "episodes": [{"final_sigma": s, "final_misalignment": e}
                                           for s, e in zip(sigma, err, strict=True)]}

    data = {"policies": [policy("a", [2.0, 3.0, 4.0, 1.0], [1.0, 1.0, 1.0, 1.0]),
                         policy("b", [1.0, 1.0, None, 2.0], [2.0, 0.0, 1.0, float("nan")])]}
    p = paired_differences(data, key="final_sigma")["b"]
    d = np.array([1 - 4, 1 - 9, 4 - 1], dtype=float)  # the third seed is left out
    assert p["n"] == 3 and p["wins"] == 2
    assert p["d_ms"] == pytest.approx(d.mean())
    assert p["d_ms_se"] == pytest.approx(d.std(ddof=1) / np.sqrt(3))
    q = paired_differences(data)["b"]  # the default: the true final error
    assert q["n"] == 3 and q["d_ms"] == pytest.approx((3 - 1 - 0) / 3) and q["wins"] == 1
