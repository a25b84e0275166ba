"""Baseline policies for the transfer-alignment envs (numpy only; no gymnasium import).

Scripted maneuvers (:mod:`alignenv.baselines.scripted`) fly the schedules of
:mod:`alignenv.sim.maneuvers` through the autopilot action space; the greedy
information policy (:mod:`alignenv.baselines.greedy`) picks, at each agent
step, the candidate command whose predicted filter covariance shrinks the
misalignment uncertainty most.  All have the stable-baselines3 interface
``predict(obs, state=None, episode_start=None, deterministic=True)``.

>>> policy = make_baseline("coordinated_turn", env=env)      # doctest: +SKIP
>>> action, _ = policy.predict(obs)                          # doctest: +SKIP

Defaults are tuned on ``alignenv/TransferAlign-v0`` (``studies/tune_baselines.py``,
``docs/baselines.md``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from alignenv.baselines.greedy import GreedyInformationPolicy
from alignenv.baselines.scripted import (
    CoordinatedTurnPolicy,
    PullUpPushOverPolicy,
    ScheduledPolicy,
    SpeedChangePolicy,
    StraightAndLevel,
    STurnPolicy,
    WingRockPolicy,
    WingRockThenTurnPolicy,
)

#: name -> policy class (tuned defaults are the classes' field defaults).
BASELINE_CLASSES: dict[str, type] = {
    "straight_and_level": StraightAndLevel,
    "coordinated_turn": CoordinatedTurnPolicy,
    "s_turn": STurnPolicy,
    "wing_rock": WingRockPolicy,
    "pull_up_push_over": PullUpPushOverPolicy,
    "speed_change": SpeedChangePolicy,
    "wing_rock_then_turn": WingRockThenTurnPolicy,
    "greedy_information": GreedyInformationPolicy,
}
BASELINES: tuple[str, ...] = tuple(BASELINE_CLASSES)
SCRIPTED: tuple[str, ...] = tuple(n for n in BASELINES if n != "greedy_information")


def _env_params(env: Any) -> dict[str, float]:
    base = getattr(env, "unwrapped", env)
    out: dict[str, float] = {}
    opts = getattr(base, "options", None)
    if opts is not None:
        out["duration"] = float(opts.episode.duration)
        out["max_bank"] = float(opts.action.max_bank)
        out["max_load_factor_offset"] = float(opts.action.max_load_factor_offset)
        out["max_airspeed_offset"] = float(opts.action.max_airspeed_offset)
    return out


def make_baseline(name: str, env: Any = None, **params: Any) -> Any:
    """Build baseline *name* (one of :data:`BASELINES`) with *params* overriding its defaults.

    With *env* the episode duration and the action scaling are read from it
    (explicit *params* win); ``greedy_information`` requires it.  Unknown names
    or parameters raise ``ValueError`` listing the allowed ones.
    """
    if name not in BASELINE_CLASSES:
        raise ValueError(f"unknown baseline {name!r}; available: {', '.join(BASELINES)}")
    cls = BASELINE_CLASSES[name]
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(params) - fields
    if unknown:
        raise ValueError(f"baseline {name!r} has no parameter(s) {sorted(unknown)}; "
                         f"allowed: {sorted(fields - {'env'})}")
    if name == "greedy_information":
        if env is None:
            raise ValueError("baseline 'greedy_information' needs the env: "
                             "make_baseline('greedy_information', env=env)")
        return cls(env=env, **params)
    kw: dict[str, Any] = {}
    if env is not None:
        base = getattr(env, "unwrapped", env)
        opts = getattr(base, "options", None)
        if opts is not None and opts.action.mode != "autopilot":
            raise ValueError(f"baseline {name!r} flies the autopilot action space; the env's "
                             f"action mode is {opts.action.mode!r}")
        kw.update(_env_params(env))
    kw.update(params)
    return cls(**kw)


__all__ = ["BASELINES", "BASELINE_CLASSES", "SCRIPTED", "CoordinatedTurnPolicy",
           "GreedyInformationPolicy", "PullUpPushOverPolicy", "STurnPolicy",
           "ScheduledPolicy", "SpeedChangePolicy", "StraightAndLevel", "WingRockPolicy",
           "WingRockThenTurnPolicy", "make_baseline"]
