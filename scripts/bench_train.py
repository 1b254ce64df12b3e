"""Benchmark: PPO training throughput (rollout + update) next to the env-only throughput, same run.

For each world count and physics setting (``--settings``, ``configs.physics``): the env-only jitted
rollout of ``bench_env.py`` (same horizon as PPO), then a short training run (``Trainer``, no export)
whose first iteration (CUDA graph capture) is left out of the steady-state figure. Compile times are
reported separately; ``vs 1st`` is the training throughput against the first setting's at the same
world count, graph mode and rollout.

    python scripts/bench_train.py --device cuda --num-envs 4096 8192
    python scripts/bench_train.py --device cuda --num-envs 8192 --settings old new --rollouts host_loop
    python scripts/bench_train.py --device cpu --num-envs 8 --iterations 2
"""

from __future__ import annotations

import dataclasses
import itertools
import pathlib
import tempfile
from typing import Literal

from bench_env import BenchArgs, Column, table_header, table_row, write_results

from configs import get_env_config
from configs.physics import parse_setting
from configs.ppo import PPOConfig
from configs.serialize import to_dict
from configs.train import TrainConfig
from configs.validation import COUNT, Each, Name, check_fields
from qw_warp.checks import check_output_file
from qw_warp.cli import run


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
    out: str | None = None
    """Write the results as JSON to this file."""
    commit: str | None = None
    """Commit of the measured tree, for the JSON; default: ``git rev-parse HEAD`` here (a device
    machine receives a copy of the working tree without git)."""


RULES = {
    "num_envs": Each(COUNT),
    "iterations": COUNT,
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
    # Imported once the input is checked: bad input is refused without the seconds it takes to load.
    import jax
    from env_timing import TimingPlan, measure_env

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
                result = Trainer(config, pathlib.Path(run_dir)).run(progress=False)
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
    return rows


if __name__ == "__main__":
    run(main, TrainBenchArgs, description=__doc__)
