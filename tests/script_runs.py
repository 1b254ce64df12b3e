"""Running the scripts as a user does, in a subprocess, and reading their one-line errors."""

from __future__ import annotations

import hashlib
import importlib.util
import os
import pathlib
import stat
import subprocess
import sys
import types

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"


def import_script(name: str) -> types.ModuleType:
    """``scripts/<name>.py`` imported as the module ``name``, for tests of its functions."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def run(*args: str | pathlib.Path, cwd: pathlib.Path) -> subprocess.CompletedProcess[str]:
    """``python ARGS...`` in ``cwd``, its output captured."""
    return subprocess.run(
        [sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def error_line(result: subprocess.CompletedProcess[str]) -> str:
    """The one ``error:`` line of a run stopped by bad input (exit status 2, no traceback)."""
    assert result.returncode == 2, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    return lines[0]


def tree(folder: pathlib.Path) -> set[str]:
    """Every file and folder under ``folder``, as paths relative to it."""
    return set(contents(folder))


def contents(folder: pathlib.Path) -> dict[str, str]:
    """Every entry under ``folder`` (symlinks not followed), as paths relative to it, with what it is:
    a regular file's SHA-256, a symlink's target, or its kind (folder, FIFO, socket)."""
    entries = {}
    for top, folders, files in os.walk(folder):
        for name in folders + files:
            path = pathlib.Path(top) / name
            mode = path.lstat().st_mode
            if stat.S_ISLNK(mode):
                what = f"-> {os.readlink(path)}"
            elif stat.S_ISREG(mode):
                what = hashlib.sha256(path.read_bytes()).hexdigest()
            else:
                what = stat.filemode(mode)[0]
            entries[str(path.relative_to(folder))] = what
    return entries
