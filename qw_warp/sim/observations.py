"""What the policy and the critic see (paper Eq. 3 and Section 2.2): the observation terms, their
scales and noise, the history of ``observations.history_length`` frames (oldest first) and the
privileged observation, computed by ``kernels.observations.compute_observations`` after the physics of
each control step."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import warp as wp

from configs.env import EnvConfig
from qw_warp.kernels.episode import increment_counter
from qw_warp.kernels.observations import (
    compute_observations,
    observation_terms,
    privileged_terms,
    term_slices,
    terms_size,
)

if TYPE_CHECKING:
    from qw_warp.sim.env import QuietWalkEnv


class ObservationManager:
    """The observation layout and the history buffer of ``num_envs`` worlds.

    Attributes:
        history: ``[B, H, n_obs]`` the policy observations of the last ``H`` control steps.
    """

    STATE = ("history",)
    """Buffers a checkpoint keeps."""

    def __init__(self, config: EnvConfig, num_envs: int):
        obs = config.observations
        self.config = config
        self.history_length = obs.history_length
        self.terms = observation_terms(config.gait.clock)
        """``(name, size)`` of every term of o_t, in order."""
        self.privileged = privileged_terms(config.gait.clock)
        self.num_obs = terms_size(self.terms)
        self.num_privileged = terms_size(self.privileged)
        self.obs_scales = wp.array(
            np.asarray([obs.ang_vel_scale, obs.joint_pos_scale, obs.joint_vel_scale], dtype=np.float32),
            dtype=float,
        )
        self.command_scale = wp.array(np.asarray(obs.command_scale, dtype=np.float32), dtype=float)
        noise = [obs.ang_vel_noise, obs.gravity_noise, obs.joint_pos_noise, obs.joint_vel_noise]
        self.noise_levels = wp.array(
            np.asarray(noise if obs.noise else [0.0] * 4, dtype=np.float32), dtype=float
        )
        self.history = wp.zeros((num_envs, self.history_length, self.num_obs), dtype=float)

    def privileged_slices(self) -> dict[str, slice]:
        """Where each part of the privileged observation lies (``kernels.observations``)."""
        return term_slices(self.privileged)

    def command_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """``[num_obs]`` and ``[num_privileged]`` bools marking the command c_cmd (Eq. 3) in the policy
        observation and in the privileged one (whose first part is the noise-free policy observation)."""
        command = term_slices(self.terms)["command"]
        policy = np.zeros(self.num_obs, dtype=bool)
        policy[command] = True
        privileged = np.zeros(self.num_privileged, dtype=bool)
        privileged[: self.num_obs] = policy
        return policy, privileged

    def observe(
        self,
        env: QuietWalkEnv,
        obs: wp.array,
        privileged: wp.array,
        history: wp.array,
        base_velocity: wp.array,
    ) -> None:
        """Step 5 of the control step: o_t with its noise, the shifted history, the privileged
        observation and the base velocity the estimator learns; then the next step of the random
        streams' counter."""
        d, gait = env.d, self.config.gait
        wp.launch(
            compute_observations,
            dim=env.num_envs,
            inputs=[
                env.world_seed,
                env.world_index,
                env.leg_qpos_adr,
                env.leg_dof_adr,
                env.leg_stand,
                self.obs_scales,
                self.command_scale,
                self.noise_levels,
                env.rng_counter,
                int(gait.clock),
                gait.period_s,
                env.control_dt,
                d.qpos,
                d.qvel,
                env.action,
                env.command_manager.command,
                env.foot_height,
                env.corner_vel,
                env.foot_force,
                env.in_contact,
                env.air_time,
                env.event_manager.friction,
                env.event_manager.added_mass,
                env.episode_step,
                env.fresh,
            ],
            outputs=[obs, privileged, self.history, base_velocity],
        )
        wp.copy(history, self.history)
        wp.launch(increment_counter, dim=1, inputs=[env.rng_counter])
