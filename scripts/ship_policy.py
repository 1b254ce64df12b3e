"""Copy a trained run's policy into a shippable folder with a model card.

    python scripts/ship_policy.py runs/quiet_s0 policies/quiet --report docs/results/report.json

DEST gets ``policy.onnx``, ``policy.json`` (as exported) and ``MODEL_CARD.md``: what the policy is,
how it was trained (variant, reward changes, iterations, env steps, training time and the cards
from ``sessions.jsonl``), with ``--report`` its evaluation at vx = 0.4 m/s (every training seed the
report holds, the sim-to-sim check in C MuJoCo, the sound proxies) and the targets it meets or misses.
Every input is checked (RUN_DIR a run
folder with an exported policy that passes the policy check, the report one of this variant's
evaluation, DEST writable) before anything is written.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Annotated

import tyro

from qw_warp.checks import check_output_dir, read_json_object
from qw_warp.cli import run
from qw_warp.evaluation.cards import report_sections, use_section
from qw_warp.files import read_json, write_atomically
from qw_warp.policy.folder import check_policy_folder
from qw_warp.training.run_folder import METRICS_FILE, SESSIONS_FILE, check_run_folder, load_config, read_jsonl

DESCRIPTIONS = {
    "quiet": "the proposed method: noise penalty (Eq. 12) on the fastest-descending sole corner, "
    "K ~ U[0, 1] per episode, so K is a command at run time",
    "baseline": "HOMIE-style walking without the noise penalty, trained and deployed with K = 0",
    "ablation": "the noise penalty on the foot's centre-of-mass velocity and height instead of the "
    "corners', K fixed at 1 from the first iteration",
}


@dataclasses.dataclass(frozen=True)
class ShipArgs:
    run_dir: tyro.conf.Positional[Annotated[pathlib.Path, tyro.conf.arg(metavar="RUN_DIR")]]
    """Training run folder (with policy.onnx, policy.json, config.json)."""
    dest: tyro.conf.Positional[Annotated[pathlib.Path, tyro.conf.arg(metavar="DEST")]]
    """Folder to write (created; its policy files and card are replaced)."""
    report: pathlib.Path | None = None
    """report.json of scripts/evaluate.py to quote in the card (it must hold the run's variant)."""


def model_card(run_dir: pathlib.Path, sections: tuple[list[str], list[str]] | None) -> str:
    """The card of the run's policy; ``sections``: the evaluation and targets sections it quotes."""
    config = load_config(run_dir)
    metadata = read_json(run_dir / "policy.json", "policy metadata")
    metrics, sessions = read_jsonl(run_dir / METRICS_FILE), read_jsonl(run_dir / SESSIONS_FILE)
    training = metadata["training"]
    train_min = metrics[-1]["time/train_s"] / 60 if metrics else math.nan
    cards = sorted({s["device"] for s in sessions}) or ["unknown"]
    wall_min = sum(s["wall_s"] for s in sessions) / 60
    env = config.env
    lines = [
        f"# Model card: `{config.config}` G1 walking policy",
        "",
        f"Variant `{config.config}`: {DESCRIPTIONS[config.config]}.",
        "",
        *use_section(metadata),
        "## Training",
        "",
        f"- PPO iterations {training['iteration']}, env steps {training['env_steps']:,}, "
        f"{config.num_envs} worlds, seed {config.seed}",
        f"- training time {train_min:.1f} min (iterations only), {wall_min:.1f} min wall over "
        f"{len(sessions)} invocation(s) including model build and compilation; card(s): {', '.join(cards)}",
        f"- noise penalty: scale {env.rewards.noise_penalty}, "
        f"velocity source `{env.noise_penalty.velocity_source}`, "
        f"K `{env.noise_penalty.k_mode}`"
        + (f" = {env.noise_penalty.k_fixed}" if env.noise_penalty.k_mode == "fixed" else " in [0, 1]"),
        f"- K curriculum: {'on' if env.noise_penalty.k_curriculum else 'off'}"
        + (f", level {metrics[-1].get('command/k_level', math.nan):.2f} at the end" if metrics else ""),
        f"- gait clock: {'on, period ' + str(env.gait.period_s) + ' s' if env.gait.clock else 'off'}"
        + (f", free descent {env.gait.free_descent}, K relief {env.gait.k_relief}" if env.gait.clock else "")
        + f"; action std {config.ppo.init_action_std} at the start, capped at {config.ppo.max_action_std}",
        f"- rewards beyond Table 1: feet air time {env.rewards.feet_air_time} (Table 1: 0.05), action rate "
        f"{env.rewards.action_rate}, hip deviation {env.rewards.hip_deviation}"
        + (
            f", gait contact {env.rewards.gait_contact}, feet phase {env.rewards.feet_phase}"
            if env.gait.clock
            else ""
        )
        + " (see `configs/env.py`)",
        f"- full config: `config.json` of the run; ONNX checked against JAX to "
        f"{metadata['onnx']['max_abs_error_vs_jax']:.1e}",
        "",
    ]
    if sections is not None:
        lines += [*sections[0], *sections[1]]
    return "\n".join(lines)


def main(args: ShipArgs) -> None:
    config = check_run_folder(args.run_dir, "RUN_DIR", needs_checkpoint=False)
    sections = None
    if args.report is not None:
        report = read_json_object(args.report, "--report", "a report.json of scripts/evaluate.py", ["main"])
        sections = report_sections(report, config.config, f"--report {args.report}")
    check_output_dir(args.dest, "DEST")
    from qw_warp.sim.metadata import check_against_model

    # The slowest check (it loads onnx and builds the model) comes last.
    check_policy_folder(args.run_dir, "RUN_DIR", check_against_model)
    card = model_card(args.run_dir, sections)
    args.dest.mkdir(parents=True, exist_ok=True)
    for name in ("policy.onnx", "policy.json"):
        write_atomically(args.dest / name, (args.run_dir / name).read_bytes())
    write_atomically(args.dest / "MODEL_CARD.md", card.encode())
    print(f"shipped {args.run_dir} -> {args.dest}")


if __name__ == "__main__":
    run(main, ShipArgs, description=__doc__)
