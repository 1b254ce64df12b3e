"""Benchmark: data-parallel scaling of PPO training over the GPUs of one host (weak scaling).

For each GPU count ``N`` it runs ``scripts/train_warp.py --num-gpus N`` with ``N x --envs-per-gpu``
worlds, so every GPU simulates the same number of worlds as in the one-GPU run, and reads the training
throughput (env steps per second of whole PPO iterations: rollout, update, gradient all-reduce) from
the run's ``metrics.jsonl``. The first iteration (CUDA graph capture) is left out. Speed-up is
``steps/s(N) / steps/s(1)``, efficiency ``speed-up / N`` (1.0 = linear).

    python scripts/bench_scaling.py --num-gpus 1 2 4 8 --envs-per-gpu 4096   # one host, 8 GPUs
    python scripts/bench_scaling.py --device cpu --num-gpus 1 2 --envs-per-gpu 4 --iterations 2
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import subprocess
import sys
import tempfile
from typing import Literal

from bench_env import Column, table_header, table_row, write_results

from configs.validation import COUNT, Each, check_fields
from qw_warp.checks import check_output_file
from qw_warp.cli import run

TRAIN = pathlib.Path(__file__).resolve().parent / "train_warp.py"

COLUMNS: tuple[Column, ...] = (
    ("GPUs", "num_gpus", 1, "d"),
    ("envs", "num_envs", 1, "d"),
    ("train k steps/s", "train_steps_per_s", 1e-3, ".1f"),
    ("speed-up", "speedup", 1, ".2f"),
    ("efficiency %", "efficiency", 100, ".1f"),
    ("iter s", "iteration_s", 1, ".3f"),
    ("compile s", "compile_s", 1, ".1f"),
)


@dataclasses.dataclass(frozen=True)
class ScalingArgs:
    device: Literal["cuda", "cpu"] = "cuda"
    """``cuda``: one process per GPU; ``cpu``: CPU processes (a dry run of the script)."""
    num_gpus: tuple[int, ...] = (1, 2)
    """GPU counts to measure (start with 1: the baseline of the speed-up)."""
    envs_per_gpu: int = 4096
    """Worlds simulated by each GPU (the run has ``N x envs_per_gpu``)."""
    iterations: int = 6
    """PPO iterations per run (the first is not timed)."""
    config: Literal["quiet", "baseline", "ablation"] = "quiet"
    """Environment variant."""
    out: str | None = None
    """Write the results as JSON to this file."""
    commit: str | None = None
    """Commit of the measured tree, for the JSON; default: ``git rev-parse HEAD`` here."""


RULES = {"num_gpus": Each(COUNT), "envs_per_gpu": COUNT, "iterations": COUNT}
"""Range rules of ``ScalingArgs`` (``configs.validation``); ``train_warp.py`` checks the rest."""


def measure(args: ScalingArgs, num_gpus: int, run_dir: pathlib.Path) -> dict[str, float]:
    """One training run on ``num_gpus`` GPUs; its steady-state throughput from ``metrics.jsonl``."""
    command = [
        sys.executable,
        str(TRAIN),
        *("--device", args.device, "--config", args.config, "--num-gpus", str(num_gpus)),
        *("--num-envs", str(num_gpus * args.envs_per_gpu), "--iterations", str(args.iterations)),
        *("--checkpoint-every", str(10**9), "--no-export", "--no-progress", "--out", str(run_dir)),
    ]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        last = (result.stderr.strip().splitlines() or [f"exit status {result.returncode}"])[-1]
        raise SystemExit(f"error: the run on {num_gpus} GPU(s) failed: {last.removeprefix('error: ')}")
    metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    cumulative = [line["time/train_s"] for line in metrics]  # training time up to each iteration
    seconds = [b - a for a, b in zip(cumulative[:-1], cumulative[1:], strict=True)] or cumulative
    num_steps = json.loads((run_dir / "config.json").read_text())["ppo"]["num_steps"]
    (session,) = [json.loads(line) for line in (run_dir / "sessions.jsonl").read_text().splitlines()]
    num_envs = num_gpus * args.envs_per_gpu
    return {
        "num_gpus": num_gpus,
        "num_envs": num_envs,
        "train_steps_per_s": num_envs * num_steps * len(seconds) / sum(seconds),
        "iteration_s": sum(seconds) / len(seconds),
        "compile_s": session["compile_s"],
        "device": session["device"],
    }


def main(args: ScalingArgs) -> list[dict[str, float]]:
    """Measure every GPU count; print and save each row as soon as it is measured."""
    check_fields(args, RULES)
    if args.out:
        check_output_file(pathlib.Path(args.out), "--out")
    rows: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.num_gpus:
            row = measure(args, n, pathlib.Path(tmp) / f"gpus{n}")
            if not rows:
                print(f"device: {row['device']}, {args.config}, {args.envs_per_gpu} worlds per GPU")
                print(table_header(COLUMNS), flush=True)
            first = rows[0] if rows else row  # the smallest count: the baseline of the speed-up
            row["speedup"] = row["train_steps_per_s"] / first["train_steps_per_s"]
            per_gpu = first["train_steps_per_s"] / first["num_gpus"]
            row["efficiency"] = row["train_steps_per_s"] / (per_gpu * row["num_gpus"])
            rows.append(row)
            print(table_row(COLUMNS, row), flush=True)
            if args.out:
                write_results(args.out, args, rows)
    return rows


if __name__ == "__main__":
    run(main, ScalingArgs, description=__doc__)
