#!/usr/bin/env python
"""Run every bad input of issue 19 and check how each is refused.

    .venv/bin/python scripts/check_bad_inputs.py            # every case
    .venv/bin/python scripts/check_bad_inputs.py --fast     # skip the slow ones (> 5 s)
    .venv/bin/python scripts/check_bad_inputs.py --list     # names only
    .venv/bin/python scripts/check_bad_inputs.py -k theory  # cases whose name contains it

Command-line cases (``alignenv ...`` as ``python -m alignenv``, ``agents/train.py``) run
as subprocesses of this interpreter and must exit with status 2, print exactly one line
on stderr, name the field in it (and, where the issue asks, the allowed values), and
leave no half-written output behind.  Env cases (kwargs, reset options, actions, stepping
after the end) run in this process and must raise the expected exception type with a
one-line message naming the field.  The last line is ``N passed, M failed``; the exit
status is 1 if any case fails.  ``tests/test_bad_inputs_script.py`` runs the fast ones.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
ALIGNENV = [PY, "-m", "alignenv"]
TRAIN = [PY, str(ROOT / "agents" / "train.py"), "--config", str(ROOT / "configs" / "ppo.yaml")]
ENV_ID = "alignenv/TransferAlign-v0"
STICK_ID = "alignenv/TransferAlignStick-v0"
#: A refusal "before any work" must come well before one 60-s episode could have flown
#: (15-22 s on this machine); the bound leaves room for a loaded machine.
BEFORE_WORK_S = 10.0


@dataclass
class Result:
    ok: bool
    detail: str
    seconds: float = 0.0


@dataclass
class Case:
    """One bad input: a command line (``argv``) or an in-process env check (``func``)."""

    name: str
    argv: list[str] | None = None
    func: Callable[[Path], Result] | None = None
    names: tuple[str, ...] = ()        # substrings the message must contain
    slow: bool = False                 # > 5 s (e.g. builds a model first)
    before_work: bool = False          # refused within BEFORE_WORK_S
    empty_dir: bool = False            # the {tmp}/out directory must stay empty
    setup: Callable[[Path], object] | None = None


def _format(argv: list[str], tmp: Path) -> list[str]:
    return [a.replace("{tmp}", str(tmp)) for a in argv]


def run_cli(case: Case, tmp: Path) -> Result:
    assert case.argv is not None
    argv = _format(case.argv, tmp)
    out = tmp / "out"
    out.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300,
                              env={**os.environ, "PYTHONWARNINGS": "ignore"})
    except subprocess.TimeoutExpired:
        return Result(False, "timed out after 300 s (not refused before the work)",
                      time.perf_counter() - t0)
    dt = time.perf_counter() - t0
    lines = proc.stderr.splitlines()
    msg = lines[-1] if lines else ""
    problems = []
    if proc.returncode != 2:
        problems.append(f"exit {proc.returncode}, expected 2")
    if len(lines) != 1:
        problems.append(f"{len(lines)} lines on stderr, expected 1"
                        + (" (traceback)" if "Traceback" in proc.stderr else ""))
    missing = [n for n in case.names if n not in proc.stderr]
    if missing:
        problems.append(f"message lacks {missing}")
    if case.before_work and dt > BEFORE_WORK_S:
        problems.append(f"took {dt:.1f} s (> {BEFORE_WORK_S:g} s: not refused before the work)")
    if case.empty_dir and any(out.iterdir()):
        problems.append(f"left {sorted(p.name for p in out.iterdir())} in the output directory")
    return Result(not problems, "; ".join(problems) or msg, dt)


# ------------------------------------------------------------------ env cases
def _make(**kwargs: Any) -> Any:
    import gymnasium as gym

    import alignenv  # noqa: F401 - registers the ids

    return gym.make(ENV_ID, **kwargs)


def _expect_raise(fn: Callable[[], object], exc_type: type[BaseException],
                  names: tuple[str, ...]) -> Result:
    try:
        fn()
    except exc_type as exc:
        msg = str(exc)
        problems = []
        if "\n" in msg.strip():
            problems.append("message is more than one line")
        missing = [n for n in names if n not in msg]
        if missing:
            problems.append(f"message lacks {missing}")
        return Result(not problems, "; ".join(problems)
                      or f"{type(exc).__name__}: {msg}")
    except Exception as exc:  # noqa: BLE001 - the wrong type is what we report
        return Result(False, f"raised {type(exc).__name__} (expected {exc_type.__name__}): "
                             f"{' '.join(str(exc).split())[:200]}")
    return Result(False, f"nothing raised (expected {exc_type.__name__})")


def env_reward_key(tmp: Path) -> Result:
    return _expect_raise(lambda: _make(reward={"foo": 1}), ValueError, ("foo", "allowed"))


def env_duration_str(tmp: Path) -> Result:
    return _expect_raise(lambda: _make(duration="60"), ValueError, ("duration", "allowed"))


def env_kwarg_typo(tmp: Path) -> Result:
    return _expect_raise(lambda: _make(durration=20), ValueError, ("durration", "duration"))


def _reset_env(**kwargs: Any) -> Any:
    env = _make(duration=2.0, **kwargs)
    env.reset(seed=0)
    return env


def env_step_string(tmp: Path) -> Result:
    env = _reset_env()
    return _expect_raise(lambda: env.step("left"), ValueError,
                         ("action", "allowed"))


def env_reset_options_list(tmp: Path) -> Result:
    env = _make(duration=2.0)
    return _expect_raise(lambda: env.reset(seed=0, options=[1, 2]),
                         ValueError, ("options", "allowed"))


def env_reset_heading_90(tmp: Path) -> Result:
    env = _make(duration=2.0)
    return _expect_raise(lambda: env.reset(seed=0, options={"heading": 90}),
                         ValueError, ("heading", "heading_deg"))


def _run_to_end(env: Any) -> None:
    import numpy as np

    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape,
                                                 dtype=np.float32))
        done = term or trunc


def env_step_after_truncation(tmp: Path) -> Result:
    import gymnasium as gym
    import numpy as np

    env = _reset_env()
    _run_to_end(env)
    return _expect_raise(lambda: env.step(np.zeros(3, dtype=np.float32)),
                         gym.error.ResetNeeded, ("reset",))


def env_step_after_failed_reset(tmp: Path) -> Result:
    import gymnasium as gym
    import numpy as np

    env = _reset_env()
    try:
        env.reset(seed=1, options={"heading_deg": 1e9})
    except ValueError:
        pass
    else:
        return Result(False, "reset(options={'heading_deg': 1e9}) was accepted")
    return _expect_raise(lambda: env.step(np.zeros(3, dtype=np.float32)),
                         gym.error.ResetNeeded, ("reset",))


def env_action_clipped(tmp: Path) -> Result:
    import numpy as np

    env = _reset_env()
    try:
        _, _, _, _, info = env.step(np.array([5.0, 0.0, 0.0], dtype=np.float32))
    except Exception as exc:  # noqa: BLE001
        return Result(False, f"step raised {type(exc).__name__}: {exc}")
    clipped = info.get("action_clipped")
    if clipped is None:
        return Result(False, "info has no 'action_clipped' (the clipping is silent)")
    ok = float(np.max(np.abs(np.asarray(clipped, dtype=float)))) > 0
    return Result(ok, f"info['action_clipped'] = {clipped!r}" if ok else
                  f"info['action_clipped'] = {clipped!r} for an action of 5 (expected > 0)")


# ------------------------------------------------------------------ model case
def make_three_action_model(tmp: Path) -> None:
    """A PPO model on the 3-action autopilot env (no training: the shapes are the point)."""
    code = (
        "import sys, gymnasium as gym, alignenv\n"
        "from stable_baselines3 import PPO\n"
        f"env = gym.make({ENV_ID!r}, duration=2.0)\n"
        "PPO('MlpPolicy', env, n_steps=16, batch_size=16, device='cpu').save(sys.argv[1])\n")
    subprocess.run([PY, "-c", code, str(tmp / "three_actions.zip")], check=True, cwd=ROOT,
                   capture_output=True)


def _touch(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("")


EV = [*ALIGNENV, "evaluate", "--policy", "baseline:s_turn", "--episodes", "1", "--no-progress"]

CASES: list[Case] = [
    # -- outputs checked before the work
    Case("evaluate --out /etc/passwd", [*EV, "--out", "/etc/passwd"], names=("--out",
         "/etc/passwd"), before_work=True),
    Case("evaluate --out existing report", [*EV, "--out", "{tmp}/rep"],
         names=("--out", "report.md", "--overwrite"), before_work=True,
         setup=lambda t: _touch(t / "rep" / "report.md")),
    Case("evaluate --json existing file", [*EV, "--json", "{tmp}/exists.json"],
         names=("--json", "--overwrite"), before_work=True,
         setup=lambda t: _touch(t / "exists.json")),
    # The issue's /nonexistent/dir/f.png can be created when run as root; a directory
    # under a regular file cannot be created by anyone.
    Case("fly --plot under a regular file", [*ALIGNENV, "fly", "--plot",
         "{tmp}/a_file/dir/f.png", "--duration", "2"], names=("--plot", "a_file"),
         before_work=True, setup=lambda t: _touch(t / "a_file")),
    Case("fly --plot existing file", [*ALIGNENV, "fly", "--plot", "{tmp}/f.png",
         "--duration", "2"], names=("--plot", "--overwrite"), before_work=True,
         setup=lambda t: _touch(t / "f.png")),
    # -- evaluate / compare options
    Case("evaluate --env-kwargs typo", [*EV, "--env-kwargs", '{"durration": 20}'],
         names=("durration", "duration", "allowed"), before_work=True),
    Case("evaluate --env-kwargs bad JSON", [*EV, "--env-kwargs", "{duration: 20}"],
         names=("--env-kwargs", "JSON"), before_work=True),
    Case("evaluate --env-kwargs not an object", [*EV, "--env-kwargs", "[20]"],
         names=("--env-kwargs", "object"), before_work=True),
    Case("evaluate --env-kwargs duration=-5", [*EV, "--env-kwargs", '{"duration": -5}'],
         names=("duration", "allowed"), before_work=True),
    Case("evaluate --thresholds -1", [*EV, "--thresholds", "-1"],
         names=("--thresholds", "0 < RAD < 1"), before_work=True),
    Case("evaluate --thresholds nan", [*EV, "--thresholds", "nan"],
         names=("--thresholds", "finite"), before_work=True),
    Case("evaluate --episodes 0", [*EV, "--episodes", "0"], names=("--episodes", ">= 1"),
         before_work=True),
    Case("evaluate --seed -1", [*EV, "--seed", "-1"], names=("--seed", ">= 0"),
         before_work=True),
    Case("evaluate unknown baseline", [*ALIGNENV, "evaluate", "--policy", "baseline:s-turn",
         "--episodes", "1"], names=("s-turn", "s_turn", "straight_and_level"),
         before_work=True),
    Case("evaluate unknown baseline parameter", [*ALIGNENV, "evaluate", "--policy",
         "baseline:s_turn?banking=1", "--episodes", "1"], names=("banking", "bank"),
         before_work=True),
    Case("evaluate missing model file", [*ALIGNENV, "evaluate", "--policy",
         "{tmp}/nothing.zip", "--episodes", "1"], names=("nothing.zip",), before_work=True),
    Case("evaluate unknown env id", [*EV, "--env", "alignenv/TransferAlign-v9"],
         names=("--env", "alignenv/TransferAlign-v0"), before_work=True),
    Case("compare --out /etc/passwd", [*ALIGNENV, "compare", "--policies",
         "baseline:s_turn", "baseline:wing_rock", "--episodes", "1", "--out", "/etc/passwd"],
         names=("--out",), before_work=True),
    Case("evaluate 3-action model on the 4-action Stick env", [
         *ALIGNENV, "evaluate", "--policy", "{tmp}/three_actions.zip", "--env", STICK_ID,
         "--episodes", "1", "--no-progress"], names=("(3,)", "(4,)", "actions"),
         before_work=True, slow=True, setup=make_three_action_model),
    # -- the stale sub-command and the theory flags
    Case("alignenv run (removed)", [*ALIGNENV, "run"], names=("run", "evaluate")),
    Case("theory --alpha-sa -1", [*ALIGNENV, "theory", "--alpha-sa", "-1"],
         names=("--alpha-sa", ">= 0")),
    Case("theory --latitude 90", [*ALIGNENV, "theory", "--latitude", "90"],
         names=("--latitude", "(-90, 90)")),
    Case("theory --triad 1,2", [*ALIGNENV, "theory", "--triad", "1,2"], names=("--triad",)),
    # -- training configuration, refused before any directory, worker or training
    Case("train.py --set hyperparams.learning_rate=-1", [
         *TRAIN, "--set", "hyperparams.learning_rate=-1", "--out", "{tmp}/out"],
         names=("learning_rate",), before_work=True, empty_dir=True),
    Case("train.py --set hyperparams.lr=1e-4", [
         *TRAIN, "--set", "hyperparams.lr=1e-4", "--out", "{tmp}/out"],
         names=("lr", "learning_rate"), before_work=True, empty_dir=True),
    Case("train.py --set env_kwargs.duration=-5", [
         *TRAIN, "--set", "env_kwargs.duration=-5", "--out", "{tmp}/out"],
         names=("duration",), before_work=True, empty_dir=True, slow=True),
    # -- the env itself (in this process)
    Case("gym.make(reward={'foo': 1})", func=env_reward_key),
    Case("gym.make(duration='60')", func=env_duration_str),
    Case("gym.make(durration=20)", func=env_kwarg_typo),
    Case("env.step('left')", func=env_step_string),
    Case("env.reset(options=[1, 2])", func=env_reset_options_list),
    Case("env.reset(options={'heading': 90})", func=env_reset_heading_90),
    Case("env.step after truncation", func=env_step_after_truncation),
    Case("env.step after a failed reset", func=env_step_after_failed_reset),
    Case("out-of-range action reported in info", func=env_action_clipped),
]


def run_case(case: Case, tmp: Path | None = None) -> Result:
    """Run one case in a fresh temporary directory (or *tmp*)."""
    with tempfile.TemporaryDirectory(prefix="bad_inputs_") as d:
        t = Path(tmp or d)
        if case.setup is not None:
            case.setup(t)
        if case.argv is not None:
            return run_cli(case, t)
        assert case.func is not None
        t0 = time.perf_counter()
        r = case.func(t)
        r.seconds = time.perf_counter() - t0
        return r


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fast", action="store_true", help="skip the cases marked slow (> 5 s)")
    p.add_argument("-k", default=None, metavar="TEXT", help="only cases whose name has TEXT")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the results here")
    args = p.parse_args(argv)
    cases = [c for c in CASES if not (args.fast and c.slow)
             and (args.k is None or args.k.lower() in c.name.lower())]
    if args.list:
        for c in cases:
            print(f"{c.name}{'  (slow)' if c.slow else ''}")
        return 0
    width = max(len(c.name) for c in cases)
    print(f"{'case':<{width}}  result   time  message / problem")
    rows = []
    for c in cases:
        try:
            r = run_case(c)
        except Exception as exc:  # a crash of the case is a failure of the case, not of the run
            r = Result(False, f"crashed: {type(exc).__name__}: {exc}")
        rows.append({"case": c.name, "ok": r.ok, "seconds": round(r.seconds, 2),
                     "detail": r.detail})
        print(f"{c.name:<{width}}  {'pass' if r.ok else 'FAIL':<6} {r.seconds:5.1f}s  "
              f"{' '.join(r.detail.split())[:160]}", flush=True)
    n_fail = sum(not r["ok"] for r in rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    print(f"{len(rows) - n_fail} passed, {n_fail} failed")
    return 1 if n_fail else 0


if __name__ == "__main__":
    sys.exit(main())
