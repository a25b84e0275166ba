"""Tune the baselines' parameters by a small grid sweep on alignenv/TransferAlign-v0.

Each configuration flies the same tuning seeds (default 90000..90007: disjoint
from the training seeds, which start at 0, and from the evaluation seeds,
which start at 100000); the score is the RMS final true whole-angle
misalignment over the seeds.  A configuration with any envelope violation or
termination is not eligible.  The eligible configuration with the lowest
score is the tuned default (the dataclass field defaults in
``alignenv.baselines``); the output is recorded in ``docs/baselines.md``.

    python studies/tune_baselines.py                      # all baselines, ~15 min on 2 cores
    python studies/tune_baselines.py --only wing_rock --seeds 4 --duration 20
    python studies/tune_baselines.py --backend ray --workers 2   # Ray Tune, local instance
    python studies/tune_baselines.py --tune --ray-address auto   # Ray Tune on a cluster

``--backend serial|local`` (default ``local``, ``--workers`` processes) maps the
configurations over ``alignenv.execution``; ``--backend ray`` (or ``--tune``) runs each
configuration as a Ray Tune trial (``ray.tune.Tuner``, a grid search over the same
configurations) on a local Ray instance of ``--workers`` CPUs or the cluster at
``--ray-address``.  Every trial flies the same tuning seeds, so the scores, the tables
and ``--json`` are the same on every backend (only ``s/episode``, a wall time, differs).
Tune's own files go to ``--tune-dir`` (default: a temporary directory, removed).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ENV_ID = "alignenv/TransferAlign-v0"
D = math.radians


def grid(**axes: list[Any]) -> list[dict[str, Any]]:
    keys = list(axes)
    return [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*axes.values())]


GRIDS: dict[str, list[dict[str, Any]]] = {
    "straight_and_level": [{}],
    "coordinated_turn": grid(bank=[D(15), D(30), D(45), D(60)]),
    "s_turn": grid(bank=[D(30), D(45), D(60)], period=[10.0, 20.0, 40.0]),
    "wing_rock": grid(amplitude=[D(10), D(20), D(30), D(45)], frequency=[0.1, 0.25, 0.5]),
    "pull_up_push_over": grid(high=[2.0, 2.5, 3.5], low=[0.2, 0.5], period=[6.0, 10.0]),
    "speed_change": grid(delta=[-30.0, 30.0], hold=[None, 10.0]),
    "wing_rock_then_turn": grid(amplitude=[D(20), D(30)], frequency=[0.25, 0.5],
                                rock_time=[5.0, 20.0]),
    "greedy_information": (grid(horizon=[0.4, 1.0, 2.0], criterion=["logdet", "trace"])
                           + [{"horizon": 1.0, "criterion": "logdet",
                               "load_levels": (-0.5, 0.0, 0.5)}]),
}


def run_config(job: tuple[str, dict[str, Any], list[int], float]) -> dict[str, Any]:
    """The scores of one configuration ``(baseline, params, seeds, duration)``."""
    import gymnasium as gym

    import alignenv  # noqa: F401
    from alignenv.baselines import make_baseline
    from alignenv.evaluation import run_episode

    name, params, seeds, duration = job
    env = gym.make(ENV_ID, duration=duration)
    policy = make_baseline(name, env=env, **params)
    t0 = time.perf_counter()
    eps = [run_episode(env, policy, s) for s in seeds]
    env.close()
    finals = np.array([e.final_misalignment for e in eps])
    return {"baseline": name, "params": params,
            "rms_final_misalignment": float(np.sqrt(np.mean(finals**2))),
            "median_final_misalignment": float(np.median(finals)),
            "rms_lipton_reference": float(np.sqrt(np.mean([e.lipton_reference**2
                                                           for e in eps]))),
            "violations": int(sum(e.envelope_violations for e in eps)),
            "terminations": int(sum(e.termination_reason != "time_limit" for e in eps)),
            "seconds_per_episode": (time.perf_counter() - t0) / len(eps)}


def tune_trials(trainable: Callable[[dict[str, Any]], dict[str, Any]],
                configs: list[dict[str, Any]], name: str, storage: Path,
                workers: int | None = None, address: str | None = None,
                cpus_per_trial: float = 1.0, constants: dict[str, Any] | None = None
                ) -> list[dict[str, Any]]:
    """Run ``trainable(config)`` once per entry of *configs* as Ray Tune trials.

    A ``ray.tune.Tuner`` grid search over *configs* (each trial's config is
    ``{"trial": configs[i] plus "index": i, **constants}``); *trainable* returns the
    trial's metrics (flat scalars), which come back in the order of *configs*.  Ray is
    started or joined through :func:`alignenv.execution.make_backend` (a local instance
    of *workers* CPUs, or the cluster at *address*); Tune writes under *storage*/*name*.
    Tune's console output goes to stderr (stdout keeps the study's tables).  A failed
    trial raises ``RuntimeError`` naming its config.
    """
    import contextlib

    import ray.cloudpickle
    from ray import tune

    from alignenv.execution import make_backend

    module = sys.modules[trainable.__module__]
    if module.__name__ != "__main__":  # a study is a script: no worker can import it
        ray.cloudpickle.register_pickle_by_value(module)
    indexed = [{**c, "index": i} for i, c in enumerate(configs)]
    with make_backend("ray", workers, address), contextlib.redirect_stdout(sys.stderr):
        tuner = tune.Tuner(
            tune.with_resources(trainable, {"cpu": cpus_per_trial}),
            param_space={"trial": tune.grid_search(indexed), **(constants or {})},
            tune_config=tune.TuneConfig(
                trial_dirname_creator=lambda t: f"trial_{t.config['trial']['index']:04d}"),
            run_config=tune.RunConfig(name=name, storage_path=str(Path(storage).resolve()),
                                      verbose=0))
        grid = tuner.fit()
        out: list[dict[str, Any] | None] = [None] * len(configs)
        for res in grid:
            cfg = res.config["trial"]
            if res.error is not None:
                raise RuntimeError(f"Ray Tune trial {cfg} failed: {res.error}")
            out[cfg["index"]] = res.metrics
    missing = [configs[i] for i, r in enumerate(out) if r is None]
    if missing:
        raise RuntimeError(f"Ray Tune returned no result for {missing}")
    return [r for r in out if r is not None]


#: what a trial of this study reports (run_config's result less baseline and params)
METRICS = ("rms_final_misalignment", "median_final_misalignment", "rms_lipton_reference",
           "violations", "terminations", "seconds_per_episode")


def tune_trial(config: dict[str, Any]) -> dict[str, Any]:
    """A Ray Tune trial: one configuration on the study's tuning seeds."""
    t = config["trial"]
    res = run_config((t["baseline"], t["params"], list(config["seeds"]),
                      float(config["duration"])))
    return {k: res[k] for k in METRICS}


def run_all(jobs: list[tuple[str, dict[str, Any], list[int], float]], backend: str = "local",
            workers: int | None = 2, address: str | None = None,
            tune_dir: str | Path | None = None) -> list[dict[str, Any]]:
    """:func:`run_config` of every job, in order: on ``alignenv.execution`` (``serial``,
    ``local``) or as Ray Tune trials (``ray``); the same results on each."""
    from alignenv.execution import make_backend

    if backend != "ray":
        with make_backend(backend, workers, address) as b:
            return b.map(run_config, jobs)
    seeds, duration = jobs[0][2], jobs[0][3]
    assert all(j[2] == seeds and j[3] == duration for j in jobs)
    storage = Path(tune_dir) if tune_dir is not None else Path(tempfile.mkdtemp(
        prefix="tune_baselines_"))
    try:
        metrics = tune_trials(tune_trial, [{"baseline": n, "params": p} for n, p, _, _ in jobs],
                              "tune_baselines", storage, workers, address,
                              constants={"seeds": seeds, "duration": duration})
    finally:
        if tune_dir is None:
            shutil.rmtree(storage, ignore_errors=True)
    return [{"baseline": n, "params": p, **{k: m[k] for k in METRICS}}
            for (n, p, _, _), m in zip(jobs, metrics, strict=True)]


def fmt_params(p: dict[str, Any]) -> str:
    out = []
    for k, v in p.items():
        if k in ("bank", "amplitude") and isinstance(v, float):
            out.append(f"{k}={math.degrees(v):.0f}deg")
        else:
            out.append(f"{k}={v}")
    return ", ".join(out) or "(none)"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", default=None, help="baselines to tune (default all)")
    ap.add_argument("--seed", type=int, default=90000, help="first tuning seed")
    ap.add_argument("--seeds", type=int, default=8, help="number of tuning seeds")
    ap.add_argument("--duration", type=float, default=60.0, help="episode length [s]")
    ap.add_argument("--workers", type=int, default=2,
                    help="processes (local) or CPUs of a local Ray instance")
    ap.add_argument("--backend", choices=("serial", "local", "ray"), default="local",
                    help="ray: one Ray Tune trial per configuration")
    ap.add_argument("--tune", action="store_true", help="same as --backend ray")
    ap.add_argument("--ray-address", default=None,
                    help="--backend ray: join this cluster ('auto', 'ray://host:10001')")
    ap.add_argument("--tune-dir", default=None,
                    help="Ray Tune's storage (default: a temporary directory, removed)")
    ap.add_argument("--json", default=None, help="also write all results here")
    args = ap.parse_args(argv)
    if args.tune:
        args.backend = "ray"
    if args.ray_address is not None and args.backend != "ray":
        ap.error(f"--ray-address={args.ray_address!r} is only for --backend ray")
    names = args.only or list(GRIDS)
    seeds = list(range(args.seed, args.seed + args.seeds))
    jobs = [(n, p, seeds, args.duration) for n in names for p in GRIDS[n]]
    print(f"# tune_baselines: {ENV_ID}, duration {args.duration:g} s, seeds "
          f"{seeds[0]}..{seeds[-1]}, {len(jobs)} configurations\n")
    from alignenv.errors import ConfigError

    try:
        results = run_all(jobs, args.backend, args.workers, args.ray_address, args.tune_dir)
    except ConfigError as exc:
        ap.error(str(exc))
    best: dict[str, dict[str, Any]] = {}
    for n in names:
        rows = [r for r in results if r["baseline"] == n]
        ok = [r for r in rows if r["violations"] == 0 and r["terminations"] == 0]
        if ok:
            best[n] = min(ok, key=lambda r: r["rms_final_misalignment"])
        print(f"## {n}\n")
        print("| parameters | RMS final [mrad] | median [mrad] | RMS Lipton ref [mrad] | "
              "violating steps | terminations | s/episode |")
        print("|---|---|---|---|---|---|---|")
        for r in sorted(rows, key=lambda r: r["rms_final_misalignment"]):
            mark = " **(best)**" if best.get(n) is r else ""
            print(f"| {fmt_params(r['params'])}{mark} | {r['rms_final_misalignment'] * 1e3:.3f} "
                  f"| {r['median_final_misalignment'] * 1e3:.3f} "
                  f"| {r['rms_lipton_reference'] * 1e3:.3f} | {r['violations']} "
                  f"| {r['terminations']} | {r['seconds_per_episode']:.2f} |")
        print()
    print("## chosen\n")
    for n, r in best.items():
        print(f"- `{n}`: {fmt_params(r['params'])} -> RMS {r['rms_final_misalignment'] * 1e3:.3f}"
              f" mrad")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"env_id": ENV_ID, "seeds": seeds, "duration": args.duration,
                       "results": results}, fh, indent=1, default=list)


if __name__ == "__main__":
    main()
