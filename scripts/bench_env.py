"""Benchmark: env steps/s of the JAX-driven control step next to raw ``mujoco_warp.step`` throughput.

For each world count it measures, in the same process and on the same model:
  * raw physics: ``substeps`` x ``mujoco_warp.step`` per iteration (a CUDA graph on GPU), reported as
    physics steps/s and as the env steps/s it would allow (the physics limit);
  * the full environment step (``QuietWalkEnv.step``: PD, 4 substeps with the foot-corner, contact and
    joint kernels, rewards, masked reset, observations) in a jitted ``lax.scan`` rollout, and the same
    step jitted alone and called from a Python loop (the two ``PPOConfig.rollout`` modes);
  * the same control step launched from Warp without JAX (our kernels' cost against the raw physics);
  * compile times separately: the first env reset (Warp kernel compilation or cache load) and the
    JAX/XLA compilation of the rollout.

    python scripts/bench_env.py --device cuda --num-envs 1024 4096 8192 16384
    python scripts/bench_env.py --device cpu --num-envs 8 --rollout-steps 8 --repeats 2
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
from typing import Any, Literal

from configs.physics import parse_setting
from configs.validation import COUNT, Each, check_fields
from qw_warp.checks import check_output_file
from qw_warp.cli import run
from qw_warp.files import write_json
from qw_warp.provenance import machine


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    device: Literal["cuda", "cpu"] = "cuda"
    """Warp and JAX device."""
    num_envs: tuple[int, ...] = (1024, 4096, 8192, 16384)
    """World counts to measure."""
    rollout_steps: int = 24
    """Control steps per jitted rollout (the PPO horizon)."""
    repeats: int = 10
    """Timed rollouts per world count (after one warm-up)."""
    config: Literal["quiet", "baseline", "ablation"] = "quiet"
    """Environment variant."""
    setting: str = "new"
    """Physics setting (``configs.physics``: ``old``, ``new``, training's default, or
    ``PRESET:field=value,...``)."""
    out: str | None = None
    """Write the results as JSON to this file."""
    commit: str | None = None
    """Commit of the measured tree, for the JSON; default: ``git rev-parse HEAD`` here (a device
    machine receives a copy of the working tree without git)."""


RULES = {"num_envs": Each(COUNT), "rollout_steps": COUNT, "repeats": COUNT}
"""Range rules of ``BenchArgs`` (``configs.validation``)."""


@functools.cache
def measured_on(commit: str | None) -> dict[str, Any]:
    """``qw_warp.provenance.machine`` once per process: the JSON is rewritten after every row, and the
    card, commit and start date do not change between rows (``nvidia-smi`` and ``git`` run once)."""
    return machine(commit)


def write_results(path: str, args: Any, rows: list[dict[str, Any]]) -> None:
    """Where it was measured (:func:`measured_on`, with ``args.commit``), the arguments and the rows of
    a benchmark as JSON, written atomically."""
    report = {"machine": measured_on(args.commit), "args": dataclasses.asdict(args), "rows": rows}
    write_json(pathlib.Path(path), report)


Column = tuple[str, str, float, str]
"""A printed table column: header, row key, scale applied to the value, format spec (``d``: integer,
``s``: text, left-aligned)."""

COLUMNS: tuple[Column, ...] = (
    ("envs", "num_envs", 1, "d"),
    ("raw phys M/s", "raw_physics_steps_per_s", 1e-6, ".3f"),
    ("raw env k/s", "raw_env_steps_per_s", 1e-3, ".1f"),
    ("scan k/s", "env_steps_per_s", 1e-3, ".1f"),
    ("loop k/s", "env_loop_steps_per_s", 1e-3, ".1f"),
    ("warp k/s", "warp_env_steps_per_s", 1e-3, ".1f"),
    ("scan/raw", "fraction_of_physics", 100, ".1f"),
    ("loop/raw", "loop_fraction_of_physics", 100, ".1f"),
    ("warp/raw", "warp_fraction_of_physics", 100, ".1f"),
    ("build s", "env_build_s", 1, ".1f"),
    ("1st reset s", "first_reset_s", 1, ".1f"),
    ("jit s", "jax_compile_s", 1, ".1f"),
    ("1st roll s", "first_rollout_s", 1, ".2f"),
)


def table_header(columns: tuple[Column, ...]) -> str:
    return " | ".join(header for header, *_ in columns)


def table_row(columns: tuple[Column, ...], row: dict[str, Any]) -> str:
    """One row under ``table_header(columns)``, each cell as wide as its header."""
    cells = []
    for header, key, scale, fmt in columns:
        if fmt == "s":
            cells.append(f"{row[key]:<{len(header)}}")
        else:
            value = int(row[key]) if fmt == "d" else row[key] * scale
            cells.append(f"{value:>{len(header)}{fmt}}")
    return " | ".join(cells)


def main(args: BenchArgs) -> list[dict[str, float]]:
    """Measure every world count; each row is printed, and the JSON rewritten, as soon as it is measured
    (a call cut short by its time limit keeps the rows it finished)."""
    check_fields(args, RULES)
    parse_setting(args.setting)
    if args.out:
        check_output_file(pathlib.Path(args.out), "--out")
    # Imported once the input is checked: bad input is refused without the seconds it takes to load.
    from env_timing import TimingPlan, measure_columns

    plan = TimingPlan(args.device, args.config, args.setting, args.rollout_steps, args.repeats)

    rows = []
    print(
        f"device: {args.device}, rollout {args.rollout_steps} steps x {args.repeats}, config {args.config},"
        f" physics {args.setting}"
    )
    print(table_header(COLUMNS), flush=True)
    for n in args.num_envs:
        rows.append(measure_columns(plan, n))
        print(table_row(COLUMNS, rows[-1]), flush=True)
        if args.out:
            write_results(args.out, args, rows)
    print(
        "x/raw in %: env steps/s against bare mujoco_warp.step of the same worlds, same run. scan: the"
        " full JAX-driven env step in a jitted lax.scan; loop: the same step, one jitted call per step"
        " from Python, as training drives it (PPOConfig.rollout host_loop); warp: the same control step"
        " launched from Warp without JAX"
    )
    return rows


if __name__ == "__main__":
    run(main, BenchArgs, description=__doc__)
