"""Run a policy for episodes on fixed seeds and measure each one (no plotting here).

Metrics of an episode (:class:`EpisodeResult`; angles in radians):

* ``final_misalignment`` -- whole angle of the final estimate's true error
  (``info["misalignment"]``, Lipton §2.4.1);
* ``final_tilt``, ``final_heading`` -- the final error rotation vector
  ``info["misalignment_axes"]`` (estimated-slave axes) is rotated into the
  local level frame with the final attitude of the estimated slave frame,
  ``phi_n = C_nb C_ms_est phi_s`` (master attitude from the truth, mounting
  from the filter's estimate); tilt is ``hypot(phi_n[0], phi_n[1])`` (north and
  east components), heading ``|phi_n[2]|`` (about the vertical);
* ``final_sigma`` -- the filter's whole-angle 1-sigma ``sqrt(tr P_mumu)``;
* ``lipton_reference`` -- the thesis' analytic misalignment for the match
  vectors flown (``info["lipton_reference"]``) and ``ratio_to_reference``
  = final misalignment / reference;
* ``time_to_<x>mrad`` -- the first time [s] after which the true error stays
  at or below the threshold to the episode's end (``None``: never);
* ``series`` -- the env's per-agent-step telemetry of the episode
  (:class:`alignenv.telemetry.Telemetry`, keys :data:`SERIES_KEYS`: the same
  recorder draws the env's render and feeds ``--export``'s custom properties);
* ``return`` -- the sum of rewards; ``envelope_violations`` -- the number of
  steps with a negative ``load_factor``, ``altitude`` or ``airspeed`` reward
  term; ``termination_reason`` -- ``info["termination_reason"]``, or
  ``"time_limit"`` when truncated.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from alignenv.telemetry import SERIES_KEYS as SERIES_KEYS  # the keys of EpisodeResult.series

ENVELOPE_TERMS = ("load_factor", "altitude", "airspeed")
DEFAULT_THRESHOLDS = (2e-3, 1e-3, 5e-4, 4e-4)
"""Time-to-threshold levels [rad].  2 and 1 mrad only separate the non-rolling flights (every
rolling maneuver is below 1 mrad within ~0.5 s on v0); 0.5 and 0.4 mrad lie at the error
floor the maneuvers reach and separate them by the fraction of episodes that get there
(60 s, 10 seeds: 40-80 % at 0.5 mrad, 20-70 % at 0.4 mrad)."""


def threshold_key(th: float) -> str:
    """``time_to_2mrad`` for 2e-3 (``time_to_0.5mrad`` for 5e-4)."""
    return f"time_to_{th * 1e3:g}mrad"


@dataclass
class EpisodeResult:
    """One evaluated episode (see the module docstring for the metrics)."""

    seed: int
    final_misalignment: float
    final_tilt: float
    final_heading: float
    final_sigma: float
    lipton_reference: float
    ratio_to_reference: float
    initial_misalignment: float
    time_to_threshold: dict[str, float | None]
    episode_return: float
    envelope_violations: int
    termination_reason: str
    steps: int
    duration: float
    series: dict[str, list[float]] = field(default_factory=dict, repr=False)
    #: The episode's truth and IMU increments when run with ``record=True``
    #: (:class:`alignenv.evaluation.export.IncrementRecorder`), else None.
    recording: Any = field(default=None, repr=False, compare=False)

    def to_dict(self, with_series: bool = False) -> dict[str, Any]:
        d: dict[str, Any] = {
            "seed": self.seed,
            "final_misalignment": self.final_misalignment,
            "final_tilt": self.final_tilt,
            "final_heading": self.final_heading,
            "final_sigma": self.final_sigma,
            "lipton_reference": self.lipton_reference,
            "ratio_to_reference": self.ratio_to_reference,
            "initial_misalignment": self.initial_misalignment,
            **self.time_to_threshold,
            "return": self.episode_return,
            "envelope_violations": self.envelope_violations,
            "termination_reason": self.termination_reason,
            "steps": self.steps,
            "duration": self.duration,
        }
        if with_series:
            d["series"] = self.series
        return d


def _tilt_heading(base: Any, axes: np.ndarray) -> tuple[float, float]:
    run = base.run
    C_nb = np.asarray(run.truth.C_nb[-1])
    phi_n = C_nb @ np.asarray(run.filter.C_ms_est) @ np.asarray(axes, dtype=float)
    return float(math.hypot(phi_n[0], phi_n[1])), float(abs(phi_n[2]))


def time_to_threshold(t: Sequence[float], err: Sequence[float], th: float) -> float | None:
    """First time after which *err* stays <= *th* to the end (None if the last value is above)."""
    e = np.asarray(err, dtype=float)
    above = np.nonzero(~(e <= th))[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == e.size - 1:
        return None
    return float(t[above[-1] + 1])


def run_episode(env: Any, policy: Any, seed: int,
                thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
                deterministic: bool = True, record: bool = False) -> EpisodeResult:
    """Fly one episode of *policy* on *env* from ``env.reset(seed=seed)``.

    ``record=True`` keeps the truth and both IMUs' increments of the episode in
    ``result.recording`` (for :func:`alignenv.evaluation.export.export_episode`); the
    episode's numbers are the same either way.
    """
    base = env.unwrapped
    if record:
        from alignenv.evaluation.export import IncrementRecorder

        rec = IncrementRecorder()
        rec.meta = {"seed": int(seed), "env_id": getattr(getattr(env, "spec", None), "id",
                                                         None),
                    "env_kwargs": getattr(base, "_kwargs", None)}
        base.run.recorder = rec
        try:
            res = run_episode(env, policy, seed, thresholds, deterministic)
            rec.finish(base.run)
        finally:
            base.run.recorder = None
        res.recording = rec
        return res
    obs, info = env.reset(seed=int(seed))
    initial = float(info["misalignment"])
    state = None
    episode_start = np.ones((1,), dtype=bool)
    ret, violations, steps = 0.0, 0, 0
    reason = "time_limit"
    while True:
        action, state = policy.predict(obs, state=state, episode_start=episode_start,
                                       deterministic=deterministic)
        episode_start = np.zeros((1,), dtype=bool)
        obs, reward, terminated, truncated, info = env.step(np.asarray(action).reshape(-1))
        steps += 1
        ret += float(reward)
        terms = info.get("reward_terms", {})
        if any(float(terms.get(k, 0.0)) < 0.0 for k in ENVELOPE_TERMS):
            violations += 1
        if terminated or truncated:
            if terminated:
                reason = str(info.get("termination_reason", "terminated"))
            break
    # The series of the episode: what the env's telemetry recorded at reset and after
    # every step (alignenv.telemetry; the same values as each step's info).
    series = base.telemetry.series()
    final = float(info["misalignment"])
    tilt, heading = _tilt_heading(base, info["misalignment_axes"])
    ref = float(info["lipton_reference"])
    return EpisodeResult(
        seed=int(seed), final_misalignment=final, final_tilt=tilt, final_heading=heading,
        final_sigma=float(info["misalignment_sigma"]), lipton_reference=ref,
        ratio_to_reference=final / ref if ref > 0 else float("nan"),
        initial_misalignment=initial,
        time_to_threshold={threshold_key(th): time_to_threshold(series["t"],
                                                               series["misalignment"], th)
                           for th in thresholds},
        episode_return=ret, envelope_violations=violations, termination_reason=reason,
        steps=steps, duration=float(info["time"]), series=series)


def evaluate(env: Any, policy: Any, seeds: Sequence[int],
             thresholds: Sequence[float] = DEFAULT_THRESHOLDS, progress: bool = True,
             desc: str = "episodes",
             callback: Callable[[EpisodeResult], None] | None = None,
             record: int = 0) -> list[EpisodeResult]:
    """Run *policy* for one episode per seed, the first *record* of them with
    ``run_episode(..., record=True)`` (a progress bar over the episodes on stderr:
    redrawn on a terminal, a plain line every ~10 s otherwise, see :mod:`alignenv.progress`)."""
    from alignenv.progress import progress_bar

    out: list[EpisodeResult] = []
    for s in progress_bar(list(seeds), desc=desc, unit="ep", disable=not progress):
        res = run_episode(env, policy, s, thresholds, record=len(out) < record)
        out.append(res)
        if callback is not None:
            callback(res)
    return out


# ------------------------------------------------------------------ summary
SUMMARY_METRICS = ("final_misalignment", "final_tilt", "final_heading", "final_sigma",
                   "lipton_reference", "ratio_to_reference", "return", "envelope_violations")


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "rms": None, "median": None, "p90": None}
    return {"mean": float(v.mean()), "rms": float(np.sqrt(np.mean(v * v))),
            "median": float(np.median(v)), "p90": float(np.percentile(v, 90))}


def summarize(results: Sequence[EpisodeResult],
              thresholds: Sequence[float] = DEFAULT_THRESHOLDS) -> dict[str, Any]:
    """Mean, RMS, median and 90th percentile of every metric, as flat keys.

    Keys are ``<stat>_<metric>`` (e.g. ``rms_final_misalignment`` [rad]); the
    threshold times are taken over the episodes that reached the threshold,
    with ``fraction_reached_<x>mrad`` beside them.  ``series`` holds the RMS
    over episodes, at each recorded time, of the true error, the filter's
    1-sigma and the Lipton reference (over the episodes still running).
    """
    eps = [r.to_dict() for r in results]
    out: dict[str, Any] = {"n_episodes": len(eps)}
    keys = list(SUMMARY_METRICS) + [threshold_key(th) for th in thresholds]
    for k in keys:
        for stat, val in _stats([e[k] for e in eps]).items():
            out[f"{stat}_{k}"] = val
    for th in thresholds:
        k = threshold_key(th)
        out[f"fraction_reached_{k[len('time_to_'):]}"] = (
            float(np.mean([e[k] is not None for e in eps])) if eps else None)
    reasons: dict[str, int] = {}
    for e in eps:
        reasons[e["termination_reason"]] = reasons.get(e["termination_reason"], 0) + 1
    out["termination_reasons"] = reasons
    out["episodes_with_violations"] = int(sum(e["envelope_violations"] > 0 for e in eps))
    out["series"] = rms_series(results)
    return out


def rms_series(results: Sequence[EpisodeResult]) -> dict[str, list[float]]:
    """RMS over episodes at each step index (episodes that ended early drop out)."""
    if not results:
        return {"t": [], "misalignment": [], "sigma": [], "lipton": [], "n": []}
    longest = max(results, key=lambda r: len(r.series["t"]))
    n = len(longest.series["t"])
    out: dict[str, list[float]] = {"t": list(longest.series["t"]), "n": []}
    for key in ("misalignment", "sigma", "lipton"):
        vals = []
        for i in range(n):
            col = [r.series[key][i] for r in results if len(r.series[key]) > i]
            vals.append(float(np.sqrt(np.mean(np.square(col)))))
        out[key] = vals
    out["n"] = [sum(len(r.series["t"]) > i for r in results) for i in range(n)]
    return out


def paired_differences(data: dict[str, Any]) -> dict[str, dict[str, float | int | None]]:
    """Paired comparison of every policy with the first one on the same seeds.

    Per policy: ``d_ms`` = mean over seeds of ``e_policy^2 - e_first^2`` [rad^2] (the
    difference of the mean-square final misalignments), ``d_ms_se`` its standard error
    from the per-seed differences (``std(ddof=1) / sqrt(n)``; None for n < 2), ``n``,
    and ``wins``, the seeds where the policy ends below the first one.  Common random
    numbers make this far tighter than comparing two RMS values: the same seed is the
    same misalignment and the same sensor errors for every policy.  Episodes without a
    final value (NaN) are left out of both sides.
    """
    first = data["policies"][0]
    ref = np.array([e["final_misalignment"] for e in first["episodes"]], dtype=float)
    out: dict[str, dict[str, float | int | None]] = {}
    for entry in data["policies"]:
        e = np.array([x["final_misalignment"] for x in entry["episodes"]], dtype=float)
        ok = np.isfinite(e) & np.isfinite(ref)
        d = e[ok] ** 2 - ref[ok] ** 2
        n = int(d.size)
        out[entry["name"]] = {
            "reference": first["name"], "n": n,
            "d_ms": float(d.mean()) if n else None,
            "d_ms_se": float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else None,
            "wins": int(np.sum(e[ok] < ref[ok]))}
    return out
