"""Loading and overriding the YAML training configuration (the edge where YAML is read)."""

from __future__ import annotations

import copy
import difflib
import inspect
import math
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import yaml

ALGOS = ("PPO", "SAC")
REQUIRED = ("algo", "policy", "n_timesteps", "n_envs")
#: Every key a config block may hold (the blocks ``pretrain`` and ``search`` check theirs).
TOP_KEYS = (*REQUIRED, "normalize", "env_kwargs", "hyperparams", "paired_baseline",
            "pretrain", "search", "eval_freq", "eval_episodes", "checkpoint_freq")
#: A number in exponent notation without a dot (``1e-4``): YAML 1.1 reads it as a string.
_EXPONENT_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")
#: Constructor arguments that agents/train.py sets itself (or that YAML cannot express).
NOT_HYPERPARAMS = ("self", "policy", "env", "seed", "verbose", "tensorboard_log")


class ConfigFileError(ValueError):
    """A configuration file is missing, unreadable or invalid (the message names it)."""


def load_config(path: str | Path, env_id: str) -> dict[str, Any]:
    """The block of *env_id* in the YAML file *path*, validated."""
    p = Path(path)
    if not p.is_file():
        raise ConfigFileError(f"{p}: config file not found")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigFileError(f"{p}: invalid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigFileError(f"{p}: expected a mapping of env ids to settings")
    if env_id not in data:
        raise ConfigFileError(f"{p}: no settings for env id {env_id!r}; "
                              f"ids in the file: {sorted(data)}")
    cfg = copy.deepcopy(data[env_id])
    validate(cfg, str(p))
    return cfg


def _did_you_mean(name: str, allowed: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def unknown_key_message(field: str, name: str, allowed: Iterable[str]) -> str:
    """``field: unknown key 'name' (did you mean ...?); allowed: a, b, c`` (one line)."""
    allowed = list(allowed)
    return (f"{field}: unknown key {name!r}{_did_you_mean(name, allowed)}; allowed: "
            f"{', '.join(allowed)}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


#: top-level key -> (check, allowed range as text), for the optional scalar keys
_TOP_RANGES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "policy": (lambda v: isinstance(v, str), "a policy name such as MlpPolicy"),
    "normalize": (lambda v: isinstance(v, bool), "true or false"),
    "eval_freq": (lambda v: _is_int(v) and v >= 1, "int >= 1 (agent steps)"),
    "eval_episodes": (lambda v: _is_int(v) and 1 <= v <= 10_000, "int in [1, 10000]"),
    "checkpoint_freq": (lambda v: _is_int(v) and v >= 1, "int >= 1 (agent steps)"),
}


def validate(cfg: dict[str, Any], where: str) -> None:
    if not isinstance(cfg, dict):
        raise ConfigFileError(f"{where}: expected a mapping of settings, got {cfg!r}")
    for key in cfg:
        if key not in TOP_KEYS:
            raise ConfigFileError(unknown_key_message(where, str(key), TOP_KEYS))
    for key in REQUIRED:
        if key not in cfg:
            raise ConfigFileError(f"{where}: missing key {key!r}")
    if cfg["algo"] not in ALGOS:
        raise ConfigFileError(f"{where}: algo={cfg['algo']!r}; allowed: {ALGOS}")
    nt = cfg["n_timesteps"]
    if not (isinstance(nt, int) and not isinstance(nt, bool) and nt >= 0):
        raise ConfigFileError(f"{where}: n_timesteps={nt!r}; allowed: int >= 0")
    if nt == 0 and cfg.get("pretrain") is None and cfg.get("search") is None:
        raise ConfigFileError(f"{where}: n_timesteps=0 trains nothing; allowed: int > 0, or 0 "
                              f"with a pretrain or search block")
    if not (isinstance(cfg["n_envs"], int) and 1 <= cfg["n_envs"] <= 64):
        raise ConfigFileError(f"{where}: n_envs={cfg['n_envs']!r}; allowed: int in [1, 64]")
    for key, (ok, allowed) in _TOP_RANGES.items():
        if key in cfg and not ok(cfg[key]):
            raise ConfigFileError(f"{where}: {key}={cfg[key]!r} is invalid; allowed: {allowed}")
    for key in ("env_kwargs", "hyperparams"):
        if cfg.get(key) is None:
            cfg[key] = {}
        if not isinstance(cfg[key], dict):
            raise ConfigFileError(f"{where}: {key}={cfg[key]!r} is invalid; allowed: a mapping")


def apply_overrides(cfg: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``dotted.key=value`` overrides (values parsed as YAML) to a copy of *cfg*."""
    out = copy.deepcopy(cfg)
    for item in overrides:
        where = f"--set {item}"
        key, sep, raw = item.partition("=")
        parts = key.split(".")
        if not sep or not all(p.strip() for p in parts):
            raise ConfigFileError(f"{where}: expected KEY=VALUE with a dotted KEY (e.g. "
                                  f"hyperparams.learning_rate=1e-4)")
        if parts[0] not in TOP_KEYS:
            raise ConfigFileError(unknown_key_message(where, parts[0], TOP_KEYS))
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
            raise ConfigFileError(f"{where}: the value {raw!r} is not valid YAML ({problem}); "
                                  f"allowed: a YAML scalar, list or mapping, e.g. 1e-4, "
                                  f"true, [64, 64], {{a: 1}}") from None
        if isinstance(value, str) and _EXPONENT_NUMBER.match(value.strip()):
            value = float(value)
        node = out
        for i, part in enumerate(parts[:-1]):
            if node.get(part) is None:
                node[part] = {}
            node = node[part]
            if not isinstance(node, dict):
                raise ConfigFileError(f"{where}: {'.'.join(parts[:i + 1])!r} is {node!r}, not "
                                      f"a mapping, so it has no key {parts[i + 1]!r}; allowed: "
                                      f"set the whole entry, e.g. --set "
                                      f"'{'.'.join(parts[:i + 1])}={{{parts[i + 1]}: ...}}'")
        node[parts[-1]] = value
    validate(out, "--set")
    return out


def hyperparameter_names(algo_cls: type) -> list[str]:
    """The keyword arguments of ``algo_cls.__init__`` a ``hyperparams`` block may set.

    Derived from the SB3 class's constructor signature, less ``policy`` and ``env``
    (the config's ``policy`` and the training env), ``seed``, ``verbose`` and
    ``tensorboard_log`` (set by agents/train.py), private arguments and arguments
    that take a Python class or object (not expressible in YAML).
    """
    names = []
    for name, par in inspect.signature(algo_cls).parameters.items():
        ann = str(par.annotation)
        if (name in NOT_HYPERPARAMS or name.startswith("_")
                or par.kind in (par.VAR_POSITIONAL, par.VAR_KEYWORD)
                or "type[" in ann or "ActionNoise" in ann):
            continue
        names.append(name)
    return sorted(names)


def _opt(check: Callable[[Any], bool]) -> Callable[[Any], bool]:
    return lambda v: v is None or check(v)


def _train_freq(v: Any) -> bool:
    if _is_int(v):
        return v >= 1
    return (isinstance(v, list) and len(v) == 2 and _is_int(v[0]) and v[0] >= 1
            and v[1] in ("step", "episode"))


def _ent_coef(v: Any) -> bool:
    if isinstance(v, str):  # SAC: "auto" or "auto_<initial value>"
        head, _, init = v.partition("_")
        if head != "auto":
            return False
        try:
            return not init or float(init) > 0.0
        except ValueError:
            return False
    return _is_real(v) and v >= 0.0


#: hyperparameter -> (check, allowed range as text); names absent here are left to SB3
#: (the model is built once before the run starts, so its own checks run early too)
HYPERPARAM_RANGES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "learning_rate": (lambda v: _is_real(v) and 0.0 < v <= 1.0, "float in (0, 1]"),
    "n_steps": (lambda v: _is_int(v) and v >= 1, "int >= 1"),
    "batch_size": (lambda v: _is_int(v) and v >= 1, "int >= 1"),
    "n_epochs": (lambda v: _is_int(v) and v >= 1, "int >= 1"),
    "gamma": (lambda v: _is_real(v) and 0.0 < v <= 1.0, "float in (0, 1]"),
    "gae_lambda": (lambda v: _is_real(v) and 0.0 <= v <= 1.0, "float in [0, 1]"),
    "clip_range": (lambda v: _is_real(v) and v > 0.0, "float > 0"),
    "clip_range_vf": (_opt(lambda v: _is_real(v) and v > 0.0), "null or float > 0"),
    "normalize_advantage": (lambda v: isinstance(v, bool), "true or false"),
    "ent_coef": (_ent_coef, "float >= 0 (SAC also 'auto' or 'auto_<float > 0>')"),
    "vf_coef": (lambda v: _is_real(v) and v >= 0.0, "float >= 0"),
    "max_grad_norm": (lambda v: _is_real(v) and v > 0.0, "float > 0"),
    "use_sde": (lambda v: isinstance(v, bool), "true or false"),
    "use_sde_at_warmup": (lambda v: isinstance(v, bool), "true or false"),
    "sde_sample_freq": (lambda v: _is_int(v) and (v == -1 or v >= 1),
                        "-1 (only at the start of a rollout) or int >= 1"),
    "target_kl": (_opt(lambda v: _is_real(v) and v > 0.0), "null or float > 0"),
    "stats_window_size": (lambda v: _is_int(v) and v >= 1, "int >= 1"),
    "buffer_size": (lambda v: _is_int(v) and v >= 1, "int >= 1"),
    "learning_starts": (lambda v: _is_int(v) and v >= 0, "int >= 0"),
    "tau": (lambda v: _is_real(v) and 0.0 < v <= 1.0, "float in (0, 1]"),
    "train_freq": (_train_freq, "int >= 1 or [int >= 1, step|episode]"),
    "gradient_steps": (lambda v: _is_int(v) and (v == -1 or v >= 1),
                       "int >= 1, or -1 (as many as environment steps)"),
    "target_update_interval": (lambda v: _is_int(v) and v >= 1, "int >= 1"),
    "target_entropy": (lambda v: v == "auto" or _is_real(v), "'auto' or a float"),
    "optimize_memory_usage": (lambda v: isinstance(v, bool), "true or false"),
    "policy_kwargs": (_opt(lambda v: isinstance(v, dict)), "null or a mapping"),
    "rollout_buffer_kwargs": (_opt(lambda v: isinstance(v, dict)), "null or a mapping"),
    "replay_buffer_kwargs": (_opt(lambda v: isinstance(v, dict)), "null or a mapping"),
    "device": (lambda v: isinstance(v, str) and bool(v), "'auto', 'cpu', 'cuda', ..."),
}


def check_hyperparams(algo_cls: type, hp: dict[str, Any]) -> None:
    """Refuse unknown names (listing those of ``algo_cls``) and values out of range.

    Raises :class:`ConfigFileError` naming ``hyperparams.<name>``.
    """
    allowed = hyperparameter_names(algo_cls)
    for name, value in hp.items():
        if name not in allowed:
            raise ConfigFileError(
                f"hyperparams.{name}: not a {algo_cls.__name__} hyperparameter"
                f"{_did_you_mean(str(name), allowed)}; allowed: {', '.join(allowed)}")
        if name in HYPERPARAM_RANGES:
            ok, text = HYPERPARAM_RANGES[name]
            if not ok(value):
                raise ConfigFileError(f"hyperparams.{name}={value!r} is invalid; "
                                      f"allowed: {text}")
    arch = (hp.get("policy_kwargs") or {}).get("net_arch")
    if arch is not None and not _net_arch(arch):
        raise ConfigFileError(f"hyperparams.policy_kwargs.net_arch={arch!r} is invalid; allowed: "
                              f"a list of layer sizes (ints >= 1), e.g. [64, 64], or "
                              f"{{pi: [...], vf: [...]}} (PPO) / {{pi: [...], qf: [...]}} (SAC)")


def _net_arch(v: Any) -> bool:
    def sizes(x: Any) -> bool:
        return isinstance(x, list) and all(_is_int(n) and n >= 1 for n in x)

    if isinstance(v, dict):
        return bool(v) and set(v) <= {"pi", "vf", "qf"} and all(sizes(x) for x in v.values())
    return sizes(v)


def checked_fields(block: str, d: dict[str, Any],
                   ranges: dict[str, tuple[type | tuple[type, ...], Any, str]]
                   ) -> dict[str, Any]:
    """The entries of config block *block* (mapping *d*) named in *ranges*, checked.

    *ranges* maps a key to ``(type, check, allowed range as text)``, the type a class or
    a tuple of them (``(str, type(None))``: a string or null); ints are accepted
    for floats, bools for neither.  A bad value raises ``ValueError`` naming
    ``block.key``, the value and the allowed range.  Keys absent from *d* are left out.
    """
    kw: dict[str, Any] = {}
    for key, (typ, ok, allowed) in ranges.items():
        if key not in d:
            continue
        v = d[key]
        if typ is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, typ) or isinstance(v, bool) or not ok(v):
            raise ValueError(f"{block}.{key}={v!r}; allowed: {allowed}")
        kw[key] = v
    return kw
