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

from collections.abc import Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import mujoco_warp as mjw
import numpy as np
import warp as wp

from configs.env import EnvConfig
from configs.variants import VARIANT_FIELDS, differing_shared_fields
from qw_warp.errors import ConfigError, DeviceError, SimulationError
from qw_warp.kernels.episode import INFO_SCALARS, apply_actions, pack_info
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
from qw_warp.kernels.rewards import NUM_TERMS
from qw_warp.sim.commands import CommandManager
from qw_warp.sim.episodes import advance_episodes, reset_masked
from qw_warp.sim.events import EventManager
from qw_warp.sim.metadata import deployment_metadata
from qw_warp.sim.metrics import FEET, foot_event_substeps
from qw_warp.sim.model import build_model
from qw_warp.sim.observations import ObservationManager
from qw_warp.sim.rewards import SERIOUS_OVERFLOW, RewardManager
from qw_warp.sim.transition import EnvStep

NUM_ACTIONS = 12
FOOT_BUFFERS = tuple(FootBuffers.vars)
"""The arrays of ``foot_contact.FootBuffers``, by name."""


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

    The env holds the robot (MuJoCo Warp's ``Model``/``Data`` and the per-world episode and foot
    buffers every concern reads) and composes one manager per concern, as mjlab does:
    ``command_manager`` (commands and K, ``qw_warp.sim.commands``), ``event_manager`` (pushes and
    randomisation, ``qw_warp.sim.events``), ``observation_manager`` (``qw_warp.sim.observations``) and
    ``reward_manager`` (rewards and termination, ``qw_warp.sim.rewards``); resets and episode progress
    are ``qw_warp.sim.episodes``. :meth:`_control_step` calls them in the order of the module docstring.

    One env may hold several training runs side by side (a batch, ``qw_warp.training.train``): run
    ``r`` owns worlds ``r N ... (r + 1) N - 1``. The runs share everything but the fields of
    ``configs.variants.VARIANT_FIELDS`` (Eq. 12's scale, its input, how K is drawn, the scale ramp) and
    their seeds, which become per-world parameters of the same kernels; world ``i`` of run ``r`` draws
    the random numbers it would draw in that run alone.

    Args:
        config: environment configuration, or one per run (they may differ only in the variant fields).
        num_envs: number of worlds ``N`` of each run (>= 1); the env steps ``B = R N`` worlds.
        device: ``cuda`` or ``cpu`` (the Warp CPU device, for testing).
        seed: seed of every random stream (resets, commands, pushes, observation noise), or one per run.
        world_offset: index of this env's first world within its run when the worlds of a run are split
            over several processes (``qw_warp.training.distributed``): world ``w`` of a run here draws the
            random numbers of that run's world ``world_offset + w``, so the split does not change the run.

    Raises:
        ConfigError: on a bad size or range, on runs that differ in a shared field, or on seeds that
            do not match the runs.
    """

    def __init__(
        self,
        config: EnvConfig | Sequence[EnvConfig],
        num_envs: int,
        device: Literal["cuda", "cpu"] = "cuda",
        seed: int | Sequence[int] = 0,
        world_offset: int = 0,
    ):
        configs = (config,) if isinstance(config, EnvConfig) else tuple(config)
        seeds = (seed,) * len(configs) if isinstance(seed, int) else tuple(seed)
        if not configs or len(seeds) != len(configs):
            raise ConfigError(f"{len(configs)} run config(s) need as many seeds, got {len(seeds)}")
        differ = differing_shared_fields(configs)
        if differ:
            raise ConfigError(
                f"the runs of one batch may differ only in {', '.join(VARIANT_FIELDS)}; "
                f"they differ in {', '.join(differ)}"
            )
        if num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
        if world_offset < 0:
            raise ConfigError(f"world_offset must be >= 0, got {world_offset}")
        config = configs[0]
        self.config = config
        """The first run's config: every field but the variant ones is every run's (:attr:`configs`)."""
        self.configs = configs
        self.num_runs = len(configs)
        self.worlds_per_run = num_envs
        self.num_envs = self.num_runs * num_envs
        """Worlds of the whole batch, ``R N``."""
        self.seeds = tuple(int(s) % (2**31 - 1) for s in seeds)
        self.world_offset = world_offset
        self.device = resolve_device(device)
        self.mj_model, self.layout = build_model(config)
        self.control_dt = config.sim.control_dt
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
        n = self.worlds_per_run
        with wp.ScopedDevice(self.device):
            self._build_robot()
            self.command_manager = CommandManager(configs, n, self.control_dt, self.device)
            self.event_manager = EventManager(
                config, self.mj_model, self.layout, self.num_envs, self.control_dt
            )
            self.observation_manager = ObservationManager(config, self.num_envs)
            self.reward_manager = RewardManager(configs, self.layout, n, self.control_dt)
        self.max_episode_steps = self.reward_manager.max_episode_steps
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

    def run_worlds(self, run: int) -> slice:
        """The worlds of run ``run`` in every per-world array (``[B, ...]``)."""
        if not 0 <= run < self.num_runs:
            raise ConfigError(f"run {run} is not one of this env's {self.num_runs}")
        return slice(run * self.worlds_per_run, (run + 1) * self.worlds_per_run)

    # ------------------------------------------------------------------ construction
    def _build_robot(self) -> None:
        """MuJoCo Warp's ``Model`` and ``Data`` of every world, the robot's indices and standing pose
        on the device, and the per-world buffers that more than one concern reads."""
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
        runs = np.repeat(np.arange(self.num_runs), self.worlds_per_run)
        self.world_seed = i32(np.asarray(self.seeds)[runs])
        """``[B]`` the seed of each world's run."""
        self.world_index = i32(self.world_offset + np.tile(np.arange(self.worlds_per_run), self.num_runs))
        """``[B]`` each world's index within its run (the key of its random streams)."""
        corners = [c.noise_penalty.velocity_source == "corners" for c in self.configs]
        self.use_corners = i32(np.asarray(corners, dtype=np.int32)[runs])
        """``[B]`` 1 where Eq. 12 prices the sole corners, 0 the foot's centre of mass (the ablation)."""

        zeros = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype)  # noqa: E731
        self.rng_counter = zeros(1, dtype=int)
        """The control-step counter of every world's random streams (``kernels.episode.world_rng``)."""
        self.action = zeros(n, NUM_ACTIONS)
        self.previous_action = zeros(n, NUM_ACTIONS)
        self.episode_step = zeros(n, dtype=int)
        self.episode_return = zeros(n)
        self.fresh = zeros(n, dtype=int)
        self.air_time = zeros(n, NUM_FEET)
        self.feet = make_foot_buffers(n)
        """Contact state and per-step foot statistics (``foot_contact.FootBuffers``); its arrays are
        also this env's attributes of the same names (checkpoints, resets and rewards use them)."""
        for name in FOOT_BUFFERS:
            setattr(self, name, getattr(self.feet, name))
        # per control step
        self.floor_contacts = zeros(n, dtype=int)
        self.leg_work = zeros(n)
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
        self.min_air_substeps, self.window_substeps = foot_event_substeps(cfg)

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
        return self.observation_manager.terms

    @property
    def privileged_slices(self) -> dict[str, slice]:
        """Where each part of the privileged observation lies (``kernels.observations``)."""
        return self.observation_manager.privileged_slices()

    @property
    def num_obs(self) -> int:
        return self.observation_manager.num_obs

    def command_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """``[num_obs]`` and ``[num_privileged]`` bools marking the command c_cmd (Eq. 3) in the policy
        observation and in the privileged one (whose first part is the noise-free policy observation)."""
        return self.observation_manager.command_masks()

    @property
    def num_privileged(self) -> int:
        return self.observation_manager.num_privileged

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    # ------------------------------------------------------------------ the control step (Warp side)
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
        self.reward_manager.compute(self, reward_terms, reward, done, timeout)
        self._pack_info(info, reward_terms)
        reset_masked(self, done)
        advance_episodes(self, done)
        self.observation_manager.observe(self, obs, privileged, history, base_velocity)

    def _act(self, actions: wp.array) -> None:
        """Step 1: PD targets from the actions (Eq. 5), remembering the previous action."""
        robot = self.config.robot
        wp.launch(
            apply_actions,
            dim=(self.num_envs, NUM_ACTIONS),
            inputs=[self.leg_actuator, self.leg_stand, robot.action_scale, robot.action_clip, actions],
            outputs=[self.action, self.previous_action, self.d.ctrl],
        )

    def _physics(self) -> None:
        """Step 2: the physics substeps, each followed by the foot-corner kernel (Eq. 2), the feet's contact
        forces and impact events, the contact budgets and the joint extremes."""
        n, m, d = self.num_envs, self.m, self.d
        cfg = self.config
        for buffer in (self.event_stats, self.peak_force, self.floor_contacts, self.leg_work, d.overflow):
            buffer.zero_()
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
                    self.use_corners,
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
                self.command_manager.command,
                self.reward_manager.episode_return_done,
                self.reward_manager.episode_length_done,
                self.reward_manager.fell,
                self.reward_manager.nan,
                self.d.overflow,
                reward_terms,
                self.reward_manager.reward_scale_dt,
                self.command_manager.k_range,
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
            commands = self.command_manager.checked(commands)
        with wp.ScopedDevice(self.device):
            outs = {name: wp.zeros(shape, dtype=float) for name, shape in dims.items()}
            if not getattr(self, "_warm", False):
                self._control_step(wp.zeros((n, NUM_ACTIONS), dtype=float), *outs.values())
                self._warm = True
            self.rng_counter.zero_()
            for buffer in outs.values():
                buffer.zero_()
            self.d.time.zero_()
            reset_masked(self, wp.ones(n, dtype=float))
            if commands is not None:
                self.command_manager.command.assign(commands)
            self.observation_manager.observe(
                self, outs["obs"], outs["privileged"], outs["history"], outs["base_velocity"]
            )
            wp.synchronize_device(self.device)
            return EnvStep(**{name: jnp.asarray(buffer.numpy()) for name, buffer in outs.items()})

    def set_base_force(self, force: np.ndarray) -> None:
        """Apply ``force`` ``[B, 3]`` (N, world frame) at the pelvis of every world from the next control
        step on, until set again (zeros to stop) or a world resets (``EventManager.set_base_force``)."""
        self.event_manager.set_base_force(self.d, force)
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

    def buffer(self, name: str) -> wp.array:
        """The per-world buffer ``name`` (of :attr:`SIMULATOR_STATE_ENV`, say): the env's own or a
        manager's (its ``STATE``)."""
        for manager in (self.command_manager, self.event_manager, self.observation_manager):
            if name in manager.STATE:
                return getattr(manager, name)
        return getattr(self, name)

    def _state_buffers(self) -> dict[str, wp.array]:
        return {
            **{f"data.{name}": getattr(self.d, name) for name in self.SIMULATOR_STATE_DATA},
            **{f"model.{name}": getattr(self.m, name) for name in self.SIMULATOR_STATE_MODEL},
            **{f"env.{name}": self.buffer(name) for name in self.SIMULATOR_STATE_ENV},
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

    # ------------------------------------------------------------------ K curriculum and Eq. 12's ramp
    def set_k_level(self, level: float, run: int | None = None) -> None:
        """Sample K from ``level`` (in [0, 1]) of the configured range at the following resets of run
        ``run`` (``None``: every run; ``CommandManager.set_k_level``). Call it between control steps."""
        self.command_manager.set_k_level(level, run)

    def set_noise_penalty_fraction(self, fraction: float, run: int | None = None) -> None:
        """Pay ``fraction`` (in [0, 1]) of Eq. 12's scale from the next control step on in run ``run``
        (``None``: every run; ``RewardManager.set_noise_penalty_fraction``). Call it between control
        steps."""
        self.reward_manager.set_noise_penalty_fraction(fraction, run)
        wp.synchronize_device(self.device)

    # ------------------------------------------------------------------ health and metadata
    def check_overflow(self, info: jax.Array | np.ndarray) -> None:
        """Raise ``SimulationError`` if any world overflowed its contact or constraint buffers."""
        column = np.asarray(info)[..., INFO_FIELDS.index("overflow")]
        bits = int(np.bitwise_or.reduce(column.astype(np.int64).ravel())) if column.size else 0
        if bits:
            raise SimulationError(overflow_message(bits, self.config))

    def check_diverged(self, info: jax.Array | np.ndarray) -> None:
        """Raise ``SimulationError`` if any world's state became non-finite (the env resets such a world:
        ``info``'s ``nan_reset``, ``[steps, worlds, fields]``): an evaluation's figures would be garbage."""
        resets = np.argwhere(np.asarray(info)[..., INFO_FIELDS.index("nan_reset")] > 0)
        if len(resets):
            step, world = resets[0][:2]
            raise SimulationError(
                f"the MuJoCo Warp simulation diverged (a non-finite state in world {world} at control step "
                f"{step}, {len(resets)} in all): stopped, nothing measured is kept"
            )

    def deployment_metadata(self, run: int = 0) -> dict[str, Any]:
        """What a runner on the robot needs beside the ONNX file (written to ``policy.json``) for the
        policy of run ``run``."""
        return deployment_metadata(self.configs[run], self.mj_model, self.layout)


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
