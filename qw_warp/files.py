"""Writing files so that a crash never leaves a half-written one behind, and reading the JSON files a
user names on the command line into a clear error when they are missing or broken."""

from __future__ import annotations

import json
import os
import pathlib
import stat
from typing import Any

from qw_warp.errors import ConfigError


def write_atomically(path: pathlib.Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_json(path: pathlib.Path, data: Any) -> None:
    """``data`` as indented JSON text to ``path``, atomically; numpy scalars are written as numbers."""
    write_atomically(path, (json.dumps(data, indent=2, default=float) + "\n").encode())


def file_kind(mode: int) -> str:
    """What a file of ``mode`` (``os.stat``'s) is, for a message: ``"a folder"``, ``"a socket"``, ..."""
    kinds = (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    )
    return next((name for test, name in kinds if test(mode)), "not a regular file")


def read_json(path: pathlib.Path, what: str) -> Any:
    """The contents of the JSON file ``path``; ``ConfigError`` naming ``what`` (e.g. the flag that gave
    the path) if it is missing, unreadable, not a regular file (a FIFO or a device would be read
    forever) or not JSON (not UTF-8 text included)."""
    try:
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode):
            raise ConfigError(f"{what} {path} is {file_kind(mode)}, not a JSON file")
        return json.loads(path.read_text())
    except (OSError, UnicodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{what} {path}: {err}") from None
