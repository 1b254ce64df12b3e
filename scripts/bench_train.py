"""Benchmark: PPO training throughput (rollout + update) next to the env-only throughput, same run;
and a batch of runs in one process against as many processes side by side.

For each world count and physics setting (``--settings``, ``configs.physics``): the env-only jitted
rollout of ``bench_env.py`` (same horizon as PPO), then a short training run (``Trainer``, no export)
whose first iteration (CUDA graph capture) is left out of the steady-state figure. Compile times are
reported separately; ``vs 1st`` is the training throughput against the first setting's at the same
world count, graph mode and rollout.

With ``--runs R ...``: for each ``R``, the first ``R`` runs of the comparison (``quiet:0 baseline:0
ablation:0 quiet:1 baseline:1 ablation:1``) trained as one batch in one process (one physics batch of
``R x N`` worlds, one compiled iteration, ``qw_warp.training.train``), then the same ``R`` runs as ``R``
processes started together, each training its run alone on ``N`` worlds. Both give the aggregate env
steps/s of every run together: the batch's steady iterations; the processes' iterations that ran while
all ``R`` were past their first, summed over the processes. Beside them, the device memory of the
batch's worlds: the simulator's buffers as measured (every Warp array of the batch's env) and the
formula ``fixed + per_world x R N`` of ``qw_warp.training.memory``, plus the rollout.

    python scripts/bench_train.py --device cuda --num-envs 4096 8192
    python scripts/bench_train.py --device cuda --num-envs 8192 --settings old new --rollouts host_loop
    python scripts/bench_train.py --device cuda --num-envs 4096 --runs 1 3 6 --rollouts host_loop
    python scripts/bench_train.py --device cpu --num-envs 8 --iterations 2
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import pathlib
import subprocess
import sys
import tempfile
from typing import Any, Literal

from bench_env import BenchArgs, Column, table_header, table_row, write_results

from configs import get_env_config
from configs.physics import parse_setting
from configs.ppo import PPOConfig
from configs.runs import RunEntry, parse_run_entry
from configs.serialize import to_dict
from configs.train import TrainConfig
from configs.validation import COUNT, Each, Name, Number, check_fields
from configs.variants import VARIANTS
from qw_warp.checks import check_output_file
from qw_warp.cli import run
from qw_warp.errors import SimulationError
from qw_warp.files import write_json


@dataclasses.dataclass(frozen=True)
class TrainBenchArgs:
    device: Literal["cuda", "cpu"] = "cuda"
    """Warp and JAX device."""
    num_envs: tuple[int, ...] = (4096, 8192)
    """World counts to measure."""
    iterations: int = 6
    """Training iterations per world count (the first is not timed)."""
    config: Literal["quiet", "baseline", "ablation"] = "quiet"
    """Environment variant."""
    matmul_precision: Literal["default", "high", "highest"] = "default"
    """``ppo.matmul_precision`` of the update."""
    graph_modes: tuple[Literal["warp", "warp_staged", "warp_staged_ex"], ...] = ("warp_staged",)
    """``env.sim.graph_mode`` values to compare (one training run each, same process); the env-only
    column always uses the physics setting's mode (``warp_staged`` in both presets)."""
    rollouts: tuple[Literal["host_loop", "scan"], ...] = ("host_loop", "scan")
    """``ppo.rollout`` modes to compare (one training run each, for every graph mode)."""
    settings: tuple[str, ...] = ("new",)
    """Physics settings to compare (``configs.physics``: ``old``, ``new``, training's default, or
    ``PRESET:field=value,...``); every other column is measured under each."""
    runs: tuple[int, ...] = ()
    """Batch sizes R to measure (1 to 6): R runs in one process against R processes side by side, each
    run with every --num-envs worlds (the first rollout mode)."""
    process_out: str | None = None
    """For the processes side by side: train the run --process-run alone and write its iteration
    times to this JSON file (``--runs`` starts such processes itself)."""
    process_run: str = "quiet:0"
    """The run that --process-out trains."""
    out: str | None = None
    """Write the results as JSON to this file."""
    commit: str | None = None
    """Commit of the measured tree, for the JSON; default: ``git rev-parse HEAD`` here (a device
    machine receives a copy of the working tree without git)."""


COMPARISON = ("quiet:0", "baseline:0", "ablation:0", "quiet:1", "baseline:1", "ablation:1")
"""The runs of the paper's controlled comparison, in the order a batch of ``R`` takes them."""

RULES = {
    "num_envs": Each(COUNT),
    "iterations": COUNT,
    "runs": Each(Number(low=1, high=len(COMPARISON), integer=True), min_length=0, unique=True),
    "graph_modes": Each(Name(), unique=True),
    "rollouts": Each(Name(), unique=True),
    "settings": Each(Name(), unique=True),
}
"""Range rules of ``TrainBenchArgs`` (``configs.validation``)."""

COLUMNS: tuple[Column, ...] = (
    ("  envs", "num_envs", 1, "d"),
    ("setting     ", "setting", 1, "s"),
    ("graph mode    ", "graph_mode", 1, "s"),
    ("rollout  ", "rollout", 1, "s"),
    ("env k/s", "env_steps_per_s", 1e-3, ".1f"),
    ("train k/s", "train_steps_per_s", 1e-3, ".1f"),
    ("train/env %", "fraction_of_env", 100, ".1f"),
    ("vs 1st", "speedup", 1, ".2f"),
    ("iter s", "iteration_s", 1, ".3f"),
    ("compile s", "train_compile_s", 1, ".1f"),
    ("1st iter s", "first_iteration_s", 1, ".2f"),
)


def main(args: TrainBenchArgs) -> list[dict[str, float]]:
    """Measure every world count, physics setting and graph mode; each row is printed, and the JSON
    rewritten, as soon as it is measured (a call cut short by its time limit keeps the rows it
    finished)."""
    check_fields(args, RULES)
    sims = {setting: parse_setting(setting) for setting in args.settings}
    if args.out:
        check_output_file(pathlib.Path(args.out), "--out")
    if args.process_out is not None:
        train_one_process(args)
        return []
    # Imported once the input is checked: bad input is refused without the seconds it takes to load.
    import jax
    from env_timing import TimingPlan, measure_env

    from qw_warp.training.batch import Run
    from qw_warp.training.train import Trainer

    ppo = PPOConfig(matmul_precision=args.matmul_precision)
    rows = []
    first_speed: dict[tuple[int, str, str], float] = {}
    print(
        f"device: {args.device}, {args.config}, PPO {ppo.num_steps} steps x {ppo.num_epochs} epochs x "
        f"{ppo.num_minibatches} minibatches, matmul precision {args.matmul_precision}"
    )
    print(table_header(COLUMNS), flush=True)
    for n, setting in itertools.product(args.num_envs, args.settings):
        plan = TimingPlan(args.device, args.config, setting, ppo.num_steps, BenchArgs.repeats)
        env, _, env_row, _ = measure_env(plan, n)
        del env
        for graph_mode, rollout in itertools.product(args.graph_modes, args.rollouts):
            env_config = get_env_config(args.config)
            env_config = dataclasses.replace(
                env_config, sim=dataclasses.replace(sims[setting], graph_mode=graph_mode)
            )
            config = TrainConfig(
                config=args.config,
                num_envs=n,
                device=args.device,
                iterations=args.iterations,
                checkpoint_every=10**9,
                export=False,
                env=env_config,
                ppo=dataclasses.replace(ppo, rollout=rollout),
            )
            with tempfile.TemporaryDirectory() as run_dir:
                trainer = Trainer(
                    [Run("bench", config, pathlib.Path(run_dir))], pathlib.Path(run_dir) / "ckpt"
                )
                result = trainer.run(progress=False)
            timed = result.iteration_s[1:] or result.iteration_s
            samples = n * ppo.num_steps
            train_steps_per_s = samples * len(timed) / sum(timed)
            first = first_speed.setdefault((n, graph_mode, rollout), train_steps_per_s)
            rows.append(
                {
                    "num_envs": n,
                    "setting": setting,
                    "sim": to_dict(env_config.sim),
                    "graph_mode": graph_mode,
                    "rollout": rollout,
                    "env_steps_per_s": env_row["env_steps_per_s"],
                    "train_steps_per_s": train_steps_per_s,
                    "fraction_of_env": train_steps_per_s / env_row["env_steps_per_s"],
                    "speedup": train_steps_per_s / first,
                    "iteration_s": sum(timed) / len(timed),
                    "train_compile_s": result.compile_s,
                    "first_iteration_s": result.iteration_s[0],
                }
            )
            print(table_row(COLUMNS, rows[-1]), flush=True)
            if args.out:
                write_results(args.out, args, rows)
        jax.clear_caches()
    if args.runs:
        batch_rows(args, ppo, rows)
    return rows


BATCH_COLUMNS: tuple[Column, ...] = (
    ("runs", "runs", 1, "d"),
    ("envs/run", "num_envs", 1, "d"),
    ("1 process steps/s", "batch_steps_per_s", 1, ".0f"),
    ("R processes steps/s", "processes_steps_per_s", 1, ".0f"),
    ("batch/processes", "batch_vs_processes", 1, ".2f"),
    ("iter s", "batch_iteration_s", 1, ".3f"),
    ("compile s", "batch_compile_s", 1, ".1f"),
    ("sim MiB measured", "simulator_bytes_measured", 2**-20, ".1f"),
    ("sim MiB formula", "simulator_bytes_formula", 2**-20, ".1f"),
    ("rollout MiB", "rollout_bytes", 2**-20, ".1f"),
)


def run_config(args: TrainBenchArgs, ppo: PPOConfig, n: int, entry: RunEntry) -> TrainConfig:
    """The config of one run of the comparison as the benchmark trains it (no checkpoints, no export)."""
    return TrainConfig(
        config=entry.variant,
        seed=entry.seed,
        num_envs=n,
        device=args.device,
        iterations=args.iterations,
        checkpoint_every=10**9,
        export=False,
        env=VARIANTS[entry.variant](),
        ppo=dataclasses.replace(ppo, rollout=args.rollouts[0]),
    )


def steady_rate(iteration_end: list[float], samples: int, window: tuple[float, float]) -> float:
    """Env steps/s of one process over its iterations that ran inside ``window`` (start, end; s)."""
    # Iteration i > 0 ran from the end of iteration i - 1 to its own end (the first is left out).
    spans = zip(iteration_end[:-1], iteration_end[1:], strict=True)
    inside = [(s, e) for s, e in spans if s >= window[0] and e <= window[1]]
    if not inside:
        return math.nan
    return samples * len(inside) / (inside[-1][1] - inside[0][0])


def processes_rate(args: TrainBenchArgs, n: int, entries: list[RunEntry]) -> float:
    """The aggregate env steps/s of ``entries`` trained by as many processes started together."""
    with tempfile.TemporaryDirectory() as folder:
        outs = [pathlib.Path(folder) / f"{i}.json" for i in range(len(entries))]
        common = [sys.executable, __file__, "--device", args.device, "--num-envs", str(n)]
        common += ["--iterations", str(args.iterations), "--rollouts", args.rollouts[0]]
        common += ["--matmul-precision", args.matmul_precision]
        processes = [
            subprocess.Popen([*common, "--process-run", entry.text(), "--process-out", str(out)])
            for entry, out in zip(entries, outs, strict=True)
        ]
        if any(process.wait() for process in processes):
            raise SimulationError(
                "a training process of the side-by-side measurement failed (its output says why)"
            )
        ends = [json.loads(out.read_text())["iteration_end"] for out in outs]
    window = (max(e[0] for e in ends), min(e[-1] for e in ends))  # every process past its first iteration
    return sum(steady_rate(e, n * PPOConfig().num_steps, window) for e in ends)


def batch_rows(args: TrainBenchArgs, ppo: PPOConfig, rows: list[dict[str, Any]]) -> None:
    """The batch against the processes, for every ``--runs`` R and ``--num-envs`` N: each row printed
    and appended to ``rows``, and the JSON rewritten, as soon as it is measured."""
    import jax

    from qw_warp.training.batch import Run
    from qw_warp.training.memory import batch_bytes, env_buffer_bytes
    from qw_warp.training.train import Trainer

    print(table_header(BATCH_COLUMNS), flush=True)
    for n, runs in itertools.product(args.num_envs, args.runs):
        entries = [parse_run_entry(text) for text in COMPARISON[:runs]]
        with tempfile.TemporaryDirectory() as folder:
            batch = [Run(e.name, run_config(args, ppo, n, e), pathlib.Path(folder) / e.name) for e in entries]
            trainer = Trainer(batch, pathlib.Path(folder) / "checkpoints")
            measured = env_buffer_bytes(trainer.env)
            result = trainer.run(progress=False)
        del trainer
        timed = result.iteration_s[1:] or result.iteration_s
        batch_rate = runs * n * ppo.num_steps * len(timed) / sum(timed)
        memory = batch_bytes(batch[0].config, runs, n)
        processes = processes_rate(args, n, entries)
        rows.append(
            {
                "runs": runs,
                "num_envs": n,
                "entries": [e.text() for e in entries],
                "rollout": args.rollouts[0],
                "batch_steps_per_s": batch_rate,
                "processes_steps_per_s": processes,
                "batch_vs_processes": batch_rate / processes,
                "batch_iteration_s": sum(timed) / len(timed),
                "batch_compile_s": result.compile_s,
                "simulator_bytes_measured": measured,
                "simulator_bytes_formula": memory["simulator_fixed"]
                + memory["worlds"] * memory["simulator_per_world"],
                "simulator_fixed_bytes": memory["simulator_fixed"],
                "simulator_bytes_per_world": memory["simulator_per_world"],
                "rollout_bytes": memory["worlds"] * memory["rollout_per_world"],
                "rollout_bytes_per_world": memory["rollout_per_world"],
            }
        )
        print(table_row(BATCH_COLUMNS, rows[-1]), flush=True)
        if args.out:
            write_results(args.out, args, rows)
        jax.clear_caches()


def train_one_process(args: TrainBenchArgs) -> None:
    """``--process-out``: one run alone, its iteration end times into the JSON file."""
    from qw_warp.training.batch import Run
    from qw_warp.training.train import Trainer

    entry = parse_run_entry(args.process_run)
    config = run_config(args, PPOConfig(matmul_precision=args.matmul_precision), args.num_envs[0], entry)
    with tempfile.TemporaryDirectory() as folder:
        result = Trainer([Run(entry.name, config, pathlib.Path(folder))], pathlib.Path(folder) / "ckpt").run(
            progress=False
        )
    write_json(pathlib.Path(args.process_out), {"iteration_end": result.iteration_end})


if __name__ == "__main__":
    run(main, TrainBenchArgs, description=__doc__)
