"""What every script shares: parse typed arguments with tyro, turn user errors into one line."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TypeVar

import tyro

from qw_warp.errors import QwWarpError

Args = TypeVar("Args")


def run(main: Callable[[Args], object], args_type: type[Args], description: str | None = None) -> None:
    """Parse ``args_type`` from the command line and call ``main``.

    A :class:`QwWarpError` (bad input, missing model, absent device, corrupt checkpoint) is printed as
    ``error: <message>`` on stderr with exit status 2; tyro itself rejects unknown flags and values.
    """
    args = tyro.cli(args_type, description=description)
    try:
        main(args)
    except QwWarpError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
