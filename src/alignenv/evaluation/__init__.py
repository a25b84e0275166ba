"""Evaluation of policies against the analytic reference and each other (no env code here).

* :func:`run_episode`, :func:`evaluate`, :func:`summarize` -- episodes on fixed
  seeds and their metrics (:mod:`alignenv.evaluation.episodes`);
* :func:`parse_policy`, :func:`build_policy` -- ``baseline:NAME`` or a saved
  stable-baselines3 model / run directory (:mod:`alignenv.evaluation.policies`);
* :func:`run_policies` -- several policies on the same seeds;
* :func:`write_report` -- JSON, Markdown and PNG plots;
* the ``alignenv evaluate`` and ``alignenv compare`` commands
  (:mod:`alignenv.evaluation.cli`; reference in ``docs/evaluation.md``).
"""

from __future__ import annotations

from alignenv.evaluation.episodes import (
    DEFAULT_THRESHOLDS,
    EpisodeResult,
    evaluate,
    run_episode,
    summarize,
    time_to_threshold,
)
from alignenv.evaluation.policies import (
    PolicyLoadError,
    PolicySpec,
    SB3Policy,
    build_policy,
    check_seed_overlap,
    parse_policy,
)
from alignenv.evaluation.report import write_json, write_report
from alignenv.evaluation.runner import (
    DEFAULT_ENV_ID,
    DEFAULT_EVAL_SEED,
    compare_report,
    run_policies,
    single_report,
)

__all__ = ["DEFAULT_ENV_ID", "DEFAULT_EVAL_SEED", "DEFAULT_THRESHOLDS", "EpisodeResult",
           "PolicyLoadError", "PolicySpec", "SB3Policy", "build_policy", "check_seed_overlap",
           "compare_report", "evaluate", "parse_policy", "run_episode", "run_policies",
           "single_report", "summarize", "time_to_threshold", "write_json", "write_report"]
