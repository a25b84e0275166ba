"""Smoke run of the benchmark (issue 8): it runs and writes its JSON keys; no timing thresholds.

Every run here writes into ``tmp_path``; by default the scripts write to the git-ignored
``reports/benchmarks/`` (issue 14), checked before they measure anything.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_env.py"


def test_bench_env_quick_writes_json(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "bench.json"
    out.write_text("an older run\n")  # replaced only because of --overwrite
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out),
                           "--overwrite"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "overhead ratio" in proc.stdout
    assert f"wrote {out}" in proc.stdout
    r = json.loads(out.read_text())
    # issue 14: every key of the JSON is documented in the script's docstring
    doc = ast.get_docstring(ast.parse(SCRIPT.read_text())) or ""
    for key in (*r, *r["machine"], *r["memory"]):
        assert f"``{key}``" in doc, key
    for key in ("overhead_ratio", "reset_ms", "ppo_steps_per_s", "memory", "memory_growth_mb",
                "machine", "raw_ms_per_agent_step", "env_step_ms"):
        assert key in r, key
    for key in ("cpu", "cores", "python", "numpy", "jsbsim"):
        assert key in r["machine"], key
    assert r["overhead_ratio"] > 0 and r["reset_ms"] > 0 and r["ppo_steps_per_s"] > 0
    assert r["memory"]["method"].startswith("RSS")


def test_bench_env_reports_the_floors(tmp_path: Path) -> None:
    """Round 5: the flight-alone floor and SB3's do-nothing-env ceiling are in the JSON."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out",
                           str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(out.read_text())
    assert len(r["floor_ratio_runs"]) == r["repeats"]
    assert r["floor_ratio"] > 0 and r["floor_ms_per_agent_step"]["median"] > 0
    assert r["ppo_null_steps_per_s"] > 0
    # the env's share of PPO training: positive, and less than the whole time per step
    share = r["ppo_env_ms_per_step"]["median"]
    assert 0 < share < 1e3 / r["ppo_steps_per_s"]
    assert "floor ratio" in proc.stdout and "do-nothing env" in proc.stdout


def test_bench_env_refuses_an_existing_out_before_measuring(tmp_path: Path) -> None:
    """An existing --out without --overwrite: exit 2, one line naming --out, file untouched."""
    out = tmp_path / "bench.json"
    out.write_text("keep\n")
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bench_env.py: error: --out="), proc.stderr
    assert "--overwrite" in lines[0]
    assert proc.stdout == "" and out.read_text() == "keep\n"


def test_default_output_is_under_the_ignored_reports_dir() -> None:
    """The default result files are time-stamped under reports/benchmarks/, which git ignores."""
    spec = importlib.util.spec_from_file_location("_reports", ROOT / "benchmarks" / "_reports.py")
    assert spec is not None and spec.loader is not None
    reports = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reports)
    path = reports.default_out("bench_env", quick=True)
    assert path.parent == ROOT / "reports" / "benchmarks"
    assert path.name.startswith("bench_env_quick_") and path.suffix == ".json"
    assert "/reports/" in (ROOT / ".gitignore").read_text().split()


def test_bench_backends_quick(tmp_path: Path) -> None:
    """Issue 18: the backends benchmark in --quick mode (2 s episodes) runs every part on
    serial, local and a local Ray instance, finds no episode differing between local and
    Ray, and writes the documented keys; no timing thresholds."""
    pytest.importorskip("ray")
    script = ROOT / "benchmarks" / "bench_backends.py"
    out = tmp_path / "backends.json"
    proc = subprocess.run([sys.executable, str(script), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"wrote {out}" in proc.stdout
    r = json.loads(out.read_text())
    doc = ast.get_docstring(ast.parse(script.read_text())) or ""
    h = r["headline"]
    rows = [*r["scaling"], *r["projection"]]
    nested = [*r["machine"], *h, *r["startup"]["ray2"], *r["overhead"]["ray2"]]
    for key in (*r, *nested, *(k for row in rows for k in row)):
        assert f"``{key}``" in doc, key
    assert r["quick"] is True and r["env_kwargs"] == {"duration": 2.0}
    assert set(r["overhead"]) == set(r["startup"]) == {"serial", "local1", "local2", "ray1",
                                                       "ray2"}
    assert h["mismatches"] == h["record_mismatches"] == 0 and h["compared"] == h["episodes"] == 8
    assert h["local_s"] > 0 and h["ray_s"] > 0 and h["ratio"] > 0
    runs = {(s["backend"], s["workers"], s["chunk"]) for s in r["scaling"]}
    assert {("serial", 1)} | {(b, w) for b in ("local", "ray") for w in (1, 2)} == {
        (b, w) for b, w, _c in runs}
    assert all((b, w, c) in runs for b in ("local", "ray") for w in (1, 2)
               for c in (1, r["max_chunk"]))
    assert all(s["episodes_per_s"] > 0 and s["model_s"] > 0 for s in r["scaling"])
    assert r["t_episode_s"] > 0 and r["result_bytes_per_episode"] > 0
    assert {p["episodes"] for p in r["projection"]} == {1_000, 10_000}
