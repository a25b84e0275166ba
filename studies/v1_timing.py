"""Latency bias and case-frame NEES of the default ``alignenv/TransferAlign-v1`` at the end
of a scripted baseline's episode, seeds 0..N-1 as one vector env (b/timing, issue 16).

    PYTHONPATH=src python studies/v1_timing.py wing_rock 10
    PYTHONPATH=src python studies/v1_timing.py wing_rock 6 --flexure quasi_static
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import alignenv  # noqa: F401 - registers the ids
from alignenv.baselines import make_baseline
from alignenv.envs import V1_ENV_IDS
from alignenv.envs.vector import TransferAlignVectorEnv


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("baseline", nargs="?", default="wing_rock")
    ap.add_argument("n", nargs="?", type=int, default=10)
    ap.add_argument("--flexure", default=None, help="the env's flexure preset")
    ap.add_argument("--vibration", default=None, help="the env's vibration preset")
    args = ap.parse_args()
    kwargs = dict(V1_ENV_IDS["alignenv/TransferAlign-v1"])
    for key in ("flexure", "vibration"):
        if getattr(args, key) is not None:
            kwargs[key] = getattr(args, key)
    n = args.n
    venv = TransferAlignVectorEnv(num_envs=n, **kwargs)
    pol = make_baseline(args.baseline, env=gym.make("alignenv/TransferAlign-v1").unwrapped)
    obs, _ = venv.reset(seed=list(range(n)))
    b = venv.batch
    for _ in range(venv.max_steps):
        obs, *_ = venv.step(np.stack([pol.predict(obs[i])[0] for i in range(n)]))
    e, P = b.error_axes("case"), b.covariance("case")  # NextStep: not reset yet
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(P), e)
    d = (b.latency_estimate - b.latency) * 1e3
    print(f"{args.baseline} n={n} {kwargs}: latency estimate - truth {d.mean():+.3f} "
          f"+- {d.std(ddof=1):.3f} ms (min {d.min():+.3f}, max {d.max():+.3f}); case error "
          f"{np.linalg.norm(e, axis=1).mean() * 1e3:.3f} mrad; NEES mean {nees.mean():.2f} "
          f"(dof 3), per seed {np.round(nees, 1).tolist()}; failed "
          f"{[f for f in b.failed if f]}")


if __name__ == "__main__":
    main()
