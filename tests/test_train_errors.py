"""agents/train.py and agents/run.py refuse bad input at once, in one line, with exit
status 2 and without leaving a run directory; a run that fails later removes or marks
its directory (docs/agents.md, "Validation and failed runs")."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TRAIN = ROOT / "agents" / "train.py"
pytest.importorskip("stable_baselines3")
sys.path.insert(0, str(ROOT))

from agents import run as main_job  # noqa: E402
from agents import train  # noqa: E402

#: a cheap config: 1 env, no workers, one 4-s demonstration, no search
CHEAP = ["--n-envs", "1", "--no-progress", "--n-timesteps", "0",
         "--set", "search.iterations=0", "--set", "pretrain.episodes=1",
         "--set", "pretrain.epochs=1", "--set", "env_kwargs.duration=4.0"]


@pytest.fixture(scope="module", autouse=True)
def _warm_imports():
    """Import SB3, torch and the env once, so that each case below times its checks."""
    import stable_baselines3  # noqa: F401

    import alignenv  # noqa: F401


def _usage_error(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        train.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("train.py: error: "), err
    return lines[0]


@pytest.mark.parametrize("override, expected", [
    ("hyperparams.learning_rate=-1",
     "hyperparams.learning_rate=-1 is invalid; allowed: float in (0, 1]"),
    ("hyperparams.learning_rate=.nan", "hyperparams.learning_rate=nan is invalid"),
    ("hyperparams.gamma=1.5", "hyperparams.gamma=1.5 is invalid; allowed: float in (0, 1]"),
    ("hyperparams.gae_lambda=-0.1", "hyperparams.gae_lambda=-0.1 is invalid"),
    ("hyperparams.n_steps=0", "hyperparams.n_steps=0 is invalid; allowed: int >= 1"),
    ("hyperparams.batch_size=0", "hyperparams.batch_size=0 is invalid"),
    ("hyperparams.clip_range=0", "hyperparams.clip_range=0 is invalid; allowed: float > 0"),
    ("hyperparams.ent_coef=-1", "hyperparams.ent_coef=-1 is invalid"),
    ("hyperparams.n_epochs=0", "hyperparams.n_epochs=0 is invalid"),
    ("hyperparams.lr=1e-4", "hyperparams.lr: not a PPO hyperparameter"),
    ("hyperparams.policy_kwargs.net_arc=[64]", "net_arc"),
    ("serach.iterations=3", "unknown key 'serach' (did you mean 'search'?); allowed: algo"),
    ("search.iteration=3", "search: unknown key(s) ['iteration']"),
    ("pretrain.epochs=-1", "pretrain.epochs=-1; allowed: int in [0, 10000]"),
    ("hyperparams.gamma=[1,", "the value '[1,' is not valid YAML"),
    ("algo.x=1", "'algo' is 'PPO', not a mapping"),
    ("hyperparams.policy_kwargs.net_arch=abc", "policy_kwargs.net_arch='abc' is invalid"),
    ("eval_freq=0", "eval_freq=0 is invalid"),
    ("env_kwargs.duration=-5", "env_kwargs: duration=-5"),
    ("env_kwargs.durration=20", "env_kwargs: durration=20"),
])
def test_bad_setting_is_one_line_exit_2_and_no_directory(capsys, tmp_path, override, expected):
    out = tmp_path / "runs"
    t0 = time.perf_counter()
    line = _usage_error(capsys, [*CHEAP, "--out", str(out), "--set", override])
    assert time.perf_counter() - t0 < 10.0
    assert expected in line, line
    assert not out.exists()


def test_unknown_hyperparameter_lists_the_allowed_names(capsys, tmp_path):
    line = _usage_error(capsys, [*CHEAP, "--out", str(tmp_path), "--set", "hyperparams.lr=1"])
    assert "allowed: batch_size, clip_range," in line and "learning_rate" in line
    assert "'policy'" not in line and " env," not in line and " seed," not in line
    assert list(tmp_path.iterdir()) == []


def test_hyperparameter_names_come_from_the_sb3_signature():
    from agents.config import hyperparameter_names
    from stable_baselines3 import PPO, SAC

    ppo, sac = hyperparameter_names(PPO), hyperparameter_names(SAC)
    assert {"learning_rate", "n_steps", "gae_lambda", "clip_range", "policy_kwargs"} <= set(ppo)
    assert {"buffer_size", "tau", "train_freq", "learning_starts"} <= set(sac)
    for name in ("policy", "env", "seed", "verbose", "tensorboard_log", "_init_setup_model",
                 "rollout_buffer_class", "action_noise"):
        assert name not in ppo and name not in sac


def test_exponent_without_dot_is_a_number():
    from agents.config import apply_overrides, load_config

    cfg = load_config(ROOT / "configs" / "ppo.yaml", "alignenv/TransferAlign-v0")
    cfg = apply_overrides(cfg, ["hyperparams.learning_rate=1e-4"])
    assert cfg["hyperparams"]["learning_rate"] == 1e-4


@pytest.mark.parametrize("argv, expected", [
    (["--env", "alignenv/Nope-v0"], "--env='alignenv/Nope-v0' is invalid; allowed: "
                                    "alignenv/TransferAlign-v0, alignenv/TransferAlignFlex-v0"),
    (["--seed", "-1"], "--seed=-1 is invalid"),
    (["--seed", "x"], "argument --seed: invalid int value: 'x'"),
    (["--resume", "missing.zip"], "--resume='missing.zip': file not found"),
    (["--name", "a/b"], "--name='a/b' is invalid"),
    (["--set", "n_timesteps"], "expected KEY=VALUE"),
    (["--env-workers", "0"], "--env-workers=0 is invalid; allowed: int in [1, n_envs=1]"),
    (["--env-workers", "2"], "--env-workers=2 is invalid; allowed: int in [1, n_envs=1]"),
])
def test_bad_flag_is_one_line_exit_2(capsys, tmp_path, argv, expected):
    out = tmp_path / "runs"
    line = _usage_error(capsys, [*CHEAP, "--out", str(out), *argv])
    assert expected in line, line
    assert not out.exists()


def test_out_that_is_a_file_is_refused_before_anything(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    line = _usage_error(capsys, [*CHEAP, "--out", str(f / "runs")])
    assert "--out=" in line and "is not a directory" in line


def test_existing_run_directory_is_refused_and_left_alone(capsys, tmp_path):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("x")
    line = _usage_error(capsys, [*CHEAP, "--out", str(tmp_path), "--name", "taken"])
    assert "already exists" in line
    assert (tmp_path / "taken" / "keep.txt").read_text() == "x"


def test_the_command_line_end_to_end(tmp_path):
    """The real process: status 2, one line on stderr, nothing written."""
    out = tmp_path / "runs"
    res = subprocess.run([sys.executable, str(TRAIN), *CHEAP, "--out", str(out),
                          "--set", "hyperparams.learning_rate=-1"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "train.py: error: hyperparams.learning_rate=-1 is invalid; allowed: float in (0, 1]"]
    assert not out.exists()


# -- the failed-run rule ------------------------------------------------------------------

def test_failure_before_any_model_removes_the_directory(monkeypatch, capsys, tmp_path):
    import agents.pretrain

    def broken(*a, **k):
        assert (tmp_path / "r" / "run.json").is_file()  # the directory was made
        raise RuntimeError("demonstrations exploded")

    monkeypatch.setattr(agents.pretrain, "collect", broken)
    with pytest.raises(RuntimeError, match="exploded"):
        train.main([*CHEAP, "--out", str(tmp_path), "--name", "r"])
    assert list(tmp_path.iterdir()) == []
    assert "the run failed; removed" in capsys.readouterr().err


def test_ctrl_c_before_any_model_removes_the_directory(monkeypatch, capsys, tmp_path):
    import agents.pretrain

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(agents.pretrain, "collect", interrupted)
    assert train.main([*CHEAP, "--out", str(tmp_path), "--name", "r"]) == 130
    assert list(tmp_path.iterdir()) == []
    assert "interrupted" in capsys.readouterr().err


def test_failure_after_a_checkpoint_keeps_it_as_name_failed(tmp_path):
    run = tmp_path / "r"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "model_5000_steps.zip").write_bytes(b"zip")
    (run / "run.json").write_text("{}")
    (tmp_path / "r.failed").mkdir()  # an older failure of the same name stays
    try:
        raise RuntimeError("worker died")
    except RuntimeError as exc:
        kept = train.settle_failed_run(run, exc)
    assert kept == tmp_path / "r.failed-2" and not run.exists()
    assert (kept / "checkpoints" / "model_5000_steps.zip").read_bytes() == b"zip"
    text = (kept / "FAILED").read_text()
    assert text.startswith("run failed: RuntimeError: worker died\ntime: ")
    assert "checkpoints/model_5000_steps.zip" in text
    assert (tmp_path / "r.failed").is_dir()


def test_progress_in_a_log_has_no_carriage_returns(capsys):
    from agents.pretrain import PretrainConfig, collect

    collect("alignenv/TransferAlign-v0", {"duration": 4.0},
            PretrainConfig(baseline="s_turn", episodes=2), gamma=1.0, progress=True)
    err = capsys.readouterr().err
    assert "\r" not in err and "demonstrations (s_turn)" in err
    assert len(err.splitlines()) <= 3


# -- agents/run.py (the main job) ---------------------------------------------------------

@pytest.mark.parametrize("argv, expected", [
    (["--iterations", "0"], "--iterations=0 is invalid; allowed: int >= 1"),
    (["--episodes", "0"], "--episodes=0 is invalid; allowed: int >= 1"),
    (["--timesteps", "-1"], "--timesteps=-1 is invalid"),
    (["--seed", "80000"], "--seed=80000 is invalid"),
    (["--env", "x"], "--env='x' is invalid; allowed: alignenv/TransferAlign-v0"),
    (["--episodes", "two"], "argument --episodes: invalid int value: 'two'"),
])
def test_main_job_refuses_bad_flags_in_one_line(capsys, tmp_path, argv, expected):
    with pytest.raises(SystemExit) as exc:
        main_job.main([*argv, "--out", str(tmp_path / "rep"), "--runs", str(tmp_path / "r")])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("run.py: error: ") and expected in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_main_job_checks_its_output_directories_first(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for flag in ("--out", "--runs"):
        args = {"--out": str(tmp_path / "rep"), "--runs": str(tmp_path / "r")}
        args[flag] = str(f / "sub")
        with pytest.raises(SystemExit) as exc:
            main_job.main([x for kv in args.items() for x in kv])
        assert exc.value.code == 2
        line = capsys.readouterr().err.strip()
        assert line.startswith(f"run.py: error: {flag}=") and "not a directory" in line


def test_main_job_reads_the_phase_times_of_its_run(tmp_path):
    (tmp_path / "run.json").write_text('{"pretrain": {"wall_time_s": 40.0}, '
                                       '"search": {"wall_time_s": 100.0}}')
    rows = dict(main_job._phase_times(tmp_path, 150.0))
    assert rows["train: behaviour cloning (demonstrations + fit)"] == 40.0
    assert rows["train: policy search"] == 100.0
    assert rows["train: startup, validation, env workers"] == pytest.approx(10.0)
    assert main_job._phase_times(tmp_path / "missing", 5.0) == [("train (total)", 5.0)]


def test_the_v1_id_passes_every_check(tmp_path):
    """``alignenv/TransferAlign-v1`` has its section in configs/ppo.yaml (v0's pipeline)
    and passes :func:`train.prepare`: the config, the env (built and reset once) and the
    model (built once on it); nothing is written."""
    args = train.parse_args(["--env", "alignenv/TransferAlign-v1", "--out", str(tmp_path),
                             "--set", "search.iterations=1"])
    plan = train.prepare(args)
    assert plan.cfg["algo"] == "PPO" and plan.pretrain_cfg is not None
    assert not any(tmp_path.iterdir())
