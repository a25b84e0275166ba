"""Which reward mode trains best?  Train PPO once per mode with the same budget and seed,
then evaluate every model on the same held-out seeds by the true final misalignment.

    python studies/reward_modes.py --timesteps 60000 --episodes 16 --out reports/reward_modes
    python studies/reward_modes.py --backend ray --workers 2 ...    # one Ray Tune trial per mode
    python studies/reward_modes.py --tune --ray-address auto ...    # the same on a cluster

Each mode is a run ``<out>/<mode>_t<timesteps>_s<seed>`` of ``agents/train.py`` (kept: a
mode whose ``model.zip`` exists is not trained again) evaluated on seeds 100000..;
``<out>/results.json`` and ``<out>/results.md`` hold the table.  ``--backend local``
(default; ``--workers 1``: one mode after the other in this process) maps the modes over
``alignenv.execution``; ``--backend ray`` (or ``--tune``) runs each mode as a Ray Tune
trial (``ray.tune.Tuner``, a grid search over the modes, ``--cpus-per-trial`` CPUs each)
on a local Ray instance of ``--workers`` CPUs or the cluster at ``--ray-address``; Tune's
files go to ``<out>/ray_tune``.  The same seeds give the same models and table on every
backend.  ``--set KEY=VALUE`` is passed to every training (then part of the run names).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MODES = ("sigma", "log_sigma", "error")
#: first evaluation seed (alignenv evaluate's)
EVAL_SEED = 100_000


def evaluate(run: Path, episodes: int, seed0: int) -> dict[str, float]:
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import alignenv  # noqa: F401

    meta = json.loads((run / "run.json").read_text())
    env = gym.make(meta["env_id"], **meta["env_kwargs"])
    model = PPO.load(str(run / "model.zip"), device="cpu")
    norm = None
    if meta["normalize"]:
        norm = VecNormalize.load(str(run / "vecnormalize.pkl"),
                                 DummyVecEnv([lambda: gym.make(meta["env_id"])]))
        norm.training = False
    errs, sigs, refs = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed0 + k)
        while True:
            o = norm.normalize_obs(obs[None]) if norm is not None else obs[None]
            a, _ = model.predict(o, deterministic=True)
            obs, _, term, trunc, info = env.step(a[0])
            if term or trunc:
                break
        errs.append(info["misalignment"])
        sigs.append(info["misalignment_sigma"])
        refs.append(info["lipton_reference"])
    return {"rms_final_misalignment_mrad": 1e3 * math.sqrt(float(np.mean(np.square(errs)))),
            "mean_final_sigma_mrad": 1e3 * float(np.mean(sigs)),
            "mean_lipton_reference_mrad": 1e3 * float(np.mean(refs)),
            "terminated": 0}


def run_name(mode: str, timesteps: int, seed: int, sets: list[str]) -> str:
    name = f"{mode}_t{timesteps}_s{seed}"
    if sets:  # other settings, another run
        name += "_" + hashlib.sha256("\n".join(sets).encode()).hexdigest()[:8]
    return name


def run_mode(job: tuple[str, int, int, str, int, list[str]]) -> dict[str, float]:
    """Train mode *job[0]* (unless its run exists) and evaluate it: one job of the study,
    ``(mode, timesteps, seed, out, episodes, sets)``."""
    mode, timesteps, seed, out, episodes, sets = job
    name = run_name(mode, timesteps, seed, sets)
    run = Path(out) / name
    if not (run / "model.zip").is_file():
        subprocess.run([sys.executable, str(ROOT / "agents" / "train.py"),
                        "--n-timesteps", str(timesteps), "--seed", str(seed),
                        "--set", f"env_kwargs.reward_mode={mode}", "--out", str(out),
                        "--name", name, "--no-progress",
                        *[a for s in sets for a in ("--set", s)]], check=True)
    return evaluate(run, episodes, EVAL_SEED)


def tune_trial(config: dict[str, Any]) -> dict[str, float]:
    """A Ray Tune trial: one reward mode."""
    c = config
    return run_mode((c["trial"]["mode"], c["timesteps"], c["seed"], c["out"], c["episodes"],
                     list(c["sets"])))


def run_all(modes: list[str], timesteps: int, seed: int, out: Path, episodes: int,
            sets: list[str], backend: str = "local", workers: int = 1,
            address: str | None = None, cpus_per_trial: float = 1.0) -> dict[str, dict]:
    """Every mode's evaluation, by mode (in the order of *modes*), on any backend."""
    out = Path(out).resolve()  # a Tune trial runs in its own directory
    if backend != "ray":
        from alignenv.execution import make_backend

        jobs = [(m, timesteps, seed, str(out), episodes, sets) for m in modes]
        name = "serial" if backend == "local" and workers == 1 else backend
        with make_backend(name, workers, address) as b:
            return dict(zip(modes, b.map(run_mode, jobs), strict=True))
    from tune_baselines import tune_trials

    metrics = tune_trials(tune_trial, [{"mode": m} for m in modes], "reward_modes",
                          out / "ray_tune", workers, address, cpus_per_trial,
                          constants={"timesteps": timesteps, "seed": seed, "out": str(out),
                                     "episodes": episodes, "sets": list(sets)})
    keys = ("rms_final_misalignment_mrad", "mean_final_sigma_mrad",
            "mean_lipton_reference_mrad", "terminated")
    return {m: {k: r[k] for k in keys} for m, r in zip(modes, metrics, strict=True)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--timesteps", type=int, default=60000)
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="reports/reward_modes")
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override for every training (agents/train.py --set)")
    p.add_argument("--backend", choices=("serial", "local", "ray"), default="local",
                   help="ray: one Ray Tune trial per mode")
    p.add_argument("--tune", action="store_true", help="same as --backend ray")
    p.add_argument("--workers", type=int, default=1,
                   help="modes at a time (local) or CPUs of a local Ray instance")
    p.add_argument("--ray-address", default=None,
                   help="--backend ray: join this cluster ('auto', 'ray://host:10001')")
    p.add_argument("--cpus-per-trial", type=float, default=1.0,
                   help="--backend ray: CPUs Tune reserves per mode")
    args = p.parse_args(argv)
    if args.tune:
        args.backend = "ray"
    if args.ray_address is not None and args.backend != "ray":
        p.error(f"--ray-address={args.ray_address!r} is only for --backend ray")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from alignenv.errors import ConfigError

    try:
        results = run_all(list(args.modes), args.timesteps, args.seed, out, args.episodes,
                          args.sets, args.backend, args.workers, args.ray_address,
                          args.cpus_per_trial)
    except ConfigError as exc:
        p.error(str(exc))
    for mode, r in results.items():
        print(mode, r, flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = ["| reward mode | RMS final misalignment [mrad] | mean final 1-sigma [mrad] |"
             " mean Lipton reference [mrad] |", "|---|---|---|---|"]
    for mode, r in results.items():
        lines.append(f"| {mode} | {r['rms_final_misalignment_mrad']:.3f} | "
                     f"{r['mean_final_sigma_mrad']:.4f} | {r['mean_lipton_reference_mrad']:.3f} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
