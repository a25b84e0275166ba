"""The policy search on the execution backends: one ARS iteration (and its validation)
gives the same bits on serial, local processes and Ray tasks (agents/search.py)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.search import (  # noqa: E402
    Actor,
    Evaluator,
    SearchConfig,
    ars_iteration,
    chunk_size,
    search_backend,
    searched_slice,
)

ENV_ID = "alignenv/TransferAlign-v0"
ENV_KWARGS = {"duration": 3.0, "reward_mode": "final_error"}
CFG = SearchConfig.from_dict({"iterations": 1, "directions": 2, "top": 2, "episodes": 2,
                              "sigma": 0.3, "step": 0.05, "validation_episodes": 2,
                              "validate_every": 1})


def _actor() -> tuple[Actor, np.ndarray]:
    """A small tanh actor (16 -> 8 -> 3) with frozen normalization, random parameters."""
    rng = np.random.default_rng(3)
    shapes = [((8, 16), (8,)), ((3, 8), (3,))]
    actor = Actor(shapes, rng.normal(0.0, 1.0, 16), rng.uniform(0.5, 2.0, 16), 10.0, 1e-8,
                  -np.ones(3), np.ones(3))
    return actor, 0.5 * rng.standard_normal(actor.size)


def _one_iteration(**backend: object) -> tuple[np.ndarray, dict, list]:
    """Iteration 1 from the fixed start, then the validation of the new theta."""
    actor, theta = _actor()
    ev = Evaluator(ENV_ID, ENV_KWARGS, actor, **backend)
    try:
        new, entry = ars_iteration(ev, theta, 1, np.random.default_rng(CFG.seed),
                                   searched_slice(actor, "actor"), CFG)
        val = ev.run([(new, [CFG.validation_seed, CFG.validation_seed + 1], None),
                      (None, [CFG.validation_seed], "s_turn")])
    finally:
        ev.close()
    return new, entry, val


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance (2 CPUs) for the module, started as the search starts it:
    its workers must find ``agents.search`` through the PYTHONPATH it sets."""
    pytest.importorskip("ray")
    before = os.environ.get("PYTHONPATH")
    backend = search_backend("ray", 2)
    try:
        assert os.environ["PYTHONPATH"].split(os.pathsep)[0] == str(ROOT)
        yield backend
    finally:
        backend.close()
        if before is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = before


def test_one_iteration_is_identical_on_serial_local_and_ray(ray_instance):
    serial = _one_iteration(workers=1)
    local = _one_iteration(workers=2, backend_name="local")
    on_ray = _one_iteration(backend=ray_instance)
    joined = _one_iteration(workers=2, backend_name="ray")  # joins the running instance
    theta0 = _actor()[1]
    assert not np.array_equal(serial[0], theta0)  # the step moved theta
    assert serial[1]["train_spread"] > 0.0 and serial[1]["seeds"] == [60000, 60001]
    for other in (local, on_ray, joined):
        assert np.array_equal(other[0], serial[0])  # bit for bit
        assert json.dumps(other[1]) == json.dumps(serial[1])
        assert other[2] == serial[2]
    # the validation: 2 seeds of the candidate, 1 of the baseline, each result complete
    assert [len(c) for c in serial[2]] == [2, 1]
    assert all(np.isfinite(r[1]) for c in serial[2] for r in c)


def test_chunks_cover_the_seeds_in_order():
    assert chunk_size(8, 2) == 4 and chunk_size(2, 2) == 1 and chunk_size(3, 2) == 2
    assert chunk_size(1, 4) == 1
    ev = Evaluator(ENV_ID, ENV_KWARGS, _actor()[0], workers=1)
    assert ev.backend.name == "serial"  # local with one worker: in this process
    ev.close()


def test_backend_keys_are_checked_with_the_search_block():
    assert SearchConfig.from_dict({}).backend == "local"
    assert SearchConfig.from_dict({}).ray_address is None
    cfg = SearchConfig.from_dict({"backend": "ray", "ray_address": "auto"})
    assert (cfg.backend, cfg.ray_address) == ("ray", "auto")
    with pytest.raises(ValueError, match=r"^search.backend='dask'; allowed: serial \| local "
                                         r"\| ray$"):
        SearchConfig.from_dict({"backend": "dask"})
    with pytest.raises(ValueError, match=r"^search.ray_address='auto'; allowed: only with "
                                         r"search.backend 'ray' \(got 'local'\)$"):
        SearchConfig.from_dict({"ray_address": "auto"})
    with pytest.raises(ValueError, match=r"^search.ray_address=3; allowed: null"):
        SearchConfig.from_dict({"backend": "ray", "ray_address": 3})
    with pytest.raises(ValueError, match=r"^search.ray_address=' '; allowed: null"):
        SearchConfig.from_dict({"backend": "ray", "ray_address": " "})


def test_search_backend_puts_the_checkout_on_the_workers_path(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    b = search_backend("local", 1)
    assert b.name == "serial" and os.environ["PYTHONPATH"] == "/elsewhere"
    b.close()


def test_train_flags_override_the_search_block():
    from agents.train import UsageError, _check_config, parse_args

    cfg, _, _, sc = _check_config(parse_args(["--backend", "serial", "--workers", "3"]))
    assert (sc.backend, sc.workers, sc.ray_address) == ("serial", 3, None)
    assert cfg["search"]["backend"] == "serial"  # the resolved config.yaml records it
    sc = _check_config(parse_args(["--backend", "ray", "--ray-address", "auto"]))[3]
    assert (sc.backend, sc.ray_address) == ("ray", "auto")
    assert _check_config(parse_args([]))[3].backend == "local"
    with pytest.raises(UsageError, match=r"^--workers=0 is invalid; allowed: int in \[1, 64\]$"):
        _check_config(parse_args(["--workers", "0"]))
    with pytest.raises(UsageError, match=r"^--ray-address='auto' is only for --backend ray "
                                         r"\(search.backend is 'local'\)$"):
        _check_config(parse_args(["--ray-address", "auto"]))
