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


def collect(env_id: str, env_kwargs: dict[str, Any], cfg: PretrainConfig,
            gamma: float, progress: bool = True,
            paired: dict[str, Any] | None = None) -> Demonstrations:
    """Roll out the baseline with DART noise (see the module docs).

    With *paired* (keyword arguments of ``PairedBaselineReward``) the returns are those
    of the paired training reward, so that the value head learns what PPO will see.
    """
    import gymnasium as gym

    env = gym.make(env_id, **env_kwargs)
    if paired is not None:
        from alignenv.envs.wrappers import PairedBaselineReward

        env = PairedBaselineReward(env, **paired)
    policy = make_baseline(cfg.baseline, env=env, **cfg.params)
    rng = np.random.default_rng(cfg.seed)
    obs_l: list[np.ndarray] = []
    act_l: list[np.ndarray] = []
    ret_l: list[np.ndarray] = []
    ep_returns: list[float] = []
    finals: list[float] = []
    it = range(cfg.episodes)
    if progress:
        it = progress_bar(it, desc=f"demonstrations ({cfg.baseline})", unit="episode",
                          leave=True)
    for k in it:
        obs, _ = env.reset(seed=cfg.seed + k)
        rewards: list[float] = []
        done = False
        info: dict[str, Any] = {}
        while not done:
            a = np.asarray(policy.predict(obs, deterministic=True)[0], dtype=np.float32)
            obs_l.append(np.asarray(obs, dtype=np.float32).copy())
            act_l.append(a.copy())
            noisy = np.clip(a + cfg.noise * rng.standard_normal(a.shape), -1.0, 1.0)
            obs, r, term, trunc, info = env.step(noisy.astype(np.float32))
            rewards.append(float(r))
            done = term or trunc
        g = np.zeros(len(rewards))
        acc = 0.0
        for i in range(len(rewards) - 1, -1, -1):
            acc = rewards[i] + gamma * acc
            g[i] = acc
        ret_l.append(g)
        ep_returns.append(float(sum(rewards)))
        finals.append(float(info.get("misalignment", np.nan)))
    env.close()
    return Demonstrations(np.stack(obs_l), np.stack(act_l), np.concatenate(ret_l),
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
