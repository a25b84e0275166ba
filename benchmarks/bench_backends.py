"""Execution backends side by side: per-task overhead, scaling, and local vs Ray (issue 18).

Measured in ONE process, on the backends of :mod:`alignenv.execution` (``serial``,
``local`` process pool, ``ray`` on a local Ray instance started here, 127.0.0.1 only):

(a) per-task overhead: a no-op task (returns its item) mapped over ``--noop-items`` items
    (default 200) on serial, local(1), local(2), ray(1), ray(2), ``--repeats`` times
    (default 5) after one warm-up map; ms per task = wall / items.  With a no-op this is
    what the backend costs per task (pickling, submission, scheduling, result fetch);
    whether it shrinks with 2 workers says if the driver or the workers are the limit;
(b) scaling: episodes/s of a real evaluation (``baseline:s_turn`` on the default env,
    seeds from 100000, ``--scaling-episodes`` episodes, default 32) on serial
    (``t_episode``, one core), and on local and ray with 1 and 2 workers, chunk sizes 1,
    the default of ``alignenv evaluate`` (``default_chunk_size``: ceil(episodes / (4
    workers)), at most 16) and 16, after one warm-up evaluation per backend (the workers'
    env caches hot);
(c) the headline of issue 18: ``--episodes`` (default 1,000) episodes of one policy on
    local(2) and on ray(2) with the default chunk (16 for 1,000 episodes), in this
    invocation, one after the other: the count of
    episodes whose final misalignment differs (``==`` on the floats: must be 0; the run
    exits with status 1 otherwise, after writing its JSON) and the wall-time ratio
    ray / local (with and without the backend's start-up).

Every evaluation goes through ``alignenv.evaluation.runner.run_policies`` with a started
backend, the entry point of ``alignenv evaluate --backend ...`` (its pre-flight, one env
built in this process, included; tasks flown by ``alignenv.evaluation.workers.fly_chunk``).
Every backend's start-up (``make_backend`` until it can take tasks, then the first
warm-up map which starts the worker processes) is timed apart.  The load average
(``os.getloadavg``) is recorded before and after each part: the machine may be shared.

Output: ``reports/benchmarks/bench_backends_<YYYYmmdd-HHMMSS>.json`` by default
(``bench_backends_quick_...`` with ``--quick``; ``reports/`` is git-ignored), or
``--out PATH`` (an existing file only with ``--overwrite``); the path is checked before
anything is measured (``benchmarks/_reports.py``).  docs/scaling.md is the write-up.

Usage::

    python benchmarks/bench_backends.py                # full run, ~12 min on 2 cores
    python benchmarks/bench_backends.py --quick        # smoke run: 2 s episodes, seconds
    python benchmarks/bench_backends.py --episodes 200 --parts headline

JSON keys (times in s unless named ``_ms``; a "summary" is ``{"min", "median", "max"}``
over the repeats):

- ``script``, ``date`` (UTC, ISO 8601), ``quick``, ``machine`` (of ``bench_env.py``:
  ``cpu``, ``cores``, ``platform``, ``python``, ``numpy``, ``jsbsim``, ``gymnasium``,
  ``loadavg_at_start``), ``ray`` (its version, or null), ``parts`` (those run);
- ``policy``, ``env_kwargs`` (``duration`` 2 s with ``--quick``, else the defaults),
  ``seed`` (first seed), ``default_chunk`` (the default chunk size of the headline),
  ``max_chunk`` (the largest default chunk), ``evaluation`` (the entry point measured,
  ``module:name``);
- ``startup``: per backend label (``serial``, ``local1``, ``local2``, ``ray1``,
  ``ray2``), ``backend_s`` (``make_backend``) and ``first_map_s`` (the first no-op map of
  ``workers`` items: the worker processes start);
- ``overhead``: per backend label, ``items``, ``ms_per_task`` (summary), ``runs_ms``
  (every repeat), ``tasks_per_s`` (at the median);
- ``scaling``: a list of runs, each ``backend``, ``workers``, ``chunk``, ``episodes``,
  ``tasks``, ``wall_s``, ``episodes_per_s``, ``model_s`` (the scaling model's wall time
  with the measured ``t_episode`` and overhead, start-up excluded), ``speedup`` (over
  serial);
- ``t_episode_s``: serial wall / episodes (one core, this machine);
- ``result_bytes_per_episode``: pickled size of one chunk's result / its episodes;
- ``headline``: ``episodes``, ``workers``, ``chunk``, ``local_s``, ``ray_s``
  (evaluation only), ``local_startup_s``, ``ray_startup_s``, ``ratio`` (ray_s /
  local_s), ``ratio_with_startup``, ``mismatches`` (final misalignments that differ),
  ``record_mismatches`` (episodes whose record or series differs in any bit),
  ``compared`` (episodes compared), ``local_episodes_per_s``, ``ray_episodes_per_s``;
- ``projection``: the scaling model for 64 workers with the measured ``t_episode`` and
  ray overhead: a list of ``episodes``, ``chunk``, ``tasks``, ``model_s``,
  ``driver_tasks_per_s_needed`` (tasks/s the driver must hand out to keep 64 workers
  busy) beside ``driver_tasks_per_s_measured`` (the ray(2) no-op rate), ``driver_bound``,
  ``driver_mb_per_s_needed`` (results the driver receives then, MB/s) and ``results_mb``
  (all the run's results, held by the driver);
- ``load``: ``os.getloadavg()`` before and after each part, and ``uptime`` at the end.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import pickle
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from _reports import add_out_arguments, check_out, write_json
from bench_env import machine

from alignenv.execution import Backend, make_backend

POLICY = "baseline:s_turn"
SEED = 100_000
PARTS = ("overhead", "scaling", "headline")
#: the backends of (a) and (b): label -> (backend, workers)
CONFIGS = {"serial": ("serial", 1), "local1": ("local", 1), "local2": ("local", 2),
           "ray1": ("ray", 1), "ray2": ("ray", 2)}


def noop(item: Any) -> Any:
    """The no-op task of (a): its item back."""
    return item


# ------------------------------------------------------------- the evaluation
def evaluation_api() -> tuple[Callable[..., list[Any]], Callable[[int, int], int], str]:
    """``(run, default_chunk, name)``: ``run(backend, seeds, chunk, env_kwargs)`` evaluates
    :data:`POLICY` on the default env for *seeds* with the evaluation's own entry point
    (``alignenv.evaluation.runner.run_policies``, what ``alignenv evaluate`` calls: the
    pre-flight in this process, then tasks of *chunk* seeds flown by
    ``alignenv.evaluation.workers.fly_chunk`` on *backend*) and returns the
    ``EpisodeResult`` of every seed, in order; ``default_chunk(episodes, workers)`` is the
    chunk size ``alignenv evaluate`` takes without ``--chunk-size``."""
    from alignenv.evaluation import runner

    def run(backend: Backend, seeds: Sequence[int], chunk: int,
            env_kwargs: dict[str, Any]) -> list[Any]:
        _data, results = runner.run_policies([POLICY], env_kwargs=env_kwargs,
                                             episodes=len(seeds), seed=seeds[0],
                                             progress=False, backend=backend,
                                             chunk_size=chunk)
        ((eps, _summary),) = results.values()
        return eps

    return run, runner.default_chunk_size, f"{runner.__name__}:run_policies"


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def summary(values: Sequence[float]) -> dict[str, float]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def model_wall(episodes: int, chunk: int, workers: int, t_episode: float,
               t_task: float) -> float:
    """The scaling model: ceil(tasks / workers) rounds of (overhead + chunk * t_episode).

    ``tasks = ceil(episodes / chunk)``; start-up excluded.  Equal to
    ``(episodes / chunk) * (t_task + chunk * t_episode) / workers`` when the tasks divide
    evenly among the workers.
    """
    tasks = math.ceil(episodes / chunk)
    return math.ceil(tasks / workers) * (t_task + chunk * t_episode)


class Bench:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.env_kwargs: dict[str, Any] = {"duration": 2.0} if args.quick else {}
        self.run, self.default_chunk, self.api_name = evaluation_api()
        from alignenv.evaluation.runner import MAX_CHUNK

        self.max_chunk = MAX_CHUNK
        self.r: dict[str, Any] = {"startup": {}, "overhead": {}, "scaling": [],
                                  "load": {}}
        self.backends: dict[str, Backend] = {}

    # -- backends
    def start(self, label: str) -> Backend:
        name, workers = CONFIGS[label]
        t0 = time.perf_counter()
        backend = make_backend(name, workers=workers)
        t1 = time.perf_counter()
        backend.map(noop, list(range(workers)))
        t2 = time.perf_counter()
        self.r["startup"][label] = {"backend_s": t1 - t0, "first_map_s": t2 - t1}
        return backend

    def startup_s(self, label: str) -> float:
        s = self.r["startup"][label]
        return s["backend_s"] + s["first_map_s"]

    # -- (a)
    def overhead(self, label: str, backend: Backend) -> None:
        k = self.args.noop_items
        items = list(range(k))
        backend.map(noop, items)  # warm-up
        runs = []
        for _ in range(self.args.repeats):
            t0 = time.perf_counter()
            out = backend.map(noop, items)
            runs.append((time.perf_counter() - t0) / k * 1e3)
            assert out == items
        s = summary(runs)
        self.r["overhead"][label] = {"items": k, "ms_per_task": s, "runs_ms": runs,
                                     "tasks_per_s": 1e3 / s["median"]}
        print(f"  {label:7s} no-op: {s['median']:.3f} ms/task (min {s['min']:.3f}, "
              f"max {s['max']:.3f})")

    # -- (b)
    def evaluate(self, backend: Backend, seeds: Sequence[int], chunk: int) -> tuple[
            list[Any], float]:
        t0 = time.perf_counter()
        eps = self.run(backend, seeds, chunk, self.env_kwargs)
        wall = time.perf_counter() - t0
        assert [e.seed for e in eps] == list(seeds), "seeds missing, duplicated or reordered"
        return eps, wall

    def scaling(self, label: str, backend: Backend, reference: list[float] | None
                ) -> list[float]:
        name, workers = CONFIGS[label]
        n = self.args.scaling_episodes
        seeds = list(range(SEED, SEED + n))
        # warm-up: every worker builds its env and policy once
        self.evaluate(backend, list(range(SEED, SEED + workers)), 1)
        default = self.default_chunk(n, workers)
        chunks = [default] if name == "serial" else sorted({1, default, self.max_chunk})
        finals: list[float] = []
        for c in chunks:
            eps, wall = self.evaluate(backend, seeds, c)
            finals = [e.final_misalignment for e in eps]
            if reference is not None:
                assert finals == reference, f"{label} chunk {c}: results differ from serial"
            row = {"backend": name, "workers": workers, "chunk": c, "episodes": n,
                   "tasks": math.ceil(n / c), "wall_s": wall, "episodes_per_s": n / wall}
            self.r["scaling"].append(row)
            print(f"  {label:7s} chunk {c:4d}: {n / wall:6.2f} episodes/s "
                  f"({wall:.1f} s for {n})")
            if name == "serial":
                self.r["t_episode_s"] = wall / n
                one = eps[:default]
                self.r["result_bytes_per_episode"] = len(pickle.dumps(one)) / len(one)
        return finals

    def finish_scaling(self) -> None:
        t_ep = self.r.get("t_episode_s")
        if t_ep is None:
            return
        for row in self.r["scaling"]:
            label = f"{row['backend']}{'' if row['backend'] == 'serial' else row['workers']}"
            oh = self.r["overhead"].get(label)
            t_task = oh["ms_per_task"]["median"] / 1e3 if oh else 0.0
            row["model_s"] = model_wall(row["episodes"], row["chunk"], row["workers"],
                                        t_ep, t_task)
            row["speedup"] = t_ep * row["episodes"] / row["wall_s"]

    # -- (c)
    def headline(self, local: Backend, ray: Backend) -> bool:
        n = self.args.episodes
        chunk = self.default_chunk(n, 2)
        seeds = list(range(SEED, SEED + n))
        print(f"(c) {n} episodes of {POLICY}, 2 workers, chunk {chunk}: local, then ray")
        loc, t_loc = self.evaluate(local, seeds, chunk)
        print(f"  local2: {t_loc:.1f} s ({n / t_loc:.2f} episodes/s)")
        ray_eps, t_ray = self.evaluate(ray, seeds, chunk)
        print(f"  ray2:   {t_ray:.1f} s ({n / t_ray:.2f} episodes/s)")
        mism = sum(a.final_misalignment != b.final_misalignment
                   for a, b in zip(loc, ray_eps, strict=True))
        # every field of the episode records and their series, bit for bit
        rec = sum(pickle.dumps((a.to_dict(), a.series)) != pickle.dumps((b.to_dict(), b.series))
                  for a, b in zip(loc, ray_eps, strict=True))
        s_loc, s_ray = self.startup_s("local2"), self.startup_s("ray2")
        self.r["headline"] = {
            "episodes": n, "workers": 2, "chunk": chunk, "local_s": t_loc, "ray_s": t_ray,
            "local_startup_s": s_loc, "ray_startup_s": s_ray, "ratio": t_ray / t_loc,
            "ratio_with_startup": (t_ray + s_ray) / (t_loc + s_loc),
            "mismatches": int(mism), "record_mismatches": int(rec), "compared": len(loc),
            "local_episodes_per_s": n / t_loc, "ray_episodes_per_s": n / t_ray}
        print(f"  mismatches of the final misalignment: {mism} of {len(loc)} (whole records "
              f"and series: {rec}); "
              f"wall ray/local {t_ray / t_loc:.3f} "
              f"(with start-up {(t_ray + s_ray) / (t_loc + s_loc):.3f})")
        return mism == 0 and rec == 0

    def projection(self) -> None:
        t_ep = self.r.get("t_episode_s")
        oh = self.r["overhead"].get("ray2") or self.r["overhead"].get("ray1")
        if t_ep is None or oh is None:
            return
        t_task = oh["ms_per_task"]["median"] / 1e3
        rate = oh["tasks_per_s"]
        size = self.r["result_bytes_per_episode"]
        rows = []
        for n in (1_000, 10_000):
            for chunk in sorted({1, 4, self.default_chunk(n, 64), self.max_chunk, 64}):
                need = 64 / (t_task + chunk * t_ep)
                rows.append({"episodes": n, "chunk": chunk, "tasks": math.ceil(n / chunk),
                             "model_s": model_wall(n, chunk, 64, t_ep, t_task),
                             "driver_tasks_per_s_needed": need,
                             "driver_tasks_per_s_measured": rate,
                             "driver_bound": need > rate,
                             "driver_mb_per_s_needed": need * chunk * size / 1e6,
                             "results_mb": n * size / 1e6})
        self.r["projection"] = rows

    # -- all
    def main(self) -> int:
        parts = self.args.parts
        ok = True
        reference: list[float] | None = None
        try:
            for label in CONFIGS:
                if not {"overhead", "scaling"} & set(parts) and label not in ("local2",
                                                                             "ray2"):
                    continue
                print(f"[{label}] starting")
                self.r["load"][f"{label}_before"] = load()
                backend = self.start(label)
                try:
                    if "overhead" in parts:
                        self.overhead(label, backend)
                    if "scaling" in parts:
                        f = self.scaling(label, backend, reference)
                        reference = f if label == "serial" else reference
                    if "headline" in parts and label in ("local2", "ray2"):
                        self.backends[label] = backend
                        backend = None  # type: ignore[assignment]
                finally:
                    if backend is not None:
                        backend.close()
                self.r["load"][f"{label}_after"] = load()
                if "headline" in parts and label == "ray2":
                    self.r["load"]["headline_before"] = load()
                    ok = self.headline(self.backends["local2"], self.backends["ray2"])
                    self.r["load"]["headline_after"] = load()
        finally:
            for b in self.backends.values():
                b.close()
        self.finish_scaling()
        self.projection()
        return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 2 s episodes, few episodes and repeats")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes of the headline (c) (default 1000; 8 with --quick)")
    p.add_argument("--scaling-episodes", type=int, default=None,
                   help="episodes per run of (b) (default 32; 8 with --quick)")
    p.add_argument("--noop-items", type=int, default=None,
                   help="no-op tasks per repeat of (a) (default 200; 50 with --quick)")
    p.add_argument("--repeats", type=int, default=None,
                   help="repeats of (a) (default 5; 2 with --quick)")
    p.add_argument("--parts", default=",".join(PARTS),
                   help=f"comma-separated subset of {', '.join(PARTS)} (default: all)")
    add_out_arguments(p)
    args = p.parse_args(argv)
    q = args.quick
    args.episodes = args.episodes if args.episodes is not None else (8 if q else 1000)
    args.scaling_episodes = (args.scaling_episodes if args.scaling_episodes is not None
                             else (8 if q else 32))
    args.noop_items = args.noop_items if args.noop_items is not None else (50 if q else 200)
    args.repeats = args.repeats if args.repeats is not None else (2 if q else 5)
    args.parts = [s.strip() for s in args.parts.split(",") if s.strip()]
    for opt, v in (("--episodes", args.episodes), ("--scaling-episodes",
                                                   args.scaling_episodes),
                   ("--noop-items", args.noop_items), ("--repeats", args.repeats)):
        if v < 1:
            p.error(f"{opt}={v} is invalid; allowed: an integer >= 1")
    bad = [s for s in args.parts if s not in PARTS]
    if bad or not args.parts:
        p.error(f"--parts={','.join(bad) or args.parts!r} is invalid; allowed: a "
                f"comma-separated subset of {', '.join(PARTS)}")
    out = check_out(args, "bench_backends", quick=q)
    try:
        import ray

        ray_version: str | None = ray.__version__
    except ImportError:
        print("bench_backends.py: error: --backend ray needs Ray: pip install -e \".[ray]\"",
              file=sys.stderr)
        return 2
    bench = Bench(args)
    r = bench.r
    r.update({"script": "bench_backends", "date": _dt.datetime.now(_dt.timezone.utc)
              .isoformat(timespec="seconds"), "quick": q, "machine": machine(),
              "ray": ray_version, "parts": args.parts, "policy": POLICY,
              "env_kwargs": bench.env_kwargs, "seed": SEED,
              "default_chunk": bench.default_chunk(args.episodes, 2),
              "max_chunk": bench.max_chunk, "evaluation": bench.api_name})
    status = bench.main()
    r["load"]["uptime"] = subprocess.run(["uptime"], capture_output=True,
                                         text=True).stdout.strip()
    if "t_episode_s" in r:
        print(f"t_episode {r['t_episode_s']:.3f} s (serial, one core); result "
              f"{r['result_bytes_per_episode']:.0f} B/episode")
    write_json(out, r)
    if status:
        print("bench_backends.py: error: local and ray results differ "
              f"({r['headline']['mismatches']} episodes)", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
