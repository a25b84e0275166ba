"""Reward terms of the transfer-alignment env: named terms whose sum is the reward.

One implementation, batched over N episodes (:func:`reward_terms_batch`, the vector env);
:func:`reward_terms` is its N = 1 case (the single env).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignenv.envs.config import RewardConfig

Array = NDArray[np.float64]

#: The names of the terms, in the order of the info dict.
TERM_NAMES = ("alignment", "load_factor", "altitude", "airspeed", "effort", "termination")


@dataclass
class RewardState:
    """What the alignment term needs between steps: floats (single env) or (N,) arrays
    (vector env): the previous step's 1-sigma and error and their values at reset."""

    sigma: Any
    error: Any
    sigma0: Any
    error0: Any


def reward_terms_batch(cfg: RewardConfig, state: RewardState, sigma: Array, error: Array,
                       load_factor: Array, alt: Array, airspeed: Array, h0: Array,
                       action: Array, dt: float, terminated: Array,
                       last: Array, bound: Array | None = None) -> dict[str, Array]:
    """The step's reward terms of N episodes, each an (N,) array (and advance *state*).

    *sigma*, *error*, *h0*, *terminated*, *last* are (N,); *load_factor*, *alt*,
    *airspeed* are the step's truth samples (N, K); *action* is (N, n_act), clipped.

    ``alignment`` telescopes: summed over an episode it is the total reduction
    ``(sigma_0 - sigma_T) / sigma_0`` (mode ``"sigma"``), ``(e_0 - e_T) / e_0``
    (``"error"``) or ``ln(sigma_0 / sigma_T) / ln(sigma_0 / sigma_ref)``
    (``"log_sigma"``) or ``ln(e_0 / e_T) / ln(e_0 / sigma_ref)`` (``"log_error"``),
    times ``alignment_weight``.  Mode ``"final_error"`` does not telescope: the
    term is zero except at the episode's *last* step (terminated or truncated),
    where it is ``-(e_T / error_scale)^2`` -- the quantity whose mean over
    episodes is the evaluation's mean-square final misalignment.  Mode ``"final_bound"``
    is the same with the information bound *bound* (N,) of the flight in place of the
    true error: ``-(b_T / error_scale)^2`` (what the flight allows, without the error
    realisation's noise; studies/v1_reward.py).  Penalties are per second
    of the step spent outside the limits (mean excess over its samples).
    """
    w = cfg.alignment_weight
    if cfg.mode == "sigma":
        align = w * (state.sigma - sigma) / state.sigma0
    elif cfg.mode == "error":
        align = w * (state.error - error) / state.error0
    elif cfg.mode == "final_error":
        align = np.where(last, -w * (error / cfg.error_scale) ** 2, 0.0)
    elif cfg.mode == "final_bound":
        if bound is None:
            raise ValueError("reward mode 'final_bound' needs the information bound "
                             "(information_bound=True)")
        align = np.where(last, -w * (bound / cfg.error_scale) ** 2, 0.0)
    elif cfg.mode == "log_error":
        norm = np.log(state.error0 / cfg.sigma_ref)
        align = w * np.log(np.maximum(state.error, 1e-15) / np.maximum(error, 1e-15)) / norm
    else:
        norm = np.log(state.sigma0 / cfg.sigma_ref)
        align = w * np.log(state.sigma / np.maximum(sigma, 1e-15)) / norm
    state.sigma, state.error = sigma, error
    lf = -cfg.load_factor_weight * _mean_excess(np.abs(load_factor), cfg.load_factor_limit) * dt
    alt_term = -cfg.altitude_weight * _mean_excess(np.abs(alt - h0[:, None]), cfg.altitude_band) \
        / cfg.altitude_band * dt
    spd = -cfg.airspeed_weight * _mean_shortfall(airspeed, cfg.min_airspeed) \
        / max(cfg.min_airspeed, 1.0) * dt
    effort = -cfg.effort_weight * np.einsum("ni,ni->n", action, action) * dt
    term = np.where(terminated, -cfg.termination_penalty, 0.0)
    n = len(sigma)
    return {"alignment": np.broadcast_to(np.asarray(align, dtype=float), (n,)),
            "load_factor": lf, "altitude": alt_term, "airspeed": spd, "effort": effort,
            "termination": term}


def reward_terms(cfg: RewardConfig, state: RewardState, sigma: float, error: float,
                 tb: Any, h0: float, action: np.ndarray, dt: float,
                 terminated: bool, last: bool | None = None) -> dict[str, float]:
    """The step's reward terms of one episode (and advance *state*, of floats):
    :func:`reward_terms_batch` with N = 1 on the step's truth *tb* (a ``TruthBatch``).
    *last* defaults to *terminated*."""
    st = RewardState(*(np.array([v], dtype=float) for v in
                       (state.sigma, state.error, state.sigma0, state.error0)))
    terms = reward_terms_batch(
        cfg, st, np.array([sigma], dtype=float), np.array([error], dtype=float),
        tb.load_factor[None], tb.alt[None], tb.airspeed[None], np.array([h0], dtype=float),
        np.asarray(action, dtype=float).reshape(1, -1), dt, np.array([terminated]),
        np.array([terminated if last is None else last]))
    state.sigma, state.error = sigma, error
    return {k: float(v[0]) for k, v in terms.items()}


def _mean_excess(x: Array, lim: float) -> Array:
    """Mean over the last axis of ``max(x - lim, 0)``."""
    return np.mean(np.maximum(x - lim, 0.0), axis=-1)


def _mean_shortfall(x: Array, lim: float) -> Array:
    """Mean over the last axis of ``max(lim - x, 0)``."""
    return np.mean(np.maximum(lim - x, 0.0), axis=-1)
