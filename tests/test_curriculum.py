"""The K curriculum's gate (``qw_warp.training.curriculum``) on hand-made iteration statistics."""

from __future__ import annotations

import dataclasses
import math

import pytest

from configs.env import NoisePenaltyConfig
from qw_warp.training.curriculum import conditional_mean, next_k_level, noise_penalty_fraction

CONFIG = NoisePenaltyConfig(
    k_curriculum=True, k_curriculum_step=0.1, k_curriculum_tracking=0.75, k_curriculum_fall_rate=0.1
)


@pytest.mark.parametrize(
    ("level", "tracking", "falls", "episodes", "expected"),
    [
        (0.0, 0.80, 1.0, 100.0, 0.1),  # tracking well, 1 % falls: up one step
        (0.5, 0.74, 0.0, 100.0, 0.5),  # tracking too poor: hold
        (0.5, 0.90, 11.0, 100.0, 0.5),  # 11 % falls: hold
        (0.5, 0.90, 10.0, 100.0, 0.6),  # exactly at the fall limit: up
        (0.5, 0.90, 0.0, 0.0, 0.6),  # no episode ended: no falls
        (0.5, math.nan, 0.0, 100.0, 0.5),  # no world in the upper half: hold
        (0.95, 0.90, 0.0, 100.0, 1.0),  # capped at the full range
        (1.0, 0.90, 0.0, 100.0, 1.0),
    ],
)
def test_gate(level: float, tracking: float, falls: float, episodes: float, expected: float) -> None:
    assert next_k_level(level, tracking, falls, episodes, CONFIG) == pytest.approx(expected)


def test_disabled_curriculum_never_moves() -> None:
    off = dataclasses.replace(CONFIG, k_curriculum=False)
    assert next_k_level(0.3, 1.0, 0.0, 100.0, off) == 0.3


def test_conditional_mean_of_the_upper_k_worlds() -> None:
    # Four world-steps: two in the upper half tracking at 0.9 and 0.5; means over all four.
    upper = [1.0, 1.0, 0.0, 0.0]
    tracking = [0.9, 0.5, 0.2, 0.2]
    products = [u * t for u, t in zip(upper, tracking, strict=True)]
    assert conditional_mean(sum(upper) / 4, sum(products) / 4) == pytest.approx(0.7)
    assert math.isnan(conditional_mean(0.0, 0.0))


def test_noise_penalty_ramp_rises_linearly_then_holds() -> None:
    ramp = dataclasses.replace(CONFIG, scale_ramp_iterations=4)
    shares = [noise_penalty_fraction(i, ramp) for i in (1, 2, 4, 5, 100)]
    assert shares == pytest.approx([0.25, 0.5, 1.0, 1.0, 1.0])
    assert noise_penalty_fraction(1, dataclasses.replace(CONFIG, scale_ramp_iterations=0)) == 1.0
