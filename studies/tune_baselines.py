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
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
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


def fmt_params(p: dict[str, Any]) -> str:
    out = []
    for k, v in p.items():
        if k in ("bank", "amplitude") and isinstance(v, float):
            out.append(f"{k}={math.degrees(v):.0f}deg")
        else:
            out.append(f"{k}={v}")
    return ", ".join(out) or "(none)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", default=None, help="baselines to tune (default all)")
    ap.add_argument("--seed", type=int, default=90000, help="first tuning seed")
    ap.add_argument("--seeds", type=int, default=8, help="number of tuning seeds")
    ap.add_argument("--duration", type=float, default=60.0, help="episode length [s]")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write all results here")
    args = ap.parse_args()
    names = args.only or list(GRIDS)
    seeds = list(range(args.seed, args.seed + args.seeds))
    jobs = [(n, p, seeds, args.duration) for n in names for p in GRIDS[n]]
    print(f"# tune_baselines: {ENV_ID}, duration {args.duration:g} s, seeds "
          f"{seeds[0]}..{seeds[-1]}, {len(jobs)} configurations\n")
    with ProcessPoolExecutor(args.workers) as ex:
        results = list(ex.map(run_config, jobs))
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
