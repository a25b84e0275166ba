"""Evaluate one or several policies on the same evaluation seeds and build the report data."""

from __future__ import annotations

import math
import numbers
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from alignenv.errors import ConfigError, require
from alignenv.evaluation.episodes import (
    DEFAULT_THRESHOLDS,
    EpisodeResult,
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
from alignenv.execution import chunked

if TYPE_CHECKING:
    from alignenv.execution import Backend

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


#: Largest default chunk (episodes per task); see :func:`default_chunk_size`.
MAX_CHUNK = 16


def default_chunk_size(episodes: int, workers: int) -> int:
    """Episodes per task when ``--chunk-size`` is not given:
    ``ceil(episodes / (4 * workers))``, at most :data:`MAX_CHUNK`.

    Four chunks per worker and policy balance the load (a worker that draws the slow
    episodes holds up the run by at most a quarter of its share); the cap keeps the
    progress bar moving and bounds what an interruption or a retried worker loses (a
    chunk is reported when all of it is done).  The per-task overhead is paid once per
    chunk, the env and the policy once per worker process (they are cached).
    """
    return max(1, min(MAX_CHUNK, math.ceil(episodes / (4 * max(1, workers)))))


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_policies`: ``data`` is the report data of the episodes
    finished so far (``partial=True``, ``seeds_done`` per policy), ``results`` their
    results per policy, ``done``/``total`` the episode counts."""

    def __init__(self, data: dict[str, Any],
                 results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                 done: int, total: int) -> None:
        super().__init__(f"interrupted after {done} of {total} episodes")
        self.data, self.results, self.done, self.total = data, results, done, total


def run_policies(policies: Sequence[str], env_id: str | None = None,
                 env_kwargs: dict[str, Any] | None = None, episodes: int = 10,
                 seed: int = DEFAULT_EVAL_SEED,
                 thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
                 progress: bool = True, record_episodes: int = 0,
                 backend: str | Backend = "serial", workers: int | None = None,
                 ray_address: str | None = None,
                 chunk_size: int | None = None) -> tuple[dict[str, Any],
                                                         dict[str, tuple[list[EpisodeResult],
                                                                         dict[str, Any]]]]:
    """Evaluate every policy on seeds ``seed .. seed + episodes - 1``.

    Returns the report data (``env_id``, ``env_kwargs``, ``seeds``, ``thresholds``,
    ``policies``: one entry per policy with ``episodes`` and ``summary``) and the
    raw results per policy name (for the plots).  The first *record_episodes* episodes
    of each policy keep their recording (``--export``; :mod:`alignenv.evaluation.export`).

    The episodes fly on *backend* (a name of :data:`alignenv.execution.BACKENDS`, made
    here with *workers* and *ray_address* and closed at the end, or a
    :class:`~alignenv.execution.Backend` the caller owns) as tasks of *chunk_size*
    consecutive seeds of one policy (default :func:`default_chunk_size`), flown by
    :func:`alignenv.evaluation.workers.fly_chunk`.  The results are the same on every
    backend, with any number of workers and any chunk size.  ``local`` with a single
    task (or one worker) flies in this process.  Ctrl-C raises
    :class:`EvaluationInterrupted` with the episodes finished so far.
    """
    from alignenv.evaluation import workers as wk
    from alignenv.execution import check_backend, default_workers, make_backend

    check_run_args(episodes, seed, thresholds)
    if isinstance(backend, str):
        check_backend(backend, workers, ray_address)
    if chunk_size is not None:
        require(isinstance(chunk_size, numbers.Integral) and not isinstance(chunk_size, bool)
                and chunk_size >= 1, "--chunk-size", chunk_size, "an integer >= 1")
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
    # model file and its observation/action shapes, then the backend (Ray: the address).
    # The workers rebuild the env and the policies (workers.fly_chunk); the serial
    # backend flies the first policy on this env.
    first_env = make_env(env_id, env_kwargs)
    try:
        first_policy = build_policy(specs[0], first_env)
        for s in specs[1:]:
            build_policy(s, first_env)
    except BaseException:
        first_env.close()
        raise
    kw_json = wk.kwargs_json(env_kwargs)
    total = len(specs) * len(seeds)
    owned = isinstance(backend, str)
    be: Backend | None = None
    env_here = True  # first_env still to be closed here (not handed to the cache)
    try:
        if isinstance(backend, str):
            n_workers = workers or (default_workers() if backend != "serial" else 1)
            size = chunk_size or default_chunk_size(len(seeds), n_workers)
            n_tasks = len(specs) * math.ceil(len(seeds) / size)
            if backend == "local" and min(n_workers, n_tasks) == 1:
                backend = "serial"  # nothing to spread: fly here (same results)
            be = make_backend(backend, min(n_workers, n_tasks) if backend == "local"
                              else workers, ray_address)
        else:
            be = backend
        size = chunk_size or default_chunk_size(len(seeds), be.workers)
        chunks: list[wk.Chunk] = []
        owner: list[int] = []  # policy index of each chunk
        for i, spec in enumerate(specs):
            for j, part in enumerate(chunked(seeds, size)):
                chunks.append(wk.Chunk(env_id, kw_json, spec, tuple(part), tuple(thresholds),
                                       record=max(0, min(len(part),
                                                         record_episodes - j * size))))
                owner.append(i)
        if be.name == "serial":
            wk.prime(chunks[0].key, first_env, first_policy)
        else:
            first_env.close()
        env_here = False
        done: dict[int, list[EpisodeResult]] = {}
        bar = None
        if progress:
            from alignenv.progress import progress_bar

            bar = progress_bar(total=total, desc=names[0] if len(names) == 1 else "episodes",
                               unit="ep")
        try:
            for idx, res in be.iterate(wk.fly_chunk, chunks):
                done[idx] = res
                if bar is not None:
                    bar.update(len(res))
        except KeyboardInterrupt as exc:
            if isinstance(exc, wk.ChunkInterrupted):  # serial: the chunk flying now
                done[min(set(range(len(chunks))) - set(done))] = exc.results
            per = _collect(len(specs), chunks, owner, done)
            data, results = _report_data(env_id, env_kwargs, seeds, thresholds, names,
                                         specs, per)
            data["partial"] = True
            data["seeds_done"] = {n: [e.seed for e in eps] for n, eps in zip(names, per,
                                                                              strict=True)}
            raise EvaluationInterrupted(data, results, sum(map(len, per)), total) from None
        finally:
            if bar is not None:
                bar.close()
    finally:
        if owned and be is not None:
            be.close()
        wk.clear_cache()
        if env_here:
            first_env.close()
    per = _collect(len(specs), chunks, owner, done)
    return _report_data(env_id, env_kwargs, seeds, thresholds, names, specs, per)


def _collect(n_policies: int, chunks: Sequence[Any], owner: Sequence[int],
             done: dict[int, list[EpisodeResult]]) -> list[list[EpisodeResult]]:
    """The finished episodes of every policy, in seed order (chunks are in seed order)."""
    per: list[list[EpisodeResult]] = [[] for _ in range(n_policies)]
    for idx in range(len(chunks)):
        if idx in done:
            per[owner[idx]].extend(done[idx])
    return per


def _report_data(env_id: str, env_kwargs: dict[str, Any], seeds: list[int],
                 thresholds: Sequence[float], names: Sequence[str],
                 specs: Sequence[PolicySpec], per: Sequence[list[EpisodeResult]]
                 ) -> tuple[dict[str, Any], dict[str, tuple[list[EpisodeResult],
                                                            dict[str, Any]]]]:
    results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]] = {}
    entries = []
    for name, spec, eps in zip(names, specs, per, strict=True):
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
    paired_on = data
    if data.get("partial"):  # pair the seeds every policy has finished
        common = set.intersection(*(set(s) for s in data["seeds_done"].values()))
        paired_on = dict(data, policies=[
            dict(e, episodes=[x for x in e["episodes"] if x["seed"] in common])
            for e in data["policies"]])
    out["paired"] = paired_differences(paired_on)
    out["ranking"] = sorted(out["summary"], key=lambda n: (
        out["summary"][n]["rms_final_misalignment"] is None,
        out["summary"][n]["rms_final_misalignment"] or 0.0))
    return out


def output_dir(out: str | Path | None) -> Path | None:
    return None if out is None else Path(out)
