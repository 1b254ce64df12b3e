"""Episode events on the simulator's buffers: masked per-world reset, commands, pushes, randomisation.

Everything runs inside the control step, one thread per world, with no host round trip: a world
whose ``done`` flag is set is reset in place while the others carry on.

Random numbers: each kernel seeds Warp's PCG generator with ``(world_seed[w], purpose)`` mixed with
the step counter ``rng_counter[0]`` and the world's index within its run ``world_index[w]``, so a run
is reproducible from its seed, and world ``i`` of a run draws the same numbers whether it is simulated
alone, beside other runs in one batch (``world_seed`` holds each world's run seed), or in a shard of
another process (``world_index`` then starts at the shard's first world).

Per-world parameters: what may differ between the runs of one batch (``configs.variants``) is an
array over the worlds, read at ``[worldid]``: the seed, the K range (``k_range``) and, in
``qw_warp.kernels.rewards`` and ``foot_contact``, Eq. 12's scale and its input.
"""

from __future__ import annotations

import warp as wp

# Purposes that keep the random streams of different kernels apart.
RNG_RESET = 1
RNG_COMMAND = 2
RNG_PUSH = 3
RNG_OBS_NOISE = 4


@wp.func
def world_rng(seed: int, purpose: int, counter: int, world: int) -> wp.uint32:
    """PCG state of world ``world`` (its index within its run) of the run seeded ``seed``, for one
    ``purpose`` at control step ``counter``."""
    return wp.rand_init(seed * 1000003 + purpose * 7919 + counter, world)


@wp.func
def uniform(state: wp.uint32, lo: float, hi: float) -> float:
    return wp.randf(state, lo, hi)


@wp.func
def sample_motion_command(
    state: wp.uint32,
    worldid: int,
    ranges: wp.array2d[float],
    standing_probability: float,
    command_out: wp.array2d[float],
):
    """vx, vy, yaw rate, base height ~ U(ranges); the velocity part is 0 with some probability."""
    for c in range(4):
        command_out[worldid, c] = wp.randf(state, ranges[c, 0], ranges[c, 1])
    if wp.randf(state) < standing_probability:
        for c in range(3):
            command_out[worldid, c] = 0.0


@wp.kernel
def reset_worlds(
    # Config:
    world_seed: wp.array[int],
    world_index: wp.array[int],
    qpos_stand: wp.array[float],
    ctrl_stand: wp.array[float],
    leg_qpos_adr: wp.array[int],
    joint_noise: float,
    command_ranges: wp.array2d[float],
    standing_probability: float,
    k_range: wp.array[wp.vec2],
    randomize_friction: int,
    friction_range: wp.vec2,
    geom_foot: wp.array[int],
    randomize_mass: int,
    added_mass_range: wp.vec2,
    base_body: int,
    base_mass0: float,
    base_subtreemass0: float,
    world_subtreemass0: float,
    push_interval_steps: int,
    rng_counter: wp.array[int],
    reset_mask: wp.array[float],
    # Data out:
    qpos_out: wp.array2d[float],
    qvel_out: wp.array2d[float],
    qacc_warmstart_out: wp.array2d[float],
    ctrl_out: wp.array2d[float],
    xfrc_applied_out: wp.array2d[wp.spatial_vector],
    geom_friction_out: wp.array2d[wp.vec3],
    body_mass_out: wp.array2d[float],
    body_subtreemass_out: wp.array2d[float],
    # Env state out:
    command_out: wp.array2d[float],
    action_out: wp.array2d[float],
    episode_step_out: wp.array[int],
    episode_return_out: wp.array[float],
    air_time_out: wp.array2d[float],
    in_contact_out: wp.array2d[int],
    airborne_substeps_out: wp.array2d[int],
    window_left_out: wp.array2d[int],
    push_timer_out: wp.array[int],
    push_left_out: wp.array[int],
    fresh_out: wp.array[int],
    friction_out: wp.array[float],
    added_mass_out: wp.array[float],
):
    """Reset the worlds with ``reset_mask > 0``: standing pose with joint noise, zero velocity, no
    applied force, new commands including K ~ U(k_range) (Section 2.4: K only at reset), new sole
    friction and added pelvis mass (when enabled), cleared episode counters, impact windows and
    history (``fresh = 1``)."""
    worldid = wp.tid()
    if reset_mask[worldid] <= 0.0:
        return
    state = world_rng(world_seed[worldid], RNG_RESET, rng_counter[0], world_index[worldid])

    for i in range(qpos_out.shape[1]):
        qpos_out[worldid, i] = qpos_stand[i]
    for j in range(leg_qpos_adr.shape[0]):
        qpos_out[worldid, leg_qpos_adr[j]] = qpos_stand[leg_qpos_adr[j]] + wp.randf(
            state, -joint_noise, joint_noise
        )
    for i in range(qvel_out.shape[1]):
        qvel_out[worldid, i] = 0.0
        qacc_warmstart_out[worldid, i] = 0.0
    for i in range(ctrl_out.shape[1]):
        ctrl_out[worldid, i] = ctrl_stand[i]
    for b in range(xfrc_applied_out.shape[1]):
        xfrc_applied_out[worldid, b] = wp.spatial_vector()
    for j in range(action_out.shape[1]):
        action_out[worldid, j] = 0.0

    sample_motion_command(state, worldid, command_ranges, standing_probability, command_out)
    k_low_high = k_range[worldid]
    command_out[worldid, 4] = wp.randf(state, k_low_high[0], k_low_high[1])

    friction = float(0.0)
    if randomize_friction != 0:
        friction = wp.randf(state, friction_range[0], friction_range[1])
        for g in range(geom_foot.shape[0]):
            if geom_foot[g] >= 0:
                f = geom_friction_out[worldid, g]
                geom_friction_out[worldid, g] = wp.vec3(friction, f[1], f[2])
    friction_out[worldid] = friction

    added = float(0.0)
    if randomize_mass != 0:
        added = wp.randf(state, added_mass_range[0], added_mass_range[1])
        body_mass_out[worldid, base_body] = base_mass0 + added
        body_subtreemass_out[worldid, base_body] = base_subtreemass0 + added
        body_subtreemass_out[worldid, 0] = world_subtreemass0 + added
    added_mass_out[worldid] = added

    episode_step_out[worldid] = 0
    episode_return_out[worldid] = 0.0
    for foot in range(2):
        air_time_out[worldid, foot] = 0.0
        in_contact_out[worldid, foot] = 1
        airborne_substeps_out[worldid, foot] = 0
        window_left_out[worldid, foot] = 0
    push_timer_out[worldid] = push_interval_steps / 2 + int(wp.randf(state) * float(push_interval_steps))
    push_left_out[worldid] = 0
    fresh_out[worldid] = 1


@wp.kernel
def advance_episode(
    world_seed: wp.array[int],
    world_index: wp.array[int],
    command_ranges: wp.array2d[float],
    standing_probability: float,
    resample_steps: int,
    push: int,
    push_force: float,
    push_duration_steps: wp.vec2i,
    push_velocity: float,
    push_interval_steps: int,
    base_body: int,
    rng_counter: wp.array[int],
    done_in: wp.array[float],
    episode_step_in: wp.array[int],
    # In/out:
    command_io: wp.array2d[float],
    push_timer_io: wp.array[int],
    push_left_io: wp.array[int],
    push_vector_io: wp.array[wp.vec3],
    qvel_io: wp.array2d[float],
    xfrc_applied_io: wp.array2d[wp.spatial_vector],
):
    """For worlds that carry on: resample vx, vy, yaw rate and height every ``resample_steps``
    (K stays), and push the pelvis at random intervals.

    A push starts when the world's timer runs out (a new interval ~ U[0.5, 1.5] x ``push_interval_steps``
    follows): a horizontal force in the world frame, magnitude ~ U[0, push_force] (N), direction
    uniform, held for U[push_duration_steps] control steps through ``xfrc_applied`` at the pelvis, plus
    an instant velocity change ~ U[-push_velocity, push_velocity] per horizontal axis (m/s). With
    ``push == 0`` the kernel leaves ``xfrc_applied`` alone (an evaluation may push on its own).
    """
    worldid = wp.tid()
    if done_in[worldid] > 0.0:
        return
    step = episode_step_in[worldid]
    if step % resample_steps == 0:
        state = world_rng(world_seed[worldid], RNG_COMMAND, rng_counter[0], world_index[worldid])
        sample_motion_command(state, worldid, command_ranges, standing_probability, command_io)
    if push == 0:
        return
    timer = push_timer_io[worldid] - 1
    left = push_left_io[worldid]
    if timer <= 0:
        state = world_rng(world_seed[worldid], RNG_PUSH, rng_counter[0], world_index[worldid])
        magnitude = wp.randf(state, 0.0, push_force)
        angle = wp.randf(state, 0.0, 2.0 * wp.pi)
        push_vector_io[worldid] = wp.vec3(magnitude * wp.cos(angle), magnitude * wp.sin(angle), 0.0)
        left = int(wp.round(wp.randf(state, float(push_duration_steps[0]), float(push_duration_steps[1]))))
        qvel_io[worldid, 0] = qvel_io[worldid, 0] + wp.randf(state, -push_velocity, push_velocity)
        qvel_io[worldid, 1] = qvel_io[worldid, 1] + wp.randf(state, -push_velocity, push_velocity)
        timer = push_interval_steps / 2 + int(wp.randf(state) * float(push_interval_steps))
    push_timer_io[worldid] = timer
    force = wp.vec3(0.0)
    if left > 0:
        force = push_vector_io[worldid]
        left = left - 1
    push_left_io[worldid] = left
    xfrc_applied_io[worldid, base_body] = wp.spatial_vector(force, wp.vec3(0.0))


@wp.kernel
def increment_counter(counter: wp.array[int]):
    counter[0] = counter[0] + 1


@wp.kernel
def apply_actions(
    leg_actuator: wp.array[int],
    leg_stand: wp.array[float],
    action_scale: float,
    action_clip: float,
    actions_in: wp.array2d[float],
    action_io: wp.array2d[float],
    previous_action_out: wp.array2d[float],
    ctrl_out: wp.array2d[float],
):
    """PD targets of the policy joints, Eq. 5: q_des = q_stand + clip(a) * a_scale (rad).

    One thread per (world, policy joint). MuJoCo's position actuators then apply
    tau = kp (q_des - q) - kd qdot, limited to the effort limit, at every 200 Hz physics step.
    The clipped action replaces ``action_io``, whose old value moves to ``previous_action_out``
    (for the action-rate reward).
    """
    worldid, j = wp.tid()
    a = wp.clamp(actions_in[worldid, j], -action_clip, action_clip)
    if not wp.isfinite(a):
        a = 0.0
    previous_action_out[worldid, j] = action_io[worldid, j]
    action_io[worldid, j] = a
    ctrl_out[worldid, leg_actuator[j]] = leg_stand[j] + a * action_scale


K_BINS = 4
"""Bins of K over [0, 1] (width 0.25, K = 1 in the last) for the per-K training statistics."""
K_BIN_STATS: tuple[str, ...] = ("k_bin", "tracking_vx_k_bin", "ended_k_bin", "fell_k_bin")
"""Per K bin ``b``: ``k_bin_b`` is 1 for a world whose K lies in bin ``b``; ``tracking_vx_k_bin_b``,
``ended_k_bin_b`` and ``fell_k_bin_b`` are the world's vx-tracking score, whether its episode ended, and
whether it fell, each times that indicator (means over worlds and steps give each bin's tracking and fall
rate: ``qw_warp.training.train.summarize``)."""
INFO_SCALARS: tuple[str, ...] = (
    "v_max_left",
    "v_max_right",
    "h_at_v_max_left",
    "h_at_v_max_right",
    "foot_height_left",
    "foot_height_right",
    "peak_force_left",
    "peak_force_right",
    "k",
    "episode_return",
    "episode_length",
    "fell",
    "nan_reset",
    "overflow",
    "tracking_vx",
    "upper_k",
    "tracking_vx_upper_k",
    "leg_work",
    "overflow_reset",
    "contacts",
    "constraint_rows",
    *(f"{stat}_{b}" for stat in K_BIN_STATS for b in range(K_BINS)),
)
"""Leading columns of the step's ``info``; the impact-event sums (``foot_contact.EVENT_STATS`` per foot
and kind) and 4 x 12 joint extremes follow (see ``qw_warp.sim.env.info_fields``).

``tracking_vx`` is the vx-tracking score exp(-(vx_cmd - vx)^2 / sigma) in [0, 1]; ``upper_k`` is 1 for
a world whose K lies in the upper half of the K range now sampled, and ``tracking_vx_upper_k`` their
product, so that ``mean(tracking_vx_upper_k) / mean(upper_k)`` is those worlds' tracking score (the
gate of the K curriculum, ``configs.env.NoisePenaltyConfig``). ``leg_work`` is the mechanical work of
the 12 leg motors over the step, ``sum_substeps sum_j |tau_j qdot_j| dt`` (J). ``overflow`` holds the
MuJoCo Warp overflow bits that drop contacts or constraints, and ``overflow_reset`` is 1 where they
ended the world's episode (see ``qw_warp.kernels.rewards``). ``contacts`` and ``constraint_rows`` are
the most contacts and constraint rows the world held in any substep of the step (the budgets'
measured need). The per-K-bin columns (``K_BIN_STATS``) close the list."""
EVENTS_START = wp.constant(len(INFO_SCALARS))
K_BINS_START = wp.constant(INFO_SCALARS.index("k_bin_0"))
NUM_K_BINS = wp.constant(K_BINS)


@wp.kernel
def pack_info(
    serious_overflow: int,
    v_max_in: wp.array2d[float],
    h_at_v_max_in: wp.array2d[float],
    foot_height_in: wp.array2d[float],
    peak_force_in: wp.array2d[float],
    command_in: wp.array2d[float],
    episode_return_in: wp.array[float],
    episode_length_in: wp.array[float],
    fell_in: wp.array[float],
    nan_in: wp.array[float],
    overflow_in: wp.array[int],
    reward_terms_in: wp.array2d[float],
    reward_scale_dt: wp.array2d[float],
    k_range: wp.array[wp.vec2],
    leg_work_in: wp.array[float],
    max_contacts_in: wp.array[int],
    max_rows_in: wp.array[int],
    event_stats_in: wp.array3d[float],
    torque_max_in: wp.array2d[float],
    torque_min_in: wp.array2d[float],
    velocity_max_in: wp.array2d[float],
    velocity_min_in: wp.array2d[float],
    info_out: wp.array2d[float],
):
    """Write the step's statistics (``INFO_SCALARS``, event sums, joint extremes) into ``info``, per world.

    Runs before the masked reset, so episode statistics and K belong to the episode that just ran.
    """
    worldid = wp.tid()
    for foot in range(2):
        info_out[worldid, 0 + foot] = v_max_in[worldid, foot]
        info_out[worldid, 2 + foot] = h_at_v_max_in[worldid, foot]
        info_out[worldid, 4 + foot] = foot_height_in[worldid, foot]
        info_out[worldid, 6 + foot] = peak_force_in[worldid, foot]
    info_out[worldid, 8] = command_in[worldid, 4]
    info_out[worldid, 9] = episode_return_in[worldid]
    info_out[worldid, 10] = episode_length_in[worldid]
    info_out[worldid, 11] = fell_in[worldid]
    info_out[worldid, 12] = nan_in[worldid]
    info_out[worldid, 13] = float(overflow_in[worldid] & serious_overflow)
    tracking_vx = float(0.0)
    if reward_scale_dt[worldid, 0] != 0.0:
        tracking_vx = reward_terms_in[worldid, 0] / reward_scale_dt[worldid, 0]
    k_low_high = k_range[worldid]
    upper = float(0.0)
    if command_in[worldid, 4] >= 0.5 * (k_low_high[0] + k_low_high[1]):
        upper = 1.0
    info_out[worldid, 14] = tracking_vx
    info_out[worldid, 15] = upper
    info_out[worldid, 16] = tracking_vx * upper
    info_out[worldid, 17] = leg_work_in[worldid]
    if (overflow_in[worldid] & serious_overflow) != 0:
        info_out[worldid, 18] = 1.0
    else:
        info_out[worldid, 18] = 0.0
    info_out[worldid, 19] = float(max_contacts_in[worldid])
    info_out[worldid, 20] = float(max_rows_in[worldid])
    k_bin = wp.clamp(int(command_in[worldid, 4] * float(NUM_K_BINS)), 0, NUM_K_BINS - 1)
    ended = float(0.0)
    if episode_length_in[worldid] > 0.0:
        ended = 1.0
    for b in range(NUM_K_BINS):
        inside = float(0.0)
        if b == k_bin:
            inside = 1.0
        info_out[worldid, K_BINS_START + b] = inside
        info_out[worldid, K_BINS_START + NUM_K_BINS + b] = tracking_vx * inside
        info_out[worldid, K_BINS_START + 2 * NUM_K_BINS + b] = ended * inside
        info_out[worldid, K_BINS_START + 3 * NUM_K_BINS + b] = fell_in[worldid] * inside
    i = EVENTS_START
    for foot in range(2):
        for e in range(event_stats_in.shape[2]):
            info_out[worldid, i] = event_stats_in[worldid, foot, e]
            i += 1
    n = torque_max_in.shape[1]
    for j in range(n):
        info_out[worldid, i + j] = torque_max_in[worldid, j]
        info_out[worldid, i + n + j] = torque_min_in[worldid, j]
        info_out[worldid, i + 2 * n + j] = velocity_max_in[worldid, j]
        info_out[worldid, i + 3 * n + j] = velocity_min_in[worldid, j]
