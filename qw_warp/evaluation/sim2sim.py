"""Sim-to-sim: shipped policies in plain C MuJoCo, as a robot runner would run them.

The runner side reads only ``policy.json`` (joint order, standing pose, scales, gains, rates, command
layout) and ``policy.onnx`` (through onnxruntime), with the observation builder and policy stepper that
the robot runner uses too (``qw_warp.policy.onnx_policy``). The simulator side is the same G1 model, built by
``qw_warp.sim.model`` from the env config stored in ``policy.json``, stepped by ``mujoco.mj_step``. Per
policy step (50 Hz): build ``o_t`` (Eq. 3, with the training's observation noise), shift the history,
run the ONNX policy, set the PD targets (Eq. 5), then the physics substeps.

A policy of Unitree's ``unitree_rl_lab`` (a folder with ``params/deploy.yaml``) walks here too, and only
here: ``UnitreeRunner`` builds its observation and targets by ``qw_warp.policy.unitree``'s rules on the
same G1 model with its own gains (``unitree_env_config``); why C MuJoCo and not the Warp env is said
there. ``simulated_policy`` tells the two kinds of folder apart for every caller.

Foot quantities are measured with MuJoCo's own API, not a copy of the Warp formulas: corner velocities
from ``mj_jac`` at the corner points, sole forces from ``mj_contactForce``. They are then fed to the
same Warp function that defines the impact events, Eq. 12's inputs and the joint extremes in training
(``foot_statistics_substep``, ``joint_extremes``, on Warp's CPU device), so that both simulators are
measured by one definition (``tests/test_sim2sim.py`` checks the MuJoCo measurements against the
Warp kernels on random states to 1e-5). The output is a ``qw_warp.evaluation.evaluate.Recording``, summarised
by
the same code as the Warp evaluation.

``stiff_contact_config`` makes the reference for forces and sound: a 1 ms physics step with the PD
computed at every step and floor contacts with a 3 ms time constant (see there).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Any

import mujoco
import numpy as np
import warp as wp

from configs.env import EnvConfig, TerminationConfig
from configs.serialize import from_dict
from qw_warp.errors import ConfigError, SimulationError
from qw_warp.evaluation.evaluate import PUSH_DURATION_S, Recording, Setting, nominal_height
from qw_warp.kernels.foot_contact import foot_statistics_substep, make_foot_buffers
from qw_warp.kernels.joint_extremes import joint_extremes
from qw_warp.policy.onnx_policy import OnnxPolicy, projected_gravity, read_policy_metadata
from qw_warp.policy.unitree import UnitreeStepper, is_unitree_folder, read_deploy_config
from qw_warp.policy.unitree_env import unitree_env_config
from qw_warp.sim.env import INFO_FIELDS, event_fields
from qw_warp.sim.metrics import FEET, foot_event_substeps
from qw_warp.sim.model import RobotLayout, build_model

STIFF_TIMESTEP_S = 0.001
STIFF_CONTACT_TIMECONST_S = 0.003


def stiff_contact_config(config: EnvConfig) -> tuple[EnvConfig, np.ndarray]:
    """The stiff-contact reference: ``config`` at a 1 ms physics step (the PD at 1 kHz, the policy still
    at 50 Hz), and the contact ``solref`` to write on the floor and every robot geom: a 3 ms time
    constant, critically damped.

    Why these numbers: MuJoCo's default contact is a spring-damper with a 20 ms time constant, which at
    the training's 5 ms step spreads a landing's force over 20 ms or more, so it looks like weight
    acceptance and no impact peak ever shows. A rubber sole on a hard floor stops a foot in a few
    milliseconds. MuJoCo keeps a contact's time constant at two physics steps or more, so 3 ms needs a
    step of 1.5 ms or less; 1 ms gives three steps per time constant, and the 20 ms impulse window then
    spans 20 steps. Nothing else changes, so the gait is the policy's own.
    """
    substeps = int(round(config.sim.control_dt / STIFF_TIMESTEP_S))
    sim = dataclasses.replace(config.sim, timestep=STIFF_TIMESTEP_S, substeps=substeps)
    return dataclasses.replace(config, sim=sim), np.array([STIFF_CONTACT_TIMECONST_S, 1.0])


def base_rotation(qpos: np.ndarray) -> np.ndarray:
    """``[3, 3]`` pelvis-to-world rotation from the free joint's (w, x, y, z) quaternion."""
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, qpos[3:7] / np.linalg.norm(qpos[3:7]))
    return rotation.reshape(3, 3)


class PolicyRunner(OnnxPolicy):
    """:class:`qw_warp.policy.onnx_policy.OnnxPolicy` for walks simulated in C MuJoCo: the observation read
    from each walk's ``MjData``, the targets written to its position actuators.

    Args:
        folder: the policy folder.
        model: the simulated model (joints and actuators are looked up in it by name).
        walks: how many walks step in lockstep (one ONNX call per control step for all).
        observation_noise: ``[4]`` uniform noise levels (base angular velocity, gravity, joint positions,
            joint velocities, in unscaled units) added before scaling, as training does; zeros: none.
        seed: seed of the observation noise.
    """

    def __init__(
        self,
        folder: pathlib.Path,
        model: mujoco.MjModel,
        walks: int = 1,
        observation_noise: np.ndarray | None = None,
        seed: int = 0,
    ):
        super().__init__(folder, walks, observation_noise, seed)
        self.qpos_adr, self.dof_adr, self.actuator = joint_addresses(model, self.joint_names)
        held = [h["joint"] for h in self.meta["held_joints"]]
        _, _, held_actuators = joint_addresses(model, held)
        self.held = [(a, h["target"]) for a, h in zip(held_actuators, self.meta["held_joints"], strict=True)]

    def observe_one(self, data: mujoco.MjData, command: np.ndarray, walk: int = 0) -> np.ndarray:
        """``o_t`` of one walk (Eq. 3)."""
        return self.observation(*policy_readings(data, self.qpos_adr, self.dof_adr), command, walk)

    def observe(self, datas: list[mujoco.MjData], commands: np.ndarray) -> np.ndarray:
        """``[walks, n_obs]`` observations; the history shifts by one (or is filled at the start)."""
        obs = np.stack([self.observe_one(d, commands[w], w) for w, d in enumerate(datas)])
        self.push(obs)
        return obs

    def act(self, datas: list[mujoco.MjData]) -> None:
        """Run the policy on the history and set every walk's PD targets (Eq. 5)."""
        targets = self.infer()
        for walk, data in enumerate(datas):
            data.ctrl[self.actuator] = targets[walk]
            for actuator, target in self.held:
                data.ctrl[actuator] = target


def policy_readings(
    data: mujoco.MjData, qpos_adr: np.ndarray, dof_adr: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What a policy reads of a walk's ``MjData``: the pelvis's angular velocity (rad/s, pelvis frame:
    the free joint's ``qvel[3:6]``), the gravity direction in the pelvis frame, and the positions (rad)
    and velocities (rad/s) of the joints at ``qpos_adr`` / ``dof_adr``, in that order."""
    return data.qvel[3:6], projected_gravity(data.qpos[3:7]), data.qpos[qpos_adr], data.qvel[dof_adr]


def joint_addresses(model: mujoco.MjModel, joints: tuple[str, ...] | list[str]) -> tuple[np.ndarray, ...]:
    """The qpos and dof address of each of ``joints`` and the actuator that drives it, found by name.

    Raises:
        ConfigError: naming a joint the model lacks, or one no actuator drives.
    """
    by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
    ids = []
    for joint in joints:
        index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if index < 0 or index not in by_joint:
            raise ConfigError(f"the G1 model has no {'actuated ' if index >= 0 else ''}joint named {joint!r}")
        ids.append(index)
    return (
        np.array([model.jnt_qposadr[i] for i in ids]),
        np.array([model.jnt_dofadr[i] for i in ids]),
        np.array([by_joint[i] for i in ids]),
    )


class UnitreeRunner(UnitreeStepper):
    """:class:`qw_warp.policy.unitree.UnitreeStepper` for walks simulated in C MuJoCo: each policy joint's
    state read from, and its target written to, the model joint of the same name and its position
    actuator (whose kp and kd are the policy's: ``unitree_env_config``).

    Args:
        folder: the ``unitree_rl_lab`` policy folder.
        model: the simulated model.
        walks: how many walks step in lockstep.
        observation_noise: ``[4]`` uniform noise levels, as :class:`PolicyRunner`'s.
        seed: seed of the observation noise.
    """

    def __init__(
        self,
        folder: pathlib.Path,
        model: mujoco.MjModel,
        walks: int = 1,
        observation_noise: np.ndarray | None = None,
        seed: int = 0,
    ):
        super().__init__(folder, walks, observation_noise, seed)
        self.qpos_adr, self.dof_adr, self.actuator = joint_addresses(model, self.deploy.joint_names)

    def frame_of(self, data: mujoco.MjData, command: np.ndarray, walk: int = 0) -> dict[str, np.ndarray]:
        """One walk's raw frame (``UnitreeStepper.frame``) from its ``MjData``."""
        return self.frame(*policy_readings(data, self.qpos_adr, self.dof_adr), command, walk)

    def observe(self, datas: list[mujoco.MjData], commands: np.ndarray) -> np.ndarray:
        """``[walks, N]`` observations, after each term's history shifts by one (or is filled)."""
        self.push([self.frame_of(d, commands[w], w) for w, d in enumerate(datas)])
        return self.observation()

    def act(self, datas: list[mujoco.MjData]) -> None:
        """Run the policy on the observation and set every walk's targets on its actuators."""
        targets = self.infer()
        for walk, data in enumerate(datas):
            data.ctrl[self.actuator] = targets[walk]


def corner_measurements(
    model: mujoco.MjModel, data: mujoco.MjData, layout: RobotLayout, qvel: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and velocities ``[2, 4, 3]`` of the sole corners, from ``mj_jac`` at each corner
    point (the velocity of the body-fixed point there, Eq. 2), for the state whose kinematics ``data``
    holds and whose joint velocity is ``qvel`` (after ``mj_step``, the state it integrated from:
    pass the velocity from before the step)."""
    position = np.zeros((2, 4, 3))
    velocity = np.zeros((2, 4, 3))
    jacp = np.zeros((3, model.nv))
    for foot, body in enumerate(layout.foot_body):
        rotation = data.xmat[body].reshape(3, 3)
        for i, local in enumerate(layout.corner_local[foot]):
            point = data.xpos[body] + rotation @ local
            mujoco.mj_jac(model, data, jacp, None, point, body)
            position[foot, i], velocity[foot, i] = point, jacp @ qvel
    return position, velocity


def contact_measurements(
    model: mujoco.MjModel, data: mujoco.MjData, layout: RobotLayout
) -> tuple[np.ndarray, int]:
    """Each foot's total sole normal force against the floor (N, ``mj_contactForce``) and the number of
    floor contacts of other robot geoms (a fall)."""
    forces, others = np.zeros(2), 0
    force6 = np.zeros(6)
    floor = layout.floor_geom
    for c in range(data.ncon):
        contact = data.contact[c]
        if floor not in (contact.geom1, contact.geom2):
            continue
        other = contact.geom2 if contact.geom1 == floor else contact.geom1
        foot = layout.geom_foot[other]
        if foot < 0:
            others += 1
            continue
        mujoco.mj_contactForce(model, data, c, force6)
        forces[foot] += max(force6[0], 0.0)
    return forces, others


def has_fallen(data: mujoco.MjData, termination: TerminationConfig, floor_contacts: int) -> bool:
    """Whether the walk in ``data`` has fallen, as the env's termination says: the pelvis below
    ``min_base_height`` or tilted past ``max_tilt``, a robot geom other than a sole on the floor
    (``floor_contacts`` of them this control step), or a non-finite state."""
    up = -projected_gravity(data.qpos[3:7])[2]
    return bool(
        data.qpos[2] < termination.min_base_height
        or up < math.cos(termination.max_tilt)
        or floor_contacts > 0
        or not np.all(np.isfinite(data.qpos))
    )


DIVERGED = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)
"""MuJoCo's warnings of a diverged simulation: a position, velocity or acceleration that is not finite
or huge, after which ``mj_step`` resets the state and goes on as if nothing had happened."""


def check_diverged(data: mujoco.MjData, what: str) -> None:
    """Raise ``SimulationError`` when the simulation in ``data`` (``what``: which, for the message) has
    diverged: a :data:`DIVERGED` warning, or a state that is not finite. Its figures would be garbage."""
    warned = [w for w in DIVERGED if data.warning[w].number > 0]
    if warned or not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
        reason = ", ".join(mujoco.mjtWarning(w).name.removeprefix("mjWARN_") for w in warned)
        raise SimulationError(
            f"{what} diverged at t = {data.time:.3f} s ({reason or 'a non-finite state'}): stopped, "
            "nothing measured is kept"
        )


class FootMeter:
    """The Warp kernels that define the foot statistics, fed with MuJoCo's measurements of ``walks``
    walks; one launch per physics substep, read out per control step in the env's ``info`` layout."""

    def __init__(
        self, config: EnvConfig, model: mujoco.MjModel, layout: RobotLayout, walks: int, timestep: float
    ):
        wp.init()
        self.device = wp.get_device("cpu")
        pen = config.noise_penalty
        self.threshold = pen.contact_force_threshold
        timed = dataclasses.replace(config, sim=dataclasses.replace(config.sim, timestep=timestep))
        self.min_air, self.window = foot_event_substeps(timed)
        self.timestep = timestep
        self.layout = layout
        self.leg_actuator = wp.array(layout.leg_actuator, dtype=int, device=self.device)
        self.leg_dof = wp.array(layout.leg_dof_adr, dtype=int, device=self.device)
        z = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype, device=self.device)  # noqa: E731
        n = walks
        self.feet = make_foot_buffers(n, self.device)
        self.torque_max, self.torque_min = z(n, 12), z(n, 12)
        self.velocity_max, self.velocity_min = z(n, 12), z(n, 12)
        self.leg_work = z(n)
        self.walks = n

    def start_step(self) -> None:
        for buffer in (self.feet.event_stats, self.feet.peak_force, self.leg_work):
            buffer.zero_()

    def substep(
        self,
        substep: int,
        speed: np.ndarray,
        height: np.ndarray,
        force: np.ndarray,
        actuator_force: np.ndarray,
        qvel: np.ndarray,
    ) -> None:
        """One physics substep of every walk: ``[walks, 2]`` fastest corner speeds, lowest corner heights
        and sole forces; ``[walks, nu]`` actuator forces and ``[walks, nv]`` joint velocities."""
        array = lambda x: wp.array(np.asarray(x, np.float32), dtype=float, device=self.device)  # noqa: E731
        wp.launch(
            foot_statistics_substep,
            dim=(self.walks, 2),
            inputs=[
                self.threshold,
                self.min_air,
                self.window,
                self.timestep,
                substep,
                array(speed),
                array(height),
                array(force),
            ],
            outputs=[self.feet],
            device=self.device,
        )
        wp.launch(
            joint_extremes,
            dim=(self.walks, 12),
            inputs=[
                self.leg_actuator,
                self.leg_dof,
                substep,
                self.timestep,
                array(actuator_force),
                array(qvel),
            ],
            outputs=[self.torque_max, self.torque_min, self.velocity_max, self.velocity_min, self.leg_work],
            device=self.device,
        )

    def info_row(self, foot_height: np.ndarray, k: np.ndarray, fell: np.ndarray) -> np.ndarray:
        """``[walks, len(INFO_FIELDS)]`` for this control step (columns MuJoCo does not give are NaN)."""
        row = np.full((self.walks, len(INFO_FIELDS)), np.nan, np.float32)

        def put(name: str, values: np.ndarray) -> None:
            row[:, INFO_FIELDS.index(name)] = values

        for foot, side in enumerate(FEET):
            put(f"v_max_{side}", self.feet.v_max.numpy()[:, foot])
            put(f"h_at_v_max_{side}", self.feet.h_at_v_max.numpy()[:, foot])
            put(f"peak_force_{side}", self.feet.peak_force.numpy()[:, foot])
            put(f"foot_height_{side}", foot_height[:, foot])
        put("k", k)
        put("fell", fell)
        put("leg_work", self.leg_work.numpy())
        events = self.feet.event_stats.numpy().reshape(self.walks, -1)
        for i, name in enumerate(event_fields()):
            put(name, events[:, i])
        for j in range(12):
            put(f"torque_max_{j}", self.torque_max.numpy()[:, j])
            put(f"torque_min_{j}", self.torque_min.numpy()[:, j])
            put(f"joint_vel_max_{j}", self.velocity_max.numpy()[:, j])
            put(f"joint_vel_min_{j}", self.velocity_min.numpy()[:, j])
        return row


@dataclasses.dataclass(frozen=True)
class MujocoWalkModel:
    """The C MuJoCo simulation of a policy: its env config (``stiff_contact_config``'s with ``stiff``),
    the compiled model and its layout, and the physics substeps per control step."""

    config: EnvConfig
    model: mujoco.MjModel
    layout: RobotLayout
    substeps: int
    control_dt: float


def walk_model(env_config: EnvConfig, control_dt: float, stiff: bool, rate: str) -> MujocoWalkModel:
    """The G1 model of ``env_config`` stepped ``control_dt`` per policy step (with ``stiff``: the
    stiff-contact reference); ``rate`` names where the policy's rate comes from, for the error.

    Raises:
        ConfigError: if ``control_dt`` is not a whole number of physics steps.
    """
    solref = None
    if stiff:
        env_config, solref = stiff_contact_config(env_config)
    model, layout = build_model(env_config)
    if solref is not None:
        model.geom_solref[:] = solref
    substeps = int(round(control_dt / model.opt.timestep))
    if substeps < 1 or abs(substeps * model.opt.timestep - control_dt) > 1e-9:
        raise ConfigError(
            f"{rate} ({control_dt:g} s per policy step) is not a whole number of the model's "
            f"{model.opt.timestep:g} s physics steps"
        )
    return MujocoWalkModel(env_config, model, layout, substeps, control_dt)


def mujoco_walk_model(meta: dict[str, Any], stiff: bool = False) -> MujocoWalkModel:
    """The G1 model of ``policy.json``'s ``env_config`` (with ``stiff``: the stiff-contact reference)."""
    env_config = from_dict(EnvConfig, meta["env_config"], where="policy.json env_config")
    return walk_model(env_config, 1.0 / meta["control_rate_hz"], stiff, "policy.json's control rate")


@dataclasses.dataclass(frozen=True)
class SimulatedPolicy:
    """A policy folder as C MuJoCo walks it: qw-warp's (``policy.json``) or ``unitree_rl_lab``'s
    (``params/deploy.yaml``).

    Attributes:
        folder: the policy folder.
        sim: its simulation.
        unitree: whether it is a ``unitree_rl_lab`` policy (which takes no base-height or K command).
    """

    folder: pathlib.Path
    sim: MujocoWalkModel
    unitree: bool

    def runner(
        self, walks: int, observation_noise: np.ndarray | None = None, seed: int = 0
    ) -> PolicyRunner | UnitreeRunner:
        """A runner of the policy for ``walks`` walks on this simulation."""
        kind = UnitreeRunner if self.unitree else PolicyRunner
        return kind(self.folder, self.sim.model, walks, observation_noise, seed)

    def commands(self, settings: list[Setting], episodes: int) -> np.ndarray:
        """``[len(settings) * episodes, 5]``: each setting's command, ``episodes`` times. The nominal base
        height fills a setting without one; a ``unitree_rl_lab`` policy's base height and K are NaN (it
        takes neither)."""
        height = math.nan if self.unitree else nominal_height(self.sim.config)
        rows = np.array([s.command(height) for s in settings], float)
        if self.unitree:
            rows[:, 3:] = math.nan
        return np.repeat(rows, episodes, axis=0)


def simulated_policy(folder: pathlib.Path, stiff: bool = False) -> SimulatedPolicy:
    """The policy in ``folder`` on its C MuJoCo model (with ``stiff``: the stiff-contact reference)."""
    if is_unitree_folder(folder):
        deploy = read_deploy_config(folder)
        sim = walk_model(unitree_env_config(deploy), deploy.step_dt, stiff, "deploy.yaml's step_dt")
        return SimulatedPolicy(folder, sim, unitree=True)
    return SimulatedPolicy(folder, mujoco_walk_model(read_policy_metadata(folder), stiff), unitree=False)


def start_walks(
    sim: MujocoWalkModel, walks: int, rng: np.random.Generator, noise: bool
) -> list[mujoco.MjData]:
    """``walks`` walks at the standing pose, each with its own uniform joint noise
    (``randomization.init_joint_noise``, drawn from ``rng`` walk after walk; none without ``noise``)."""
    joint_noise = sim.config.randomization.init_joint_noise if noise else 0.0
    datas = []
    for _ in range(walks):
        data = mujoco.MjData(sim.model)
        data.qpos[:] = sim.layout.qpos_stand
        data.qpos[sim.layout.leg_qpos_adr] += rng.uniform(-joint_noise, joint_noise, size=12)
        data.ctrl[:] = sim.layout.ctrl_stand
        mujoco.mj_forward(sim.model, data)
        datas.append(data)
    return datas


def observation_noise_levels(config: EnvConfig, noise: bool) -> np.ndarray:
    """The training's observation noise levels for :class:`PolicyRunner` (zeros without ``noise``)."""
    obs = config.observations
    if not (obs.noise and noise):
        return np.zeros(4)
    return np.array([obs.ang_vel_noise, obs.gravity_noise, obs.joint_pos_noise, obs.joint_vel_noise])


@dataclasses.dataclass(frozen=True)
class PhysicsStep:
    """What one control step's physics measured, per walk: ``info`` ``[walks, len(INFO_FIELDS)]`` (the
    env's layout), the lowest corner heights and sole forces ``[walks, 2]`` and the corner velocities
    ``[walks, 2, 4, 3]`` of its last substep (as the env's ``corner_vel``), ``fell`` ``[walks]`` (1 for
    a walk that fell in it) and per substep the sole forces and fastest corner speeds
    ``[substeps, walks, 2]``."""

    info: np.ndarray
    low: np.ndarray
    force: np.ndarray
    corner_vel: np.ndarray
    fell: np.ndarray
    substep_force: np.ndarray
    substep_speed: np.ndarray


def step_physics(
    sim: MujocoWalkModel, datas: list[mujoco.MjData], alive: np.ndarray, meter: FootMeter, k: np.ndarray
) -> PhysicsStep:
    """The physics substeps of one control step for every walk still ``alive`` (the PD targets and
    external forces set), measured by ``meter``, then the fall check of the env's termination rule."""
    model, layout = sim.model, sim.layout
    walks = len(datas)
    term = sim.config.termination
    meter.start_step()
    floor_contacts = np.zeros(walks, int)
    forces, speeds = np.zeros((sim.substeps, walks, 2)), np.zeros((sim.substeps, walks, 2))
    low = np.zeros((walks, 2))
    corner_vel = np.zeros((walks, 2, 4, 3))
    for substep in range(sim.substeps):
        speed, force = speeds[substep], forces[substep]
        for w, data in enumerate(datas):
            if not alive[w]:
                continue
            qvel_before = data.qvel.copy()
            mujoco.mj_step(model, data)
            # mj_step leaves the kinematics and contacts of the state it integrated from, as
            # mujoco_warp.step does: the corner and force measurements describe that state.
            position, corner_vel[w] = corner_measurements(model, data, layout, qvel_before)
            velocity = corner_vel[w]
            speed[w] = np.maximum(0.0, -velocity[..., 2].min(axis=1))
            low[w] = position[..., 2].min(axis=1)
            force[w], others = contact_measurements(model, data, layout)
            floor_contacts[w] += others
        actuator_force = np.stack([d.actuator_force for d in datas])
        qvel = np.stack([d.qvel for d in datas])
        meter.substep(substep, speed, low, force, actuator_force, qvel)
    fell = np.zeros(walks)
    for w, data in enumerate(datas):
        if alive[w]:
            check_diverged(data, f"the C MuJoCo simulation of walk {w}")
        if alive[w] and has_fallen(data, term, floor_contacts[w]):
            fell[w] = 1.0
    info = meter.info_row(low, k, fell)
    return PhysicsStep(info, low, forces[-1].copy(), corner_vel, fell, forces, speeds)


def walk_mujoco(
    folder: pathlib.Path,
    settings: list[Setting],
    episodes: int,
    seconds: float,
    seed: int = 0,
    stiff: bool = False,
    video: VideoWriter | None = None,
    series: bool = False,
    noise: bool = True,
) -> tuple[Recording, dict[str, np.ndarray]]:
    """Walk the policy in ``folder`` (qw-warp's or ``unitree_rl_lab``'s: ``simulated_policy``) in C
    MuJoCo, ``episodes`` walks per setting in lockstep.

    As the Warp evaluation does: each walk starts from the standing pose with uniform joint noise
    (``randomization.init_joint_noise``) drawn from its own seed, sees the training's observation noise,
    and is pushed as its setting says; a walk that falls stops there. Without ``noise`` every walk starts
    from the standing pose itself and observes without noise, as the Warp evaluation's paired reference
    does (``qw_warp.evaluation.evaluate.evaluation_config``). With ``stiff`` the physics is
    ``stiff_contact_config``'s. ``video`` renders walk 0. With ``series``, also returns walk 0's
    per-substep sole forces and fastest corner speeds (``force``, ``speed`` ``[S, 2]``, ``time`` ``[S]``).

    Returns the ``Recording`` (base velocity in the base frame, as the env's) and the series.
    """
    policy = simulated_policy(folder, stiff)
    sim = policy.sim
    env_config, model, layout = sim.config, sim.model, sim.layout
    control_dt = sim.control_dt
    commands = policy.commands(settings, episodes)
    walks = len(commands)
    datas = start_walks(sim, walks, np.random.default_rng(seed), noise)
    runner = policy.runner(walks, observation_noise_levels(env_config, noise), seed=seed + 1)
    meter = FootMeter(env_config, model, layout, walks, model.opt.timestep)
    steps = int(round(seconds / control_dt))
    push_y = np.repeat([s.push_y for s in settings], episodes)
    push_start = np.repeat([int(round(s.push_start_s / control_dt)) for s in settings], episodes)
    push_steps = int(round(PUSH_DURATION_S / control_dt))
    alive = np.ones(walks, bool)
    columns: dict[str, list[np.ndarray]] = {
        key: [] for key in ("info", "lin_vel", "yaw", "height", "force", "contact", "corners", "done")
    }
    trace: dict[str, list] = {"force": [], "speed": []}
    base = layout.base_body
    for step in range(steps):
        runner.observe(datas, commands)
        runner.act(datas)
        pushing = (push_y != 0.0) & (step >= push_start) & (step < push_start + push_steps)
        for w, data in enumerate(datas):
            data.xfrc_applied[base, :] = 0.0
            data.xfrc_applied[base, 1] = push_y[w] if pushing[w] else 0.0
        measured = step_physics(sim, datas, alive, meter, commands[:, 4])
        if series:
            trace["force"].extend(measured.substep_force[:, 0].copy())
            trace["speed"].extend(measured.substep_speed[:, 0].copy())
        lin_vel = np.stack([base_rotation(d.qpos).T @ d.qvel[:3] for d in datas])
        columns["info"].append(measured.info)
        columns["lin_vel"].append(lin_vel)
        columns["yaw"].append(np.array([d.qvel[5] for d in datas]))
        columns["height"].append(np.array([d.qpos[2] for d in datas]))
        columns["force"].append(measured.force)
        columns["contact"].append(
            (measured.force > env_config.noise_penalty.contact_force_threshold).astype(float)
        )
        columns["corners"].append(measured.corner_vel)
        columns["done"].append(measured.fell)
        if video is not None:
            video.offer(step, datas[0].qpos)
        alive &= measured.fell == 0
    recording = Recording(
        info=np.stack(columns["info"]),
        base_lin_vel=np.stack(columns["lin_vel"]),
        yaw_rate=np.stack(columns["yaw"]),
        base_height=np.stack(columns["height"]),
        foot_force=np.stack(columns["force"]),
        foot_contact=np.stack(columns["contact"]),
        corner_vel=np.stack(columns["corners"]),
        done=np.stack(columns["done"]),
        commands=commands,
        control_dt=control_dt,
        settings=tuple(settings),
        episodes=episodes,
    )
    out = {}
    if series:
        out = {
            "force": np.asarray(trace["force"]),
            "speed": np.asarray(trace["speed"]),
            "time": np.arange(len(trace["force"])) * model.opt.timestep,
        }
    return recording, out


class VideoWriter:
    """Offscreen frames of the walk with the visual meshes, saved as an animated GIF (Pillow).

    The visual model has the same joints as the simulated one, so each frame copies ``qpos`` into it
    (every ``stride``-th control step, played at ``fps``); the camera tracks the pelvis. Needs an
    OpenGL backend (``MUJOCO_GL=egl`` or ``osmesa``).
    """

    def __init__(self, env_config: EnvConfig, stride: int, fps: float, width: int = 480, height: int = 360):
        self.model, _ = build_model(env_config, visual=True)
        self.data = mujoco.MjData(self.model)
        try:
            self.renderer = mujoco.Renderer(self.model, height, width)
        except Exception as err:  # no OpenGL context on this machine
            raise ConfigError(
                f"offscreen rendering is unavailable ({err}); try MUJOCO_GL=egl or osmesa"
            ) from err
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = self.model.body(env_config.robot.base_body).id
        self.camera.distance, self.camera.elevation, self.camera.azimuth = 2.5, -15.0, 120.0
        self.fps, self.stride = fps, stride
        self.frames: list[np.ndarray] = []

    def offer(self, step: int, qpos: np.ndarray) -> None:
        """Render ``qpos`` if control step ``step`` falls on the stride."""
        if step % self.stride:
            return
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        self.frames.append(self.renderer.render().copy())

    def save(self, path: pathlib.Path) -> None:
        from PIL import Image

        images = [Image.fromarray(frame) for frame in self.frames]
        tmp = path.with_name(f".{path.name}.tmp")
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / self.fps),
            loop=0,
        )
        tmp.replace(path)
