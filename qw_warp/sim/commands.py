"""The commands and K: what every world is asked to do (paper Section 2.1, the command c_cmd of Eq. 3).

Each world holds ``command[w] = (vx, vy, yaw rate, base height, K)``: velocities in m/s and rad/s in
the base's heading frame, height in m, K the quietness in [0, 1] that scales Eq. 12. Commands are
drawn at a world's reset (``kernels.episode.reset_worlds``) and redrawn every
``commands.resample_interval_s`` within its episode (``kernels.episode.advance_episode``), from the
configured ranges, standing still with ``commands.standing_probability``. K is drawn once per episode
and held: uniformly from the world's ``k_range`` or fixed (``NoisePenaltyConfig.k_mode``), where
``k_range`` is the run's configured range until the trainer's K curriculum narrows it
(:meth:`CommandManager.set_k_level`). How K is drawn may differ between the runs of a batch, so
``k_range`` is per world; the motion-command ranges are shared.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import warp as wp

from configs.env import EnvConfig
from qw_warp.errors import ConfigError


class CommandManager:
    """The command buffer of the worlds of ``configs`` (one per run, ``worlds_per_run`` worlds each) and
    the ranges it is drawn from (on the Warp device).

    Attributes:
        command: ``[B, 5]`` the current command of every world.
        command_ranges: ``[4, 2]`` (low, high) of vx, vy, yaw rate and base height.
        k_range: ``[B]`` vec2, the K range each world draws from at its following resets.
    """

    STATE = ("command",)
    """Buffers a checkpoint keeps (the ranges follow from the config and the K level)."""

    def __init__(self, configs: Sequence[EnvConfig], worlds_per_run: int, control_dt: float, device: Any):
        commands = configs[0].commands
        self.configs = tuple(configs)
        self.worlds_per_run = worlds_per_run
        num_envs = len(self.configs) * worlds_per_run
        self.device = device
        self.standing_probability = commands.standing_probability
        self.resample_steps = max(1, int(round(commands.resample_interval_s / control_dt)))
        """Control steps between redraws within an episode."""
        self.command = wp.zeros((num_envs, 5), dtype=float)
        self.command_ranges = wp.array(
            np.asarray([commands.vx, commands.vy, commands.yaw_rate, commands.base_height], dtype=np.float32),
            dtype=float,
        )
        self._k_ranges = np.zeros((num_envs, 2), dtype=np.float32)
        self.k_range = wp.zeros(num_envs, dtype=wp.vec2)
        self.set_k_level(1.0)

    def set_k_level(self, level: float, run: int | None = None) -> None:
        """Sample K from ``level`` (in [0, 1]) of the configured range at the following resets of run
        ``run``'s worlds (``None``: every run's).

        Uniform: K ~ U[k_min, k_min + level (k_max - k_min)]; fixed: K = level k_fixed (see
        ``NoisePenaltyConfig.k_curriculum``). Worlds keep their K until their episode ends. Call it
        between control steps, not while a rollout runs (the step reads the range from the device).
        """
        if not 0.0 <= level <= 1.0:
            raise ConfigError(f"the K level must lie in [0, 1], got {level}")
        runs = range(len(self.configs)) if run is None else (run,)
        for r in runs:
            pen = self.configs[r].noise_penalty
            if pen.k_mode == "uniform":
                k_range = (pen.k_min, pen.k_min + level * (pen.k_max - pen.k_min))
            else:
                k_range = (level * pen.k_fixed, level * pen.k_fixed)
            self._k_ranges[r * self.worlds_per_run : (r + 1) * self.worlds_per_run] = k_range
        self.k_range.assign(self._k_ranges)
        wp.synchronize_device(self.device)

    def checked(self, commands: np.ndarray) -> np.ndarray:
        """``commands`` as the ``[B, 5]`` float32 array a reset gives the worlds.

        Raises:
            ConfigError: if the shape differs or a value is not finite.
        """
        commands = np.asarray(commands, dtype=np.float32)
        n = self.command.shape[0]
        if commands.shape != (n, 5) or not np.all(np.isfinite(commands)):
            raise ConfigError(f"reset commands must be {n} x 5 finite values, got shape {commands.shape}")
        return commands
