"""A minimal C MuJoCo runner of a shipped policy, from ``policy.json`` and ``policy.onnx`` alone.

What a robot integrator would write from the files and their documentation, with nothing of this
project: it uses only ``json``, ``math``, ``os``, ``pathlib``, ``mujoco``, ``onnxruntime`` and
``numpy`` (``tests/test_minimal_runner.py`` checks that it imports neither ``qw_warp`` nor ``configs``).
Everything it knows about the simulation comes from ``policy.json``'s ``simulation`` section (format
``qw-warp policy 2``):

* the model: ``$MENAGERIE_ROOT/<simulation.model.file>``, mesh geoms and meshes deleted, the options,
  every actuator's PD gains and effort limit, every collision geom's filter bits and contact
  parameters, the contact exclusions, and a floor plane at z = 0 with ``simulation.floor_geom``'s;
* the start: ``simulation.initial_qpos``, at rest;
* the control loop: at ``control_rate_hz``, the observation from ``observation_terms`` /
  ``observation_scales`` / ``gait`` (the history filled with the first observation, ``last_action``
  zeros at the start), the ONNX policy, PD targets ``standing_pose + clip(action) * action_scale``, the
  held joints at their targets, then ``pd_rate_hz / control_rate_hz`` physics steps;
* impact events from ``simulation.feet``: per physics step, each foot's sole normal force
  (``mj_contactForce`` over its sole capsules' floor contacts) and its corners' velocities (``mj_jac``
  at the corner points with the joint velocity from before ``mj_step``, whose kinematics ``mj_step``
  leaves in ``data``); an onset is a step whose force exceeds the threshold after at least one step at
  or below it, a touchdown after ``touchdown_min_air_s`` or more, else a re-contact; its impact
  velocity is the fastest-descending corner's downward speed; its force window (``impact_window_s``
  from the onset, or up to the next onset) gives the peak force and the impulse.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
from dataclasses import dataclass

import mujoco
import numpy as np

EVENT_KINDS = ("touchdown", "recontact")


def load_metadata(folder: pathlib.Path) -> dict:
    return json.loads((pathlib.Path(folder) / "policy.json").read_text())


# ---------------------------------------------------------------------------------- the model
def _enum(enum_type, prefix: str, name: str):
    return getattr(enum_type, prefix + name.upper())


def build_model(meta: dict, menagerie_root: str | None = None) -> mujoco.MjModel:
    """The simulated G1, rebuilt from ``meta["simulation"]``."""
    sim = meta["simulation"]
    root = pathlib.Path(menagerie_root or os.environ["MENAGERIE_ROOT"])
    spec = mujoco.MjSpec.from_file(str(root / sim["model"]["file"]))

    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)

    option = sim["option"]
    spec.option.timestep = option["timestep"]
    spec.option.integrator = _enum(mujoco.mjtIntegrator, "mjINT_", option["integrator"])
    spec.option.solver = _enum(mujoco.mjtSolver, "mjSOL_", option["solver"])
    spec.option.cone = _enum(mujoco.mjtCone, "mjCONE_", option["cone"])
    spec.option.iterations = option["iterations"]
    spec.option.ls_iterations = option["ls_iterations"]
    spec.option.tolerance = option["tolerance"]
    spec.option.ls_tolerance = option["ls_tolerance"]
    if not option["eulerdamp"]:
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)

    by_joint = {actuator.target: actuator for actuator in spec.actuators}
    for entry in sim["actuators"]:
        actuator = by_joint[entry["joint"]]
        kp, kd, limit = entry["kp"], entry["kd"], entry["effort_limit"]
        actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        actuator.gainprm = np.array([kp] + [0.0] * 9)
        actuator.biasprm = np.array([0.0, -kp, -kd] + [0.0] * 7)
        actuator.ctrllimited = int(entry["ctrl_limited"])
        actuator.forcelimited = 1
        actuator.forcerange = np.array([-limit, limit])

    collision = {entry["name"]: entry for entry in sim["collision_geoms"]}
    floor = sim["floor_geom"]

    def set_contact(geom, entry: dict) -> None:
        geom.contype, geom.conaffinity = entry["contype"], entry["conaffinity"]
        geom.condim, geom.priority = entry["condim"], entry["priority"]
        geom.friction = np.asarray(entry["friction"], float)
        geom.solref = np.asarray(entry["solref"], float)
        geom.solimp = np.asarray(entry["solimp"], float)

    named = {geom.name for geom in spec.geoms}
    missing = sorted(set(collision) - named)
    if missing:
        raise ValueError(f"policy.json lists collision geoms the model lacks: {missing}")
    for geom in spec.geoms:
        if geom.name in collision:
            set_contact(geom, collision[geom.name])
        else:  # not in the collision set: never collides
            geom.contype, geom.conaffinity = 0, 0
    existing = {(e.bodyname1, e.bodyname2) for e in spec.excludes}
    for first, second in sim["contact_exclusions"]:
        if (first, second) not in existing and (second, first) not in existing:
            spec.add_exclude(bodyname1=first, bodyname2=second)

    plane = spec.worldbody.add_geom(name=floor["name"], type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    set_contact(plane, floor)
    return spec.compile()


# ---------------------------------------------------------------------------------- the policy
class Controller:
    """Observation history, ONNX policy and PD targets, as ``policy.json`` describes them."""

    def __init__(
        self,
        folder: pathlib.Path,
        meta: dict,
        model: mujoco.MjModel,
        command: np.ndarray,
    ):
        import onnxruntime

        self.session = onnxruntime.InferenceSession(
            str(pathlib.Path(folder) / "policy.onnx"), providers=["CPUExecutionProvider"]
        )
        joints = meta["joint_names"]
        self.qpos_adr = np.array([model.joint(j).qposadr[0] for j in joints])
        self.dof_adr = np.array([model.joint(j).dofadr[0] for j in joints])
        actuator_of = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        self.leg_actuator = np.array([actuator_of[model.joint(j).id] for j in joints])
        self.held = [(actuator_of[model.joint(h["joint"]).id], h["target"]) for h in meta["held_joints"]]
        self.stand = np.asarray(meta["standing_pose"])
        self.scales = meta["observation_scales"]
        self.terms = [term["name"] for term in meta["observation_terms"]]
        self.history_length = meta["history_length"]
        self.action_scale, self.action_clip = meta["action_scale"], meta["action_clip"]
        self.control_dt = 1.0 / meta["control_rate_hz"]
        self.period = meta["gait"]["period_s"] if meta["gait"].get("clock") else None
        self.command = np.asarray(command, float)
        self.last_action = np.zeros(len(joints))
        self.history: np.ndarray | None = None
        self.steps = 0

    def observation(self, data: mujoco.MjData) -> np.ndarray:
        quat = data.qpos[3:7] / np.linalg.norm(data.qpos[3:7])
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, quat)
        gravity = rotation.reshape(3, 3).T @ np.array([0.0, 0.0, -1.0])
        ang_vel = data.qvel[3:6]  # the free joint's, in the pelvis frame
        joint_pos = data.qpos[self.qpos_adr] - self.stand
        joint_vel = data.qvel[self.dof_adr]
        s = self.scales
        parts = {
            "base_ang_vel": ang_vel * s["base_ang_vel"],
            "projected_gravity": gravity * s["projected_gravity"],
            "joint_pos": joint_pos * s["joint_pos"],
            "joint_vel": joint_vel * s["joint_vel"],
            "last_action": self.last_action * s["last_action"],
            "command": self.command * np.asarray(s["command"]),
        }
        if "gait_clock" in self.terms:
            phase = (self.steps * self.control_dt / self.period) % 1.0
            parts["gait_clock"] = np.array([math.sin(2 * math.pi * phase), math.cos(2 * math.pi * phase)])
        return np.concatenate([parts[name] for name in self.terms]).astype(np.float32)

    def act(self, data: mujoco.MjData) -> None:
        obs = self.observation(data)
        if self.history is None:
            self.history = np.repeat(obs[None, None], self.history_length, axis=1)
        else:
            self.history = np.concatenate([self.history[:, 1:], obs[None, None]], axis=1)
        (actions,) = self.session.run(["actions"], {"history": self.history})
        action = np.clip(actions[0], -self.action_clip, self.action_clip)
        self.last_action = action
        self.steps += 1
        data.ctrl[self.leg_actuator] = self.stand + action * self.action_scale
        for actuator, target in self.held:
            data.ctrl[actuator] = target


# ---------------------------------------------------------------------------------- impact events
@dataclass
class Event:
    time: float
    """Start of the physics step at whose state the contact began (s)."""
    foot: int
    kind: str
    velocity: float
    peak_force: float = 0.0
    """Largest sole force in the event's window (N); NaN if the walk ended before the window did."""
    impulse: float = 0.0
    """Sum of force x timestep over the window (N s); NaN if the walk ended before the window did."""


class Feet:
    """The feet of ``simulation.feet``: bodies, sole geoms, corners and the onset rule."""

    def __init__(self, model: mujoco.MjModel, meta: dict):
        self.model, self.meta = model, meta
        feet = meta["simulation"]["feet"]
        self.bodies = [model.body(name).id for name in feet["bodies"]]
        self.corners = np.asarray(feet["corners_body_frame"], float)
        self.floor = model.geom(self.meta["simulation"]["floor_geom"]["name"]).id
        self.sole = {}
        for foot, (body, prefix) in enumerate(zip(self.bodies, feet["sole_geom_prefixes"], strict=True)):
            for g in range(model.ngeom):
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
                if model.geom_bodyid[g] == body and name.startswith(prefix):
                    self.sole[g] = foot
        self.threshold = feet["contact_force_threshold_n"]
        dt = model.opt.timestep
        self.min_air = max(1, round(feet["touchdown_min_air_s"] / dt))
        self.window = max(1, round(feet["impact_window_s"] / dt))
        self.airborne = [0, 0]  # steps without contact; the start state stands on the ground
        self.open: list[tuple[Event, int] | None] = [None, None]  # (event, steps left)
        self.events: list[Event] = []

    def speeds_and_heights(self, data: mujoco.MjData, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per foot: the fastest-descending corner's downward speed and the lowest corner's height."""
        jacp = np.zeros((3, self.model.nv))
        speed, height = np.zeros(2), np.zeros(2)
        for foot, body in enumerate(self.bodies):
            rotation = data.xmat[body].reshape(3, 3)
            points = data.xpos[body] + self.corners[foot] @ rotation.T
            down = []
            for point in points:
                mujoco.mj_jac(self.model, data, jacp, None, point, body)
                down.append(-(jacp @ qvel)[2])
            speed[foot] = max(0.0, max(down))
            height[foot] = points[:, 2].min()
        return speed, height

    def forces(self, data: mujoco.MjData) -> np.ndarray:
        force6, total = np.zeros(6), np.zeros(2)
        for c in range(data.ncon):
            contact = data.contact[c]
            if self.floor not in (contact.geom1, contact.geom2):
                continue
            other = contact.geom2 if contact.geom1 == self.floor else contact.geom1
            if other in self.sole:
                mujoco.mj_contactForce(self.model, data, c, force6)
                total[self.sole[other]] += max(force6[0], 0.0)
        return total

    def update(self, time: float, speed: np.ndarray, force: np.ndarray) -> None:
        dt = self.model.opt.timestep
        for foot in range(2):
            contact = force[foot] > self.threshold
            if contact and self.airborne[foot] > 0:
                kind = "touchdown" if self.airborne[foot] >= self.min_air else "recontact"
                event = Event(time, foot, kind, float(speed[foot]))
                self.events.append(event)
                self.open[foot] = (event, self.window)
            if self.open[foot] is not None:
                event, left = self.open[foot]
                event.peak_force = max(event.peak_force, float(force[foot]))
                event.impulse += float(force[foot]) * dt
                self.open[foot] = (event, left - 1) if left > 1 else None
            self.airborne[foot] = 0 if contact else self.airborne[foot] + 1

    def finish(self) -> None:
        """Windows still open at the end are not complete: their force figures are dropped."""
        for foot in range(2):
            if self.open[foot] is not None:
                event, _ = self.open[foot]
                event.peak_force = event.impulse = math.nan
                self.open[foot] = None


# ---------------------------------------------------------------------------------- the walk
@dataclass
class Walk:
    model: mujoco.MjModel
    qpos: np.ndarray
    """``[steps + 1, nq]``: the start and the state after every control step."""
    events: list[Event]
    fell: bool
    seconds: float

    def impact_velocity(self, after_s: float = 0.0) -> float:
        """Mean impact velocity of every event (both kinds, both feet) from ``after_s`` on."""
        velocities = [e.velocity for e in self.events if e.time >= after_s - 1e-9]
        return float(np.mean(velocities)) if velocities else math.nan


def walk(
    folder: pathlib.Path,
    seconds: float,
    vx: float | None = None,
    k: float | None = None,
    min_height: float = 0.45,
) -> Walk:
    """Walk the policy in ``folder`` from ``simulation.initial_qpos`` for ``seconds`` at its
    ``nominal_command`` (``vx`` and ``k`` replace the forward speed and K). Stops early when the pelvis
    drops below ``min_height`` (m). It starts exactly at ``initial_qpos`` and observes exact values
    (a robot's sensors bring their own noise)."""
    folder = pathlib.Path(folder)
    meta = load_metadata(folder)
    model = build_model(meta)
    data = mujoco.MjData(model)
    data.qpos[:] = meta["simulation"]["initial_qpos"]
    mujoco.mj_forward(model, data)
    command = np.asarray(meta["nominal_command"], float)
    if vx is not None:
        command[0] = vx
    if k is not None:
        command[4] = k
    controller = Controller(folder, meta, model, command)
    feet = Feet(model, meta)
    substeps = round(meta["pd_rate_hz"] / meta["control_rate_hz"])
    steps = round(seconds * meta["control_rate_hz"])
    qpos, fell = [data.qpos.copy()], False
    for _ in range(steps):
        controller.act(data)
        for _ in range(substeps):
            qvel_before, time = data.qvel.copy(), data.time
            mujoco.mj_step(model, data)
            # mj_step leaves the kinematics, contacts and forces of the state it stepped from
            speed, _ = feet.speeds_and_heights(data, qvel_before)
            feet.update(time, speed, feet.forces(data))
        qpos.append(data.qpos.copy())
        if data.qpos[2] < min_height or not np.all(np.isfinite(data.qpos)):
            fell = True
            break
    feet.finish()
    return Walk(model, np.asarray(qpos), feet.events, fell, data.time)
