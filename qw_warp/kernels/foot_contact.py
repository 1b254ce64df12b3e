"""Foot-corner kinematics and foot-ground contact, per physics substep (paper Section 2.1).

Which state the outputs describe: ``mujoco_warp.step`` computes positions, velocities (``xpos``,
``xmat``, ``cvel``, ``subtree_com``), contacts and constraint forces for the state *before* it
integrates, then advances ``qpos``/``qvel``. The kernels here run right after each ``step`` and read
those kinematic buffers, so every corner position, corner velocity, contact and force they produce
belongs to the state at the start of that substep, one substep (5 ms) behind ``qpos``/``qvel``.
"""

from __future__ import annotations

import warp as wp
from mujoco_warp._src.support import contact_force_fn
from mujoco_warp._src.types import vec5

NUM_FEET = 2
NUM_CORNERS = 4


@wp.func
def point_velocity(cvel: wp.spatial_vector, subtree_com_root: wp.vec3, point: wp.vec3) -> wp.vec3:
    """World velocity (m/s) of a point rigidly attached to a body.

    MuJoCo's ``cvel = [w; v_o]`` is the body's spatial velocity in world orientation, its linear part
    taken at ``subtree_com`` of the body's root. The velocity of a point p is then
    ``v_p = v_o + w x (p - subtree_com_root)``, which equals the paper's Eq. 2,
    ``v_i = v_com + w x r_i`` with ``r_i`` from the body's centre of mass.
    """
    w = wp.spatial_top(cvel)
    v = wp.spatial_bottom(cvel)
    return v + wp.cross(w, point - subtree_com_root)


@wp.kernel
def foot_contact_forces(
    # Model:
    opt_cone: int,
    geom_foot: wp.array[int],
    floor_geom: int,
    # Data in:
    nacon_in: wp.array[int],
    contact_frame_in: wp.array[wp.mat33],
    contact_friction_in: wp.array[vec5],
    contact_dim_in: wp.array[int],
    contact_efc_address_in: wp.array2d[int],
    contact_worldid_in: wp.array[int],
    contact_adhesion_in: wp.array[float],
    contact_geom_in: wp.array[wp.vec2i],
    efc_force_in: wp.array2d[float],
    njmax_in: int,
    # Out:
    foot_force_out: wp.array2d[float],
    self_contacts_out: wp.array[int],
):
    """Sum the normal force (N) of each foot's sole contacts with the floor; count self-contacts.

    One thread per contact slot. ``foot_force_out[world, foot]`` and ``self_contacts_out[world]`` must
    be zero before the launch. A self-contact is a contact between two robot geoms (no floor).
    """
    contactid = wp.tid()
    if contactid >= nacon_in[0]:
        return
    worldid = contact_worldid_in[contactid]
    geoms = contact_geom_in[contactid]
    if geoms[0] != floor_geom and geoms[1] != floor_geom:
        wp.atomic_add(self_contacts_out, worldid, 1)
        return
    other = geoms[0]
    if other == floor_geom:
        other = geoms[1]
    foot = geom_foot[other]
    if foot < 0:
        return
    force = contact_force_fn(
        opt_cone,
        contact_frame_in,
        contact_friction_in,
        contact_dim_in,
        contact_efc_address_in,
        contact_adhesion_in,
        efc_force_in,
        njmax_in,
        nacon_in,
        worldid,
        contactid,
        False,
    )
    wp.atomic_add(foot_force_out, worldid, foot, wp.max(force[0], 0.0))


@wp.kernel
def foot_substep(
    # Model:
    foot_body: wp.array[int],
    foot_root: wp.array[int],
    corner_local: wp.array2d[wp.vec3],
    use_corners: int,
    contact_threshold: float,
    min_air_substeps: int,
    substep: int,
    # Data in:
    xpos_in: wp.array2d[wp.vec3],
    xmat_in: wp.array2d[wp.mat33],
    xipos_in: wp.array2d[wp.vec3],
    cvel_in: wp.array2d[wp.spatial_vector],
    subtree_com_in: wp.array2d[wp.vec3],
    foot_force_in: wp.array2d[float],
    # In/out (per control step accumulators, reset by the caller at substep 0):
    in_contact_io: wp.array2d[int],
    airborne_substeps_io: wp.array2d[int],
    v_max_io: wp.array2d[float],
    h_at_v_max_io: wp.array2d[float],
    touchdown_io: wp.array2d[float],
    touchdown_velocity_io: wp.array2d[float],
    peak_force_io: wp.array2d[float],
    # Out (this substep):
    corner_pos_out: wp.array3d[wp.vec3],
    corner_vel_out: wp.array3d[wp.vec3],
    foot_vel_out: wp.array2d[wp.vec3],
    foot_height_out: wp.array2d[float],
):
    """Corner kinematics (Eq. 2) and the per-control-step foot statistics of Eq. 12.

    One thread per (world, foot). For corner i with body-frame offset ``c_i`` (m):
    ``p_i = xpos + xmat c_i`` and ``v_i = v + w x (p_i - subtree_com_root)`` (world frame, m/s).
    The descending speed is ``s = max(0, max_i -v_i,z)`` (corners) or ``max(0, -v_com,z)`` with the
    foot centre-of-mass velocity (``use_corners = 0``, the ablation). ``h_foot = min_i p_i,z`` is the
    lowest corner's height above the ground plane z = 0 (m).

    Accumulated over the substeps of one control step:
      * ``v_max``: the largest ``s``; ``h_at_v_max``: ``h_foot`` at that substep, so the height weight
        of Eq. 12 is evaluated at the same instant as the velocity;
      * ``touchdown``: 1 if the foot's floor normal force crossed ``contact_threshold`` (N) from below
        in any substep after at least ``min_air_substeps`` substeps below it (``airborne_substeps``
        counts them across control steps), so that contact chatter, a force flickering around the
        threshold while the foot rests, is not a landing; ``touchdown_velocity``: the fastest
        corner's descending speed at that substep (always from the corners, the paper's Table 2
        metric);
      * ``peak_force``: the largest foot normal force (N).
    """
    worldid, foot = wp.tid()
    body = foot_body[foot]
    root = foot_root[foot]
    pos = xpos_in[worldid, body]
    rot = xmat_in[worldid, body]
    cvel = cvel_in[worldid, body]
    com_root = subtree_com_in[worldid, root]

    corner_speed = float(0.0)
    h_foot = float(1.0e10)
    for i in range(NUM_CORNERS):
        p = pos + rot @ corner_local[foot, i]
        v = point_velocity(cvel, com_root, p)
        corner_pos_out[worldid, foot, i] = p
        corner_vel_out[worldid, foot, i] = v
        corner_speed = wp.max(corner_speed, -v[2])
        h_foot = wp.min(h_foot, p[2])

    foot_vel = point_velocity(cvel, com_root, xipos_in[worldid, body])
    foot_vel_out[worldid, foot] = foot_vel
    foot_height_out[worldid, foot] = h_foot

    speed = corner_speed
    if use_corners == 0:
        speed = wp.max(0.0, -foot_vel[2])
    if substep == 0 or speed > v_max_io[worldid, foot]:
        v_max_io[worldid, foot] = speed
        h_at_v_max_io[worldid, foot] = h_foot

    force = foot_force_in[worldid, foot]
    contact = int(0)
    if force > contact_threshold:
        contact = 1
    airborne = airborne_substeps_io[worldid, foot]
    if contact == 1:
        if airborne >= min_air_substeps and touchdown_io[worldid, foot] == 0.0:
            touchdown_io[worldid, foot] = 1.0
            touchdown_velocity_io[worldid, foot] = corner_speed
        airborne_substeps_io[worldid, foot] = 0
    elif airborne < 1000000:
        airborne_substeps_io[worldid, foot] = airborne + 1
    in_contact_io[worldid, foot] = contact
    peak_force_io[worldid, foot] = wp.max(peak_force_io[worldid, foot], force)
