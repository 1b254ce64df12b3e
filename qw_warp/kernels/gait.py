"""The optional gait clock (``configs.env.GaitConfig``): each leg's phase from the episode's time."""

from __future__ import annotations

import warp as wp

LEG_PHASE_OFFSET = wp.constant(0.5)
"""Phase of the right leg relative to the left (legs in antiphase)."""


@wp.func
def leg_phase(episode_step: int, control_dt: float, period: float, foot: int) -> float:
    """``phi = (t / period + offset) mod 1`` for ``foot`` 0 (left, offset 0) or 1 (right, offset 0.5),
    with ``t = episode_step * control_dt`` (s) the time since the episode started."""
    phase = float(episode_step) * control_dt / period + float(foot) * LEG_PHASE_OFFSET
    return phase - wp.floor(phase)
