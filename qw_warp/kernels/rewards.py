"""Table 1 of the paper, one reward term per entry, plus termination; one thread per world.

A step's reward is ``r = sum_i scale_i * dt * term_i`` (legged_gym convention, see
``configs.env.RewardScales``). ``REWARD_TERMS`` fixes the column order of ``reward_terms``.

Choices where the paper is silent or ambiguous (each also in ``configs.env``):
  * Velocities are in the base frame; the base height is the pelvis height above the plane z = 0.
  * Tracking kernels: ``exp(-(cmd - x)^2 / sigma)`` with one sigma per command
    (``RewardScales.tracking_sigma`` for vx, the paper's 0.25, and sharper ones for vy, the yaw rate
    and the base height, where Table 1's kernel is too flat to track the command; see there).
  * Joint torques: ``sum_j tau_j^2`` over the 12 policy joints at the last substep of the step.
  * Self-collisions: the number of robot-robot contacts at the last substep.
  * Foot slip: ``sum_feet |v_foot,xy| * contact`` with the foot centre-of-mass velocity.
  * Foot air time: Table 1 writes ``sum_i (t_air - 0.5)^2`` with a *positive* scale, which would
    reward long and short swings alike. We follow the code of HOMIE (the paper's baseline, built on
    legged_gym): at each touchdown the foot's air time ``t_air - 0.5`` is paid once (negative for
    swings shorter than 0.5 s), and only while a velocity command (|c_xy| > 0.1 m/s) is given.
  * Action rate and hip deviation are not in Table 1 (the paper calls it "the main reward settings");
    they come from unitree_rl_gym's G1 config, the legged_gym lineage of HOMIE: ``|a_t - a_(t-1)|^2``
    over the 12 clipped actions, and ``sum (q_j - q_stand,j)^2`` over the hip roll and yaw joints,
    which keeps the legs from splaying and twisting while a gait is still being found.
  * Noise penalty: Eq. 12, see ``noise_penalty.py``.
  * Termination: 1 when the episode ends by a fall (not by timeout): the pelvis below
    ``min_base_height``, tilted past ``max_tilt``, or any robot geom other than a sole capsule touching
    the floor in any substep of the step (a knee, a hand: nothing walking needs to simulate on).
  * Gait contact and feet phase: zero unless the gait clock is on (``configs.env.GaitConfig``).
  * A world whose state is not finite (the simulator blew up) ends its episode with all terms 0 and
    is flagged in ``info`` as a recovered NaN reset. So does a world whose step overflowed MuJoCo
    Warp's contact or constraint buffers (``serious_overflow`` bits): its physics dropped contacts, so
    its state is not to be trusted; ``info`` records it as an overflow reset (never silent: training
    logs their count, evaluation refuses any).
"""

from __future__ import annotations

import warp as wp

from qw_warp.kernels.base_state import (
    base_angular_velocity,
    base_linear_velocity,
    base_rotation,
    projected_gravity,
)
from qw_warp.kernels.foot_contact import TOUCHDOWN_COUNT
from qw_warp.kernels.gait import in_descent, leg_phase, swing_target_height
from qw_warp.kernels.noise_penalty import noise_cost

REWARD_TERMS: tuple[str, ...] = (
    "track_lin_vel_x",
    "track_lin_vel_y",
    "track_ang_vel_z",
    "base_height",
    "torques",
    "lin_vel_z",
    "orientation",
    "ang_vel_xy",
    "self_collisions",
    "foot_slip",
    "feet_air_time",
    "action_rate",
    "hip_deviation",
    "noise_penalty",
    "termination",
    "gait_contact",
    "feet_phase",
)
NUM_TERMS = len(REWARD_TERMS)


@wp.func
def tracking(command: float, actual: float, sigma: float) -> float:
    """exp(-(command - actual)^2 / sigma); sigma = 0.25 gives Table 1's e^{-4 (...)^2}."""
    e = command - actual
    return wp.exp(-e * e / sigma)


@wp.func
def world_is_finite(qpos: wp.array2d[float], qvel: wp.array2d[float], worldid: int, max_abs: float) -> bool:
    for i in range(qpos.shape[1]):
        x = qpos[worldid, i]
        if not wp.isfinite(x) or wp.abs(x) > max_abs:
            return False
    for i in range(qvel.shape[1]):
        x = qvel[worldid, i]
        if not wp.isfinite(x) or wp.abs(x) > max_abs:
            return False
    return True


@wp.kernel
def compute_rewards(
    # Model / config:
    leg_actuator: wp.array[int],
    deviation_qpos_adr: wp.array[int],
    deviation_stand: wp.array[float],
    scale_dt: wp.array2d[float],
    tracking_sigma: wp.vec4,
    air_time_target: float,
    h_max: float,
    control_dt: float,
    min_base_height: float,
    cos_max_tilt: float,
    max_episode_steps: int,
    gait_clock: int,
    gait_period: float,
    stance_fraction: float,
    swing_height: float,
    phase_height_sigma: float,
    free_descent: int,
    gait_k_relief: float,
    serious_overflow: int,
    # Data in:
    qpos_in: wp.array2d[float],
    qvel_in: wp.array2d[float],
    actuator_force_in: wp.array2d[float],
    overflow_in: wp.array[int],
    # Env state in:
    command_in: wp.array2d[float],
    action_in: wp.array2d[float],
    previous_action_in: wp.array2d[float],
    in_contact_in: wp.array2d[int],
    event_stats_in: wp.array3d[float],
    v_max_in: wp.array2d[float],
    h_at_v_max_in: wp.array2d[float],
    foot_vel_in: wp.array2d[wp.vec3],
    foot_height_in: wp.array2d[float],
    self_contacts_in: wp.array[int],
    floor_contacts_in: wp.array[int],
    # Env state in/out:
    air_time_io: wp.array2d[float],
    episode_step_io: wp.array[int],
    episode_return_io: wp.array[float],
    # Out:
    terms_out: wp.array2d[float],
    reward_out: wp.array[float],
    done_out: wp.array[float],
    timeout_out: wp.array[float],
    fell_out: wp.array[float],
    nan_out: wp.array[float],
    episode_return_out: wp.array[float],
    episode_length_out: wp.array[float],
):
    """Reward terms, termination and episode bookkeeping of one control step, per world.

    ``tracking_sigma`` holds the kernels' sigmas of vx, vy, yaw rate and base height; ``scale_dt[w, t]``
    is term ``t``'s scale times the control step in world ``w`` (the same in every world but for Eq. 12,
    whose scale may differ between the runs of a batch). A touchdown (not a re-contact) ends a swing for
    the air-time term."""
    worldid = wp.tid()
    step = episode_step_io[worldid] + 1
    episode_step_io[worldid] = step

    finite = world_is_finite(qpos_in, qvel_in, worldid, 1.0e4)
    overflowed = float(0.0)
    if (overflow_in[worldid] & serious_overflow) != 0:
        overflowed = 1.0
    for t in range(NUM_TERMS):
        terms_out[worldid, t] = 0.0

    fell = float(0.0)
    nan = float(0.0)
    if finite and overflowed == 0.0:
        rot = base_rotation(qpos_in, worldid)
        gravity = projected_gravity(rot)
        lin_vel = base_linear_velocity(qvel_in, rot, worldid)
        ang_vel = base_angular_velocity(qvel_in, worldid)
        height = qpos_in[worldid, 2]
        k = command_in[worldid, 4]

        torque_sq = float(0.0)
        for j in range(leg_actuator.shape[0]):
            tau = actuator_force_in[worldid, leg_actuator[j]]
            torque_sq += tau * tau

        action_rate = float(0.0)
        for j in range(action_in.shape[1]):
            delta = action_in[worldid, j] - previous_action_in[worldid, j]
            action_rate += delta * delta
        deviation = float(0.0)
        for j in range(deviation_qpos_adr.shape[0]):
            offset = qpos_in[worldid, deviation_qpos_adr[j]] - deviation_stand[j]
            deviation += offset * offset

        moving = (
            wp.sqrt(
                command_in[worldid, 0] * command_in[worldid, 0]
                + command_in[worldid, 1] * command_in[worldid, 1]
            )
            > 0.1
        )
        slip = float(0.0)
        air = float(0.0)
        noise = float(0.0)
        gait_contact = float(0.0)
        phase_error = float(0.0)
        for foot in range(2):
            if gait_clock != 0:
                phase = leg_phase(step, control_dt, gait_period, foot)
                if (in_contact_in[worldid, foot] == 1) == (phase < stance_fraction):
                    gait_contact += 1.0
                if free_descent == 0 or not in_descent(phase, stance_fraction):
                    target = swing_target_height(phase, stance_fraction, swing_height)
                    error = foot_height_in[worldid, foot] - target
                    phase_error += error * error
            v = foot_vel_in[worldid, foot]
            if in_contact_in[worldid, foot] == 1:
                slip += wp.sqrt(v[0] * v[0] + v[1] * v[1])
            t_air = air_time_io[worldid, foot] + control_dt
            if event_stats_in[worldid, foot, TOUCHDOWN_COUNT] > 0.0:
                if moving:
                    air += t_air - air_time_target
                t_air = 0.0
            if in_contact_in[worldid, foot] == 1:
                t_air = 0.0
            air_time_io[worldid, foot] = t_air
            noise += noise_cost(v_max_in[worldid, foot], h_at_v_max_in[worldid, foot], k, h_max)

        if height < min_base_height or -gravity[2] < cos_max_tilt or floor_contacts_in[worldid] > 0:
            fell = 1.0

        terms_out[worldid, 0] = tracking(command_in[worldid, 0], lin_vel[0], tracking_sigma[0])
        terms_out[worldid, 1] = tracking(command_in[worldid, 1], lin_vel[1], tracking_sigma[1])
        terms_out[worldid, 2] = tracking(command_in[worldid, 2], ang_vel[2], tracking_sigma[2])
        terms_out[worldid, 3] = tracking(command_in[worldid, 3], height, tracking_sigma[3])
        terms_out[worldid, 4] = torque_sq
        terms_out[worldid, 5] = lin_vel[2] * lin_vel[2]
        terms_out[worldid, 6] = gravity[0] * gravity[0] + gravity[1] * gravity[1]
        terms_out[worldid, 7] = ang_vel[0] * ang_vel[0] + ang_vel[1] * ang_vel[1]
        terms_out[worldid, 8] = float(self_contacts_in[worldid])
        terms_out[worldid, 9] = slip
        terms_out[worldid, 10] = air
        terms_out[worldid, 11] = action_rate
        terms_out[worldid, 12] = deviation
        terms_out[worldid, 13] = noise
        terms_out[worldid, 14] = fell
        relief = 1.0 - gait_k_relief * k
        terms_out[worldid, 15] = gait_contact * relief
        if gait_clock != 0:
            terms_out[worldid, 16] = wp.exp(-phase_error / phase_height_sigma) * relief
    elif not finite:
        nan = 1.0

    total = float(0.0)
    for t in range(NUM_TERMS):
        scaled = terms_out[worldid, t] * scale_dt[worldid, t]
        terms_out[worldid, t] = scaled
        total += scaled
    reward_out[worldid] = total

    timeout = float(0.0)
    if step >= max_episode_steps and fell == 0.0 and nan == 0.0 and overflowed == 0.0:
        timeout = 1.0
    done = wp.max(wp.max(fell, nan), wp.max(overflowed, timeout))
    ret = episode_return_io[worldid] + total
    episode_return_io[worldid] = ret
    done_out[worldid] = done
    timeout_out[worldid] = timeout
    fell_out[worldid] = fell
    nan_out[worldid] = nan
    episode_return_out[worldid] = ret * done
    episode_length_out[worldid] = float(step) * done
