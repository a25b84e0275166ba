"""Where the time of one batched step goes (issue 14, docs/performance.md): the vector env
by layer.

One seeded random-action rollout of ``gym.make_vec(ENV_ID, num_envs=N,
vectorization_mode="vector_entry_point")`` (``--env-id``, ``--n``, ``--steps`` step calls,
autoresets included), measured three ways:

* without a profiler: wall time per aircraft-step (one agent step of one slot) of the env's
  ``step()``, next to raw JSBSim stepping N aircraft for the same simulated time
  (``bench_env.RawJSBSim``);
* under cProfile, the *own* time of every function, summed by where the function lives:
  ``alignenv.<package>`` (the Python of ``alignenv.sim``, ``.sensors``, ``.nav``,
  ``.estimation``, ``.scenario``, ``.envs``, ...), ``numpy`` (its Python wrappers and the
  C methods cProfile sees), ``jsbsim``, ``gymnasium``, ``python`` (built-ins and the standard
  library) and ``other``.  Two limits: cProfile does not see calls into Cython methods
  (JSBSim's ``FGFDMExec.run`` and property access) nor numpy's ufuncs, so their time is
  charged to the Python function that calls them -- JSBSim's C++ is inside
  ``alignenv.sim`` (compare it with the raw JSBSim line); and cProfile adds a cost per
  Python call, so Python-heavy layers weigh more than they do unprofiled.  Read the shares
  as a ranking, not as exact fractions;
* ``--cprofile``: the top 30 functions by own time as pstats prints them (``.txt``).

The layer table replaces the round-4 stage timers of the single env: the batched code has
no per-aircraft stage calls left to wrap, and the question it answers is "which layer's
Python is left per aircraft-step, and how does it compare to JSBSim's own time".

Prints a table and writes ``reports/benchmarks/profile_step_<YYYYmmdd-HHMMSS>.json``
(git-ignored; ``.txt`` with ``--cprofile``), or ``--out PATH`` (an existing file only with
``--overwrite``), checked before the rollout (``benchmarks/_reports.py``).  JSON keys:
``env_id``, ``num_envs``, ``calls`` (step calls of each rollout), ``vectorization``,
``sim_steps_per_agent_step``, ``env_us_per_aircraft_step`` (unprofiled ``step()``),
``raw_us_per_aircraft_step`` (N raw aircraft, same simulated time), ``profiled_s`` (total
own time under cProfile), ``layers`` (``{layer: {"share", "us_per_aircraft_step"}}``: the
layer's fraction of the profiled own time, and that fraction of the unprofiled
``env_us_per_aircraft_step``), ``top`` (the 15 functions with the most own time:
``function``, ``share``, ``calls_per_step``), ``machine`` (as in ``bench_env.py``).

Usage::

    python benchmarks/profile_step.py [--env-id ID] [--n 32] [--steps 200] [--cprofile]
                                      [--out PATH [--overwrite]]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from collections import defaultdict
from typing import Any

from _reports import add_out_arguments, check_out, write_json, write_text


def layer_of(filename: str, funcname: str) -> str:
    """The layer a profiled function is charged to (see the module docstring)."""
    path = filename.replace("\\", "/")
    if "jsbsim" in funcname or "/jsbsim/" in path:
        return "jsbsim"
    if "/alignenv/" in path:
        tail = path.rsplit("/alignenv/", 1)[1].split("/")
        return "alignenv." + (tail[0] if len(tail) > 1 else tail[0].removesuffix(".py"))
    if "numpy" in funcname or "/numpy/" in path:
        return "numpy"
    if "/gymnasium/" in path:
        return "gymnasium"
    if filename == "~" or "/lib/python" in path:
        return "python"
    return "other"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--env-id", default="alignenv/TransferAlign-v0")
    p.add_argument("--n", type=int, default=32, help="num_envs (default 32)")
    p.add_argument("--steps", type=int, default=200, help="step calls per rollout")
    p.add_argument("--vectorization", default=None, choices=("vector_entry_point", "sync"))
    p.add_argument("--cprofile", action="store_true", help="print the top functions instead")
    add_out_arguments(p)
    args = p.parse_args(argv)
    out = check_out(args, "profile_step", suffix=".txt" if args.cprofile else ".json")

    from bench_env import (
        EnvFacts,
        RawJSBSim,
        VecStepper,
        default_vectorization,
        machine,
        make_vector_env,
    )

    mc = machine()
    mode = args.vectorization or default_vectorization()
    venv = make_vector_env(args.env_id, args.n, mode)
    facts = EnvFacts(venv)
    stepper = VecStepper(venv, seed=0)
    stepper.run(min(20, args.steps))  # warm-up
    n, calls = args.n, args.steps

    t0 = time.perf_counter()
    stepper.run(calls)
    t_env = time.perf_counter() - t0
    prof = cProfile.Profile()
    prof.enable()
    stepper.run(calls)
    prof.disable()
    venv.close()
    raw = RawJSBSim(facts, n)
    raw.fly(2)
    t_raw = raw.fly(calls)

    stats = pstats.Stats(prof)
    if args.cprofile:
        text = io.StringIO()
        stats.stream = text  # type: ignore[attr-defined]
        stats.sort_stats("tottime").print_stats(30)
        print(text.getvalue())
        write_text(out, text.getvalue())
        return
    own: dict[str, float] = defaultdict(float)
    funcs = []
    raw_stats: dict[Any, Any] = stats.stats  # type: ignore[attr-defined]
    for (filename, line, funcname), (_cc, ncalls, tottime, _ct, _callers) in raw_stats.items():
        own[layer_of(filename, funcname)] += tottime
        funcs.append((tottime, ncalls, f"{filename}:{line}({funcname})"))
    total = sum(own.values())
    env_us = t_env / (calls * n) * 1e6
    layers = {k: {"share": v / total, "us_per_aircraft_step": v / total * env_us}
              for k, v in sorted(own.items(), key=lambda kv: -kv[1])}
    top = [{"function": name, "share": t / total, "calls_per_step": c / calls}
           for t, c, name in sorted(funcs, reverse=True)[:15]]
    result = {"env_id": args.env_id, "num_envs": n, "calls": calls, "vectorization": mode,
              "sim_steps_per_agent_step": facts.sim_steps_per_agent_step,
              "env_us_per_aircraft_step": env_us,
              "raw_us_per_aircraft_step": t_raw / (calls * n) * 1e6,
              "profiled_s": total, "layers": layers, "top": top, "machine": mc}
    print(f"\n{args.env_id}, N = {n}, {calls} step calls ({mode}); per aircraft-step "
          f"({facts.sim_steps_per_agent_step} JSBSim steps), us:")
    print(f"{'vector env step() (unprofiled)':40s} {env_us:9.1f}")
    print(f"{'raw JSBSim, N aircraft, same sim time':40s} "
          f"{result['raw_us_per_aircraft_step']:9.1f}")
    print("own time under cProfile by layer (share; share x unprofiled step); JSBSim's C++ "
          "is in alignenv.sim:")
    for k, v in layers.items():
        print(f"  {k:38s} {v['share']:8.1%} {v['us_per_aircraft_step']:9.1f}")
    print("top functions by own time:")
    for f in top[:10]:
        print(f"  {f['share']:6.1%} {f['calls_per_step']:8.1f}/call  {f['function'][-90:]}")
    write_json(out, result)


if __name__ == "__main__":
    main(sys.argv[1:])
