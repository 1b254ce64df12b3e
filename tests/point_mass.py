"""A cheap pure-JAX velocity-tracking task with the learner's env interface, for the PPO learning test.

``B`` planar point masses with damping: ``v' = v + dt * (a - damping * v)``, the action ``a [B, 2]`` a
force (unclipped, as the learner sends it). Each episode samples a commanded velocity
``c ~ U[-COMMAND_RANGE, COMMAND_RANGE]^2``; reward ``exp(-|v - c|^2)`` per step, minus a small action
penalty. Episodes end by timeout after ``EPISODE_LEN`` steps (start times staggered)
or by a "fall" when ``|v| > FALL_SPEED``.

Observation ``[v + noise, c]`` (``n_obs = 4``), history of the last ``HISTORY_LEN`` observations,
privileged ``[v, c, t / EPISODE_LEN]`` (``n_priv = 5``), ``base_velocity = [v_x, v_y, 0]``.

Every world draws from its own key (``fold_in(rng, w)`` at reset), so the state is per world through
and through and a world's trajectory does not depend on how many worlds are stepped beside it or on
which device: the state can be split over devices (``tests/test_distributed.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from configs.ppo import PPOConfig
from qw_warp.agents.ppo import TrainState, init_train_state, stack_runs
from qw_warp.sim.transition import EnvStep

N_OBS = 4
N_PRIV = 5
N_ACTIONS = 2
HISTORY_LEN = 3
EPISODE_LEN = 64
DT = 0.1
DAMPING = 1.0
FALL_SPEED = 3.0
COMMAND_RANGE = 1.5
OBS_NOISE = 0.05
ACTION_PENALTY = 0.01
INFO_FIELDS = ("speed_error", "action_norm")
"""Columns of ``EnvStep.info``."""


class PointMassState(NamedTuple):
    velocity: jax.Array
    """``[B, 2]``"""
    command: jax.Array
    """``[B, 2]``"""
    time: jax.Array
    """``[B]`` int32 steps since the episode began."""
    history: jax.Array
    """``[B, HISTORY_LEN, N_OBS]``"""
    rng: jax.Array
    """``[B, 2]`` one key per world."""


def _split(keys: jax.Array, num: int) -> jax.Array:
    """``[num, B, 2]``: ``num`` new keys of every world."""
    return jax.vmap(lambda key: jax.random.split(key, num), out_axes=1)(keys)


def _uniform(keys: jax.Array, size: int, low: float, high: float) -> jax.Array:
    return jax.vmap(lambda key: jax.random.uniform(key, (size,), minval=low, maxval=high))(keys)


def _observe(keys: jax.Array, velocity: jax.Array, command: jax.Array) -> jax.Array:
    noise = OBS_NOISE * jax.vmap(lambda key: jax.random.normal(key, (2,)))(keys)
    return jnp.concatenate([velocity + noise, command], axis=-1)


def _privileged(velocity: jax.Array, command: jax.Array, time: jax.Array) -> jax.Array:
    return jnp.concatenate([velocity, command, (time / EPISODE_LEN)[:, None]], axis=-1)


def _base_velocity(velocity: jax.Array) -> jax.Array:
    return jnp.concatenate([velocity, jnp.zeros_like(velocity[:, :1])], axis=-1)


def reset(rng: jax.Array, num_envs: int) -> tuple[PointMassState, EnvStep]:
    """All worlds at rest with fresh commands and staggered episode clocks."""
    keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(rng, jnp.arange(num_envs))
    rng, command_rng, time_rng, obs_rng = _split(keys, 4)
    velocity = jnp.zeros((num_envs, 2))
    command = _uniform(command_rng, 2, -COMMAND_RANGE, COMMAND_RANGE)
    time = jax.vmap(lambda key: jax.random.randint(key, (), 0, EPISODE_LEN))(time_rng)
    obs = _observe(obs_rng, velocity, command)
    history = jnp.repeat(obs[:, None], HISTORY_LEN, axis=1)
    state = PointMassState(velocity, command, time, history, rng)
    zeros = jnp.zeros(num_envs)
    step = EnvStep(
        obs=obs,
        history=history,
        privileged=_privileged(velocity, command, time),
        base_velocity=_base_velocity(velocity),
        reward=zeros,
        reward_terms=jnp.zeros((num_envs, 2)),
        done=zeros,
        timeout=zeros,
        info=jnp.zeros((num_envs, len(INFO_FIELDS))),
    )
    return state, step


def step(state: PointMassState, actions: jax.Array) -> tuple[PointMassState, EnvStep]:
    """One control step; worlds whose episode ended are reset in place (see ``EnvStep``)."""
    rng, command_rng, obs_rng = _split(state.rng, 3)
    velocity = state.velocity + DT * (actions - DAMPING * state.velocity)
    time = state.time + 1

    error = velocity - state.command
    tracking = jnp.exp(-jnp.sum(error**2, axis=-1))
    action_penalty = -ACTION_PENALTY * jnp.sum(actions**2, axis=-1)
    reward_terms = jnp.stack([tracking, action_penalty], axis=-1)

    fell = jnp.linalg.norm(velocity, axis=-1) > FALL_SPEED
    timed_out = (time >= EPISODE_LEN) & ~fell
    done = fell | timed_out

    new_command = _uniform(command_rng, 2, -COMMAND_RANGE, COMMAND_RANGE)
    velocity = jnp.where(done[:, None], 0.0, velocity)
    command = jnp.where(done[:, None], new_command, state.command)
    time = jnp.where(done, 0, time)
    obs = _observe(obs_rng, velocity, command)
    history = jnp.concatenate([state.history[:, 1:], obs[:, None]], axis=1)
    history = jnp.where(done[:, None, None], obs[:, None], history)

    new_state = PointMassState(velocity, command, time, history, rng)
    env_step = EnvStep(
        obs=obs,
        history=history,
        privileged=_privileged(velocity, command, time),
        base_velocity=_base_velocity(velocity),
        reward=jnp.sum(reward_terms, axis=-1),
        reward_terms=reward_terms,
        done=done.astype(jnp.float32),
        timeout=timed_out.astype(jnp.float32),
        info=jnp.stack([jnp.linalg.norm(error, axis=-1), jnp.linalg.norm(actions, axis=-1)], axis=-1),
    )
    return new_state, env_step


def fresh_learner(config: PPOConfig, num_envs: int) -> tuple[TrainState, PointMassState]:
    """A fresh learner of one run (key 1, a batch of R = 1) and a point-mass batch of ``num_envs`` worlds
    (key 0)."""
    env_state, first = reset(jax.random.PRNGKey(0), num_envs)
    state = init_train_state(jax.random.PRNGKey(1), config, N_OBS, HISTORY_LEN, N_PRIV, N_ACTIONS, first)
    return stack_runs([state]), env_state
