"""The baseline-tuning sweep through Ray Tune: the same seeds, the same tables and the
same ``--json`` as the local path (studies/tune_baselines.py)."""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "studies"))

import tune_baselines  # noqa: E402

TINY = [{"bank": math.radians(30.0)}, {"bank": math.radians(60.0)}]
ARGS = ["--only", "coordinated_turn", "--seeds", "2", "--duration", "3"]


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance (2 CPUs) for the module; the study joins it."""
    pytest.importorskip("ray.tune")
    from alignenv.execution import make_backend

    backend = make_backend("ray", 2)
    yield backend
    backend.close()


def _run(capsys, out: Path, *extra: str) -> tuple[list[str], dict]:
    tune_baselines.main([*ARGS, "--json", str(out), *extra])
    text = capsys.readouterr().out
    # the table rows less their last column, s/episode (a wall time)
    rows = [line.rsplit("|", 2)[0] if line.startswith("| ") else line
            for line in text.splitlines()]
    data = json.loads(out.read_text())
    for r in data["results"]:
        assert r.pop("seconds_per_episode") > 0.0
    return rows, data


def test_tune_trials_equal_the_local_sweep(ray_instance, capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(tune_baselines.GRIDS, "coordinated_turn", TINY)
    local_rows, local = _run(capsys, tmp_path / "local.json")
    tune_dir = tmp_path / "tune"
    ray_rows, on_ray = _run(capsys, tmp_path / "ray.json", "--backend", "ray", "--tune-dir",
                            str(tune_dir))
    assert on_ray == local  # every score, bit for bit, in the same order
    assert ray_rows == local_rows  # the same tables and choice on stdout
    assert local["seeds"] == [90000, 90001] and len(local["results"]) == 2
    assert local["results"][0]["rms_final_misalignment"] != local["results"][1][
        "rms_final_misalignment"]  # the two configurations differ
    assert "- `coordinated_turn`: bank=" in "\n".join(local_rows)
    # Tune's files (one trial directory per configuration) went to --tune-dir
    trials = sorted(p.name for p in (tune_dir / "tune_baselines").glob("trial_*"))
    assert trials == ["trial_0000", "trial_0001"]
    # without --tune-dir, its temporary storage is removed
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    jobs = [("coordinated_turn", TINY[0], [90000], 2.0)]
    assert [r["baseline"] for r in tune_baselines.run_all(jobs, "ray", 2)] == ["coordinated_turn"]
    assert list((tmp_path / "tmp").iterdir()) == []


def test_ray_address_needs_the_ray_backend(capsys):
    with pytest.raises(SystemExit) as exc:
        tune_baselines.main([*ARGS, "--ray-address", "auto"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("error: --ray-address='auto' is only for --backend ray")


#: a PPO training of a few seconds per mode (no cloning, no search, 3-s episodes)
TINY_TRAINING = ["--timesteps", "128", "--episodes", "2", "--modes", "sigma", "error",
                 *[a for s in ("pretrain=null", "search=null", "hyperparams.n_steps=64",
                               "hyperparams.batch_size=64", "env_kwargs.duration=3.0",
                               "n_envs=1", "eval_freq=64", "eval_episodes=1")
                   for a in ("--set", s)]]


@pytest.mark.slow  # about 45 s: two trainings on each path
def test_reward_mode_trials_equal_the_local_study(ray_instance, tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import reward_modes

    outputs = {}
    for path, extra in (("local", []), ("ray", ["--backend", "ray", "--workers", "2"])):
        out = tmp_path / path
        assert reward_modes.main([*TINY_TRAINING, "--out", str(out), *extra]) == 0
        outputs[path] = {f: (out / f).read_text() for f in ("results.json", "results.md")}
        runs = sorted(p.name for p in out.iterdir() if (p / "model.zip").is_file())
        assert [r.split("_t128_s0_")[0] for r in runs] == ["error", "sigma"]
    capsys.readouterr()
    assert outputs["ray"] == outputs["local"]  # separately trained, the same numbers
    assert sorted(json.loads(outputs["local"]["results.json"])) == ["error", "sigma"]
    trials = sorted(p.name for p in (tmp_path / "ray" / "ray_tune" / "reward_modes").glob("t*_*"))
    assert trials == ["trial_0000", "trial_0001"]
