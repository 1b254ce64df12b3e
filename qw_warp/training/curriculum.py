"""The K curriculum: when the range of the quietness command K may widen (not in the paper).

See ``configs.env.NoisePenaltyConfig.k_curriculum`` for why. The rule is legged_gym's command
curriculum applied to K: after each PPO iteration the level rises by one step if the worlds whose K
lies in the upper half of the range now sampled still track the vx command well and few episodes
ended in a fall; otherwise it holds. It never falls back, so a run cannot oscillate.

Beside it, the schedule of Eq. 12's scale (``noise_penalty_fraction``), a function of the iteration alone
(``configs.env.NoisePenaltyConfig.scale_ramp_iterations``).
"""

from __future__ import annotations

import math

from configs.env import NoisePenaltyConfig


def conditional_mean(indicator: float, product: float) -> float:
    """The mean of a quantity over the world-steps where an indicator is 1, from the rollout means of the
    indicator and of the quantity times the indicator (NaN when no world-step had the indicator set).

    The upper-K worlds' tracking score (the curriculum's gate) is ``conditional_mean(upper_k,
    tracking_vx_upper_k)``; a K bin's tracking and fall rate come the same way
    (``qw_warp.training.train.summarize``).
    """
    return product / indicator if indicator > 0.0 else math.nan


def next_k_level(
    level: float,
    tracking: float,
    falls: float,
    episodes: float,
    config: NoisePenaltyConfig,
) -> float:
    """The level for the next iteration.

    Args:
        level: the current level in [0, 1].
        tracking: the upper-K worlds' vx-tracking score this iteration (NaN: no such world).
        falls: episodes that ended in a fall this iteration.
        episodes: episodes that ended this iteration (falls and timeouts).
        config: the gate's thresholds and step.
    """
    if not config.k_curriculum or level >= 1.0 or not math.isfinite(tracking):
        return level
    fall_rate = falls / episodes if episodes > 0 else 0.0
    if tracking >= config.k_curriculum_tracking and fall_rate <= config.k_curriculum_fall_rate:
        return min(1.0, level + config.k_curriculum_step)
    return level


def noise_penalty_fraction(iteration: int, config: NoisePenaltyConfig) -> float:
    """The share of Eq. 12's scale paid in PPO iteration ``iteration`` (counted from 1) under
    ``config.scale_ramp_iterations`` (see there): ``min(1, iteration / N)``, or 1 without a ramp."""
    ramp = config.scale_ramp_iterations
    return 1.0 if ramp == 0 else min(1.0, iteration / ramp)
