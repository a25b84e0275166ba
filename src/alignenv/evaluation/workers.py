"""The worker side of ``alignenv evaluate/compare``: fly a chunk of seeded episodes.

:func:`fly_chunk` is the module-level function the runner hands to an execution
backend (:mod:`alignenv.execution`): one call is one task, the flight of one policy on
a few consecutive seeds (a :class:`Chunk`).  It runs in this process (``serial``), in a
local worker process (``local``) or in a Ray worker (``ray``), and returns the
:class:`~alignenv.evaluation.episodes.EpisodeResult` of every seed of the chunk, in the
chunk's order (with their recordings for ``--export``: numpy arrays, picklable).

Building an env (~1 s) and loading a model cost far more than a short episode, so each
process keeps them in a cache keyed by ``(env id, env kwargs as JSON, policy spec)``:
the first chunk a process flies for a policy builds its env and the policy on it, later
chunks reuse both.  Every policy has its own env, as in the serial runner before the
backends.  Episodes depend on their seed only (``env.reset(seed=s)`` gives the same bits
whatever ran before), so the results do not depend on which process flies which chunk.

A chunk flies as one batch: its seeds are the slots of one vector env
(:func:`alignenv.evaluation.episodes.run_episodes`; an SB3 model's ``predict`` or a scripted
baseline's runs on all slots at once), cached per slot count like the env.  Two kinds of
episode fly one at a time on the single env instead (:func:`~alignenv.evaluation.episodes.
run_episode`; the same results): the recorded ones (``--export`` attaches its recorder to
the single env's pipeline) and every episode of ``baseline:greedy_information``, which plans
on a copy of its env's filter.

Nothing is refused here that the runner has not already checked in the main process
(the env kwargs, the policy specs, the model files): a worker only repeats the builds.
Model files must therefore be readable at the same path on every worker (always true
for ``local``; on a Ray cluster, a shared file system or the same checkout on every node).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from alignenv.evaluation.episodes import (
    EpisodeResult,
    make_vector_env,
    run_episode,
    run_episodes,
)
from alignenv.evaluation.policies import PolicySpec


@dataclass(frozen=True)
class Chunk:
    """One task: *spec* flown on *env_id* (``env_kwargs`` as JSON) for every seed of
    *seeds*, recording the first *record* of them (``--export``)."""

    env_id: str
    env_kwargs_json: str
    spec: PolicySpec
    seeds: tuple[int, ...]
    thresholds: tuple[float, ...]
    record: int = 0

    @property
    def key(self) -> tuple[str, str, str]:
        """The cache key of the env and policy this chunk flies."""
        return self.env_id, self.env_kwargs_json, self.spec.spec


class ChunkInterrupted(KeyboardInterrupt):
    """Ctrl-C while a chunk flies in this process (``serial``): carries the episodes of
    the chunk that had finished, so the partial report keeps them."""

    def __init__(self, results: list[EpisodeResult]) -> None:
        super().__init__(results)  # args: picklable
        self.results = results


def kwargs_json(env_kwargs: dict[str, Any]) -> str:
    """The env kwargs as canonical JSON (the cache key; ``json.loads`` gives them back)."""
    return json.dumps(env_kwargs, sort_keys=True)


#: This process's envs and policies: ``Chunk.key`` -> ``(env, policy)``.
_CACHE: dict[tuple[str, str, str], tuple[Any, Any]] = {}
#: This process's vector envs: ``(env id, env kwargs as JSON, slots)`` -> vector env.
_VECTOR: dict[tuple[str, str, int], Any] = {}


def prime(chunk_key: tuple[str, str, str], env: Any, policy: Any) -> None:
    """Put an env and policy built elsewhere in this process into the cache (the runner
    does it for the first policy, which it has built on its pre-flight env)."""
    _CACHE.setdefault(chunk_key, (env, policy))


def clear_cache() -> None:
    """Close and forget this process's envs (the runner calls it after a run)."""
    while _CACHE:
        _, (env, _policy) = _CACHE.popitem()
        env.close()
    while _VECTOR:
        _VECTOR.popitem()[1].close()


def _env_and_policy(chunk: Chunk) -> tuple[Any, Any]:
    hit = _CACHE.get(chunk.key)
    if hit is None:
        from alignenv.evaluation.policies import build_policy
        from alignenv.evaluation.runner import make_env

        env = make_env(chunk.env_id, json.loads(chunk.env_kwargs_json))
        try:
            policy = build_policy(chunk.spec, env)
        except BaseException:
            env.close()
            raise
        hit = _CACHE[chunk.key] = (env, policy)
    return hit


def batched(spec: PolicySpec) -> bool:
    """Whether *spec*'s episodes fly as a vector-env batch: SB3 models and the scripted
    baselines (the greedy information policy plans on its own single env)."""
    return spec.kind == "sb3" or (spec.baseline or spec.name) != "greedy_information"


def _vector_env(chunk: Chunk, n: int) -> Any:
    key = (chunk.env_id, chunk.env_kwargs_json, int(n))
    if key not in _VECTOR:
        _VECTOR[key] = make_vector_env(chunk.env_id, n, json.loads(chunk.env_kwargs_json))
    return _VECTOR[key]


def fly_chunk(chunk: Chunk) -> list[EpisodeResult]:
    """Fly every seed of *chunk* (see the module docstring); results in seed order."""
    env, policy = _env_and_policy(chunk)
    single = chunk.record if batched(chunk.spec) else len(chunk.seeds)
    out: list[EpisodeResult] = []
    try:
        for i, s in enumerate(chunk.seeds[:single]):
            out.append(run_episode(env, policy, s, chunk.thresholds, record=i < chunk.record))
        rest = list(chunk.seeds[single:])
        if rest:
            out.extend(run_episodes(_vector_env(chunk, len(rest)), policy, rest,
                                    chunk.thresholds))
    except KeyboardInterrupt as exc:
        if isinstance(exc, ChunkInterrupted):
            raise
        raise ChunkInterrupted(out) from exc
    return out


__all__ = ["Chunk", "ChunkInterrupted", "batched", "clear_cache", "fly_chunk", "kwargs_json",
           "prime"]
