"""Train a stable-baselines3 agent on an alignenv environment.

    python agents/train.py --env alignenv/TransferAlign-v0 --config configs/ppo.yaml \
        [--n-timesteps N] [--seed S] [--set hyperparams.learning_rate=1e-4 ...] \
        [--env-workers W] \
        [--out runs] [--name NAME] [--resume CHECKPOINT.zip] \
        [--backend serial|local|ray] [--workers N] [--ray-address ADDR]

Each run writes a new directory (never overwritten) holding: ``model.zip``,
``vecnormalize.pkl`` (if normalizing), ``config.yaml`` (the resolved
configuration), ``command.txt`` (the exact command), ``versions.json``,
``run.json`` (algo, env id and kwargs, seeds: what evaluation needs),
``checkpoints/``, ``eval/`` and TensorBoard logs in ``tb/``.

The whole configuration is checked before the directory, any env worker or any
training starts: the config file and every ``--set`` (known keys only, values in
range; the hyperparameter names are those of the SB3 class's constructor), the
env (built and reset once with ``env_kwargs``), the model (built once on that env)
and ``--out``.  A bad value is one line ``train.py: error: ...`` on stderr naming
the field and what is allowed, exit status 2.

A run that fails or is interrupted after its directory was created: if no model
was saved in it yet (no ``*.zip`` anywhere in it) the directory is removed;
otherwise it is renamed ``<name>.failed`` with a ``FAILED`` file (the error, the
time) beside its checkpoints, which ``--resume`` can continue from.

``--backend``, ``--workers`` and ``--ray-address`` override ``search.backend``,
``search.workers`` and ``search.ray_address``: where the policy search flies its
episodes (``alignenv.execution``; the same results on every backend).  The backend is
started (or the cluster joined) before the run directory is created.

Training: the ``n_envs`` training envs are the slots of one vector env in this
process (``gym.make_vec``, through the SB3 adapter; ``VecNormalize`` on top), and
so is the evaluation callback's env.  ``--env-workers W`` (default 1, at most
``n_envs``) splits the training slots over W worker processes instead, each a vector
env of its block (``alignenv.envs.parallel.ProcVecEnv``; the same episodes, the
rollouts on W cores; docs/vector.md).  Training seeds: slot ``i`` of ``n_envs`` is
seeded ``seed + i`` and then runs on its own stream; evaluation (``alignenv
evaluate``) uses seeds from 100000 and refuses an overlap with ``run.json["train_seeds"]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import shutil
import sys
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.config import (  # noqa: E402
    ConfigFileError,
    apply_overrides,
    check_hyperparams,
    load_config,
)
from agents.pretrain import PretrainConfig  # noqa: E402
from agents.search import SearchConfig  # noqa: E402
from alignenv.errors import ConfigError  # noqa: E402
from alignenv.execution import BACKENDS  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PROG = "train.py"
FAILED_FILE = "FAILED"
FAILED_SUFFIX = ".failed"


class UsageError(Exception):
    """A bad command line or configuration (one line, exit status 2)."""


def fail(message: str) -> NoReturn:
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(2)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (``train.py: error: ...``, exit status 2)."""

    def error(self, message: str) -> NoReturn:
        fail(f"{message} (see {PROG} -h)")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = _Parser(prog=PROG, description=__doc__,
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
    p.add_argument("--env-workers", type=int, default=1, metavar="W",
                   help="processes the n_envs training slots are split over (default 1: "
                        "this process; W in [1, n_envs])")
    g = p.add_argument_group("policy search backend (override the search block)")
    g.add_argument("--backend", choices=BACKENDS, default=None,
                   help="where the search flies its episodes (search.backend; default local)")
    g.add_argument("--workers", type=int, default=None,
                   help="processes or Ray CPUs of the search (search.workers)")
    g.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="--backend ray: join this cluster ('auto', 'ray://host:10001'; "
                        "search.ray_address; default: start a local instance)")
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


@dataclass
class Plan:
    """A checked configuration: what :func:`train` runs, and where (not yet created)."""

    cfg: dict[str, Any]
    pretrain_cfg: PretrainConfig | None
    paired: dict[str, Any] | None
    search_cfg: SearchConfig | None
    run: Path


def algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC

    return {"PPO": PPO, "SAC": SAC}[algo]


def run_name(args: argparse.Namespace, algo: str) -> str:
    if args.name is not None:
        return str(args.name)
    short = args.env.split("/")[-1].replace("-", "_")
    return f"{short}_{algo.lower()}_s{args.seed}_{time.strftime('%Y%m%d-%H%M%S')}"


def _check_config(args: argparse.Namespace) -> tuple[dict[str, Any], PretrainConfig | None,
                                                     dict[str, Any] | None,
                                                     SearchConfig | None]:
    """The config file and the overrides: keys, ranges, blocks (no SB3, no env)."""
    overrides = list(args.overrides)
    if args.n_timesteps is not None:
        overrides.append(f"n_timesteps={args.n_timesteps}")
    if args.n_envs is not None:
        overrides.append(f"n_envs={args.n_envs}")
    cfg = apply_overrides(load_config(args.config, args.env), overrides)
    if not 1 <= args.env_workers <= cfg["n_envs"]:
        raise UsageError(f"--env-workers={args.env_workers} is invalid; allowed: int in "
                         f"[1, n_envs={cfg['n_envs']}]")
    _search_flags(args, cfg)
    pretrain_cfg = (PretrainConfig.from_dict(cfg["pretrain"])
                    if cfg.get("pretrain") is not None else None)
    paired = paired_baseline(cfg.get("paired_baseline"))
    search_cfg = (SearchConfig.from_dict(cfg["search"])
                  if cfg.get("search") is not None else None)
    if search_cfg is not None and search_cfg.iterations > 0 and (
            cfg["algo"] != "PPO" or cfg["policy"] != "MlpPolicy"):
        raise ConfigFileError(f"search: algo={cfg['algo']!r}, policy={cfg['policy']!r}; "
                              f"allowed: algo PPO with policy MlpPolicy (the search acts on "
                              f"its actor network), or search.iterations=0")
    return cfg, pretrain_cfg, paired, search_cfg


def _search_flags(args: argparse.Namespace, cfg: dict[str, Any]) -> None:
    """Put ``--backend/--workers/--ray-address`` into ``cfg["search"]`` (if it has one)."""
    if args.workers is not None and not 1 <= args.workers <= 64:
        raise UsageError(f"--workers={args.workers} is invalid; allowed: int in [1, 64]")
    block = cfg.get("search")
    if not isinstance(block, dict):
        return
    for flag, key in (("backend", "backend"), ("workers", "workers"),
                      ("ray_address", "ray_address")):
        if getattr(args, flag) is not None:
            block[key] = getattr(args, flag)
    if args.ray_address is not None and block.get("backend", "local") != "ray":
        raise UsageError(f"--ray-address={args.ray_address!r} is only for --backend ray "
                         f"(search.backend is {block.get('backend', 'local')!r})")


def _check_model(args: argparse.Namespace, cfg: dict[str, Any], paired: dict[str, Any] | None,
                 pretrain_cfg: PretrainConfig | None) -> None:
    """Build the env once (``env_kwargs``, reset) and the model once on it, then close."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.config import hyperparameter_names
    from alignenv.baselines import make_baseline

    algo_cls = algo_class(cfg["algo"])
    if cfg["policy"] not in algo_cls.policy_aliases:
        raise UsageError(f"policy={cfg['policy']!r} is invalid; allowed for {cfg['algo']}: "
                         f"{', '.join(algo_cls.policy_aliases)}")
    check_hyperparams(algo_cls, cfg["hyperparams"])
    if cfg["algo"] == "PPO":
        n_steps = cfg["hyperparams"].get("n_steps", 2048)
        if n_steps * cfg["n_envs"] < 2:
            raise UsageError(f"hyperparams.n_steps={n_steps} with n_envs={cfg['n_envs']} is "
                             f"invalid; allowed: n_steps * n_envs >= 2")
    try:
        env = gym.make(args.env, **cfg["env_kwargs"])
    except (ValueError, TypeError) as exc:
        raise UsageError(f"env_kwargs: {exc}") from None
    try:
        try:
            if paired is not None:
                from alignenv.envs.wrappers import PairedBaselineReward

                env = PairedBaselineReward(env, **paired)
            env.reset(seed=args.seed)
        except (ValueError, TypeError) as exc:
            where = "paired_baseline" if paired is not None else "env_kwargs"
            raise UsageError(f"{where}: {exc}") from None
        if pretrain_cfg is not None:
            try:
                make_baseline(pretrain_cfg.baseline, env=env, **pretrain_cfg.params)
            except (ValueError, TypeError) as exc:
                raise UsageError(f"pretrain.params: {exc}") from None
        hp = dict(cfg["hyperparams"])
        if "buffer_size" in hyperparameter_names(algo_cls):  # no large buffer for a check
            hp["buffer_size"] = min(int(hp.get("buffer_size", 1000)), 1000)
        venv = DummyVecEnv([lambda: env])
        try:
            algo_cls(cfg["policy"], venv, seed=args.seed, verbose=0, **hp)
        except (ValueError, TypeError, AssertionError, KeyError) as exc:
            raise UsageError(f"hyperparams: building the {cfg['algo']} model failed: "
                             f"{exc}") from None
        if args.resume:
            try:
                algo_cls.load(args.resume, env=venv, device="cpu")
            except Exception as exc:  # noqa: BLE001 - any failure: not a usable model
                raise UsageError(f"--resume={args.resume!r}: cannot load the model for "
                                 f"{args.env}: {exc}") from None
    finally:
        env.close()


def prepare(args: argparse.Namespace) -> Plan:
    """Every check of the command line and the configuration, before anything is written.

    Raises :class:`UsageError` (or a ``ValueError``) with a one-line message naming the
    field.  Nothing is created on disk and no worker process is started.
    """
    from alignenv.envs import ALL_ENV_IDS
    from alignenv.outputs import check_output_dir

    if args.env not in ALL_ENV_IDS:
        raise UsageError(f"--env={args.env!r} is invalid; allowed: {', '.join(ALL_ENV_IDS)}")
    if not 0 <= args.seed < 2**31 - 100_000:
        raise UsageError(f"--seed={args.seed} is invalid; allowed: int in [0, 2**31 - 100000)")
    if args.resume and not Path(args.resume).is_file():
        raise UsageError(f"--resume={args.resume!r}: file not found")
    if args.name is not None and (not args.name.strip() or args.name in (".", "..")
                                  or os.sep in args.name or "/" in args.name):
        raise UsageError(f"--name={args.name!r} is invalid; allowed: a plain directory name "
                         f"(no '/'), created under --out")
    cfg, pretrain_cfg, paired, search_cfg = _check_config(args)
    check_output_dir(args.out, "--out")
    run = Path(args.out) / run_name(args, cfg["algo"])
    if run.exists():
        raise UsageError(f"run directory {run} already exists; choose another --name "
                         f"(runs are never overwritten)")
    _check_model(args, cfg, paired, pretrain_cfg)
    return Plan(cfg, pretrain_cfg, paired, search_cfg, run)


def _has_model(run: Path) -> bool:
    return any(p.is_file() for p in run.rglob("*.zip"))


def settle_failed_run(run: Path, exc: BaseException) -> Path | None:
    """Apply the failed-run rule to *run*; return where it is kept (None: removed).

    No ``*.zip`` in it (nothing that cannot be recomputed by rerunning the command):
    removed.  Otherwise renamed ``<name>.failed`` (``<name>.failed-2``, ... if taken)
    with a ``FAILED`` text file naming the error and the time.
    """
    if not run.exists():
        return None
    if not _has_model(run):
        shutil.rmtree(run, ignore_errors=True)
        return None
    what = "interrupted (KeyboardInterrupt)" if isinstance(exc, KeyboardInterrupt) else (
        f"{type(exc).__name__}: {exc}")
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    (run / FAILED_FILE).write_text(
        f"run failed: {what}\ntime: {time.strftime('%Y-%m-%d %H:%M:%S %z')}\n"
        f"command: {shlex.join([sys.executable] + sys.argv)}\n"
        f"models kept: {', '.join(sorted(str(p.relative_to(run)) for p in run.rglob('*.zip')))}"
        f"\n\n{tb}")
    target = run.with_name(run.name + FAILED_SUFFIX)
    k = 2
    while target.exists():
        target = run.with_name(f"{run.name}{FAILED_SUFFIX}-{k}")
        k += 1
    run.rename(target)
    return target


@contextmanager
def failed_run_rule(run: Path) -> Iterator[None]:
    """On any exception or Ctrl-C inside: :func:`settle_failed_run`, a note, re-raise."""
    try:
        yield
    except BaseException as exc:
        if isinstance(exc, SystemExit) and exc.code in (0, None):
            raise
        kept = settle_failed_run(run, exc)
        note = (f"removed {run} (no model had been saved)" if kept is None else
                f"kept its models in {kept} (see {kept / FAILED_FILE})")
        print(f"{PROG}: the run failed; {note}", file=sys.stderr)
        raise


def _close(*envs: Any) -> None:
    for e in envs:
        try:
            e.close()
        except Exception:  # noqa: BLE001 - a dead worker must not hide the first error
            pass


def train(args: argparse.Namespace) -> Path:
    t_start = time.time()
    try:
        plan = prepare(args)
    except (UsageError, ConfigFileError, ValueError) as exc:
        fail(str(exc))
    run = plan.run
    backend = None
    sc = plan.search_cfg
    if sc is not None and sc.iterations > 0:  # start or join it before the directory exists
        from agents.search import search_backend

        try:
            backend = search_backend(sc.backend, sc.workers, sc.ray_address)
        except ConfigError as exc:
            fail(str(exc))
    try:
        run.mkdir(parents=True)
        with failed_run_rule(run):
            _train(args, plan, t_start, backend)
    finally:
        if backend is not None:
            backend.close()
    print(f"run written to {run}")
    return run


def training_vec_env(env_id: str, n_envs: int, env_kwargs: dict[str, Any], seed: int,
                     wrappers: list[Any] | None = None, workers: int = 1) -> Any:
    """The SB3 ``VecEnv`` PPO/SAC train on: *n_envs* slots of one vector env in this
    process (``alignenv.evaluation.episodes.make_vector_env``, through its SB3 adapter),
    episode statistics from ``VecMonitor``; slot ``i`` is seeded ``seed + i`` at the first
    reset and then runs on its own stream.  *wrappers* (per-slot gymnasium wrappers, the
    paired reward) make it gymnasium's sync vector env of single envs.  *workers* > 1:
    the same slots split over that many processes (``ProcVecEnv``), the same episodes."""
    from stable_baselines3.common.vec_env import VecMonitor

    from alignenv.evaluation.episodes import make_vector_env, sb3_vec_env

    if workers > 1:
        from alignenv.envs.parallel import ProcVecEnv

        inner = ProcVecEnv(env_id, n_envs, workers, env_kwargs, wrappers)
    else:
        inner = sb3_vec_env(make_vector_env(env_id, n_envs, env_kwargs, wrappers))
    venv = VecMonitor(inner)
    venv.seed(seed)
    return venv


def paired_wrapper(paired: dict[str, Any]) -> Any:
    """The per-slot wrapper factory of the paired reward (``PairedBaselineReward``)."""
    from functools import partial

    from alignenv.envs.wrappers import PairedBaselineReward

    return partial(PairedBaselineReward, **paired)


def _train(args: argparse.Namespace, plan: Plan, t_start: float, backend: Any = None) -> None:
    import torch
    from stable_baselines3.common.callbacks import (
        CallbackList,
        CheckpointCallback,
        EvalCallback,
    )
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.callbacks import AlignmentMetricsCallback, ProgressCallback
    from agents.pretrain import collect, fit

    cfg, pretrain_cfg, paired, search_cfg, run = (plan.cfg, plan.pretrain_cfg, plan.paired,
                                                  plan.search_cfg, plan.run)
    torch.set_num_threads(1)
    algo_cls = algo_class(cfg["algo"])
    n_envs = int(cfg["n_envs"])
    (run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    (run / "command.txt").write_text(shlex.join([sys.executable] + sys.argv) + "\n")
    (run / "versions.json").write_text(json.dumps(versions(), indent=2) + "\n")
    meta: dict[str, Any] = {
        "algo": cfg["algo"], "env_id": args.env, "env_kwargs": cfg["env_kwargs"],
        "normalize": bool(cfg.get("normalize", False)), "seed": args.seed,
        "train_seeds": [args.seed, args.seed + n_envs - 1], "resumed_from": args.resume}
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

    def write_meta() -> None:
        (run / "run.json").write_text(json.dumps(meta, indent=2) + "\n")

    write_meta()
    wrappers = None
    if paired is not None:  # training reward only; the eval env keeps the env's reward
        meta["paired_baseline"] = paired
        write_meta()
        wrappers = [paired_wrapper(paired)]
    meta["env_workers"] = int(args.env_workers)
    write_meta()
    venv: Any = training_vec_env(args.env, n_envs, cfg["env_kwargs"], args.seed, wrappers,
                                 workers=int(args.env_workers))
    eval_env: Any = training_vec_env(args.env, 1, cfg["env_kwargs"], 50_000 + args.seed)
    try:
        if args.resume:
            resume = Path(args.resume)
            vn = resume.parent / "vecnormalize.pkl"
            if meta["normalize"]:
                if vn.is_file():
                    venv = VecNormalize.load(str(vn), venv)
                else:
                    venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
            model = algo_cls.load(str(resume), env=venv, tensorboard_log=str(run / "tb"))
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
            write_meta()
            print(f"pretrained on {pretrain_cfg.baseline} in {meta['pretrain']['wall_time_s']} s: "
                  f"action_mse {fit_stats['action_mse']:.4g}, value_mse "
                  f"{fit_stats['value_mse']:.4g}", flush=True)

        freq = max(1, int(cfg.get("eval_freq", 20_000)) // n_envs)
        progress = ([ProgressCallback(int(cfg["n_timesteps"]), desc=cfg["algo"])]
                    if not args.no_progress else [])
        callbacks = CallbackList([
            *progress,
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
                        progress_bar=False, reset_num_timesteps=not args.resume)
            meta["ppo_wall_time_s"] = round(time.time() - t0, 1)
        meta["timesteps"] = int(model.num_timesteps)
        if search_cfg is not None and search_cfg.iterations > 0:
            from agents.search import plot_history, search

            if int(cfg["n_timesteps"]) > 0:  # keep the policy-gradient result beside the final
                model.save(str(run / "model_before_search.zip"))
            meta["search"] = search(model, venv, args.env, cfg["env_kwargs"], search_cfg,
                                    log_path=run / "search.jsonl",
                                    progress=not args.no_progress,
                                    compare_baseline=(paired or {}).get("baseline"),
                                    tb_dir=run / "tb", backend=backend)
            plot_history(run / "search.jsonl", run / "search.png")
            write_meta()
        model.save(str(run / "model.zip"))
        if meta["normalize"]:
            venv.save(str(run / "vecnormalize.pkl"))
        meta["wall_time_s"] = round(time.time() - t0, 1)  # PPO and search
        meta["total_wall_time_s"] = round(time.time() - t_start, 1)  # everything, setup included
        write_meta()
    finally:
        _close(venv, eval_env)


def main(argv: list[str] | None = None) -> int:
    try:
        train(parse_args(argv))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
