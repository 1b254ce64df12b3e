"""Writing files so that a crash never leaves a half-written one behind, and reading the JSON files a
user names on the command line into a clear error when they are missing or broken."""

from __future__ import annotations

import json
import os
import pathlib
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


def read_json(path: pathlib.Path, what: str) -> Any:
    """The contents of the JSON file ``path``; ``ConfigError`` naming ``what`` (e.g. the flag that gave
    the path) if it is missing, unreadable or not JSON (not UTF-8 text included)."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{what} {path}: {err}") from None
