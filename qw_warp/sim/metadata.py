"""What ``policy.json`` says of the simulation a policy was trained in, read off the compiled model:
the deployment fields a runner needs beside the ONNX file (joint order, standing pose, gains, rates,
the observation and command layouts) and the ``simulation`` section that rebuilds the robot with
nothing but MuJoCo (``tests/minimal_runner.py`` does)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import mujoco

from configs.env import EnvConfig
from qw_warp.errors import ConfigError, ModelError
from qw_warp.kernels.observations import observation_terms, privileged_terms
from qw_warp.sim.model import RobotLayout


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


MODEL_FIELDS = (
    "joint_names",
    "standing_pose",
    "action_scale",
    "action_clip",
    "pd_gains",
    "held_joints",
    "control_rate_hz",
    "pd_rate_hz",
    "history_length",
    "observation_terms",
    "observation_scales",
    "gait",
    "command_ranges",
    "nominal_command",
    ("simulation", "model", "file"),
    ("simulation", "option"),
    ("simulation", "actuators"),
    ("simulation", "floor_geom"),
    ("simulation", "collision_geoms"),
    ("simulation", "contact_exclusions"),
    ("simulation", "initial_qpos"),
    ("simulation", "feet", "bodies"),
    ("simulation", "feet", "sole_geom_prefixes"),
    ("simulation", "feet", "corners_body_frame"),
    ("simulation", "feet", "contact_force_threshold_n"),
    ("simulation", "feet", "touchdown_min_air_s"),
    ("simulation", "feet", "impact_window_s"),
)
"""The fields of ``policy.json`` that :func:`deployment_metadata` derives from the model and that a
runner or a simulator reads (its prose is left out)."""


def _difference(path: str, given: Any, derived: Any) -> tuple[str, Any, Any] | None:
    """Where ``given`` (a field of the file) first differs from ``derived``: ``None``, or that place's
    path, its value and the derived one."""
    if isinstance(derived, dict):
        if not isinstance(given, dict):
            return path, given, derived
        for key, value in derived.items():
            found = _difference(f"{path}.{key}", given.get(key), value)
            if found:
                return found
        return None
    if isinstance(derived, list | tuple):
        if not isinstance(given, list) or len(given) != len(derived):
            return path, given, derived
        for i, (a, b) in enumerate(zip(given, derived, strict=True)):
            found = _difference(f"{path}[{i}]", a, b)
            if found:
                return found
        return None
    numbers = [isinstance(x, int | float) and not isinstance(x, bool) for x in (given, derived)]
    if all(numbers) and math.isclose(given, derived, rel_tol=1e-9, abs_tol=1e-12):
        return None
    return None if not all(numbers) and given == derived else (path, given, derived)


def check_against_model(metadata: dict[str, Any], where: str) -> None:
    """The check of a ``policy.json`` (``qw_warp.policy.folder``'s, passed already) against the model its
    ``env_config`` builds: every field of :data:`MODEL_FIELDS` is what :func:`deployment_metadata`
    derives from that model, so that the joint names, gains, ranges, standing pose and rates a runner
    reads are those of the robot that training simulated.

    Raises:
        ConfigError: ``<where>: <field> is <its value> where ...`` for the first that differs;
        ModelError: when its env_config builds no model (a joint, body, gain or file missing).
    """
    from configs.serialize import from_dict
    from qw_warp.sim.model import build_model

    config = from_dict(EnvConfig, metadata["env_config"], where=f"{where} env_config")
    try:
        model, layout = build_model(config)
    except ModelError as err:
        raise ModelError(f"{where}: its env_config builds no model: {err}") from None
    derived = deployment_metadata(config, model, layout)
    for field in MODEL_FIELDS:
        path = (field,) if isinstance(field, str) else field
        given, want = metadata, derived
        for key in path:
            given, want = given.get(key) if isinstance(given, dict) else None, want[key]
        found = _difference(".".join(path), given, want)
        if found:
            place, value, expected = found
            raise ConfigError(
                f"{where}: {place} is {_brief(value)} where the model that its env_config builds gives "
                f"{_brief(expected)} (scripts/upgrade_policy.py writes the fields env_config derives)"
            )


def _brief(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else f"{text[:77]}..."
