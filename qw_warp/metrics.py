"""Constants of the paper's evaluation, shared by the Warp evaluation (``qw_warp.evaluate``) and the
C MuJoCo sim-to-sim runner (``qw_warp.sim2sim``, which must not import Warp or JAX)."""

from __future__ import annotations

from configs.env import EnvConfig

FEET = ("left", "right")
"""Foot order of every per-foot quantity."""

IMPACT_FORCE_N = 330.0
"""Contact forces above this are impacts (paper Section 3.1: the G1 weighs about 35 kg)."""


def touchdown_min_air_substeps(config: EnvConfig) -> int:
    """``NoisePenaltyConfig.touchdown_min_air_s`` in physics substeps (at least 1): how long a foot
    must have been out of contact for a contact that begins to count as a touchdown."""
    return max(1, int(round(config.noise_penalty.touchdown_min_air_s / config.sim.timestep)))
