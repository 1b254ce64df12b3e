"""Constants of the paper's evaluation, shared by the Warp evaluation (``qw_warp.evaluate``) and the
C MuJoCo sim-to-sim runner (``qw_warp.sim2sim``, which must not import Warp or JAX)."""

from __future__ import annotations

FEET = ("left", "right")
"""Foot order of every per-foot quantity."""

IMPACT_FORCE_N = 330.0
"""Contact forces above this are impacts (paper Section 3.1: the G1 weighs about 35 kg)."""
