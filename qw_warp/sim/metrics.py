"""Constants and small rules of the evaluation, shared by the Warp evaluation
(``qw_warp.evaluation.evaluate``),
the C MuJoCo runner (``qw_warp.evaluation.sim2sim``) and the report (``qw_warp.evaluation.report``)."""

from __future__ import annotations

import math
from typing import Any

from configs.env import EnvConfig

FEET = ("left", "right")
"""Foot order of every per-foot quantity."""

IMPACT_FORCE_N = 330.0
"""Contact forces above this are impacts (paper Section 3.1: the G1 weighs about 35 kg)."""


def foot_event_substeps(config: EnvConfig) -> tuple[int, int]:
    """``NoisePenaltyConfig.touchdown_min_air_s`` and ``impact_window_s`` in physics substeps (each at
    least 1): how long a foot must have been out of contact for an onset to be a touchdown rather than
    a re-contact, and how long an impact's force window lasts."""
    pen, dt = config.noise_penalty, config.sim.timestep
    return max(1, int(round(pen.touchdown_min_air_s / dt))), max(1, int(round(pen.impact_window_s / dt)))


NO_K = "none"
"""The K of a policy that takes no K command (``unitree_rl_lab``'s), where the report keys figures by K."""

SIM2SIM_TOLERANCE = 0.02
"""Largest relative difference of C MuJoCo's mean impact velocity from the Warp evaluation's, per
foot, for the sim-to-sim check to pass."""


def policy_variant(metadata: dict[str, Any]) -> str:
    """The variant (``quiet``, ``baseline``, ``ablation``) a policy was trained as, from its
    ``policy.json`` contents (files without a training record are ``quiet``)."""
    return metadata.get("training", {}).get("config", "quiet")


def policy_seed(metadata: dict[str, Any]) -> int:
    """The training seed of a policy (``policy.json`` contents; 0 for files that do not record it)."""
    return int(metadata.get("training", {}).get("seed", 0))


def trained_ks(metadata: dict[str, Any]) -> tuple[float, ...]:
    """The K values to evaluate a policy at: the sweep 0, 0.25, ..., 1 for a policy trained on a K
    range, its one fixed K otherwise (the baseline's 0, the ablation's 1)."""
    penalty = metadata["env_config"]["noise_penalty"]
    if penalty["k_mode"] == "uniform":
        return (0.0, 0.25, 0.5, 0.75, 1.0)
    return (float(penalty["k_fixed"]),)


def relative_difference(mujoco: float, warp: float) -> float:
    """``mujoco / warp - 1``, NaN where either is missing."""
    if not warp or math.isnan(warp) or math.isnan(mujoco):
        return math.nan
    return mujoco / warp - 1.0
