"""Gymnasium environments (the only layer that imports gymnasium).

Registered ids (on ``import alignenv``; idempotent):

================================  ==========================================================
``alignenv/TransferAlign-v0``     f16, autopilot actions, quasi-static flexure, bias + droop states
``alignenv/TransferAlignFlex-v0`` dynamic wing flexure on, flexure states in the filter
``alignenv/TransferAlignStick-v0`` raw normalized stick and throttle actions
================================  ==========================================================
"""

from __future__ import annotations

from alignenv.envs.config import ActionConfig, EnvOptions, EpisodeConfig, RewardConfig
from alignenv.envs.transfer_align import TransferAlignEnv

ENV_IDS: dict[str, dict[str, object]] = {
    "alignenv/TransferAlign-v0": {},
    "alignenv/TransferAlignFlex-v0": {"flexure": "flexible"},
    "alignenv/TransferAlignStick-v0": {"action_mode": "stick"},
}


def register_envs() -> None:
    """Register the alignenv ids with gymnasium (safe to call more than once)."""
    import gymnasium as gym

    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point="alignenv.envs.transfer_align:TransferAlignEnv",
                     kwargs=dict(kwargs), max_episode_steps=None)


__all__ = ["ENV_IDS", "ActionConfig", "EnvOptions", "EpisodeConfig", "RewardConfig",
           "TransferAlignEnv", "register_envs"]
