"""Foot-corner kinematics, foot-ground contact and impact events, per physics substep (Section 2.1).

These kernels are the one definition of every foot quantity the project reports: training's rewards,
the Warp evaluation and the C MuJoCo sim-to-sim runner (``qw_warp.evaluation.sim2sim``, which feeds the same
``foot_statistics`` function the contact forces and corner speeds it gets from MuJoCo's own API).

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

EVENT_KINDS: tuple[str, ...] = ("touchdown", "recontact")
"""Impact events: every contact onset of a foot is one. A *touchdown* follows at least
``touchdown_min_air_s`` without contact (a landing after a swing); a *re-contact* follows a shorter gap
(the sole pivots and slaps back within stance). See ``configs.env.NoisePenaltyConfig``."""
EVENT_STATS: tuple[str, ...] = (
    "count",
    "velocity",
    "velocity_sq",
    "closed",
    "peak_force",
    "impulse",
    "impulse_sq",
)
"""Per foot, control step and event kind, in ``event_stats[world, foot, kind * 7 + stat]``: onsets,
the sum of their impact velocities (m/s) and of its square, then per *closed* force window (the
``impact_window_s`` after an onset, or up to the next onset): windows closed, the sums of their peak
normal force (N), of their impulse (N s) and of its square. Sums, not lists, so that several events
in one control step add up and any span of steps is summed from its steps."""
STATS_PER_KIND = wp.constant(7)
TOUCHDOWN_COUNT = wp.constant(0)
"""``event_stats`` column of the touchdowns' count (kind 0, stat 0)."""
NUM_EVENT_STATS = len(EVENT_KINDS) * len(EVENT_STATS)


@wp.struct
class FootBuffers:
    """The per-(world, foot) buffers of ``foot_statistics``, ``[nworld, 2]`` (``event_stats``
    ``[nworld, 2, NUM_EVENT_STATS]``). The first six carry the contact state across control steps
    (cleared by a world's reset); the last four accumulate over one control step (``v_max`` and
    ``h_at_v_max`` restart at substep 0; the caller zeroes ``peak_force`` and ``event_stats``)."""

    in_contact: wp.array2d[int]
    airborne_substeps: wp.array2d[int]
    window_left: wp.array2d[int]
    window_kind: wp.array2d[int]
    window_peak: wp.array2d[float]
    window_impulse: wp.array2d[float]
    v_max: wp.array2d[float]
    h_at_v_max: wp.array2d[float]
    peak_force: wp.array2d[float]
    event_stats: wp.array3d[float]


def make_foot_buffers(nworld: int, device: wp.context.Device | str | None = None) -> FootBuffers:
    """Zeroed ``FootBuffers`` of ``nworld`` worlds, the feet in contact (as after a reset)."""
    buffers = FootBuffers()
    zeros = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype, device=device)  # noqa: E731
    buffers.in_contact = wp.ones((nworld, NUM_FEET), dtype=int, device=device)
    buffers.airborne_substeps = zeros(nworld, NUM_FEET, dtype=int)
    buffers.window_left = zeros(nworld, NUM_FEET, dtype=int)
    buffers.window_kind = zeros(nworld, NUM_FEET, dtype=int)
    buffers.window_peak = zeros(nworld, NUM_FEET)
    buffers.window_impulse = zeros(nworld, NUM_FEET)
    buffers.v_max = zeros(nworld, NUM_FEET)
    buffers.h_at_v_max = zeros(nworld, NUM_FEET)
    buffers.peak_force = zeros(nworld, NUM_FEET)
    buffers.event_stats = zeros(nworld, NUM_FEET, NUM_EVENT_STATS)
    return buffers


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
    contacts_out: wp.array[int],
    floor_contacts_io: wp.array[int],
):
    """Sum the normal force (N) of each foot's sole contacts with the floor; count the rest.

    One thread per contact slot. ``foot_force_out[world, foot]``, ``self_contacts_out[world]`` and
    ``contacts_out[world]`` (every contact of the world) must be zero before the launch (they describe
    this substep); ``floor_contacts_io[world]`` accumulates
    the contacts of the floor with robot geoms that are not sole capsules (a knee, a hand, the pelvis:
    a fall) over the substeps of a control step. A self-contact is one between two robot geoms.
    """
    contactid = wp.tid()
    if contactid >= nacon_in[0]:
        return
    worldid = contact_worldid_in[contactid]
    wp.atomic_add(contacts_out, worldid, 1)
    geoms = contact_geom_in[contactid]
    if geoms[0] != floor_geom and geoms[1] != floor_geom:
        wp.atomic_add(self_contacts_out, worldid, 1)
        return
    other = geoms[0]
    if other == floor_geom:
        other = geoms[1]
    foot = geom_foot[other]
    if foot < 0:
        wp.atomic_add(floor_contacts_io, worldid, 1)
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


@wp.func
def close_impact_window(worldid: int, foot: int, feet: FootBuffers):
    """Add the open force window's peak force and impulse to its event kind's sums."""
    base = feet.window_kind[worldid, foot] * STATS_PER_KIND
    impulse = feet.window_impulse[worldid, foot]
    stats = feet.event_stats
    stats[worldid, foot, base + 3] = stats[worldid, foot, base + 3] + 1.0
    stats[worldid, foot, base + 4] = stats[worldid, foot, base + 4] + feet.window_peak[worldid, foot]
    stats[worldid, foot, base + 5] = stats[worldid, foot, base + 5] + impulse
    stats[worldid, foot, base + 6] = stats[worldid, foot, base + 6] + impulse * impulse


@wp.func
def foot_statistics(
    worldid: int,
    foot: int,
    substep: int,
    eq12_speed: float,
    eq12_height: float,
    corner_speed: float,
    force: float,
    contact_threshold: float,
    min_air_substeps: int,
    window_substeps: int,
    timestep: float,
    feet: FootBuffers,
):
    """One substep of one foot: Eq. 12's inputs, the contact state and the impact events.

    Args:
        eq12_speed: the descending speed Eq. 12 prices (m/s, >= 0): the fastest corner's, or the
            foot centre of mass's for the ablation.
        eq12_height: the height Eq. 12 weighs it by (m above the ground plane): the lowest corner's,
            or the centre of mass's.
        corner_speed: the fastest-descending corner's speed ``max(0, max_i -v_i,z)`` (m/s), which is
            the impact velocity of an event whatever Eq. 12 uses (the paper's Table 2 metric).
        force: the foot's total sole normal force against the floor (N).

    Accumulated over the substeps of one control step:
      * ``v_max``: the largest ``eq12_speed`` and ``h_at_v_max`` the ``eq12_height`` at that substep, so
        Eq. 12's weight is taken at the same instant as its velocity;
      * ``event_stats``: a contact onset (force above ``contact_threshold`` after at least one substep at
        or below it) is a touchdown after ``min_air_substeps`` or more, else a re-contact; its impact
        velocity is ``corner_speed`` at the onset substep, whose state is the first to hold the contact
        and whose velocity no contact force has acted on yet (it was integrated from a substep without
        contact force). The onset opens a force window of ``window_substeps`` substeps (the onset's
        included) that sums the impulse ``force * timestep`` (N s) and keeps the peak force; the next
        onset closes an open window early. An episode's end drops an open window;
      * ``peak_force``: the largest foot normal force (N).
    """
    if substep == 0 or eq12_speed > feet.v_max[worldid, foot]:
        feet.v_max[worldid, foot] = eq12_speed
        feet.h_at_v_max[worldid, foot] = eq12_height

    contact = int(0)
    if force > contact_threshold:
        contact = 1
    airborne = feet.airborne_substeps[worldid, foot]
    if contact == 1 and airborne > 0:
        if feet.window_left[worldid, foot] > 0:
            close_impact_window(worldid, foot, feet)
        kind = int(1)
        if airborne >= min_air_substeps:
            kind = 0
        base = kind * STATS_PER_KIND
        stats = feet.event_stats
        stats[worldid, foot, base] = stats[worldid, foot, base] + 1.0
        stats[worldid, foot, base + 1] = stats[worldid, foot, base + 1] + corner_speed
        stats[worldid, foot, base + 2] = stats[worldid, foot, base + 2] + corner_speed * corner_speed
        feet.window_left[worldid, foot] = window_substeps
        feet.window_kind[worldid, foot] = kind
        feet.window_peak[worldid, foot] = 0.0
        feet.window_impulse[worldid, foot] = 0.0
    left = feet.window_left[worldid, foot]
    if left > 0:
        feet.window_peak[worldid, foot] = wp.max(feet.window_peak[worldid, foot], force)
        feet.window_impulse[worldid, foot] = feet.window_impulse[worldid, foot] + force * timestep
        feet.window_left[worldid, foot] = left - 1
        if left == 1:
            close_impact_window(worldid, foot, feet)

    if contact == 1:
        feet.airborne_substeps[worldid, foot] = 0
    elif airborne < 1000000:
        feet.airborne_substeps[worldid, foot] = airborne + 1
    feet.in_contact[worldid, foot] = contact
    feet.peak_force[worldid, foot] = wp.max(feet.peak_force[worldid, foot], force)


@wp.kernel
def foot_substep(
    # Model:
    foot_body: wp.array[int],
    foot_root: wp.array[int],
    corner_local: wp.array2d[wp.vec3],
    use_corners: wp.array[int],
    contact_threshold: float,
    min_air_substeps: int,
    window_substeps: int,
    timestep: float,
    substep: int,
    # Data in:
    xpos_in: wp.array2d[wp.vec3],
    xmat_in: wp.array2d[wp.mat33],
    xipos_in: wp.array2d[wp.vec3],
    cvel_in: wp.array2d[wp.spatial_vector],
    subtree_com_in: wp.array2d[wp.vec3],
    foot_force_in: wp.array2d[float],
    # In/out (see ``foot_statistics``):
    feet: FootBuffers,
    # Out (this substep):
    corner_pos_out: wp.array3d[wp.vec3],
    corner_vel_out: wp.array3d[wp.vec3],
    foot_vel_out: wp.array2d[wp.vec3],
    foot_height_out: wp.array2d[float],
):
    """Corner kinematics (Eq. 2), then ``foot_statistics``; one thread per (world, foot).

    For corner i with body-frame offset ``c_i`` (m): ``p_i = xpos + xmat c_i`` and
    ``v_i = v + w x (p_i - subtree_com_root)`` (world frame, m/s). The corners' descending speed is
    ``s = max(0, max_i -v_i,z)`` and ``h_foot = min_i p_i,z`` the lowest corner's height above the
    ground plane z = 0 (m). Eq. 12 prices ``(s, h_foot)`` where ``use_corners[world]`` (the proposed method),
    else the foot centre of mass's ``(max(0, -v_com,z), z_com)`` (the ablation). ``foot_vel`` is the
    centre of mass's velocity (m/s, world), ``foot_height`` the lowest corner's height.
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

    com = xipos_in[worldid, body]
    foot_vel = point_velocity(cvel, com_root, com)
    foot_vel_out[worldid, foot] = foot_vel
    foot_height_out[worldid, foot] = h_foot

    eq12_speed = corner_speed
    eq12_height = h_foot
    if use_corners[worldid] == 0:
        eq12_speed = wp.max(0.0, -foot_vel[2])
        eq12_height = com[2]
    foot_statistics(
        worldid,
        foot,
        substep,
        eq12_speed,
        eq12_height,
        corner_speed,
        foot_force_in[worldid, foot],
        contact_threshold,
        min_air_substeps,
        window_substeps,
        timestep,
        feet,
    )


@wp.kernel
def foot_statistics_substep(
    contact_threshold: float,
    min_air_substeps: int,
    window_substeps: int,
    timestep: float,
    substep: int,
    corner_speed_in: wp.array2d[float],
    corner_height_in: wp.array2d[float],
    foot_force_in: wp.array2d[float],
    # In/out (see ``foot_statistics``):
    feet: FootBuffers,
):
    """``foot_statistics`` from corner speeds, lowest-corner heights and sole forces measured elsewhere
    (the C MuJoCo runner: ``mj_jac`` at the corner points, ``mj_contactForce``); one thread per
    (world, foot). Eq. 12's inputs are the corners' (the evaluation's convention)."""
    worldid, foot = wp.tid()
    speed = corner_speed_in[worldid, foot]
    foot_statistics(
        worldid,
        foot,
        substep,
        speed,
        corner_height_in[worldid, foot],
        speed,
        foot_force_in[worldid, foot],
        contact_threshold,
        min_air_substeps,
        window_substeps,
        timestep,
        feet,
    )


@wp.kernel
def track_budgets(
    substep: int,
    contacts_in: wp.array[int],
    nefc_in: wp.array[int],
    max_contacts_io: wp.array[int],
    max_rows_io: wp.array[int],
):
    """Per world, the most contacts and constraint rows (``nefc``) of any substep of this control step
    (restarted at ``substep == 0``): what ``SimConfig.nconmax`` and ``njmax`` must hold."""
    worldid = wp.tid()
    if substep == 0:
        max_contacts_io[worldid] = contacts_in[worldid]
        max_rows_io[worldid] = nefc_in[worldid]
    else:
        max_contacts_io[worldid] = wp.max(max_contacts_io[worldid], contacts_in[worldid])
        max_rows_io[worldid] = wp.max(max_rows_io[worldid], nefc_in[worldid])
