"""Equivalence check of a refactor: bit-identity, or agreement to a stated tolerance.

Record reference rollouts with the tree *before* the change, then compare the tree after::

    PYTHONPATH=/path/to/old/src python benchmarks/semantics_check.py save [--ref FILE]
    PYTHONPATH=src python benchmarks/semantics_check.py [--ref FILE]   # exit 1 on a difference
    PYTHONPATH=src python benchmarks/semantics_check.py --rtol 1e-9 --atol 1e-12 [--ref FILE]

Without ``--rtol`` every record must be bit-identical.  With it (issue 14: the batched
pipeline is not bit-identical to the per-aircraft code it replaced), each number -- array
elements and the numbers inside reprs -- must satisfy ``|new - ref| <= atol + rtol |ref|``
and everything else (keys, shapes, flags, strings) must be equal; the report gives, per
group, the largest relative and absolute differences and where they occur.

Per step: the observation's bytes, the reward, terminated, truncated and the whole info dict
flattened (numbers by ``repr``, arrays by bytes); per episode the render history.  Episodes
of every registered id and of the variants in :data:`VARIANTS` (rigid, c172p, all filter
states with ``include_estimate``, every reward mode, envelope penalties, terminations,
other rates), unseeded resets and reset options, a pickle and a deepcopy of a running env,
and the autopilot and ``Flight.fly`` directly.
"""
from __future__ import annotations

import argparse
import copy
import math
import pickle
import re
import sys
from typing import Any

import gymnasium as gym
import numpy as np

import alignenv  # noqa: F401
from alignenv.sim import maneuvers as mv
from alignenv.sim.aircraft import AircraftConfig
from alignenv.sim.autopilot import Command
from alignenv.sim.flight import Flight


def flat(prefix: str, v: Any, out: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    if isinstance(v, dict):
        for k in sorted(v):
            flat(f"{prefix}.{k}", v[k], out)
    elif isinstance(v, np.ndarray):
        out.append((prefix, "nd", v.dtype.str, v.shape, v.tobytes()))
    elif isinstance(v, (list, tuple)):
        out.append((prefix, type(v).__name__, len(v)))
        for i, x in enumerate(v):
            flat(f"{prefix}[{i}]", x, out)
    else:
        out.append((prefix, type(v).__name__, repr(v)))
    return out


def episode(env: Any, seed: int, rng: np.random.Generator, n_steps: int,
            options: dict[str, Any] | None = None, n_reset: int = 1) -> list[tuple[Any, ...]]:
    recs = []
    for rep in range(n_reset):
        obs, info = env.reset(seed=seed if rep == 0 else None, options=options)
        recs.append(("reset", obs.dtype.str, obs.tobytes(), flat("info", info, [])))
        for _ in range(n_steps):
            a = rng.uniform(-1.05, 1.05, env.action_space.shape).astype(np.float32)
            obs, r, term, trunc, info = env.step(a)
            recs.append(("step", obs.dtype.str, obs.tobytes(), type(r).__name__, repr(r),
                         repr(term), repr(trunc), flat("info", info, [])))
            if term or trunc:
                break
        recs.append(("history", flat("h", env.unwrapped._history, [])))
    return recs


VARIANTS = [
    ("v0", "alignenv/TransferAlign-v0", {}),
    ("flex", "alignenv/TransferAlignFlex-v0", {}),
    ("stick", "alignenv/TransferAlignStick-v0", {}),
    ("rigid", "alignenv/TransferAlign-v0", dict(flexure="rigid")),
    ("c172p", "alignenv/TransferAlign-v0", dict(aircraft="c172p", duration=20.0)),
    ("est", "alignenv/TransferAlign-v0", dict(
        include_estimate=True,
        filter_states=("accel_bias", "gyro_bias", "droop", "lever_arm", "accel_scale",
                       "gyro_scale"))),
    ("sigma", "alignenv/TransferAlign-v0", dict(reward_mode="sigma", duration=20.0)),
    ("logsig", "alignenv/TransferAlign-v0", dict(reward_mode="log_sigma", duration=20.0)),
    ("logerr", "alignenv/TransferAlign-v0", dict(reward_mode="log_error", duration=20.0)),
    ("final", "alignenv/TransferAlign-v0", dict(reward_mode="final_error", duration=10.0)),
    ("effort", "alignenv/TransferAlign-v0", dict(reward=dict(effort_weight=0.3, altitude_band=20.0,
                                                           load_factor_limit=1.5,
                                                           min_airspeed=225.0),
                                                  duration=20.0)),
    ("jitter", "alignenv/TransferAlign-v0", dict(heading_jitter=math.pi, duration=10.0)),
    ("term", "alignenv/TransferAlign-v0", dict(max_altitude_deviation=30.0)),
    ("rates", "alignenv/TransferAlign-v0", dict(agent_rate_hz=10.0, filter_rate_hz=20.0,
                                                duration=10.0)),
    ("imu30", "alignenv/TransferAlign-v0", dict(imu_rate_hz=30.0, filter_rate_hz=10.0,
                                                duration=10.0)),
    ("stickflex", "alignenv/TransferAlignStick-v0", dict(flexure="flexible", duration=10.0)),
]


def rollout() -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    # Default env: several full episodes, one env, auto-reset style (the env is reused).
    env = gym.make("alignenv/TransferAlign-v0")
    for seed in (11, 22, 33, 44):
        out[f"v0full_{seed}"] = episode(env, seed, np.random.default_rng(1000 + seed), 400)
    # Unseeded resets after a seeded one (reset's rng continuation), options.
    out["v0multi"] = episode(env, 5, np.random.default_rng(5), 40, n_reset=4)
    out["v0opts"] = episode(env, 6, np.random.default_rng(6), 40,
                            options={"misalignment": [0.01, -0.02, 0.015], "heading": 1.0})
    env.close()
    for name, env_id, kw in VARIANTS:
        env = gym.make(env_id, **kw)
        for k, seed in enumerate((100, 101)):
            rng = np.random.default_rng(7 + k + 10 * len(name))
            out[f"{name}_{seed}"] = episode(env, seed, rng, 120, n_reset=2 if k else 1)
        env.close()
    # copy / pickle mid-episode, then continue both.
    env = gym.make("alignenv/TransferAlignFlex-v0").unwrapped
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    for _ in range(17):
        env.step(rng.uniform(-1, 1, 3))
    env2 = pickle.loads(pickle.dumps(env))
    env3 = copy.deepcopy(env)
    recs: list[Any] = []
    for e in (env, env2, env3):
        r2 = np.random.default_rng(9)
        for _ in range(20):
            obs, r, term, trunc, info = e.step(r2.uniform(-1, 1, 3))
            recs.append((obs.tobytes(), repr(r), flat("i", info, [])))
    out["pickle"] = recs
    # Autopilot directly: every kind of command on realistic rows.
    recs = []
    for ac_name in ("f16", "c172p"):
        fl = Flight(AircraftConfig(ac_name))
        fl.reset(np.random.default_rng(1))
        ap = fl.autopilot
        rng = np.random.default_rng(2)
        base = fl.aircraft.last.copy()
        cmds = [Command(), Command(bank=0.5), Command(bank=2.0, bank_rate=0.3),
                Command(load_factor=2.0), Command(load_factor=-5.0), Command(load_factor=20.0),
                Command(airspeed=200.0), Command(throttle=0.7), Command(airspeed_offset=-10.0),
                Command(load_factor_offset=1.0), Command(load_factor_offset=-0.5, bank=-1.0),
                Command(bank=-3.0, airspeed=50.0, airspeed_offset=3.0)]
        for i in range(600):
            row: Any = base + rng.normal(0, 1, base.shape) * np.abs(base) * 0.3
            if i % 3 == 0:
                row = row.tolist()
            c = cmds[i % len(cmds)]
            recs.append(repr(ap.controls(c, row)))
            recs.append(repr((ap._s.int_n, ap._s.int_v, ap._s.h_ref, ap._s.v_ref)))
        for sched in (mv.STurn(), mv.WingRock(), mv.PullUpPushOver(), mv.SpeedChange(),
                      mv.wing_rock_then_turn()):
            fl.reset(np.random.default_rng(4))
            tb = fl.fly(sched, 8.0)
            recs.append(tb._rows.tobytes() if "_rows" in tb.__dict__ else tb.t.tobytes())
    out["autopilot"] = recs
    return out


def _first_difference(x: Any, y: Any) -> str:
    """The first differing field of two records (for the report)."""
    if isinstance(x, tuple) and isinstance(y, tuple):
        for xi, yi in zip(x, y, strict=False):
            if xi != yi:
                if isinstance(xi, list) and isinstance(yi, list):
                    for u, v in zip(xi, yi, strict=False):
                        if u != v:
                            return f"{str(u[:3])[:200]}\n    {str(v[:3])[:200]}"
                return f"{str(xi)[:200]}\n    {str(yi)[:200]}"
    return f"{str(x)[:200]}\n    {str(y)[:200]}"


def compare(ref: dict[str, list[Any]], new: dict[str, list[Any]]) -> int:
    """Print the differences; returns the number of groups that differ."""
    bad = 0
    for k in ref:
        if k not in new:
            print("MISSING", k)
            bad += 1
            continue
        a, b = ref[k], new[k]
        if a == b:
            continue
        bad += 1
        if len(a) != len(b):
            print(k, "length", len(a), len(b))
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            if x != y:
                print(k, "first difference at record", i, "\n   ", _first_difference(x, y))
                break
    n = sum(len(v) for v in ref.values())
    print(f"{len(ref)} groups, {n} records:", "BIT-IDENTICAL" if not bad else f"{bad} DIFFERENT")
    return bad


_NP_SCALAR = re.compile(r"np\.float(?:64|32)\(([^()]*)\)")
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?|nan|inf")


def _numbers(x: Any, dtype: str, out: list[float], skeleton: list[Any]) -> str:
    """Append the numbers of record *x* to *out* and its non-numeric parts to *skeleton*;
    returns the dtype string last seen (the dtype of the bytes that follow it)."""
    if isinstance(x, (tuple, list)):
        for v in x:
            dtype = _numbers(v, dtype, out, skeleton)
    elif isinstance(x, bytes):
        out.extend(np.frombuffer(x, dtype=np.dtype(dtype)).astype(float).tolist())
        skeleton.append(("bytes", len(x)))
    elif isinstance(x, str):
        if x in ("<f4", "<f8", "<i8", "<i4", "|b1", "<u4", "<u8"):
            dtype = x
        x = _NP_SCALAR.sub(r"\1", x)  # np.float64(0.5) and 0.5 are the same number
        out.extend(float(t) for t in _NUMBER.findall(x))
        skeleton.append(_NUMBER.sub("#", x))
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        out.append(float(x))
        skeleton.append("#")
    else:
        skeleton.append(repr(x))
    return dtype


def compare_tolerance(ref: dict[str, list[Any]], new: dict[str, list[Any]], rtol: float,
                      atol: float) -> int:
    """:func:`compare` to a tolerance; returns the number of groups out of it."""
    bad = 0
    worst_rel = worst_abs = 0.0
    for k in ref:
        if k not in new:
            print("MISSING", k)
            bad += 1
            continue
        a_num: list[float] = []
        b_num: list[float] = []
        a_sk: list[Any] = []
        b_sk: list[Any] = []
        _numbers(ref[k], "<f8", a_num, a_sk)
        _numbers(new[k], "<f8", b_num, b_sk)
        if a_sk != b_sk or len(a_num) != len(b_num):
            i = next((j for j, (u, v) in enumerate(zip(a_sk, b_sk, strict=False)) if u != v),
                     min(len(a_sk), len(b_sk)))
            print(f"{k}: structure differs at item {i}: "
                  f"{str(a_sk[i:i + 1])[:120]} vs {str(b_sk[i:i + 1])[:120]}")
            bad += 1
            continue
        x, y = np.array(a_num), np.array(b_num)
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        with np.errstate(invalid="ignore", over="ignore"):  # inf vs finite, nan vs number
            d = np.where(same, 0.0, np.abs(y - x))
            rel = np.where(same, 0.0, d / np.maximum(np.abs(x), 1e-300))
        d[np.isnan(d)] = np.inf
        rel[np.isnan(rel)] = np.inf
        ok = same | (d <= atol + rtol * np.abs(x))
        worst_rel = max(worst_rel, float(rel.max(initial=0.0)))
        worst_abs = max(worst_abs, float(d.max(initial=0.0)))
        if not ok.all():
            bad += 1
            j = int(np.argmax(~ok))
            print(f"{k}: {int((~ok).sum())} of {x.size} numbers out of tolerance; first "
                  f"{x[j]!r} vs {y[j]!r}; largest relative difference {rel.max():.3g}")
    n = sum(len(v) for v in ref.values())
    verdict = (f"WITHIN rtol={rtol:g}, atol={atol:g}" if not bad else f"{bad} OUT OF TOLERANCE")
    print(f"{len(ref)} groups, {n} records: {verdict}; largest relative difference "
          f"{worst_rel:.3g}, largest absolute difference {worst_abs:.3g}")
    return bad


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("mode", nargs="?", choices=("save", "compare"), default="compare")
    p.add_argument("--ref", default="/tmp/alignenv_semantics_ref.pkl",
                   help="reference file (written by 'save', read by 'compare')")
    p.add_argument("--rtol", type=float, default=None,
                   help="compare numbers to this relative tolerance instead of bit for bit")
    p.add_argument("--atol", type=float, default=0.0,
                   help="absolute tolerance added to --rtol (default 0)")
    args = p.parse_args()
    out = rollout()
    if args.mode == "save":
        with open(args.ref, "wb") as f:
            pickle.dump(out, f)
        print("saved", len(out), "groups", sum(len(v) for v in out.values()), "records to",
              args.ref)
        return
    with open(args.ref, "rb") as f:
        ref = pickle.load(f)  # noqa: S301 - a file this script wrote
    if args.rtol is None:
        sys.exit(1 if compare(ref, out) else 0)
    sys.exit(1 if compare_tolerance(ref, out, args.rtol, args.atol) else 0)


if __name__ == "__main__":
    main()
