"""Pushes and domain randomisation (paper Section 2.4): what happens to a world that it did not ask for.

At a world's reset (``kernels.episode.reset_worlds``) its feet's friction is drawn from
``randomization.friction_range`` and a mass from ``randomization.added_mass_range`` (kg) is added to the
pelvis; within an episode (``kernels.episode.advance_episode``) the pelvis is pushed every
``randomization.push_interval_s`` by a force (N, world frame) held for a duration drawn from
``push_duration_s``, or kicked by a velocity change (m/s). An evaluation pushes with
:meth:`EventManager.set_base_force` instead.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import warp as wp

from configs.env import EnvConfig
from qw_warp.errors import ConfigError
from qw_warp.sim.model import RobotLayout


class EventManager:
    """Per-world push timers and randomised parameters of ``num_envs`` worlds (on the Warp device).

    Attributes:
        push_timer, push_left: ``[B]`` control steps to the next push, and left of the current one.
        push_vector: ``[B]`` vec3, the current push's force (N) or velocity change (m/s), world frame.
        friction, added_mass: ``[B]`` this episode's sole friction and added pelvis mass (kg), which
            the privileged observation also carries.
    """

    STATE = ("push_timer", "push_left", "push_vector", "friction", "added_mass")
    """Buffers a checkpoint keeps."""

    def __init__(
        self,
        config: EnvConfig,
        mj_model: mujoco.MjModel,
        layout: RobotLayout,
        num_envs: int,
        control_dt: float,
    ):
        rnd = config.randomization
        self.config = config
        self.layout = layout
        self.base_mass0 = float(mj_model.body_mass[layout.base_body])
        """The pelvis's mass (kg) without the added mass, and the subtree masses it is part of."""
        self.base_subtreemass0 = float(mj_model.body_subtreemass[layout.base_body])
        self.world_subtreemass0 = float(mj_model.body_subtreemass[0])
        self.push_interval_steps = max(1, int(round(rnd.push_interval_s / control_dt)))
        self.push_duration_steps = wp.vec2i(
            *(int(round(seconds / control_dt)) for seconds in rnd.push_duration_s)
        )
        zeros = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype)  # noqa: E731
        self.push_timer = zeros(num_envs, dtype=int)
        self.push_left = zeros(num_envs, dtype=int)
        self.push_vector = zeros(num_envs, dtype=wp.vec3)
        self.friction = zeros(num_envs)
        self.added_mass = zeros(num_envs)

    def set_base_force(self, d: Any, force: np.ndarray) -> None:
        """Apply ``force`` ``[B, 3]`` (N, world frame) at the pelvis of every world of ``d`` (MuJoCo Warp's
        ``Data``) from the next control step on, until set again (zeros to stop) or a world resets. For
        an evaluation's pushes, with ``randomization.push`` off (the env's own pushes would overwrite it)."""
        force = np.asarray(force, dtype=np.float32)
        num_envs = self.friction.shape[0]
        if force.shape != (num_envs, 3):
            raise ConfigError(f"the base force must be {num_envs} x 3, got shape {force.shape}")
        applied = d.xfrc_applied.numpy()
        applied[:, self.layout.base_body, :3] = force
        applied[:, self.layout.base_body, 3:] = 0.0
        d.xfrc_applied.assign(applied)
