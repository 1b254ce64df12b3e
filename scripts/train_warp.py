"""Train a quiet G1 walking policy with PPO on MuJoCo Warp.

    python scripts/train_warp.py --num-envs 4096                       # GPU, the quiet variant
    python scripts/train_warp.py --device cpu --num-envs 8 --iterations 2
    python scripts/train_warp.py --config baseline --ppo.learning-rate 5e-4 --env.rewards.foot-slip -0.5
    python scripts/train_warp.py --resume --out runs/quiet --iterations 2000   # continue a run
    python scripts/train_warp.py --max-minutes 10 --out runs/quiet       # stop (and export) after 10 min

Every field of ``configs.train.TrainConfig`` (and the nested ``--env.*`` and ``--ppo.*``) is a flag;
``--config`` picks the variant the env starts from. The resolved config is saved as
``RUN_DIR/config.json``. With ``--resume`` the run continues from its newest checkpoint with the saved
config; only the run length (``--iterations``/``--timesteps``/``--max-minutes``) and logging flags
may change.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import pathlib
import sys

from configs.train import TrainConfig
from configs.variants import VARIANTS
from qw_warp.agents.ppo import validate_config
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.train import CONFIG_FILE, RUN_LENGTH_FIELDS, Trainer, load_config, save_config

DEVICES = ("cuda", "cpu")


@dataclasses.dataclass(frozen=True)
class TrainArgs(TrainConfig):
    out: str | None = None
    """Run folder (default: runs/<config>-<date>-<time>). Must not hold a run unless --resume."""
    resume: bool = False
    """Continue the run in --out from its newest checkpoint."""
    progress: bool = True
    """Show the progress bar (a line with the per-term rewards is printed every --log-every either way)."""


def _flag_value(argv: list[str], name: str) -> str | None:
    """The value of ``--name VALUE`` or ``--name=VALUE`` in ``argv`` (the last one wins)."""
    value = None
    for i, token in enumerate(argv):
        if token == f"--{name}" and i + 1 < len(argv):
            value = argv[i + 1]
        elif token.startswith(f"--{name}="):
            value = token.split("=", 1)[1]
    return value


def _given(argv: list[str], field: str) -> bool:
    flag = "--" + field.replace("_", "-")
    return any(token == flag or token.startswith(flag + "=") for token in argv)


def default_args(argv: list[str]) -> TrainArgs:
    """Defaults of the chosen ``--config`` variant (validated here, so errors are one line)."""
    name = _flag_value(argv, "config") or "quiet"
    if name not in VARIANTS:
        raise ConfigError(f"unknown --config {name!r}; expected one of {', '.join(VARIANTS)}")
    device = _flag_value(argv, "device")
    if device is not None and device not in DEVICES:
        raise ConfigError(f"unknown --device {device!r}; expected one of {', '.join(DEVICES)}")
    return TrainArgs(config=name, env=VARIANTS[name]())


def _check_writable(path: pathlib.Path) -> None:
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {path} exists and is not a folder")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {path}: {parent} is not writable")


def resolve(args: TrainArgs, argv: list[str]) -> tuple[TrainConfig, pathlib.Path]:
    """The run's config and folder, with every check done before anything is written."""
    config = TrainConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)})
    if args.resume:
        if args.out is None:
            raise ConfigError("--resume needs --out RUN_DIR, the run to continue")
        run_dir = pathlib.Path(args.out)
        saved = load_config(run_dir)
        changes = {f: getattr(config, f) for f in RUN_LENGTH_FIELDS if _given(argv, f)}
        config = dataclasses.replace(saved, **changes)
    else:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        run_dir = pathlib.Path(args.out or f"runs/{config.config}-{stamp}")
        if (run_dir / CONFIG_FILE).exists():
            raise ConfigError(f"--out {run_dir} already holds a run; pass --resume or choose another folder")
    _check_writable(run_dir)
    if config.num_envs < 1:
        raise ConfigError(f"--num-envs must be >= 1, got {config.num_envs}")
    if config.total_iterations() < 1:
        raise ConfigError("--iterations (or --timesteps) must ask for at least one iteration")
    if config.max_minutes is not None and not config.max_minutes > 0:
        raise ConfigError(f"--max-minutes must be > 0, got {config.max_minutes}")
    if config.checkpoint_every < 1 or config.log_every < 1:
        raise ConfigError("--checkpoint-every and --log-every must be >= 1")
    validate_config(config.ppo)
    return config, run_dir


def main(args: TrainArgs, argv: list[str]) -> None:
    config, run_dir = resolve(args, argv)
    # Checks the device, builds the model and, with --resume, restores the checkpoint.
    trainer = Trainer(config, run_dir, resume=args.resume)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_config(run_dir, config)
    print(f"run folder: {run_dir}  ({config.config}, {config.num_envs} envs on {config.device})")
    result = trainer.run(progress=args.progress)
    print(
        f"done: iteration {result.iteration}, {result.env_steps:,} env steps, "
        f"{result.steps_per_s:,.0f} env steps/s "
        f"(compile {result.compile_s:.1f} s, train {result.train_s:.1f} s)"
    )
    if config.export:
        print(f"policy: {run_dir / 'policy.onnx'}, {run_dir / 'policy.json'}")


if __name__ == "__main__":
    argv = sys.argv[1:]
    run(lambda args: main(args, argv), TrainArgs, description=__doc__, default=lambda: default_args(argv))
