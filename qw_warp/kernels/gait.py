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
def swing_progress(phase: float, stance_fraction: float) -> float:
    """``s = (phi - stance_fraction) / (1 - stance_fraction)``: 0 at lift-off, 0.5 at the apex, 1 at
    touchdown; negative in stance."""
    return (phase - stance_fraction) / (1.0 - stance_fraction)


@wp.func
def in_descent(phase: float, stance_fraction: float) -> bool:
    """Whether ``phase`` lies in the second half of the swing, from the apex to touchdown."""
    return swing_progress(phase, stance_fraction) >= 0.5


@wp.func
def swing_target_height(phase: float, stance_fraction: float, swing_height: float) -> float:
    """Target sole clearance (m) at ``phase``: 0 in stance (``phi < stance_fraction``); in swing, with
    ``s = swing_progress(phase)`` in [0, 1), a rise ``H smoothstep(2 s)`` to ``H = swing_height`` at
    mid-swing and the mirror-image descent ``H (1 - smoothstep(2 s - 1))`` (mujoco_playground's G1
    joystick profile). With ``GaitConfig.free_descent`` the reward ignores the descent half (see
    ``in_descent``), so the profile's zero velocity at touchdown is never asked for."""
    if phase < stance_fraction:
        return 0.0
    s = swing_progress(phase, stance_fraction)
    if s < 0.5:
        return swing_height * smoothstep(2.0 * s)
    return swing_height * (1.0 - smoothstep(2.0 * s - 1.0))
