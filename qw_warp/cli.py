"""What every script shares: parse typed arguments with tyro, keep the libraries quiet, turn user
errors into one line."""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import io
import logging
import os
import re
import sys
from collections.abc import Callable, Iterator
from typing import Annotated, Any, TypeVar

import tyro

from qw_warp.errors import EXIT_STATUS, ConfigError, QwWarpError, error_line

Args = TypeVar("Args")

VERBOSE_HELP = (
    "Show what the libraries print: Warp's banner, its module loads and CUDA driver warnings, and JAX's "
    "GPU probe (quiet by default)."
)


def run(
    main: Callable[[Args], object],
    args_type: type[Args],
    description: str | None = None,
    default: Callable[[], Args] | None = None,
) -> None:
    """Parse ``args_type`` (plus ``--verbose``) from the command line and call ``main``.

    A :class:`QwWarpError` (bad input, missing model, absent device, corrupt checkpoint), an unknown
    flag and a value tyro cannot parse are printed as one line ``error: <message>`` on stderr with exit
    status 2; ``--help`` prints the help and exits with 0. Unless ``--verbose`` is given, Warp, JAX and
    MuJoCo print nothing of their own (:func:`quiet_libraries`, :func:`mujoco_log`); MuJoCo writes no
    log file.

    Args:
        main: the script's body.
        args_type: the dataclass of its arguments.
        description: ``--help`` text.
        default: builds the default arguments (e.g. from a ``--config`` variant); may raise.
    """
    try:
        args, verbose = _parse(args_type, description, default)
        mujoco_log(console=verbose)
        if not verbose:
            quiet_libraries(getattr(args, "device", None))
        main(args)
    except QwWarpError as err:
        print(error_line(err), file=sys.stderr)
        raise SystemExit(EXIT_STATUS) from None


def _with_verbose(args_type: type[Args]) -> type:
    """``args_type`` with one more field, ``verbose``, so that ``--help`` lists it for every script."""
    flag = Annotated[bool, tyro.conf.FlagCreatePairsOff, tyro.conf.arg(help=VERBOSE_HELP)]
    return dataclasses.make_dataclass(
        args_type.__name__,
        [("verbose", flag, dataclasses.field(default=False))],
        bases=(args_type,),
        namespace={"__doc__": args_type.__doc__, "__module__": args_type.__module__},
        frozen=args_type.__dataclass_params__.frozen,
    )


def _fields(args: object, cls: type) -> dict[str, Any]:
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if f.init}


def parse(args_type: type[Args], argv: list[str], default: Args) -> Args:
    """``argv`` parsed as ``args_type`` on top of ``default`` (a script that parses its command line
    once more, on other defaults); ``ConfigError`` with tyro's message on one line for bad ones."""
    return _parse(args_type, None, lambda: default, argv)[0]


def _parse(
    args_type: type[Args],
    description: str | None,
    default: Callable[[], Args] | None,
    argv: list[str] | None = None,
) -> tuple[Args, bool]:
    """The arguments and ``--verbose``; ``ConfigError`` with tyro's message on one line for bad ones."""
    parsed_type = _with_verbose(args_type)
    defaults = tyro.MISSING_NONPROP if default is None else parsed_type(**_fields(default(), args_type))
    if {"-h", "--help"} & set(sys.argv[1:] if argv is None else argv):  # the help as tyro prints it
        tyro.cli(parsed_type, description=description, default=defaults, args=argv)
    captured = io.StringIO()
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100000"  # tyro wraps its messages to the terminal width
    try:
        with contextlib.redirect_stderr(captured):
            parsed, unknown = tyro.cli(
                parsed_type, description=description, default=defaults, args=argv, return_unknown_args=True
            )
    except SystemExit as exit_:
        if exit_.code:
            raise ConfigError(one_line(captured.getvalue())) from None
        raise
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns
    sys.stderr.write(captured.getvalue())  # tyro's warnings, if any
    if unknown:
        raise ConfigError(f"unknown option(s) {' '.join(unknown)}; see --help for the fields")
    return args_type(**_fields(parsed, args_type)), parsed.verbose


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def one_line(message: str) -> str:
    """tyro's error box as one line: the lines of its first section (the message itself, without the
    argument's help text and the pointer to ``--help``), box drawing removed."""
    lines = []
    for raw in _ANSI.sub("", message).splitlines():
        line = raw.strip()
        if line.startswith("╰"):
            break
        inner = line.strip("╭╮│").strip()
        if line.startswith("╭") or not inner:
            continue
        if set(inner) <= {"─"}:
            if lines:
                break
            continue
        lines.append(inner)
    return " ".join(lines).removeprefix("Error parsing ") or "invalid arguments; see --help"


def _cuda_driver_loads() -> bool:
    """Whether the CUDA driver library loads (Warp's ``wp.init()`` prints a warning when it does not)."""
    for name in ("nvcuda.dll",) if sys.platform == "win32" else ("libcuda.so", "libcuda.so.1"):
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


@contextlib.contextmanager
def _native_stderr_discarded() -> Iterator[None]:
    """File descriptor 2 to ``/dev/null``: what native code prints there is dropped."""
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def mujoco_log(console: bool) -> None:
    """MuJoCo's warnings (a diverged simulation, a full buffer) to the terminal only with ``console``,
    and never to a file: by default MuJoCo appends them to ``MUJOCO_LOG.TXT`` in the working folder. A
    script turns a warning that matters into its one ``error:`` line (``SimulationError``). Nothing to
    set where MuJoCo is not installed (a robot's computer)."""
    try:
        import mujoco  # here, not at the top: --help and parse errors need no MuJoCo
    except ImportError:
        return
    config = mujoco.MjLogConfig.get()
    config.logto_file = False
    config.logto_console = console
    config.set()


def quiet_libraries(device: str | None) -> None:
    """Keep the libraries' own output off the terminal, before any of them starts.

    * Warp: its banner and the ``Module ... load on device`` line of every kernel module (log level
      WARNING), and, where no CUDA driver loads, the warning its native library prints about that in
      ``wp.init()`` (Warp is initialised here with that output discarded; it only knows the CPU there).
    * JAX: ``JAX_PLATFORMS=cpu`` when ``device`` is ``cpu`` (also for the worker processes a script
      starts), so that JAX does not probe for a GPU, and its GPU-probe warnings filtered.
    """
    if device == "cpu":
        os.environ.setdefault("JAX_PLATFORMS", "cpu")
    logging.getLogger("jax._src.xla_bridge").setLevel(logging.ERROR)
    try:
        import warp as wp  # here, not at the top: --help and parse errors need no Warp
    except ImportError:  # a robot's computer runs deploy_g1.py without Warp: nothing of it to quiet
        return
    wp.config.log_level = wp.LOG_WARNING
    if not _cuda_driver_loads():
        with _native_stderr_discarded():
            wp.init()
