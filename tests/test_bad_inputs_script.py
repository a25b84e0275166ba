"""scripts/check_bad_inputs.py: every bad input of issue 19 is refused as documented.

Each fast case of the script is one test here (the slow ones, > 5 s, run with the
script itself: ``.venv/bin/python scripts/check_bad_inputs.py``).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "check_bad_inputs.py"
_spec = importlib.util.spec_from_file_location("check_bad_inputs", SCRIPT)
assert _spec is not None and _spec.loader is not None
bad_inputs = importlib.util.module_from_spec(_spec)
sys.modules["check_bad_inputs"] = bad_inputs
_spec.loader.exec_module(bad_inputs)

FAST = [c for c in bad_inputs.CASES if not c.slow]


def test_every_input_of_the_issue_has_a_case() -> None:
    names = {c.name for c in bad_inputs.CASES}
    for needed in ("evaluate --out /etc/passwd", "evaluate --env-kwargs typo",
                   "gym.make(reward={'foo': 1})", "gym.make(duration='60')",
                   "train.py --set hyperparams.learning_rate=-1",
                   "train.py --set hyperparams.lr=1e-4", "train.py --set env_kwargs.duration=-5",
                   "alignenv run (removed)", "evaluate --thresholds -1", "theory --alpha-sa -1",
                   "env.step after truncation", "env.step after a failed reset",
                   "env.reset(options={'heading': 90})", "out-of-range action reported in info",
                   "env.step('left')", "env.reset(options=[1, 2])",
                   "evaluate 3-action model on the 4-action Stick env"):
        assert needed in names
    assert any(n.startswith("fly --plot") for n in names)


@pytest.mark.parametrize("case", FAST, ids=[c.name for c in FAST])
def test_case(case: object) -> None:
    result = bad_inputs.run_case(case)
    assert result.ok, result.detail


def test_script_prints_a_table_and_the_count() -> None:
    proc = subprocess.run([sys.executable, str(SCRIPT), "--fast", "-k", "theory"],
                          capture_output=True, text=True, timeout=120)
    lines = proc.stdout.strip().splitlines()
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert lines[0].startswith("case") and len(lines) == 5
    assert lines[-1] == "3 passed, 0 failed"
