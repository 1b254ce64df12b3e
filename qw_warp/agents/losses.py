"""The PPO objective of paper Section 2.2 as pure functions (Eqs. 4, 6-11).

Shapes: ``T`` rollout steps, ``B`` worlds (or samples of a minibatch), ``A`` action dimensions.
Nothing here calls a network: the training iteration evaluates the networks and hands their outputs in,
so gradients reach the parameters through the arguments marked *differentiable*.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from qw_warp.agents.collectives import global_mean

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def bootstrap_timeouts(rewards: jax.Array, values: jax.Array, timeouts: jax.Array, gamma: float) -> jax.Array:
    """Fold the value of time-limited episodes back into their last reward (rsl_rl).

    An episode cut by the time limit did not end in the MDP, so its return continues past the cut. The
    state after the cut is gone (the world was reset inside the step), so, as rsl_rl does, ``V(s_t)`` of
    the state the last action was taken in stands in for ``V(s_{t+1})``:
    ``r_t <- r_t + gamma * V(s_t) * timeout_t``. Falls get no such term: their return ends at zero.

    Args:
        rewards: ``[T, B]`` rewards ``r_t``.
        values: ``[T, B]`` critic values ``V(s_t)`` from the rollout.
        timeouts: ``[T, B]`` 1.0 where the episode ended by the time limit in step ``t``.
        gamma: discount factor.

    Returns:
        ``[T, B]`` rewards with the timeout bootstrap added.
    """
    return rewards + gamma * values * timeouts


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    bootstrap_value: jax.Array,
    dones: jax.Array,
    timeouts: jax.Array,
    gamma: float,
    lam: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation (Eq. 8) with a reverse ``lax.scan``.

    ``delta_t = r_t + gamma * (1 - d_t) * V(s_{t+1}) - V(s_t)`` and
    ``A_t = delta_t + gamma * lam * (1 - d_t) * A_{t+1}``, where ``r_t`` already holds the timeout
    bootstrap of :func:`bootstrap_timeouts`: every episode end (fall or timeout) cuts the recursion, and
    timeouts alone get their continuation value back through the reward.

    Args:
        rewards: ``[T, B]`` rewards of the rollout (before the timeout bootstrap).
        values: ``[T, B]`` critic values ``V(s_t)`` of the states the actions were taken in.
        bootstrap_value: ``[B]`` ``V(s_T)`` of the state after the last step.
        dones: ``[T, B]`` 1.0 where the episode ended in step ``t`` (fall or timeout).
        timeouts: ``[T, B]`` 1.0 where it ended by the time limit.
        gamma: discount factor.
        lam: GAE ``lambda``.

    Returns:
        ``(advantages, returns)``, each ``[T, B]``; ``returns = advantages + values`` are the value
        targets ``R_t`` of Eq. 9.
    """
    rewards = bootstrap_timeouts(rewards, values, timeouts, gamma)

    def backward_step(
        carry: tuple[jax.Array, jax.Array], step: tuple[jax.Array, jax.Array, jax.Array]
    ) -> tuple[tuple[jax.Array, jax.Array], jax.Array]:
        next_advantage, next_value = carry
        reward, value, done = step
        not_done = 1.0 - done
        delta = reward + gamma * not_done * next_value - value
        advantage = delta + gamma * lam * not_done * next_advantage
        return (advantage, value), advantage

    _, advantages = jax.lax.scan(
        backward_step,
        (jnp.zeros_like(bootstrap_value), bootstrap_value),
        (rewards, values, dones),
        reverse=True,
    )
    return advantages, advantages + values


def normalize_advantages(advantages: jax.Array, axis_name: str | None = None) -> jax.Array:
    """Zero-mean, unit-variance advantages over the whole rollout (rsl_rl's default).

    ``mean`` and ``std = sqrt(mean((A - mean)^2))`` are taken over the samples of every device when the
    worlds are split over the mesh axis ``axis_name`` (see ``qw_warp.agents.collectives``).

    Args:
        advantages: ``[...]`` advantages of all samples (of this device).
        axis_name: mesh axis of the devices, or ``None`` for one device.

    Returns:
        ``[...]`` ``(A - mean) / (std + 1e-8)``.
    """
    mean = global_mean(advantages, axis_name)
    std = jnp.sqrt(global_mean((advantages - mean) ** 2, axis_name))
    return (advantages - mean) / (std + 1e-8)


def gaussian_log_prob(actions: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Log-density of a diagonal Gaussian.

    Args:
        actions: ``[B, A]`` sampled actions.
        mean: ``[B, A]`` means.
        log_std: ``[A]`` (or ``[B, A]``) log standard deviations.

    Returns:
        ``[B]`` ``log pi(a | s)`` summed over action dimensions.
    """
    z = (actions - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - _HALF_LOG_2PI, axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of a diagonal Gaussian, ``sum_i 0.5 * (1 + log(2 pi sigma_i^2))`` (inside Eq. 10).

    Args:
        log_std: ``[..., A]`` log standard deviations.

    Returns:
        ``[...]`` entropies (a scalar for a state-independent ``[A]`` log-std).
    """
    return jnp.sum(0.5 + _HALF_LOG_2PI + log_std, axis=-1)


def gaussian_kl(
    old_mean: jax.Array, old_log_std: jax.Array, new_mean: jax.Array, new_log_std: jax.Array
) -> jax.Array:
    """``KL(pi_old || pi_new)`` between diagonal Gaussians, the quantity rsl_rl's adaptive rate watches.

    Args:
        old_mean: ``[B, A]`` means of the rollout policy.
        old_log_std: ``[A]`` (or ``[B, A]``) its log standard deviations.
        new_mean: ``[B, A]`` means of the current policy.
        new_log_std: ``[A]`` (or ``[B, A]``) its log standard deviations.

    Returns:
        ``[B]`` ``sum_i log(s_new/s_old) + (s_old^2 + (m_old - m_new)^2) / (2 s_new^2) - 1/2``.
    """
    old_var = jnp.exp(2.0 * old_log_std)
    new_var = jnp.exp(2.0 * new_log_std)
    per_dim = new_log_std - old_log_std + (old_var + (old_mean - new_mean) ** 2) / (2.0 * new_var) - 0.5
    return jnp.sum(per_dim, axis=-1)


def adaptive_learning_rate(
    learning_rate: jax.Array,
    kl: jax.Array,
    desired_kl: float,
    factor: float = 1.5,
    min_learning_rate: float = 1e-5,
    max_learning_rate: float = 1e-2,
) -> jax.Array:
    """rsl_rl's KL rule: shrink the rate when the policy moved too far, grow it when it barely moved.

    ``lr / factor`` (at least ``min_learning_rate``) if ``kl > 2 * desired_kl``; ``lr * factor`` (at most
    ``max_learning_rate``) if ``0 < kl < desired_kl / 2``; otherwise unchanged.

    Args:
        learning_rate: ``[]`` current rate.
        kl: ``[]`` mean ``KL(pi_old || pi_new)`` over a minibatch.
        desired_kl: target KL.
        factor: multiplicative step.
        min_learning_rate: lower clamp.
        max_learning_rate: upper clamp.

    Returns:
        ``[]`` the new rate.
    """
    decreased = jnp.maximum(learning_rate / factor, min_learning_rate)
    increased = jnp.minimum(learning_rate * factor, max_learning_rate)
    learning_rate = jnp.where(kl > 2.0 * desired_kl, decreased, learning_rate)
    return jnp.where((kl < 0.5 * desired_kl) & (kl > 0.0), increased, learning_rate)


def ppo_loss(
    action_mean: jax.Array,
    action_log_std: jax.Array,
    values: jax.Array,
    velocity_estimate: jax.Array,
    actions: jax.Array,
    old_action_mean: jax.Array,
    old_action_log_std: jax.Array,
    old_values: jax.Array,
    advantages: jax.Array,
    returns: jax.Array,
    base_velocity: jax.Array,
    *,
    clip_epsilon: float,
    value_coef: float,
    entropy_coef: float,
    estimator_coef: float,
    clip_value_loss: bool,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """``L_PPO = L_policy + c_v L_value + c_e L_entropy + c_est L_est`` (Eq. 11) on one minibatch.

    - ``L_policy`` (Eqs. 6-7): ``-mean(min(r A, clip(r, 1 - eps, 1 + eps) A))`` with
      ``r = pi_new(a|s) / pi_old(a|s)``.
    - ``L_value`` (Eq. 9): ``mean((V - R)^2)``; with ``clip_value_loss`` the elementwise maximum with
      ``(V_old + clip(V - V_old, -eps, eps) - R)^2`` (rsl_rl).
    - ``L_entropy`` (Eq. 10): ``-mean(entropy)``, so ``+c_e L_entropy`` with ``c_e > 0`` favours a wider
      policy.
    - ``L_est`` (Eq. 4): ``mean(||v_hat - v||_2^2)``, squared error summed over the 3 components.

    Args:
        action_mean: ``[B, A]`` current policy means (differentiable).
        action_log_std: ``[A]`` current log standard deviations (differentiable).
        values: ``[B]`` current critic values (differentiable).
        velocity_estimate: ``[B, 3]`` estimator output ``v_hat`` (differentiable).
        actions: ``[B, A]`` actions taken in the rollout.
        old_action_mean: ``[B, A]`` rollout policy means.
        old_action_log_std: ``[A]`` rollout log standard deviations.
        old_values: ``[B]`` rollout critic values.
        advantages: ``[B]`` advantages, already normalised (see :func:`normalize_advantages`).
        returns: ``[B]`` value targets ``R_t``.
        base_velocity: ``[B, 3]`` true base linear velocity, the estimator target.
        clip_epsilon: ratio clip ``eps`` (also the value clip).
        value_coef: ``c_v``.
        entropy_coef: ``c_e``.
        estimator_coef: ``c_est``.
        clip_value_loss: whether to clip the value loss.

    Returns:
        ``(loss, metrics)``: the scalar loss and a dict of scalar diagnostics (each loss term, entropy,
        ``kl`` = mean ``KL(pi_old || pi_new)``, clip fraction).
    """
    log_ratio = gaussian_log_prob(actions, action_mean, action_log_std) - gaussian_log_prob(
        actions, old_action_mean, old_action_log_std
    )
    ratio = jnp.exp(log_ratio)
    surrogate = ratio * advantages
    clipped_surrogate = jnp.clip(ratio, 1.0 - clip_epsilon, 1.0 + clip_epsilon) * advantages
    policy_loss = -jnp.mean(jnp.minimum(surrogate, clipped_surrogate))

    value_error = (values - returns) ** 2
    if clip_value_loss:
        clipped_values = old_values + jnp.clip(values - old_values, -clip_epsilon, clip_epsilon)
        value_error = jnp.maximum(value_error, (clipped_values - returns) ** 2)
    value_loss = jnp.mean(value_error)

    entropy = jnp.mean(jnp.broadcast_to(gaussian_entropy(action_log_std), values.shape))
    entropy_loss = -entropy

    estimator_loss = jnp.mean(jnp.sum((velocity_estimate - base_velocity) ** 2, axis=-1))

    loss = (
        policy_loss + value_coef * value_loss + entropy_coef * entropy_loss + estimator_coef * estimator_loss
    )
    metrics = {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy_loss": entropy_loss,
        "estimator_loss": estimator_loss,
        "entropy": entropy,
        "kl": jnp.mean(gaussian_kl(old_action_mean, old_action_log_std, action_mean, action_log_std)),
        "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > clip_epsilon).astype(jnp.float32)),
    }
    return loss, metrics
