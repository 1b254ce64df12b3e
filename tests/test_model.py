"""Model building: parameters come from config, parts are found by name, errors name what is missing."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from configs.env import LEG_JOINTS, EnvConfig, RobotConfig, SimConfig
from qw_warp.errors import ModelError
from qw_warp.model import build_model, build_spec


@pytest.fixture(scope="module")
def built():
    return build_model(EnvConfig())


def test_simulation_parameters_come_from_config():
    config = EnvConfig(sim=SimConfig(timestep=0.004, iterations=7, ls_iterations=9))
    mjm, _ = build_model(config)
    assert mjm.opt.timestep == pytest.approx(0.004)
    assert mjm.opt.iterations == 7 and mjm.opt.ls_iterations == 9
    assert mjm.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0
    assert not np.any(mjm.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    assert mjm.nmesh == 0


def test_actuators_are_addressed_by_joint_name(built):
    mjm, layout = built
    # In g1_mjlab.xml the arms come first: actuator order is not joint order.
    assert list(layout.leg_actuator) != list(range(12))
    for j, joint in enumerate(LEG_JOINTS):
        actuator = layout.leg_actuator[j]
        driven = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_JOINT, mjm.actuator_trnid[actuator, 0])
        assert driven == joint
        jid = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_JOINT, joint)
        assert layout.leg_qpos_adr[j] == mjm.jnt_qposadr[jid]
        assert layout.leg_dof_adr[j] == mjm.jnt_dofadr[jid]


def test_gains_and_effort_limits_are_written(built):
    mjm, layout = built
    robot = RobotConfig()
    for j, joint in enumerate(LEG_JOINTS):
        a = layout.leg_actuator[j]
        group = next(g for g in robot.gains if g.pattern in joint)
        assert mjm.actuator_gainprm[a, 0] == pytest.approx(group.kp)
        assert mjm.actuator_biasprm[a, 1] == pytest.approx(-group.kp)
        assert mjm.actuator_biasprm[a, 2] == pytest.approx(-group.kd)
        assert mjm.actuator_forcerange[a, 1] == pytest.approx(group.effort_limit)
    # A changed gain in config reaches the model.
    gains = tuple(dataclasses.replace(g, kp=123.0) if g.pattern == "knee" else g for g in robot.gains)
    mjm2, layout2 = build_model(EnvConfig(robot=dataclasses.replace(robot, gains=gains)))
    knee = layout2.leg_actuator[LEG_JOINTS.index("left_knee_joint")]
    assert mjm2.actuator_gainprm[knee, 0] == pytest.approx(123.0)


def test_sole_corners_bound_the_capsules(built):
    mjm, layout = built
    # Documented envelope of the g1_mjlab sole capsules (r = 0.01 m at z = -0.025 m).
    np.testing.assert_allclose(layout.corner_local[1, :, 0], [0.142, 0.142, -0.064, -0.064], atol=1e-6)
    np.testing.assert_allclose(layout.corner_local[:, :, 2], -0.035, atol=1e-6)
    assert np.all(layout.corner_local[:, [0, 2], 1] > 0) and np.all(layout.corner_local[:, [1, 3], 1] < 0)
    # Every capsule end +- radius lies inside the rectangle.
    for foot in range(2):
        geoms = np.flatnonzero(layout.geom_foot == foot)
        assert geoms.size == 7
        lo = layout.corner_local[foot].min(0)
        hi = layout.corner_local[foot].max(0)
        for g in geoms:
            assert lo[0] - 1e-9 <= mjm.geom_pos[g, 0] <= hi[0] + 1e-9
            assert lo[1] - 1e-9 <= mjm.geom_pos[g, 1] <= hi[1] + 1e-9


def test_standing_pose_touches_the_ground(built):
    mjm, layout = built
    d = mujoco.MjData(mjm)
    d.qpos[:] = layout.qpos_stand
    mujoco.mj_forward(mjm, d)
    lowest = min(
        (d.xpos[b] + d.xmat[b].reshape(3, 3) @ c)[2]
        for f, b in enumerate(layout.foot_body)
        for c in layout.corner_local[f]
    )
    assert 0.0 <= lowest < 0.01


@pytest.mark.parametrize(
    "field, value, expected",
    [
        ("foot_bodies", ("left_ankle_roll_link", "right_foot_missing"), "right_foot_missing"),
        ("leg_joints", (*LEG_JOINTS[:-1], "right_ankle_twist_joint"), "right_ankle_twist_joint"),
        ("base_body", "torso_missing", "torso_missing"),
    ],
)
def test_missing_parts_are_named(field, value, expected):
    config = EnvConfig(robot=dataclasses.replace(RobotConfig(), **{field: value}))
    with pytest.raises(ModelError, match=expected):
        build_spec(config)


def test_missing_model_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(ModelError, match="MENAGERIE_ROOT"):
        build_model(EnvConfig())
