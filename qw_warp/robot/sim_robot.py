"""A simulated G1 that behaves as the robot does towards a runner: ``scripts/sim_robot.py``.

The model is the one ``play_mujoco.py`` walks (``policy.json``'s env config through
``qw_warp.sim.model.build_model``), but driven as the real robot's motors are: every position actuator
becomes a torque motor, and at every physics step (1 kHz or faster) each motor applies the driver's law
to the last ``LowCmd_`` it has,

    tau = kp (q* - q) + kd (dq* - dq) + tau_ff,   clamped to the motor's effort limit,

computed explicitly from the measured state. Training used MuJoCo's position actuators at 200 Hz,
whose damping ``implicitfast`` integrates implicitly; docs/BENCHMARKS.md (``scripts/bench_g1_runner.py``)
shows what the difference does to a shipped policy's walk.

The robot's sensors are what ``LowState_`` carries: motor q, dq and estimated torque, the pelvis IMU
(orientation, angular velocity in the pelvis frame, specific force from ``mj_objectAcceleration``), and
the remote, read from a script. Options add latency, lost messages, sensor noise and the faults the
safety tests need; ``like="unitree-mujoco"`` drives the motors as Unitree's own simulator does
(:attr:`SimOptions.like`). Foot impacts are measured by the project's one definition (``FootMeter``, fed with
MuJoCo's measurements as ``qw_warp.evaluation.sim2sim`` does) and summarised by
``qw_warp.evaluation.evaluate.summarize``.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, Literal

import mujoco
import numpy as np

from configs.env import G1_MOTORS, EnvConfig
from configs.serialize import from_dict
from qw_warp.errors import ConfigError
from qw_warp.evaluation.evaluate import Recording, Setting, summarize
from qw_warp.evaluation.sim2sim import (
    FootMeter,
    check_diverged,
    contact_measurements,
    corner_measurements,
    has_fallen,
)
from qw_warp.policy.onnx_policy import OnnxPolicy, read_policy_metadata
from qw_warp.robot.g1_runner import (
    SIM_MODE_MACHINE,
    G1Runner,
    LoopReport,
    MotorCommand,
    RobotState,
    SafetyLimits,
    ScriptedRemote,
    control_loop,
    messages_per_step,
    tilt,
)
from qw_warp.sim.model import build_model

PUSH_S = 0.2
"""How long ``push_at`` pushes (s)."""
GANTRY_SPRING = (2000.0, 200.0)
GANTRY_DAMPER = (200.0, 10.0)
"""The gantry's springs (N/m, N m/rad) and dampers (N s/m, N m s/rad) on the pelvis's position and
tilt."""
JOINT_FAULT_RAD = 0.5
"""How far past its range ``joint_fault_at`` reports the left knee (rad)."""
UNITREE_MUJOCO = "unitree-mujoco"
"""``SimOptions.like``: the ways of Unitree's simulator, ``unitree_mujoco``'s ``simulate_python``."""


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """How the simulated robot differs from a perfect one."""

    physics_hz: float = 1000.0
    """Physics steps (and motor-driver updates) per second."""
    like: Literal["unitree-mujoco"] | None = None
    """``"unitree-mujoco"``: the motors as Unitree's simulator drives them. It evaluates the drivers' law
    once per ``LowCmd_``, as the command arrives, on its sensors (which hold the joint state at the start
    of the last physics step), and holds that torque until the next ``LowCmd_``, every motor's whatever
    its mode; its ``LowState_`` (tick 0) reports those sensors. ``None``: the robot's drivers, the law at
    every physics step from the last command on the joint state of that step."""
    latency_s: float = 0.0
    """Each ``LowCmd_`` takes effect this long after it arrives."""
    drop: float = 0.0
    """Probability that a ``LowCmd_`` or a ``LowState_`` is lost."""
    noise_q: float = 0.0
    noise_dq: float = 0.0
    noise_gyro: float = 0.0
    """Standard deviations of Gaussian noise on the reported joint positions (rad), velocities (rad/s)
    and the gyro (rad/s)."""
    seed: int = 0
    mode_machine: int = SIM_MODE_MACHINE
    gantry_s: float = 3.5
    """The pelvis hangs from a gantry (a spring-damper to its standing position and upright) until
    then (s); 0: no gantry."""
    push_at: float | None = None
    push_n: float = 300.0
    """A lateral push of ``push_n`` newtons on the pelvis for ``PUSH_S`` from ``push_at`` (s)."""
    silence_at: float | None = None
    """From then on no ``LowState_`` is published."""
    nan_at: float | None = None
    """From then on the left knee's reported velocity is NaN."""
    joint_fault_at: float | None = None
    """From then on the left knee reads ``JOINT_FAULT_RAD`` past its range."""


def motor_model(config: EnvConfig, physics_hz: float) -> tuple[mujoco.MjModel, Any]:
    """The G1 model of ``config`` at ``physics_hz``, every actuator a torque motor (``ctrl`` is the
    torque, clamped to its effort limit by the actuator's force range)."""
    model, layout = build_model(config)
    model.opt.timestep = 1.0 / physics_hz
    model.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
    model.actuator_gainprm[:] = 0.0
    model.actuator_gainprm[:, 0] = 1.0
    model.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_NONE
    model.actuator_biasprm[:] = 0.0
    model.actuator_ctrllimited[:] = 0
    if not model.actuator_forcelimited.all():
        raise ConfigError("every G1 actuator needs a force range (its effort limit)")
    return model, layout


class SimRobot:
    """The simulated G1, advanced by the caller: :meth:`state` is what it reports, :meth:`receive`
    hands it a command, :meth:`advance` runs the physics.

    Args:
        folder: the policy folder (its ``policy.json`` gives the model).
        options: latency, losses, noise and faults.
        remote: the scripted remote.
        measure_from: record the walk for :meth:`summary` from this time (s); ``None``: record nothing.
    """

    def __init__(
        self,
        folder: pathlib.Path,
        options: SimOptions,
        remote: ScriptedRemote,
        measure_from: float | None = None,
    ):
        self.meta = read_policy_metadata(folder)
        self.config = from_dict(EnvConfig, self.meta["env_config"], where="policy.json env_config")
        self.options = options
        self.remote = remote
        self.model, self.layout = motor_model(self.config, options.physics_hz)
        model = self.model
        self.control_dt = 1.0 / self.meta["control_rate_hz"]
        self.substeps = int(round(self.control_dt * options.physics_hz))
        if abs(self.substeps / options.physics_hz - self.control_dt) > 1e-9:
            raise ConfigError("--physics-hz must be a whole multiple of the policy's control rate")
        joints = [model.joint(name).id for name in G1_MOTORS]
        self.qpos_adr = model.jnt_qposadr[joints]
        self.dof_adr = model.jnt_dofadr[joints]
        by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        self.actuator = np.array([by_joint[j] for j in joints])
        self.knee = G1_MOTORS.index("left_knee_joint")
        self.knee_high = model.jnt_range[joints[self.knee], 1]
        self.imu_site = model.site("imu_in_pelvis").id
        self.data = mujoco.MjData(model)
        self.data.qpos[:] = self.layout.qpos_stand
        self.hang = self.data.qpos[:3].copy()
        mujoco.mj_forward(model, self.data)
        self.rng = np.random.default_rng(options.seed)
        self.time = 0.0
        self.due = 0.0
        """The time :meth:`advance` was asked to reach (s): whole physics steps reach its nearest."""
        self.sensed = (self.data.qpos.copy(), self.data.qvel.copy())
        """``like="unitree-mujoco"``: ``qpos`` and ``qvel`` as its sensors hold them, at the start of the
        last physics step."""
        self.held = np.zeros(len(G1_MOTORS))
        """``like="unitree-mujoco"``: the torque of the last ``LowCmd_``, held until the next."""
        self.applied: MotorCommand | None = None
        self.pending: list[tuple[float, MotorCommand]] = []
        self.measure_from = measure_from
        self.series: dict[str, list[Any]] = {"before": [], "actuator_force": [], "qvel": []}
        """Per recorded physics step: the state it started from (``qpos``, ``qvel``, the solver's warm
        start, ``ctrl``, the force on the pelvis), and its actuator forces and joint velocities after."""
        self.steps: dict[str, list[np.ndarray]] = {"qpos": [], "qvel": []}
        """The state at the end of every recorded control step."""
        self.log: dict[str, list[Any]] = {key: [] for key in ("time", "q", "dq", "kp", "kd", "tau", "tilt")}
        """Every command applied: when (s), its targets, velocities, gains and torques ``[29]``, and the
        pelvis's tilt then (rad)."""

    def state(self) -> RobotState | None:
        """What the robot publishes now (``None`` when silent or lost)."""
        o, d = self.options, self.data
        if o.silence_at is not None and self.time >= o.silence_at:
            return None
        if o.drop and self.rng.random() < o.drop:
            return None
        qpos, qvel = self.sensed if o.like else (d.qpos, d.qvel)
        q, dq, gyro = qpos[self.qpos_adr].copy(), qvel[self.dof_adr].copy(), qvel[3:6].copy()
        for value, std in ((q, o.noise_q), (dq, o.noise_dq), (gyro, o.noise_gyro)):
            if std > 0:
                value += self.rng.normal(0.0, std, value.shape)
        if o.nan_at is not None and self.time >= o.nan_at:
            dq[self.knee] = np.nan
        if o.joint_fault_at is not None and self.time >= o.joint_fault_at:
            q[self.knee] = self.knee_high + JOINT_FAULT_RAD
        mujoco.mj_rnePostConstraint(self.model, d)
        acc = np.zeros(6)
        mujoco.mj_objectAcceleration(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self.imu_site, acc, 1)
        return RobotState(
            tick=0 if o.like else int(round(self.time * 1000)),
            mode_machine=o.mode_machine,
            q=q,
            dq=dq,
            tau=d.actuator_force[self.actuator].copy(),
            quaternion=qpos[3:7].copy(),
            gyro=gyro,
            accel=acc[3:].copy(),
            remote=self.remote.at(self.time),
        )

    def receive(self, cmd: MotorCommand) -> bool:
        """Hand the motors ``cmd`` (in effect after the latency); ``False`` if it was lost."""
        if self.options.drop and self.rng.random() < self.options.drop:
            return False
        self.pending.append((self.time + self.options.latency_s, cmd))
        return True

    def _torque(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """``[29]`` the motor drivers' torques for the applied command (none yet: zero) at the measured
        ``qpos`` and ``qvel``."""
        cmd = self.applied
        if cmd is None:
            return np.zeros(len(G1_MOTORS))
        q, dq = qpos[self.qpos_adr], qvel[self.dof_adr]
        tau = cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - dq) + cmd.tau
        return tau if self.options.like else np.where(cmd.enabled, tau, 0.0)

    def _gantry(self) -> np.ndarray:
        """``[6]`` the gantry's force and torque on the pelvis (world frame): springs and dampers to
        where the pelvis started, upright."""
        d = self.data
        rotation = d.xmat[self.layout.base_body].reshape(3, 3)
        force = GANTRY_SPRING[0] * (self.hang - d.qpos[:3]) - GANTRY_DAMPER[0] * d.qvel[:3]
        upright = np.cross(rotation[:, 2], [0.0, 0.0, 1.0])
        torque = GANTRY_SPRING[1] * upright - GANTRY_DAMPER[1] * (rotation @ d.qvel[3:6])
        return np.concatenate([force, torque])

    def advance(self, seconds: float) -> None:
        """Run the physics ``seconds`` further (the whole physics steps nearest to where that ends), the
        commands that have arrived taking effect at the start of each."""
        o, d, model = self.options, self.data, self.model
        base = self.layout.base_body
        self.due += seconds
        while self.time < self.due - 0.5 / o.physics_hz:
            while self.pending and self.pending[0][0] <= self.time + 1e-9:
                _, self.applied = self.pending.pop(0)
                if o.like:
                    self.held = self._torque(*self.sensed)
                for key in ("q", "dq", "kp", "kd", "tau"):
                    self.log[key].append(getattr(self.applied, key).tolist())
                self.log["time"].append(self.time)
                self.log["tilt"].append(tilt(d.qpos[3:7]))
            d.ctrl[self.actuator] = self.held if o.like else self._torque(d.qpos, d.qvel)
            d.xfrc_applied[base] = self._gantry() if self.time < o.gantry_s else 0.0
            if o.push_at is not None and o.push_at <= self.time < o.push_at + PUSH_S:
                d.xfrc_applied[base, 1] += o.push_n
            record = self.measure_from is not None and self.time + 0.5 / o.physics_hz > self.measure_from
            if record:  # copies only: the measurements are made afterwards, off the clock (summary)
                before = (
                    d.qpos.copy(),
                    d.qvel.copy(),
                    d.qacc_warmstart.copy(),
                    d.ctrl.copy(),
                    d.xfrc_applied[base].copy(),
                )
            if o.like:
                self.sensed = (d.qpos.copy(), d.qvel.copy())
            mujoco.mj_step(model, d)
            self.time += 1.0 / o.physics_hz
            check_diverged(d, "the simulated robot")
            if record:
                self.series["before"].append(before)
                self.series["actuator_force"].append(d.actuator_force.copy())
                self.series["qvel"].append(d.qvel.copy())
                if len(self.series["qvel"]) % self.substeps == 0:
                    self.steps["qpos"].append(d.qpos.copy())
                    self.steps["qvel"].append(d.qvel.copy())

    def summary(self, command: np.ndarray, warmup_s: float = 0.0) -> dict[str, Any]:
        """The recorded walk summarised as the evaluation summarises one (``summarize``); ``command``
        ``[5]`` is what the tracking figures compare with.

        Each recorded physics step is measured as ``walk_mujoco`` measures it, on the state it started
        from (``mj_forward`` on it gives the kinematics, contacts and contact forces that ``mj_step``
        computed): sole corners by ``mj_jac``, sole forces by ``mj_contactForce``, fed to FootMeter."""
        model, layout, substeps = self.model, self.layout, self.substeps
        n = len(self.steps["qpos"])
        if n == 0:
            raise ConfigError("nothing was recorded (the walk ended before --measure-from)")
        meter = FootMeter(self.config, model, layout, 1, model.opt.timestep)
        scratch = mujoco.MjData(model)
        rows, done = [], np.zeros((n, 1))
        lin_vel, forces = np.zeros((n, 3)), np.zeros((n, 2))
        fallen = False
        for step in range(n):
            meter.start_step()
            floor_contacts = 0
            for substep in range(substeps):
                i = step * substeps + substep
                qpos, qvel, warmstart, ctrl, push = self.series["before"][i]
                scratch.qpos[:], scratch.qvel[:], scratch.qacc_warmstart[:] = qpos, qvel, warmstart
                scratch.ctrl[:], scratch.xfrc_applied[layout.base_body] = ctrl, push
                mujoco.mj_forward(model, scratch)
                position, velocity = corner_measurements(model, scratch, layout, qvel)
                forces[step], others = contact_measurements(model, scratch, layout)
                floor_contacts += others
                low = position[..., 2].min(axis=1)
                meter.substep(
                    substep,
                    np.maximum(0.0, -velocity[..., 2].min(axis=1))[None],
                    low[None],
                    forces[step][None],
                    self.series["actuator_force"][i][None],
                    self.series["qvel"][i][None],
                )
            scratch.qpos[:] = self.steps["qpos"][step]
            if has_fallen(scratch, self.config.termination, floor_contacts) and not fallen:
                fallen, done[step] = True, 1.0
            rotation = np.zeros(9)
            mujoco.mju_quat2Mat(rotation, self.steps["qpos"][step][3:7])
            lin_vel[step] = rotation.reshape(3, 3).T @ self.steps["qvel"][step][:3]
            rows.append(meter.info_row(low[None], np.array([command[4]]), done[step]))
        force = forces[:, None]
        threshold = self.config.noise_penalty.contact_force_threshold
        recording = Recording(
            info=np.stack(rows),
            base_lin_vel=lin_vel[:, None],
            yaw_rate=np.array([q[5] for q in self.steps["qvel"]])[:, None],
            base_height=np.array([q[2] for q in self.steps["qpos"]])[:, None],
            foot_force=force,
            foot_contact=(force > threshold).astype(float),
            corner_vel=np.zeros((n, 1, 2, 4, 3)),
            done=done,
            commands=np.asarray(command, float)[None],
            control_dt=self.control_dt,
            settings=(Setting(*(float(c) for c in command)),),
            episodes=1,
        )
        h_max = self.config.noise_penalty.h_max
        return summarize(recording, 0, warmup_s, tuple(self.meta["joint_names"]), h_max)

    def forward_velocity(self) -> list[float]:
        """The pelvis's forward velocity (m/s, base frame) at the end of every recorded control step."""
        out = []
        rotation = np.zeros(9)
        for qpos, qvel in zip(self.steps["qpos"], self.steps["qvel"], strict=True):
            mujoco.mju_quat2Mat(rotation, qpos[3:7])
            out.append(float((rotation.reshape(3, 3).T @ qvel[:3])[0]))
        return out

    def fallen(self) -> bool:
        """Whether the robot lies on the floor now (the env's termination rule)."""
        _, others = contact_measurements(self.model, self.data, self.layout)
        return has_fallen(self.data, self.config.termination, others)


class InProcessLink:
    """A :class:`SimRobot` driven without DDS (``qw_warp.robot.g1_runner.Link``): every command sent advances
    it ``period`` (as ``sim_robot.py --lockstep`` does, a control period), until ``seconds`` of simulated
    time (as ``sim_robot.py --seconds`` ends; the runner's damping after that is not simulated), and the
    state it reaches is handed over as is, once (its tick is not looked at: Unitree's simulator's is 0)."""

    def __init__(self, robot: SimRobot, seconds: float, period: float):
        self.robot = robot
        self.seconds = seconds
        self.period = period
        self.last = robot.state()
        self.fresh = True
        """Whether :attr:`last` answers the last command and has not been handed over yet."""

    def latest(self, since: float) -> RobotState | None:
        return self.last

    def wait_newer(self, tick: int, timeout: float) -> RobotState | None:
        state, self.fresh = (self.last if self.fresh else None), False
        return state

    def send(self, cmd: MotorCommand) -> None:
        if self.robot.due >= self.seconds - 1e-9:
            return
        self.robot.receive(cmd)
        self.robot.advance(self.period)
        self.last, self.fresh = self.robot.state(), True


def walk_in_process(
    folder: pathlib.Path,
    remote: ScriptedRemote,
    seconds: float,
    options: SimOptions,
    limits: SafetyLimits,
    measure_from: float | None = None,
    send_hz: float | None = None,
) -> tuple[SimRobot, G1Runner, LoopReport]:
    """The runner and the simulated robot of ``sim_robot.py --lockstep --seconds <seconds + one period>``
    / ``deploy_g1.py --lockstep --seconds <seconds>`` in one process, without DDS: the same steps, with
    nothing between them but a function call. With ``send_hz`` the runner sends that many commands a
    second, each advancing the robot by one ``1 / send_hz`` (default: one per control period)."""
    robot = SimRobot(folder, options, remote, measure_from)
    runner = G1Runner(OnnxPolicy(folder), limits)
    steps = int(round(seconds / runner.dt))
    period = runner.dt / messages_per_step(send_hz or 1.0 / runner.dt, runner.dt)
    link = InProcessLink(robot, (steps + 1) * runner.dt, period)
    report = control_loop(runner, link, steps, lockstep=True, say=lambda line: None, send_hz=send_hz)
    return robot, runner, report
