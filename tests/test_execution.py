"""Execution backends (alignenv.execution) and evaluate/compare on them: the same seeds give
the same results on serial, local and Ray with any worker count and chunk size (exact
equality), the seam's order and errors, a Ray worker killed mid-evaluation, and Ctrl-C.

One local Ray instance (2 CPUs, loopback only) serves the whole module (fixture ``ray_be``).
The test of a bad address runs first, before that instance exists (RayBackend joins an
instance that is already up whatever the address).
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from alignenv.cli import main
from alignenv.errors import ConfigError
from alignenv.evaluation import workers as wk
from alignenv.evaluation.episodes import EpisodeResult
from alignenv.evaluation.export import npz_arrays
from alignenv.evaluation.policies import parse_policy
from alignenv.evaluation.runner import (
    MAX_CHUNK,
    EvaluationInterrupted,
    default_chunk_size,
    run_policies,
)
from alignenv.execution import Backend, LocalBackend, chunked, make_backend

ENV_ID = "alignenv/TransferAlign-v0"
KW = {"duration": 4.0}
POLICIES = ["baseline:s_turn", "baseline:wing_rock"]
EPISODES = 6


# ------------------------------------------------------------------ helpers
def _same(a: Any, b: Any) -> bool:
    """Exact equality, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def assert_identical(x: list[EpisodeResult], y: list[EpisodeResult]) -> None:
    assert [e.seed for e in x] == [e.seed for e in y]
    for a, b in zip(x, y, strict=True):
        da, db = a.to_dict(), b.to_dict()
        assert da.keys() == db.keys()
        for k in da:
            assert _same(da[k], db[k]), (a.seed, k, da[k], db[k])
        assert a.series.keys() == b.series.keys()
        for k in a.series:
            np.testing.assert_array_equal(a.series[k], b.series[k], err_msg=k, strict=True)
        assert (a.recording is None) == (b.recording is None)
        if a.recording is not None:
            ra, rb = npz_arrays(a.recording), npz_arrays(b.recording)
            assert ra.keys() == rb.keys()
            for k in ra:
                if k not in ("meta", "alignenv_version"):
                    np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)


def _evaluate(backend: str | Backend, **kw: Any) -> dict[str, Any]:
    data, results = run_policies(POLICIES, env_kwargs=KW, episodes=EPISODES, progress=False,
                                 record_episodes=2, backend=backend, **kw)
    return {"data": data, "results": results}


@pytest.fixture(scope="module")
def reference() -> dict[str, Any]:
    return _evaluate("serial", chunk_size=EPISODES)  # one task per policy, this process


def assert_same_run(run: dict[str, Any], ref: dict[str, Any]) -> None:
    assert list(run["results"]) == list(ref["results"]) == ["s_turn", "wing_rock"]
    for name, (eps, summ) in ref["results"].items():
        assert_identical(run["results"][name][0], eps)
        assert json.dumps(run["results"][name][1]) == json.dumps(summ)
    assert json.dumps(run["data"]) == json.dumps(ref["data"])


# ------------------------------------------------------------------ the seam, no Ray yet
def test_bad_backend_arguments_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"--backend='spark' is invalid; allowed: serial, "
                                          r"local, ray"):
        make_backend("spark")
    for w in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match=r"--workers=.* allowed: an integer >= 1"):
            make_backend("local", w)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"--ray-address='auto' is only for --backend ray"):
        make_backend("local", 2, "auto")
    with pytest.raises(ConfigError, match=r"chunk size=0 is invalid"):
        chunked([1, 2], 0)
    assert chunked(list(range(5)), 2) == [[0, 1], [2, 3], [4]]
    assert chunked([], 3) == []


@pytest.mark.parametrize("argv, field", [
    (["--backend", "spark"], "--backend='spark'"),
    (["--workers", "0"], "--workers=0"),
    (["--ray-address", "ray://127.0.0.1:10001"], "--ray-address="),
    (["--chunk-size", "0"], "--chunk-size=0"),
])
def test_cli_refuses_backend_options_before_flying(argv: list[str], field: str, capsys,
                                                   monkeypatch) -> None:
    from alignenv.evaluation import runner

    def no_run(*a: Any, **k: Any) -> None:  # pragma: no cover - must not be reached
        raise AssertionError("flew before the backend options were checked")

    monkeypatch.setattr(runner, "run_policies", no_run)
    rc = main(["evaluate", "--policy", "baseline:s_turn", "--episodes", "1", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and field in err, err
    assert err.startswith("alignenv evaluate: error: ")


def test_bad_ray_address_is_one_line_naming_it(capsys) -> None:
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized(), "runs before the module's Ray instance starts"
    t0 = time.perf_counter()
    rc = main(["evaluate", "--policy", "baseline:s_turn", "--episodes", "1", "--env-kwargs",
               json.dumps(KW), "--backend", "ray", "--ray-address", "no-such-host",
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert "--ray-address='no-such-host': cannot connect to a Ray cluster there" in err
    assert time.perf_counter() - t0 < 15
    assert not ray.is_initialized()


@pytest.mark.parametrize("address", ["127.0.0.1:1", "ray://127.0.0.1:1"])
def test_unreachable_ray_address_is_refused_at_once_with_its_name(address: str) -> None:
    """Nothing listens on port 1: the probe refuses it before Ray retries it for minutes
    (the GCS form hung > 40 s and the client form took 30 s before the probe)."""
    ray = pytest.importorskip("ray")
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=rf"--ray-address='{re.escape(address)}': nothing "
                                          r"answers at 127\.0\.0\.1:1"):
        make_backend("ray", 1, address)
    assert time.perf_counter() - t0 < 10
    assert not ray.is_initialized()


def _slow_square(x: int) -> int:
    time.sleep(0.05 * (4 - x))  # later items finish first
    return x * x


def _sleep(x: float) -> float:
    time.sleep(x)
    return x


@pytest.mark.parametrize("name", ["serial", "local"])
def test_map_keeps_item_order_and_iterate_yields_every_index(name: str) -> None:
    with make_backend(name, 2) as be:
        assert be.map(_slow_square, range(5)) == [0, 1, 4, 9, 16]
        got = dict(be.iterate(_slow_square, list(range(5))))
    assert got == {i: i * i for i in range(5)}


def test_local_close_after_interrupt_does_not_wait_for_running_tasks() -> None:
    be = make_backend("local", 2)
    assert isinstance(be, LocalBackend)
    it = be.iterate(_sleep, [0.0, 30.0, 30.0])
    assert next(it) == (0, 0.0)
    t0 = time.perf_counter()
    it.close()  # what a KeyboardInterrupt in the loop does
    be.close()
    assert time.perf_counter() - t0 < 5


def test_default_chunk_size() -> None:
    assert default_chunk_size(6, 2) == 1
    assert default_chunk_size(100, 2) == 13
    assert default_chunk_size(1000, 2) == MAX_CHUNK == 16
    assert default_chunk_size(1, 64) == 1


# ------------------------------------------------------------------ same results everywhere
@pytest.mark.parametrize("backend, kw", [
    ("serial", {"chunk_size": 1}),
    ("serial", {"chunk_size": 4}),
    ("local", {"workers": 2}),
    ("local", {"workers": 2, "chunk_size": 4}),
])
def test_same_results_serial_and_local(backend: str, kw: dict[str, Any],
                                       reference: dict[str, Any]) -> None:
    assert_same_run(_evaluate(backend, **kw), reference)


@pytest.fixture(scope="module")
def ray_be():
    ray = pytest.importorskip("ray")
    from ray import cloudpickle  # Ray's own copy pickles the tasks

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the wrappers below
    be = make_backend("ray", 2)
    assert ray.is_initialized() and be.workers == 2
    yield be
    be.close()
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert not ray.is_initialized()


@pytest.mark.parametrize("chunk_size", [None, 4, EPISODES])
def test_same_results_on_ray(ray_be: Backend, chunk_size: int | None,
                             reference: dict[str, Any]) -> None:
    assert_same_run(_evaluate(ray_be, chunk_size=chunk_size), reference)


def test_seam_order_on_ray(ray_be: Backend) -> None:
    assert ray_be.map(_slow_square, range(5)) == [0, 1, 4, 9, 16]


def _die_once(item: tuple[str, wk.Chunk]) -> list[EpisodeResult]:
    """Kill this worker process the first time it is given seed 100_003 (marker absent)."""
    marker, chunk = item
    if 100_003 in chunk.seeds and not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os._exit(1)
    return wk.fly_chunk(chunk)


def test_killed_ray_worker_is_retried_every_seed_once(ray_be: Backend, tmp_path: Path,
                                                      reference: dict[str, Any]) -> None:
    marker = tmp_path / "killed"
    spec = parse_policy(POLICIES[0])
    chunks = [wk.Chunk(ENV_ID, wk.kwargs_json(KW), spec, tuple(part), (2e-3, 1e-3, 5e-4, 4e-4))
              for part in chunked(list(range(100_000, 100_000 + EPISODES)), 2)]
    out = ray_be.map(_die_once, [(str(marker), c) for c in chunks])
    assert marker.exists()  # a worker did die
    flat = [e for part in out for e in part]
    assert [e.seed for e in flat] == list(range(100_000, 100_000 + EPISODES))
    ref = [e for e in reference["results"]["s_turn"][0]]
    for e in ref:
        e_no_rec = EpisodeResult(**{**e.__dict__, "recording": None})
        assert_identical([flat[ref.index(e)]], [e_no_rec])


# ------------------------------------------------------------------ Ctrl-C
def _interrupt_after(monkeypatch, k: int) -> None:
    """Ctrl-C once *k* episodes are finished: a single-env episode is interrupted when it
    would be episode k + 1, a vector-env batch when it would take the count past k (a batch
    finishes as a whole, so its episodes are lost together)."""
    real_one, real_batch = wk.run_episode, wk.run_episodes
    calls = {"n": 0}

    def one(*a: Any, **kw: Any) -> EpisodeResult:
        if calls["n"] >= k:
            raise KeyboardInterrupt
        calls["n"] += 1
        return real_one(*a, **kw)

    def batch(env: Any, policy: Any, seeds: Any, *a: Any, **kw: Any) -> list[EpisodeResult]:
        if calls["n"] + len(seeds) > k:
            raise KeyboardInterrupt
        calls["n"] += len(seeds)
        return real_batch(env, policy, seeds, *a, **kw)

    monkeypatch.setattr(wk, "run_episode", one)
    monkeypatch.setattr(wk, "run_episodes", batch)


def test_ctrl_c_writes_partial_report(monkeypatch, tmp_path: Path, capsys,
                                      reference: dict[str, Any]) -> None:
    # Chunks of 2 fly as batches of 2: interrupted during the 2nd batch, the first's 2
    # episodes are reported.
    _interrupt_after(monkeypatch, 3)
    out = tmp_path / "cmp"
    rc = main(["compare", "--policies", *POLICIES, "--episodes", str(EPISODES),
               "--env-kwargs", json.dumps(KW), "--backend", "serial", "--chunk-size", "2",
               "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 130, err
    assert err.count("\n") == 1 and "interrupted: 2 of 12 episodes finished" in err
    assert str(out / "report.json") in err and '"partial": true' in err
    rep = json.loads((out / "report.json").read_text())
    assert rep["partial"] is True
    assert rep["seeds_done"] == {"s_turn": [100000, 100001], "wing_rock": []}
    assert rep["seeds"] == list(range(100000, 100000 + EPISODES))
    (entry, empty) = rep["policies"]
    ref_eps = reference["data"]["policies"][0]["episodes"][:2]
    assert json.dumps(entry["episodes"]) == json.dumps(ref_eps)
    assert entry["summary"]["n_episodes"] == 2 and empty["episodes"] == []
    assert not (out / "report.md").exists()


def test_ctrl_c_without_output_goes_to_fallback(monkeypatch, tmp_path: Path, capsys) -> None:
    _interrupt_after(monkeypatch, 1)
    monkeypatch.setenv("ALIGNENV_FALLBACK_DIR", str(tmp_path / "fb"))
    rc = main(["evaluate", "--policy", POLICIES[0], "--episodes", "3", "--env-kwargs",
               json.dumps(KW), "--backend", "serial", "--chunk-size", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 130 and err.count("\n") == 1, err
    (path,) = (tmp_path / "fb").iterdir()
    assert path.name.endswith("partial_report.json") and str(path) in err
    rep = json.loads(path.read_text())
    assert rep["partial"] is True and rep["seeds_done"] == {"s_turn": [100000]}
    assert [e["seed"] for e in rep["episodes"]] == [100000]


def test_run_policies_interrupted_carries_the_finished_episodes(monkeypatch) -> None:
    _interrupt_after(monkeypatch, 4)
    with pytest.raises(EvaluationInterrupted) as info:
        run_policies(POLICIES, env_kwargs=KW, episodes=3, progress=False, backend="serial",
                     chunk_size=1)
    exc = info.value
    assert isinstance(exc, KeyboardInterrupt) and (exc.done, exc.total) == (4, 6)
    assert exc.data["seeds_done"] == {"s_turn": [100000, 100001, 100002],
                                      "wing_rock": [100000]}
    assert wk._CACHE == {}  # envs closed


def test_local_workers_fly_a_torch_policy_after_the_parent_loaded_it(tmp_path: Path) -> None:
    """The parent loads the SB3 model (torch) before the pool starts; forked workers
    inherited torch's locks held and hung forever, spawned ones fly (regression)."""
    model = Path(__file__).resolve().parent.parent / "models" / "default"
    cmd = [sys.executable, "-m", "alignenv", "compare", "--policies", str(model),
           "baseline:s_turn", "--env-kwargs", json.dumps({"duration": 2.0}), "--episodes", "4",
           "--workers", "2", "--backend", "local", "--out", str(tmp_path / "out"),
           "--no-progress"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert sorted(data["summary"]) == ["default", "s_turn"]
