"""Checks of what a user names on the command line, made before a script does any work or writes
anything: numbers, output folders and files, JSON inputs and policy folders.

Each raises ``ConfigError`` naming the flag (``--out``, ``RUN_DIR``, ...), which ``qw_warp.cli.run``
prints as one ``error:`` line with exit status 2. Nothing here creates a file that outlives the check,
and nothing imports JAX or Warp.
"""

from __future__ import annotations

import math
import os
import pathlib
import tempfile
from collections.abc import Sequence
from typing import Any

from configs.env import LEG_JOINTS, EnvConfig
from configs.serialize import from_dict
from configs.validation import Number
from qw_warp.errors import ConfigError
from qw_warp.files import read_json

POLICY_KEYS = (
    "format",
    "onnx",
    "training",
    "joint_names",
    "history_length",
    "control_rate_hz",
    "pd_rate_hz",
    "observation_terms",
    "command_layout",
)
"""Keys of ``policy.json`` that every reader of a policy folder relies on."""


def check_finite(
    value: object,
    flag: str,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> None:
    """Raise unless ``value`` is a finite number (an int with ``integer``) in ``[low, high]`` (a bound
    left out with ``low_open`` / ``high_open``): ``--vx must be a finite number in [-1, 1], got nan``."""
    Number(low=low, high=high, low_open=low_open, high_open=high_open, integer=integer).check(value, flag)


def _writable_folder(folder: pathlib.Path, path: pathlib.Path, flag: str) -> None:
    """Raise unless this process can create entries in ``folder`` (tried: permissions, read-only mounts
    and the privileges of root all decide), which is where ``path`` goes."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".write-check-", dir=folder))
    except OSError as err:
        raise ConfigError(f"{flag} {path}: {folder} is not writable ({err.strerror or err})") from None


def check_output_dir(path: pathlib.Path, flag: str) -> None:
    """Raise unless ``path`` is a folder this process can write in, or one it can create (nothing is
    created: the nearest existing folder above it must be writable)."""
    try:
        if path.exists() and not path.is_dir():
            raise ConfigError(f"{flag} {path} exists and is not a folder")
        existing = path.absolute()
        while not existing.exists():
            existing = existing.parent
    except OSError as err:
        raise ConfigError(f"{flag} {path}: {err.strerror or err}") from None
    if not existing.is_dir():
        raise ConfigError(f"{flag} {path}: {existing} is a file, not a folder")
    _writable_folder(existing, path, flag)


def check_output_file(path: pathlib.Path, flag: str) -> None:
    """Raise unless the file ``path`` can be written (atomically: a temporary file in its folder, then
    a rename), which needs its folder to exist and be writable; an existing file is replaced."""
    folder = path.absolute().parent
    if path.is_dir():
        raise ConfigError(f"{flag} {path} is a folder, not a file")
    if not folder.is_dir():
        raise ConfigError(f"{flag} {path}: the folder {folder} does not exist")
    _writable_folder(folder, path, flag)


def read_json_object(path: pathlib.Path, flag: str, what: str, keys: Sequence[str] = ()) -> dict[str, Any]:
    """The JSON object in ``path``, which must be ``what`` (e.g. ``"a report.json of
    scripts/evaluate.py"``) and hold every key of ``keys``.

    Raises:
        ConfigError: if the file is missing, unreadable, not JSON, not an object or lacks a key.
    """
    data = read_json(path, flag)
    if not isinstance(data, dict):
        raise ConfigError(
            f"{flag} {path} is not {what}: it holds a JSON {type(data).__name__}, not an object"
        )
    missing = [key for key in keys if key not in data]
    if missing:
        raise ConfigError(f"{flag} {path} is not {what}: it has no {', '.join(missing)}")
    return data


def check_policy_folder(path: pathlib.Path, flag: str) -> dict[str, Any]:
    """The ``policy.json`` of the policy folder ``path``, after checking the folder: ``policy.json`` is
    a JSON object with :data:`POLICY_KEYS`, the 12 leg joints of ``configs.env.LEG_JOINTS`` in their
    order, a history length >= 1 and an ``env_config`` of this version, and ``policy.onnx`` is a valid
    ONNX model whose ``history`` input takes that many frames.

    Raises:
        ConfigError: naming ``flag`` and what is wrong.
    """
    import onnx  # loads in about a second; only a policy check needs it

    from qw_warp.onnx_policy import METADATA_FILE, ONNX_FILE

    if not path.is_dir():
        raise ConfigError(
            f"{flag} {path} is not a folder (a policy folder holds {ONNX_FILE} and {METADATA_FILE})"
        )
    json_path, onnx_path = path / METADATA_FILE, path / ONNX_FILE
    for name in (ONNX_FILE, METADATA_FILE):
        if not (path / name).is_file():
            raise ConfigError(
                f"{flag} {path} has no {name}: a policy folder holds {ONNX_FILE} and {METADATA_FILE} "
                "(scripts/export_onnx.py writes them into a run folder)"
            )
    metadata = read_json_object(json_path, flag, "a policy.json of qw-warp's exporter", POLICY_KEYS)
    if metadata["joint_names"] != list(LEG_JOINTS):
        raise ConfigError(
            f"{flag} {json_path}: joint_names must be the {len(LEG_JOINTS)} leg joints "
            f"{', '.join(LEG_JOINTS)} in this order, got {metadata['joint_names']!r}"
        )
    check_finite(metadata["history_length"], f"{flag} {json_path}: history_length", 1, integer=True)
    if not isinstance(metadata.get("env_config"), dict) or not metadata["env_config"]:
        raise ConfigError(f"{flag} {json_path} has no env_config (the simulation to rebuild)")
    from_dict(EnvConfig, metadata["env_config"], where=f"{flag} {json_path} env_config")
    try:
        model = onnx.load(str(onnx_path))
        onnx.checker.check_model(model)
    except Exception as err:  # protobuf's DecodeError, onnx's ValidationError, OSError
        raise ConfigError(f"{flag} {onnx_path} is not a valid ONNX model ({type(err).__name__})") from None
    inputs = {i.name: [d.dim_value for d in i.type.tensor_type.shape.dim] for i in model.graph.input}
    if len(inputs.get("history", ())) != 3 or inputs["history"][1] != metadata["history_length"]:
        raise ConfigError(
            f"{flag} {onnx_path}: expected an input history [batch, {metadata['history_length']}, obs] "
            f"(policy.json's history_length), got {inputs}"
        )
    return metadata
