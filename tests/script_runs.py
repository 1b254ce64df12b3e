"""Running the scripts as a user does, in a subprocess, and reading their one-line errors."""

from __future__ import annotations

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"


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
    return {str(path.relative_to(folder)) for path in folder.rglob("*")}
