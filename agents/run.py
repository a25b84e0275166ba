"""The main job: train a short default agent, evaluate it against the scripted baselines,
the greedy information policy and the committed default model, on the same held-out seeds,
and write one report (JSON, Markdown, PNG) with the Lipton reference of every flight.

    python agents/run.py [--iterations 6] [--timesteps 0] [--episodes 10] [--out reports/main]

The short agent is the default config of ``configs/ppo.yaml`` with a smaller budget:
behaviour cloning of the S-turn, ``--timesteps`` PPO steps (default none) and
``--iterations`` iterations of the deterministic policy search (``agents/search.py``;
the committed default model had 80).

The report lands in ``--out`` (default ``reports/main``): ``report.md``,
``report.json`` and the plots; the freshly trained run in ``runs/``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_MODEL = ROOT / "models" / "default"
BASELINE_POLICIES = ("straight_and_level", "coordinated_turn", "s_turn", "wing_rock",
                     "pull_up_push_over", "speed_change", "wing_rock_then_turn",
                     "greedy_information")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="alignenv/TransferAlign-v0")
    p.add_argument("--timesteps", type=int, default=0,
                   help="PPO steps of the short agent (agent steps; default 0)")
    p.add_argument("--iterations", type=int, default=6,
                   help="policy-search iterations of the short agent (default 6)")
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes per policy")
    p.add_argument("--seed", type=int, default=100_000, help="first evaluation seed")
    p.add_argument("--out", default="reports/main")
    p.add_argument("--runs", default="runs")
    args = p.parse_args(argv)

    name = f"main_{time.strftime('%Y%m%d-%H%M%S')}"
    print(f"[1/2] training a short agent (S-turn cloning, {args.timesteps} PPO steps, "
          f"{args.iterations} search iterations) -> {args.runs}/{name}", flush=True)
    subprocess.run([sys.executable, str(ROOT / "agents" / "train.py"), "--env", args.env,
                    "--n-timesteps", str(args.timesteps), "--out", args.runs, "--name", name,
                    "--set", f"search.iterations={args.iterations}"], check=True)
    policies = [str(Path(args.runs) / name)]
    if (DEFAULT_MODEL / "model.zip").is_file():
        policies.append(str(DEFAULT_MODEL))
    policies += [f"baseline:{b}" for b in BASELINE_POLICIES]
    print(f"[2/2] evaluating {len(policies)} policies on {args.episodes} episodes "
          f"(seeds {args.seed}..{args.seed + args.episodes - 1}) -> {args.out}", flush=True)
    subprocess.run([sys.executable, "-m", "alignenv", "compare", "--policies", *policies,
                    "--env", args.env, "--env-kwargs", "{}",  # the registered defaults
                    "--episodes", str(args.episodes), "--seed",
                    str(args.seed), "--out", args.out], check=True)
    print(f"report written to {args.out}/ (report.md, report.json, *.png)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
