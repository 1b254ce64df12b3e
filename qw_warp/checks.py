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

from configs.validation import Number
from qw_warp.errors import ConfigError
from qw_warp.files import read_json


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
