"""``alignenv evaluate`` and ``alignenv compare`` (see docs/evaluation.md)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from alignenv.evaluation.episodes import DEFAULT_THRESHOLDS
from alignenv.evaluation.policies import PolicyLoadError
from alignenv.evaluation.report import write_json, write_report
from alignenv.evaluation.runner import (
    DEFAULT_EVAL_SEED,
    compare_report,
    run_policies,
    single_report,
)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", default=None, metavar="ENV_ID",
                   help="gymnasium id (default: the model's run.json env_id, else "
                        "alignenv/TransferAlign-v0)")
    p.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help='env kwargs as JSON, e.g. \'{"duration": 20}\' (default: the '
                        "model's run.json env_kwargs, else none)")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10)")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED,
                   help=f"first evaluation seed; episodes use seed, seed+1, ... (default "
                        f"{DEFAULT_EVAL_SEED}, disjoint from training seeds)")
    p.add_argument("--thresholds", type=float, nargs="+", default=list(DEFAULT_THRESHOLDS),
                   metavar="RAD", help="misalignment thresholds [rad] for the time-to-reach "
                                       "metrics (default 2e-3 1e-3)")
    p.add_argument("--json", default=None, metavar="FILE", help="write the JSON report here "
                   "(default: OUT/report.json when --out is given)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(subparsers: Any) -> None:
    ev = subparsers.add_parser(
        "evaluate", help="evaluate a policy (baseline:NAME or a saved SB3 model)",
        description="Run a policy for N episodes on seeds S..S+N-1 and report the final "
                    "misalignment against the Lipton reference (JSON, Markdown, plots).")
    ev.add_argument("--policy", required=True,
                    help="baseline:NAME[?param=value&...], a model .zip or a run directory")
    ev.add_argument("--out", default=None, metavar="DIR",
                    help="write report.md, report.json and the PNG plots here")
    _common(ev)
    ev.set_defaults(func=_evaluate)
    cp = subparsers.add_parser(
        "compare", help="compare several policies on the same seeds",
        description="Evaluate several policies on the same seeds and write one combined "
                    "report (JSON, Markdown, plots).")
    cp.add_argument("--policies", required=True, nargs="+", metavar="POLICY",
                    help="baseline:NAME, model .zip or run directory (several)")
    cp.add_argument("--out", required=True, metavar="DIR", help="report directory")
    _common(cp)
    cp.set_defaults(func=_compare)


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any] | None:
    if args.env_kwargs is None:
        return None
    try:
        kw = json.loads(args.env_kwargs)
    except json.JSONDecodeError as exc:
        raise PolicyLoadError(f"--env-kwargs is not valid JSON: {exc}") from exc
    if not isinstance(kw, dict):
        raise PolicyLoadError("--env-kwargs must be a JSON object")
    return kw


def _run(args: argparse.Namespace, policies: list[str], compare: bool) -> int:
    cmd = "alignenv " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
        if sys.argv and sys.argv[0].endswith("alignenv") else None
    try:
        data, results = run_policies(policies, env_id=args.env, env_kwargs=_env_kwargs(args),
                                     episodes=args.episodes, seed=args.seed,
                                     thresholds=args.thresholds,
                                     progress=not args.no_progress)
    except (PolicyLoadError, ValueError) as exc:
        print(f"alignenv {args.command}: error: {exc}", file=sys.stderr)
        return 2
    data["command"] = cmd
    report = compare_report(data) if compare else single_report(data)
    out = Path(args.out) if args.out else None
    json_path = Path(args.json) if args.json else (out / "report.json" if out else None)
    if out is not None:
        title = "Policy comparison" if compare else f"Evaluation of `{policies[0]}`"
        paths = write_report(out, title, data, results, args.thresholds)
        print(f"report: {paths['markdown']}")
    if json_path is not None:
        write_json(json_path, report)
        print(f"json:   {json_path}")
    from alignenv.evaluation.report import markdown_table

    print(markdown_table([(n, s) for n, (_, s) in results.items()], args.thresholds), end="")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    return _run(args, [args.policy], compare=False)


def _compare(args: argparse.Namespace) -> int:
    return _run(args, list(args.policies), compare=True)
