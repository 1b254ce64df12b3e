"""Evaluate shipped policies the way the paper does and write a report (Markdown, JSON, PNG figures).

    python scripts/evaluate.py policies/baseline policies/ablation policies/quiet --out docs/results
    python scripts/evaluate.py policies/quiet --device cuda --num-envs 1024 --out /tmp/report

Each POLICY is a folder with policy.onnx and policy.json. A ``quiet`` policy is evaluated at K = 0
and K = 1 and over the K sweep; every policy at vx = 0.4 m/s (Tables 2-5) and over 0.2-0.6 m/s
(Table 6). Relative sound levels are against the ``baseline`` policy when one is given.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import pathlib
from typing import Any, Literal

import numpy as np
import tyro

from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.evaluate import (
    Recording,
    Setting,
    record,
    relative_sound_level_db,
    summarize,
    touchdown_velocities,
)
from qw_warp.files import write_atomically
from qw_warp.metrics import FEET, evaluation_label
from qw_warp.policy import ShippedPolicy, load_policy

K_SWEEP = (0.0, 0.25, 0.5, 0.75, 1.0)
SPEEDS = (0.2, 0.3, 0.4, 0.5, 0.6)


@dataclasses.dataclass(frozen=True)
class EvaluateArgs:
    policies: tyro.conf.Positional[tuple[pathlib.Path, ...]]
    """Policy folders (policy.onnx + policy.json)."""
    out: pathlib.Path = pathlib.Path("eval_report")
    """Report folder: report.md, report.json and the figures."""
    device: Literal["cuda", "cpu"] = "cpu"
    """Warp and JAX device."""
    num_envs: int = 16
    """Worlds per setting."""
    warmup_s: float = 2.0
    """Seconds left out before the statistics (gait start-up)."""
    duration_s: float = 10.0
    """Seconds of steady walking measured."""
    speeds: bool = True
    """Also run Table 6 (0.2-0.6 m/s)."""
    seed: int = 0


def results_mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if values.size else math.nan


def label(policy: ShippedPolicy, k: float | None) -> str:
    return policy.variant if k is None else evaluation_label(policy.metadata, k)


def settings_for(policy: ShippedPolicy) -> list[float | None]:
    """K values to evaluate: the sweep for ``quiet``, the trained fixed K otherwise (``None``)."""
    return list(K_SWEEP) if policy.metadata["env_config"]["noise_penalty"]["k_mode"] == "uniform" else [None]


def fixed_k(policy: ShippedPolicy) -> float:
    return float(policy.metadata["env_config"]["noise_penalty"]["k_fixed"])


def fmt(x: float, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def fmt_spread(stats: dict[str, float], digits: int = 3, scale: float = 1.0) -> str:
    """``mean +- std`` of a statistics dict (``qw_warp.evaluate._stats``), times ``scale``."""
    return f"{fmt(scale * stats['mean'], digits)} +- {fmt(scale * stats['std'], digits)}"


def noise_cost_cells(cost: dict[str, float]) -> tuple[str, str]:
    """One foot's ``noise_cost_by_phase`` as two cells: cost per second, and the phases' shares in %."""
    shares = " / ".join(fmt(100.0 * cost[phase], 0) for phase in ("touchdown", "stance", "swing"))
    return fmt(cost["per_s"], 2), shares


def check_targets(results: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """The issue's targets at vx = 0.4 m/s as ``(target, measured, met)``, for the policies present.

    ``met`` is a Python ``bool`` (the summaries hold numpy scalars, whose comparisons give ``np.bool_``,
    which ``json`` cannot write).
    """
    main, checks = results["vx_0.4"], []
    for name, s in main.items():
        checks.append(
            (
                f"{name} walks: tracks >= 90 % of 0.4 m/s, no falls",
                f"{fmt(s['tracking']['ratio'], 2)}, {s['falls']}/{s['worlds']} falls",
                s["tracking"]["ratio"] >= 0.9 and s["falls"] == 0,
            )
        )
    quiet = main.get("quiet K=1")
    if quiet is not None:
        td = [quiet[f]["touchdown_velocity"]["mean"] for f in FEET]
        checks.append(
            (
                "quiet K=1 touchdown velocity <= 0.25 m/s, both feet",
                f"{fmt(td[0])} / {fmt(td[1])} m/s",
                all(v <= 0.25 for v in td),
            )
        )
        peaks = [quiet[f]["impact_force"]["max"] for f in FEET]
        peak = max((p for p in peaks if not math.isnan(p)), default=0.0)
        stepping = all(quiet[f]["touchdown_velocity"]["count"] > 0 for f in FEET)
        checks.append(
            (
                "quiet K=1 peak impact force <= 550 N (while stepping)",
                f"{peak:.0f} N" if stepping else f"{peak:.0f} N, but no touchdowns",
                stepping and peak <= 550.0,
            )
        )
        vx = quiet["tracking"]["actual_vx"]
        checks.append(("quiet K=1 actual speed >= 0.36 m/s", f"{fmt(vx)} m/s", vx >= 0.36))
        if "sound_db_vs_baseline" in quiet:
            db = quiet["sound_db_vs_baseline"]
            checks.append(("quiet K=1 at least 5 dB under the baseline", f"{db:+.2f} dB", db <= -5.0))
    sweep = results.get("k_sweep")
    if sweep:
        values = [sweep[k]["touchdown"] for k in sorted(sweep, key=float)]
        checks.append(
            (
                "touchdown velocity falls monotonically over the K sweep",
                " > ".join(fmt(v) for v in values),
                all(a > b for a, b in zip(values, values[1:], strict=False)),
            )
        )
    if "quiet K=0" in main and "baseline" in main:
        mean_td = {
            n: np.mean([main[n][f]["touchdown_velocity"]["mean"] for f in FEET])
            for n in ("quiet K=0", "baseline")
        }
        checks.append(
            (
                "quiet K=0 quieter than the baseline (touchdown velocity)",
                f"{fmt(mean_td['quiet K=0'])} vs {fmt(mean_td['baseline'])} m/s",
                mean_td["quiet K=0"] < mean_td["baseline"],
            )
        )
    return [(target, measured, bool(met)) for target, measured, met in checks]


def markdown_table(title: str, header: list[str], rows: list[list[str]], note: str = "") -> list[str]:
    """Report lines of one section: a blank line, ``## title``, an optional paragraph, the table."""
    lines = ["", f"## {title}", ""]
    if note:
        lines += [note, ""]
    lines += ["| " + " | ".join(header) + " |", "| --- |" + " --- |" * (len(header) - 1)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def markdown_report(results: dict[str, Any], args: EvaluateArgs) -> str:
    main = results["vx_0.4"]
    lines = [
        "# Evaluation report",
        "",
        f"Flat ground, commanded vx = 0.4 m/s, {args.num_envs} worlds x {args.duration_s:g} s of steady "
        f"walking after {args.warmup_s:g} s, {args.device}. Foot statistics at the 200 Hz physics rate, "
        "from the four "
        "sole corners.",
    ]
    lines += markdown_table(
        "Table 2: largest downward corner velocity and touchdown velocity (m/s)",
        ["Method", "mean v_max L", "mean v_max R", "touchdown L", "touchdown R", "falls", "dB vs baseline"],
        [
            [
                name,
                *(fmt(s[side]["v_max_mean"]) for side in FEET),
                *(fmt_spread(s[side]["touchdown_velocity"]) for side in FEET),
                f"{s['falls']}/{s['worlds']}",
                fmt(s.get("sound_db_vs_baseline", math.nan), 2),
            ]
            for name, s in main.items()
        ],
    )
    lines += markdown_table(
        "Gait: touchdowns and swing clearance (not in the paper)",
        ["Method", "touchdowns/s L", "touchdowns/s R", "swing clearance L (mm)", "swing clearance R (mm)"],
        [
            [
                name,
                *(fmt(s[side]["touchdowns_per_s"], 2) for side in FEET),
                *(fmt_spread(s[side]["swing_clearance"], 1, 1000.0) for side in FEET),
            ]
            for name, s in main.items()
        ],
        note="Swing clearance: the highest point of the lowest sole corner in each swing. The corners are"
        " those of the capsules' bounding rectangle, up to 1 cm below the rounded capsule ends, so a foot"
        " that only unloads without lifting reads a few millimetres below zero. A shuffle shows many short"
        " swings near or below 0 mm, and its touchdown velocities say little.",
    )
    lines += markdown_table(
        "Where the noise penalty is paid (not in the paper)",
        [
            "Method",
            "cost/s L",
            "touchdown / stance / swing L (%)",
            "cost/s R",
            "touchdown / stance / swing R (%)",
        ],
        [
            [name, *(cell for side in FEET for cell in noise_cost_cells(s[side]["noise_cost"]))]
            for name, s in main.items()
        ],
        note="Eq. 12's cost |v_max|^2 (1 - h/h_max)^2 per second of walking (K and the reward scale left"
        " out), and the shares of it paid in control steps with a touchdown, in the rest of stance and in"
        " swing. A policy lowers the penalty by softer landings only through the touchdown share.",
    )
    lines += markdown_table(
        "Table 3: impact contact forces above 330 N (N)",
        ["Method", "average L", "average R", "peak L", "peak R"],
        [
            [
                name,
                *(fmt(s[side]["impact_force"]["mean"], 1) for side in FEET),
                *(fmt(s[side]["impact_force"]["max"], 1) for side in FEET),
            ]
            for name, s in main.items()
        ],
    )
    ankle = {
        "velocity_pos": "velocity +",
        "velocity_neg": "velocity -",
        "torque_pos": "torque +",
        "torque_neg": "torque -",
    }
    lines += markdown_table(
        "Table 4: peak ankle-pitch velocity (rad/s) and torque (N m)",
        ["Method", "foot", *ankle.values()],
        [
            [name, side, *(fmt(s["joints"][f"{side}_ankle_pitch_joint"][key], 2) for key in ankle)]
            for name, s in main.items()
            for side in FEET
        ],
    )
    lines += markdown_table(
        "Table 5: peak |torque| per leg joint (N m)",
        ["Joint", *main],
        [
            [joint, *(fmt(s["joints"][joint]["torque_abs"], 1) for s in main.values())]
            for joint in next(iter(main.values()))["joints"]
        ],
    )
    lines += markdown_table(
        "Velocity tracking at 0.4 m/s",
        ["Method", "actual vx (m/s)", "ratio"],
        [[name, fmt(s["tracking"]["actual_vx"]), fmt(s["tracking"]["ratio"], 2)] for name, s in main.items()],
    )
    if "speeds" in results:
        lines += markdown_table(
            "Table 6: touchdown velocity (m/s, mean of both feet) against commanded speed",
            ["Method", *(f"{v:g} m/s" for v in SPEEDS)],
            [
                [name, *(fmt(by_speed.get(f"{v:g}", math.nan)) for v in SPEEDS)]
                for name, by_speed in results["speeds"].items()
            ],
        )
    if "k_sweep" in results:
        lines += markdown_table(
            "K sweep (quiet policy, 0.4 m/s)",
            ["K", "touchdown velocity (m/s)", "actual vx (m/s)"],
            [[k, fmt(s["touchdown"]), fmt(s["actual_vx"])] for k, s in results["k_sweep"].items()],
        )
    lines += markdown_table(
        "Targets",
        ["Target", "Measured", "Met"],
        [[target, measured, "yes" if met else "**no**"] for target, measured, met in results["targets"]],
    )
    lines += [
        "",
        "Sound estimate: 10 log10(mean(v_td^2) / mean(v_td,baseline^2)), assuming radiated pressure "
        "proportional to touchdown velocity (paper Section 2.1, MUTE) and equal touchdown rates. "
        "The paper measured 4.88 dB "
        "(average) between its baseline and the quiet policy at K = 1.",
        "",
        "Figures: fig4_left_foot_velocity.png, fig5_tracking.png, fig6_right_foot_force.png, k_sweep.png.",
    ]
    return "\n".join(lines) + "\n"


def save_figure(fig: Any, path: pathlib.Path) -> None:
    """A matplotlib figure as PNG, written atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    write_atomically(path, buffer.getvalue())


def figures(
    recordings: dict[str, Recording], results: dict[str, Any], out: pathlib.Path, warmup_s: float
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    window = 3.0  # seconds shown, from the start of the steady part, world 0
    for filename, title, ylabel, series in (
        (
            "fig4_left_foot_velocity.png",
            "Left foot vertical velocity (mean of the 4 corners), swing shaded",
            "v_z (m/s)",
            lambda r: r.corner_vel[:, 0, 0, :, 2].mean(-1),
        ),
        (
            "fig5_tracking.png",
            "Forward velocity tracking (world 0)",
            "v_x (m/s)",
            lambda r: r.base_lin_vel[:, 0, 0],
        ),
        (
            "fig6_right_foot_force.png",
            "Right foot normal contact force (world 0)",
            "force (N)",
            lambda r: r.foot_force[:, 0, 1],
        ),
    ):
        fig, axes = plt.subplots(
            len(recordings), 1, figsize=(8, 2.2 * len(recordings)), sharex=True, squeeze=False
        )
        for ax, (name, r) in zip(axes[:, 0], recordings.items(), strict=True):
            start = int(round(warmup_s / r.control_dt))
            stop = min(len(r.done), start + int(round(window / r.control_dt)))
            t = np.arange(stop - start) * r.control_dt
            ax.plot(t, series(r)[start:stop], lw=1.0)
            if filename.startswith("fig4"):
                swing = r.foot_contact[start:stop, 0, 0] < 0.5
                ax.fill_between(
                    t, 0, 1, where=swing, color="0.85", transform=ax.get_xaxis_transform(), step="mid"
                )
            if filename.startswith("fig5"):
                ax.axhline(0.4, color="k", ls="--", lw=0.8, label="command")
            if filename.startswith("fig6"):
                ax.axhline(330.0, color="r", ls=":", lw=0.8, label="330 N")
            ax.set_ylabel(ylabel)
            ax.set_title(name, fontsize=9)
        axes[-1, 0].set_xlabel("time (s)")
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        save_figure(fig, out / filename)
        plt.close(fig)
    if "k_sweep" in results:
        ks = [float(k) for k in results["k_sweep"]]
        td = [s["touchdown"] for s in results["k_sweep"].values()]
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.plot(ks, td, "o-")
        baseline = results["vx_0.4"].get("baseline")
        if baseline is not None:
            ax.axhline(
                np.nanmean([baseline[f]["touchdown_velocity"]["mean"] for f in FEET]),
                color="r",
                ls="--",
                label="baseline",
            )
            ax.legend()
        ax.set_xlabel("K")
        ax.set_ylabel("touchdown velocity (m/s)")
        ax.set_title("Quietness command sweep, vx = 0.4 m/s")
        fig.tight_layout()
        save_figure(fig, out / "k_sweep.png")
        plt.close(fig)


def main(args: EvaluateArgs) -> None:
    if not args.policies:
        raise ConfigError("give at least one policy folder")
    if args.num_envs < 1 or args.duration_s <= 0 or args.warmup_s < 0:
        raise ConfigError("--num-envs must be >= 1, --duration-s > 0 and --warmup-s >= 0")
    policies = [load_policy(p) for p in args.policies]
    seconds = args.warmup_s + args.duration_s
    results: dict[str, Any] = {"vx_0.4": {}}
    recordings: dict[str, Recording] = {}
    touchdowns: dict[str, np.ndarray] = {}

    def evaluate(policy: ShippedPolicy, setting: Setting) -> tuple[dict[str, Any], Recording]:
        recording = record(policy, setting, args.num_envs, seconds, args.device, args.seed)
        leg_joints = tuple(policy.metadata["joint_names"])
        h_max = policy.env_config.noise_penalty.h_max
        return summarize(recording, setting, args.warmup_s, leg_joints, h_max), recording

    for policy in policies:
        for k in settings_for(policy):
            setting = Setting(vx=0.4, k=fixed_k(policy) if k is None else k)
            summary, recording = evaluate(policy, setting)
            name = label(policy, k)
            if k is None or k in (0.0, 1.0):
                results["vx_0.4"][name] = summary
                recordings[name] = recording
            touchdowns[name] = touchdown_velocities(recording, args.warmup_s)
            if k is not None:
                results.setdefault("k_sweep", {})[f"{k:g}"] = {
                    "touchdown": results_mean(touchdowns[name]),
                    "actual_vx": summary["tracking"]["actual_vx"],
                }
            print(
                f"{name}: touchdown {results_mean(touchdowns[name]):.3f} m/s, "
                f"vx {summary['tracking']['actual_vx']:.3f} m/s, falls {summary['falls']}/{summary['worlds']}"
            )
    reference = next((touchdowns[n] for n in touchdowns if n == "baseline"), None)
    if reference is not None:
        for name, summary in results["vx_0.4"].items():
            summary["sound_db_vs_baseline"] = relative_sound_level_db(touchdowns[name], reference)
    if args.speeds:
        for policy in policies:
            k = 1.0 if settings_for(policy)[0] is not None else None
            name = label(policy, k)
            for vx in SPEEDS:
                setting = Setting(vx=vx, k=fixed_k(policy) if k is None else k)
                recording = record(policy, setting, args.num_envs, seconds, args.device, args.seed)
                values = touchdown_velocities(recording, args.warmup_s)
                results.setdefault("speeds", {}).setdefault(name, {})[f"{vx:g}"] = results_mean(values)
    results["targets"] = check_targets(results)
    args.out.mkdir(parents=True, exist_ok=True)
    write_atomically(args.out / "report.json", (json.dumps(results, indent=2) + "\n").encode())
    write_atomically(args.out / "report.md", markdown_report(results, args).encode())
    figures(recordings, results, args.out, args.warmup_s)
    print(f"report: {args.out / 'report.md'}")


if __name__ == "__main__":
    run(main, EvaluateArgs, description=__doc__)
