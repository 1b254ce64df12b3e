"""Building the G1 model: menagerie file in, a MuJoCo model whose every parameter we set out.

The Unitree G1 comes from ``mujoco_menagerie`` (robot ``unitree_g1``, entry ``g1_mjlab``) as an
``MjSpec``; offline, ``MENAGERIE_ROOT`` points the package at a local copy. We then write the
simulation options, PD gains, effort limits, a ground plane and the collision set from ``EnvConfig``,
and (for training) delete the visual meshes so the model compiles without STL files. Joints, bodies,
actuators and geoms are looked up by name, never by index: in ``g1_mjlab.xml`` the actuators are not in
joint order.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from fnmatch import fnmatchcase

import mujoco
import numpy as np

from configs.env import EnvConfig, RobotConfig, SimConfig
from qw_warp.errors import ConfigError, ModelError

FLOOR_GEOM = "floor"

WALKING_COLLISION_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("left_upper_leg", ("left_hip_collision", "left_thigh_collision")),
    ("left_lower_leg", ("left_shin_collision", "left_linkage_brace_collision", "left_foot*_collision")),
    ("right_upper_leg", ("right_hip_collision", "right_thigh_collision")),
    ("right_lower_leg", ("right_shin_collision", "right_linkage_brace_collision", "right_foot*_collision")),
    ("hands", ("*_elbow_yaw_collision", "*_wrist_collision", "*_hand_collision")),
    ("trunk", ("pelvis_collision", "torso_collision", "head_collision", "*_shoulder_yaw_collision")),
)
"""``SimConfig.collisions = "walking"``: every collision geom of the robot (``fnmatch`` patterns on the
geom names of ``g1_mjlab.xml``) in exactly one group. ``hands`` are the forearm (elbow link), wrist and
hand capsules of both arms; ``trunk`` is the pelvis, torso, head and upper arms."""

WALKING_COLLISION_PAIRS: tuple[tuple[str, str], ...] = (
    ("left_upper_leg", "right_upper_leg"),
    ("left_upper_leg", "right_lower_leg"),
    ("left_lower_leg", "right_upper_leg"),
    ("left_lower_leg", "right_lower_leg"),
    ("hands", "left_upper_leg"),
    ("hands", "right_upper_leg"),
)
"""Group pairs that collide with each other under ``"walking"``; every group also collides with the
floor. Why these: a walking gait can only strike one leg against the other (knees, shins, feet crossing
while turning or stepping sideways), and a swinging hand or forearm can reach the hips and thighs; these
are the self-contacts the reward's ``self_collisions`` term (Table 1) must see. The pairs dropped from the
file's set (torso or pelvis against legs and arms, arm against arm, upper arm against anything) need a
posture walking never takes; their broadphase and narrowphase work is paid in every substep of every
world. Any robot geom touching the floor is kept, soles and falls alike (a fall must be seen to end the
episode). In C MuJoCo the shipped ``quiet`` policy walks bit for bit the same under both sets (12 s at
vx 0, 0.2, 0.4 and 0.6 m/s, K 0 to 1: no self-contact at all)."""

FLOOR_COLLISION_BIT = 1
"""Contype bit of the floor under ``"walking"``; group ``i`` of ``WALKING_COLLISION_GROUPS`` has bit
``2 << i``."""


@dataclass(frozen=True)
class RobotLayout:
    """Indices and constants of the compiled model, all resolved by name.

    Attributes:
        leg_qpos_adr: ``[12]`` qpos address of each policy joint, in action order.
        leg_dof_adr: ``[12]`` dof address of each policy joint.
        leg_actuator: ``[12]`` actuator driving each policy joint.
        actuator_qpos_adr: ``[nu]`` qpos address of the joint each actuator drives.
        qpos_stand: ``[nq]`` standing configuration (free joint at ``standing_height``, q_stand).
        ctrl_stand: ``[nu]`` PD targets holding q_stand (waist and arms stay there).
        leg_stand: ``[12]`` q_stand of the policy joints.
        base_body: floating-base body id.
        foot_body: ``[2]`` (left, right) foot body ids.
        foot_root: ``[2]`` root body of each foot's kinematic tree (where ``cvel`` is referenced).
        floor_geom: ground plane geom id.
        geom_foot: ``[ngeom]`` 0/1 for the left/right foot's sole capsules, -1 elsewhere.
        corner_local: ``[2, 4, 3]`` corner points in the foot body frame (m), order front-left,
            front-right, rear-left, rear-right.
    """

    leg_qpos_adr: np.ndarray
    leg_dof_adr: np.ndarray
    leg_actuator: np.ndarray
    actuator_qpos_adr: np.ndarray
    qpos_stand: np.ndarray
    ctrl_stand: np.ndarray
    leg_stand: np.ndarray
    base_body: int
    foot_body: np.ndarray
    foot_root: np.ndarray
    floor_geom: int
    geom_foot: np.ndarray
    corner_local: np.ndarray


def load_robot_spec(robot: RobotConfig) -> mujoco.MjSpec:
    """The robot's ``MjSpec`` from mujoco-menagerie (``MENAGERIE_ROOT`` for an offline copy)."""
    try:
        import mujoco_menagerie
    except ImportError as err:  # pragma: no cover - a dependency of the package
        raise ModelError("mujoco-menagerie is not installed: pip install mujoco-menagerie") from err
    try:
        return mujoco_menagerie.get(robot.robot).spec(robot.entry)
    except Exception as err:
        root = os.environ.get("MENAGERIE_ROOT")
        where = f"MENAGERIE_ROOT={root}" if root else "the mujoco-menagerie download cache"
        raise ModelError(
            f"could not load robot {robot.robot!r} entry {robot.entry!r} from {where}: {err}. "
            "Offline, set MENAGERIE_ROOT to a folder holding unitree_g1/g1_mjlab.xml."
        ) from err


def _named(items, kind: str, name: str, model_name: str):
    for item in items:
        if item.name == name:
            return item
    known = ", ".join(sorted(i.name for i in items if i.name)[:40])
    raise ModelError(f"{model_name}: expected a {kind} named {name!r}; the model has: {known}")


def _gains_for(joint: str, robot: RobotConfig):
    for group in robot.gains:
        if group.pattern in joint:
            return group
    raise ModelError(
        f"no PD gains configured for joint {joint!r} (RobotConfig.gains has no matching pattern)"
    )


def _apply_sim_options(spec: mujoco.MjSpec, sim: SimConfig) -> None:
    spec.option.timestep = sim.timestep
    spec.option.integrator = {
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
    }[sim.integrator]
    spec.option.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[
        sim.solver
    ]
    spec.option.cone = {
        "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL,
        "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC,
    }[sim.cone]
    spec.option.iterations = sim.iterations
    spec.option.ls_iterations = sim.ls_iterations
    spec.option.tolerance = sim.tolerance
    spec.option.ls_tolerance = sim.ls_tolerance
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)


def _apply_walking_collisions(spec: mujoco.MjSpec, model_name: str) -> None:
    """Write the ``"walking"`` collision set into ``spec`` as contype/conaffinity bitmasks.

    MuJoCo tests a geom pair when ``(contype1 & conaffinity2) || (contype2 & conaffinity1)`` (and the
    bodies are neither welded together, parent and child, nor excluded). Each group gets one contype bit.
    Since either direction of the rule suffices, a group's conaffinity holds the floor's bit and the
    bits of the groups it is paired with as the first of a pair in ``WALKING_COLLISION_PAIRS``: two
    robot geoms collide exactly when their groups form a listed pair, and the floor (conaffinity 0)
    collides with every robot geom through the geom's conaffinity.

    Raises:
        ModelError: if a robot collision geom (nonzero contype or conaffinity) matches no group or more
            than one, so that a new model version cannot silently lose or double a geom.
    """
    bits = {group: 2 << i for i, (group, _) in enumerate(WALKING_COLLISION_GROUPS)}
    affinity = dict.fromkeys(bits, FLOOR_COLLISION_BIT)
    for first, second in WALKING_COLLISION_PAIRS:
        affinity[first] |= bits[second]
    for geom in spec.geoms:
        if geom.name == FLOOR_GEOM:
            geom.contype, geom.conaffinity = FLOOR_COLLISION_BIT, 0
            continue
        if geom.contype == 0 and geom.conaffinity == 0:
            continue  # visual geom
        groups = [
            group
            for group, patterns in WALKING_COLLISION_GROUPS
            if any(fnmatchcase(geom.name, pattern) for pattern in patterns)
        ]
        if len(groups) != 1:
            raise ModelError(
                f"{model_name}: collision geom {geom.name!r} matches {len(groups)} groups of "
                f"WALKING_COLLISION_GROUPS ({', '.join(groups) or 'none'}); it must match exactly one"
            )
        geom.contype, geom.conaffinity = bits[groups[0]], affinity[groups[0]]


def build_spec(config: EnvConfig, *, visual: bool = False) -> mujoco.MjSpec:
    """The G1 ``MjSpec`` with every simulation parameter written from ``config``.

    Args:
        config: environment configuration.
        visual: keep the visual meshes (for rendering); training models drop them so they compile
            without STL files.
    """
    robot = config.robot
    spec = load_robot_spec(robot)
    name = f"{robot.robot}/{robot.entry}"
    _apply_sim_options(spec, config.sim)

    if not visual:
        for geom in list(spec.geoms):
            if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
                spec.delete(geom)
        for mesh in list(spec.meshes):
            spec.delete(mesh)

    for body in (robot.base_body, *robot.foot_bodies):
        _named(spec.bodies, "body", body, name)
    joints = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE]
    for joint in robot.leg_joints:
        _named(joints, "hinge joint", joint, name)
    for joint, _ in robot.standing_pose:
        _named(joints, "hinge joint", joint, name)

    # One position actuator (PD) per hinge joint, addressed by the joint it drives.
    by_joint = {a.target: a for a in spec.actuators}
    for joint in joints:
        actuator = by_joint.get(joint.name)
        if actuator is None:
            raise ModelError(f"{name}: expected an actuator driving joint {joint.name!r}")
        gains = _gains_for(joint.name, robot)
        actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        actuator.gainprm = np.array([gains.kp] + [0.0] * 9)
        actuator.biasprm = np.array([0.0, -gains.kp, -gains.kd] + [0.0] * 7)
        actuator.ctrllimited = 0
        actuator.forcelimited = 1
        actuator.forcerange = np.array([-gains.effort_limit, gains.effort_limit])

    if not any(g.name == FLOOR_GEOM for g in spec.geoms):
        spec.worldbody.add_geom(
            name=FLOOR_GEOM,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 0.05],
            condim=3,
            friction=[1.0, 0.005, 0.0001],
            rgba=[0.55, 0.6, 0.65, 1.0],
        )
    if config.sim.collisions == "walking":
        _apply_walking_collisions(spec, name)
    elif config.sim.collisions != "full":
        raise ConfigError(f"sim.collisions must be 'walking' or 'full', got {config.sim.collisions!r}")
    if visual:
        spec.worldbody.add_light(pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    return spec


def sole_corners(mjm: mujoco.MjModel, geom_ids: np.ndarray) -> np.ndarray:
    """The four corners of a sole's collision envelope, in the foot body frame (m).

    The G1 sole is seven capsules of radius r lying in one plane (z = -0.025 m in
    ``*_ankle_roll_link``, r = 0.01 m). The envelope is their axis-aligned bounding rectangle in the
    body frame: x from the rearmost end-point minus r to the frontmost end-point plus r, y likewise,
    at the sole plane z = z_capsule - r. For g1_mjlab this gives x in [-0.064, 0.142] m,
    y in [-0.037, 0.036] m (left) and z = -0.035 m.

    Returns:
        ``[4, 3]`` corners: front-left, front-right, rear-left, rear-right.
    """
    ends, radii = [], []
    for g in geom_ids:
        if mjm.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
            raise ModelError(
                f"sole geom {mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g)} is not a capsule"
            )
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, mjm.geom_quat[g])
        axis = rot.reshape(3, 3)[:, 2] * mjm.geom_size[g, 1]
        ends += [mjm.geom_pos[g] + axis, mjm.geom_pos[g] - axis]
        radii.append(mjm.geom_size[g, 0])
    ends = np.asarray(ends)
    r = max(radii)
    x_lo, x_hi = ends[:, 0].min() - r, ends[:, 0].max() + r
    y_lo, y_hi = ends[:, 1].min() - r, ends[:, 1].max() + r
    z = ends[:, 2].min() - r
    return np.array([[x_hi, y_hi, z], [x_hi, y_lo, z], [x_lo, y_hi, z], [x_lo, y_lo, z]])


def robot_layout(mjm: mujoco.MjModel, config: EnvConfig) -> RobotLayout:
    """Resolve every index the environment needs, by name."""
    robot = config.robot

    def obj_id(kind: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(mjm, kind, name)
        if i < 0:
            raise ModelError(f"compiled model lacks {kind.name[6:].lower()} {name!r}")
        return i

    joint_ids = np.array([obj_id(mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.leg_joints])
    actuator_joint = mjm.actuator_trnid[:, 0]
    joint_to_actuator = {int(j): a for a, j in enumerate(actuator_joint)}
    leg_actuator = np.array([joint_to_actuator[int(j)] for j in joint_ids])

    qpos_stand = mjm.qpos0.copy()
    qpos_stand[2] = robot.standing_height
    for joint, angle in robot.standing_pose:
        qpos_stand[mjm.jnt_qposadr[obj_id(mujoco.mjtObj.mjOBJ_JOINT, joint)]] = angle
    actuator_qpos_adr = mjm.jnt_qposadr[actuator_joint]

    foot_body = np.array([obj_id(mujoco.mjtObj.mjOBJ_BODY, b) for b in robot.foot_bodies])
    geom_foot = np.full(mjm.ngeom, -1, dtype=np.int32)
    corners = []
    for side, (body, prefix) in enumerate(zip(foot_body, robot.foot_geom_prefix, strict=True)):
        names = [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(mjm.ngeom)]
        sole = np.array(
            [g for g in range(mjm.ngeom) if mjm.geom_bodyid[g] == body and names[g].startswith(prefix)]
        )
        if sole.size == 0:
            raise ModelError(f"no sole capsules named {prefix}* on body {robot.foot_bodies[side]!r}")
        geom_foot[sole] = side
        corners.append(sole_corners(mjm, sole))

    return RobotLayout(
        leg_qpos_adr=mjm.jnt_qposadr[joint_ids].astype(np.int32),
        leg_dof_adr=mjm.jnt_dofadr[joint_ids].astype(np.int32),
        leg_actuator=leg_actuator.astype(np.int32),
        actuator_qpos_adr=actuator_qpos_adr.astype(np.int32),
        qpos_stand=qpos_stand,
        ctrl_stand=qpos_stand[actuator_qpos_adr].copy(),
        leg_stand=qpos_stand[mjm.jnt_qposadr[joint_ids]].copy(),
        base_body=obj_id(mujoco.mjtObj.mjOBJ_BODY, robot.base_body),
        foot_body=foot_body.astype(np.int32),
        foot_root=mjm.body_rootid[foot_body].astype(np.int32),
        floor_geom=obj_id(mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM),
        geom_foot=geom_foot,
        corner_local=np.asarray(corners),
    )


def build_model(config: EnvConfig, *, visual: bool = False) -> tuple[mujoco.MjModel, RobotLayout]:
    """Compile the configured G1 and resolve its layout."""
    spec = build_spec(config, visual=visual)
    try:
        mjm = spec.compile()
    except Exception as err:
        raise ModelError(f"could not compile {config.robot.robot}/{config.robot.entry}: {err}") from err
    return mjm, robot_layout(mjm, config)
