"""The per-iteration log line (``qw_warp.training.train.summarize``) against hand-computed episode figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qw_warp.kernels.rewards import REWARD_TERMS
from qw_warp.sim.env import INFO_FIELDS
from qw_warp.training.train import k_bins_text, summarize


def test_episode_figures_are_per_episode_and_in_seconds() -> None:
    # 1000 world steps of which two ended episodes, 400 and 600 control steps long, returning 3 and 5.
    samples, control_dt = 1000, 0.02
    info = np.zeros(len(INFO_FIELDS))
    column = {name: i for i, name in enumerate(INFO_FIELDS)}
    info[column["episode_length"]] = (400 + 600) / samples  # mean over the samples of steps * done
    info[column["episode_return"]] = (3.0 + 5.0) / samples
    info[column["touchdown_count_left"]] = 0.04  # touchdowns per world step
    info[column["recontact_count_left"]] = 0.01
    metrics = {
        "info": info,
        "info_max": info,
        "episodes": 2.0,
        "falls": 1.0,
        "timeouts": 1.0,
        "reward": 0.1,
        "reward_terms": np.zeros(len(REWARD_TERMS)),
    }
    out = summarize(metrics, samples, control_dt)
    assert out["episode/length_s"] == pytest.approx((400 + 600) / 2 * control_dt)  # 10 s
    assert out["episode/return"] == pytest.approx(4.0)
    assert out["feet/touchdowns_per_s_left"] == pytest.approx(2.0)
    assert out["feet/recontacts_per_s_left"] == pytest.approx(0.5)


def test_k_bin_figures_are_conditional_on_the_bin() -> None:
    # 1000 world steps: 400 in the lowest K bin tracking at 0.8 with 4 episodes ended, 1 by a fall; 100 in
    # the highest tracking at 0.5 with 2 ended, both falls; none in the two middle bins.
    samples = 1000
    info = np.zeros(len(INFO_FIELDS))
    column = {name: i for i, name in enumerate(INFO_FIELDS)}
    for b, steps, tracking, ended, fell in ((0, 400, 0.8, 4, 1), (3, 100, 0.5, 2, 2)):
        info[column[f"k_bin_{b}"]] = steps / samples
        info[column[f"tracking_vx_k_bin_{b}"]] = steps * tracking / samples
        info[column[f"ended_k_bin_{b}"]] = ended / samples
        info[column[f"fell_k_bin_{b}"]] = fell / samples
    metrics = {
        "info": info,
        "info_max": info,
        "episodes": 6.0,
        "falls": 3.0,
        "timeouts": 3.0,
        "reward": 0.0,
        "reward_terms": np.zeros(len(REWARD_TERMS)),
    }
    out = summarize(metrics, samples, 0.02)
    assert out["command/tracking_vx_k_bin_0"] == pytest.approx(0.8)
    assert out["command/tracking_vx_k_bin_3"] == pytest.approx(0.5)
    assert out["episode/falls_k_bin_0"] == pytest.approx(1.0)
    assert out["episode/fall_rate_k_bin_0"] == pytest.approx(0.25)
    assert out["episode/fall_rate_k_bin_3"] == pytest.approx(1.0)
    assert math.isnan(out["command/tracking_vx_k_bin_1"]) and math.isnan(out["episode/fall_rate_k_bin_2"])
    assert k_bins_text(out) == (
        "K bin: tracking/fall rate 0.00-0.25: 0.80/0.25 0.25-0.50: -/- 0.50-0.75: -/- 0.75-1.00: 0.50/1.00"
    )
