"""Smoke runs of the benchmarks (issues 8, 14, 18): they run and write their JSON keys; no
timing thresholds.

Every run here writes into ``tmp_path``; by default the scripts write to the git-ignored
``reports/benchmarks/`` (issue 14), checked before they measure anything.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_env.py"


def _documented(doc: str, keys: Iterable[str]) -> None:
    for key in keys:
        assert f"``{key}``" in doc, key


def test_bench_env_quick_writes_json(tmp_path: Path) -> None:
    """Issue 14: one --quick run measures every part and writes its documented JSON keys."""
    pytest.importorskip("stable_baselines3")
    from alignenv.envs import ENV_IDS

    out = tmp_path / "bench.json"
    out.write_text("an older run\n")  # replaced only because of --overwrite
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out),
                           "--overwrite"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "overhead ratio" in proc.stdout and "do-nothing VecEnv" in proc.stdout
    assert f"wrote {out}" in proc.stdout
    r = json.loads(out.read_text())
    # every key of the JSON is documented in the script's docstring
    doc = ast.get_docstring(ast.parse(SCRIPT.read_text())) or ""
    entries = [e for by_n in r["overhead"].values() for e in by_n.values()]
    _documented(doc, (*r, *r["machine"], *r["memory"], *(k for e in entries for k in e)))
    assert r["quick"] is True and r["evaluation"] is None and r["eval_wall_s"] is None
    assert r["ids"] == list(ENV_IDS) and set(r["overhead"]) == set(ENV_IDS)
    assert set(r["overhead_ratio"]) == set(ENV_IDS)
    assert r["overhead_ratio_max"] == max(r["overhead_ratio"].values()) > 0
    for by_n in r["overhead"].values():
        assert list(by_n) == [str(n) for n in r["n_values"]]
        for e in by_n.values():
            assert len(e["ratio_runs"]) == r["repeats"] and e["ratio"] > 0
            assert e["raw_us_per_aircraft_step"]["median"] > 0
            assert e["env_us_per_aircraft_step"]["min"] > 0 and e["clean_calls"] > 0
    for key in ("cpu", "cores", "python", "numpy", "jsbsim", "loadavg_at_end"):
        assert key in r["machine"], key
    assert r["ppo_steps_per_s"] > 0 and r["ppo_null_steps_per_s"] > 0
    # the env's share of PPO training: positive, and less than the whole time per step
    assert 0 < r["ppo_env_ms_per_step"]["median"] < 1e3 / r["ppo_steps_per_s_runs"]["min"]
    m = r["memory"]
    assert m["method"].startswith("RSS") and len(m["rss_mb_by_n"]) == 2
    assert r["memory_per_aircraft_mb"] == m["per_aircraft_mb"]
    assert m["episodes"] == 10 and len(m["trace_mb"]) >= 2


def test_bench_env_counts_autoreset_calls_apart() -> None:
    """A step call that auto-resets a slot is timed apart and left out of the ratio."""
    import gymnasium as gym

    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        spec = importlib.util.spec_from_file_location("bench_env", SCRIPT)
        assert spec is not None and spec.loader is not None
        bench = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(bench)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    mode = bench.default_vectorization()
    venv = bench.make_vector_env("alignenv/TransferAlign-v0", 2, mode, duration=0.6)
    stepper = bench.VecStepper(venv, seed=3)
    next_step = venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert stepper.next_step == next_step
    r = stepper.run(8)  # 3 steps per episode: both slots end at calls 3 and 7
    venv.close()
    if next_step:  # ... and are reset in calls 4 and 8
        assert r["clean_calls"] == 6 and r["slot_resets"] == 4
    assert len(r["autoreset_times"]) + r["clean_calls"] == 8
    assert r["slot_resets"] == 2 * len(r["autoreset_times"])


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


def test_profile_step_writes_its_layers(tmp_path: Path) -> None:
    """Issue 14: the batched profile (vector env by layer) runs and writes documented keys."""
    script = ROOT / "benchmarks" / "profile_step.py"
    out = tmp_path / "profile.json"
    proc = subprocess.run([sys.executable, str(script), "--n", "2", "--steps", "3", "--out",
                           str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(out.read_text())
    doc = ast.get_docstring(ast.parse(script.read_text())) or ""
    _documented(doc, (*r, *r["top"][0]))
    assert r["num_envs"] == 2 and r["env_us_per_aircraft_step"] > 0
    assert abs(sum(v["share"] for v in r["layers"].values()) - 1.0) < 1e-9
    assert any(k.startswith("alignenv.") for k in r["layers"])
