"""Resolve a policy spec (``baseline:NAME`` or a saved stable-baselines3 model) to a policy.

A saved model is either a ``.zip`` or a run directory written by the
training entry point (``agents/``): ``model.zip``, optionally
``vecnormalize.pkl`` and ``run.json`` with keys ``algo`` ("PPO" | "SAC"),
``env_id``, ``env_kwargs``, ``normalize``, ``seed`` and ``train_seeds``
``[first, last]``.  For a bare ``.zip`` the ``run.json`` and
``vecnormalize.pkl`` beside it (or in its parent directory, for checkpoints)
are used when present; a checkpoint ``<prefix>_<N>_steps.zip`` takes the
``<prefix>_vecnormalize_<N>_steps.pkl`` saved with it.  Every missing or unreadable file raises
:class:`PolicyLoadError` naming it.
"""

from __future__ import annotations

import json
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from alignenv.errors import ConfigError

ALGOS = ("PPO", "SAC", "TD3", "A2C", "DDPG")

#: The names of :data:`alignenv.baselines.BASELINES`, kept here so ``evaluate -h`` and
#: the parsing of ``baseline:NAME`` do not import the simulation (the baselines package
#: imports JSBSim).  ``tests/test_cli.py`` checks it equals the registry.
BASELINE_NAMES: tuple[str, ...] = (
    "straight_and_level", "coordinated_turn", "s_turn", "wing_rock", "pull_up_push_over",
    "speed_change", "wing_rock_then_turn", "greedy_information")

#: How a policy is named on the command line (the epilog of ``evaluate -h``/``compare -h``).
POLICY_HELP = f"""\
POLICY is one of
  baseline:NAME[?key=value&...]
      a scripted maneuver or the greedy information policy, NAME one of
        {", ".join(BASELINE_NAMES[:4])},
        {", ".join(BASELINE_NAMES[4:])};
      key=value pairs override its parameters (values JSON, angles in rad), e.g.
        'baseline:s_turn?bank=0.785&period=10'  (docs/baselines.md lists them)
  MODEL.zip
      a saved stable-baselines3 model; a run.json and vecnormalize.pkl beside it
      (or in its parent directory, for checkpoints) are used
  RUN_DIR
      a run directory of agents/train.py: model.zip, run.json, vecnormalize.pkl"""


class PolicyLoadError(ConfigError):
    """A policy spec, model file, run config or normalization file could not be used."""


@dataclass
class PolicySpec:
    """What a policy string refers to, before the env exists."""

    spec: str
    kind: str  # "baseline" | "sb3"
    name: str
    baseline: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    model_path: Path | None = None
    run_json: Path | None = None
    vecnormalize: Path | None = None
    run_config: dict[str, Any] | None = None

    @property
    def env_id(self) -> str | None:
        return None if self.run_config is None else self.run_config.get("env_id")

    @property
    def env_kwargs(self) -> dict[str, Any] | None:
        return None if self.run_config is None else dict(self.run_config.get("env_kwargs") or {})

    @property
    def train_seeds(self) -> tuple[int, int] | None:
        if self.run_config is None or self.run_config.get("train_seeds") is None:
            return None
        first, last = self.run_config["train_seeds"]
        return int(first), int(last)

    @property
    def seen_seeds(self) -> dict[str, tuple[int, int]]:
        """Every seed range the model saw while it was made (``run.json["seed_ranges"]``:
        training envs, demonstrations, search, validation), else the training seeds."""
        out: dict[str, tuple[int, int]] = {}
        ranges = (self.run_config or {}).get("seed_ranges") or {}
        for label, (first, last) in ranges.items():
            out[str(label)] = (int(first), int(last))
        if self.train_seeds is not None:
            out.setdefault("training", self.train_seeds)
        return out


def _read_run_json(path: Path) -> dict[str, Any]:
    try:
        cfg = json.loads(path.read_text())
    except OSError as exc:
        raise PolicyLoadError(f"cannot read run config {path}: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise PolicyLoadError(f"run config {path} is not valid JSON: {exc}") from exc
    if not isinstance(cfg, dict):
        raise PolicyLoadError(f"run config {path} must hold a JSON object, got "
                              f"{type(cfg).__name__}")
    if "algo" in cfg and str(cfg["algo"]).upper() not in ALGOS:
        raise PolicyLoadError(f"run config {path}: algo={cfg['algo']!r} is not one of {ALGOS}")
    sr = cfg.get("seed_ranges")
    if sr is not None and not (isinstance(sr, dict) and all(
            isinstance(r, list | tuple) and len(r) == 2 and all(isinstance(v, int) for v in r)
            and r[0] <= r[1] for r in sr.values())):
        raise PolicyLoadError(f"run config {path}: seed_ranges={sr!r} must map names to "
                              f"[first, last] integers with first <= last")
    ts = cfg.get("train_seeds")
    if ts is not None and not (isinstance(ts, list | tuple) and len(ts) == 2
                               and all(isinstance(v, int) for v in ts) and ts[0] <= ts[1]):
        raise PolicyLoadError(f"run config {path}: train_seeds={ts!r} must be [first, last] "
                              f"integers with first <= last")
    if "env_kwargs" in cfg and cfg["env_kwargs"] is not None \
            and not isinstance(cfg["env_kwargs"], dict):
        raise PolicyLoadError(f"run config {path}: env_kwargs must be an object")
    return cfg


def parse_policy(spec: str) -> PolicySpec:
    """Parse ``baseline:NAME[?key=value&...]`` or a model path (``.zip`` or run directory)."""
    if spec.startswith("baseline:"):
        body = spec[len("baseline:"):]
        name, _, query = body.partition("?")
        if name not in BASELINE_NAMES:
            raise PolicyLoadError(f"unknown baseline {name!r} in {spec!r}; available: "
                                  f"{', '.join(BASELINE_NAMES)}")
        params: dict[str, Any] = {}
        for item in filter(None, query.split("&")):
            key, eq, value = item.partition("=")
            if not eq:
                raise PolicyLoadError(f"baseline parameter {item!r} in {spec!r} is not key=value")
            try:
                params[key] = json.loads(value)
            except json.JSONDecodeError:
                params[key] = value
            if isinstance(params[key], list):
                params[key] = tuple(params[key])
        return PolicySpec(spec, "baseline", body if query else name, baseline=name,
                          params=params)
    path = Path(spec)
    if path.is_dir():
        model = path / "model.zip"
        if not model.is_file():
            raise PolicyLoadError(f"run directory {path} has no model file {model}")
        run_json = path / "run.json"
        if not run_json.is_file():
            raise PolicyLoadError(f"run directory {path} has no run config {run_json}")
        vn = path / "vecnormalize.pkl"
        cfg = _read_run_json(run_json)
        if cfg.get("normalize") and not vn.is_file():
            raise PolicyLoadError(f"run config {run_json} says normalize=true but {vn} is "
                                  f"missing")
        return PolicySpec(spec, "sb3", path.name, model_path=model, run_json=run_json,
                          vecnormalize=vn if vn.is_file() else None, run_config=cfg)
    if path.suffix == ".zip" or path.exists():
        if not path.is_file():
            raise PolicyLoadError(f"model file {path} does not exist")
        zip_json: Path | None = None
        vn_path: Path | None = None
        m = re.fullmatch(r"(.*)_(\d+)_steps", path.stem)  # SB3 CheckpointCallback naming
        if m is not None:
            ck = path.parent / f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl"
            vn_path = ck if ck.is_file() else None
        for d in (path.parent, path.parent.parent):
            if zip_json is None and (d / "run.json").is_file():
                zip_json = d / "run.json"
            if vn_path is None and (d / "vecnormalize.pkl").is_file():
                vn_path = d / "vecnormalize.pkl"
        zcfg = _read_run_json(zip_json) if zip_json is not None else None
        if zcfg is not None and not zcfg.get("normalize", vn_path is not None):
            vn_path = None
        return PolicySpec(spec, "sb3", path.stem if path.stem != "model" else
                          path.parent.name or path.stem, model_path=path, run_json=zip_json,
                          vecnormalize=vn_path, run_config=zcfg)
    raise PolicyLoadError(f"policy {spec!r} is neither 'baseline:NAME' nor an existing model "
                          f"file or run directory (no file {path})")


class SB3Policy:
    """A loaded stable-baselines3 model with its observation normalization (if any)."""

    def __init__(self, model: Any, vecnormalize: Any | None = None) -> None:
        self.model = model
        self.vecnormalize = vecnormalize

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        o = np.asarray(obs, dtype=np.float32)
        if self.vecnormalize is not None:
            o = self.vecnormalize.normalize_obs(o).astype(np.float32)
        return self.model.predict(o, state=state, episode_start=episode_start,
                                  deterministic=deterministic)


def _load_sb3(spec: PolicySpec, env: Any) -> SB3Policy:
    import stable_baselines3 as sb3

    path = spec.model_path
    assert path is not None
    if not zipfile.is_zipfile(path):
        raise PolicyLoadError(f"model file {path} is not a stable-baselines3 .zip "
                              f"(corrupt or wrong format)")
    algos = [str(spec.run_config["algo"]).upper()] if spec.run_config and \
        spec.run_config.get("algo") else list(ALGOS)
    errors = []
    model = None
    for name in algos:
        cls = getattr(sb3, name)
        try:
            model = cls.load(str(path), device="cpu")
            break
        except Exception as exc:  # noqa: BLE001 - reported below with the file name
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    if model is None:
        raise PolicyLoadError(f"cannot load model file {path} ("
                              + "; ".join(errors) + ")")
    check_spaces(model, env, path)
    vn = None
    if spec.vecnormalize is not None:
        import pickle

        from stable_baselines3.common.vec_env import VecNormalize

        try:
            with open(spec.vecnormalize, "rb") as fh:
                vn = pickle.load(fh)
        except Exception as exc:  # noqa: BLE001
            raise PolicyLoadError(f"cannot load normalization file {spec.vecnormalize}: "
                                  f"{type(exc).__name__}: {exc}") from exc
        if not isinstance(vn, VecNormalize):
            raise PolicyLoadError(f"normalization file {spec.vecnormalize} holds a "
                                  f"{type(vn).__name__}, not a VecNormalize")
        shape = getattr(getattr(vn, "obs_rms", None), "mean", np.zeros(0)).shape
        if vn.norm_obs and shape != env.observation_space.shape:
            raise PolicyLoadError(f"normalization file {spec.vecnormalize} has statistics of "
                                  f"shape {shape}; the env's observations are "
                                  f"{env.observation_space.shape}")
        vn.training = False
        vn.norm_reward = False
    return SB3Policy(model, vn)


def check_spaces(model: Any, env: Any, path: Any) -> None:
    """Refuse a model whose observation or action space does not fit *env*; the message
    names the model file and both shapes (checked when loading, before any episode)."""
    for what, m_space, e_space in (
            ("observations", model.observation_space, env.observation_space),
            ("actions", model.action_space, env.action_space)):
        if getattr(m_space, "shape", None) != getattr(e_space, "shape", None):
            env_id = getattr(getattr(env, "spec", None), "id", None) or "the env"
            raise PolicyLoadError(
                f"model file {path} has {what} of shape {m_space.shape}, {env_id} has "
                f"{what} of shape {e_space.shape}; evaluate it on the env it was trained on "
                f"(--env)")


def build_policy(spec: PolicySpec, env: Any) -> Any:
    """The policy object (``predict`` interface) for *spec* on *env*."""
    if spec.kind == "baseline":
        from alignenv.baselines import make_baseline

        try:
            return make_baseline(spec.baseline or spec.name, env=env, **spec.params)
        except (TypeError, ValueError) as exc:
            raise PolicyLoadError(f"{spec.spec}: {exc}") from exc
    return _load_sb3(spec, env)


def check_seed_overlap(spec: PolicySpec, seeds: list[int]) -> None:
    """Refuse evaluation seeds inside any seed range the model saw while it was made."""
    if not seeds:
        return
    lo, hi = min(seeds), max(seeds)
    for label, (first, last) in spec.seen_seeds.items():
        if lo <= last and hi >= first:
            raise PolicyLoadError(
                f"evaluation seeds {lo}..{hi} overlap the {label} seeds {first}..{last} of "
                f"{spec.spec} (from {spec.run_json}); choose seeds outside every range it saw: "
                + ", ".join(f"{k} {a}..{b}" for k, (a, b) in spec.seen_seeds.items()))
