"""Which reward should the policy search on TransferAlign-v1 maximise?  (issue 17, Deliver 1)

The search (agents/search.py) compares candidate flights by their mean return over a few
episodes on common seeds.  A good reward for it (1) ranks flights as the evaluation does --
the mean square final true error of the instrument frame -- and (2) separates two flights
with as few episodes as possible: a large paired difference over its standard error.

This study flies the scripted baselines (different flights, as the candidates of a search
are) on the *validation* seeds 80000.. (disjoint from training 0.., demonstrations 70000..,
search 60000.., evaluation 100000..) with the information bound on, and scores every
episode with each candidate reward (all "higher is better"; ``s`` = 0.3 mrad, the env's
``error_scale``; ``e_t`` the instrument-frame true error at the agent steps, ``b_T`` the
information bound of the flight at the end, docs/estimation.md):

    final_error     -(e_T / s)^2                 (the env's reward_mode "final_error")
    log_final       -ln(e_T / s)
    time_weighted   -mean_t e_t / s              (the error over the whole episode)
    time_to_1mrad   -t_1 / T                     (t_1: reaches and stays <= 1 mrad; T if never)
    final_bound     -(b_T / s)^2                 (what the flight allows, not what it got)
    final_sigma     -(sigma_T / s)^2             (the estimator's own final 1-sigma; the
                                                  env's reward_mode "sigma" is the affine
                                                  1 - sigma_T / sigma_0 of it per seed)

Per reward: the policies' ranking against the target's (Kendall tau), and over every pair
of policies the paired z = mean(d) / SE(d) of the per-seed differences: how many pairs it
separates (|z| > 2), how many of the target's separated pairs it orders the same way, and
its median |z| (larger: fewer episodes per candidate for the same confidence).

    python studies/v1_reward.py reports/v1_reward --episodes 32      # about 10 min
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
POLICIES = ("s_turn", "coordinated_turn", "wing_rock_then_turn", "wing_rock", "speed_change",
            "pull_up_push_over")
REWARDS = ("final_error", "log_final", "time_weighted", "time_to_1mrad", "final_bound",
           "final_sigma")
#: the env's RewardConfig.error_scale [rad]
SCALE = 0.3e-3
VALIDATION_SEED = 80_000


def episode_rewards(res: Any, scale: float = SCALE) -> dict[str, float]:
    """The candidate rewards of one :class:`~alignenv.evaluation.episodes.EpisodeResult`
    (the env's ``error_frame`` error series and its final information bound)."""
    t = np.asarray(res.series["t"], dtype=float)
    e = np.asarray(res.series["misalignment"], dtype=float)
    t1 = res.time_to_threshold.get("time_to_1mrad")
    T = float(t[-1])
    return {"final_error": -(e[-1] / scale) ** 2,
            "log_final": -math.log(e[-1] / scale),
            "time_weighted": -float(np.mean(e[1:])) / scale,
            "time_to_1mrad": -(T if t1 is None else float(t1)) / T,
            "final_bound": -(res.information_bound / scale) ** 2,
            "final_sigma": -(res.final_sigma / scale) ** 2}


def analyse(scores: dict[str, dict[str, np.ndarray]], target: str = "final_error"
            ) -> dict[str, Any]:
    """*scores*: policy -> reward -> (n_seeds,) per-seed values (the same seeds for every
    policy).  Per reward: mean and SE per policy, Kendall tau of the policies' ranking
    against *target*'s, and the paired z of every pair of policies."""
    from scipy.stats import kendalltau

    names = list(scores)
    out: dict[str, Any] = {}
    z_target = {}
    for a, b in itertools.combinations(names, 2):
        d = scores[a][target] - scores[b][target]
        se = d.std(ddof=1) / math.sqrt(d.size)
        z_target[(a, b)] = d.mean() / se if se > 0 else 0.0
    rewards = list(next(iter(scores.values())))
    mean_target = [scores[n][target].mean() for n in names]
    for r in rewards:
        means = [scores[n][r].mean() for n in names]
        ses = [scores[n][r].std(ddof=1) / math.sqrt(scores[n][r].size) for n in names]
        zs, agree, sep_t = [], 0, 0
        for a, b in itertools.combinations(names, 2):
            d = scores[a][r] - scores[b][r]
            se = d.std(ddof=1) / math.sqrt(d.size)
            z = d.mean() / se if se > 0 else (0.0 if d.mean() == 0 else
                                                 math.copysign(math.inf, d.mean()))
            zs.append(z)
            if abs(z_target[(a, b)]) > 2:
                sep_t += 1
                agree += int(np.sign(z) == np.sign(z_target[(a, b)]) and abs(z) > 2)
        tau = kendalltau(means, mean_target).statistic
        out[r] = {"mean": dict(zip(names, map(float, means), strict=True)),
                  "se": dict(zip(names, map(float, ses), strict=True)),
                  "kendall_tau": float(tau), "pairs": len(zs),
                  "separated": int(sum(abs(z) > 2 for z in zs)),
                  "agree_on_target_separated": agree, "target_separated": sep_t,
                  "median_abs_z": float(np.median(np.abs(zs)))}
    return out


def markdown(res: dict[str, Any], scores: dict[str, dict[str, np.ndarray]], meta: dict) -> str:
    names = list(scores)
    n = next(iter(next(iter(scores.values())).values())).size
    lines = [f"# Reward study on TransferAlign-v1 ({n} validation seeds "
             f"{meta['seed']}..{meta['seed'] + n - 1}, error frame {meta['frame']})", "",
             "Per policy, the mean score +- SE of each reward (higher is better):", "",
             "| policy | " + " | ".join(REWARDS) + " |", "|---|" + "---|" * len(REWARDS)]
    for p in names:
        lines.append(f"| `{p}` | " + " | ".join(
            f"{res[r]['mean'][p]:.3f} +- {res[r]['se'][p]:.3f}" for r in REWARDS) + " |")
    lines += ["", "| reward | Kendall tau vs final_error | pairs separated (abs z > 2) | "
              "target-separated pairs ordered alike | median abs z |", "|---|---|---|---|---|"]
    for r in REWARDS:
        x = res[r]
        lines.append(f"| `{r}` | {x['kendall_tau']:.2f} | {x['separated']}/{x['pairs']} | "
                     f"{x['agree_on_target_separated']}/{x['target_separated']} | "
                     f"{x['median_abs_z']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--seed", type=int, default=VALIDATION_SEED)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--frame", default="instrument", choices=("case", "instrument"))
    ap.add_argument("--policies", nargs="+", default=list(POLICIES))
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "src"))
    from alignenv.evaluation.runner import run_policies

    kwargs = {"information_bound": True, "error_frame": a.frame, "duration": a.duration}
    _, raw = run_policies([f"baseline:{p}" for p in a.policies], "alignenv/TransferAlign-v1",
                          kwargs, episodes=a.episodes, seed=a.seed, chunk_size=a.episodes)
    scores = {name: {r: np.array([episode_rewards(e)[r] for e in eps]) for r in REWARDS}
              for name, (eps, _) in raw.items()}
    res = analyse(scores)
    a.out.mkdir(parents=True, exist_ok=True)
    meta = {"seed": a.seed, "frame": a.frame, "env_kwargs": kwargs}
    (a.out / "results.json").write_text(json.dumps(
        {"meta": meta, "analysis": res,
         "scores": {p: {r: v.tolist() for r, v in s.items()} for p, s in scores.items()}},
        indent=1) + "\n")
    md = markdown(res, scores, meta)
    (a.out / "results.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
