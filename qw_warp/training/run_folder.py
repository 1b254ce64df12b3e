"""A training run's folder: its file names, its ``config.json``, its JSON-lines logs, and the check
that a folder named on the command line is one (the layout: ``qw_warp.training.train``).

A batch of runs trained in one process (``train_warp.py --runs``) is a folder holding ``batch.json``
(the runs, in batch order), the batch's ``checkpoints/`` and one run folder per run, laid out as a
single run's but for the checkpoints, which its parent holds.

Nothing here imports JAX or Warp, so that scripts check their input before they load either.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

from configs.serialize import from_dict, to_dict
from configs.train import TrainConfig
from configs.validation import validate
from qw_warp.errors import ConfigError
from qw_warp.files import read_json, write_json

CONFIG_FILE = "config.json"
CHECKPOINT_DIR = "checkpoints"
TENSORBOARD_DIR = "tb"
METRICS_FILE = "metrics.jsonl"
SESSIONS_FILE = "sessions.jsonl"
BATCH_FILE = "batch.json"
BATCH_FORMAT = "qw-warp batch 1"
MANIFEST = "checksums.json"
"""The SHA-256 manifest of a checkpoint's files, written last: a checkpoint without one is incomplete."""
SHIPPED_FILES = ("policy.json", "policy.onnx", "MODEL_CARD.md")
"""What a shipped policy folder holds (``scripts/ship_policy.py``)."""
RUN_LENGTH_FIELDS = ("iterations", "timesteps", "max_minutes", "checkpoint_every", "log_every", "export")
"""Fields a resumed run may change; every other field must equal the checkpoint's."""


def save_config(run_dir: pathlib.Path, config: TrainConfig) -> None:
    write_json(run_dir / CONFIG_FILE, to_dict(config))


def load_config(run_dir: pathlib.Path) -> TrainConfig:
    """The run's ``config.json``.

    Raises:
        ConfigError: if it is missing, unreadable or not a config of this version.
    """
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"{path} not found: {run_dir} is not a training run folder")
    return from_dict(TrainConfig, read_json(path, "run config"), where=str(path))


def read_jsonl(path: pathlib.Path) -> list[dict[str, Any]]:
    """The records of a JSON-lines log (empty if absent); a line cut short by a kill is skipped."""
    if not path.exists():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict):
            records.append(record)
    return records


def newest_checkpoint(checkpoints: pathlib.Path) -> int | None:
    """The iteration of the newest complete checkpoint (its :data:`MANIFEST` written) in the folder
    ``checkpoints``, or ``None``."""
    if not checkpoints.is_dir():
        return None
    complete = [int(p.name) for p in checkpoints.iterdir() if p.name.isdigit() and (p / MANIFEST).is_file()]
    return max(complete, default=None)


def check_new_run_folder(path: pathlib.Path, flag: str) -> None:
    """Raise unless ``path`` (named by ``flag``) can hold a new run: a folder to create, or an empty
    one. A run, a shipped policy and anything else already there would be overwritten or mixed in.
    """
    if (path / CONFIG_FILE).exists() or (path / BATCH_FILE).exists():
        raise ConfigError(f"{flag} {path} already holds a run; pass --resume or choose another folder")
    held = sorted(p.name for p in path.iterdir()) if path.is_dir() else []
    shipped = [name for name in SHIPPED_FILES if name in held]
    if shipped:
        raise ConfigError(
            f"{flag} {path} holds a shipped policy ({', '.join(shipped)}), which training would overwrite; "
            "choose a new folder"
        )
    if held:
        listed = ", ".join(held[:3]) + (", ..." if len(held) > 3 else "")
        raise ConfigError(
            f"{flag} {path} holds {listed}, which is no training run: a new run needs a new or empty folder"
        )


def check_run_folder(path: pathlib.Path, flag: str, needs_checkpoint: bool) -> TrainConfig:
    """The config of the run folder ``path`` (named by ``flag``), after checking that it is one.

    Args:
        path: the folder.
        flag: how the user named it (``--out``, ``RUN_DIR``), for the messages.
        needs_checkpoint: also require a complete checkpoint in ``checkpoints/`` (whether it is intact
            is checked when it is read).

    Raises:
        ConfigError: if ``path`` holds no ``config.json``, or one that is unreadable, from another
            version or out of range, or it has no checkpoint when one is needed.
    """
    if not (path / CONFIG_FILE).is_file():
        names = load_batch(path)
        if names:
            raise ConfigError(
                f"{flag} {path} is a batch of {len(names)} runs, not one run: name one of its runs "
                f"({', '.join(str(path / n) for n in names)})"
            )
        raise ConfigError(f"{flag} {path} is not a training run folder: it holds no {CONFIG_FILE}")
    config = load_config(path)
    try:
        validate(config)
    except ConfigError as err:
        raise ConfigError(f"{path / CONFIG_FILE}: {err}") from None
    checkpoints, _ = checkpoint_of(path)
    if needs_checkpoint and newest_checkpoint(checkpoints) is None:
        raise ConfigError(f"{flag} {path} has no checkpoint in {checkpoints} (none whose save completed)")
    return config


def save_batch(batch_dir: pathlib.Path, names: list[str]) -> None:
    """``batch.json``: the runs of the batch in ``batch_dir``, in batch order."""
    write_json(batch_dir / BATCH_FILE, {"format": BATCH_FORMAT, "runs": names})


def load_batch(batch_dir: pathlib.Path) -> list[str] | None:
    """The run names of the batch in ``batch_dir`` (``None`` if it holds no ``batch.json``).

    Raises:
        ConfigError: if ``batch.json`` is unreadable or of another format.
    """
    path = batch_dir / BATCH_FILE
    if not path.is_file():
        return None
    data = read_json(path, "batch file")
    names = data.get("runs") if isinstance(data, dict) else None
    if (
        not isinstance(data, dict)
        or data.get("format") != BATCH_FORMAT
        or not isinstance(names, list)
        or not names
        or not all(isinstance(n, str) and n for n in names)
        or len(set(names)) != len(names)
    ):
        raise ConfigError(f"{path} is not a {BATCH_FORMAT!r} file listing distinct run names")
    return names


def checkpoint_of(run_dir: pathlib.Path) -> tuple[pathlib.Path, int]:
    """Where the checkpoints of the run in ``run_dir`` are, and the run's index in them: its own
    ``checkpoints/`` (index 0), or its batch's, when ``run_dir`` is a run of the batch above it."""
    own = run_dir / CHECKPOINT_DIR
    if own.is_dir():
        return own, 0
    parent = run_dir.absolute().parent
    names = load_batch(parent) or []
    if run_dir.name in names:
        return parent / CHECKPOINT_DIR, names.index(run_dir.name)
    return own, 0
