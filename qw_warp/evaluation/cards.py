"""The evaluation sections of a model card, from ``scripts/evaluate.py``'s report: written by
``scripts/ship_policy.py`` for a new policy and by ``scripts/upgrade_policy.py`` for a shipped one."""

from __future__ import annotations

import math
from typing import Any

from qw_warp.errors import ConfigError
from qw_warp.evaluation.stats import fmt_ci


def use_section(metadata: dict[str, Any]) -> list[str]:
    """The card's ``## Use``: what the ONNX file maps, the K to feed, the nominal command, a first check."""
    return [
        "## Use",
        "",
        "`policy.onnx` maps the observation history `[batch, "
        f"{metadata['history_length']}, obs]` (layout in `policy.json`) to 12 leg actions at "
        f"{metadata['control_rate_hz']} Hz over {metadata['pd_rate_hz']} Hz PD. "
        f"Feed it {metadata['trained_k']['feed']}; the nominal command (vx, vy, yaw rate, height, K) is "
        f"{metadata['nominal_command']}. Check it in plain MuJoCo first:",
        "",
        "```bash",
        f"python scripts/play_mujoco.py THIS_FOLDER --k {metadata['nominal_command'][4]:g} --episodes 8",
        "```",
        "",
    ]


def variant_settings(report: dict[str, Any], variant: str) -> dict[str, Any]:
    """The report's main settings of ``variant`` (every seed, every K)."""
    return {n: s for n, s in report["main"].items() if n.split(" ")[0] == variant}


def evaluation_section(report: dict[str, Any], variant: str) -> list[str]:
    rows = variant_settings(report, variant)
    if not rows:
        return []
    sound = report.get("sound", {})
    lines = [
        "## Evaluation (flat ground, 0.4 m/s, `scripts/evaluate.py`, means over episodes with 95 % CIs)",
        "",
        "| Setting | impact velocity L (m/s) | impact velocity R (m/s) | re-contacts/s per foot "
        "| actual vx (m/s) | falls | impulse sound proxy vs baseline (stiff contact, dB) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in rows.items():
        impacts = s["impacts"]
        db = sound.get(name, {}).get("stiff", {}).get("impulse", {}).get("db", math.nan)
        lines.append(
            f"| {name} | {fmt_ci(impacts['left']['impacts']['velocity'])} | "
            f"{fmt_ci(impacts['right']['impacts']['velocity'])} | "
            f"{fmt_ci(impacts['both']['recontact']['rate_per_s'], 2)} | {fmt_ci(s['tracking']['vx'])} | "
            f"{s['falls']}/{s['episodes']} | {'-' if math.isnan(db) else f'{db:+.2f}'} |"
        )
    seeds = {g: t for g, t in report.get("seeds", {}).items() if g.split(" ")[0] == variant}
    if any(len(t["runs"]) > 1 for t in seeds.values()):
        lines += [
            "",
            "Every training seed (the shipped one is chosen by a rule fixed before training: seed 0):",
            "",
        ]
        lines += [
            "| Setting | runs | impact velocity L | impact velocity R | vx |",
            "| --- | --- | --- | --- | --- |",
        ]
        for group, t in seeds.items():
            cells = [
                " / ".join(f"{v:.3f}" for v in t[key]["seeds"])
                for key in ("impact_velocity_left", "impact_velocity_right", "vx")
            ]
            lines.append(f"| {group} | {', '.join(t['runs'])} | {' | '.join(cells)} |")
    checks = {n: c for n, c in report.get("sim2sim", {}).items() if n in rows}
    if checks:
        lines += [
            "",
            "Sim-to-sim (C MuJoCo against MuJoCo Warp at the training's physics, one paired noise-free "
            "walk in each):",
            "",
        ]
        lines += ["| Setting | vs Warp L | vs Warp R | check |", "| --- | --- | --- | --- |"]
        for name, c in checks.items():
            rel = c["relative_impact_velocity"]
            verdict = "passed" if c["passed"] else "**failed**"
            lines.append(f"| {name} | {100 * rel['left']:+.1f} % | {100 * rel['right']:+.1f} % | {verdict} |")
    return [*lines, ""]


def targets_section(report: dict[str, Any], variant: str) -> list[str]:
    """The report's targets that concern ``variant`` (its own settings), with a one-line verdict, so
    that a card never presents a policy as better than it measured."""
    rows = [(t, m, ok) for t, m, ok in report.get("targets", []) if t.split(" ")[0].rstrip(":") == variant]
    if not rows:
        return []
    missed = sum(not met for _, _, met in rows)
    verdict = f"misses {missed} of the {len(rows)} targets below" if missed else "meets every target below"
    return [
        "## Targets",
        "",
        f"This policy {verdict}.",
        "",
        "| Target | Measured | Met |",
        "| --- | --- | --- |",
        *(f"| {target} | {measured} | {'yes' if met else '**no**'} |" for target, measured, met in rows),
        "",
    ]


def report_sections(report: dict[str, Any], variant: str, where: str) -> tuple[list[str], list[str]]:
    """The card's evaluation and targets sections of ``variant`` from ``report`` (read from the file
    ``where`` names), made before anything is written.

    Raises:
        ConfigError: if the report holds no evaluation of ``variant`` (a card quotes its own policy's
            figures, never none or another's), or is not a report that ``scripts/evaluate.py`` wrote.
    """
    main = report.get("main")
    if not isinstance(main, dict):
        raise ConfigError(f"{where}: main must be an object of settings, got {type(main).__name__}")
    if not variant_settings(report, variant):
        raise ConfigError(
            f"{where} holds no evaluation of variant {variant!r} (its settings: "
            f"{', '.join(main) or 'none'}); a card quotes its own policy's figures: pass the report of "
            "an evaluation of this policy"
        )
    try:
        return evaluation_section(report, variant), targets_section(report, variant)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ConfigError(
            f"{where} is not a report.json of scripts/evaluate.py: its {variant} settings lack what a card "
            f"quotes ({type(err).__name__}: {err})"
        ) from None
