"""Errors a user can act on. The scripts print them as one line and exit with status 2."""

from __future__ import annotations

EXIT_STATUS = 2
"""Exit status of a script stopped by a ``QwWarpError``."""


def error_line(err: QwWarpError) -> str:
    """The one line a script prints for ``err`` (on stderr, then exits with :data:`EXIT_STATUS`)."""
    return f"error: {err}"


def exception_line(err: BaseException) -> str:
    """Any exception as one line: the message of a ``QwWarpError``, else its type and the first line of
    its message (for a loop that must report what stopped it)."""
    lines = str(err).strip().splitlines()
    if isinstance(err, QwWarpError):
        return lines[0] if lines else type(err).__name__
    return f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__


class QwWarpError(Exception):
    """Base of every error whose message tells the user what to change."""


class ConfigError(QwWarpError, ValueError):
    """An invalid configuration value, flag or override."""


class ModelError(QwWarpError):
    """The robot model is missing, or lacks a body, joint, actuator or geom we expect."""


class DeviceError(QwWarpError):
    """The requested compute device is not available."""


class SimulationError(QwWarpError):
    """The simulator ran out of its preallocated buffers (results would be silently wrong)."""


class CheckpointError(QwWarpError):
    """A checkpoint is missing, truncated, corrupt or from a different configuration."""


class DistributedError(QwWarpError):
    """A process of a run over several devices could not join the others, or one of them failed."""


class LoopError(QwWarpError):
    """A loop that drives the robot or a simulation stopped on an exception: the robot runner's (after
    it sent damping for a second) or the viewer's. The message says where and why."""
