"""Sim-to-sim check: run a shipped policy in plain C MuJoCo (no Warp, no JAX) and report touchdowns.

    python scripts/play_mujoco.py policies/quiet --vx 0.4 --k 1.0 --seconds 12
    python scripts/play_mujoco.py policies/quiet --video walk.gif
    python scripts/play_mujoco.py policies/quiet --k 1.0 --seconds 22 --report docs/results/report.json

200 Hz PD and 50 Hz policy, as on the robot; the observation is built from policy.json alone. The
touchdown metrics (corner velocity at touchdown, mean largest downward corner velocity, impact forces)
are those of scripts/evaluate.py, at physics-substep resolution, for comparison with it: with
``--report`` (evaluate.py's report.json, at the default vx = 0.4 m/s) it prints and saves how far the
touchdown velocities lie from the Warp evaluation of the same policy and K, and whether the check passes
(within 25 % per foot, no fall).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering for --video, read when mujoco is imported

import dataclasses
import json
import pathlib

import tyro

from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.files import read_json, write_atomically
from qw_warp.metrics import FEET, SIM2SIM_TOLERANCE, compare_with_evaluation, evaluation_label
from qw_warp.sim2sim import run_sim2sim


@dataclasses.dataclass(frozen=True)
class PlayArgs:
    policy: tyro.conf.Positional[pathlib.Path]
    """Policy folder (policy.onnx + policy.json), or the policy.onnx file."""
    vx: float = 0.4
    """Commanded forward velocity (m/s)."""
    k: float = 1.0
    """Quietness command K."""
    seconds: float = 12.0
    """Simulated time."""
    warmup_s: float = 2.0
    """Seconds left out of the statistics."""
    out: pathlib.Path | None = None
    """Write the summary as JSON here."""
    video: pathlib.Path | None = None
    """Write the walk as an animated GIF here (offscreen rendering with the visual meshes)."""
    video_fps: float = 25.0
    """Frames per second of the video (at most the policy's 50 Hz)."""
    video_size: tuple[int, int] = (480, 360)
    """Width and height of the video in pixels."""
    report: pathlib.Path | None = None
    """evaluate.py's report.json to compare the touchdown velocities with (needs --vx 0.4)."""


def evaluation_entry(report_path: pathlib.Path, name: str, vx: float) -> dict:
    """The report's vx = 0.4 m/s entry named ``name``, or a ConfigError saying what is missing."""
    if abs(vx - 0.4) > 1e-9:
        raise ConfigError(f"--report compares at the report's vx = 0.4 m/s, not --vx {vx}")
    entries = read_json(report_path, "--report").get("vx_0.4", {})
    if name not in entries:
        raise ConfigError(f"--report {report_path} has no '{name}' (it has: {', '.join(entries) or 'none'})")
    return entries[name]


def main(args: PlayArgs) -> None:
    folder = args.policy.parent if args.policy.suffix == ".onnx" else args.policy
    evaluation = None
    if args.report is not None:
        name = evaluation_label(read_json(folder / "policy.json", "policy metadata"), args.k)
        evaluation = evaluation_entry(args.report, name, args.vx)
    result = run_sim2sim(
        folder,
        args.vx,
        args.k,
        args.seconds,
        args.warmup_s,
        video=args.video,
        video_fps=args.video_fps,
        video_size=args.video_size,
    ).summary()
    result["command"] = {"vx": args.vx, "k": args.k}
    print(
        f"C MuJoCo, vx {args.vx} m/s, K {args.k}: {result['seconds']:.1f} s, fell: {result['fell']}, "
        f"actual vx {result['actual_vx']:.3f} m/s"
    )
    for side in FEET:
        r = result[side]
        print(
            f"  {side}: {r['touchdowns']} touchdowns, {r['touchdown_velocity_mean']:.3f} +- "
            f"{r['touchdown_velocity_std']:.3f} m/s, mean v_max {r['v_max_mean']:.3f} m/s, "
            f"peak force {r['peak_force']:.0f} N"
        )
    if evaluation is not None:
        result["vs_warp"] = {"evaluation": name, **compare_with_evaluation(result, evaluation)}
        relative = result["vs_warp"]["relative_touchdown_velocity"]
        print(
            f"  vs the Warp evaluation ({name}): touchdown velocity "
            + ", ".join(f"{side} {100 * relative[side]:+.1f} %" for side in FEET)
            + f"; within {100 * SIM2SIM_TOLERANCE:.0f} % and no fall: "
            + ("passed" if result["vs_warp"]["passed"] else "FAILED")
        )
    if args.out is not None:
        write_atomically(args.out, (json.dumps(result, indent=2) + "\n").encode())


if __name__ == "__main__":
    run(main, PlayArgs, description=__doc__)
