"""What one vectorised environment step hands to the learner.

Kept free of simulator imports so that the agent code (and its pure-JAX test tasks) can depend on it
without MuJoCo or Warp.
"""

from __future__ import annotations

from typing import NamedTuple

import jax


class EnvStep(NamedTuple):
    """Outputs of one control step for ``B`` environments, all JAX arrays.

    Worlds whose episode ended in this step have already been reset (inside the step): ``obs``,
    ``history`` and ``privileged`` then describe the first state of the new episode, while ``reward``,
    ``done``, ``timeout`` and ``info`` describe the step that ended the old one.

    Attributes:
        obs: ``[B, n_obs]`` policy observation ``o_t`` (Eq. 3), scaled and noisy.
        history: ``[B, H, n_obs]`` the last ``H`` policy observations, oldest first, newest = ``obs``.
        privileged: ``[B, n_priv]`` critic observation (noise-free ``o_t`` plus simulator-only state).
        base_velocity: ``[B, 3]`` true base linear velocity in the base frame (m/s): the estimator's
            target in Eq. 4.
        reward: ``[B]`` total reward of the step (sum of ``reward_terms``).
        reward_terms: ``[B, n_terms]`` per-term rewards, already multiplied by scale and dt.
        done: ``[B]`` 1.0 where the episode ended in this step (fall or timeout), else 0.0.
        timeout: ``[B]`` 1.0 where it ended by running out of time (bootstrap), else 0.0.
        info: ``[B, n_info]`` per-world statistics of the step (see the env's ``INFO_FIELDS``).
    """

    obs: jax.Array
    history: jax.Array
    privileged: jax.Array
    base_velocity: jax.Array
    reward: jax.Array
    reward_terms: jax.Array
    done: jax.Array
    timeout: jax.Array
    info: jax.Array
