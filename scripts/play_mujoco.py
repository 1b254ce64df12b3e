"""Sim-to-sim check: run a policy in plain C MuJoCo, measured by the same definitions as the Warp evaluation.

    python scripts/play_mujoco.py policies/quiet --vx 0.4 --k 1.0 --seconds 12
    python scripts/play_mujoco.py policies/quiet --episodes 16 --report docs/results/report.json
    python scripts/play_mujoco.py policies/baseline --stiff --episodes 8
    python scripts/play_mujoco.py policies/quiet --video walk.gif --seconds 6
    python scripts/play_mujoco.py policies/reference/unitree-g1-velocity-v0 --episodes 4

The policy runs at 50 Hz through onnxruntime with the observation built from policy.json alone; the
physics is ``mujoco.mj_step`` at the policy's PD rate (``--stiff``: the stiff-contact reference, a 1 ms
step with 3 ms contacts). A policy of Unitree's unitree_rl_lab (exported/policy.onnx +
params/deploy.yaml) runs the same way, its observation and targets built from deploy.yaml
(``qw_warp.policy.unitree``); it takes no K or base height, and a velocity command within its ranges.
Each episode starts from the standing pose with its own joint noise and sees observation noise as in
training. It prints every impact's figures per foot (touchdowns after a
swing, re-contacts within stance, and their pool) and, with ``--report`` (evaluate.py's report.json),
how far the pooled impact velocity lies from the Warp evaluation of the same policy and K.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering for --video, read when mujoco is imported

import dataclasses
import pathlib

import tyro

from qw_warp.checks import check_finite, check_output_file, read_json_object
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.files import write_json
from qw_warp.policy.folder import check_policy_or_unitree_folder
from qw_warp.policy.unitree import DeployConfig
from qw_warp.sim.metrics import FEET, SIM2SIM_TOLERANCE, policy_variant, trained_ks


@dataclasses.dataclass(frozen=True)
class Walked:
    """What the run needs of the policy it walks: the label of its setting, the K it walks at (``None``
    for a unitree_rl_lab policy, which takes none) and its policy rate."""

    label: str
    k: float | None
    control_rate_hz: float


@dataclasses.dataclass(frozen=True)
class PlayArgs:
    policy: tyro.conf.Positional[pathlib.Path]
    """Policy folder (policy.onnx + policy.json, or unitree_rl_lab's exported/policy.onnx +
    params/deploy.yaml)."""
    vx: float = 0.4
    """Commanded forward velocity (m/s)."""
    vy: float = 0.0
    """Commanded lateral velocity (m/s)."""
    yaw_rate: float = 0.0
    """Commanded yaw rate (rad/s)."""
    height: float | None = None
    """Commanded base height (m); default: the policy's nominal one."""
    k: float | None = None
    """Quietness command K; default: 1 for a policy trained on a K range, else its trained K."""
    seconds: float = 12.0
    """Simulated time per episode."""
    warmup_s: float = 2.0
    """Seconds left out of the statistics."""
    episodes: int = 1
    """Independent episodes (stepped in lockstep)."""
    seed: int = 0
    """Seed of the initial joint noise and the observation noise."""
    stiff: bool = False
    """Use the stiff-contact reference physics (1 ms step, 3 ms contact time constant)."""
    out: pathlib.Path | None = None
    """Write the summary as JSON here."""
    video: pathlib.Path | None = None
    """Write episode 0 as an animated GIF here (offscreen rendering with the visual meshes)."""
    video_fps: float = 25.0
    """Frames per second of the video (at most the policy's 50 Hz)."""
    video_size: tuple[int, int] = (480, 360)
    """Width and height of the video in pixels."""
    report: pathlib.Path | None = None
    """evaluate.py's report.json to compare with (its entry for this policy and K at 0.4 m/s)."""
    label: str | None = None
    """The report's name of this policy's setting (default: the variant, with " K=<k>" for a policy
    trained on a K range)."""


def label_of(args: PlayArgs, meta: dict, k: float) -> str:
    """The report's name of the setting: ``--label``, else the variant (with " K=<k>" for a policy
    trained on a K range)."""
    return args.label or (
        f"{policy_variant(meta)} K={k:g}" if len(trained_ks(meta)) > 1 else policy_variant(meta)
    )


def report_entry(path: pathlib.Path, label: str) -> dict:
    """The report's main entry ``label``, after checking that it holds what the comparison reads."""
    entries = read_json_object(path, "--report", "an evaluation report", keys=("main",))["main"]
    if not isinstance(entries, dict):
        raise ConfigError(
            f"--report {path}: main must be an object of settings, got {type(entries).__name__}"
        )
    if label not in entries:
        raise ConfigError(
            f"--report {path} has no '{label}' (it has: {', '.join(entries) or 'none'}); see --label"
        )
    entry = entries[label]
    try:
        # What sim2sim_check reads: mean impact velocities per foot (NaN where a foot made none), falls.
        figures = [
            entry["impacts"][side][kind]["velocity"]["mean"]
            for side in FEET
            for kind in ("impacts", "touchdown")
        ]
        numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in figures)
        check_finite(entry["falls"], "falls", 0, integer=True)
    except (ConfigError, KeyError, TypeError):
        numbers = False
    if not numbers:
        raise ConfigError(
            f"--report {path}: its '{label}' is not an evaluation summary (impact velocities per foot, falls)"
        )
    return entry


def check_unitree_command(args: PlayArgs, deploy: DeployConfig) -> None:
    """Refuse what a unitree_rl_lab policy cannot take: K, a base height, a velocity beyond the ranges its
    deploy code clamps the command to, a comparison with the Warp evaluation (it walks in C MuJoCo only)."""
    for flag, value, what in (("--k", args.k, "K"), ("--height", args.height, "base-height")):
        if value is not None:
            raise ConfigError(
                f"{flag}: POLICY {args.policy} is a unitree_rl_lab policy, which takes no {what} command"
            )
    for flag, value, (low, high) in zip(
        ("--vx", "--vy", "--yaw-rate"), (args.vx, args.vy, args.yaw_rate), deploy.command_ranges, strict=True
    ):
        if not low <= value <= high:
            raise ConfigError(
                f"{flag} {value:g} is beyond [{low:g}, {high:g}], the range POLICY's deploy.yaml clamps it to"
            )
    if args.report is not None:
        raise ConfigError(
            "--report compares with the Warp evaluation, and a unitree_rl_lab policy walks in C MuJoCo only "
            "(the report's figures of it are C MuJoCo's)"
        )


def validate(args: PlayArgs) -> tuple[Walked, dict | None]:
    """Every argument checked before anything runs; returns what the run needs of the policy and the
    report's entry (with ``--report``)."""
    from qw_warp.sim.metadata import check_against_model

    checked = check_policy_or_unitree_folder(args.policy, "POLICY", check_against_model)
    check_finite(args.vx, "--vx", -2.0, 2.0)
    check_finite(args.vy, "--vy", -2.0, 2.0)
    check_finite(args.yaw_rate, "--yaw-rate", -3.0, 3.0)
    if args.height is not None:
        check_finite(args.height, "--height", 0.3, 1.0)
    if args.k is not None:
        check_finite(args.k, "--k", 0.0, 1.0)
    check_finite(args.seconds, "--seconds", 0.0, 3600.0, low_open=True)
    check_finite(args.warmup_s, "--warmup-s", 0.0, args.seconds, high_open=True)
    check_finite(args.episodes, "--episodes", 1, 4096, integer=True)
    check_finite(args.seed, "--seed", 0, 2**31 - 1, integer=True)
    for flag, path in (("--out", args.out), ("--video", args.video)):
        if path is not None:
            check_output_file(path, flag)
    if isinstance(checked, DeployConfig):
        walked = Walked(args.label or args.policy.resolve().name, None, 1.0 / checked.step_dt)
    else:
        k = args.k if args.k is not None else trained_ks(checked)[-1]
        walked = Walked(label_of(args, checked, k), k, checked["control_rate_hz"])
    if args.video is not None:
        check_finite(args.video_fps, "--video-fps", 0.0, walked.control_rate_hz, low_open=True)
        if min(args.video_size) < 16 or max(args.video_size) > 4096:
            raise ConfigError(
                f"--video-size {args.video_size[0]} x {args.video_size[1]}: each side must be 16-4096 pixels"
            )
    if isinstance(checked, DeployConfig):
        check_unitree_command(args, checked)
    main_setting = abs(args.vx - 0.4) <= 1e-9 and not (args.vy or args.yaw_rate or args.stiff)
    if args.report is not None and not (main_setting and args.height is None):
        raise ConfigError(
            "--report compares the report's main setting: vx 0.4 m/s, no vy or yaw rate, the nominal "
            "height, no --stiff"
        )
    evaluation = None if args.report is None else report_entry(args.report, walked.label)
    return walked, evaluation


def main(args: PlayArgs) -> None:
    walked, evaluation = validate(args)
    label = walked.label
    # Imported once the input is checked: bad input is refused without the seconds they take to load.
    from qw_warp.evaluation.evaluate import Setting, summarize
    from qw_warp.evaluation.report import sim2sim_check, slim
    from qw_warp.evaluation.sim2sim import VideoWriter, simulated_policy, walk_mujoco

    env_config = simulated_policy(args.policy).sim.config
    video = None
    if args.video is not None:
        stride = max(1, int(round(walked.control_rate_hz / args.video_fps)))
        video = VideoWriter(env_config, stride, walked.control_rate_hz / stride, *args.video_size)
    setting = Setting(vx=args.vx, vy=args.vy, yaw_rate=args.yaw_rate, height=args.height, k=walked.k)
    recording, _ = walk_mujoco(
        args.policy, [setting], args.episodes, args.seconds, seed=args.seed, stiff=args.stiff, video=video
    )
    h_max = env_config.noise_penalty.h_max
    summary = summarize(recording, 0, args.warmup_s, env_config.robot.leg_joints, h_max)
    physics = "stiff-contact reference" if args.stiff else "training physics"
    tracking = summary["tracking"]
    print(
        f"C MuJoCo ({physics}), {label}, command {summary['command']}: {args.episodes} episode(s) of "
        f"{args.seconds:g} s, "
        f"falls {summary['falls']}, actual vx {tracking['vx']['mean']:.3f} m/s"
    )
    for where in (*FEET, "both"):
        figures = summary["impacts"][where]
        parts = []
        for kind in ("impacts", "touchdown", "recontact"):
            f = figures[kind]
            parts.append(f"{kind} {f['events']} at {f['velocity']['mean']:.3f} m/s")
        print(
            f"  {where}: "
            + ", ".join(parts)
            + f"; peak force per impact {figures['impacts']['peak_force']['mean']:.0f} N"
        )
    result = {
        "label": label,
        "physics": physics,
        "episodes": args.episodes,
        "seconds": args.seconds,
        **slim(summary),
    }
    if evaluation is not None:
        check = sim2sim_check(evaluation, summary)
        result["vs_warp"] = check
        rel = check["relative_impact_velocity"]
        print(
            f"  vs the Warp evaluation ({label}): impact velocity "
            + ", ".join(f"{side} {100 * rel[side]:+.1f} %" for side in FEET)
            + f"; within {100 * SIM2SIM_TOLERANCE:.0f} % and no more falls: "
            + ("passed" if check["passed"] else "FAILED")
        )
    if video is not None and video.frames:
        video.save(args.video)
    if args.out is not None:
        write_json(args.out, result)


if __name__ == "__main__":
    run(main, PlayArgs, description=__doc__)
