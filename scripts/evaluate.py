"""Evaluate policies the way the paper does, every impact counted, and write a report (Markdown, JSON, PNG).

    python scripts/evaluate.py policies/baseline policies/ablation policies/quiet --out docs/results
    python scripts/evaluate.py runs/quiet_s0 runs/quiet_s1 runs/baseline_s0 --out /tmp/report --quick
    python scripts/evaluate.py policies/quiet --device cuda --episodes 256 --out /tmp/report

Each POLICY is a folder with policy.onnx and policy.json, or one of Unitree's unitree_rl_lab with
exported/policy.onnx and params/deploy.yaml (its G1 velocity policy ships in
policies/reference/unitree-g1-velocity-v0). Every policy walks at 0.4 m/s at each K it was trained for
(the K sweep for ``quiet``), and with the full protocol also over speeds and K (the heat map and Table
6), base heights, lateral and yaw-rate commands and 100 N pushes; then in C MuJoCo at the training's
physics (the sim-to-sim check) and on a stiff-contact reference (forces, impulses, sound proxies).
Several runs of one variant (training seeds) are reported side by side. A unitree_rl_lab policy walks
the same plan in C MuJoCo, by the same definitions, where it has the command (no K, no base height).
``qw_warp.evaluation.report``
says what each table holds.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

import tyro

from configs.variants import VARIANTS
from qw_warp.checks import check_finite, check_output_dir
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.files import write_atomically, write_json
from qw_warp.policy.folder import check_policy_or_unitree_folder
from qw_warp.policy.unitree import DeployConfig, is_unitree_folder
from qw_warp.sim.metrics import policy_seed, policy_variant


@dataclasses.dataclass(frozen=True)
class EvaluateArgs:
    policies: tyro.conf.Positional[tuple[pathlib.Path, ...]]
    """Policy folders (policy.onnx + policy.json, or unitree_rl_lab's exported/policy.onnx +
    params/deploy.yaml)."""
    out: pathlib.Path = pathlib.Path("eval_report")
    """Report folder: report.md, report.json and the figures."""
    device: Literal["cuda", "cpu"] = "cpu"
    """Warp and JAX device of the Warp evaluation (C MuJoCo runs on the CPU)."""
    episodes: int = 16
    """Independent episodes per main setting and per C MuJoCo run."""
    sweep_episodes: int = 8
    """Episodes per setting of the heat map, Table 6, height and velocity tracking."""
    push_trials: int = 20
    """Pushed episodes per side and K."""
    warmup_s: float = 2.0
    """Seconds left out before the statistics (gait start-up)."""
    duration_s: float = 10.0
    """Seconds of steady walking measured."""
    quick: bool = False
    """Only the main settings (vx = 0.4 m/s at each trained K): no heat map, speeds, heights, velocity
    tracking or pushes."""
    mujoco: bool = True
    """Run the C MuJoCo sim-to-sim check and the stiff-contact reference."""
    randomize: bool = False
    """Randomise sole friction and added mass per episode, as in training."""
    seed: int = 0
    """Seed of the episodes' initial noise, observation noise and random streams."""


def validate(args: EvaluateArgs) -> None:
    """Every argument checked before anything runs or is written."""
    if not args.policies:
        raise ConfigError("give at least one policy folder")
    from qw_warp.sim.metadata import check_against_model

    labels: dict[tuple[str, int], pathlib.Path] = {}
    for path in args.policies:
        checked = check_policy_or_unitree_folder(path, "POLICY", check_against_model)
        if isinstance(checked, DeployConfig):
            # The report names a unitree_rl_lab policy by its folder's name.
            name = path.resolve().name
            # The report tells qw-warp's variants apart by their labels' first word.
            if name.startswith(tuple(VARIANTS)):
                raise ConfigError(
                    f"POLICY {path}: a unitree_rl_lab policy is labelled by its folder's name, which must "
                    f"not begin with {', '.join(VARIANTS)} (qw-warp's variants); rename the folder"
                )
            if args.randomize:
                raise ConfigError(
                    f"--randomize: POLICY {path} is a unitree_rl_lab policy, which walks in C MuJoCo, where "
                    "the evaluation randomises no friction or mass"
                )
            key = (name, -1)
            what = f"unitree_rl_lab folders named {name!r}"
        else:
            # The report names each policy by its variant (and training seed): two alike would overwrite.
            key = (policy_variant(checked), policy_seed(checked))
            what = f"variant {key[0]!r} with training seed {key[1]}"
        if key in labels:
            raise ConfigError(
                f"POLICY {labels[key]} and {path} are both {what}: the report could not tell them apart"
            )
        labels[key] = path
    for flag, value in (
        ("--episodes", args.episodes),
        ("--sweep-episodes", args.sweep_episodes),
        ("--push-trials", args.push_trials),
    ):
        check_finite(value, flag, 1, 100000, integer=True)
    check_finite(args.warmup_s, "--warmup-s", 0.0, 600.0)
    check_finite(args.duration_s, "--duration-s", 0.0, 3600.0, low_open=True)
    check_finite(args.seed, "--seed", 0, 2**31 - 1, integer=True)
    if args.warmup_s + args.duration_s < 4.5 and not args.quick:
        raise ConfigError(
            "the push settings need --warmup-s + --duration-s >= 4.5 s (pushes start at 4 s); or pass --quick"
        )
    check_output_dir(args.out, "--out")


def main(args: EvaluateArgs) -> None:
    validate(args)
    # Imported once the input is checked: bad input is refused without the seconds they take to load.
    from qw_warp.evaluation.figures import write_figures
    from qw_warp.evaluation.report import Protocol, run_report
    from qw_warp.evaluation.tables import markdown_report
    from qw_warp.policy.jax_policy import load_policy
    from qw_warp.policy.unitree_env import load_unitree_policy

    policies = [load_unitree_policy(p) if is_unitree_folder(p) else load_policy(p) for p in args.policies]
    protocol = Protocol(
        episodes=args.episodes,
        sweep_episodes=args.sweep_episodes,
        push_trials=args.push_trials,
        warmup_s=args.warmup_s,
        duration_s=args.duration_s,
        full=not args.quick,
        mujoco=args.mujoco,
        device=args.device,
        seed=args.seed,
        randomize=args.randomize,
    )
    results, figures = run_report(policies, protocol)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "report.json", results)
    write_atomically(args.out / "report.md", markdown_report(results).encode())
    write_figures(results, figures, args.out, args.warmup_s)
    print(f"report: {args.out / 'report.md'}")


if __name__ == "__main__":
    run(main, EvaluateArgs, description=__doc__)
