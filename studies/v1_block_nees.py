"""Per-block NEES of the v1 filter at the end of N episodes of a scripted baseline, and the
innovations against their predicted covariance (a diagnostic for docs/v1_validation.md).

    PYTHONPATH=src python studies/v1_block_nees.py wing_rock 16 30   # ~20-40 s

For each slave instrument-error block (biases, scale factors, cross-couplings) and the
latency: the mean over the episodes of ``e^T P^-1 e`` (e = truth - estimate), the RMS error
and the RMS 1-sigma per component; then the case-frame NEES; and, over the second half of
the episodes, the RMS of the velocity (N, E, D) and attitude residuals against the RMS of
``sqrt(diag S)`` and ``sqrt(diag R)``.  Seeds 120000.. (the consistency study's).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import alignenv  # noqa: F401 - registers the ids
from alignenv.baselines import make_baseline
from alignenv.envs import V1_ENV_IDS
from alignenv.envs.vector import TransferAlignVectorEnv
from alignenv.nav.rotations import CROSS_COUPLING_INDEX


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("baseline", nargs="?", default="wing_rock")
    ap.add_argument("n", nargs="?", type=int, default=16)
    ap.add_argument("duration", nargs="?", type=float, default=30.0)
    args = ap.parse_args()
    n, dur = args.n, args.duration
    kw = dict(V1_ENV_IDS["alignenv/TransferAlign-v1"], duration=dur)
    venv = TransferAlignVectorEnv(num_envs=n, **kw)
    pol = make_baseline(args.baseline,
                        env=gym.make("alignenv/TransferAlign-v1", duration=dur).unwrapped)
    obs, _ = venv.reset(seed=list(range(120000, 120000 + n)))
    b = venv.batch
    z2, s2, r2, cnt = np.zeros(6), np.zeros(6), np.zeros(6), 0
    for step in range(venv.max_steps - 1):
        obs, *_ = venv.step(np.stack([pol.predict(obs[i])[0] for i in range(n)]))
        if step * venv.dt_agent > dur / 2:
            for u in b.updates:
                z2 += (u.z ** 2).sum(0)
                s2 += np.diagonal(u.S, axis1=1, axis2=2).sum(0)
                r2 += u.R.sum(0)
                cnt += u.z.shape[0]
    nav, imu = b.nav, b.slave_imu
    E_g, E_a = imu.error_matrix[0], imu.error_matrix[1]
    truth = {
        "accel_bias": imu.accel_bias + imu.accel_bias_instability,
        "gyro_bias": imu.gyro_bias + imu.gyro_bias_instability,
        "accel_scale": np.diagonal(E_a, axis1=1, axis2=2),
        "gyro_scale": np.diagonal(E_g, axis1=1, axis2=2),
        "accel_cross": np.stack([E_a[:, i, j] for i, j in CROSS_COUPLING_INDEX], 1),
        "gyro_cross": np.stack([E_g[:, i, j] for i, j in CROSS_COUPLING_INDEX], 1),
    }
    print(f"{args.baseline}, {n} episodes of {dur:g} s, at the end:")
    for name, v in truth.items():
        s = nav.blocks[name]
        e, P = v - nav.x[:, s], nav.P[:, s, s]
        ne = np.einsum("ni,nij,nj->n", e, np.linalg.inv(P), e).mean()
        print(f"  {name:12s} NEES {ne:6.2f} (dof {e.shape[1]}); error RMS "
              f"{np.sqrt((e ** 2).mean(0))}; 1-sigma {np.sqrt(np.diagonal(P, 0, 1, 2)).mean(0)}")
    eL = b.latency - nav.latency
    sL = np.sqrt(nav.P[:, nav.blocks["latency"], nav.blocks["latency"]][:, 0, 0])
    print(f"  latency      NEES {np.mean(eL ** 2 / sL ** 2):6.2f} (dof 1); error RMS "
          f"{np.sqrt(np.mean(eL ** 2)) * 1e3:.3f} ms; 1-sigma {sL.mean() * 1e3:.3f} ms")
    e, P = b.error_axes("case"), b.covariance("case")
    print(f"  case frame   NEES {np.einsum('ni,nij,nj->n', e, np.linalg.inv(P), e).mean():6.2f}"
          " (dof 3)")
    print("innovations over the second half (velocity N, E, D [m/s]; attitude N, E, D [rad]):")
    print("  residual RMS  ", np.sqrt(z2 / cnt))
    print("  sqrt(diag S)  ", np.sqrt(s2 / cnt))
    print("  sqrt(diag R)  ", np.sqrt(r2 / cnt))


if __name__ == "__main__":
    main()
