"""Train quiet G1 walking policies with PPO on MuJoCo Warp: one run, or a batch of runs in one process.

    python scripts/train_warp.py --runs quiet:0 quiet:1 baseline:0 baseline:1 ablation:0 ablation:1 \
        --num-envs 4096 --timesteps 100000000 --out runs/comparison   # the paper's comparison, one batch
    python scripts/train_warp.py --num-envs 4096                       # GPU, one run of the quiet variant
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

``--runs`` trains several runs in one process, on one physics batch of ``R x --num-envs`` worlds with
one compiled iteration (``qw_warp.training.train``): each entry is ``[NAME=]VARIANT:SEED[:ramp=N]``
(``configs.runs``), and the runs share every other flag. ``--out`` then holds ``batch.json``, the
batch's ``checkpoints/`` and one run folder per run (``--out/NAME``), which ``evaluate.py``,
``ship_policy.py``, ``export_onnx.py`` and TensorBoard read as any run folder. ``--resume --out DIR``
continues every run of the batch.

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

from configs.runs import parse_run_entries
from configs.train import TrainConfig
from configs.validation import validate
from configs.variants import VARIANTS
from qw_warp.agents.ppo import validate_config
from qw_warp.checks import check_output_dir
from qw_warp.cli import parse, run
from qw_warp.errors import ConfigError
from qw_warp.training.batch import Run, check_batch
from qw_warp.training.distributed import Cluster, fail_fast, free_port, initialize, launch, worker_devices
from qw_warp.training.run_folder import (
    CHECKPOINT_DIR,
    RUN_LENGTH_FIELDS,
    check_new_run_folder,
    check_run_folder,
    load_batch,
    newest_checkpoint,
    save_batch,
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
    runs: tuple[str, ...] = ()
    """Train a batch of runs in one process: entries [NAME=]VARIANT:SEED[:ramp=N] (e.g. quiet:0
    baseline:0 ablation:0), each --num-envs worlds, sharing every other flag; --out then holds one
    folder per run."""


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


def _train_config(args: TrainArgs) -> TrainConfig:
    return TrainConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)})


@dataclasses.dataclass(frozen=True)
class Resolved:
    """What the command trains: its runs (one, or a batch), the folder they live in and the batch's
    checkpoints, and its processes."""

    runs: list[Run]
    out: pathlib.Path
    checkpoint_dir: pathlib.Path
    cluster: Cluster
    batch: bool
    """Whether ``out`` holds a batch (``--runs``: ``batch.json`` and one folder per run)."""


def _resume_changes(argv: list[str]) -> set[str]:
    """The run-length fields that ``argv`` changes on ``--resume``; any other config flag is refused."""
    flags = config_flags(argv)
    fixed = [flag for flag, field in flags.items() if field not in RUN_LENGTH_FIELDS]
    if fixed:
        allowed = ", ".join("--" + f.replace("_", "-") for f in RUN_LENGTH_FIELDS)
        raise ConfigError(
            f"--resume continues with the run's saved config and cannot honour {', '.join(fixed)} "
            f"(only {allowed} may change; start a new run to change the rest)"
        )
    return set(flags.values())


def batch_runs(args: TrainArgs, argv: list[str], out: pathlib.Path) -> list[Run]:
    """The runs of ``--runs``: each entry's variant with every flag of ``argv`` on top, its seed and
    its ramp (``configs.runs``), in ``out/NAME``."""
    given = {field for field in config_flags(argv).values() if field in ("config", "seed")}
    if given:
        raise ConfigError(f"--runs names each run's variant and seed; drop --{' and --'.join(sorted(given))}")
    entries = parse_run_entries(args.runs)
    parsed = {v: parse(TrainArgs, argv, default_args(["--config", v])) for v in {e.variant for e in entries}}
    runs = []
    for entry in entries:
        config = dataclasses.replace(
            _train_config(parsed[entry.variant]), config=entry.variant, seed=entry.seed
        )
        if entry.scale_ramp_iterations is not None:
            penalty = dataclasses.replace(
                config.env.noise_penalty, scale_ramp_iterations=entry.scale_ramp_iterations
            )
            config = dataclasses.replace(config, env=dataclasses.replace(config.env, noise_penalty=penalty))
        runs.append(Run(entry.name, config, out / entry.name))
    return runs


def resolve(args: TrainArgs, argv: list[str]) -> Resolved:
    """The runs, their folders and processes, with every check done before anything is written.

    The folder is checked only on the host of process 0, which alone writes it (and has the
    checkpoints); with ``--resume`` every host reads the saved configs.
    """
    cluster = cluster_of(args)
    config = _train_config(args)
    if args.resume:
        if args.out is None:
            raise ConfigError("--resume needs --out RUN_DIR, the run to continue")
        out = pathlib.Path(args.out)
        changes = {field: getattr(config, field) for field in _resume_changes(argv)}
        if cluster.writes:
            check_output_dir(out, "--out")
        names = load_batch(out)
        if names is None:
            if args.runs:
                raise ConfigError(f"--out {out} holds one run, not a batch: resume it without --runs")
            saved = check_run_folder(out, "--out", needs_checkpoint=cluster.writes)
            runs = [Run(saved.config, dataclasses.replace(saved, **changes), out)]
            checkpoint_dir, batch = out / CHECKPOINT_DIR, False
        else:
            if args.runs:
                asked = [e.name for e in parse_run_entries(args.runs)]
                if asked != names:
                    raise ConfigError(
                        f"--runs {' '.join(asked)} differs from the runs of the batch in {out} "
                        f"({' '.join(names)}); resume it without --runs, or with the same runs"
                    )
            runs = []
            for name in names:
                saved = check_run_folder(out / name, "--out", needs_checkpoint=cluster.writes)
                runs.append(Run(name, dataclasses.replace(saved, **changes), out / name))
            checkpoint_dir, batch = out / CHECKPOINT_DIR, True
        reached = newest_checkpoint(checkpoint_dir) if cluster.writes else None
        total = runs[0].config.total_iterations()
        if reached is not None and reached >= total:
            raise ConfigError(
                f"--out {out} is at iteration {reached} already and would train to {total}: ask for more "
                "with --iterations (or --timesteps)"
            )
    else:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        batch = bool(args.runs)
        out = pathlib.Path(args.out or f"runs/{'batch' if batch else config.config}-{stamp}")
        if cluster.writes:
            check_output_dir(out, "--out")
            check_new_run_folder(out, "--out")
        runs = batch_runs(args, argv, out) if batch else [Run(config.config, config, out)]
        checkpoint_dir = out / CHECKPOINT_DIR
    for member in runs:
        validate(member.config)
    validate_config(runs[0].config.ppo)
    check_batch(runs)
    cluster.validate(runs[0].config.num_envs)
    return Resolved(runs, out, checkpoint_dir, cluster, batch)


def launch_workers(resolved: Resolved, argv: list[str]) -> None:
    """Start this host's ``--num-gpus`` workers: this script again, one process (and GPU) each."""
    cluster = resolved.cluster
    coordinator = cluster.coordinator or f"localhost:{free_port()}"
    common = [sys.executable, str(pathlib.Path(__file__).resolve()), *_without_flags(argv, CLUSTER_FLAGS)]
    commands = [
        [
            *common,
            *("--out", str(resolved.out), "--num-gpus", "1", "--coordinator", coordinator),
            *("--num-processes", str(cluster.num_processes), "--process-id", str(cluster.first_process + i)),
        ]
        for i in range(cluster.num_local)
    ]
    launch(commands, worker_devices(cluster.num_local, resolved.runs[0].config.device))


def main(args: TrainArgs, argv: list[str]) -> None:
    resolved = resolve(args, argv)
    cluster, runs = resolved.cluster, resolved.runs
    config = runs[0].config
    if cluster.num_local > 1:
        launch_workers(resolved, argv)
        return
    # Imported once the input is checked: bad input is refused without the seconds it takes to load.
    from qw_warp.training.train import Trainer

    with fail_fast(cluster):
        initialize(cluster, config.device)
        # Checks the device, builds the model and, with --resume, restores the checkpoint.
        trainer = Trainer(runs, resolved.checkpoint_dir, resume=args.resume)
        if trainer.is_main:
            for member in runs:
                member.run_dir.mkdir(parents=True, exist_ok=True)
                save_config(member.run_dir, member.config)
            if resolved.batch:
                save_batch(resolved.out, [run.name for run in runs])
            where = (
                config.device if cluster.num_processes == 1 else f"{cluster.num_processes} x {config.device}"
            )
            what = ", ".join(member.name for member in runs) if resolved.batch else config.config
            envs = f"{config.num_envs} envs" + (" per run" if resolved.batch else "")
            print(f"run folder: {resolved.out}  ({what}, {envs} on {where})")
        result = trainer.run(progress=args.progress)
    if not trainer.is_main:
        return
    print(
        f"done: iteration {result.iteration}, {result.env_steps:,} env steps"
        + (f" per run ({len(runs)} runs)" if resolved.batch else "")
        + f", {result.steps_per_s:,.0f} env steps/s "
        f"(compile {result.compile_s:.1f} s, train {result.train_s:.1f} s)"
    )
    if config.export:
        for member in runs:
            print(f"policy: {member.run_dir / 'policy.onnx'}, {member.run_dir / 'policy.json'}")


if __name__ == "__main__":
    argv = sys.argv[1:]
    run(lambda args: main(args, argv), TrainArgs, description=__doc__, default=lambda: default_args(argv))
