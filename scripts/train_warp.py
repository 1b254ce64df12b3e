"""Train a quiet G1 walking policy with PPO on MuJoCo Warp.

    python scripts/train_warp.py --num-envs 4096                       # GPU, the quiet variant
    python scripts/train_warp.py --device cpu --num-envs 8 --iterations 2
    python scripts/train_warp.py --config baseline --ppo.learning-rate 5e-4 --env.rewards.foot-slip -0.5
    python scripts/train_warp.py --resume --out runs/quiet --iterations 2000   # continue a run
    python scripts/train_warp.py --max-minutes 10 --out runs/quiet       # stop (and export) after 10 min
    python scripts/train_warp.py --num-gpus 2 --num-envs 8192           # 4096 worlds on each of 2 GPUs

Every field of ``configs.train.TrainConfig`` (and the nested ``--env.*`` and ``--ppo.*``) is a flag;
``--config`` picks the variant the env starts from. The resolved config is saved as
``RUN_DIR/config.json``. With ``--resume`` the run continues from its newest checkpoint with the saved
config; only the run length (``--iterations``/``--timesteps``/``--max-minutes``), logging and export
flags may change, and any other config flag is refused.

Every value is checked (``configs.validation``, ``Cluster.validate``, ``--out``) before anything is
written or the simulator is loaded: bad input stops with one ``error:`` line and exit status 2. A new
run's ``--out`` is a new or empty folder (never a shipped policy, nor anything else that is not this
run); a resumed run's is its own, and it must ask for more iterations than its newest checkpoint has.

Several GPUs (``qw_warp.training.distributed``): ``--num-gpus N`` starts one worker process per GPU of this
host, each simulating ``num_envs / N`` worlds, and averages the PPO gradients over them; the run
equals the one-GPU run with the same ``--num-envs`` and ``--seed`` up to float rounding, and writes one
run folder. Over several hosts, every host runs the same command with ``--coordinator HOST:PORT``
(process 0's host), ``--num-processes`` (all GPUs of the run) and ``--process-id`` (the id of this
host's first GPU: 0, N, 2N, ...).
"""

from __future__ import annotations

import dataclasses
import datetime
import pathlib
import sys
from collections.abc import Sequence

from configs.train import TrainConfig
from configs.validation import validate
from configs.variants import VARIANTS
from qw_warp.agents.ppo import validate_config
from qw_warp.checks import check_output_dir
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.training.distributed import Cluster, fail_fast, free_port, initialize, launch, worker_devices
from qw_warp.training.run_folder import (
    CHECKPOINT_DIR,
    RUN_LENGTH_FIELDS,
    check_new_run_folder,
    check_run_folder,
    newest_checkpoint,
    save_config,
)

DEVICES = ("cuda", "cpu")
CLUSTER_FLAGS = ("num-gpus", "num-processes", "process-id", "coordinator", "out")
"""Flags the launcher sets itself for each worker it starts."""


@dataclasses.dataclass(frozen=True)
class TrainArgs(TrainConfig):
    out: str | None = None
    """Run folder (default: runs/<config>-<date>-<time>): a new or empty folder, or with --resume the
    run's own."""
    resume: bool = False
    """Continue the run in --out from its newest checkpoint."""
    progress: bool = True
    """Show the progress bar (a line with the per-term rewards is printed every --log-every either way)."""
    num_gpus: int = 1
    """GPUs of this host to train on, one worker process each; --num-envs is split evenly over all GPUs
    of the run. With --device cpu: CPU worker processes (for testing)."""
    num_processes: int | None = None
    """GPUs (processes) of the whole run over several hosts (default: --num-gpus, one host)."""
    process_id: int = 0
    """Over several hosts: the process id of this host's first GPU (0 on the coordinator's host)."""
    coordinator: str | None = None
    """Over several hosts: HOST:PORT of process 0, the same on every host (one host: chosen itself)."""


def _flag_value(argv: list[str], name: str) -> str | None:
    """The value of ``--name VALUE`` or ``--name=VALUE`` in ``argv`` (the last one wins)."""
    value = None
    for i, token in enumerate(argv):
        if token == f"--{name}" and i + 1 < len(argv):
            value = argv[i + 1]
        elif token.startswith(f"--{name}="):
            value = token.split("=", 1)[1]
    return value


def config_flags(argv: list[str]) -> dict[str, str]:
    """The ``TrainConfig`` field that each flag of ``argv`` sets, by flag as typed (``--ppo.gamma``:
    ``ppo``, ``--no-export``: ``export``); flags of ``TrainArgs`` alone (``--out``) are left out."""
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    named = {}
    for flag in (token.split("=", 1)[0] for token in argv if token.startswith("--")):
        first = flag[2:].split(".", 1)[0].replace("-", "_")
        field = first if first in fields else first.removeprefix("no_")
        if field in fields:
            named[flag] = field
    return named


def _without_flags(argv: list[str], names: Sequence[str]) -> list[str]:
    """``argv`` less every ``--name VALUE`` and ``--name=VALUE`` of ``names``."""
    kept, skip = [], False
    for token in argv:
        if skip:
            skip = False
        elif token in {f"--{name}" for name in names}:
            skip = True
        elif not any(token.startswith(f"--{name}=") for name in names):
            kept.append(token)
    return kept


def default_args(argv: list[str]) -> TrainArgs:
    """Defaults of the chosen ``--config`` variant (validated here, so errors are one line)."""
    name = _flag_value(argv, "config") or "quiet"
    if name not in VARIANTS:
        raise ConfigError(f"unknown --config {name!r}; expected one of {', '.join(VARIANTS)}")
    device = _flag_value(argv, "device")
    if device is not None and device not in DEVICES:
        raise ConfigError(f"unknown --device {device!r}; expected one of {', '.join(DEVICES)}")
    return TrainArgs(config=name, env=VARIANTS[name]())


def cluster_of(args: TrainArgs) -> Cluster:
    return Cluster(
        num_local=args.num_gpus,
        num_processes=args.num_gpus if args.num_processes is None else args.num_processes,
        first_process=args.process_id,
        coordinator=args.coordinator,
    )


def resolve(args: TrainArgs, argv: list[str]) -> tuple[TrainConfig, pathlib.Path, Cluster]:
    """The run's config, folder and processes, with every check done before anything is written.

    The folder is checked only on the host of process 0, which alone writes it (and has the
    checkpoints); with ``--resume`` every host reads its ``config.json``.
    """
    cluster = cluster_of(args)
    config = TrainConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)})
    if args.resume:
        if args.out is None:
            raise ConfigError("--resume needs --out RUN_DIR, the run to continue")
        flags = config_flags(argv)
        fixed = [flag for flag, field in flags.items() if field not in RUN_LENGTH_FIELDS]
        if fixed:
            allowed = ", ".join("--" + f.replace("_", "-") for f in RUN_LENGTH_FIELDS)
            raise ConfigError(
                f"--resume continues with the run's saved config and cannot honour {', '.join(fixed)} "
                f"(only {allowed} may change; start a new run to change the rest)"
            )
        run_dir = pathlib.Path(args.out)
        if cluster.writes:
            check_output_dir(run_dir, "--out")
        saved = check_run_folder(run_dir, "--out", needs_checkpoint=cluster.writes)
        changes = {field: getattr(config, field) for field in set(flags.values())}
        config = dataclasses.replace(saved, **changes)
        reached = newest_checkpoint(run_dir / CHECKPOINT_DIR) if cluster.writes else None
        if reached is not None and reached >= config.total_iterations():
            raise ConfigError(
                f"--out {run_dir} is at iteration {reached} already and would train to "
                f"{config.total_iterations()}: ask for more with --iterations (or --timesteps)"
            )
    else:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        run_dir = pathlib.Path(args.out or f"runs/{config.config}-{stamp}")
        if cluster.writes:
            check_output_dir(run_dir, "--out")
            check_new_run_folder(run_dir, "--out")
    validate(config)
    validate_config(config.ppo)
    cluster.validate(config.num_envs)
    return config, run_dir, cluster


def launch_workers(cluster: Cluster, config: TrainConfig, run_dir: pathlib.Path, argv: list[str]) -> None:
    """Start this host's ``--num-gpus`` workers: this script again, one process (and GPU) each."""
    coordinator = cluster.coordinator or f"localhost:{free_port()}"
    common = [sys.executable, str(pathlib.Path(__file__).resolve()), *_without_flags(argv, CLUSTER_FLAGS)]
    commands = [
        [
            *common,
            *("--out", str(run_dir), "--num-gpus", "1", "--coordinator", coordinator),
            *("--num-processes", str(cluster.num_processes), "--process-id", str(cluster.first_process + i)),
        ]
        for i in range(cluster.num_local)
    ]
    launch(commands, worker_devices(cluster.num_local, config.device))


def main(args: TrainArgs, argv: list[str]) -> None:
    config, run_dir, cluster = resolve(args, argv)
    if cluster.num_local > 1:
        launch_workers(cluster, config, run_dir, argv)
        return
    # Imported once the input is checked: bad input is refused without the seconds it takes to load.
    from qw_warp.training.train import Trainer

    with fail_fast(cluster):
        initialize(cluster, config.device)
        # Checks the device, builds the model and, with --resume, restores the checkpoint.
        trainer = Trainer(config, run_dir, resume=args.resume)
        if trainer.is_main:
            run_dir.mkdir(parents=True, exist_ok=True)
            save_config(run_dir, config)
            where = (
                config.device if cluster.num_processes == 1 else f"{cluster.num_processes} x {config.device}"
            )
            print(f"run folder: {run_dir}  ({config.config}, {config.num_envs} envs on {where})")
        result = trainer.run(progress=args.progress)
    if not trainer.is_main:
        return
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
