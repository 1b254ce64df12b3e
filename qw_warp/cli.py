"""What every script shares: parse typed arguments with tyro, turn user errors into one line."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TypeVar

import tyro

from qw_warp.errors import EXIT_STATUS, ConfigError, QwWarpError, error_line

Args = TypeVar("Args")


def run(
    main: Callable[[Args], object],
    args_type: type[Args],
    description: str | None = None,
    default: Callable[[], Args] | None = None,
) -> None:
    """Parse ``args_type`` from the command line and call ``main``.

    A :class:`QwWarpError` (bad input, missing model, absent device, corrupt checkpoint) and an unknown
    flag are printed as ``error: <message>`` on stderr with exit status 2; tyro itself reports values of
    the wrong type.

    Args:
        main: the script's body.
        args_type: the dataclass of its arguments.
        description: ``--help`` text.
        default: builds the default arguments (e.g. from a ``--config`` variant); may raise.
    """
    try:
        defaults = default() if default is not None else tyro.MISSING_NONPROP
        args, unknown = tyro.cli(
            args_type, description=description, default=defaults, return_unknown_args=True
        )
        if unknown:
            raise ConfigError(f"unknown option(s) {' '.join(unknown)}; see --help for the fields")
        main(args)
    except QwWarpError as err:
        print(error_line(err), file=sys.stderr)
        raise SystemExit(EXIT_STATUS) from None
