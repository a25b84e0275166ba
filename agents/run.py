"""The main job: train a short default agent, evaluate it against the scripted baselines
and the committed default model on the same held-out seeds, and write one report (JSON,
Markdown, PNG) with the Lipton reference of every flight.

    python agents/run.py [--iterations 6] [--timesteps 0] [--episodes 10] [--greedy]
                         [--out reports/main] [--runs runs]

The short agent is the default config of ``configs/ppo.yaml`` with a smaller budget:
behaviour cloning of the S-turn, ``--timesteps`` PPO steps (default none) and
``--iterations`` iterations of the deterministic policy search (``agents/search.py``;
the committed default model had 80).

The report lands in ``--out`` (default ``reports/main``, replaced on every run:
``report.md``, ``report.json`` and the plots); the freshly trained run in
``--runs`` (a new ``main_<time>`` directory every time).  Both are checked before
anything is trained.  ``--greedy`` adds the greedy information policy to the
comparison (about 6-20 s per episode, i.e. one to three more minutes for 10 episodes);
without it the job prints the command that evaluates it on the same seeds.
At the end the job prints the wall time of each phase.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import NoReturn

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
DEFAULT_MODEL = ROOT / "models" / "default"
BASELINE_POLICIES = ("straight_and_level", "coordinated_turn", "s_turn", "wing_rock",
                     "pull_up_push_over", "speed_change", "wing_rock_then_turn")
GREEDY_POLICY = "greedy_information"
PROG = "run.py"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (``run.py: error: ...``, exit status 2)."""

    def error(self, message: str) -> NoReturn:
        fail(f"{message} (see {PROG} -h)")


def fail(message: str) -> NoReturn:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = _Parser(prog=PROG, description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="alignenv/TransferAlign-v0")
    p.add_argument("--timesteps", type=int, default=0,
                   help="PPO steps of the short agent (agent steps, >= 0; default 0)")
    p.add_argument("--iterations", type=int, default=6,
                   help="policy-search iterations of the short agent (>= 1; default 6)")
    p.add_argument("--episodes", type=int, default=10,
                   help="evaluation episodes per policy (>= 1; default 10)")
    p.add_argument("--seed", type=int, default=100_000,
                   help="first evaluation seed (>= 100000, the evaluation range)")
    p.add_argument("--greedy", action="store_true",
                   help="also evaluate the greedy information policy (slow: ~6-20 s/episode)")
    p.add_argument("--out", default="reports/main",
                   help="report directory (replaced on every run; default reports/main)")
    p.add_argument("--runs", default="runs", help="parent directory of the trained run")
    args = p.parse_args(argv)
    if args.iterations < 1:
        fail(f"--iterations={args.iterations} is invalid; allowed: int >= 1")
    if args.episodes < 1:
        fail(f"--episodes={args.episodes} is invalid; allowed: int >= 1")
    if args.timesteps < 0:
        fail(f"--timesteps={args.timesteps} is invalid; allowed: int >= 0")
    if not 100_000 <= args.seed < 2**31 - args.episodes:
        fail(f"--seed={args.seed} is invalid; allowed: int in [100000, 2**31 - episodes) "
             f"(evaluation seeds, disjoint from every training seed)")
    from alignenv.envs import ENV_IDS
    from alignenv.outputs import OutputPathError, check_output_dir

    if args.env not in ENV_IDS:
        fail(f"--env={args.env!r} is invalid; allowed: {', '.join(ENV_IDS)}")
    try:
        check_output_dir(args.out, "--out")
        check_output_dir(args.runs, "--runs")
    except OutputPathError as exc:
        fail(str(exc))
    return args


def _phase_times(run: Path, train_s: float) -> list[tuple[str, float]]:
    """The training phases recorded in the run's ``run.json`` (setup = the rest)."""
    try:
        meta = json.loads((run / "run.json").read_text())
    except (OSError, ValueError):
        return [("train (total)", train_s)]
    rows: list[tuple[str, float]] = []
    bc = (meta.get("pretrain") or {}).get("wall_time_s")
    search = (meta.get("search") or {}).get("wall_time_s")
    ppo = meta.get("ppo_wall_time_s")
    known = sum(x for x in (bc, search, ppo) if x)
    rows.append(("train: startup, validation, env workers", max(0.0, train_s - known)))
    if bc is not None:
        rows.append(("train: behaviour cloning (demonstrations + fit)", float(bc)))
    if ppo:
        rows.append(("train: PPO", float(ppo)))
    if search is not None:
        rows.append(("train: policy search", float(search)))
    return rows


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    name = f"main_{time.strftime('%Y%m%d-%H%M%S')}"
    phases: list[tuple[str, float]] = []
    print(f"[1/2] training a short agent (S-turn cloning, {args.timesteps} PPO steps, "
          f"{args.iterations} search iterations) -> {args.runs}/{name}", flush=True)
    t0 = time.time()
    res = subprocess.run([sys.executable, str(ROOT / "agents" / "train.py"), "--env", args.env,
                          "--n-timesteps", str(args.timesteps), "--out", args.runs,
                          "--name", name, "--set", f"search.iterations={args.iterations}"])
    if res.returncode != 0:
        print(f"{PROG}: training failed (exit status {res.returncode}); no report written",
              file=sys.stderr)
        return res.returncode
    run = Path(args.runs) / name
    phases += _phase_times(run, time.time() - t0)

    policies = [str(run)]
    if (DEFAULT_MODEL / "model.zip").is_file():
        policies.append(str(DEFAULT_MODEL))
    baselines = BASELINE_POLICIES + ((GREEDY_POLICY,) if args.greedy else ())
    policies += [f"baseline:{b}" for b in baselines]
    print(f"[2/2] evaluating {len(policies)} policies on {args.episodes} episodes "
          f"(seeds {args.seed}..{args.seed + args.episodes - 1}) -> {args.out}", flush=True)
    compare = [sys.executable, "-m", "alignenv", "compare", "--policies", *policies,
               "--env", args.env, "--env-kwargs", "{}",  # the registered defaults
               "--episodes", str(args.episodes), "--seed", str(args.seed),
               "--out", args.out, "--overwrite"]  # reports/main is this job's, rewritten
    t1 = time.time()
    res = subprocess.run(compare)
    phases.append((f"compare: {len(policies)} policies x {args.episodes} episodes",
                   time.time() - t1))
    if res.returncode != 0:
        print(f"{PROG}: the comparison failed (exit status {res.returncode}); the trained "
              f"run is in {run}", file=sys.stderr)
        return res.returncode
    print(f"report written to {args.out}/ (report.md, report.json, *.png)")
    if not args.greedy:
        cmd = [".venv/bin/alignenv", "compare", "--policies", str(run),
               f"baseline:{GREEDY_POLICY}", "--env", args.env, "--env-kwargs", "{}",
               "--episodes", str(args.episodes), "--seed", str(args.seed),
               "--out", f"{args.out}_greedy"]
        print(f"the greedy information policy (slow) on the same seeds: {shlex.join(cmd)}"
              f"  (or rerun with --greedy)")
    print("wall time per phase:")
    for label, secs in phases:
        print(f"  {label:<52s} {secs:7.1f} s")
    print(f"  {'total':<52s} {time.time() - t0:7.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
