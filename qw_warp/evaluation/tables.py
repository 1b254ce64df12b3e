"""The evaluation report in Markdown (``report.md``), one function per table.

Each function takes the results of ``qw_warp.evaluation.report.run_report`` and returns the report's
lines of its section (none when the results lack what it shows); :func:`markdown_report` joins them in
the order of :data:`SECTIONS`. The paper's figures for each table are in its note.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from qw_warp.evaluation.stats import fmt, fmt_ci
from qw_warp.policy.unitree import SOURCE
from qw_warp.sim.metrics import FEET, NO_K, SIM2SIM_TOLERANCE

NOT_APPLICABLE = "not applicable"
"""A cell for a setting the policy cannot walk (it lacks the command), with the reason beside it."""


def markdown_table(title: str, header: list[str], rows: list[list[str]], note: str = "") -> list[str]:
    """Report lines of one section: a blank line, ``## title``, an optional paragraph, the table."""
    lines = ["", f"## {title}", ""]
    if note:
        lines += [note, ""]
    lines += ["| " + " | ".join(header) + " |", "| --- |" + " --- |" * (len(header) - 1)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def _db(level: dict[str, float] | None) -> str:
    if not level or math.isnan(level["db"]):
        return "-"
    return f"{level['db']:+.2f} [{level['low']:+.2f}, {level['high']:+.2f}]"


def introduction(results: dict[str, Any]) -> list[str]:
    """The report's title and what its figures are."""
    p = results["protocol"]
    return [
        "# Evaluation report",
        "",
        f"Flat ground at the nominal base height, {p['episodes']} independent episodes per main setting "
        f"({p['warmup_s']:g} s warm-up, then {p['duration_s']:g} s measured), each with its own initial "
        "joint noise, observation noise as in training and its own random numbers"
        + (", sole friction and added mass randomised" if p["randomize"] else ", no domain randomisation")
        + f", on {p['device']}. Figures are means over episodes with their 95 % confidence intervals "
        "(Student's t across episodes); event figures are averaged within each episode first. An impact is "
        "every contact onset of a foot: a touchdown after a swing, or a re-contact within stance (the sole "
        "slapping back after a gap shorter than 10 ms). Foot quantities at the physics rate, from the four "
        "sole corners.",
    ]


def foreign_policies(results: dict[str, Any]) -> list[str]:
    """The evaluated ``unitree_rl_lab`` policies (which walk in C MuJoCo only), by label."""
    return [label for label, e in results["policies"].items() if e["variant"] == SOURCE]


def _trained_k(ks: list[float]) -> str:
    if not ks:
        return "no K command"
    return ", ".join(f"{k:g}" for k in ks) if len(ks) < 3 else "U[0, 1]"


def policies_table(results: dict[str, Any]) -> list[str]:
    """Every evaluated policy: its variant, seed, trained K and training budget."""
    foreign = foreign_policies(results)
    note = ""
    if foreign:
        note = (
            f"{', '.join(foreign)}: a {SOURCE} policy (Isaac Lab), trained by its authors in Isaac Sim on "
            "their own model of the G1, so its figures here include that model's mismatch with this one; "
            "it walks this G1 model with its own PD gains in C MuJoCo at the training's physics (5 ms "
            "step), measured by the same foot kernels and event rules as the other policies."
        )
    return markdown_table(
        "Policies",
        ["Policy", "variant", "seed", "trained K", "PPO iterations", "env steps"],
        [
            [
                n,
                e["variant"],
                "-" if e["seed"] is None else str(e["seed"]),
                _trained_k(e["trained_k"]),
                "-" if e["iteration"] is None else str(e["iteration"]),
                f"{e['env_steps']:,}" if e["env_steps"] else "-",
            ]
            for n, e in results["policies"].items()
        ],
        note=note,
    )


def impacts_table(results: dict[str, Any]) -> list[str]:
    """The headline: every impact at 0.4 m/s, touchdowns and re-contacts, beside the paper's Table 2
    touchdown velocities."""
    main = results["main"]
    return markdown_table(
        "Impacts at 0.4 m/s: every event (the headline), m/s",
        [
            "Setting",
            "impact velocity L",
            "impact velocity R",
            "impacts/s per foot",
            "touchdown velocity",
            "re-contacts/s per foot",
            "re-contact velocity",
            "falls",
        ],
        [
            [
                name,
                *(fmt_ci(s["impacts"][side]["impacts"]["velocity"]) for side in FEET),
                fmt_ci(s["impacts"]["both"]["impacts"]["rate_per_s"], 2),
                fmt_ci(s["impacts"]["both"]["touchdown"]["velocity"]),
                fmt_ci(s["impacts"]["both"]["recontact"]["rate_per_s"], 2),
                fmt_ci(s["impacts"]["both"]["recontact"]["velocity"]),
                f"{s['falls']}/{s['episodes']}",
            ]
            for name, s in main.items()
        ],
        note="Paper (Table 2, touchdown velocity L / R): baseline 0.751 / 0.504, ablation 0.908 / 0.581, "
        "K = 0 0.396 / 0.251, K = 1 0.406 / 0.229."
        + "".join(
            f" {name} walked in C MuJoCo at the training's physics, by the same definitions."
            for name in foreign_policies(results)
        ),
    )


def v_max_table(results: dict[str, Any]) -> list[str]:
    """Table 2: the mean largest downward corner velocity."""
    main = results["main"]
    return markdown_table(
        "Table 2: mean largest downward corner velocity v_max (m/s)",
        ["Setting", "v_max L", "v_max R"],
        [[name, *(fmt_ci(s[side]["v_max_mean"]) for side in FEET)] for name, s in main.items()],
        note="Paper: baseline 0.292 / 0.248, ablation 0.407 / 0.240, K = 0 0.208 / 0.102, "
        "K = 1 0.202 / 0.092.",
    )


def forces_table(results: dict[str, Any]) -> list[str]:
    """Table 3 and the impact forces at the training's physics."""
    main = results["main"]
    return markdown_table(
        "Impact forces at the training's physics (5 ms step, 20 ms contact time constant)",
        [
            "Setting",
            "peak force per impact (N)",
            "impulse per impact (N s)",
            "Table 3: per-step forces > 330 N, mean L / R",
            "peak L / R",
        ],
        [
            [
                name,
                fmt_ci(s["impacts"]["both"]["impacts"]["peak_force"], 0),
                fmt_ci(s["impacts"]["both"]["impacts"]["impulse"], 2),
                " / ".join(fmt(s[side]["impact_force"]["mean"], 0) for side in FEET),
                " / ".join(fmt(s[side]["impact_force"]["max"], 0) for side in FEET),
            ]
            for name, s in main.items()
        ],
        note="Paper (Table 3, average / peak of forces above 330 N, L and R): baseline 486 / 511, "
        "1402 / 2161; ablation 425 / 688, 1998 / 2779; K = 0 425 / 407, 827 / 802; K = 1 401 / 397, "
        "615 / 612. MuJoCo's default soft contact spreads a landing's force over its 20 ms time constant, "
        "so these forces look like weight acceptance; the stiff-contact reference below shows the impacts.",
    )


def stiff_contact_table(results: dict[str, Any]) -> list[str]:
    """The stiff-contact reference in C MuJoCo with its sound proxies."""
    lines: list[str] = []
    if "stiff" in results:
        sound = results.get("sound", {})
        lines += markdown_table(
            "Stiff-contact reference (C MuJoCo, 1 ms step, PD at 1 kHz, 3 ms contact time constant)",
            [
                "Setting",
                "impact velocity",
                "peak force per impact (N)",
                "impulse per impact (N s)",
                "velocity proxy (dB)",
                "impulse proxy (dB)",
                "falls",
            ],
            [
                [
                    name,
                    fmt_ci(s["impacts"]["both"]["impacts"]["velocity"]),
                    fmt_ci(s["impacts"]["both"]["impacts"]["peak_force"], 0),
                    fmt_ci(s["impacts"]["both"]["impacts"]["impulse"], 2),
                    _db(sound.get(name, {}).get("stiff", {}).get("velocity")),
                    _db(sound.get(name, {}).get("stiff", {}).get("impulse")),
                    f"{s['falls']}/{s['episodes']}",
                ]
                for name, s in results["stiff"].items()
            ],
            note="Sound proxies, each relative to the baseline of the same seed, from the acoustic energy "
            "per second of all impacts: velocity proxy 10 log10(sum v^2), assuming amplitude proportional "
            "to the square root of the landing foot's kinetic energy; impulse proxy 10 log10(sum J^2) with "
            "J the 20 ms impulse, assuming amplitude proportional to the impulse. Bracketed: 95 % bootstrap "
            "intervals over episodes. Neither is a microphone; the paper measured -4.88 dB (average) on "
            "the robot.",
        )
    return lines


def headline_sound_table(results: dict[str, Any]) -> list[str]:
    """The more conservative sound proxy against the baseline."""
    lines: list[str] = []
    headlines = {
        n: e["headline"]
        for n, e in results.get("sound", {}).items()
        if "headline" in e and n != e["reference"]
    }
    if headlines:
        lines += markdown_table(
            "Headline sound estimate against the baseline (the more conservative proxy)",
            ["Setting", "relative level (dB) [95 % interval]", "proxy"],
            [[n, _db(h), h["proxy"]] for n, h in headlines.items()],
            note="Of the two proxies on the stiff-contact reference (above), the one that claims the smaller "
            "reduction. Not a microphone measurement; the paper measured -4.88 dB (average) on the robot.",
        )
    return lines


def sim2sim_table(results: dict[str, Any]) -> list[str]:
    """C MuJoCo against MuJoCo Warp on paired walks."""
    lines: list[str] = []
    if results.get("sim2sim"):
        lines += markdown_table(
            "Sim-to-sim: C MuJoCo at the training's physics against MuJoCo Warp (paired)",
            [
                "Setting",
                "impact velocity L / R: Warp",
                "C MuJoCo",
                "vs Warp L / R",
                "touchdowns vs Warp",
                "check",
            ],
            [
                [
                    name,
                    " / ".join(fmt(c["warp"][side]["impacts"]["velocity_pooled"]) for side in FEET),
                    " / ".join(fmt(c["mujoco"][side]["impacts"]["velocity_pooled"]) for side in FEET),
                    " / ".join(f"{100 * c['relative_impact_velocity'][side]:+.1f} %" for side in FEET),
                    " / ".join(f"{100 * c['relative_touchdown_velocity'][side]:+.1f} %" for side in FEET),
                    "passed" if c["passed"] else "**failed**",
                ]
                for name, c in results["sim2sim"].items()
            ],
            note="One trajectory in each simulator from the standing pose itself, with noise-free "
            "observations, so that only the simulator differs. Passed: every foot's mean impact velocity "
            f"within {100 * SIM2SIM_TOLERANCE:.0f} % and no more falls in C MuJoCo."
            + "".join(
                f" {name} walks in C MuJoCo only (its figures above are C MuJoCo's): no paired check."
                for name in foreign_policies(results)
            ),
        )
    return lines


def k_sweep_tables(results: dict[str, Any]) -> list[str]:
    """What quietness costs over K, per policy with a K sweep."""
    lines: list[str] = []
    if results.get("k_sweep"):
        for label, sweep in results["k_sweep"].items():
            lines += markdown_table(
                f"K sweep ({label}, 0.4 m/s): what quietness costs",
                ["K", "impact velocity", "touchdown velocity", "actual vx (m/s)", "leg work per metre (J/m)"],
                [
                    [
                        k,
                        fmt_ci(s["impact_velocity"]),
                        fmt_ci(s["touchdown_velocity"]),
                        fmt_ci(s["vx"]),
                        fmt_ci(s["work_per_m"], 1),
                    ]
                    for k, s in sweep.items()
                ],
            )
    return lines


def heatmap_tables(results: dict[str, Any]) -> list[str]:
    """Table 6 and the heat map: impact velocity over commanded speed and K."""
    lines: list[str] = []
    if "heatmap" in results:
        for label, heat in results["heatmap"].items():
            ks = sorted(
                {k for row in heat.values() for k in row}, key=lambda k: -1.0 if k == NO_K else float(k)
            )
            lines += markdown_table(
                f"Impact velocity over commanded speed and K ({label}, m/s; Table 6 and the heat map)",
                ["vx (m/s)", *("no K command" if k == NO_K else f"K = {k}" for k in ks)],
                [[vx, *(fmt(row.get(k, math.nan)) for k in ks)] for vx, row in heat.items()],
            )
    return lines


def height_table(results: dict[str, Any]) -> list[str]:
    """Base-height tracking (not applicable to a policy without a base-height command)."""
    lines: list[str] = []
    measured = {label: h for label, h in results.get("height", {}).items() if "not_applicable" not in h}
    if "height" in results:
        commanded = [h for h in next(iter(measured.values()), {}) if h != "rmse_over_range"]
        lines += markdown_table(
            "Base-height tracking at 0.4 m/s (pelvis height, m)",
            ["Policy", *(f"cmd {h}" for h in commanded), "RMSE over the range"],
            [
                [
                    label,
                    *(fmt_ci(heights[h]["height"]) if label in measured else "-" for h in commanded),
                    fmt(heights["rmse_over_range"])
                    if label in measured
                    else f"{NOT_APPLICABLE} ({heights['not_applicable']})",
                ]
                for label, heights in results["height"].items()
            ],
        )
    return lines


def velocity_table(results: dict[str, Any]) -> list[str]:
    """Lateral and yaw-rate tracking."""
    lines: list[str] = []
    if "velocity" in results:
        names = list(next(iter(results["velocity"].values())))
        lines += markdown_table(
            "Lateral and yaw-rate tracking (actual / commanded, vx = 0)",
            ["Policy", *names],
            [
                [
                    label,
                    *(
                        fmt_ci(v[n]["ratio"], 2)
                        if "ratio" in v[n]
                        else f"{NOT_APPLICABLE} ({v[n]['not_applicable']})"
                        for n in names
                    ),
                ]
                for label, v in results["velocity"].items()
            ],
        )
    return lines


def pushes_table(results: dict[str, Any]) -> list[str]:
    """Falls under lateral pushes."""
    lines: list[str] = []
    if "pushes" in results:
        lines += markdown_table(
            "Pushes: 100 N at the pelvis for 0.5 s, 4 s into a walk at 0.4 m/s (falls / trials)",
            ["Policy", "pushes"],
            [
                [label, ", ".join(f"{k}: {t['falls']}/{t['trials']}" for k, t in trials.items())]
                for label, trials in results["pushes"].items()
            ],
        )
    return lines


def _peak(summary: dict[str, Any], joint: str, key: str) -> float:
    """A joint's peak of ``key`` in a setting; NaN where nothing was measured (a policy that fell
    before the warm-up ended)."""
    return summary["joints"].get(joint, {}).get(key, math.nan)


def ankle_table(results: dict[str, Any]) -> list[str]:
    """Table 4: peak ankle-pitch velocity and torque."""
    main = results["main"]
    ankle = {
        "velocity_pos": "velocity +",
        "velocity_neg": "velocity -",
        "torque_pos": "torque +",
        "torque_neg": "torque -",
    }
    return markdown_table(
        "Table 4: peak ankle-pitch velocity (rad/s) and torque (N m)",
        ["Setting", "foot", *ankle.values()],
        [
            [name, side, *(fmt(_peak(s, f"{side}_ankle_pitch_joint", key), 2) for key in ankle)]
            for name, s in main.items()
            for side in FEET
        ],
    )


def torque_table(results: dict[str, Any]) -> list[str]:
    """Table 5: peak torque per leg joint."""
    main = results["main"]
    return markdown_table(
        "Table 5: peak |torque| per leg joint (N m)",
        ["Joint", *main],
        [
            [joint, *(fmt(_peak(s, joint, "torque_abs"), 1) for s in main.values())]
            for joint in dict.fromkeys(joint for s in main.values() for joint in s["joints"])
        ],
    )


def seeds_table(results: dict[str, Any]) -> list[str]:
    """Several training seeds of one variant side by side."""
    lines: list[str] = []
    if len({g.split(" K=")[0] for g in results["seeds"]}) and any(
        len(t["runs"]) > 1 for t in results["seeds"].values()
    ):
        lines += markdown_table(
            "Seeds side by side (mean and 95 % interval across seeds)",
            [
                "Variant",
                "runs",
                "impact velocity L",
                "impact velocity R",
                "touchdown velocity",
                "vx",
                "falls",
            ],
            [
                [
                    g,
                    ", ".join(t["runs"]),
                    *(
                        f"{' / '.join(fmt(v) for v in t[key]['seeds'])} ({fmt_ci(t[key])})"
                        for key in (
                            "impact_velocity_left",
                            "impact_velocity_right",
                            "touchdown_velocity",
                            "vx",
                        )
                    ),
                    ", ".join(map(str, t["falls"])),
                ]
                for g, t in results["seeds"].items()
            ],
        )
    return lines


def targets_table(results: dict[str, Any]) -> list[str]:
    """Every target, met or missed."""
    return markdown_table(
        "Targets",
        ["Target", "Measured", "Met"],
        [[t, m, "yes" if ok else "**no**"] for t, m, ok in results["targets"]],
    )


def figures_list(results: dict[str, Any]) -> list[str]:
    """The figures written beside the report."""
    return [
        "",
        "Figures (PNG): fig4_left_foot_velocity, fig5_tracking, fig6_right_foot_force, k_sweep, heatmap, "
        "recontact.",
        "",
    ]


SECTIONS: tuple[Callable[[dict[str, Any]], list[str]], ...] = (
    introduction,
    policies_table,
    impacts_table,
    v_max_table,
    forces_table,
    stiff_contact_table,
    headline_sound_table,
    sim2sim_table,
    k_sweep_tables,
    heatmap_tables,
    height_table,
    velocity_table,
    pushes_table,
    ankle_table,
    torque_table,
    seeds_table,
    targets_table,
    figures_list,
)
"""The report's sections, in order."""


def markdown_report(results: dict[str, Any]) -> str:
    """``report.md``: the introduction, then every table that ``results`` holds, in the order of
    :data:`SECTIONS`."""
    lines = [line for section in SECTIONS for line in section(results)]
    return "\n".join(lines)
