"""The ``alignenv`` command line: fast help (lazy imports and registration), one-line
errors with exit status 2, outputs and policies checked before any episode flies."""

from __future__ import annotations

import json
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from alignenv.cli import COMMANDS, main
from alignenv.errors import ConfigError
from alignenv.evaluation import runner, workers
from alignenv.evaluation.policies import BASELINE_NAMES, PolicyLoadError, check_spaces

ENV_ID = "alignenv/TransferAlign-v0"
SHORT = '{"duration": 2.0}'
HEAVY = ("gymnasium", "jsbsim", "scipy", "torch", "stable_baselines3", "matplotlib",
         "alignenv.envs.transfer_align", "alignenv.estimation", "alignenv.sim.flight",
         "alignenv.sim.aircraft", "alignenv.baselines")


def _python(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True)
    return proc.stdout


def _one_error_line(err: str, cmd: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"alignenv {cmd}: error: "), err
    return lines[0]


# ------------------------------------------------------------------ lazy imports
def test_help_imports_nothing_heavy() -> None:
    """``alignenv -h`` and every ``alignenv <cmd> -h`` import neither gymnasium nor the
    simulation, the env, the estimator or scipy (that is what made -h take 1-3 s)."""
    out = _python(f"""
import contextlib, io, json, sys
from alignenv.cli import main
heavy = {HEAVY!r}
seen = {{}}
for argv in (["-h"], ["theory", "-h"], ["evaluate", "-h"], ["compare", "-h"], ["fly", "-h"]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        main(argv)
    seen[argv[0]] = sorted(m for m in sys.modules if m.startswith(heavy))
print(json.dumps(seen))
""")
    seen = json.loads(out)
    assert set(seen) == {"-h", *COMMANDS}
    assert seen == {k: [] for k in seen}


def test_import_alignenv_is_light_and_registration_still_works() -> None:
    out = _python("""
import sys
import alignenv
light = not any(m in sys.modules for m in ("gymnasium", "jsbsim", "scipy",
                                           "alignenv.envs.transfer_align"))
import alignenv.theory
theory_light = "gymnasium" not in sys.modules and "jsbsim" not in sys.modules
import gymnasium as gym   # after alignenv: the ids are registered when gymnasium loads
ok = all(i in gym.registry for i in ("alignenv/TransferAlign-v0",
                                     "alignenv/TransferAlignStick-v0"))
loader_kept = type(gym.__spec__.loader).__name__ == "SourceFileLoader"
print(light, theory_light, ok, loader_kept, "alignenv.envs.transfer_align" in sys.modules)
""")
    assert out.split() == ["True", "True", "True", "True", "False"]
    # gymnasium first, then alignenv; the env is built from its string entry point
    out = _python("import gymnasium as gym, alignenv; "
                  "e = gym.make('alignenv/TransferAlign-v0'); print(type(e.unwrapped).__name__)")
    assert out.strip() == "TransferAlignEnv"


def test_envs_package_names_are_lazy() -> None:
    import alignenv.envs as envs
    from alignenv.envs import EnvOptions, TransferAlignEnv
    from alignenv.envs.transfer_align import TransferAlignEnv as Direct

    assert TransferAlignEnv is Direct and EnvOptions.__name__ == "EnvOptions"
    assert set(envs.__all__) <= set(dir(envs))
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        envs.Nope  # noqa: B018


def test_baseline_names_equal_the_registry() -> None:
    from alignenv.baselines import BASELINES

    assert BASELINE_NAMES == BASELINES


# ------------------------------------------------------------------ help text
def test_help_lists_policies_and_main_job(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["-h"])
    top = capsys.readouterr().out
    assert "agents/run.py" in top and "main job" in top
    assert "run " not in top.split("options:")[0]  # no stale `run` sub-command
    for cmd in ("evaluate", "compare"):
        with pytest.raises(SystemExit):
            main([cmd, "-h"])
        text = capsys.readouterr().out
        assert "baseline:NAME[?key=value&...]" in text and "MODEL.zip" in text
        assert "RUN_DIR" in text and "--overwrite" in text
        for name in BASELINE_NAMES:
            assert name in text


def test_stale_run_command_is_gone(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run"])
    assert exc.value.code == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and "invalid choice: 'run'" in line


# ------------------------------------------------------------------ main() and errors
def test_main_turns_config_errors_into_one_line_and_keeps_bug_tracebacks(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import alignenv.theory.cli as tcli

    def refuse(args: object) -> int:
        raise ConfigError("x=1 is invalid;\nallowed: y")

    monkeypatch.setattr(tcli, "run", refuse)
    assert main(["theory"]) == 2
    assert _one_error_line(capsys.readouterr().err, "theory") == \
        "alignenv theory: error: x=1 is invalid; allowed: y"

    def bug(args: object) -> int:
        raise RuntimeError("a real bug")

    monkeypatch.setattr(tcli, "run", bug)
    with pytest.raises(RuntimeError, match="a real bug"):
        main(["theory"])


@pytest.fixture
def no_flying(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if any episode starts."""
    def fly(*args: object, **kwargs: object) -> None:
        raise AssertionError("an episode was flown before the input was refused")

    monkeypatch.setattr(workers, "fly_chunk", fly)  # what every backend flies


@pytest.mark.parametrize("argv, names", [
    (["--out", "/etc/passwd"], ["--out='/etc/passwd'", "not a directory"]),
    (["--thresholds", "-1"], ["--thresholds=-1.0", "0 < RAD < 1"]),
    (["--thresholds", "1e-3", "inf"], ["--thresholds=inf", "finite"]),
    (["--thresholds", "1.5"], ["--thresholds=1.5"]),
    (["--episodes", "0"], ["--episodes=0", ">= 1"]),
    (["--seed", "-1"], ["--seed=-1", ">= 0"]),
    (["--env-kwargs", "{duration: 2}"], ["--env-kwargs", "not valid JSON"]),
    (["--env-kwargs", "[2]"], ["--env-kwargs", "JSON object"]),
    (["--env-kwargs", '{"durration": 20}'], ["durration", "duration", "allowed"]),
    (["--env", "alignenv/Nope-v0"], ["--env='alignenv/Nope-v0'", ENV_ID]),
])
def test_evaluate_refuses_before_flying(argv: list[str], names: list[str], no_flying: None,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["evaluate", "--policy", "baseline:s_turn", "--episodes", "1", "--no-progress",
               *argv])
    assert rc == 2
    line = _one_error_line(capsys.readouterr().err, "evaluate")
    for n in names:
        assert n in line


def test_unknown_policy_names_list_the_valid_ones(
        no_flying: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", "--policies", "baseline:s_turn", "baseline:sturn", "--out",
                 str(tmp_path / "c")]) == 2
    line = _one_error_line(capsys.readouterr().err, "compare")
    assert "'sturn'" in line and all(n in line for n in BASELINE_NAMES)
    assert not (tmp_path / "c").exists()


def test_second_policy_is_checked_before_the_first_flies(
        no_flying: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", "--policies", "baseline:s_turn", "baseline:wing_rock?freq=1",
                 "--env-kwargs", SHORT, "--out", str(tmp_path / "c")]) == 2
    line = _one_error_line(capsys.readouterr().err, "compare")
    assert "freq" in line and "frequency" in line
    assert not (tmp_path / "c").exists()


def test_check_run_args() -> None:
    runner.check_run_args(np.int64(3), 0, (2e-3, np.float64(1e-3)))
    for kw, field in (({"episodes": True}, "--episodes"), ({"episodes": 2.0}, "--episodes"),
                      ({"seed": -3}, "--seed"), ({"thresholds": ()}, "--thresholds"),
                      ({"thresholds": (0.0,)}, "--thresholds"),
                      ({"thresholds": (float("nan"),)}, "--thresholds")):
        args: dict[str, Any] = {"episodes": 1, "seed": 0, "thresholds": (1e-3,), **kw}
        with pytest.raises(ConfigError, match=field):
            runner.check_run_args(**args)


# ------------------------------------------------------------------ outputs
def test_existing_report_needs_overwrite_and_a_failed_write_goes_to_the_fallback(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rep"
    base = ["evaluate", "--policy", "baseline:s_turn", "--episodes", "1", "--env-kwargs",
            SHORT, "--no-progress", "--out", str(out)]
    assert main(base) == 0
    first = json.loads((out / "report.json").read_text())
    assert (out / "report.md").is_file() and len(first["episodes"]) == 1
    capsys.readouterr()

    # an existing report is refused before anything flies, naming --overwrite
    real_fly = workers.fly_chunk
    monkeypatch.setattr(workers, "fly_chunk", lambda *a, **k: pytest.fail("flew"))
    assert main(base) == 2
    assert "--overwrite" in _one_error_line(capsys.readouterr().err, "evaluate")
    assert main([*base[:-2], "--json", str(out / "report.json")]) == 2
    assert "--json=" in capsys.readouterr().err
    monkeypatch.setattr(workers, "fly_chunk", real_fly)

    # with --overwrite it runs; the report directory cannot be written after the work,
    # so it lands in the fallback directory, and the JSON (written first) where asked
    import alignenv.evaluation.report as report

    real_write = report.write_report

    def failing(d: Path, *a: Any, **k: Any) -> dict[str, Path]:
        if Path(d) == out:
            raise PermissionError(13, "Permission denied")
        return real_write(d, *a, **k)

    monkeypatch.setattr(report, "write_report", failing)
    monkeypatch.setenv("ALIGNENV_FALLBACK_DIR", str(tmp_path / "fallback"))
    (out / "report.json").unlink()
    assert main([*base, "--overwrite"]) == 0
    captured = capsys.readouterr()
    assert "warning: cannot write" in captured.err and "fallback" in captured.err
    (saved,) = (tmp_path / "fallback").iterdir()
    assert saved.name.endswith("_rep") and (saved / "report.md").is_file()
    assert json.loads((out / "report.json").read_text())["episodes"] == first["episodes"]


# ------------------------------------------------------------------ models
def test_action_shape_mismatch_names_both_shapes() -> None:
    from gymnasium import spaces

    obs = spaces.Box(-1, 1, (16,), dtype=np.float32)
    model = types.SimpleNamespace(observation_space=obs,
                                  action_space=spaces.Box(-1, 1, (3,), dtype=np.float32))
    env = types.SimpleNamespace(observation_space=obs,
                                action_space=spaces.Box(-1, 1, (4,), dtype=np.float32),
                                spec=types.SimpleNamespace(id="alignenv/TransferAlignStick-v0"))
    with pytest.raises(PolicyLoadError) as exc:
        check_spaces(model, env, "m.zip")
    msg = str(exc.value)
    assert "m.zip" in msg and "actions of shape (3,)" in msg and "(4,)" in msg
    assert "TransferAlignStick-v0" in msg
    model.action_space = env.action_space
    check_spaces(model, env, "m.zip")  # matching spaces pass
    model.observation_space = spaces.Box(-1, 1, (12,), dtype=np.float32)
    with pytest.raises(PolicyLoadError, match=r"observations of shape \(12,\)"):
        check_spaces(model, env, "m.zip")


def test_baseline_on_the_stick_env_is_refused_before_flying(
        no_flying: None, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--policy", "baseline:s_turn", "--env",
                 "alignenv/TransferAlignStick-v0", "--env-kwargs", SHORT]) == 2
    assert "'stick'" in _one_error_line(capsys.readouterr().err, "evaluate")


# ------------------------------------------------------------------ theory
@pytest.mark.parametrize("flag, value, allowed", [
    ("--alpha-sa", "-1", ">= 0 mrad"), ("--bias-ug", "-5", ">= 0 micro-g"),
    ("--magnitude-g", "0", "> 0 g"), ("--latitude", "-90", "(-90, 90) deg"),
    ("--theta", "180", "(0, 180) deg"), ("--checkpoints", "0", ">= 1"),
    ("--speed", "nan", ">= 0 m/s"), ("--triad", "0,0,0", "'center', 'axis'"),
])
def test_theory_refuses_out_of_range_flags(flag: str, value: str, allowed: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["theory", flag, value]) == 2
    captured = capsys.readouterr()
    line = _one_error_line(captured.err, "theory")
    assert f"{flag}=" in line and allowed in line and captured.out == ""


def test_theory_defaults_pass_the_checks() -> None:
    import argparse

    from alignenv.theory import cli as tcli

    p = argparse.ArgumentParser()
    tcli.add_parser(p.add_subparsers())
    tcli.check_args(p.parse_args(["theory"]))
    assert gym.spec(ENV_ID).entry_point == "alignenv.envs.transfer_align:TransferAlignEnv"
