"""Per-control-step extremes of the policy joints' torques and velocities, at physics-substep rate.

The evaluation's Tables 4 and 5 (peak ankle-pitch velocity and torque, peak torque per leg joint)
need peaks that a 50 Hz sample would miss, so they are tracked over the substeps here, together with
the legs' mechanical work (what quietness costs in energy per metre).
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def joint_extremes(
    leg_actuator: wp.array[int],
    leg_dof_adr: wp.array[int],
    substep: int,
    timestep: float,
    actuator_force_in: wp.array2d[float],
    qvel_in: wp.array2d[float],
    torque_max_io: wp.array2d[float],
    torque_min_io: wp.array2d[float],
    velocity_max_io: wp.array2d[float],
    velocity_min_io: wp.array2d[float],
    leg_work_io: wp.array[float],
):
    """Running max/min over substeps of tau_j (N m) and qdot_j (rad/s), and the work ``sum_j |tau_j
    qdot_j| timestep`` (J, zeroed by the caller at substep 0); one thread per (world, joint).

    ``actuator_force`` is the PD torque applied in the substep just taken; ``qvel`` the velocity it
    produced. At ``substep == 0`` the extremes restart.
    """
    worldid, j = wp.tid()
    tau = actuator_force_in[worldid, leg_actuator[j]]
    qd = qvel_in[worldid, leg_dof_adr[j]]
    wp.atomic_add(leg_work_io, worldid, wp.abs(tau * qd) * timestep)
    if substep == 0:
        torque_max_io[worldid, j] = tau
        torque_min_io[worldid, j] = tau
        velocity_max_io[worldid, j] = qd
        velocity_min_io[worldid, j] = qd
    else:
        torque_max_io[worldid, j] = wp.max(torque_max_io[worldid, j], tau)
        torque_min_io[worldid, j] = wp.min(torque_min_io[worldid, j], tau)
        velocity_max_io[worldid, j] = wp.max(velocity_max_io[worldid, j], qd)
        velocity_min_io[worldid, j] = wp.min(velocity_min_io[worldid, j], qd)
