"""The foot kernels (``qw_warp.kernels.foot_contact``) against independent references.

* Corner positions and velocities (Eq. 2) of ``foot_substep`` against the C MuJoCo path of the
  sim-to-sim runner (``qw_warp.evaluation.sim2sim.corner_measurements``: ``mj_jac`` at the corner points), on
  random states and on the states of a recorded walk of the shipped quiet policy.
* Eq. 12's inputs on hand-built kinematic states (``xpos``, ``xmat``, ``xipos``, ``cvel``,
  ``subtree_com`` written directly), checked against velocities computed by hand as ``v + w x r``:
  the fastest-descending corner (not the mean, not the centre), the substep of the largest speed and
  its height, the height weight of ``noise_penalty`` at the edges, and the ablation's centre of mass.
* The impact-event sums of ``foot_statistics`` on a force sequence whose counts, velocities, peaks and
  impulses are worked out by hand.
"""

from __future__ import annotations

import dataclasses
import pathlib

import jax
import mujoco
import mujoco_warp as mjw
import numpy as np
import pytest
import warp as wp

from configs.env import EnvConfig, RandomizationConfig
from qw_warp.evaluation.sim2sim import corner_measurements
from qw_warp.kernels.foot_contact import (
    EVENT_KINDS,
    EVENT_STATS,
    STATS_PER_KIND,
    FootBuffers,
    foot_statistics_substep,
    foot_substep,
    make_foot_buffers,
)
from qw_warp.kernels.noise_penalty import noise_penalty_cost
from qw_warp.policy.jax_policy import load_policy
from qw_warp.sim.env import QuietWalkEnv
from qw_warp.sim.model import build_model

ROOT = pathlib.Path(__file__).resolve().parents[1]
NWORLD = 4
H_MAX = 0.1


class FootState:
    """``foot_contact.FootBuffers`` of ``nworld`` worlds carried across launches, with its arrays as
    attributes. The contact state starts as after a reset (feet on the ground) unless told otherwise."""

    def __init__(self, nworld: int, in_contact: int = 1, airborne: int = 0):
        self.nworld = nworld
        self.buffers = make_foot_buffers(nworld)
        self.buffers.in_contact.fill_(in_contact)
        self.buffers.airborne_substeps.fill_(airborne)
        for name in FootBuffers.vars:
            setattr(self, name, getattr(self.buffers, name))

    def io(self) -> list:
        return [self.buffers]

    def stats(self) -> np.ndarray:
        """``[world, foot, kind, stat]`` event sums."""
        return self.event_stats.numpy().reshape(self.nworld, 2, len(EVENT_KINDS), len(EVENT_STATS))


def run_foot_substep(
    kinematics,
    foot_body,
    foot_root,
    corner_local,
    state: FootState | None = None,
    foot_force=None,
    *,
    use_corners: int = 1,
    substep: int = 0,
    contact_threshold: float = 1.0,
    min_air_substeps: int = 1,
    window_substeps: int = 4,
    timestep: float = 0.005,
):
    """One launch of ``foot_substep`` on ``kinematics`` (an ``mjw.Data``, or anything with ``xpos``,
    ``xmat``, ``xipos``, ``cvel`` and ``subtree_com`` Warp arrays). ``state`` is created (feet on the
    ground) when not given; ``foot_force`` defaults to zero. Returns the corner positions and velocities
    ``[nworld, 2, 4, 3]`` and the state."""
    nworld = kinematics.xpos.shape[0]
    state = FootState(nworld) if state is None else state
    if foot_force is None:
        foot_force = np.zeros((nworld, 2))
    corner_pos = wp.zeros((nworld, 2, 4), dtype=wp.vec3)
    corner_vel = wp.zeros((nworld, 2, 4), dtype=wp.vec3)
    wp.launch(
        foot_substep,
        dim=(nworld, 2),
        inputs=[
            wp.array(np.asarray(foot_body, np.int32), dtype=int),
            wp.array(np.asarray(foot_root, np.int32), dtype=int),
            wp.array(np.asarray(corner_local, np.float32), dtype=wp.vec3),
            wp.full(nworld, use_corners, dtype=int),
            contact_threshold,
            min_air_substeps,
            window_substeps,
            timestep,
            substep,
            kinematics.xpos,
            kinematics.xmat,
            kinematics.xipos,
            kinematics.cvel,
            kinematics.subtree_com,
            wp.array(np.asarray(foot_force, np.float32), dtype=float),
            *state.io(),
        ],
        outputs=[corner_pos, corner_vel, wp.zeros((nworld, 2), dtype=wp.vec3), wp.zeros((nworld, 2))],
    )
    return corner_pos.numpy(), corner_vel.numpy(), state


def run_statistics_substep(
    state: FootState,
    speed,
    height,
    force,
    *,
    substep: int,
    contact_threshold: float = 1.0,
    min_air_substeps: int = 1,
    window_substeps: int = 4,
    timestep: float = 0.005,
) -> None:
    """One launch of ``foot_statistics_substep`` with ``[nworld, 2]`` speeds, heights and forces."""
    array = lambda x: wp.array(np.asarray(x, np.float32), dtype=float)  # noqa: E731
    wp.launch(
        foot_statistics_substep,
        dim=(state.nworld, 2),
        inputs=[
            contact_threshold,
            min_air_substeps,
            window_substeps,
            timestep,
            substep,
            array(speed),
            array(height),
            array(force),
        ],
        outputs=state.io(),
    )


# ---------------------------------------------------------------------------------- vs C MuJoCo
def random_states(mjm, layout, rng):
    qpos = np.tile(layout.qpos_stand, (NWORLD, 1))
    qpos[:, 7:] += rng.uniform(-0.4, 0.4, size=(NWORLD, mjm.nq - 7))
    quat = rng.normal(size=(NWORLD, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 2] += rng.uniform(0.0, 0.3, size=NWORLD)
    qvel = rng.normal(scale=1.5, size=(NWORLD, mjm.nv))
    return qpos.astype(np.float32), qvel.astype(np.float32)


def mujoco_corners(mjm, layout, qpos, qvel):
    """``corner_measurements`` (the sim-to-sim runner's C MuJoCo path) of one state."""
    data = mujoco.MjData(mjm)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(mjm, data)
    return corner_measurements(mjm, data, layout, data.qvel.copy())


def assert_corners_match(pos, vel, ref_pos, ref_vel):
    np.testing.assert_allclose(pos, ref_pos, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(vel, ref_vel, rtol=1e-5, atol=1e-5 * np.abs(ref_vel).max())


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
        d.qpos.assign(qpos)
        d.qvel.assign(qvel)
        mjw.kinematics(m, d)
        mjw.com_pos(m, d)
        mjw.com_vel(m, d)
        pos, vel, _ = run_foot_substep(d, layout.foot_body, layout.foot_root, layout.corner_local)
    for w in range(NWORLD):
        assert_corners_match(pos[w], vel[w], *mujoco_corners(mjm, layout, qpos[w], qvel[w]))


def test_after_step_the_corners_describe_the_state_before_integration(sim, warp_cpu):
    mjm, layout, m, d = sim
    qpos, qvel = random_states(mjm, layout, np.random.default_rng(1))
    with wp.ScopedDevice(warp_cpu):
        d.qpos.assign(qpos)
        d.qvel.assign(qvel)
        mjw.step(m, d)
        after_qpos = d.qpos.numpy()
        pos, vel, _ = run_foot_substep(d, layout.foot_body, layout.foot_root, layout.corner_local)
    assert not np.allclose(after_qpos, qpos)  # the state did move on
    for w in range(NWORLD):
        assert_corners_match(pos[w], vel[w], *mujoco_corners(mjm, layout, qpos[w], qvel[w]))


def test_corners_match_mujoco_along_a_walk_of_the_shipped_quiet_policy(warp_cpu):
    """One second of the shipped quiet policy walking at 0.4 m/s in the Warp env (3 worlds): after every
    control step, the kernel's corners of the current state equal C MuJoCo's ``corner_measurements``."""
    policy = load_policy(ROOT / "policies" / "quiet")
    config = dataclasses.replace(
        policy.env_config,
        randomization=RandomizationConfig(
            friction=False, added_mass=False, push=False, init_joint_noise=0.05
        ),
        observations=dataclasses.replace(policy.env_config.observations, noise=False),
    )
    nworld = 3
    env = QuietWalkEnv(config, num_envs=nworld, device="cpu", seed=5)
    height = config.commands.nominal_base_height
    first = env.reset(commands=np.array([[0.4, 0.0, 0.0, height, k] for k in (0.0, 0.5, 1.0)]))

    @jax.jit
    def step(history):
        out = env.step(policy.actions(history))
        return out.history, out.done

    mjm, layout, m, d = env.mj_model, env.layout, env.m, env.d
    history, speeds = first.history, []
    for _ in range(50):
        history, done = step(history)
        assert not np.any(np.asarray(done))
        qpos, qvel = d.qpos.numpy(), d.qvel.numpy()
        with wp.ScopedDevice(warp_cpu):
            mjw.kinematics(m, d)
            mjw.com_pos(m, d)
            mjw.com_vel(m, d)
            pos, vel, _ = run_foot_substep(d, layout.foot_body, layout.foot_root, layout.corner_local)
        for w in range(nworld):
            ref_pos, ref_vel = mujoco_corners(mjm, layout, qpos[w], qvel[w])
            np.testing.assert_allclose(pos[w], ref_pos, atol=1e-5)
            # relative to the walk's velocity scale (a few m/s at most)
            np.testing.assert_allclose(vel[w], ref_vel, atol=1e-5 * max(1.0, np.abs(ref_vel).max()))
            speeds.append(np.max(-ref_vel[..., 2]))
    assert max(speeds) > 0.3  # the feet did swing and land: the comparison saw real motion


# ---------------------------------------------------------------------------------- Eq. 12 inputs
def rotation(yaw: float, pitch: float = 0.0) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch)``."""
    cz, sz, cy, sy = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return rz @ ry


@dataclasses.dataclass
class Kinematics:
    """Hand-built ``mjw.Data`` kinematic buffers: body 0 the world, bodies 1 and 2 the two feet, each
    its own root (so ``subtree_com`` of the foot body is the reference point of its ``cvel``)."""

    xpos: wp.array
    xmat: wp.array
    xipos: wp.array
    cvel: wp.array
    subtree_com: wp.array

    FOOT_BODY = (1, 2)

    @classmethod
    def rigid_motion(cls, poses: list[list[dict]]) -> Kinematics:
        """``poses[world][foot]``: ``pos``, ``rot`` (3x3), ``com`` (world), ``w`` (angular velocity),
        ``pivot`` (a point of zero velocity) and ``lift`` (a translation velocity added on top): each
        foot moves as ``v(p) = lift + w x (p - pivot)``. ``subtree_com`` is put at ``ref``, another
        point than the centre of mass, and ``cvel``'s linear part is the velocity there (MuJoCo's
        convention), so the kernel's ``v + w x (p - subtree_com)`` is tested, not assumed."""
        n = len(poses)
        xpos, xipos, subtree = np.zeros((3, n, 3, 3))
        xmat = np.tile(np.eye(3), (n, 3, 1, 1))
        cvel = np.zeros((n, 3, 6))
        for w, feet in enumerate(poses):
            for foot, pose in enumerate(feet):
                b = cls.FOOT_BODY[foot]
                xpos[w, b], xmat[w, b], xipos[w, b] = pose["pos"], pose["rot"], pose["com"]
                ref = pose["com"] + np.array([0.3, -0.2, 0.4])
                subtree[w, b] = ref
                omega = np.asarray(pose["w"], float)
                cvel[w, b, :3] = omega
                cvel[w, b, 3:] = pose.get("lift", np.zeros(3)) + np.cross(omega, ref - pose["pivot"])
        f32 = lambda x: x.astype(np.float32)  # noqa: E731
        return cls(
            xpos=wp.array(f32(xpos), dtype=wp.vec3),
            xmat=wp.array(f32(xmat), dtype=wp.mat33),
            xipos=wp.array(f32(xipos), dtype=wp.vec3),
            cvel=wp.array(f32(cvel), dtype=wp.spatial_vector),
            subtree_com=wp.array(f32(subtree), dtype=wp.vec3),
        )


CORNERS = np.array(
    [[0.14, 0.04, -0.035], [0.14, -0.04, -0.035], [-0.06, 0.04, -0.035], [-0.06, -0.04, -0.035]]
)
"""A sole rectangle in the foot body frame (front-left, front-right, rear-left, rear-right)."""


def hand_velocities(pose: dict, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 2 by hand: world corner points, their velocities ``v_com + w x r_i`` (``r_i`` from the
    centre of mass) and the centre of mass's velocity."""
    points = pose["pos"] + corners @ pose["rot"].T
    omega = np.asarray(pose["w"], float)
    v_com = pose.get("lift", np.zeros(3)) + np.cross(omega, pose["com"] - pose["pivot"])
    return points, v_com + np.cross(omega, points - pose["com"]), v_com


def launch_poses(poses, corners=CORNERS, **kwargs):
    kin = Kinematics.rigid_motion(poses)
    corner_local = np.stack([corners, corners])
    return run_foot_substep(kin, Kinematics.FOOT_BODY, Kinematics.FOOT_BODY, corner_local, **kwargs)


def pitching_foot(yaw: float = 0.5, height: float = 0.04) -> dict:
    """A foot turned by ``yaw`` and pitched a little, rotating about a world-y axis (pure pitch) through
    a pivot just behind its most forward corner: that corner descends, the three others rise."""
    pos = np.array([0.1, 0.2, height + 0.035])
    rot = rotation(yaw, pitch=0.08)
    points = pos + CORNERS @ rot.T
    x = np.sort(points[:, 0])
    pivot = np.array([(x[-1] + 3 * x[-2]) / 4, 0.0, points[:, 2].mean()])
    return {
        "pos": pos,
        "rot": rot,
        "com": pos + rot @ np.array([0.03, 0.0, -0.01]),
        "w": [0, 4.0, 0],
        "pivot": pivot,
    }


def test_v_max_is_the_fastest_descending_corner_not_the_mean_or_the_centre(warp_cpu):
    left, right = pitching_foot(0.5), pitching_foot(-0.9, height=0.07)
    with wp.ScopedDevice(warp_cpu):
        pos, vel, state = launch_poses([[left, right]])
    for foot, pose in enumerate((left, right)):
        points, velocity, v_com = hand_velocities(pose, CORNERS)
        np.testing.assert_allclose(pos[0, foot], points, atol=1e-6)
        np.testing.assert_allclose(vel[0, foot], velocity, atol=1e-5)
        descending = -velocity[:, 2]
        assert (descending > 0).sum() == 1  # one corner comes down, the three others go up
        assert -v_com[2] < 0 and -velocity[:, 2].mean() < 0  # the centre and the mean rise
        assert state.v_max.numpy()[0, foot] == pytest.approx(descending.max(), rel=1e-5)
        assert state.v_max.numpy()[0, foot] > 0.05
        # the full speed of a rising corner is larger: only the downward component counts
        assert np.linalg.norm(velocity, axis=1).max() > 1.5 * descending.max()
        assert state.h_at_v_max.numpy()[0, foot] == pytest.approx(points[:, 2].min(), abs=1e-6)


def test_v_max_keeps_the_fastest_substep_and_its_height(warp_cpu):
    """Four substeps of one control step; the fastest descent is in the second, so ``v_max`` is that
    substep's speed and ``h_at_v_max`` that substep's height, not the last one's. Substep 0 restarts
    the maxima left by the previous control step."""
    speeds = np.array([[0.2, 0.3], [0.9, 0.1], [0.5, 0.7], [0.1, 0.0]])  # [substep, foot]
    heights = np.array([[0.05, 0.09], [0.03, 0.08], [0.01, 0.04], [0.0, 0.0]])
    with wp.ScopedDevice(warp_cpu):
        state = FootState(1)
        run_statistics_substep(state, [[5.0, 5.0]], [[0.2, 0.2]], [[50.0, 50.0]], substep=0)  # last step
        for substep in range(4):
            run_statistics_substep(
                state, speeds[None, substep], heights[None, substep], [[50.0, 50.0]], substep=substep
            )
    fastest = speeds.argmax(axis=0)
    assert fastest.tolist() == [1, 2]
    np.testing.assert_allclose(state.v_max.numpy()[0], [0.9, 0.7], rtol=1e-6)
    np.testing.assert_allclose(state.h_at_v_max.numpy()[0], [0.03, 0.04], rtol=1e-6)

    # The same through foot_substep's kinematics: a foot falling straight down at a speed that peaks
    # in substep 1 while it keeps lowering.
    drops = [(0.06, 0.4), (0.045, 1.1), (0.03, 0.8), (0.02, 0.6)]  # (lowest corner height, speed)
    with wp.ScopedDevice(warp_cpu):
        state = FootState(1)
        for substep, (h, v) in enumerate(drops):
            pose = {
                "pos": np.array([0.0, 0.0, h + 0.035]),
                "rot": np.eye(3),
                "com": np.array([0.0, 0.0, h + 0.06]),
                "w": [0.0, 0.0, 0.0],
                "pivot": np.zeros(3),
                "lift": np.array([0.0, 0.0, -v]),
            }
            launch_poses([[pose, pose]], state=state, substep=substep)
    np.testing.assert_allclose(state.v_max.numpy()[0], 1.1, rtol=1e-6)
    np.testing.assert_allclose(state.h_at_v_max.numpy()[0], 0.045, rtol=1e-5)


def test_noise_cost_of_the_kernel_inputs_at_the_height_edges(warp_cpu):
    """Feet coming down above h_max, at h_max, on the ground and below it: the kernel's ``(v_max,
    h_at_v_max)`` through ``noise_penalty_cost`` give ``|v|^2 (1 - h/h_max)^2 K``, weight 0 at and above
    h_max and 1 at or below the ground, computed here by hand."""
    flat = np.array([[0.1, 0.04, 0.0], [0.1, -0.04, 0.0], [-0.05, 0.04, 0.0], [-0.05, -0.04, 0.0]])
    cases = [  # (lowest corner height, downward speed) per world and foot
        [(0.15, 1.0), (H_MAX, 0.8)],
        [(0.05, 0.6), (0.0, 0.7)],
        [(-0.01, 0.5), (0.025, 1.3)],
    ]
    k = np.array([1.0, 0.5, 0.8])
    poses = [
        [
            {
                "pos": np.array([0.0, 0.0, h]),
                "rot": np.eye(3),
                "com": np.array([0.02, 0.0, h + 0.03]),
                "w": [0.0, 0.0, 0.0],
                "pivot": np.zeros(3),
                "lift": np.array([0.1, -0.2, -v]),
            }
            for h, v in world
        ]
        for world in cases
    ]
    with wp.ScopedDevice(warp_cpu):
        _, _, state = launch_poses(poses, corners=flat)
        cost = wp.zeros(len(cases), dtype=float)
        wp.launch(
            noise_penalty_cost,
            dim=len(cases),
            inputs=[wp.array(k.astype(np.float32), dtype=float), state.v_max, state.h_at_v_max, H_MAX],
            outputs=[cost],
        )
    h = np.array([[c[0] for c in world] for world in cases])
    v = np.array([[c[1] for c in world] for world in cases])
    np.testing.assert_allclose(state.v_max.numpy(), v, rtol=1e-6)
    np.testing.assert_allclose(state.h_at_v_max.numpy(), h, atol=1e-7)
    weight = np.array([[0.0, 0.0], [0.25, 1.0], [1.0, 0.5625]])  # (1 - h/h_max)^2, clipped as specified
    expected = (v**2 * weight).sum(axis=1) * k
    np.testing.assert_allclose(cost.numpy(), expected, rtol=1e-5)
    assert cost.numpy()[0] == 0.0  # both feet at or above h_max: no cost however fast they come down


def test_ablation_prices_the_centre_of_mass_not_the_corners(warp_cpu):
    """``use_corners=0``: ``v_max = max(0, -v_com,z)`` with the velocity at ``xipos`` and ``h_at_v_max``
    the centre of mass's height, though a corner comes down faster and lower; the event's impact
    velocity stays the fastest corner's."""
    left = pitching_foot(0.5)
    # the whole foot also sinks, so that its centre of mass comes down at 0.15 m/s
    left["lift"] = np.array([0.0, 0.0, -0.15 - np.cross(left["w"], left["com"] - left["pivot"])[2]])
    right = pitching_foot(-0.9, height=0.05)  # its centre rises: v_max 0 though a corner descends
    with wp.ScopedDevice(warp_cpu):
        state = FootState(1, in_contact=0, airborne=20)
        _, vel, _ = launch_poses([[left, right]], state=state, use_corners=0, foot_force=[[30.0, 0.0]])
    _, velocity_l, v_com_l = hand_velocities(left, CORNERS)
    _, velocity_r, v_com_r = hand_velocities(right, CORNERS)
    np.testing.assert_allclose(vel[0, 0], velocity_l, atol=1e-5)
    assert 0 < -v_com_l[2] < 0.5 * np.max(-velocity_l[:, 2])  # the corner is much faster
    assert v_com_r[2] > 0 and np.max(-velocity_r[:, 2]) > 0.05
    np.testing.assert_allclose(state.v_max.numpy()[0], [-v_com_l[2], 0.0], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(state.h_at_v_max.numpy()[0], [left["com"][2], right["com"][2]], rtol=1e-6)
    stats = state.stats()[0, 0, 0]  # left foot touched down
    assert stats[0] == 1.0
    assert stats[1] == pytest.approx(np.max(-velocity_l[:, 2]), rel=1e-5)

    with wp.ScopedDevice(warp_cpu):  # the same states priced at the corners
        _, _, corners = launch_poses([[left, right]], use_corners=1)
    np.testing.assert_allclose(
        corners.v_max.numpy()[0], [np.max(-velocity_l[:, 2]), np.max(-velocity_r[:, 2])], rtol=1e-5
    )


# ---------------------------------------------------------------------------------- impact events
DT = 0.005
# Left foot, per substep: (normal force N, fastest corner speed m/s). Feet on the ground at the start
# (as after a reset), then 4 substeps in the air, a touchdown, a 1-substep lift that makes the next
# onset a re-contact and closes the touchdown's window early, a window that runs its 4 substeps, and a
# last re-contact whose window is still open at the end.
LEFT = [
    (50.0, 0.10),  # 0: still on the ground from the reset: not an onset
    (0.0, 0.20),  # 1-4: airborne
    (0.5, 0.30),  # at or below the 1 N threshold: no contact
    (0.0, 0.40),
    (1.0, 0.50),
    (100.0, 0.70),  # 5: touchdown (4 substeps airborne >= 3), window 5..8
    (300.0, 0.20),
    (0.0, 0.30),  # 7: lifts for one substep (still inside the window: force 0 adds nothing)
    (200.0, 0.45),  # 8: re-contact (1 substep airborne); closes the touchdown window (5, 6, 7)
    (150.0, 0.10),
    (120.0, 0.05),
    (80.0, 0.02),  # 11: the re-contact window (8..11) closes at its end
    (60.0, 0.01),
    (0.0, 0.30),
    (40.0, 0.35),  # 14: re-contact, window open at the end
    (45.0, 0.05),
]
# Right foot: a contact that flickers off for one substep right after the reset (a re-contact, not a
# touchdown), then stays on.
RIGHT = [(20.0, 0.3), (0.0, 0.2), (25.0, 0.25)] + [(30.0, 0.0)] * (len(LEFT) - 3)


def test_event_counts_velocities_peaks_and_impulses_by_hand(warp_cpu):
    forces = np.array([[f for f, _ in LEFT], [f for f, _ in RIGHT]]).T
    speeds = np.array([[s for _, s in LEFT], [s for _, s in RIGHT]]).T
    totals = np.zeros((2, len(EVENT_KINDS), len(EVENT_STATS)))
    peak_force = []
    with wp.ScopedDevice(warp_cpu):
        state = FootState(1)  # in contact, airborne 0: as after a reset
        for i in range(len(LEFT)):
            substep = i % 4
            if substep == 0:  # the env zeroes the per-step sums at the start of a control step
                state.event_stats.zero_()
                state.peak_force.zero_()
            run_statistics_substep(
                state,
                speeds[None, i],
                np.zeros((1, 2)),
                forces[None, i],
                substep=substep,
                min_air_substeps=3,
                window_substeps=4,
                timestep=DT,
            )
            if substep == 3:
                totals += state.stats()[0]
                peak_force.append(state.peak_force.numpy()[0].copy())
    touchdown, recontact = (EVENT_KINDS.index(k) for k in ("touchdown", "recontact"))
    stat = {name: EVENT_STATS.index(name) for name in EVENT_STATS}
    expected = np.zeros_like(totals)
    impulse_td, impulse_rc = (100 + 300 + 0) * DT, (200 + 150 + 120 + 80) * DT
    expected[0, touchdown] = [1, 0.70, 0.70**2, 1, 300.0, impulse_td, impulse_td**2]
    expected[0, recontact, : stat["closed"]] = [2, 0.45 + 0.35, 0.45**2 + 0.35**2]
    expected[0, recontact, stat["closed"] :] = [1, 200.0, impulse_rc, impulse_rc**2]
    expected[1, recontact, : stat["closed"]] = [1, 0.25, 0.25**2]
    impulse_right = (25.0 + 30.0 * 3) * DT  # the flicker's re-contact window: substeps 2..5
    expected[1, recontact, stat["closed"] :] = [1, 30.0, impulse_right, impulse_right**2]
    np.testing.assert_allclose(totals, expected, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(
        np.array(peak_force), [[50.0, 30.0], [300.0, 30.0], [200.0, 30.0], [60.0, 30.0]]
    )
    assert int(STATS_PER_KIND) == len(EVENT_STATS)
    # the last onset's window is still open: 2 substeps in, with its force so far
    assert state.window_left.numpy()[0, 0] == 2 and state.window_kind.numpy()[0, 0] == recontact
    assert state.window_impulse.numpy()[0, 0] == pytest.approx((40.0 + 45.0) * DT)


def test_contact_chatter_is_not_a_touchdown(warp_cpu):
    """A contact counts as a landing only after ``min_air_substeps`` substeps without contact; shorter
    gaps are re-contacts, and the feet on the ground at the reset are no onset at all."""
    forces = [10.0, 0.0, 10.0, 10.0, 0.0, 0.0, 10.0]
    kinds = []
    with wp.ScopedDevice(warp_cpu):
        state = FootState(NWORLD)
        for i, force in enumerate(forces):
            state.event_stats.zero_()
            run_statistics_substep(
                state,
                np.full((NWORLD, 2), 0.3),
                np.zeros((NWORLD, 2)),
                np.tile([[force, 10.0]], (NWORLD, 1)),
                substep=i % 4,
                min_air_substeps=2,
            )
            stats = state.stats()
            np.testing.assert_array_equal(stats, np.repeat(stats[:1], NWORLD, axis=0))
            assert np.all(stats[:, 1, :, 0] == 0)  # the right foot never left the ground
            kinds.append(stats[0, 0, :, 0].tolist())
    touchdown, recontact = zip(*kinds, strict=True)
    assert list(touchdown) == [0, 0, 0, 0, 0, 0, 1]  # after 2 substeps in the air
    assert list(recontact) == [0, 0, 1, 0, 0, 0, 0]  # the 1-substep flicker
