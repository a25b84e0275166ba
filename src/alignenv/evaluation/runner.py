"""Evaluate one or several policies on the same evaluation seeds and build the report data."""

from __future__ import annotations

import math
import numbers
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from alignenv.errors import ConfigError, require
from alignenv.evaluation.episodes import (
    DEFAULT_THRESHOLDS,
    EpisodeResult,
    evaluate,
    paired_differences,
    summarize,
)
from alignenv.evaluation.policies import (
    PolicyLoadError,
    PolicySpec,
    build_policy,
    check_seed_overlap,
    parse_policy,
)

DEFAULT_ENV_ID = "alignenv/TransferAlign-v0"
DEFAULT_EVAL_SEED = 100_000


def resolve_env(specs: Sequence[PolicySpec], env_id: str | None,
                env_kwargs: dict[str, Any] | None) -> tuple[str, dict[str, Any]]:
    """Env id and kwargs: explicit values win, else those of the runs' ``run.json``."""
    runs = [s for s in specs if s.run_config is not None]
    if env_id is None:
        ids = {s.env_id for s in runs if s.env_id}
        if len(ids) > 1:
            raise PolicyLoadError(f"the models were trained on different envs {sorted(ids)}; "
                                  f"pass --env")
        env_id = ids.pop() if ids else DEFAULT_ENV_ID
    if env_kwargs is None:
        kws = [s.env_kwargs or {} for s in runs if s.env_id == env_id]
        for s in runs:
            if s.env_id and s.env_id != env_id:
                print(f"warning: {s.spec} was trained on {s.env_id}, evaluating on {env_id}",
                      file=sys.stderr)
        if any(k != kws[0] for k in kws[1:]):
            raise PolicyLoadError("the models' run.json files have different env_kwargs; "
                                  "pass --env-kwargs")
        env_kwargs = dict(kws[0]) if kws else {}
    return env_id, dict(env_kwargs)


def check_run_args(episodes: int, seed: int, thresholds: Sequence[float]) -> None:
    """Refuse a non-positive episode count, a negative seed and thresholds outside (0, 1) rad
    (:class:`~alignenv.errors.ConfigError` naming the option and the allowed values)."""
    def integer(v: object) -> bool:
        return isinstance(v, numbers.Integral) and not isinstance(v, bool)

    require(integer(episodes) and episodes >= 1, "--episodes", episodes, "an integer >= 1")
    require(integer(seed) and seed >= 0, "--seed", seed, "an integer >= 0")
    require(len(thresholds) >= 1, "--thresholds", list(thresholds), "at least one angle")
    for t in thresholds:
        require(isinstance(t, numbers.Real) and not isinstance(t, bool) and math.isfinite(t)
                and 0 < t < 1, "--thresholds", t,
                "finite misalignment angles in rad with 0 < RAD < 1, e.g. "
                + " ".join(f"{x:g}" for x in DEFAULT_THRESHOLDS))


def make_env(env_id: str, env_kwargs: dict[str, Any]) -> Any:
    """``gym.make(env_id, **env_kwargs)``; an unknown id or a kwarg the env refuses
    (``ValueError``/``TypeError`` from its constructor, which names the field) becomes a
    :class:`~alignenv.errors.ConfigError` naming ``--env`` / ``--env-kwargs``."""
    import gymnasium as gym

    import alignenv  # noqa: F401 - registers the ids

    try:
        return gym.make(env_id, **env_kwargs)
    except gym.error.Error as exc:
        known = ", ".join(k for k in gym.registry if k.startswith("alignenv/"))
        raise PolicyLoadError(f"--env={env_id!r}: cannot make this env ({exc}); the alignenv "
                              f"ids are {known}") from exc
    except ConfigError as exc:
        raise ConfigError(f"--env-kwargs: {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--env-kwargs {env_kwargs!r} refused by {env_id}: "
                          f"{type(exc).__name__}: {exc}") from exc


def run_policies(policies: Sequence[str], env_id: str | None = None,
                 env_kwargs: dict[str, Any] | None = None, episodes: int = 10,
                 seed: int = DEFAULT_EVAL_SEED,
                 thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
                 progress: bool = True, record_episodes: int = 0) -> tuple[dict[str, Any],
                                                 dict[str, tuple[list[EpisodeResult],
                                                                 dict[str, Any]]]]:
    """Evaluate every policy on seeds ``seed .. seed + episodes - 1``.

    Returns the report data (``env_id``, ``env_kwargs``, ``seeds``, ``thresholds``,
    ``policies``: one entry per policy with ``episodes`` and ``summary``) and the
    raw results per policy name (for the plots).  The first *record_episodes* episodes
    of each policy keep their recording (``--export``; :mod:`alignenv.evaluation.export`).
    """
    check_run_args(episodes, seed, thresholds)
    specs = [parse_policy(p) for p in policies]
    seeds = list(range(int(seed), int(seed) + int(episodes)))
    for s in specs:
        check_seed_overlap(s, seeds)
    env_id, env_kwargs = resolve_env(specs, env_id, env_kwargs)
    names: list[str] = []
    for s in specs:
        n, k = s.name, 2
        while n in names:
            n, k = f"{s.name}#{k}", k + 1
        names.append(n)
    # Everything that can be refused is checked before the first episode flies: the env
    # kwargs (the env is built here once), every baseline's name and parameters, every
    # model file and its observation/action shapes.  The first policy flies on this env;
    # SB3 models are not tied to an env and are kept, baselines are rebuilt on their own.
    first_env = make_env(env_id, env_kwargs)
    try:
        built = [build_policy(s, first_env) for s in specs]
    except BaseException:
        first_env.close()
        raise
    results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]] = {}
    entries = []
    for i, (name, spec) in enumerate(zip(names, specs, strict=True)):
        env = first_env if i == 0 else make_env(env_id, env_kwargs)
        try:
            policy = built[i] if i == 0 or spec.kind != "baseline" else build_policy(spec, env)
            eps = evaluate(env, policy, seeds, thresholds, progress=progress, desc=name,
                           record=record_episodes)
        finally:
            env.close()
        summ = summarize(eps, thresholds)
        results[name] = (eps, summ)
        entries.append({"name": name, "policy": spec.spec, "kind": spec.kind,
                        "params": spec.params, "train_seeds": spec.train_seeds,
                        "seen_seeds": {k: list(v) for k, v in spec.seen_seeds.items()},
                        "run_config": str(spec.run_json) if spec.run_json else None,
                        "episodes": [e.to_dict() for e in eps], "summary": summ})
    from alignenv import __version__

    data = {"alignenv_version": __version__, "env_id": env_id, "env_kwargs": env_kwargs,
            "seeds": seeds, "thresholds": list(thresholds), "policies": entries,
            "train_seeds": {e["name"]: e["train_seeds"] for e in entries}}
    return data, results


def single_report(data: dict[str, Any]) -> dict[str, Any]:
    """The ``evaluate`` JSON: one policy's ``episodes`` and ``summary`` at the top level."""
    (entry,) = data["policies"]
    out = {k: v for k, v in data.items() if k not in ("policies", "train_seeds")}
    out.update({"policy": entry["policy"], "name": entry["name"], "kind": entry["kind"],
                "params": entry["params"], "train_seeds": entry["train_seeds"],
                "run_config": entry["run_config"], "episodes": entry["episodes"],
                "summary": entry["summary"]})
    return out


def compare_report(data: dict[str, Any]) -> dict[str, Any]:
    """The ``compare`` JSON: per-policy entries, ``summary`` keyed by policy name, the
    ``ranking`` by RMS final misalignment and ``paired`` (:func:`paired_differences`)."""
    out = dict(data)
    out["summary"] = {e["name"]: e["summary"] for e in data["policies"]}
    out["paired"] = paired_differences(data)
    out["ranking"] = sorted(out["summary"], key=lambda n: (
        out["summary"][n]["rms_final_misalignment"] is None,
        out["summary"][n]["rms_final_misalignment"] or 0.0))
    return out


def output_dir(out: str | Path | None) -> Path | None:
    return None if out is None else Path(out)
