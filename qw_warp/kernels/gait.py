"""The optional gait clock (``configs.env.GaitConfig``): each leg's phase from the episode's time, and
the sole height the clock asks of a leg at that phase."""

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


@wp.func
def smoothstep(x: float) -> float:
    """``3 x^2 - 2 x^3`` on [0, 1]: 0 -> 1 with zero slope at both ends."""
    return x * x * (3.0 - 2.0 * x)


@wp.func
def swing_target_height(phase: float, stance_fraction: float, swing_height: float) -> float:
    """Target sole clearance (m) at ``phase``: 0 in stance (``phi < stance_fraction``); in swing, with
    ``s = (phi - stance_fraction) / (1 - stance_fraction)`` in [0, 1), a rise ``H smoothstep(2 s)`` to
    ``H = swing_height`` at mid-swing and the mirror-image descent ``H (1 - smoothstep(2 s - 1))``.
    Its vertical velocity is zero at lift-off, at the apex and at touchdown (the soft landing the noise
    penalty asks for); mujoco_playground's G1 joystick uses the same cubic Bezier profile."""
    if phase < stance_fraction:
        return 0.0
    s = (phase - stance_fraction) / (1.0 - stance_fraction)
    if s < 0.5:
        return swing_height * smoothstep(2.0 * s)
    return swing_height * (1.0 - smoothstep(2.0 * s - 1.0))
