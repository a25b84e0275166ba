"""Where the time of one ``TransferAlign-v0`` agent step goes (issue 8, docs/performance.md).

Two views of the same random-action rollout (seeded, auto-reset):

* ``--sections`` (default): wall time per agent step of each stage, measured
  by wrapping the stage's method with a timer (no profiler overhead inside
  the stages; the wrappers cost ~0.3 us each), next to bare ``FGFDMExec.run``
  for the same number of steps;
* ``--cprofile``: the top functions by own time under cProfile (which
  inflates Python-heavy code relative to JSBSim's C++).

Prints a table and writes it to ``reports/benchmarks/profile_step_<YYYYmmdd-HHMMSS>.json``
(git-ignored; ``.txt`` with ``--cprofile``: the printed statistics), or ``--out PATH`` (an
existing file only with ``--overwrite``), checked before the rollout
(``benchmarks/_reports.py``).  JSON keys: ``steps``, ``kernels`` (``numpy`` or ``numba``),
``sim_steps_per_agent_step``, ``env_step_us`` (the whole ``env.step()``), ``bare_run_us``
(bare ``FGFDMExec.run`` for the same number of simulation steps, after the rollout),
``stages_us`` (each timed stage, by the label printed; nested labels are indented and part
of the stage above), ``rest_us`` (action checks, reward, wrappers), all in microseconds per
agent step, and ``machine`` (as in ``bench_env.py``).

Usage::

    python benchmarks/profile_step.py [--steps 3000] [--cprofile] [--out PATH [--overwrite]]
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

import numpy as np
from _reports import add_out_arguments, check_out, write_json, write_text


def _wrap(obj: Any, name: str, key: str, acc: dict[str, float]) -> None:
    f = getattr(obj, name, None)
    if f is None:  # older versions of the code (profiling a baseline)
        return
    clock = time.perf_counter

    def timed(*a: Any, **k: Any) -> Any:
        t0 = clock()
        try:
            return f(*a, **k)
        finally:
            acc[key] += clock() - t0

    setattr(obj, name, timed)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--cprofile", action="store_true")
    add_out_arguments(p)
    args = p.parse_args(argv)
    out = check_out(args, "profile_step", suffix=".txt" if args.cprofile else ".json")

    import gymnasium as gym

    import alignenv  # noqa: F401

    env = gym.make("alignenv/TransferAlign-v0")
    env.reset(seed=0)
    un = env.unwrapped
    run = un.run
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (args.steps, 3)).astype(np.float32)

    def rollout(n: int) -> float:
        t0 = time.perf_counter()
        for i in range(n):
            _, _, term, trunc, _ = env.step(acts[i])
            if term or trunc:
                env.reset()
        return time.perf_counter() - t0

    rollout(min(200, args.steps))
    if args.cprofile:
        prof = cProfile.Profile()
        prof.enable()
        rollout(args.steps)
        prof.disable()
        text = io.StringIO()
        pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(30)
        print(text.getvalue())
        write_text(out, text.getvalue())
        return

    acc: dict[str, float] = defaultdict(float)
    ac = run.flight.aircraft
    bare = ac._fdm.run
    _wrap(ac, "run_rows", "aircraft.run_rows (JSBSim + reads + check)", acc)
    if not hasattr(ac, "run_rows"):
        _wrap(ac, "run", "aircraft.run (JSBSim + reads + check)", acc)
    ap = run.flight.autopilot
    if hasattr(ap, "law"):  # Flight.step sets up the command's law once, then calls it
        make_law, clock = ap.law, time.perf_counter

        def law(cmd: Any) -> Any:
            t0 = clock()
            f = make_law(cmd)
            acc["autopilot.controls"] += clock() - t0

            def timed(row: Any) -> Any:
                t1 = clock()
                try:
                    return f(row)
                finally:
                    acc["autopilot.controls"] += clock() - t1

            return timed

        ap.law = law
    else:
        _wrap(ap, "controls", "autopilot.controls", acc)
    _wrap(ac, "set_controls", "aircraft.set_controls", acc)
    _wrap(run.flight, "step", "flight.step (total)", acc)
    _wrap(run, "process_rows", "pipeline.process_rows (total)", acc)
    _wrap(run, "_slave_samples", "  slave truth (lever arm, flexure)", acc)
    import alignenv.scenario.run as pipeline_mod

    if hasattr(pipeline_mod, "paired_increments"):  # master + slave in one stacked pass
        _wrap(pipeline_mod, "paired_increments", "  increments (master + slave)", acc)
        if hasattr(pipeline_mod, "paired_increments_compiled"):  # ALIGNENV_KERNELS=numba
            _wrap(pipeline_mod, "paired_increments_compiled", "  increments (master + slave)",
                  acc)
    else:  # older versions of the code (profiling a baseline)
        _wrap(run._m_integ, "step_increments", "  increments (master)", acc)
        _wrap(run._s_integ, "step_increments", "  increments (slave)", acc)
    _wrap(run.filter, "add_samples", "  filter.add_samples", acc)
    _wrap(run.filter, "_interval", "    filter._interval (update)", acc)
    _wrap(run.reference, "update", "  lipton.update", acc)
    _wrap(un, "_observation", "env._observation", acc)
    _wrap(un, "_info", "env._info", acc)
    _wrap(un, "_record", "env._record", acc)

    # The IMUs are rebuilt at every reset: time them through the class.
    from alignenv.sensors.imu import Imu

    orig_measure = Imu.measure

    def measure(self: Any, *a: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return orig_measure(self, *a)
        finally:
            acc["  imu.measure (master + slave)"] += time.perf_counter() - t0

    Imu.measure = measure  # type: ignore[method-assign]
    n = args.steps
    total = rollout(n)
    Imu.measure = orig_measure  # type: ignore[method-assign]
    steps_per_agent = un.ap_intervals * run.flight.substeps
    t0 = time.perf_counter()
    for _ in range(n * steps_per_agent):
        bare()
    t_bare = time.perf_counter() - t0

    try:
        from alignenv.kernels import ACTIVE as kernels_active
    except ImportError:  # older trees
        kernels_active = "numpy"
    print(f"\nper agent step ({steps_per_agent} JSBSim steps), {n} steps, microseconds "
          f"(kernels: {kernels_active}):")
    print(f"{'env.step() total':48s} {total / n * 1e6:9.1f}")
    print(f"{'bare FGFDMExec.run x' + str(steps_per_agent) + ' (same count, after)':48s} "
          f"{t_bare / n * 1e6:9.1f}")
    for k, v in acc.items():
        print(f"{k:48s} {v / n * 1e6:9.1f}")
    known = acc["flight.step (total)"] + acc["pipeline.process_rows (total)"] + \
        acc["env._observation"] + acc["env._info"] + acc["env._record"]
    print(f"{'rest of env.step (action checks, reward, wrappers)':48s} "
          f"{(total - known) / n * 1e6:9.1f}")
    from bench_env import machine

    write_json(out, {
        "steps": n, "kernels": kernels_active, "sim_steps_per_agent_step": steps_per_agent,
        "env_step_us": total / n * 1e6, "bare_run_us": t_bare / n * 1e6,
        "stages_us": {k: v / n * 1e6 for k, v in acc.items()},
        "rest_us": (total - known) / n * 1e6, "machine": machine(),
    })


if __name__ == "__main__":
    main(sys.argv[1:])
