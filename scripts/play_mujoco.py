"""Sim-to-sim check: run a shipped policy in plain C MuJoCo (no Warp, no JAX) and report touchdowns.

    python scripts/play_mujoco.py policies/quiet --vx 0.4 --k 1.0 --seconds 12
    python scripts/play_mujoco.py policies/quiet --video walk.gif

200 Hz PD and 50 Hz policy, as on the robot; the observation is built from policy.json alone. The
touchdown metrics (corner velocity at touchdown, mean largest downward corner velocity, impact forces)
are those of scripts/evaluate.py, at physics-substep resolution, for comparison with it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering for --video, read when mujoco is imported

import dataclasses
import json
import pathlib

import tyro

from qw_warp.cli import run
from qw_warp.files import write_atomically
from qw_warp.metrics import FEET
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


def main(args: PlayArgs) -> None:
    folder = args.policy.parent if args.policy.suffix == ".onnx" else args.policy
    result = run_sim2sim(folder, args.vx, args.k, args.seconds, args.warmup_s, video=args.video).summary()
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
    if args.out is not None:
        write_atomically(args.out, (json.dumps(result, indent=2) + "\n").encode())


if __name__ == "__main__":
    run(main, PlayArgs, description=__doc__)
