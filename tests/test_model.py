"""Model building: parameters come from config, parts are found by name, errors name what is missing."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from configs.env import LEG_JOINTS, EnvConfig, RobotConfig, SimConfig
from qw_warp.errors import ModelError
from qw_warp.sim.model import build_model, build_spec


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


def capsule_axis(quat: np.ndarray) -> np.ndarray:
    """The capsule's axis in its body frame: the third column of the rotation of the unit quaternion
    ``(w, x, y, z)``, written out (not MuJoCo's ``mju_quat2Mat``)."""
    w, x, y, z = quat / np.linalg.norm(quat)
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def test_sole_corners_bound_the_capsules(built):
    mjm, layout = built
    # Documented envelope of the g1_mjlab sole capsules (r = 0.01 m at z = -0.025 m).
    np.testing.assert_allclose(layout.corner_local[1, :, 0], [0.142, 0.142, -0.064, -0.064], atol=1e-6)
    np.testing.assert_allclose(layout.corner_local[:, :, 2], -0.035, atol=1e-6)
    assert np.all(layout.corner_local[:, [0, 2], 1] > 0) and np.all(layout.corner_local[:, [1, 3], 1] < 0)
    # Both end points of every capsule (geom_pos +- axis * half length), extended by its radius in x and
    # y, lie inside the corner rectangle, and the rectangle is tight: a capsule touches each side.
    for foot in range(2):
        geoms = np.flatnonzero(layout.geom_foot == foot)
        assert geoms.size == 7
        assert np.all(mjm.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_CAPSULE)
        assert np.all(mjm.geom_bodyid[geoms] == layout.foot_body[foot])
        lo = layout.corner_local[foot].min(0)
        hi = layout.corner_local[foot].max(0)
        ends, radius = [], []
        for g in geoms:
            radius_g, half_length = mjm.geom_size[g, 0], mjm.geom_size[g, 1]
            axis = capsule_axis(mjm.geom_quat[g])
            assert half_length > 0.0 and np.linalg.norm(axis[:2]) > 0.9  # capsules lie along the sole
            for sign in (1.0, -1.0):
                ends.append(mjm.geom_pos[g] + sign * half_length * axis)
                radius.append(radius_g)
        ends, radius = np.asarray(ends), np.asarray(radius)
        low, high = ends - radius[:, None], ends + radius[:, None]
        for axis_index in (0, 1):  # x, y
            assert np.all(low[:, axis_index] >= lo[axis_index] - 1e-9)
            assert np.all(high[:, axis_index] <= hi[axis_index] + 1e-9)
            assert low[:, axis_index].min() == pytest.approx(lo[axis_index], abs=1e-9)
            assert high[:, axis_index].max() == pytest.approx(hi[axis_index], abs=1e-9)
        # the corners lie in the plane of the capsules' lowest points
        assert low[:, 2].min() == pytest.approx(lo[2], abs=1e-9) and hi[2] == lo[2]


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
