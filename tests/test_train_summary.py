"""The per-iteration log line (``qw_warp.train.summarize``) against hand-computed episode figures."""

from __future__ import annotations

import numpy as np
import pytest

from qw_warp.env import INFO_FIELDS
from qw_warp.kernels.rewards import REWARD_TERMS
from qw_warp.train import summarize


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
