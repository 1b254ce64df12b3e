"""Constants of the paper's evaluation, shared by the Warp evaluation (``qw_warp.evaluate``) and the
C MuJoCo sim-to-sim runner (``qw_warp.sim2sim``, which must not import Warp or JAX)."""

from __future__ import annotations

import math
from typing import Any

from configs.env import EnvConfig

FEET = ("left", "right")
"""Foot order of every per-foot quantity."""

IMPACT_FORCE_N = 330.0
"""Contact forces above this are impacts (paper Section 3.1: the G1 weighs about 35 kg)."""


def touchdown_min_air_substeps(config: EnvConfig) -> int:
    """``NoisePenaltyConfig.touchdown_min_air_s`` in physics substeps (at least 1): how long a foot
    must have been out of contact for a contact that begins to count as a touchdown."""
    return max(1, int(round(config.noise_penalty.touchdown_min_air_s / config.sim.timestep)))


SIM2SIM_TOLERANCE = 0.25
"""Largest relative difference of C MuJoCo's mean touchdown velocity from the Warp evaluation's, per
foot, for the sim-to-sim check to pass (issue 4: "within 25 % of the Warp evaluation, no falls")."""


def policy_variant(metadata: dict[str, Any]) -> str:
    """The variant (``quiet``, ``baseline``, ``ablation``) a policy was trained as, from its
    ``policy.json`` contents (files without a training record are ``quiet``)."""
    return metadata.get("training", {}).get("config", "quiet")


def evaluation_label(metadata: dict[str, Any], k: float) -> str:
    """The name ``scripts/evaluate.py`` gives a policy (``policy.json`` contents) walking at ``k``:
    ``"quiet K=1"`` for a policy trained on a K range, the bare variant for one trained at a fixed K."""
    variant = policy_variant(metadata)
    uniform = metadata["env_config"]["noise_penalty"]["k_mode"] == "uniform"
    return f"{variant} K={k:g}" if uniform else variant


def compare_with_evaluation(summary: dict[str, Any], evaluation: dict[str, Any]) -> dict[str, Any]:
    """Sim-to-sim verdict: ``summary`` (``Sim2SimResult.summary()``) against the same policy's entry of
    an evaluation report (``report.json["vx_0.4"][label]``).

    Returns per foot the relative difference ``mujoco / warp - 1`` of the mean touchdown velocity and
    ``passed``: no fall and every difference within ``SIM2SIM_TOLERANCE`` (NaN, a foot that never
    touched down in one of them, fails).
    """
    relative = {}
    for side in FEET:
        warp = evaluation[side]["touchdown_velocity"]["mean"]
        mujoco = summary[side]["touchdown_velocity_mean"]
        relative[side] = mujoco / warp - 1.0 if warp and not math.isnan(warp) else math.nan
    within = all(abs(d) <= SIM2SIM_TOLERANCE for d in relative.values())  # False for NaN
    return {"relative_touchdown_velocity": relative, "passed": bool(within and not summary["fell"])}
