"""Which reward mode trains best?  Train PPO once per mode with the same budget and seed,
then evaluate every model on the same held-out seeds by the true final misalignment.

    python studies/reward_modes.py --timesteps 60000 --episodes 16 --out reports/reward_modes
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MODES = ("sigma", "log_sigma", "error")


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


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--timesteps", type=int, default=60000)
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="reports/reward_modes")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for mode in MODES:
        name = f"{mode}_t{args.timesteps}_s{args.seed}"
        run = out / name
        if not (run / "model.zip").is_file():
            subprocess.run([sys.executable, str(ROOT / "agents" / "train.py"),
                            "--n-timesteps", str(args.timesteps), "--seed", str(args.seed),
                            "--set", f"env_kwargs.reward_mode={mode}", "--out", str(out),
                            "--name", name, "--no-progress"], check=True)
        results[mode] = evaluate(run, args.episodes, 100_000)
        print(mode, results[mode], flush=True)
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
