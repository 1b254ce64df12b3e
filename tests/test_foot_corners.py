"""Corner positions and velocities (Eq. 2) against C MuJoCo's Jacobians at the corner points."""

from __future__ import annotations

import mujoco
import mujoco_warp as mjw
import numpy as np
import pytest
import warp as wp

from configs.env import EnvConfig
from qw_warp.kernels.foot_contact import foot_substep
from qw_warp.model import build_model

NWORLD = 4


def random_states(mjm, layout, rng):
    qpos = np.tile(layout.qpos_stand, (NWORLD, 1))
    qpos[:, 7:] += rng.uniform(-0.4, 0.4, size=(NWORLD, mjm.nq - 7))
    quat = rng.normal(size=(NWORLD, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 2] += rng.uniform(0.0, 0.3, size=NWORLD)
    qvel = rng.normal(scale=1.5, size=(NWORLD, mjm.nv))
    return qpos, qvel


def reference_corners(mjm, layout, qpos, qvel):
    """World positions [2, 4, 3] and velocities of the corners, from mj_jac at each corner point."""
    d = mujoco.MjData(mjm)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(mjm, d)
    pos = np.zeros((2, 4, 3))
    vel = np.zeros((2, 4, 3))
    jacp = np.zeros((3, mjm.nv))
    for foot, body in enumerate(layout.foot_body):
        for i, local in enumerate(layout.corner_local[foot]):
            p = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
            mujoco.mj_jac(mjm, d, jacp, None, p, body)
            pos[foot, i], vel[foot, i] = p, jacp @ qvel
    return pos, vel


def run_foot_substep(
    d, layout, foot_force=None, in_contact=None, airborne=None, touchdown=None, min_air_substeps=1
):
    """One launch of ``foot_substep`` on ``d``'s kinematics; the contact state arrays default to zeros
    (pass them to follow them across launches). Returns the corner positions and velocities."""
    z2 = lambda dtype=float: wp.zeros((NWORLD, 2), dtype=dtype)  # noqa: E731
    corner_pos = wp.zeros((NWORLD, 2, 4), dtype=wp.vec3)
    corner_vel = wp.zeros((NWORLD, 2, 4), dtype=wp.vec3)
    wp.launch(
        foot_substep,
        dim=(NWORLD, 2),
        inputs=[
            wp.array(layout.foot_body, dtype=int),
            wp.array(layout.foot_root, dtype=int),
            wp.array(layout.corner_local.astype(np.float32), dtype=wp.vec3),
            1,
            1.0,
            min_air_substeps,
            0,
            d.xpos,
            d.xmat,
            d.xipos,
            d.cvel,
            d.subtree_com,
            z2() if foot_force is None else foot_force,
            z2(int) if in_contact is None else in_contact,
            z2(int) if airborne is None else airborne,
            z2(),
            z2(),
            z2() if touchdown is None else touchdown,
            z2(),
            z2(),
        ],
        outputs=[corner_pos, corner_vel, wp.zeros((NWORLD, 2), dtype=wp.vec3), z2()],
    )
    return corner_pos.numpy(), corner_vel.numpy()


@pytest.fixture(scope="module")
def sim(warp_cpu):
    mjm, layout = build_model(EnvConfig())
    with wp.ScopedDevice(warp_cpu):
        m = mjw.put_model(mjm)
        m.opt.warn_overflow = 0
        d = mjw.make_data(mjm, nworld=NWORLD, nconmax=64, njmax=256)
    return mjm, layout, m, d


def test_corner_velocity_matches_mujoco_jacobian(sim, warp_cpu):
    mjm, layout, m, d = sim
    qpos, qvel = random_states(mjm, layout, np.random.default_rng(0))
    with wp.ScopedDevice(warp_cpu):
        d.qpos.assign(qpos.astype(np.float32))
        d.qvel.assign(qvel.astype(np.float32))
        mjw.kinematics(m, d)
        mjw.com_pos(m, d)
        mjw.com_vel(m, d)
        pos, vel = run_foot_substep(d, layout)
    for w in range(NWORLD):
        ref_pos, ref_vel = reference_corners(
            mjm, layout, qpos[w].astype(np.float32), qvel[w].astype(np.float32)
        )
        np.testing.assert_allclose(pos[w], ref_pos, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(vel[w], ref_vel, rtol=1e-5, atol=1e-5 * np.abs(ref_vel).max())


def test_after_step_the_corners_describe_the_state_before_integration(sim, warp_cpu):
    mjm, layout, m, d = sim
    qpos, qvel = random_states(mjm, layout, np.random.default_rng(1))
    with wp.ScopedDevice(warp_cpu):
        d.qpos.assign(qpos.astype(np.float32))
        d.qvel.assign(qvel.astype(np.float32))
        mjw.step(m, d)
        after_qpos = d.qpos.numpy()
        pos, vel = run_foot_substep(d, layout)
    assert not np.allclose(after_qpos, qpos.astype(np.float32))  # the state did move on
    for w in range(NWORLD):
        ref_pos, ref_vel = reference_corners(
            mjm, layout, qpos[w].astype(np.float32), qvel[w].astype(np.float32)
        )
        np.testing.assert_allclose(pos[w], ref_pos, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(vel[w], ref_vel, rtol=1e-5, atol=1e-5 * np.abs(ref_vel).max())


def test_contact_chatter_is_not_a_touchdown(sim, warp_cpu):
    """A contact counts as a landing only after ``min_air_substeps`` substeps without contact."""
    _, layout, _, d = sim
    in_contact = wp.ones((NWORLD, 2), dtype=int)  # the feet start on the ground, as after a reset
    airborne = wp.zeros((NWORLD, 2), dtype=int)
    # Left foot normal force (N) per substep: on, a one-substep flicker, on, then two substeps off.
    forces = [10.0, 0.0, 10.0, 10.0, 0.0, 0.0, 10.0]
    events = []
    for force in forces:
        foot_force = wp.array(np.tile([[force, 10.0]], (NWORLD, 1)).astype(np.float32), dtype=float)
        touchdown = wp.zeros((NWORLD, 2), dtype=float)
        run_foot_substep(d, layout, foot_force, in_contact, airborne, touchdown, min_air_substeps=2)
        events.append(touchdown.numpy()[0].tolist())
    assert [left for left, _ in events] == [0, 0, 0, 0, 0, 0, 1]  # the flicker at substep 2 is not one
    assert all(right == 0 for _, right in events)  # the right foot never left the ground
