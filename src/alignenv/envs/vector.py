"""The native vector env: N transfer alignments stepped at once (gymnasium's vector API).

``gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point")`` returns a
:class:`TransferAlignVectorEnv` for every id of :data:`alignenv.envs.ALL_ENV_IDS` (the v0
ids and ``alignenv/TransferAlign-v1``, whose info adds ``latency`` and
``latency_estimate``); see docs/vector.md.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from alignenv.envs.config import check_keys
from alignenv.envs.core import EpisodeBatch, clip_actions
from alignenv.envs.rewards import TERM_NAMES
from alignenv.envs.transfer_align import (
    BOUND_KEYS,
    V1_FLOAT_KEYS,
    ResetNeeded,
    TransferAlignEnv,
    _short,
    env_setup,
)
from alignenv.errors import ConfigError
from alignenv.observation import OBS_BOUND, obs_size

Array = NDArray[np.float64]

#: The single env's keyword arguments and their defaults (the vector env takes the same).
ENV_DEFAULTS: dict[str, Any] = {
    name: p.default for name, p in inspect.signature(TransferAlignEnv.__init__).parameters.items()
    if p.kind is inspect.Parameter.KEYWORD_ONLY}
_INFO_KEYS = ("misalignment", "misalignment_axes", "misalignment_sigma",
              "misalignment_covariance", "misalignment_case", "misalignment_instrument",
              "misalignment_sigma_case", "misalignment_sigma_instrument", "gyro_frame_error",
              "gyro_frame_sigma", "lipton_reference", "total_misalignment", "reward_terms",
              "time", "action_clipped")


class TransferAlignVectorEnv(VectorEnv):
    """N :class:`~alignenv.envs.transfer_align.TransferAlignEnv` episodes stepped at once.

    The same keyword arguments as the single env, checked the same way (one-line
    :class:`ConfigError` naming the field), plus ``num_envs`` (>= 1).  Spaces:
    ``single_observation_space`` / ``single_action_space`` are the single env's;
    ``observation_space`` / ``action_space`` their batches (N, 16|19) and (N, 3|4).
    Reward, observation, termination (crash or envelope: the simulation's reason; filter
    divergence: ``"filter_<reason>"``; ``"altitude_deviation"``) and truncation (at
    ``duration``) are the single env's, per slot: both envs are layers over one batched
    episode core, :class:`~alignenv.envs.core.EpisodeBatch` (the single env is N = 1).

    Info: gymnasium's vector convention -- every key of the single env's info
    (``misalignment``, ``misalignment_axes``, ``misalignment_sigma``,
    ``misalignment_covariance`` (N, 3, 3), ``misalignment_case``,
    ``misalignment_instrument``, ``misalignment_sigma_case``,
    ``misalignment_sigma_instrument``, ``gyro_frame_error``, ``gyro_frame_sigma``,
    ``lipton_reference``, ``total_misalignment``, ``reward_terms`` (a dict of arrays),
    ``time``, ``action_clipped``, ``termination_reason``) as an array with the leading N
    axis, with a boolean mask ``_key`` of the slots that have it.

    Autoreset: ``AutoresetMode.NEXT_STEP`` (gymnasium's default, declared in
    ``metadata["autoreset_mode"]``): the step after a slot terminated or truncated
    resets that slot (its action ignored) and returns its reset observation and info
    with reward 0, ``terminated = truncated = False``.  ``reset(options={"reset_mask":
    mask})`` resets only the masked slots (as gymnasium's ``SyncVectorEnv``); the SB3
    adapter (:class:`alignenv.envs.sb3.Sb3VecEnv`) uses it to restart finished slots in
    the same step.  NEXT_STEP because gymnasium's vector wrappers (``VectorObservationWrapper``
    and so every observation wrapper) accept only NEXT_STEP or DISABLED.

    Seeds: ``reset(seed=s)`` seeds slot i with ``s + i``; ``reset(seed=[s_0, ...])`` slot
    i with ``s_i`` (None: keep the slot's stream).  Slot i seeded with s flies the same
    episode as ``TransferAlignEnv().reset(seed=s)`` with the same actions, whatever N and
    slot; autoresets continue the slot's stream, as a single env's ``reset()`` does.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, **env_kwargs: Any) -> None:
        if not (isinstance(num_envs, (int, np.integer)) and not isinstance(num_envs, bool)
                and num_envs >= 1):
            raise ConfigError(f"num_envs={_short(num_envs)} is invalid; allowed: an integer "
                              f">= 1")
        check_keys(env_kwargs, ENV_DEFAULTS, what="keyword argument of TransferAlignVectorEnv")
        self._kwargs = {**ENV_DEFAULTS, **env_kwargs}
        setup = env_setup(**self._kwargs)
        if self._kwargs["render_mode"] is not None:
            raise ConfigError(f"render_mode={self._kwargs['render_mode']!r} is invalid for "
                              f"the vector env; allowed: None (render a single "
                              f"TransferAlignEnv)")
        self.render_mode = None
        self.num_envs = n = int(num_envs)
        self.scenario, self.options = setup.scenario, setup.options
        self.ap_intervals, self.max_steps = setup.ap_intervals, setup.max_steps
        self.dt_agent = setup.dt_agent
        self.core = EpisodeBatch(setup, n)
        self.batch = self.core.batch
        self._n_act = self.core.n_act
        self.single_action_space = spaces.Box(-1.0, 1.0, (self._n_act,), dtype=np.float32)
        size = obs_size(self.options.episode.include_estimate)
        self.single_observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (size,),
                                                   dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._autoreset = np.zeros(n, dtype=bool)
        self._started = False
        self._info_keys = (_INFO_KEYS + (V1_FLOAT_KEYS if self.batch.v1 else ())
                           + (BOUND_KEYS if self.batch.bound is not None else ()))

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32],
                                                              dict[str, Any]]:
        n = self.num_envs
        seeds = self._seeds(seed)
        opts = dict(options) if options is not None else None
        mask = np.ones(n, dtype=bool)
        if opts is not None and "reset_mask" in opts:
            mask = opts.pop("reset_mask")
            if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
                    and mask.shape == (n,) and mask.any()):
                raise ConfigError(f"options.reset_mask={_short(mask)} is invalid; allowed: a "
                                  f"numpy bool array of shape ({n},) with a True value")
            if not self._started and not mask.all():
                raise ResetNeeded("reset(options={'reset_mask': ...}) before a full reset(); "
                                  "call reset() first")
        checked = TransferAlignEnv._check_options(opts)
        slots = np.flatnonzero(mask)
        for i in slots:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._reset_slots(slots, checked)
        self._started = True
        info = self._info(slots, {k: np.zeros(len(slots)) for k in TERM_NAMES},
                          np.zeros(len(slots)), None)
        return self.core.observation(), info

    def _seeds(self, seed: object) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        ok = isinstance(seed, (list, tuple)) and len(seed) == n and all(
            s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, bool))
            for s in seed)
        if not ok:
            raise ConfigError(f"seed={_short(seed)} is invalid; allowed: None, an int (slot i "
                              f"gets seed + i) or a list of {n} ints or None")
        return [None if s is None else int(s) for s in seed]  # type: ignore[union-attr]

    def _reset_slots(self, slots: Array, options: dict[str, Any]) -> None:
        """New episodes in *slots* from their Generators, with the validated *options*."""
        self.core.reset(slots, [self._rngs[i] for i in slots], [options] * len(slots))
        self._autoreset[slots] = False

    # ------------------------------------------------------------------- step
    def step(self, actions: Any) -> tuple[NDArray[np.float32], Array, NDArray[np.bool_],
                                          NDArray[np.bool_], dict[str, Any]]:
        if not self._started:
            raise ResetNeeded("step() called before reset(); call reset() first")
        a, clipped = self._check_actions(actions)
        restart = np.flatnonzero(self._autoreset)
        # Every slot is flown (the slots to restart too: their outputs are discarded, and
        # the flight draws no random numbers); then the restarting slots are reset
        # (NEXT_STEP).
        out = self.core.step(a, clipped)
        reward, terminated, truncated = out.reward, out.terminated, out.truncated
        info = self._info(np.arange(self.num_envs), out.terms, clipped, out.reason)
        if restart.size:
            self._reset_slots(restart, {})
            reset_info = self._info(restart, {k: np.zeros(restart.size) for k in TERM_NAMES},
                                    np.zeros(restart.size), None)
            _overwrite(info, reset_info, restart)
            reward[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
        self._autoreset = terminated | truncated
        return self.core.observation(), reward, terminated, truncated, info

    def _check_actions(self, actions: Any) -> tuple[Array, Array]:
        """(N, n_act) finite numbers -> (clipped actions, max_i |a_i - clip(a_i)| per slot)."""
        n, k = self.num_envs, self._n_act
        try:
            arr = np.asarray(actions)
        except (TypeError, ValueError):
            arr = np.asarray(None)
        if arr.dtype.kind not in "fiu" or arr.size != n * k or not np.isfinite(arr).all():
            meaning = ("bank, load, speed" if self.options.action.mode == "autopilot"
                       else "aileron, elevator, rudder, throttle")
            raise ConfigError(f"actions={_short(actions)} is invalid; allowed: a finite float "
                              f"array of shape ({n}, {k}) in [-1, 1] ({meaning}; out-of-range "
                              f"values are clipped); got shape {arr.shape}")
        return clip_actions(arr.reshape(n, k))

    # ------------------------------------------------------------------- info
    def _info(self, slots: Array, terms: dict[str, Array], clipped: Array,
              reason: Any) -> dict[str, Any]:
        """The info of *slots* in gymnasium's vector convention: arrays of N rows, ``_key``
        masks True on *slots*.  *terms* and *clipped* are aligned with *slots*; *reason*
        (if given) has N rows."""
        n = self.num_envs
        mask = np.zeros(n, dtype=bool)
        mask[slots] = True
        values = {**self.core.info_values(slots), "action_clipped": clipped}
        info: dict[str, Any] = {}
        for key in self._info_keys:
            if key == "reward_terms":
                sub: dict[str, Any] = {}
                for name in TERM_NAMES:
                    sub[name] = _scatter(n, slots, terms[name])
                    sub[f"_{name}"] = mask.copy()
                info[key] = sub
            else:
                info[key] = _scatter(n, slots, values[key])
            info[f"_{key}"] = mask.copy()
        if reason is not None:
            ended = np.array([r is not None for r in reason], dtype=bool) & mask
            if ended.any():
                arr = np.full(n, None, dtype=object)
                arr[ended] = reason[ended]
                info["termination_reason"], info["_termination_reason"] = arr, ended
        return info

    # --------------------------------------------------------------- the rest
    def render(self) -> None:
        return None

    def close_extras(self, **kwargs: Any) -> None:
        self.batch = None  # type: ignore[assignment]


def _scatter(n: int, slots: Array, values: Array) -> Array:
    """An array of *n* rows with *values* at *slots* (zeros elsewhere)."""
    values = np.asarray(values, dtype=float)
    out = np.zeros((n, *values.shape[1:]))
    out[slots] = values
    return out


def _overwrite(info: dict[str, Any], other: dict[str, Any], slots: Array) -> None:
    """Replace *info*'s rows at *slots* by *other*'s (same keys; termination_reason
    dropped at *slots*)."""
    for key, value in info.items():
        if key.startswith("_"):
            continue
        if key == "termination_reason":
            value[slots] = None
            info["_termination_reason"][slots] = False
        elif isinstance(value, dict):
            _overwrite(value, other[key], slots)
        else:
            value[slots] = other[key][slots]
    if "termination_reason" in info and not info["_termination_reason"].any():
        del info["termination_reason"], info["_termination_reason"]


__all__ = ["ENV_DEFAULTS", "TransferAlignVectorEnv"]
