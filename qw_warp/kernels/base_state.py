"""Base (pelvis) state from the free joint, in the frames the rewards and observations use.

MuJoCo's free joint stores ``qpos = [p (world, m), q (w, x, y, z)]`` and ``qvel = [v (world, m/s),
w (base frame, rad/s)]``. These helpers read the *current* state, after integration.
"""

from __future__ import annotations

import warp as wp


@wp.func
def base_rotation(qpos: wp.array2d[float], worldid: int) -> wp.quat:
    """Base orientation as a Warp quaternion (x, y, z, w) from MuJoCo's (w, x, y, z)."""
    return wp.normalize(wp.quat(qpos[worldid, 4], qpos[worldid, 5], qpos[worldid, 6], qpos[worldid, 3]))


@wp.func
def projected_gravity(rotation: wp.quat) -> wp.vec3:
    """Unit gravity direction in the base frame, g = R^T (0, 0, -1)."""
    return wp.quat_rotate_inv(rotation, wp.vec3(0.0, 0.0, -1.0))


@wp.func
def base_linear_velocity(qvel: wp.array2d[float], rotation: wp.quat, worldid: int) -> wp.vec3:
    """Base linear velocity in the base frame (m/s), R^T v_world."""
    return wp.quat_rotate_inv(rotation, wp.vec3(qvel[worldid, 0], qvel[worldid, 1], qvel[worldid, 2]))


@wp.func
def base_angular_velocity(qvel: wp.array2d[float], worldid: int) -> wp.vec3:
    """Base angular velocity in the base frame (rad/s), as the free joint stores it."""
    return wp.vec3(qvel[worldid, 3], qvel[worldid, 4], qvel[worldid, 5])
