"""Episodes: the reset of the worlds whose episode ended, and what happens within a running one
(command redraws and pushes), steps 4 of the control step (``kernels.episode``).

A reset puts a world back in the standing pose with joint noise (``randomization.init_joint_noise``,
rad), draws its command and K (``qw_warp.sim.commands``) and its randomised friction and added mass
(``qw_warp.sim.events``), and clears its episode buffers. Each draw comes from the world's own random
stream (``kernels.episode.world_rng``), so a world's episode is the same in any batch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import warp as wp

from qw_warp.kernels.episode import advance_episode, reset_worlds

if TYPE_CHECKING:
    from qw_warp.sim.env import QuietWalkEnv


def reset_masked(env: QuietWalkEnv, mask: wp.array) -> None:
    """Reset the worlds where ``mask`` ``[B]`` is nonzero; the others are left as they are."""
    cfg, d, m = env.config, env.d, env.m
    rnd = cfg.randomization
    commands, events = env.command_manager, env.event_manager
    wp.launch(
        reset_worlds,
        dim=env.num_envs,
        inputs=[
            env.world_seed,
            env.world_index,
            env.qpos_stand,
            env.ctrl_stand,
            env.leg_qpos_adr,
            rnd.init_joint_noise,
            commands.command_ranges,
            commands.standing_probability,
            commands.k_range,
            int(rnd.friction),
            wp.vec2(*rnd.friction_range),
            env.geom_foot,
            int(rnd.added_mass),
            wp.vec2(*rnd.added_mass_range),
            env.layout.base_body,
            events.base_mass0,
            events.base_subtreemass0,
            events.world_subtreemass0,
            events.push_interval_steps,
            env.rng_counter,
            mask,
        ],
        outputs=[
            d.qpos,
            d.qvel,
            d.qacc_warmstart,
            d.ctrl,
            d.xfrc_applied,
            m.geom_friction,
            m.body_mass,
            m.body_subtreemass,
            commands.command,
            env.action,
            env.episode_step,
            env.episode_return,
            env.air_time,
            env.in_contact,
            env.airborne_substeps,
            env.window_left,
            events.push_timer,
            events.push_left,
            env.fresh,
            events.friction,
            events.added_mass,
        ],
    )


def advance_episodes(env: QuietWalkEnv, done: wp.array) -> None:
    """One control step on in every running episode (``done`` ``[B]`` zero): its step count, the
    command redrawn every ``commands.resample_interval_s``, and the pushes of ``randomization``."""
    rnd = env.config.randomization
    commands, events = env.command_manager, env.event_manager
    wp.launch(
        advance_episode,
        dim=env.num_envs,
        inputs=[
            env.world_seed,
            env.world_index,
            commands.command_ranges,
            commands.standing_probability,
            commands.resample_steps,
            int(rnd.push),
            rnd.push_force,
            events.push_duration_steps,
            rnd.push_velocity,
            events.push_interval_steps,
            env.layout.base_body,
            env.rng_counter,
            done,
            env.episode_step,
        ],
        outputs=[
            commands.command,
            events.push_timer,
            events.push_left,
            events.push_vector,
            env.d.qvel,
            env.d.xfrc_applied,
        ],
    )
