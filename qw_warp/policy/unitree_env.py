"""A ``unitree_rl_lab`` policy as the evaluation walks it: the G1 environment it walks in (its kp and kd on
the model's position actuators, its start pose) and the report's record of it. The folder's reader, its
check and its stepper are ``qw_warp.policy.unitree``, which needs numpy and onnxruntime only; this module
builds the model with MuJoCo.
"""

from __future__ import annotations

import dataclasses
import pathlib

from configs.env import EnvConfig, JointGroupGains
from qw_warp.policy.unitree import SOURCE, DeployConfig, check_unitree_folder


@dataclasses.dataclass(frozen=True, eq=False)
class UnitreePolicy:
    """A ``unitree_rl_lab`` policy folder as the evaluation report takes it: its name (the folder's, the
    report's label), the folder and its checked ``deploy.yaml``."""

    name: str
    folder: pathlib.Path
    deploy: DeployConfig
    env_config: EnvConfig
    """The environment it walks in (:func:`unitree_env_config`)."""

    @property
    def variant(self) -> str:
        """What the report calls its kind, beside qw-warp's variants: :data:`SOURCE`."""
        return SOURCE


def load_unitree_policy(path: pathlib.Path, flag: str = "POLICY") -> UnitreePolicy:
    """The checked ``unitree_rl_lab`` folder ``path`` (:func:`check_unitree_folder`)."""
    deploy = check_unitree_folder(path, flag)
    return UnitreePolicy(path.resolve().name, path, deploy, unitree_env_config(deploy))


def unitree_env_config(deploy: DeployConfig, base: EnvConfig | None = None) -> EnvConfig:
    """The environment a ``unitree_rl_lab`` policy walks in: ``base`` (the current G1 environment by
    default) with the policy's kp and kd on every joint it drives, the model's effort limits kept (see
    the module's docstring), and the start at ``default_joint_pos`` with the pelvis at the height where
    the lowest sole corner touches the floor (found with the model's kinematics)."""
    import mujoco

    from qw_warp.sim.model import build_model

    base = EnvConfig() if base is None else base

    def effort_limit(joint: str) -> float:
        return next(group.effort_limit for group in base.robot.gains if group.pattern in joint)

    gains = tuple(
        JointGroupGains(joint, float(kp), float(kd), effort_limit(joint))
        for joint, kp, kd in zip(deploy.joint_names, deploy.stiffness, deploy.damping, strict=True)
    )
    pose = tuple(
        (joint, float(q)) for joint, q in zip(deploy.joint_names, deploy.default_joint_pos, strict=True)
    )
    robot = dataclasses.replace(base.robot, gains=gains, standing_pose=pose)
    config = dataclasses.replace(base, robot=robot)
    model, layout = build_model(config)
    data = mujoco.MjData(model)
    data.qpos[:] = layout.qpos_stand
    mujoco.mj_kinematics(model, data)
    lowest = min(
        float((data.xpos[body] + data.xmat[body].reshape(3, 3) @ corner)[2])
        for foot, body in enumerate(layout.foot_body)
        for corner in layout.corner_local[foot]
    )
    robot = dataclasses.replace(robot, standing_height=robot.standing_height - lowest)
    return dataclasses.replace(config, robot=robot)
