"""Rewards and termination (paper Table 1 and Eq. 12): every term of ``kernels.rewards.REWARD_TERMS``
with its scale from ``configs.env.RewardConfig``, Eq. 12's share of the moment (its scale ramp), and the
rule that ends an episode (a fall, a non-finite state, a lost contact or constraint, or the time limit),
computed by ``kernels.rewards.compute_rewards`` after the physics of each control step."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco_warp as mjw
import numpy as np
import warp as wp

from configs.env import EnvConfig
from qw_warp.errors import ConfigError
from qw_warp.kernels.rewards import REWARD_TERMS, compute_rewards
from qw_warp.sim.model import RobotLayout

if TYPE_CHECKING:
    from qw_warp.sim.env import QuietWalkEnv

SERIOUS_OVERFLOW = int(
    mjw.OverflowType.NEFC
    | mjw.OverflowType.NJMAX_NNZ
    | mjw.OverflowType.BROADPHASE
    | mjw.OverflowType.NARROWPHASE
    | mjw.OverflowType.CCD
)
"""Overflows that mean lost contacts or constraints (results are wrong); solver iteration limits are not."""


class RewardManager:
    """The reward scales and the termination outputs of the worlds of ``configs`` (one per run,
    ``worlds_per_run`` worlds each; the runs may differ in Eq. 12's scale alone).

    Attributes:
        reward_scales: ``[R, NUM_TERMS]`` Table 1's scales (1/s) of each run, in the order of
            ``REWARD_TERMS``.
        reward_scale_dt: ``[B, NUM_TERMS]`` each world's scales times the control step, with its run's
            share of Eq. 12 at the moment (:meth:`set_noise_penalty_fraction`), on the Warp device.
        fell, nan: ``[B]`` 1 where this step's episode ended in a fall, or on a non-finite state.
        episode_return_done, episode_length_done: ``[B]`` the return and length (s) of the episodes
            that ended at this step.
    """

    def __init__(
        self, configs: Sequence[EnvConfig], layout: RobotLayout, worlds_per_run: int, control_dt: float
    ):
        config = configs[0]
        rewards = config.rewards
        self.config = config
        self.worlds_per_run = worlds_per_run
        num_envs = len(configs) * worlds_per_run
        self.control_dt = control_dt
        self.max_episode_steps = int(round(config.termination.episode_length_s / control_dt))
        deviation = [
            i
            for i, name in enumerate(config.robot.leg_joints)
            if any(pattern in name for pattern in rewards.deviation_joints)
        ]
        if rewards.hip_deviation and not deviation:
            raise ConfigError(f"rewards.deviation_joints {rewards.deviation_joints} match no leg joint")
        self.deviation_qpos_adr = wp.array(
            np.asarray(layout.leg_qpos_adr, dtype=np.int32)[deviation], dtype=int
        )
        self.deviation_stand = wp.array(
            np.asarray(layout.leg_stand, dtype=np.float32)[deviation], dtype=float
        )
        self.reward_scales = np.array(
            [[getattr(c.rewards, name) for name in REWARD_TERMS] for c in configs], dtype=np.float32
        )
        self._fractions = np.ones(len(configs), dtype=np.float32)
        self.reward_scale_dt = wp.zeros((num_envs, len(REWARD_TERMS)), dtype=float)
        self._write_scales()
        self.tracking_sigma = wp.vec4(
            rewards.tracking_sigma,
            rewards.lateral_tracking_sigma,
            rewards.yaw_tracking_sigma,
            rewards.height_tracking_sigma,
        )
        zeros = lambda *shape: wp.zeros(shape, dtype=float)  # noqa: E731
        self.fell = zeros(num_envs)
        self.nan = zeros(num_envs)
        self.episode_return_done = zeros(num_envs)
        self.episode_length_done = zeros(num_envs)

    def set_noise_penalty_fraction(self, fraction: float, run: int | None = None) -> None:
        """Pay ``fraction`` (in [0, 1]) of Eq. 12's scale from the next control step on in run ``run``
        (``None``: every run; the scale's ramp, ``NoisePenaltyConfig.scale_ramp_iterations``). Call it
        between control steps."""
        if not 0.0 <= fraction <= 1.0:
            raise ConfigError(f"the share of Eq. 12's scale must lie in [0, 1], got {fraction}")
        self._fractions[slice(None) if run is None else run] = fraction
        self._write_scales()

    def _write_scales(self) -> None:
        scales = self.reward_scales.copy()
        scales[:, REWARD_TERMS.index("noise_penalty")] *= self._fractions
        per_world = np.repeat(scales * self.control_dt, self.worlds_per_run, axis=0)
        self.reward_scale_dt.assign(per_world.astype(np.float32))

    def compute(
        self, env: QuietWalkEnv, reward_terms: wp.array, reward: wp.array, done: wp.array, timeout: wp.array
    ) -> None:
        """Step 3 of the control step: every term's reward (already times the control step), their sum,
        and which episodes end (``done``; ``timeout`` where by the time limit alone)."""
        cfg, d = self.config, env.d
        term, gait = cfg.termination, cfg.gait
        wp.launch(
            compute_rewards,
            dim=env.num_envs,
            inputs=[
                env.leg_actuator,
                self.deviation_qpos_adr,
                self.deviation_stand,
                self.reward_scale_dt,
                self.tracking_sigma,
                cfg.rewards.air_time_target,
                cfg.noise_penalty.h_max,
                env.control_dt,
                term.min_base_height,
                math.cos(term.max_tilt),
                self.max_episode_steps,
                int(gait.clock),
                gait.period_s,
                gait.stance_fraction,
                gait.swing_height,
                gait.height_sigma,
                int(gait.free_descent),
                gait.k_relief,
                SERIOUS_OVERFLOW,
                d.qpos,
                d.qvel,
                d.actuator_force,
                d.overflow,
                env.command_manager.command,
                env.action,
                env.previous_action,
                env.in_contact,
                env.event_stats,
                env.v_max,
                env.h_at_v_max,
                env.foot_vel,
                env.foot_height,
                env.self_contacts,
                env.floor_contacts,
                env.air_time,
                env.episode_step,
                env.episode_return,
            ],
            outputs=[
                reward_terms,
                reward,
                done,
                timeout,
                self.fell,
                self.nan,
                self.episode_return_done,
                self.episode_length_done,
            ],
        )
