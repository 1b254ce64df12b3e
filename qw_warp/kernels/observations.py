"""Policy observation o_t (Eq. 3), its history, and the critic's privileged observation.

Layout of ``o_t`` (``observation_terms``, 49 values, 47 without the gait clock): base angular
velocity (3, base frame, rad/s, x ``ang_vel_scale``), gravity direction (3, base frame), leg joint
positions relative to q_stand (12, rad, x ``joint_pos_scale``), leg joint velocities (12, rad/s,
x ``joint_vel_scale``), the previous action a_(t-1) (12), with the gait clock on
``sin, cos(2 pi phi_left)`` (2, the phase at the time the next action is applied, see ``gait.py``),
and the command c_cmd = [vx, vy, yaw rate, height, K] (5, x ``command_scale``). Noise, when enabled,
is uniform and added before scaling.

The privileged observation (``privileged_terms``) is the noise-free o_t followed by what only the
simulator knows: base linear velocity (3, base frame), base height (1), foot heights (2), the 8
corner velocities (24, world frame), foot normal forces (2, N), contact flags (2), air times (2),
sole friction (1) and added base mass (1). Foot and corner quantities are those of the last substep
(see ``foot_contact.py``: one substep behind ``qpos``/``qvel``).
"""

from __future__ import annotations

import warp as wp

from qw_warp.kernels.base_state import (
    base_angular_velocity,
    base_linear_velocity,
    base_rotation,
    projected_gravity,
)
from qw_warp.kernels.episode import RNG_OBS_NOISE, world_rng
from qw_warp.kernels.gait import leg_phase

NUM_LEG = 12


def observation_terms(gait_clock: bool = False) -> tuple[tuple[str, int], ...]:
    """Names and sizes of o_t's parts, in order (the gait clock only with ``GaitConfig.clock``)."""
    clock = (("gait_clock", 2),) if gait_clock else ()
    return (
        ("base_ang_vel", 3),
        ("projected_gravity", 3),
        ("joint_pos", NUM_LEG),
        ("joint_vel", NUM_LEG),
        ("last_action", NUM_LEG),
        *clock,
        ("command", 5),
    )


def privileged_terms(gait_clock: bool = False) -> tuple[tuple[str, int], ...]:
    """Names and sizes of the privileged observation's parts, in order."""
    return (
        ("policy_obs_clean", terms_size(observation_terms(gait_clock))),
        ("base_lin_vel", 3),
        ("base_height", 1),
        ("foot_height", 2),
        ("corner_vel", 24),
        ("foot_force", 2),
        ("foot_contact", 2),
        ("air_time", 2),
        ("friction", 1),
        ("added_mass", 1),
    )


def terms_size(terms: tuple[tuple[str, int], ...]) -> int:
    """Number of values in the flat vector of ``terms``."""
    return sum(size for _, size in terms)


def term_slices(terms: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    """Where each named part lies in the flat vector."""
    slices, start = {}, 0
    for name, size in terms:
        slices[name] = slice(start, start + size)
        start += size
    return slices


@wp.func
def put(
    obs: wp.array2d[float],
    clean: wp.array2d[float],
    worldid: int,
    i: int,
    value: float,
    noise: float,
    scale: float,
):
    clean[worldid, i] = value * scale
    obs[worldid, i] = (value + noise) * scale


@wp.kernel
def compute_observations(
    world_seed: wp.array[int],
    world_index: wp.array[int],
    leg_qpos_adr: wp.array[int],
    leg_dof_adr: wp.array[int],
    leg_stand: wp.array[float],
    scales: wp.array[float],
    command_scale: wp.array[float],
    noise_levels: wp.array[float],
    rng_counter: wp.array[int],
    gait_clock: int,
    gait_period: float,
    control_dt: float,
    # Data in:
    qpos_in: wp.array2d[float],
    qvel_in: wp.array2d[float],
    # Env state in:
    action_in: wp.array2d[float],
    command_in: wp.array2d[float],
    foot_height_in: wp.array2d[float],
    corner_vel_in: wp.array3d[wp.vec3],
    foot_force_in: wp.array2d[float],
    in_contact_in: wp.array2d[int],
    air_time_in: wp.array2d[float],
    friction_in: wp.array[float],
    added_mass_in: wp.array[float],
    episode_step_in: wp.array[int],
    # In/out:
    fresh_io: wp.array[int],
    # Out:
    obs_out: wp.array2d[float],
    privileged_out: wp.array2d[float],
    history_out: wp.array3d[float],
    base_velocity_out: wp.array2d[float],
):
    """o_t, the observation history (oldest first) and the privileged observation, per world.

    ``scales = [ang_vel, joint_pos, joint_vel]``; ``noise_levels = [ang_vel, gravity, joint_pos,
    joint_vel]`` (all zero when noise is off). A world with ``fresh = 1`` (just reset) gets its whole
    history filled with the current o_t.
    """
    worldid = wp.tid()
    state = world_rng(world_seed[worldid], RNG_OBS_NOISE, rng_counter[0], world_index[worldid])
    rot = base_rotation(qpos_in, worldid)
    gravity = projected_gravity(rot)
    ang_vel = base_angular_velocity(qvel_in, worldid)
    lin_vel = base_linear_velocity(qvel_in, rot, worldid)

    i = int(0)
    for k in range(3):
        put(
            obs_out,
            privileged_out,
            worldid,
            i,
            ang_vel[k],
            wp.randf(state, -1.0, 1.0) * noise_levels[0],
            scales[0],
        )
        i += 1
    for k in range(3):
        put(
            obs_out, privileged_out, worldid, i, gravity[k], wp.randf(state, -1.0, 1.0) * noise_levels[1], 1.0
        )
        i += 1
    for j in range(NUM_LEG):
        q = qpos_in[worldid, leg_qpos_adr[j]] - leg_stand[j]
        put(obs_out, privileged_out, worldid, i, q, wp.randf(state, -1.0, 1.0) * noise_levels[2], scales[1])
        i += 1
    for j in range(NUM_LEG):
        qd = qvel_in[worldid, leg_dof_adr[j]]
        put(obs_out, privileged_out, worldid, i, qd, wp.randf(state, -1.0, 1.0) * noise_levels[3], scales[2])
        i += 1
    for j in range(NUM_LEG):
        put(obs_out, privileged_out, worldid, i, action_in[worldid, j], 0.0, 1.0)
        i += 1
    if gait_clock != 0:
        angle = 2.0 * wp.pi * leg_phase(episode_step_in[worldid], control_dt, gait_period, 0)
        put(obs_out, privileged_out, worldid, i, wp.sin(angle), 0.0, 1.0)
        put(obs_out, privileged_out, worldid, i + 1, wp.cos(angle), 0.0, 1.0)
        i += 2
    for c in range(5):
        put(obs_out, privileged_out, worldid, i, command_in[worldid, c], 0.0, command_scale[c])
        i += 1

    for k in range(3):
        privileged_out[worldid, i] = lin_vel[k]
        base_velocity_out[worldid, k] = lin_vel[k]
        i += 1
    privileged_out[worldid, i] = qpos_in[worldid, 2]
    i += 1
    for foot in range(2):
        privileged_out[worldid, i] = foot_height_in[worldid, foot]
        i += 1
    for foot in range(2):
        for c in range(4):
            v = corner_vel_in[worldid, foot, c]
            for k in range(3):
                privileged_out[worldid, i] = v[k]
                i += 1
    for foot in range(2):
        privileged_out[worldid, i] = foot_force_in[worldid, foot]
        i += 1
    for foot in range(2):
        privileged_out[worldid, i] = float(in_contact_in[worldid, foot])
        i += 1
    for foot in range(2):
        privileged_out[worldid, i] = air_time_in[worldid, foot]
        i += 1
    privileged_out[worldid, i] = friction_in[worldid]
    i += 1
    privileged_out[worldid, i] = added_mass_in[worldid]

    length = history_out.shape[1]
    num_obs = obs_out.shape[1]
    if fresh_io[worldid] != 0:
        for h in range(length):
            for k in range(num_obs):
                history_out[worldid, h, k] = obs_out[worldid, k]
        fresh_io[worldid] = 0
    else:
        for h in range(length - 1):
            for k in range(num_obs):
                history_out[worldid, h, k] = history_out[worldid, h + 1, k]
        for k in range(num_obs):
            history_out[worldid, length - 1, k] = obs_out[worldid, k]
