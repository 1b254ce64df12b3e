"""Checks of what a user names on the command line, made before a script does any work or writes
anything: numbers, output folders and files, JSON inputs and policy folders.

Each raises ``ConfigError`` naming the flag (``--out``, ``RUN_DIR``, ...), which ``qw_warp.cli.run``
prints as one ``error:`` line with exit status 2. Nothing here creates a file that outlives the check,
and nothing imports JAX or Warp.
"""

from __future__ import annotations

import errno
import math
import os
import pathlib
import stat
import tempfile
from collections.abc import Sequence
from typing import Any

from configs.validation import Number
from qw_warp.errors import ConfigError
from qw_warp.files import file_kind, read_json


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


def _mode(path: pathlib.Path, shown: pathlib.Path, flag: str) -> int | None:
    """The file mode of ``path`` (symlinks followed), ``None`` where nothing is there (nor can be: a
    part of it is a file).

    Raises:
        ConfigError: for a path that is not valid UTF-8, a symlink loop, a dangling symlink, or a path
            that cannot be looked at (``shown`` is how the user named it).
    """
    try:
        os.fsencode(path).decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{flag} {shown!s}: the path is not valid UTF-8; name it in UTF-8") from None
    try:
        return os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        if os.path.lexists(path):
            raise ConfigError(
                f"{flag} {shown}: {path} is a dangling symlink (to {os.readlink(path)}, which does not exist)"
            ) from None
        return None
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise ConfigError(f"{flag} {shown}: {path} is a symlink loop") from None
        raise ConfigError(f"{flag} {shown}: {err.strerror or err}") from None


def _nearest_existing(path: pathlib.Path, flag: str) -> pathlib.Path:
    """The nearest folder at or above ``path`` that exists (each level checked as :func:`_mode` does)."""
    existing = path.absolute()
    while (mode := _mode(existing, path, flag)) is None:
        existing = existing.parent
    if not stat.S_ISDIR(mode):
        raise ConfigError(f"{flag} {path}: {existing} is a file, not a folder")
    return existing


def check_output_dir(path: pathlib.Path, flag: str) -> None:
    """Raise unless ``path`` is a folder this process can write in, or one it can create (nothing is
    created: the nearest existing folder above it must be writable). A path that is not valid UTF-8, a
    symlink loop, a dangling symlink and anything that exists but is not a folder are refused."""
    mode = _mode(path, path, flag)
    if mode is not None and not stat.S_ISDIR(mode):
        raise ConfigError(f"{flag} {path} exists and is not a folder (it is {file_kind(mode)})")
    _writable_folder(_nearest_existing(path, flag), path, flag)


def check_output_file(path: pathlib.Path, flag: str) -> None:
    """Raise unless the file ``path`` can be written (atomically: a temporary file in its folder, then
    a rename), which needs its folder to exist and be writable; an existing regular file is replaced.
    A path that is not valid UTF-8, a symlink loop, a dangling symlink, a folder, a device, a FIFO and a
    socket are refused: the rename would replace them."""
    mode = _mode(path, path, flag)
    if mode is not None and stat.S_ISDIR(mode):
        raise ConfigError(f"{flag} {path} is a folder, not a file")
    if mode is not None and not stat.S_ISREG(mode):
        raise ConfigError(f"{flag} {path} is {file_kind(mode)}, not a regular file: it would be replaced")
    folder = path.absolute().parent
    folder_mode = _mode(folder, path, flag)
    if folder_mode is None:
        raise ConfigError(f"{flag} {path}: the folder {folder} does not exist")
    if not stat.S_ISDIR(folder_mode):
        raise ConfigError(f"{flag} {path}: {folder} is {file_kind(folder_mode)}, not a folder")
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
