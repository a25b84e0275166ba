"""Train a stable-baselines3 agent on an alignenv environment.

    python agents/train.py --env alignenv/TransferAlign-v0 --config configs/ppo.yaml \
        [--n-timesteps N] [--seed S] [--set hyperparams.learning_rate=1e-4 ...] \
        [--out runs] [--name NAME] [--resume CHECKPOINT.zip]

Each run writes a new directory (never overwritten) holding: ``model.zip``,
``vecnormalize.pkl`` (if normalizing), ``config.yaml`` (the resolved
configuration), ``command.txt`` (the exact command), ``versions.json``,
``run.json`` (algo, env id and kwargs, seeds: what evaluation needs),
``checkpoints/``, ``eval/`` and TensorBoard logs in ``tb/``.

Training seeds: env ``i`` of ``n_envs`` is seeded ``seed + i`` and then runs
on its own stream; evaluation (``alignenv evaluate``) uses seeds from 100000
and refuses an overlap with ``run.json["train_seeds"]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.config import ConfigFileError, apply_overrides, load_config  # noqa: E402
from agents.pretrain import PretrainConfig  # noqa: E402
from agents.search import SearchConfig  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="alignenv/TransferAlign-v0")
    p.add_argument("--config", default=str(ROOT / "configs" / "ppo.yaml"))
    p.add_argument("--n-timesteps", type=int, default=None)
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a config entry (dotted key)")
    p.add_argument("--out", default="runs", help="parent directory of run directories")
    p.add_argument("--name", default=None, help="run directory name (default: generated)")
    p.add_argument("--resume", default=None, metavar="ZIP",
                   help="continue from a saved model or checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--vec", choices=("subproc", "dummy"), default="subproc")
    return p.parse_args(argv)


def versions() -> dict[str, str]:
    import gymnasium
    import jsbsim
    import numpy
    import stable_baselines3
    import torch

    import alignenv

    return {"python": platform.python_version(), "platform": platform.platform(),
            "alignenv": alignenv.__version__, "numpy": numpy.__version__,
            "gymnasium": gymnasium.__version__, "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__, "jsbsim": getattr(jsbsim, "__version__", "?")}


def paired_baseline(value: Any) -> dict[str, Any] | None:
    """The ``paired_baseline`` config entry (a baseline name or ``{baseline, params}``) as
    keyword arguments of :class:`alignenv.envs.wrappers.PairedBaselineReward`."""
    if value is None:
        return None
    from alignenv.baselines import SCRIPTED

    if isinstance(value, str):
        value = {"baseline": value}
    if not isinstance(value, dict) or set(value) - {"baseline", "params"}:
        raise ConfigFileError(f"paired_baseline={value!r}; allowed: a baseline name or "
                              f"{{baseline: NAME, params: {{...}}}}")
    if value.get("baseline") not in SCRIPTED:
        raise ConfigFileError(f"paired_baseline.baseline={value.get('baseline')!r}; allowed: "
                              f"{', '.join(SCRIPTED)}")
    return {"baseline": value["baseline"], "params": dict(value.get("params") or {})}


def make_run_dir(out: str, name: str | None, env_id: str, algo: str, seed: int) -> Path:
    if name is None:
        short = env_id.split("/")[-1].replace("-", "_")
        name = f"{short}_{algo.lower()}_s{seed}_{time.strftime('%Y%m%d-%H%M%S')}"
    run = Path(out) / name
    if run.exists():
        raise SystemExit(f"run directory {run} already exists; choose another --name "
                         f"(runs are never overwritten)")
    run.mkdir(parents=True)
    return run


def train(args: argparse.Namespace) -> Path:
    t_start = time.time()
    try:
        cfg = load_config(args.config, args.env)
        if args.n_timesteps is not None:
            args.overrides.append(f"n_timesteps={args.n_timesteps}")
        if args.n_envs is not None:
            args.overrides.append(f"n_envs={args.n_envs}")
        cfg = apply_overrides(cfg, args.overrides)
        pretrain_cfg = (PretrainConfig.from_dict(cfg["pretrain"])
                        if cfg.get("pretrain") is not None else None)
        paired = paired_baseline(cfg.get("paired_baseline"))
        search_cfg = (SearchConfig.from_dict(cfg["search"])
                      if cfg.get("search") is not None else None)
        if search_cfg is not None and search_cfg.iterations > 0 and (
                cfg["algo"] != "PPO" or cfg["policy"] != "MlpPolicy"):
            raise ValueError(f"search: algo={cfg['algo']!r}, policy={cfg['policy']!r}; allowed: "
                             f"algo PPO with policy MlpPolicy (the search acts on its actor "
                             f"network), or search.iterations=0")
    except (ConfigFileError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from None

    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import (
        CallbackList,
        CheckpointCallback,
        EvalCallback,
    )
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from agents.callbacks import AlignmentMetricsCallback
    from agents.pretrain import collect, fit

    torch.set_num_threads(1)
    algo_cls: Any = {"PPO": PPO, "SAC": SAC}[cfg["algo"]]
    env_id = f"alignenv:{args.env}"  # "module:id" so worker processes register the ids
    n_envs = int(cfg["n_envs"])
    vec_cls = SubprocVecEnv if (args.vec == "subproc" and n_envs > 1) else DummyVecEnv
    run = make_run_dir(args.out, args.name, args.env, cfg["algo"], args.seed)
    (run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    (run / "command.txt").write_text(shlex.join([sys.executable] + sys.argv) + "\n")
    (run / "versions.json").write_text(json.dumps(versions(), indent=2) + "\n")
    meta = {"algo": cfg["algo"], "env_id": args.env, "env_kwargs": cfg["env_kwargs"],
            "normalize": bool(cfg.get("normalize", False)), "seed": args.seed,
            "train_seeds": [args.seed, args.seed + n_envs - 1],
            "resumed_from": args.resume}
    ranges: dict[str, list[int]] = {"training": list(meta["train_seeds"]),
                                    "eval_callback": [50_000 + args.seed] * 2}
    if pretrain_cfg is not None and not args.resume:
        ranges["pretrain"] = [pretrain_cfg.seed, pretrain_cfg.seed + pretrain_cfg.episodes - 1]
    if search_cfg is not None and search_cfg.iterations > 0:
        ranges["search"] = [search_cfg.seed,
                            search_cfg.seed + search_cfg.iterations * search_cfg.episodes - 1]
        ranges["validation"] = [search_cfg.validation_seed,
                                search_cfg.validation_seed + search_cfg.validation_episodes - 1]
    meta["seed_ranges"] = ranges  # every seed the model sees; evaluation refuses them all
    (run / "run.json").write_text(json.dumps(meta, indent=2) + "\n")

    wrapper: dict[str, Any] = {}
    if paired is not None:  # training reward only; the eval env keeps the env's reward
        from alignenv.envs.wrappers import PairedBaselineReward

        wrapper = {"wrapper_class": PairedBaselineReward, "wrapper_kwargs": paired}
        meta["paired_baseline"] = paired
        (run / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
    venv = make_vec_env(env_id, n_envs=n_envs, seed=args.seed, vec_env_cls=vec_cls,
                        env_kwargs=cfg["env_kwargs"], **wrapper)
    eval_env = make_vec_env(env_id, n_envs=1, seed=50_000 + args.seed,
                            env_kwargs=cfg["env_kwargs"])
    if args.resume:
        resume = Path(args.resume)
        if not resume.is_file():
            raise SystemExit(f"error: --resume {resume}: file not found")
        vn = resume.parent / "vecnormalize.pkl"
        if meta["normalize"]:
            if vn.is_file():
                venv = VecNormalize.load(str(vn), venv)
            else:
                venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
        try:
            model = algo_cls.load(str(resume), env=venv, tensorboard_log=str(run / "tb"))
        except Exception as exc:
            raise SystemExit(f"error: --resume {resume}: cannot load model: {exc}") from None
    else:
        if meta["normalize"]:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
        model = algo_cls(cfg["policy"], venv, seed=args.seed, verbose=0,
                         tensorboard_log=str(run / "tb"), **cfg["hyperparams"])
    if meta["normalize"]:
        eval_env = VecNormalize(eval_env, norm_obs=True, norm_reward=False, training=False)
        eval_env.obs_rms = venv.obs_rms  # share statistics with the training env
    if pretrain_cfg is not None and not args.resume:
        t_pre = time.time()
        demos = collect(args.env, cfg["env_kwargs"], pretrain_cfg,
                        gamma=float(getattr(model, "gamma", 0.99)),
                        progress=not args.no_progress, paired=paired)
        fit_stats = fit(model, venv, demos, pretrain_cfg, progress=not args.no_progress)
        meta["pretrain"] = {
            "baseline": pretrain_cfg.baseline, "params": pretrain_cfg.params,
            "seeds": [pretrain_cfg.seed, pretrain_cfg.seed + pretrain_cfg.episodes - 1],
            "samples": int(demos.obs.shape[0]),
            "demo_mean_return": float(np.mean(demos.episode_returns)),
            "demo_rms_final_misalignment": float(np.sqrt(np.nanmean(
                np.square(demos.final_misalignment)))),
            **fit_stats, "wall_time_s": round(time.time() - t_pre, 1)}
        (run / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
        print(f"pretrained on {pretrain_cfg.baseline}: {meta['pretrain']}", flush=True)

    freq = max(1, int(cfg.get("eval_freq", 20_000)) // n_envs)
    callbacks = CallbackList([
        AlignmentMetricsCallback(),
        CheckpointCallback(save_freq=max(1, int(cfg.get("checkpoint_freq", 50_000)) // n_envs),
                           save_path=str(run / "checkpoints"), name_prefix="model",
                           save_vecnormalize=meta["normalize"]),
        EvalCallback(eval_env, n_eval_episodes=int(cfg.get("eval_episodes", 4)),
                     eval_freq=freq, log_path=str(run / "eval"),
                     best_model_save_path=str(run / "eval"), deterministic=True),
    ])
    t0 = time.time()
    if int(cfg["n_timesteps"]) > 0:  # 0: cloning and/or search only
        model.learn(total_timesteps=int(cfg["n_timesteps"]), callback=callbacks,
                    progress_bar=not args.no_progress, reset_num_timesteps=not args.resume)
    meta["timesteps"] = int(model.num_timesteps)
    if search_cfg is not None and search_cfg.iterations > 0:
        from agents.search import plot_history, search

        if int(cfg["n_timesteps"]) > 0:  # keep the policy-gradient result beside the final one
            model.save(str(run / "model_before_search.zip"))
        meta["search"] = search(model, venv, args.env, cfg["env_kwargs"], search_cfg,
                                log_path=run / "search.jsonl", progress=not args.no_progress,
                                compare_baseline=(paired or {}).get("baseline"),
                                tb_dir=run / "tb")
        plot_history(run / "search.jsonl", run / "search.png")
        (run / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
    model.save(str(run / "model.zip"))
    if meta["normalize"]:
        venv.save(str(run / "vecnormalize.pkl"))
    meta["wall_time_s"] = round(time.time() - t0, 1)  # PPO and search
    meta["total_wall_time_s"] = round(time.time() - t_start, 1)  # everything, setup included
    (run / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
    venv.close()
    eval_env.close()
    print(f"run written to {run}")
    return run


def main(argv: list[str] | None = None) -> int:
    train(parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
