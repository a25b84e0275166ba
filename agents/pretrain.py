"""Warm start of an SB3 actor-critic policy from a scripted baseline (behaviour cloning).

Reinforcement learning from scratch on ``TransferAlign-v0`` spends most of its budget
finding out that the aircraft has to turn at all; the scripted S-turn already sits on
the sensor-error floor.  With ``pretrain`` in the training config the policy first
imitates a baseline, then PPO improves on it with the env's own reward:

1. *Demonstrations*: ``episodes`` episodes of the baseline on seeds ``seed, seed+1, ...``
   (disjoint from training and evaluation seeds).  The executed action is the
   baseline's action plus Gaussian noise of standard deviation ``noise`` (clipped to
   [-1, 1]), the recorded label is the baseline's clean action: the states the policy
   will visit when it deviates a little are in the data set (DART, Laskey et al. 2017).
2. *Observation statistics*: the ``VecNormalize`` running mean/variance are updated
   with the demonstration observations, so the network sees them normalized as PPO
   will show them.
3. *Fit*: ``epochs`` passes of Adam over minibatches, minimizing the squared error of
   the policy's mean action to the label plus the squared error of the value head to
   the discounted return-to-go of the demonstrations (so that PPO's first advantages
   are not those of a random critic).  The log standard deviation is left as
   configured (``policy_kwargs.log_std_init``).

The config block (all keys optional except ``baseline``)::

    pretrain:
      baseline: s_turn      # a name of alignenv.baselines.SCRIPTED
      params: {}            # baseline parameters (default: its tuned defaults)
      episodes: 16
      noise: 0.3
      epochs: 40
      batch_size: 256
      learning_rate: 1.0e-3
      seed: 70000
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.config import checked_fields
from alignenv.baselines import SCRIPTED, make_baseline
from alignenv.progress import progress_bar

#: pretrain key -> (type, check, allowed range as text)
_RANGES: dict[str, tuple[type, Any, str]] = {
    "episodes": (int, lambda v: 1 <= v <= 10_000, "int in [1, 10000]"),
    "noise": (float, lambda v: 0.0 <= v <= 2.0, "float in [0, 2]"),
    "epochs": (int, lambda v: 0 <= v <= 10_000, "int in [0, 10000]"),
    "batch_size": (int, lambda v: 1 <= v <= 1_000_000, "int in [1, 1e6]"),
    "learning_rate": (float, lambda v: 0.0 < v <= 1.0, "float in (0, 1]"),
    "seed": (int, lambda v: 0 <= v < 2**31, "int in [0, 2**31)"),
}


@dataclass(frozen=True)
class PretrainConfig:
    """Validated ``pretrain`` block of a training config (see the module docs)."""

    baseline: str
    params: dict[str, Any] = field(default_factory=dict)
    episodes: int = 16
    noise: float = 0.3
    epochs: int = 40
    batch_size: int = 256
    learning_rate: float = 1.0e-3
    seed: int = 70_000

    @classmethod
    def from_dict(cls, d: Any) -> PretrainConfig:
        if not isinstance(d, dict):
            raise ValueError(f"pretrain must be a mapping; got {d!r}")
        unknown = set(d) - {"baseline", "params", *_RANGES}
        if unknown:
            raise ValueError(f"pretrain: unknown key(s) {sorted(unknown)}; allowed: "
                             f"{sorted({'baseline', 'params', *_RANGES})}")
        name = d.get("baseline")
        if name not in SCRIPTED:
            raise ValueError(f"pretrain.baseline={name!r}; allowed: {', '.join(SCRIPTED)}")
        params = d.get("params") or {}
        if not isinstance(params, dict):
            raise ValueError(f"pretrain.params must be a mapping; got {params!r}")
        kw = checked_fields("pretrain", d, _RANGES)
        return cls(baseline=name, params=dict(params), **kw)


@dataclass
class Demonstrations:
    obs: np.ndarray       # (N, obs_dim) raw observations
    actions: np.ndarray   # (N, act_dim) the baseline's clean actions
    returns: np.ndarray   # (N,) discounted return-to-go of the executed episode
    episode_returns: list[float]
    final_misalignment: list[float]


def episode_seeds(cfg: PretrainConfig, paired: dict[str, Any] | None = None) -> list[int]:
    """The env seed of every demonstration: ``seed + k``, or with the paired reward the
    seed its wrapper draws from ``seed + k`` (``PairedBaselineReward.reset``)."""
    seeds = [cfg.seed + k for k in range(cfg.episodes)]
    if paired is None:
        return seeds
    return [int(np.random.default_rng(s).integers(0, 2**31 - 1)) for s in seeds]


def collect(env_id: str, env_kwargs: dict[str, Any], cfg: PretrainConfig,
            gamma: float, progress: bool = True,
            paired: dict[str, Any] | None = None) -> Demonstrations:
    """Roll out the baseline with DART noise (see the module docs), every episode one
    slot of one vector-env batch.

    The noise of episode ``k`` at step ``t`` is the same draw of ``default_rng(seed)`` as
    when the episodes flew one after the other (episode-major, ``max_steps`` steps each;
    an episode that terminates early leaves its remaining draws unused).  With *paired*
    (keyword arguments of ``PairedBaselineReward``) the returns are those of the paired
    training reward, so that the value head learns what PPO will see: the clean baseline
    flies the same episode seeds in the same batch (the wrapper's shadow) and its
    alignment term is subtracted step by step.
    """
    import gymnasium as gym

    from alignenv.evaluation.episodes import fly_batch, make_vector_env

    probe = gym.make(env_id, **env_kwargs)
    try:
        policy = make_baseline(cfg.baseline, env=probe, **cfg.params)
        shadow_policy = (None if paired is None else
                         make_baseline(paired["baseline"], env=probe,
                                       **(paired.get("params") or {})))
        max_steps = int(probe.unwrapped.max_steps)
    finally:
        probe.close()
    seeds = episode_seeds(cfg, paired)
    k = len(seeds)
    shadow = shadow_policy is not None
    venv = make_vector_env(env_id, 2 * k if shadow else k, env_kwargs)
    noise = cfg.noise * np.random.default_rng(cfg.seed).standard_normal((k, max_steps, 3))
    t = 0
    labels: np.ndarray | None = None
    obs_l: list[list[np.ndarray]] = [[] for _ in range(k)]
    act_l: list[list[np.ndarray]] = [[] for _ in range(k)]
    rew_l: list[list[float]] = [[] for _ in range(k)]
    base_l: list[list[float]] = [[] for _ in range(k)]

    def act(obs: np.ndarray) -> np.ndarray:
        nonlocal labels
        labels = np.asarray(policy.predict(obs[:k], deterministic=True)[0], dtype=np.float32)
        noisy = np.clip(labels + noise[:, min(t, max_steps - 1)], -1.0, 1.0).astype(np.float32)
        if shadow_policy is None:
            return noisy
        clean = np.asarray(shadow_policy.predict(obs[k:], deterministic=True)[0],
                           dtype=np.float32)
        return np.concatenate([noisy, clean])

    def on_step(obs: np.ndarray, _a: np.ndarray, reward: np.ndarray, running: np.ndarray,
                info: dict[str, Any]) -> None:
        nonlocal t
        assert labels is not None
        align = np.asarray(info["reward_terms"]["alignment"], dtype=float)
        for i in range(k):
            if running[i]:
                obs_l[i].append(np.asarray(obs[i], dtype=np.float32).copy())
                act_l[i].append(labels[i].copy())
                rew_l[i].append(float(reward[i]))
            if shadow and running[k + i]:
                base_l[i].append(float(align[k + i]))
        t += 1

    bar = progress_bar(total=k, desc=f"demonstrations ({cfg.baseline})", unit="episode",
                       leave=True) if progress else None
    try:
        eps = fly_batch(venv, act, seeds + seeds if shadow else seeds, on_step=on_step)
    finally:
        venv.close()
        if bar is not None:
            bar.update(k)
            bar.close()
    ret_l, ep_returns = [], []
    for i in range(k):
        r = np.asarray(rew_l[i])
        if shadow:  # r'_t = r_t - a^b_t (PairedBaselineReward.step)
            b = np.zeros(len(r))
            m = min(len(r), len(base_l[i]))
            b[:m] = base_l[i][:m]
            r = r - b
        g = np.zeros(len(r))
        acc = 0.0
        for j in range(len(r) - 1, -1, -1):
            acc = r[j] + gamma * acc
            g[j] = acc
        ret_l.append(g)
        ep_returns.append(float(sum(r.tolist())))
    finals = [float(e.final_info.get("misalignment", np.nan)) for e in eps[:k]]
    return Demonstrations(np.stack([o for ep in obs_l for o in ep]),
                          np.stack([a for ep in act_l for a in ep]), np.concatenate(ret_l),
                          ep_returns, finals)


def fit(model: Any, venv: Any, demos: Demonstrations, cfg: PretrainConfig,
        progress: bool = True) -> dict[str, float]:
    """Behaviour-clone *demos* into ``model.policy`` (mean action and value head).

    *venv* is the training env; if it is a ``VecNormalize`` its observation
    statistics are updated with the demonstrations first.  Returns the final mean
    squared errors of action and value.
    """
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    obs = demos.obs
    if isinstance(venv, VecNormalize) and venv.norm_obs:
        venv.obs_rms.update(obs.astype(np.float64))
        obs = venv.normalize_obs(obs)
    policy = model.policy
    device = policy.device
    o = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device)
    a = torch.as_tensor(demos.actions, dtype=torch.float32, device=device)
    g = torch.as_tensor(demos.returns, dtype=torch.float32, device=device)
    params = [p for n, p in policy.named_parameters() if n != "log_std"]
    opt = torch.optim.Adam(params, lr=cfg.learning_rate)
    gen = torch.Generator().manual_seed(cfg.seed)
    n = o.shape[0]
    last = {"action_mse": float("nan"), "value_mse": float("nan")}
    it = range(cfg.epochs)
    if progress:
        it = progress_bar(it, desc="behaviour cloning", unit="epoch", leave=True)
    policy.set_training_mode(True)
    for _ in it:
        perm = torch.randperm(n, generator=gen)
        sa = sv = 0.0
        for s in range(0, n, cfg.batch_size):
            idx = perm[s:s + cfg.batch_size]
            dist = policy.get_distribution(o[idx])
            mean = dist.distribution.mean
            value = policy.predict_values(o[idx]).flatten()
            la = torch.mean((mean - a[idx]) ** 2)
            lv = torch.mean((value - g[idx]) ** 2)
            opt.zero_grad()
            (la + lv).backward()
            opt.step()
            sa += la.item() * len(idx)
            sv += lv.item() * len(idx)
        last = {"action_mse": sa / n, "value_mse": sv / n}
    policy.set_training_mode(False)
    return last
