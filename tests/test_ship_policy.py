"""The model card quotes the evaluation of its own variant: every seed, the sim-to-sim check, the sound
proxy and the targets that concern it, and never a better figure than the report holds."""

from __future__ import annotations

from qw_warp.evaluation.cards import evaluation_section, targets_section


def _main(left: float, right: float) -> dict:
    def stats(mean: float) -> dict:
        return {"mean": mean, "ci95": 0.01}

    impacts = {side: {"impacts": {"velocity": stats(v)}} for side, v in (("left", left), ("right", right))}
    impacts["both"] = {"recontact": {"rate_per_s": stats(0.5)}}
    return {"impacts": impacts, "tracking": {"vx": stats(0.41)}, "falls": 0, "episodes": 16}


REPORT = {
    "main": {
        "quiet s0 K=1": _main(0.2, 0.21),
        "quiet s1 K=1": _main(0.23, 0.22),
        "baseline s0": _main(0.7, 0.6),
    },
    "sound": {"quiet s0 K=1": {"stiff": {"impulse": {"db": -6.0}}}},
    "seeds": {
        "quiet K=1": {
            "runs": ["quiet s0 K=1", "quiet s1 K=1"],
            **{
                key: {"seeds": [0.2, 0.23]} for key in ("impact_velocity_left", "impact_velocity_right", "vx")
            },
        }
    },
    "sim2sim": {
        "quiet s0 K=1": {"relative_impact_velocity": {"left": 0.012, "right": -0.004}, "passed": True},
        "baseline s0": {"relative_impact_velocity": {"left": 0.031, "right": 0.0}, "passed": False},
    },
    "targets": [
        ["baseline s0 walks: >= 90 % of 0.4 m/s, no falls", "0.74, 0/16 falls", False],
        ["quiet s0 K=1 walks: >= 90 % of 0.4 m/s, no falls", "1.02, 0/16 falls", True],
        ["quiet s0 K=1 impact velocity <= 0.25 m/s, both feet (every impact)", "0.200 / 0.210 m/s", True],
        ["quiet s0: impact velocity at K = 1 >= 30 % below K = 0", "12 % below", False],
    ],
}


def test_card_lists_its_own_targets_and_counts_the_missed_ones() -> None:
    quiet = "\n".join(targets_section(REPORT, "quiet"))
    assert "misses 1 of the 3 targets below" in quiet
    assert "| quiet s0: impact velocity at K = 1 >= 30 % below K = 0 | 12 % below | **no** |" in quiet
    assert "baseline" not in quiet
    baseline = "\n".join(targets_section(REPORT, "baseline"))
    assert "misses 1 of the 1 targets below" in baseline and "quiet" not in baseline
    assert targets_section(REPORT, "ablation") == []  # no target row names it
    met = {"targets": [["baseline walks: >= 90 % of 0.4 m/s, no falls", "0.95", True]]}
    assert "meets every target below" in "\n".join(targets_section(met, "baseline"))


def test_card_quotes_every_seed_the_sound_proxy_and_the_sim2sim_check() -> None:
    quiet = evaluation_section(REPORT, "quiet")
    assert (
        "| quiet s0 K=1 | 0.200 +- 0.010 | 0.210 +- 0.010 | 0.50 +- 0.01 | 0.410 +- 0.010 | 0/16 | -6.00 |"
        in quiet
    )
    assert any(line.startswith("| quiet s1 K=1 |") for line in quiet)
    assert (
        "| quiet K=1 | quiet s0 K=1, quiet s1 K=1 | 0.200 / 0.230 | 0.200 / 0.230 | 0.200 / 0.230 |" in quiet
    )
    assert "| quiet s0 K=1 | +1.2 % | -0.4 % | passed |" in quiet
    baseline = evaluation_section(REPORT, "baseline")
    assert "| baseline s0 | +3.1 % | +0.0 % | **failed** |" in baseline
    assert not any("quiet" in line for line in baseline)
    assert evaluation_section(REPORT, "ablation") == []


def test_upgrade_brings_a_format_1_policy_to_todays_format_and_refreshes_its_card(tmp_path) -> None:
    import json
    import pathlib
    import shutil
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]
    folder = tmp_path / "quiet"
    shutil.copytree(root / "policies" / "quiet", folder)
    today = json.loads((folder / "policy.json").read_text())
    old = {
        k: v
        for k, v in today.items()
        if k not in ("simulation", "pd", "history_at_start", "observation_noise")
    }
    for key in ("velocity_estimate", "nominal_command", "trained_k"):
        old.pop(key)
    old["format"] = "qw-warp policy 1"
    (folder / "policy.json").write_text(json.dumps(old))
    (folder / "MODEL_CARD.md").write_text(
        "# Model card: `quiet`\n\nold text\n\n## Training\n\n- kept\n\n## Evaluation\n\nold\n"
    )
    report = tmp_path / "report.json"
    report.write_text(json.dumps(REPORT))
    script = root / "scripts" / "upgrade_policy.py"
    result = subprocess.run(
        [sys.executable, str(script), str(folder), "--report", str(report)], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads((folder / "policy.json").read_text()) == today  # derived as the shipped file was
    card = (folder / "MODEL_CARD.md").read_text()
    assert "old text" not in card and "- kept" in card and "Feed it any K in the range" in card
    assert "| quiet s0 K=1 | 0.200 +- 0.010 |" in card and "## Targets" in card


def test_a_refreshed_card_keeps_every_section_the_report_has_nothing_for() -> None:
    """upgrade_policy.py replaces the evaluation and the targets with the report's; a report without
    targets for the variant leaves the card's targets as they were, and any other section stays."""
    import json
    import pathlib

    from script_runs import import_script

    from qw_warp.evaluation.cards import report_sections

    upgrade = import_script("upgrade_policy")
    root = pathlib.Path(__file__).resolve().parents[1]
    metadata = json.loads((root / "policies" / "quiet" / "policy.json").read_text())
    card = (
        "# Model card: `quiet`\n\nold text\n\n## Use\n\nold use\n\n## Training\n\n- kept\n\n"
        "## Evaluation (old)\n\nold figures\n\n## Targets\n\nold targets\n\n## Notes\n\n- a note\n"
    )
    no_targets = {key: value for key, value in REPORT.items() if key != "targets"}
    refreshed = upgrade.refreshed_card(card, metadata, report_sections(no_targets, "quiet", "--report r"))
    headings = [line for line in refreshed.splitlines() if line.startswith("## ")]
    assert headings[0] == "## Use" and headings[1:3] == [
        "## Training",
        "## Evaluation (flat ground, 0.4 m/s, `scripts/evaluate.py`, means over episodes with 95 % CIs)",
    ]
    assert headings[3:] == ["## Targets", "## Notes"]
    assert "old targets" in refreshed and "- a note" in refreshed and "- kept" in refreshed
    assert "old figures" not in refreshed and "old use" not in refreshed and "old text" not in refreshed
    with_targets = upgrade.refreshed_card(card, metadata, report_sections(REPORT, "quiet", "--report r"))
    assert (
        "old targets" not in with_targets and "This policy misses 1 of the 3 targets below." in with_targets
    )
    assert "- a note" in with_targets
