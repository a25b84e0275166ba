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
  ``final_misalignment``, ``final_tilt``/``final_heading`` and ``final_sigma`` are those
  of the env's chosen frame (``error_frame``: the slave's case by default, or its
  instrument frame);
* ``final_error_case``, ``final_error_instrument`` -- the true whole-angle error of the
  slave's case frame and of its instrument frame (the accelerometer triad's axes)
  (``info["misalignment_case"]``, ``info["misalignment_instrument"]``);
  ``final_sigma_case``, ``final_sigma_instrument`` the filter's 1-sigma of each
  (``info["misalignment_sigma_<frame>"]``); ``final_gyro_frame_error`` the error of the
  gyro triad's frame relative to the instrument frame (``info["gyro_frame_error"]``),
  ``final_gyro_frame_sigma`` its 1-sigma (``info["gyro_frame_sigma"]``);
* ``nees_final`` -- ``e^T P^-1 e`` of the chosen frame at the end, *e*
  ``info["misalignment_axes"]``, *P* ``info["misalignment_covariance"]`` (chi-square with
  3 dof for a consistent filter; :func:`alignenv.telemetry.nees`);
* ``lipton_reference`` -- the thesis' analytic misalignment for the match
  vectors flown (``info["lipton_reference"]``) and ``ratio_to_reference``
  = final misalignment / reference;
* ``information_bound`` -- with the env's ``information_bound=True`` (v1), the whole-angle
  1-sigma of the information bound at the end, in the chosen frame
  (``info["information_bound"]``: the best the filter's model could know on this very
  flight, docs/estimation.md), and ``ratio_to_bound`` = final misalignment / bound; NaN
  without the bound;
* ``time_to_<x>mrad`` -- the first time [s] after which the true error stays
  at or below the threshold to the episode's end (``None``: never);
* ``series`` -- the env's per-agent-step telemetry of the episode
  (:class:`alignenv.telemetry.Telemetry`, keys :data:`SERIES_KEYS`: the same
  recorder draws the env's render and feeds ``--export``'s custom properties);
* ``return`` -- the sum of rewards; ``envelope_violations`` -- the number of
  steps with a negative ``load_factor``, ``altitude`` or ``airspeed`` reward
  term; ``termination_reason`` -- ``info["termination_reason"]``, or
  ``"time_limit"`` when truncated.

Batched flights (issue 14): :func:`run_episodes` flies a chunk of seeds of one policy as
one batch on a gymnasium vector env (:func:`make_vector_env`, one slot per seed) and
gives every seed the same :class:`EpisodeResult` as :func:`run_episode` on the single env
(to floating-point tolerance: a seed's episode does not depend on its slot or on N).
:func:`fly_batch` is the loop underneath (also the policy search's, ``agents/search.py``):
both gymnasium autoreset modes (``metadata["autoreset_mode"]``) are handled, and a slot's
outputs after its episode ended are ignored.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from alignenv.telemetry import SERIES_KEYS as SERIES_KEYS  # the keys of EpisodeResult.series
from alignenv.telemetry import frame_values

ENVELOPE_TERMS = ("load_factor", "altitude", "airspeed")
DEFAULT_THRESHOLDS = (2e-3, 1e-3, 5e-4, 4e-4)
"""Time-to-threshold levels [rad].  2 and 1 mrad only separate the non-rolling flights (every
rolling maneuver is below 1 mrad within ~0.5 s on v0); 0.5 and 0.4 mrad lie at the error
floor the maneuvers reach and separate them by the fraction of episodes that get there
(60 s, 10 seeds: 40-80 % at 0.5 mrad, 20-70 % at 0.4 mrad)."""


#: The per-episode columns of the two frames (issue 15) and the series key of each: a
#: column is its series' last value (:func:`frame_columns`).
FRAME_COLUMNS = {"final_error_case": "misalignment_case",
                 "final_error_instrument": "misalignment_instrument",
                 "final_sigma_case": "sigma_case",
                 "final_sigma_instrument": "sigma_instrument",
                 "final_gyro_frame_error": "gyro_frame_error",
                 "final_gyro_frame_sigma": "gyro_frame_sigma",
                 "nees_final": "nees"}
#: Degrees of freedom of the misalignment NEES (a 3-vector).
NEES_DOF = 3
#: Level of the two-sided chi-square band of the mean NEES (:func:`nees_band`).
NEES_LEVEL = 0.95


def frame_columns(info: Any) -> dict[str, float]:
    """:data:`FRAME_COLUMNS` of one episode from its final info (one slot's)."""
    v = frame_values(info)
    return {col: v[key] for col, key in FRAME_COLUMNS.items()}


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def bound_columns(info: Any, final: float) -> dict[str, float]:
    """``information_bound`` and ``ratio_to_bound`` of one episode from its final info
    (NaN without ``info["information_bound"]``)."""
    bound = float(info.get("information_bound", math.nan))
    return {"information_bound": bound,
            "ratio_to_bound": final / bound if bound > 0 else math.nan}


def nees_band(n_episodes: int, dof: int = NEES_DOF, level: float = NEES_LEVEL
              ) -> tuple[float, float] | None:
    """The two-sided *level* chi-square band of the mean of *n_episodes* NEES values of a
    consistent filter (:func:`alignenv.estimation.kalman.chi2_interval`; dof 3: the
    band is ``[chi2.ppf(0.025, 3 n), chi2.ppf(0.975, 3 n)] / n``); None for n = 0."""
    if n_episodes < 1:
        return None
    from alignenv.estimation.kalman import chi2_interval

    return chi2_interval(dof, int(n_episodes), level)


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
    final_error_case: float
    final_error_instrument: float
    final_sigma_case: float
    final_sigma_instrument: float
    final_gyro_frame_error: float
    final_gyro_frame_sigma: float
    nees_final: float
    information_bound: float = math.nan
    ratio_to_bound: float = math.nan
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
            **{k: getattr(self, k) for k in FRAME_COLUMNS},
            "lipton_reference": self.lipton_reference,
            "ratio_to_reference": self.ratio_to_reference,
            # None (JSON null) without the bound, as in the written report
            "information_bound": _finite_or_none(self.information_bound),
            "ratio_to_bound": _finite_or_none(self.ratio_to_bound),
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


def _tilt_heading(C_nb: Any, C_ms_est: Any, axes: np.ndarray) -> tuple[float, float]:
    """Tilt and heading of the error rotation vector *axes* (estimated-slave axes):
    ``phi_n = C_nb C_ms_est phi_s`` (see the module docs)."""
    phi_n = np.asarray(C_nb) @ np.asarray(C_ms_est) @ np.asarray(axes, dtype=float)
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
    tilt, heading = _tilt_heading(base.run.truth.C_nb[-1], base.run.filter.C_ms_est,
                                  info["misalignment_axes"])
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
        steps=steps, duration=float(info["time"]), **frame_columns(info),
        **bound_columns(info, final), series=series)


# ------------------------------------------------------------------ batched flights
#: How :func:`make_vector_env` builds its vector env: gymnasium's ``vectorization_mode``
#: (the native :class:`~alignenv.envs.vector.TransferAlignVectorEnv`).
VECTORIZATION_MODE = "vector_entry_point"


def make_vector_env(env_id: str, n: int, env_kwargs: dict[str, Any] | None = None,
                    wrappers: Sequence[Callable[[Any], Any]] | None = None) -> Any:
    """A gymnasium vector env of *n* slots of *env_id* (``gym.make_vec``) with *env_kwargs*.

    The one place where the training, the search and the evaluation build their batched
    env.  *wrappers* (per-slot ``gymnasium.Wrapper`` factories, e.g. the training's
    ``PairedBaselineReward``) need per-slot envs: with them the vector env is gymnasium's
    ``sync`` one whatever :data:`VECTORIZATION_MODE` says.
    """
    import gymnasium as gym

    import alignenv  # noqa: F401 - registers the ids

    mode = VECTORIZATION_MODE if not wrappers else "sync"
    kw: dict[str, Any] = {"wrappers": list(wrappers)} if wrappers else {}
    return gym.make_vec(env_id, num_envs=int(n), vectorization_mode=mode,
                        **kw, **dict(env_kwargs or {}))


def sb3_vec_env(vector_env: Any) -> Any:
    """The stable-baselines3 ``VecEnv`` of a gymnasium vector env (from
    :func:`make_vector_env`; :class:`alignenv.envs.sb3.Sb3VecEnv`): slot ``i`` is SB3's
    env ``i``, so ``seed(s)`` before the first reset seeds slot ``i`` with ``s + i``."""
    from alignenv.envs.sb3 import Sb3VecEnv

    return Sb3VecEnv(vector_env)


def autoreset_mode(venv: Any) -> str:
    """``"NextStep"``, ``"SameStep"`` or ``"Disabled"``: the vector env's autoreset mode
    (``metadata["autoreset_mode"]``, gymnasium's default NEXT_STEP when absent)."""
    mode = (getattr(venv, "metadata", None) or {}).get("autoreset_mode", "NextStep")
    return str(getattr(mode, "value", mode))


def _base(venv: Any) -> Any:
    return getattr(venv, "unwrapped", venv)


def settings_env(venv: Any) -> Any:
    """What ``make_baseline(name, env=...)`` reads the episode length and the action
    scaling from: the native vector env itself (it has the single env's ``options``), or
    the first slot of gymnasium's sync vector env."""
    base = _base(venv)
    return base if hasattr(base, "options") else base.envs[0]


#: The truth fields the telemetry and the final tilt/heading read (their last sample).
_LAST_TRUTH = ("lat", "lon", "alt", "euler", "load_factor", "airspeed", "C_nb")


def _cores(venv: Any) -> list[tuple[Any, int]]:
    """``(episode core, index)`` of every slot (:class:`~alignenv.envs.core.EpisodeBatch`):
    the native vector env's one core, or each sync slot env's N = 1 core."""
    base = _base(venv)
    core = getattr(base, "core", None)
    if core is not None:
        return [(core, i) for i in range(int(venv.num_envs))]
    return [(e.unwrapped.core, 0) for e in base.envs]


def _last_samples(rows: np.ndarray, time: np.ndarray) -> list[Any]:
    from types import SimpleNamespace

    from alignenv.sim.truth import TruthBatch

    tb = TruthBatch.from_rows(np.asarray(rows)[:, None, :])
    last = {k: np.asarray(getattr(tb, k)) for k in _LAST_TRUTH}
    return [SimpleNamespace(time=float(time[i]),
                            truth=SimpleNamespace(**{k: v[i] for k, v in last.items()}))
            for i in range(len(time))]


def slot_states(venv: Any) -> list[Any]:
    """Every slot's reported state after the last reset or step, as the single env hands
    it to :class:`~alignenv.telemetry.Telemetry`: ``time`` and ``truth`` (its ``[-1]`` the
    last sample) of the episode core's readout (a failed step reports the last good
    one), read for all slots at once."""
    cores = _cores(venv)
    rows = np.stack([c.readout.end[i] for c, i in cores])
    time = np.array([c.readout.time[i] for c, i in cores], dtype=float)
    return _last_samples(rows, time)


def final_attitudes(venv: Any, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Slot *i*'s master attitude ``C_nb`` (its aircraft's last row) and mounting estimate
    ``C_ms_est`` (its filter's), for the final tilt/heading."""
    core, j = _cores(venv)[i]
    batch = core.batch
    state = _last_samples(np.asarray(batch.last_rows)[j:j + 1], np.zeros(1))[0]
    return state.truth.C_nb[-1], np.asarray(batch.filter.C_ms_est[j])


@dataclass
class BatchEpisode:
    """What :func:`fly_batch` measured of one slot's episode."""

    seed: int
    episode_return: float
    steps: int
    terminated: bool
    initial_info: dict[str, Any]
    final_info: dict[str, Any]
    envelope_violations: int
    end: Any = None  #: what ``at_end(venv, slot, info)`` returned at the episode's end


def _slot_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Slot *i*'s entries of a vector info dict (gymnasium's arrays + ``_key`` masks)."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if k.startswith("_") or k in ("final_info", "final_obs"):
            continue
        mask = info.get("_" + k)
        if mask is not None and not bool(np.asarray(mask)[i]):
            continue
        if isinstance(v, dict):
            out[k] = _slot_info(v, i)
        else:
            x = v[i]
            out[k] = x.item() if isinstance(x, np.generic) else x
    return out


def _envelope_flags(info: dict[str, Any], n: int) -> np.ndarray:
    """(n,) bool: the slots whose step had a negative envelope reward term."""
    terms = info.get("reward_terms") or {}
    bad = np.zeros(n, dtype=bool)
    for k in ENVELOPE_TERMS:
        if k in terms:
            bad |= np.asarray(terms[k], dtype=float) < 0.0
    return bad


def _merge_final(info: dict[str, Any], final: dict[str, Any], mask: np.ndarray
                 ) -> dict[str, Any]:
    """*info* with the slots of *mask* taken from *final* (a SAME_STEP ``final_info``:
    the values of the step that ended those slots' episodes), in the vector convention."""
    out = dict(info)
    for k, v in final.items():
        if k.startswith("_"):
            continue
        m = mask & np.asarray(final.get("_" + k, np.ones_like(mask)), dtype=bool)
        if isinstance(v, dict):
            out[k] = _merge_final(info.get(k) or {}, v, m)
            continue
        had = np.asarray(info.get("_" + k, np.full_like(mask, k in info)), dtype=bool)
        if k in info:
            arr = np.array(info[k], copy=True)
            arr[m] = np.asarray(v)[m]
        else:
            arr = np.array(v, copy=True)
        out[k] = arr
        out["_" + k] = had & ~mask | m
    return out


def fly_batch(venv: Any, act: Callable[[np.ndarray], np.ndarray], seeds: Sequence[int],
              at_end: Callable[[Any, int, dict[str, Any]], Any] | None = None,
              on_step: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                 dict[str, Any]], None] | None = None,
              on_reset: Callable[[dict[str, Any]], None] | None = None
              ) -> list[BatchEpisode]:
    """Fly one episode per slot of *venv* (``len(seeds) == venv.num_envs``) from
    ``venv.reset(seed=seeds)``, every slot's actions from ``act(obs (N, obs_dim))``, until
    every slot's episode has ended; one :class:`BatchEpisode` per slot, in slot order.

    A slot whose episode has ended keeps being stepped with the others (its autoreset
    episode is ignored).  A step's values for a slot whose episode it ended are that
    step's info under NEXT_STEP autoreset and its ``final_info`` under SAME_STEP
    (``metadata["autoreset_mode"]``).  ``on_step(obs, actions, reward, running, info)``
    sees every step (*running*: the slots whose episode the step belongs to; *info* with
    the ended slots' own values); ``on_reset(info)`` the reset; ``at_end(venv, slot,
    final_info)`` is called when a slot's episode ends (before the next step).
    """
    n = int(venv.num_envs)
    if len(seeds) != n:
        raise ValueError(f"fly_batch: {len(seeds)} seeds for a vector env of {n} slots")
    same_step = autoreset_mode(venv) == "SameStep"
    obs, info = venv.reset(seed=[int(s) for s in seeds])
    if on_reset is not None:
        on_reset(info)
    initial = [_slot_info(info, i) for i in range(n)]
    running = np.ones(n, dtype=bool)
    ret = np.zeros(n)
    steps = np.zeros(n, dtype=int)
    violations = np.zeros(n, dtype=int)
    out: list[BatchEpisode | None] = [None] * n
    while running.any():
        actions = act(obs)
        nxt, reward, term, trunc, info = venv.step(actions)
        if same_step and "final_info" in info:
            info = _merge_final(info, info["final_info"],
                                np.asarray(info.get("_final_info", term | trunc), dtype=bool))
        reward = np.asarray(reward, dtype=float)
        if on_step is not None:
            on_step(obs, actions, reward, running.copy(), info)
        obs = nxt
        done = running & (np.asarray(term) | np.asarray(trunc))
        ret[running] += reward[running]
        steps[running] += 1
        violations[running & _envelope_flags(info, n)] += 1
        for i in np.flatnonzero(done):
            fin = _slot_info(info, int(i))
            out[i] = BatchEpisode(int(seeds[i]), float(ret[i]), int(steps[i]), bool(term[i]),
                                  initial[i], fin, int(violations[i]),
                                  at_end(venv, int(i), fin) if at_end is not None else None)
        running &= ~done
    return [o for o in out if o is not None]


def _result(ep: BatchEpisode, thresholds: Sequence[float]) -> EpisodeResult:
    """The :class:`EpisodeResult` of a batched episode (the same fields as
    :func:`run_episode`'s, from the slot's infos and its end state)."""
    info = ep.final_info
    series, tilt, heading = ep.end
    final = float(info["misalignment"])
    ref = float(info["lipton_reference"])
    reason = (str(info.get("termination_reason", "terminated")) if ep.terminated
              else "time_limit")
    return EpisodeResult(
        seed=ep.seed, final_misalignment=final, final_tilt=tilt, final_heading=heading,
        final_sigma=float(info["misalignment_sigma"]), lipton_reference=ref,
        ratio_to_reference=final / ref if ref > 0 else float("nan"),
        initial_misalignment=float(ep.initial_info["misalignment"]),
        time_to_threshold={threshold_key(th): time_to_threshold(series["t"],
                                                               series["misalignment"], th)
                           for th in thresholds},
        episode_return=ep.episode_return, envelope_violations=ep.envelope_violations,
        termination_reason=reason, steps=ep.steps, duration=float(info["time"]),
        **frame_columns(info),
        **bound_columns(info, final), series=series)


def batch_actions(policy: Any, n_act: int) -> Callable[[np.ndarray], np.ndarray]:
    """``act(obs (N, obs_dim)) -> (N, n_act) float32``: the deterministic actions of
    *policy* (``predict`` interface, batched: an SB3 model or a scripted baseline)."""
    def act(obs: np.ndarray) -> np.ndarray:
        a, _ = policy.predict(obs, deterministic=True)
        return np.asarray(a, dtype=np.float32).reshape(len(obs), n_act)

    return act


def run_episodes(venv: Any, policy: Any, seeds: Sequence[int],
                 thresholds: Sequence[float] = DEFAULT_THRESHOLDS) -> list[EpisodeResult]:
    """:func:`run_episode` of every seed of *seeds* as one batch on *venv* (a vector env
    of ``len(seeds)`` slots, :func:`make_vector_env`, NEXT_STEP autoreset), the policy's
    ``predict`` called once per agent step on all slots; results in the order of *seeds*.

    Each slot's series is recorded by its own :class:`~alignenv.telemetry.Telemetry`
    from the slot's state (:func:`slot_states`) and the step's info, as the single env's.
    """
    if autoreset_mode(venv) != "NextStep":
        raise ValueError(f"run_episodes reads each slot's run after its last step; the "
                         f"vector env's autoreset mode is {autoreset_mode(venv)!r}, allowed: "
                         f"'NextStep'")
    from alignenv.telemetry import FRAME_INFO_KEYS, Telemetry

    n_act = int(np.prod(venv.single_action_space.shape))
    tel = [Telemetry() for _ in seeds]

    def values(info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.asarray(info["misalignment"], dtype=float),
                np.asarray(info["misalignment_sigma"], dtype=float),
                np.asarray(info["lipton_reference"], dtype=float))

    def frames(info: dict[str, Any], i: int) -> dict[str, Any]:
        return {k: info[k][i] for k in FRAME_INFO_KEYS}

    def on_reset(info: dict[str, Any]) -> None:
        err, sigma, lipton = values(info)
        for i, (t, state) in enumerate(zip(tel, slot_states(venv), strict=True)):
            t.start(state, float(err[i]), float(sigma[i]), float(lipton[i]),
                    frames=frames(info, i))

    def on_step(_obs: Any, _a: Any, _r: Any, running: np.ndarray,
                info: dict[str, Any]) -> None:
        err, sigma, lipton = values(info)
        states = slot_states(venv)
        for i in np.flatnonzero(running):
            st = states[i]
            tel[i].record(st, float(err[i]), float(sigma[i]), float(lipton[i]),
                          truth=st.truth, time=st.time, frames=frames(info, int(i)))

    def at_end(_venv: Any, i: int, info: dict[str, Any]) -> tuple[Any, float, float]:
        return (tel[i].series(), *_tilt_heading(*final_attitudes(venv, i),
                                                info["misalignment_axes"]))

    eps = fly_batch(venv, batch_actions(policy, n_act), seeds, at_end=at_end,
                    on_step=on_step, on_reset=on_reset)
    return [_result(ep, thresholds) for ep in eps]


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
                   *FRAME_COLUMNS, "lipton_reference", "ratio_to_reference",
                   "information_bound", "ratio_to_bound", "return",
                   "envelope_violations")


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
    with ``fraction_reached_<x>mrad`` beside them.  The NEES: ``mean_nees_final`` with
    ``nees_dof`` (3), ``nees_band`` (the two-sided 95 % chi-square band of the mean of
    ``nees_n`` episodes, :func:`nees_band`; None without episodes) and ``nees_in_band``.
    ``series`` holds the RMS over episodes, at each recorded time, of the true error, the
    filter's 1-sigma and the Lipton reference, of both frames' error and 1-sigma and the
    gyro frame's error, and the mean NEES (over the episodes still running).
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
    n_nees = int(sum(e["nees_final"] is not None and math.isfinite(e["nees_final"])
                     for e in eps))
    band = nees_band(n_nees)
    mean = out["mean_nees_final"]
    out.update({"nees_dof": NEES_DOF, "nees_n": n_nees,
                "nees_band": None if band is None else list(band),
                "nees_in_band": None if band is None or mean is None
                else bool(band[0] <= mean <= band[1])})
    out["series"] = rms_series(results)
    return out


#: The keys of :func:`rms_series` that are RMS values over the episodes (``nees`` is
#: their mean, ``t`` and ``n`` the times and episode counts).
RMS_SERIES_KEYS = ("misalignment", "sigma", "lipton", "misalignment_case",
                   "misalignment_instrument", "sigma_case", "sigma_instrument",
                   "gyro_frame_error", "gyro_frame_sigma")


def rms_series(results: Sequence[EpisodeResult]) -> dict[str, list[float]]:
    """RMS over episodes at each step index of :data:`RMS_SERIES_KEYS`, the mean of
    ``nees`` (episodes that ended early drop out; ``n`` counts those still running)."""
    if not results:
        return {"t": [], **{k: [] for k in RMS_SERIES_KEYS}, "nees": [], "n": []}
    longest = max(results, key=lambda r: len(r.series["t"]))
    n = len(longest.series["t"])
    out: dict[str, list[float]] = {"t": list(longest.series["t"]), "n": []}

    def matrix(key: str) -> np.ndarray:
        m = np.full((len(results), n), np.nan)
        for j, r in enumerate(results):
            v = np.asarray(r.series[key], dtype=float)
            m[j, :v.size] = v
        return m

    ran = np.isfinite(matrix("t"))
    for key in RMS_SERIES_KEYS:
        m = matrix(key)
        out[key] = [float(np.sqrt(np.mean(np.square(m[ran[:, i], i])))) for i in range(n)]
    m = matrix("nees")
    out["nees"] = [float(np.mean(m[ran[:, i], i])) for i in range(n)]
    out["n"] = [int(c) for c in ran.sum(axis=0)]
    return out


def paired_differences(data: dict[str, Any], key: str = "final_misalignment"
                       ) -> dict[str, dict[str, float | int | None]]:
    """Paired comparison of every policy with the first one on the same seeds.

    Per policy: ``d_ms`` = mean over seeds of ``e_policy^2 - e_first^2`` [rad^2] (the
    difference of the mean-square final misalignments), ``d_ms_se`` its standard error
    from the per-seed differences (``std(ddof=1) / sqrt(n)``; None for n < 2), ``n``,
    and ``wins``, the seeds where the policy ends below the first one.  Common random
    numbers make this far tighter than comparing two RMS values: the same seed is the
    same misalignment and the same sensor errors for every policy.  Episodes without a
    final value (NaN or None) are left out of both sides.

    *key* is the per-episode value compared, ``e`` above: the true final error by
    default; ``"final_sigma"`` or ``"information_bound"`` give the difference that a
    consistent estimator's (or the bound's) mean squares predict for the same seeds
    (docs/agents.md uses this to ask what a 100-seed comparison can detect).
    """
    def values(entry: dict[str, Any]) -> np.ndarray:
        return np.array([np.nan if x.get(key) is None else x[key]
                         for x in entry["episodes"]], dtype=float)

    first = data["policies"][0]
    ref = values(first)
    out: dict[str, dict[str, float | int | None]] = {}
    for entry in data["policies"]:
        e = values(entry)
        ok = np.isfinite(e) & np.isfinite(ref)
        d = e[ok] ** 2 - ref[ok] ** 2
        n = int(d.size)
        out[entry["name"]] = {
            "reference": first["name"], "n": n,
            "d_ms": float(d.mean()) if n else None,
            "d_ms_se": float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else None,
            "wins": int(np.sum(e[ok] < ref[ok]))}
    return out


def bound_comparison(data: dict[str, Any]) -> dict[str, dict[str, float | int | None]]:
    """The information bound of every policy's flights (episodes with
    ``information_bound``; empty when no policy has one).

    Per policy: ``n`` the episodes with a bound, ``rms_bound`` [rad],
    ``rms_error_to_rms_bound`` (RMS final error over RMS bound, those episodes: 1 for an
    estimator that reaches the bound), ``median_ratio_to_bound`` (of the per-episode final
    error / the bound of its own flight; about 0.89 for an efficient estimator with an
    isotropic error, the median of ``sqrt(chi2_3 / 3)``) and
    ``median_bound_to_best_baseline``: per seed, the bound of the policy's flight over
    the lowest bound of any baseline's flight of that seed (policies of kind
    ``"baseline"``; below 1: the policy flies a flight that allows more than every
    baseline's), with ``n_paired`` the seeds that have both.
    """
    def bounds(entry: dict[str, Any]) -> dict[int, float]:
        return {int(e["seed"]): float(e["information_bound"]) for e in entry["episodes"]
                if e.get("information_bound") is not None
                and math.isfinite(e["information_bound"])}

    per = {e["name"]: bounds(e) for e in data["policies"]}
    if not any(per.values()):
        return {}
    best: dict[int, float] = {}
    for e in data["policies"]:
        if e.get("kind") == "baseline":
            for seed, b in per[e["name"]].items():
                best[seed] = min(best.get(seed, math.inf), b)
    out: dict[str, dict[str, float | int | None]] = {}
    for entry in data["policies"]:
        b = per[entry["name"]]
        ok = [e for e in entry["episodes"] if int(e["seed"]) in b
              and e.get("final_misalignment") is not None
              and math.isfinite(e["final_misalignment"])]
        ratio = [float(e["ratio_to_bound"]) for e in ok if e.get("ratio_to_bound") is not None]
        err = np.asarray([e["final_misalignment"] for e in ok], dtype=float)
        rel = [b[s] / best[s] for s in b if s in best and best[s] > 0]
        v = np.asarray(list(b.values()), dtype=float)
        vb = np.asarray([b[int(e["seed"])] for e in ok], dtype=float)
        out[entry["name"]] = {
            "n": int(v.size),
            "rms_bound": float(np.sqrt(np.mean(v * v))) if v.size else None,
            "rms_error_to_rms_bound": (float(np.sqrt(np.mean(err ** 2) / np.mean(vb ** 2)))
                                       if err.size and np.any(vb > 0) else None),
            "median_ratio_to_bound": float(np.median(ratio)) if ratio else None,
            "median_bound_to_best_baseline": float(np.median(rel)) if rel else None,
            "n_paired": len(rel)}
    return out
