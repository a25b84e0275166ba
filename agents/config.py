"""Loading and overriding the YAML training configuration (the edge where YAML is read)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

ALGOS = ("PPO", "SAC")
REQUIRED = ("algo", "policy", "n_timesteps", "n_envs")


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


def validate(cfg: dict[str, Any], where: str) -> None:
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
    for key in ("env_kwargs", "hyperparams"):
        if not isinstance(cfg.setdefault(key, {}), dict):
            raise ConfigFileError(f"{where}: {key} must be a mapping")


def apply_overrides(cfg: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``dotted.key=value`` overrides (values parsed as YAML) to a copy of *cfg*."""
    out = copy.deepcopy(cfg)
    for item in overrides:
        if "=" not in item:
            raise ConfigFileError(f"override {item!r}: expected KEY=VALUE (e.g. "
                                  f"hyperparams.learning_rate=1e-4)")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ConfigFileError(f"override {item!r}: invalid value: {exc}") from exc
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigFileError(f"override {item!r}: {part!r} is not a mapping")
        node[parts[-1]] = value
    validate(out, "overrides")
    return out


def checked_fields(block: str, d: dict[str, Any],
                   ranges: dict[str, tuple[type, Any, str]]) -> dict[str, Any]:
    """The entries of config block *block* (mapping *d*) named in *ranges*, checked.

    *ranges* maps a key to ``(type, check, allowed range as text)``; ints are accepted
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
