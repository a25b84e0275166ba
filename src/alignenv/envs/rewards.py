"""Reward terms of the transfer-alignment env: named terms whose sum is the reward."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from alignenv.envs.config import RewardConfig
from alignenv.sim.truth import TruthBatch


@dataclass
class RewardState:
    """What the alignment term needs between steps."""

    sigma: float
    error: float
    sigma0: float
    error0: float


def reward_terms(cfg: RewardConfig, state: RewardState, sigma: float, error: float,
                 tb: TruthBatch, h0: float, action: np.ndarray, dt: float,
                 terminated: bool, last: bool | None = None) -> dict[str, float]:
    """The step's reward terms (and advance *state*).

    ``alignment`` telescopes: summed over an episode it is the total reduction
    ``(sigma_0 - sigma_T) / sigma_0`` (mode ``"sigma"``), ``(e_0 - e_T) / e_0``
    (``"error"``) or ``ln(sigma_0 / sigma_T) / ln(sigma_0 / sigma_ref)``
    (``"log_sigma"``) or ``ln(e_0 / e_T) / ln(e_0 / sigma_ref)`` (``"log_error"``),
    times ``alignment_weight``.  Mode ``"final_error"`` does not telescope: the
    term is zero except at the episode's *last* step (terminated or truncated),
    where it is ``-(e_T / error_scale)^2`` -- the quantity whose mean over
    episodes is the evaluation's mean-square final misalignment.  Penalties are per second
    of the step spent outside the limits (mean excess over its samples).
    """
    w = cfg.alignment_weight
    if cfg.mode == "sigma":
        align = w * (state.sigma - sigma) / state.sigma0
    elif cfg.mode == "error":
        align = w * (state.error - error) / state.error0
    elif cfg.mode == "final_error":
        is_last = terminated if last is None else last
        align = -w * (error / cfg.error_scale) ** 2 if is_last else 0.0
    elif cfg.mode == "log_error":
        norm = math.log(state.error0 / cfg.sigma_ref)
        align = w * math.log(max(state.error, 1e-15) / max(error, 1e-15)) / norm
    else:
        norm = math.log(state.sigma0 / cfg.sigma_ref)
        align = w * math.log(state.sigma / max(sigma, 1e-15)) / norm
    state.sigma, state.error = sigma, error
    n = np.abs(tb.load_factor)
    lf = -cfg.load_factor_weight * _mean_excess(n, cfg.load_factor_limit) * dt
    dh = np.abs(tb.alt - h0)
    alt = -cfg.altitude_weight * _mean_excess(dh, cfg.altitude_band) / cfg.altitude_band * dt
    v = tb.airspeed
    spd = -cfg.airspeed_weight * _mean_shortfall(v, cfg.min_airspeed) \
        / max(cfg.min_airspeed, 1.0) * dt
    w_e = cfg.effort_weight
    # a @ a is finite and >= 0 (the env clips the action), so with a zero weight the term
    # is -w * 0.0 * dt: the same value, sign of zero included, without the product.
    effort = -w_e * (float(action @ action) if w_e != 0.0 else 0.0) * dt
    term = -cfg.termination_penalty if terminated else 0.0
    return {"alignment": float(align), "load_factor": lf, "altitude": alt, "airspeed": spd,
            "effort": effort, "termination": term}


# The envelope penalties are zero in almost every step.  ``np.mean(np.maximum(x - lim, 0))``
# is then the mean of +0.0 entries, +0.0: that holds whenever every x < lim (strictly: then
# x - lim < 0 exactly, so no -0.0 can appear; a NaN fails the test), which one reduction
# decides.  Otherwise (and for an empty x) the plain expression.
def _mean_excess(x: np.ndarray, lim: float) -> float:
    """``float(np.mean(np.maximum(x - lim, 0.0)))`` for a 1-D float array *x*."""
    if x.shape[0] and np.maximum.reduce(x) < lim:
        return 0.0
    return float(np.mean(np.maximum(x - lim, 0.0)))


def _mean_shortfall(x: np.ndarray, lim: float) -> float:
    """``float(np.mean(np.maximum(lim - x, 0.0)))`` for a 1-D float array *x*."""
    if x.shape[0] and lim < np.minimum.reduce(x):
        return 0.0
    return float(np.mean(np.maximum(lim - x, 0.0)))
