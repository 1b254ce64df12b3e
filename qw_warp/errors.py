"""Errors a user can act on. The scripts print them as one line and exit with status 2."""

from __future__ import annotations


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
