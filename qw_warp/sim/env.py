"""Thousands of G1 quiet-walking environments on MuJoCo Warp, stepped from jitted JAX code.

The simulator state (MuJoCo Warp's ``Model``/``Data`` plus our per-world episode buffers) lives on
the Warp device. ``QuietWalkEnv.step`` is a ``wp.jax_callable`` with side effects: it takes the
actions ``[B, 12]`` as a JAX array and returns an ``EnvStep`` of JAX arrays, so a whole rollout runs
inside ``jax.lax.scan`` under one ``jit``. On CUDA Warp captures the control step as a CUDA graph
(graph mode ``WARP``, which allows the solver's conditional nodes); on the CPU it runs eagerly.

One control step (0.02 s) is:
  1. PD targets from the actions (Eq. 5);
  2. four physics substeps (``mujoco_warp.step``), each followed by the foot-corner kernel (Eq. 2),
     foot contact forces and joint extremes;
  3. rewards (Table 1, Eq. 12), termination and episode bookkeeping;
  4. statistics into ``info``, then a masked reset of the worlds whose episode ended, command
     resampling and pushes for the others;
  5. observations (Eq. 3), history and privileged observation.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import jax
import jax.numpy as jnp
import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from configs.env import EnvConfig
from qw_warp.errors import ConfigError, DeviceError, SimulationError
from qw_warp.kernels.episode import (
    INFO_SCALARS,
    advance_episode,
    apply_actions,
    increment_counter,
    pack_info,
    reset_worlds,
)
from qw_warp.kernels.foot_contact import (
    EVENT_KINDS,
    EVENT_STATS,
    NUM_CORNERS,
    NUM_FEET,
    FootBuffers,
    foot_contact_forces,
    foot_substep,
    make_foot_buffers,
    track_budgets,
)
from qw_warp.kernels.joint_extremes import joint_extremes
from qw_warp.kernels.observations import (
    compute_observations,
    observation_terms,
    privileged_terms,
    term_slices,
    terms_size,
)
from qw_warp.kernels.rewards import NUM_TERMS, REWARD_TERMS, compute_rewards
from qw_warp.sim.metrics import FEET, foot_event_substeps
from qw_warp.sim.model import RobotLayout, build_model
from qw_warp.sim.transition import EnvStep

NUM_ACTIONS = 12
FOOT_BUFFERS = tuple(FootBuffers.vars)
"""The arrays of ``foot_contact.FootBuffers``, by name."""
# Overflows that mean lost contacts or constraints (results are wrong); solver iteration limits are not.
SERIOUS_OVERFLOW = int(
    mjw.OverflowType.NEFC
    | mjw.OverflowType.NJMAX_NNZ
    | mjw.OverflowType.BROADPHASE
    | mjw.OverflowType.NARROWPHASE
    | mjw.OverflowType.CCD
)


def event_fields() -> tuple[str, ...]:
    """Names of the impact-event columns of ``EnvStep.info``, ``<kind>_<stat>_<foot>``, in the order of
    ``event_stats[world, foot, kind * len(EVENT_STATS) + stat]``."""
    return tuple(f"{kind}_{stat}_{side}" for side in FEET for kind in EVENT_KINDS for stat in EVENT_STATS)


def info_fields(num_joints: int = NUM_ACTIONS) -> tuple[str, ...]:
    """Column names of ``EnvStep.info``."""
    joints = range(num_joints)
    return (
        *INFO_SCALARS,
        *event_fields(),
        *(f"torque_max_{j}" for j in joints),
        *(f"torque_min_{j}" for j in joints),
        *(f"joint_vel_max_{j}" for j in joints),
        *(f"joint_vel_min_{j}" for j in joints),
    )


INFO_FIELDS = info_fields()

GRAPH_MODES = {
    "warp": wp.JaxCallableGraphMode.WARP,
    "warp_staged": wp.JaxCallableGraphMode.WARP_STAGED,
    "warp_staged_ex": wp.JaxCallableGraphMode.WARP_STAGED_EX,
}
"""``SimConfig.graph_mode`` to Warp's capture mode of the JAX callable (CUDA only)."""


def resolve_device(device: Literal["cuda", "cpu"]) -> wp.context.Device:
    """The Warp device for ``device``, with a clear error when CUDA is asked for and absent."""
    wp.init()
    if device == "cpu":
        # JAX must run on the CPU too: the Warp CPU device cannot read GPU buffers.
        jax.config.update("jax_platforms", "cpu")
        if jax.default_backend() != "cpu":
            raise DeviceError("--device cpu was requested but JAX was already initialised on another backend")
        return wp.get_device("cpu")
    if device == "cuda":
        if not wp.is_cuda_available():
            raise DeviceError("--device cuda was requested but Warp finds no CUDA device; use --device cpu")
        if jax.default_backend() != "gpu":
            raise DeviceError("--device cuda was requested but JAX has no GPU backend (install jax[cuda])")
        return wp.get_device("cuda:0")
    raise DeviceError(f"unknown device {device!r}; expected 'cuda' or 'cpu'")


def overflow_message(bits: int, config: EnvConfig) -> str:
    """What an overflow of MuJoCo Warp's buffers (``bits``, its ``OverflowType`` flags) means and what to
    raise. In training such a world ends its episode (``overflow_reset``); an evaluation refuses it."""
    names = [t.name for t in mjw.OverflowType if t.value and t.value & bits and t.name != "ALL"]
    return (
        f"MuJoCo Warp buffer overflow ({', '.join(names)}): contacts or constraints were dropped. "
        f"Raise sim.nconmax (now {config.sim.nconmax}) or sim.njmax (now {config.sim.njmax})."
    )


class QuietWalkEnv:
    """Batched G1 quiet-walking environment (paper Sections 2.1-2.4) on MuJoCo Warp.

    Args:
        config: environment configuration.
        num_envs: number of worlds ``B`` (>= 1).
        device: ``cuda`` or ``cpu`` (the Warp CPU device, for testing).
        seed: seed of every random stream (resets, commands, pushes, observation noise).
        world_offset: global index of this env's first world when the worlds of one run are split
            over several processes (``qw_warp.training.distributed``): world ``w`` of this env draws the
            random
            numbers of global world ``world_offset + w``, so the split does not change the run.
    """

    def __init__(
        self,
        config: EnvConfig,
        num_envs: int,
        device: Literal["cuda", "cpu"] = "cuda",
        seed: int = 0,
        world_offset: int = 0,
    ):
        if num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
        if world_offset < 0:
            raise ConfigError(f"world_offset must be >= 0, got {world_offset}")
        self.config = config
        self.num_envs = num_envs
        self.seed = int(seed) % (2**31 - 1)
        self.world_offset = world_offset
        self.device = resolve_device(device)
        self.mj_model, self.layout = build_model(config)
        self.control_dt = config.sim.control_dt
        self.max_episode_steps = int(round(config.termination.episode_length_s / self.control_dt))
        self.history_length = config.observations.history_length
        if self.history_length < 1:
            raise ConfigError("observations.history_length must be >= 1")
        pen = config.noise_penalty
        if pen.k_curriculum and not 0.0 < pen.k_curriculum_step <= 1.0:
            raise ConfigError(
                f"noise_penalty.k_curriculum_step must lie in (0, 1], got {pen.k_curriculum_step}"
            )
        if not 0.0 <= config.gait.k_relief <= 1.0:
            raise ConfigError(f"gait.k_relief must lie in [0, 1], got {config.gait.k_relief}")
        with wp.ScopedDevice(self.device):
            self._build_buffers()
        self._step_callable = wp.jax_callable(
            _callable_control_step(self),
            num_outputs=9,
            graph_mode=GRAPH_MODES[config.sim.graph_mode]
            if self.device.is_cuda
            else wp.JaxCallableGraphMode.NONE,
            output_dims=self._output_dims(),
            vmap_method=None,
            has_side_effect=True,
        )

    # ------------------------------------------------------------------ construction
    def _build_buffers(self) -> None:
        cfg, layout, mjm, n = self.config, self.layout, self.mj_model, self.num_envs
        batched = ("geom_friction", "body_mass", "body_subtreemass")
        self.m = mjw.put_model(mjm, batch_sizes={name: n for name in batched})
        self.m.opt.warn_overflow = 0
        self.d = mjw.make_data(mjm, nworld=n, nconmax=cfg.sim.nconmax, njmax=cfg.sim.njmax)

        def i32(x: Any) -> wp.array:
            return wp.array(np.asarray(x, dtype=np.int32), dtype=int)

        def f32(x: Any) -> wp.array:
            return wp.array(np.asarray(x, dtype=np.float32), dtype=float)

        self.leg_qpos_adr = i32(layout.leg_qpos_adr)
        self.leg_dof_adr = i32(layout.leg_dof_adr)
        self.leg_actuator = i32(layout.leg_actuator)
        self.leg_stand = f32(layout.leg_stand)
        self.qpos_stand = f32(layout.qpos_stand)
        self.ctrl_stand = f32(layout.ctrl_stand)
        self.geom_foot = i32(layout.geom_foot)
        self.foot_body = i32(layout.foot_body)
        self.foot_root = i32(layout.foot_root)
        self.corner_local = wp.array(layout.corner_local.astype(np.float32), dtype=wp.vec3)

        rewards = cfg.rewards
        deviation = [
            i
            for i, name in enumerate(cfg.robot.leg_joints)
            if any(pattern in name for pattern in rewards.deviation_joints)
        ]
        if rewards.hip_deviation and not deviation:
            raise ConfigError(f"rewards.deviation_joints {rewards.deviation_joints} match no leg joint")
        self.deviation_qpos_adr = i32(np.asarray(layout.leg_qpos_adr)[deviation])
        self.deviation_stand = f32(np.asarray(layout.leg_stand)[deviation])
        self.reward_scales = np.array([getattr(rewards, name) for name in REWARD_TERMS], dtype=np.float32)
        """Table 1's scales (1/s); ``reward_scale_dt`` holds them times the control step, with Eq. 12's
        share of the moment (:meth:`set_noise_penalty_fraction`)."""
        self.reward_scale_dt = f32(self.reward_scales * self.control_dt)
        c = cfg.commands
        self.command_ranges = f32([c.vx, c.vy, c.yaw_rate, c.base_height])
        self.k_range = wp.zeros(1, dtype=wp.vec2)
        """K range sampled at resets: the configured one until the trainer's K curriculum narrows it."""
        self.set_k_level(1.0)
        obs = cfg.observations
        self.obs_scales = f32([obs.ang_vel_scale, obs.joint_pos_scale, obs.joint_vel_scale])
        self.command_scale = f32(obs.command_scale)
        noise = [obs.ang_vel_noise, obs.gravity_noise, obs.joint_pos_noise, obs.joint_vel_noise]
        self.noise_levels = f32(noise if obs.noise else [0.0] * 4)

        zeros = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype)  # noqa: E731
        self.rng_counter = zeros(1, dtype=int)
        self.command = zeros(n, 5)
        self.action = zeros(n, NUM_ACTIONS)
        self.previous_action = zeros(n, NUM_ACTIONS)
        self.episode_step = zeros(n, dtype=int)
        self.episode_return = zeros(n)
        self.air_time = zeros(n, NUM_FEET)
        self.feet = make_foot_buffers(n)
        """Contact state and per-step foot statistics (``foot_contact.FootBuffers``); its arrays are
        also this env's attributes of the same names (checkpoints, resets and rewards use them)."""
        for name in FOOT_BUFFERS:
            setattr(self, name, getattr(self.feet, name))
        self.push_timer = zeros(n, dtype=int)
        self.push_left = zeros(n, dtype=int)
        self.push_vector = zeros(n, dtype=wp.vec3)
        self.fresh = zeros(n, dtype=int)
        self.friction = zeros(n)
        self.added_mass = zeros(n)
        self.history = zeros(n, self.history_length, self.num_obs)
        # per control step
        self.floor_contacts = zeros(n, dtype=int)
        self.leg_work = zeros(n)
        self.fell = zeros(n)
        self.nan = zeros(n)
        self.episode_return_done = zeros(n)
        self.episode_length_done = zeros(n)
        self.torque_max = zeros(n, NUM_ACTIONS)
        self.torque_min = zeros(n, NUM_ACTIONS)
        self.velocity_max = zeros(n, NUM_ACTIONS)
        self.velocity_min = zeros(n, NUM_ACTIONS)
        # per substep
        self.foot_force = zeros(n, NUM_FEET)
        self.self_contacts = zeros(n, dtype=int)
        self.contacts = zeros(n, dtype=int)
        self.max_contacts = zeros(n, dtype=int)
        self.max_rows = zeros(n, dtype=int)
        self.corner_pos = zeros(n, NUM_FEET, NUM_CORNERS, dtype=wp.vec3)
        self.corner_vel = zeros(n, NUM_FEET, NUM_CORNERS, dtype=wp.vec3)
        self.foot_vel = zeros(n, NUM_FEET, dtype=wp.vec3)
        self.foot_height = zeros(n, NUM_FEET)

        self.base_mass0 = float(mjm.body_mass[layout.base_body])
        self.base_subtreemass0 = float(mjm.body_subtreemass[layout.base_body])
        self.world_subtreemass0 = float(mjm.body_subtreemass[0])
        self.push_interval_steps = max(1, int(round(cfg.randomization.push_interval_s / self.control_dt)))
        self.resample_steps = max(1, int(round(c.resample_interval_s / self.control_dt)))
        self.min_air_substeps, self.window_substeps = foot_event_substeps(cfg)
        rnd = cfg.randomization
        self.push_duration_steps = wp.vec2i(
            *(int(round(seconds / self.control_dt)) for seconds in rnd.push_duration_s)
        )
        self.tracking_sigma = wp.vec4(
            rewards.tracking_sigma,
            rewards.lateral_tracking_sigma,
            rewards.yaw_tracking_sigma,
            rewards.height_tracking_sigma,
        )

    def _output_dims(self) -> dict[str, tuple[int, ...]]:
        n = self.num_envs
        return {
            "obs": (n, self.num_obs),
            "history": (n, self.history_length, self.num_obs),
            "privileged": (n, self.num_privileged),
            "base_velocity": (n, 3),
            "reward": (n,),
            "reward_terms": (n, NUM_TERMS),
            "done": (n,),
            "timeout": (n,),
            "info": (n, len(INFO_FIELDS)),
        }

    # ------------------------------------------------------------------ sizes for the learner
    @property
    def observation_terms(self) -> tuple[tuple[str, int], ...]:
        return observation_terms(self.config.gait.clock)

    @property
    def privileged_slices(self) -> dict[str, slice]:
        """Where each part of the privileged observation lies (``kernels.observations``)."""
        return term_slices(privileged_terms(self.config.gait.clock))

    @property
    def num_obs(self) -> int:
        return terms_size(self.observation_terms)

    def command_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """``[num_obs]`` and ``[num_privileged]`` bools marking the command c_cmd (Eq. 3) in the policy
        observation and in the privileged one (whose first part is the noise-free policy observation)."""
        command = term_slices(self.observation_terms)["command"]
        policy = np.zeros(self.num_obs, dtype=bool)
        policy[command] = True
        privileged = np.zeros(self.num_privileged, dtype=bool)
        privileged[: self.num_obs] = policy
        return policy, privileged

    @property
    def num_privileged(self) -> int:
        return terms_size(privileged_terms(self.config.gait.clock))

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    # ------------------------------------------------------------------ the control step (Warp side)
    def _physics(self) -> None:
        """Steps 1-2 of the control step: substeps with per-substep foot and joint kernels."""
        n, m, d = self.num_envs, self.m, self.d
        cfg = self.config
        for buffer in (self.event_stats, self.peak_force, self.floor_contacts, self.leg_work, d.overflow):
            buffer.zero_()
        use_corners = 1 if cfg.noise_penalty.velocity_source == "corners" else 0
        for substep in range(cfg.sim.substeps):
            mjw.step(m, d)
            self.foot_force.zero_()
            self.self_contacts.zero_()
            self.contacts.zero_()
            wp.launch(
                foot_contact_forces,
                dim=d.naconmax,
                inputs=[
                    int(m.opt.cone),
                    self.geom_foot,
                    self.layout.floor_geom,
                    d.nacon,
                    d.contact.frame,
                    d.contact.friction,
                    d.contact.dim,
                    d.contact.efc_address,
                    d.contact.worldid,
                    d.contact.adhesion,
                    d.contact.geom,
                    d.efc.force,
                    d.njmax,
                ],
                outputs=[self.foot_force, self.self_contacts, self.contacts, self.floor_contacts],
            )
            wp.launch(
                track_budgets,
                dim=n,
                inputs=[substep, self.contacts, d.nefc],
                outputs=[self.max_contacts, self.max_rows],
            )
            wp.launch(
                foot_substep,
                dim=(n, NUM_FEET),
                inputs=[
                    self.foot_body,
                    self.foot_root,
                    self.corner_local,
                    use_corners,
                    cfg.noise_penalty.contact_force_threshold,
                    self.min_air_substeps,
                    self.window_substeps,
                    cfg.sim.timestep,
                    substep,
                    d.xpos,
                    d.xmat,
                    d.xipos,
                    d.cvel,
                    d.subtree_com,
                    self.foot_force,
                    self.feet,
                ],
                outputs=[self.corner_pos, self.corner_vel, self.foot_vel, self.foot_height],
            )
            wp.launch(
                joint_extremes,
                dim=(n, NUM_ACTIONS),
                inputs=[
                    self.leg_actuator,
                    self.leg_dof_adr,
                    substep,
                    cfg.sim.timestep,
                    d.actuator_force,
                    d.qvel,
                ],
                outputs=[
                    self.torque_max,
                    self.torque_min,
                    self.velocity_max,
                    self.velocity_min,
                    self.leg_work,
                ],
            )

    def _reset_masked(self, mask: wp.array) -> None:
        cfg, d, m = self.config, self.d, self.m
        rnd = cfg.randomization
        wp.launch(
            reset_worlds,
            dim=self.num_envs,
            inputs=[
                self.seed,
                self.world_offset,
                self.qpos_stand,
                self.ctrl_stand,
                self.leg_qpos_adr,
                rnd.init_joint_noise,
                self.command_ranges,
                cfg.commands.standing_probability,
                self.k_range,
                int(rnd.friction),
                wp.vec2(*rnd.friction_range),
                self.geom_foot,
                int(rnd.added_mass),
                wp.vec2(*rnd.added_mass_range),
                self.layout.base_body,
                self.base_mass0,
                self.base_subtreemass0,
                self.world_subtreemass0,
                self.push_interval_steps,
                self.rng_counter,
                mask,
            ],
            outputs=[
                d.qpos,
                d.qvel,
                d.qacc_warmstart,
                d.ctrl,
                d.xfrc_applied,
                m.geom_friction,
                m.body_mass,
                m.body_subtreemass,
                self.command,
                self.action,
                self.episode_step,
                self.episode_return,
                self.air_time,
                self.in_contact,
                self.airborne_substeps,
                self.window_left,
                self.push_timer,
                self.push_left,
                self.fresh,
                self.friction,
                self.added_mass,
            ],
        )

    def _observe(
        self, obs: wp.array, privileged: wp.array, history: wp.array, base_velocity: wp.array
    ) -> None:
        d = self.d
        wp.launch(
            compute_observations,
            dim=self.num_envs,
            inputs=[
                self.seed,
                self.world_offset,
                self.leg_qpos_adr,
                self.leg_dof_adr,
                self.leg_stand,
                self.obs_scales,
                self.command_scale,
                self.noise_levels,
                self.rng_counter,
                int(self.config.gait.clock),
                self.config.gait.period_s,
                self.control_dt,
                d.qpos,
                d.qvel,
                self.action,
                self.command,
                self.foot_height,
                self.corner_vel,
                self.foot_force,
                self.in_contact,
                self.air_time,
                self.friction,
                self.added_mass,
                self.episode_step,
                self.fresh,
            ],
            outputs=[obs, privileged, self.history, base_velocity],
        )
        wp.copy(history, self.history)
        wp.launch(increment_counter, dim=1, inputs=[self.rng_counter])

    def _control_step(
        self,
        actions: wp.array,
        obs: wp.array,
        history: wp.array,
        privileged: wp.array,
        base_velocity: wp.array,
        reward: wp.array,
        reward_terms: wp.array,
        done: wp.array,
        timeout: wp.array,
        info: wp.array,
    ) -> None:
        """One 50 Hz control step of every world (the body of the JAX callable)."""
        self._act(actions)
        self._physics()
        self._rewards(reward_terms, reward, done, timeout)
        self._pack_info(info, reward_terms)
        self._reset_masked(done)
        self._advance(done)
        self._observe(obs, privileged, history, base_velocity)

    def _act(self, actions: wp.array) -> None:
        robot = self.config.robot
        wp.launch(
            apply_actions,
            dim=(self.num_envs, NUM_ACTIONS),
            inputs=[self.leg_actuator, self.leg_stand, robot.action_scale, robot.action_clip, actions],
            outputs=[self.action, self.previous_action, self.d.ctrl],
        )

    def _rewards(self, reward_terms: wp.array, reward: wp.array, done: wp.array, timeout: wp.array) -> None:
        cfg, d = self.config, self.d
        rewards, term = cfg.rewards, cfg.termination
        wp.launch(
            compute_rewards,
            dim=self.num_envs,
            inputs=[
                self.leg_actuator,
                self.deviation_qpos_adr,
                self.deviation_stand,
                self.reward_scale_dt,
                self.tracking_sigma,
                rewards.air_time_target,
                cfg.noise_penalty.h_max,
                self.control_dt,
                term.min_base_height,
                math.cos(term.max_tilt),
                self.max_episode_steps,
                int(cfg.gait.clock),
                cfg.gait.period_s,
                cfg.gait.stance_fraction,
                cfg.gait.swing_height,
                cfg.gait.height_sigma,
                int(cfg.gait.free_descent),
                cfg.gait.k_relief,
                SERIOUS_OVERFLOW,
                d.qpos,
                d.qvel,
                d.actuator_force,
                d.overflow,
                self.command,
                self.action,
                self.previous_action,
                self.in_contact,
                self.event_stats,
                self.v_max,
                self.h_at_v_max,
                self.foot_vel,
                self.foot_height,
                self.self_contacts,
                self.floor_contacts,
                self.air_time,
                self.episode_step,
                self.episode_return,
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

    def _pack_info(self, info: wp.array, reward_terms: wp.array) -> None:
        wp.launch(
            pack_info,
            dim=self.num_envs,
            inputs=[
                SERIOUS_OVERFLOW,
                self.v_max,
                self.h_at_v_max,
                self.foot_height,
                self.peak_force,
                self.command,
                self.episode_return_done,
                self.episode_length_done,
                self.fell,
                self.nan,
                self.d.overflow,
                reward_terms,
                self.reward_scale_dt,
                self.k_range,
                self.leg_work,
                self.max_contacts,
                self.max_rows,
                self.event_stats,
                self.torque_max,
                self.torque_min,
                self.velocity_max,
                self.velocity_min,
            ],
            outputs=[info],
        )

    def _advance(self, done: wp.array) -> None:
        cfg = self.config
        rnd = cfg.randomization
        wp.launch(
            advance_episode,
            dim=self.num_envs,
            inputs=[
                self.seed,
                self.world_offset,
                self.command_ranges,
                cfg.commands.standing_probability,
                self.resample_steps,
                int(rnd.push),
                rnd.push_force,
                self.push_duration_steps,
                rnd.push_velocity,
                self.push_interval_steps,
                self.layout.base_body,
                self.rng_counter,
                done,
                self.episode_step,
            ],
            outputs=[
                self.command,
                self.push_timer,
                self.push_left,
                self.push_vector,
                self.d.qvel,
                self.d.xfrc_applied,
            ],
        )

    # ------------------------------------------------------------------ JAX interface
    def step(self, actions: jax.Array) -> EnvStep:
        """One control step of all worlds; callable inside ``jit`` and ``lax.scan``.

        Args:
            actions: ``[B, 12]`` float32 policy actions (clipped to ``robot.action_clip``).
        """
        outputs = self._step_callable(jnp.asarray(actions, jnp.float32))
        return EnvStep(*outputs)

    def reset(self, commands: np.ndarray | None = None) -> EnvStep:
        """Reset every world and return the first observations (reward, done and info are zero).

        Args:
            commands: ``[B, 5]`` commands (vx, vy, yaw rate, base height, K) to give the worlds instead
                of sampling them, for an evaluation of many settings in one batch. They hold until a
                world's episode ends (set ``commands.resample_interval_s`` beyond the run to keep
                them); a world reset later samples from the configured ranges again.

        On the first call this also compiles every Warp kernel (one throw-away control step) so that
        later CUDA graph captures find them loaded.
        """
        n = self.num_envs
        dims = self._output_dims()
        if commands is not None:
            commands = np.asarray(commands, dtype=np.float32)
            if commands.shape != (n, 5) or not np.all(np.isfinite(commands)):
                raise ConfigError(f"reset commands must be {n} x 5 finite values, got shape {commands.shape}")
        with wp.ScopedDevice(self.device):
            outs = {name: wp.zeros(shape, dtype=float) for name, shape in dims.items()}
            if not getattr(self, "_warm", False):
                self._control_step(wp.zeros((n, NUM_ACTIONS), dtype=float), *outs.values())
                self._warm = True
            self.rng_counter.zero_()
            for buffer in outs.values():
                buffer.zero_()
            self.d.time.zero_()
            self._reset_masked(wp.ones(n, dtype=float))
            if commands is not None:
                self.command.assign(commands)
            self._observe(outs["obs"], outs["privileged"], outs["history"], outs["base_velocity"])
            wp.synchronize_device(self.device)
            return EnvStep(**{name: jnp.asarray(buffer.numpy()) for name, buffer in outs.items()})

    def set_base_force(self, force: np.ndarray) -> None:
        """Apply ``force`` ``[B, 3]`` (N, world frame) at the pelvis of every world from the next control
        step on, until set again (zeros to stop) or a world resets. For an evaluation's pushes, with
        ``randomization.push`` off (the env's own pushes would overwrite it)."""
        force = np.asarray(force, dtype=np.float32)
        if force.shape != (self.num_envs, 3):
            raise ConfigError(f"the base force must be {self.num_envs} x 3, got shape {force.shape}")
        applied = self.d.xfrc_applied.numpy()
        applied[:, self.layout.base_body, :3] = force
        applied[:, self.layout.base_body, 3:] = 0.0
        self.d.xfrc_applied.assign(applied)
        wp.synchronize_device(self.device)

    def env_reset(self, rng: jax.Array | None = None) -> tuple[tuple[()], EnvStep]:
        """Learner interface: ``(env_state, first EnvStep)``; the state lives on the simulator."""
        del rng
        return (), self.reset()

    def env_step(self, env_state: tuple[()], actions: jax.Array) -> tuple[tuple[()], EnvStep]:
        """Learner interface: ``(env_state, EnvStep)`` after one control step."""
        return env_state, self.step(actions)

    # ------------------------------------------------------------------ checkpointing
    SIMULATOR_STATE_DATA = ("qpos", "qvel", "qacc_warmstart", "ctrl", "xfrc_applied", "time")
    """``mjw.Data`` fields that carry over from one control step to the next (the rest is recomputed)."""
    SIMULATOR_STATE_MODEL = ("geom_friction", "body_mass", "body_subtreemass")
    """Per-world model fields written by domain randomisation."""
    SIMULATOR_STATE_ENV = (
        "rng_counter",
        "command",
        "action",
        "episode_step",
        "episode_return",
        "air_time",
        "in_contact",
        "airborne_substeps",
        "window_left",
        "window_kind",
        "window_peak",
        "window_impulse",
        "push_timer",
        "push_left",
        "push_vector",
        "fresh",
        "friction",
        "added_mass",
        "history",
        "foot_height",
        "foot_force",
        "corner_vel",
    )
    """Episode buffers read by the next control step before it writes them."""
    SHARED_STATE = ("env.rng_counter",)
    """State buffers that are not per world: the control-step counter of the random streams, the same
    in every process of a run split over several (``qw_warp.training.distributed.gather_worlds``)."""

    def _state_buffers(self) -> dict[str, wp.array]:
        return {
            **{f"data.{name}": getattr(self.d, name) for name in self.SIMULATOR_STATE_DATA},
            **{f"model.{name}": getattr(self.m, name) for name in self.SIMULATOR_STATE_MODEL},
            **{f"env.{name}": getattr(self, name) for name in self.SIMULATOR_STATE_ENV},
        }

    def simulator_state(self) -> dict[str, np.ndarray]:
        """Every buffer the next step depends on, as host arrays (for checkpoints; see ``load_...``)."""
        wp.synchronize_device(self.device)
        return {name: buffer.numpy().copy() for name, buffer in self._state_buffers().items()}

    def load_simulator_state(self, state: dict[str, np.ndarray], first_world: int = 0) -> None:
        """Restore what :meth:`simulator_state` returned, so stepping continues bit for bit.

        Call it after :meth:`reset` (which loads the kernels before any CUDA graph is captured).

        Args:
            state: the buffers of :meth:`simulator_state`, of this env's worlds or of more.
            first_world: the index in ``state``'s per-world buffers of this env's first world (its
                ``world_offset`` when ``state`` holds every world of a run split over processes);
                :attr:`SHARED_STATE` is taken whole.

        Raises:
            ConfigError: if a buffer is missing or its shape differs (another world count or model).
        """
        buffers = self._state_buffers()
        missing = sorted(set(buffers) - set(state))
        if missing:
            raise ConfigError(f"simulator state lacks {', '.join(missing)}")
        for name, buffer in buffers.items():
            value, current = np.asarray(state[name]), buffer.numpy()
            if name not in self.SHARED_STATE:
                value = value[first_world : first_world + self.num_envs]
            if value.shape != current.shape:
                raise ConfigError(f"simulator state {name} has shape {value.shape}, expected {current.shape}")
            buffer.assign(value.astype(current.dtype))
        wp.synchronize_device(self.device)

    # ------------------------------------------------------------------ K curriculum
    def set_k_level(self, level: float) -> None:
        """Sample K from ``level`` (in [0, 1]) of the configured range at the following resets.

        Uniform: K ~ U[k_min, k_min + level (k_max - k_min)]; fixed: K = level k_fixed (see
        ``NoisePenaltyConfig.k_curriculum``). Worlds keep their K until their episode ends. Call it
        between control steps, not while a rollout runs (the step reads the range from the device).
        """
        if not 0.0 <= level <= 1.0:
            raise ConfigError(f"the K level must lie in [0, 1], got {level}")
        pen = self.config.noise_penalty
        if pen.k_mode == "uniform":
            k_range = (pen.k_min, pen.k_min + level * (pen.k_max - pen.k_min))
        else:
            k_range = (level * pen.k_fixed, level * pen.k_fixed)
        self.k_range.assign(np.array([k_range], dtype=np.float32))
        wp.synchronize_device(self.device)

    def set_noise_penalty_fraction(self, fraction: float) -> None:
        """Pay ``fraction`` (in [0, 1]) of Eq. 12's scale from the next control step on (the scale's ramp,
        ``NoisePenaltyConfig.scale_ramp_iterations``). Call it between control steps."""
        if not 0.0 <= fraction <= 1.0:
            raise ConfigError(f"the share of Eq. 12's scale must lie in [0, 1], got {fraction}")
        scales = self.reward_scales.copy()
        scales[REWARD_TERMS.index("noise_penalty")] *= fraction
        self.reward_scale_dt.assign((scales * self.control_dt).astype(np.float32))
        wp.synchronize_device(self.device)

    # ------------------------------------------------------------------ health and metadata
    def check_overflow(self, info: jax.Array | np.ndarray) -> None:
        """Raise ``SimulationError`` if any world overflowed its contact or constraint buffers."""
        column = np.asarray(info)[..., INFO_FIELDS.index("overflow")]
        bits = int(np.bitwise_or.reduce(column.astype(np.int64).ravel())) if column.size else 0
        if bits:
            raise SimulationError(overflow_message(bits, self.config))

    def deployment_metadata(self) -> dict[str, Any]:
        """What a runner on the robot needs beside the ONNX file (written to ``policy.json``)."""
        return deployment_metadata(self.config, self.mj_model, self.layout)


def _callable_control_step(env: QuietWalkEnv):
    """``env._control_step`` as a free function with the array annotations ``wp.jax_callable`` reads."""

    def control_step(
        actions: wp.array2d(dtype=float),
        obs: wp.array2d(dtype=float),
        history: wp.array3d(dtype=float),
        privileged: wp.array2d(dtype=float),
        base_velocity: wp.array2d(dtype=float),
        reward: wp.array(dtype=float),
        reward_terms: wp.array2d(dtype=float),
        done: wp.array(dtype=float),
        timeout: wp.array(dtype=float),
        info: wp.array2d(dtype=float),
    ):
        env._control_step(
            actions, obs, history, privileged, base_velocity, reward, reward_terms, done, timeout, info
        )

    return control_step


def _enum_name(enum: type, value: int, prefix: str) -> str:
    return enum(int(value)).name[len(prefix) :].lower()


def simulation_metadata(config: EnvConfig, mjm: mujoco.MjModel, layout: RobotLayout) -> dict[str, Any]:
    """How to rebuild the simulated robot from the menagerie file with nothing but MuJoCo, read off the
    compiled model (so it is what training simulated): options, every actuator, every collision geom
    (its filter bits, friction, contact parameters), the floor, the start state and the sole corners
    with the impact-event rule. ``tests/minimal_runner.py`` builds its model from this alone."""
    robot, pen = config.robot, config.noise_penalty

    def geom_entry(g: int) -> dict[str, Any]:
        return {
            "name": mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g),
            "contype": int(mjm.geom_contype[g]),
            "conaffinity": int(mjm.geom_conaffinity[g]),
            "condim": int(mjm.geom_condim[g]),
            "priority": int(mjm.geom_priority[g]),
            "friction": [float(x) for x in mjm.geom_friction[g]],
            "solref": [float(x) for x in mjm.geom_solref[g]],
            "solimp": [float(x) for x in mjm.geom_solimp[g]],
        }

    actuators = []
    for a in range(mjm.nu):
        joint = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_JOINT, int(mjm.actuator_trnid[a, 0]))
        actuators.append(
            {
                "joint": joint,
                "kp": float(mjm.actuator_gainprm[a, 0]),
                "kd": float(-mjm.actuator_biasprm[a, 2]),
                "effort_limit": float(mjm.actuator_forcerange[a, 1]),
                "ctrl_limited": bool(mjm.actuator_ctrllimited[a]),
            }
        )
    collision = [g for g in range(mjm.ngeom) if mjm.geom_contype[g] or mjm.geom_conaffinity[g]]
    floor = layout.floor_geom
    return {
        "model": {
            "menagerie_robot": robot.robot,
            "menagerie_entry": robot.entry,
            "file": f"{robot.robot}/{robot.entry}.xml",
            "visual_meshes": "removed (mesh geoms and meshes deleted before compiling; they never collide)",
            "floor": "a plane named 'floor' at z = 0 added to the worldbody, with the geom entry below",
        },
        "option": {
            "timestep": float(mjm.opt.timestep),
            "integrator": _enum_name(mujoco.mjtIntegrator, mjm.opt.integrator, "mjINT_"),
            "solver": _enum_name(mujoco.mjtSolver, mjm.opt.solver, "mjSOL_"),
            "cone": _enum_name(mujoco.mjtCone, mjm.opt.cone, "mjCONE_"),
            "iterations": int(mjm.opt.iterations),
            "ls_iterations": int(mjm.opt.ls_iterations),
            "tolerance": float(mjm.opt.tolerance),
            "ls_tolerance": float(mjm.opt.ls_tolerance),
            "eulerdamp": not bool(mjm.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP),
        },
        "actuators": actuators,
        "actuator_model": (
            "every hinge joint has a position actuator: gain kp, bias [0, -kp, -kd], so "
            "tau = kp (ctrl - q) - kd qdot, clipped to +-effort_limit, computed by MuJoCo at every "
            "physics step; implicitfast integrates the -kd qdot damping implicitly. ctrl is not clamped."
        ),
        "floor_geom": geom_entry(floor),
        "collision_geoms": [geom_entry(g) for g in collision if g != floor],
        "contact_exclusions": [
            [
                mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, int(signature) >> 16),
                mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, int(signature) & 0xFFFF),
            ]
            for signature in mjm.exclude_signature
        ],
        "initial_qpos": [float(x) for x in layout.qpos_stand],
        "feet": {
            "bodies": list(robot.foot_bodies),
            "sole_geom_prefixes": list(robot.foot_geom_prefix),
            "corners_body_frame": layout.corner_local.tolist(),
            "corner_order": ["front-left", "front-right", "rear-left", "rear-right"],
            "contact_force_threshold_n": pen.contact_force_threshold,
            "touchdown_min_air_s": pen.touchdown_min_air_s,
            "impact_window_s": pen.impact_window_s,
            "events": (
                "a foot's contact force is the sum of its sole capsules' floor normal forces "
                "(mj_contactForce); every substep at which it rises above the threshold after at least "
                "one substep at or below it is an impact event: a touchdown after touchdown_min_air_s or "
                "more without contact, else a re-contact; its impact velocity is the fastest-descending "
                "corner's downward speed at that substep (mj_jac at the corner points)"
            ),
        },
    }


def deployment_metadata(config: EnvConfig, mjm: mujoco.MjModel, layout: RobotLayout) -> dict[str, Any]:
    """What a runner on the robot (or in another simulator) needs beside the ONNX file: joint order,
    standing pose, gains, effort limits and range (rad) of every joint, rates, the observation layout
    and how to fill it, the command layout with its nominal value and the K the policy was trained
    with, and the simulation to reproduce training's (``simulation_metadata``)."""
    robot, obs, pen = config.robot, config.observations, config.noise_penalty

    def joint_range(joint: str) -> list[float]:
        return [float(x) for x in mjm.jnt_range[mjm.joint(joint).id]]

    gains = []
    for joint in robot.leg_joints:
        group = next(g for g in robot.gains if g.pattern in joint)
        gains.append(
            {
                "joint": joint,
                "kp": group.kp,
                "kd": group.kd,
                "effort_limit": group.effort_limit,
                "joint_range": joint_range(joint),
            }
        )
    held = []
    for a in range(mjm.nu):
        joint = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_JOINT, int(mjm.actuator_trnid[a, 0]))
        if joint not in robot.leg_joints:
            group = next(g for g in robot.gains if g.pattern in joint)
            held.append(
                {
                    "joint": joint,
                    "target": float(layout.ctrl_stand[a]),
                    "kp": group.kp,
                    "kd": group.kd,
                    "effort_limit": group.effort_limit,
                    "joint_range": joint_range(joint),
                }
            )
    if pen.k_mode == "uniform":
        trained_k: dict[str, Any] = {
            "mode": "uniform per episode",
            "range": [pen.k_min, pen.k_max],
            "feed": "any K in the range",
        }
        nominal_k = pen.k_max
    else:
        trained_k = {
            "mode": "fixed",
            "value": pen.k_fixed,
            "feed": f"K = {pen.k_fixed:g}, the K it was trained at",
        }
        nominal_k = pen.k_fixed
    trained_k["curriculum"] = (
        "the K range opened from 0 during training (NoisePenaltyConfig.k_curriculum)"
        if pen.k_curriculum
        else "none"
    )
    commands = config.commands
    return {
        "robot": f"{robot.robot}/{robot.entry}",
        "joint_names": list(robot.leg_joints),
        "standing_pose": [float(x) for x in layout.leg_stand],
        "action_scale": robot.action_scale,
        "action_clip": robot.action_clip,
        "action_to_target": "q_des = standing_pose + clip(action, -action_clip, action_clip) * action_scale",
        "pd": (
            "q_des is the position actuator's ctrl: tau = kp (q_des - q) - kd qdot, clipped to "
            "+-effort_limit, at pd_rate_hz; q_des is not clamped to the joint range"
        ),
        "pd_gains": gains,
        "held_joints": held,
        "control_rate_hz": 1.0 / config.sim.control_dt,
        "pd_rate_hz": 1.0 / config.sim.timestep,
        "history_length": obs.history_length,
        "history_at_start": "every frame of the history holds the first observation (oldest first after)",
        "observation_terms": [
            {"name": name, "size": size} for name, size in observation_terms(config.gait.clock)
        ],
        "observation_scales": {
            "base_ang_vel": obs.ang_vel_scale,
            "projected_gravity": 1.0,
            "joint_pos": obs.joint_pos_scale,
            "joint_vel": obs.joint_vel_scale,
            "last_action": 1.0,
            "gait_clock": 1.0,
            "command": list(obs.command_scale),
        },
        "observation_noise": (
            "training added uniform noise (env_config.observations); feed measured values at deployment"
        ),
        "observation_notes": (
            "base_ang_vel and projected_gravity in the pelvis (IMU body) frame; joint_pos relative to "
            "standing_pose; last_action is the previous clipped policy output (zeros at the start); "
            "gait_clock (when present) is sin, cos(2 pi phi) with phi = (t / gait.period_s) mod 1, "
            "t = control steps since the start x the control period, at the step whose action is "
            "computed; the observation is built after the previous step's physics, before the action"
        ),
        "velocity_estimate": {
            "frame": "pelvis (base) frame",
            "point": "the pelvis body's origin (the free joint's linear velocity in the base frame)",
            "units": "m/s",
        },
        "gait": dataclasses.asdict(config.gait),
        "command_layout": [
            "vx (m/s)",
            "vy (m/s)",
            "yaw_rate (rad/s)",
            "base_height (m)",
            "K (quietness, 0..1)",
        ],
        "command_ranges": {
            "vx": list(commands.vx),
            "vy": list(commands.vy),
            "yaw_rate": list(commands.yaw_rate),
            "base_height": list(commands.base_height),
            "K": [pen.k_min, pen.k_max] if pen.k_mode == "uniform" else [pen.k_fixed, pen.k_fixed],
        },
        "nominal_command": [0.0, 0.0, 0.0, commands.nominal_base_height, nominal_k],
        "trained_k": trained_k,
        "privileged_terms": [
            {"name": name, "size": size} for name, size in privileged_terms(config.gait.clock)
        ],
        "simulation": simulation_metadata(config, mjm, layout),
        "env_config": dataclasses.asdict(config),
    }
