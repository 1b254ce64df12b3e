"""Where a measurement was taken: host, card, date, commit and command, for every benchmark's JSON."""

from __future__ import annotations

import datetime
import pathlib
import platform
import subprocess
import sys
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[1]


def machine(commit: str | None = None) -> dict[str, Any]:
    """Host, card (``nvidia-smi``, or ``cpu``), date and commit (``commit``, else git's) of the
    measurement."""
    import mujoco_warp as mjw
    import warp as wp

    try:
        card = subprocess.run(
            ["nvidia-smi", "--query-gpu=name,driver_version,memory.total", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        card = "cpu"
    if commit is None:
        try:
            head = subprocess.run(
                ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
            ).stdout.strip()
            dirty = subprocess.run(
                ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
            commit = head + ("+modified" if dirty else "")
        except (OSError, subprocess.CalledProcessError):
            commit = "unknown (no git checkout; pass --commit)"
    return {
        "host": platform.node(),
        "cpu": platform.processor() or platform.machine(),
        "card": card,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "commit": commit,
        "command": [sys.executable, *sys.argv],
        "mujoco_warp": mjw.__version__,
        "warp": wp.__version__,
    }
