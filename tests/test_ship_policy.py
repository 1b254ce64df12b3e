"""The model card quotes the evaluation's targets that concern its own variant."""

from __future__ import annotations

import importlib.util
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _ship_module():
    spec = importlib.util.spec_from_file_location("ship_policy_script", ROOT / "scripts" / "ship_policy.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["ship_policy_script"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


REPORT = {
    "targets": [
        ["baseline walks: tracks >= 90 % of 0.4 m/s, no falls", "0.74, 0/16 falls", False],
        ["quiet K=0 walks: tracks >= 90 % of 0.4 m/s, no falls", "0.92, 0/16 falls", True],
        ["quiet K=1 touchdown velocity <= 0.25 m/s, both feet", "0.765 / 0.553 m/s", False],
        ["touchdown velocity falls monotonically over the K sweep", "0.5 > 0.6", False],
        ["quiet K=0 quieter than the baseline (touchdown velocity)", "0.51 vs 0.60 m/s", True],
    ]
}


def test_card_lists_its_own_targets_and_counts_the_missed_ones() -> None:
    ship = _ship_module()
    quiet = "\n".join(ship._targets(REPORT, "quiet"))
    assert "misses 2 of the 4 targets below" in quiet
    assert "| quiet K=1 touchdown velocity <= 0.25 m/s, both feet | 0.765 / 0.553 m/s | **no** |" in quiet
    assert "over the K sweep" in quiet and "baseline walks" not in quiet
    baseline = "\n".join(ship._targets(REPORT, "baseline"))
    assert "misses 1 of the 1 targets below" in baseline and "quiet K=1" not in baseline
    assert ship._targets(REPORT, "ablation") == []  # no target row names it
    met = {"targets": [["baseline walks: tracks >= 90 % of 0.4 m/s, no falls", "0.95", True]]}
    assert "meets every target below" in "\n".join(ship._targets(met, "baseline"))


def test_card_quotes_the_sim2sim_runs_and_their_check() -> None:
    ship = _ship_module()
    foot = lambda td: {"touchdown_velocity_mean": td}  # noqa: E731
    walked = {
        "command": {"vx": 0.4, "k": 1.0},
        "seconds": 22.0,
        "fell": False,
        "actual_vx": 0.429,
        "left": foot(0.631),
        "right": foot(0.503),
        "vs_warp": {"relative_touchdown_velocity": {"left": -0.175, "right": -0.09}, "passed": True},
    }
    fell = walked | {"fell": True, "seconds": 3.8, "vs_warp": walked["vs_warp"] | {"passed": False}}
    unchecked = {key: value for key, value in walked.items() if key != "vs_warp"}
    lines = ship._sim2sim([walked, fell, unchecked])
    assert "| 0.4 | 1 | 22.0 | no | 0.429 | 0.631 | 0.503 | -18 % | -9 % | passed |" in lines
    assert "| 0.4 | 1 | 3.8 | **yes** | 0.429 | 0.631 | 0.503 | -18 % | -9 % | **failed** |" in lines
    assert "| 0.4 | 1 | 22.0 | no | 0.429 | 0.631 | 0.503 | - | - | - |" in lines
    assert ship._sim2sim([]) == []
