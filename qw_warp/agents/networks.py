"""Estimator Encoder, actor and critic of paper Section 2.2 (Fig. 2), as Flax linen modules.

Data flow of the deployed policy (:meth:`ActorCritic.policy_mean`): the observation history
``[B, H, n_obs]`` is normalised frame by frame with the policy-observation statistics, flattened to
``[B, H * n_obs]`` (oldest frame first) and encoded to ``[v_hat, z]``; the actor reads
``[o_t, v_hat, z]`` with ``o_t`` the newest (last) normalised frame. The critic reads the normalised
privileged observation only.

Initialisation: orthogonal kernels, zero biases (the "PPO implementation details" recipe): gain
``sqrt(2)`` on hidden layers, ``0.01`` on the actor's mean head (the initial policy is centred on the
standing pose, its spread set by ``init_action_std``), ``1.0`` on the critic and estimator heads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from configs.ppo import PPOConfig
from qw_warp.agents.normalizer import NormalizerState, normalize

VELOCITY_DIM = 3
"""Size of the estimated base linear velocity ``v_hat`` (base frame, m/s)."""

Variables = dict[str, Any]
"""A Flax variable collection, ``{"params": {...}}``."""


class MLP(nn.Module):
    """Dense layers with ELU between them and a linear output layer.

    Layers are named ``hidden_0 .. hidden_{n-1}`` and ``output`` (the ONNX exporter reads them by name).
    """

    hidden: tuple[int, ...]
    features: int
    output_gain: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """``[B, in]`` -> ``[B, features]``."""
        for i, width in enumerate(self.hidden):
            x = nn.Dense(width, kernel_init=nn.initializers.orthogonal(math.sqrt(2.0)), name=f"hidden_{i}")(x)
            x = nn.elu(x)
        return nn.Dense(
            self.features, kernel_init=nn.initializers.orthogonal(self.output_gain), name="output"
        )(x)


class EstimatorEncoder(nn.Module):
    """MLP over the flattened normalised history.

    ``[B, H * n_obs]`` -> ``v_hat [B, 3]``, ``z [B, latent]``.
    """

    hidden: tuple[int, ...]
    latent_dim: int

    @nn.compact
    def __call__(self, flat_history: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden, VELOCITY_DIM + self.latent_dim, 1.0, name="mlp")(flat_history)
        return out[:, :VELOCITY_DIM], out[:, VELOCITY_DIM:]


class Actor(nn.Module):
    """MLP on ``[o_t, v_hat, z]`` -> action mean ``[B, A]``, plus a state-independent ``log_std [A]``."""

    hidden: tuple[int, ...]
    n_actions: int
    init_action_std: float
    max_action_std: float | None = None

    @nn.compact
    def __call__(self, actor_input: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean = MLP(self.hidden, self.n_actions, 0.01, name="mlp")(actor_input)
        log_std = self.param(
            "log_std", nn.initializers.constant(math.log(self.init_action_std)), (self.n_actions,)
        )
        return mean, capped_log_std(log_std, self.max_action_std)


def capped_log_std(log_std: jax.Array, max_action_std: float | None) -> jax.Array:
    """The learned log-std with every dimension capped at ``log(max_action_std)`` (no cap: ``None``)."""
    return log_std if max_action_std is None else jnp.minimum(log_std, math.log(max_action_std))


class Critic(nn.Module):
    """MLP on the normalised privileged observation ``[B, n_priv]`` -> value ``[B]``."""

    hidden: tuple[int, ...]

    @nn.compact
    def __call__(self, privileged: jax.Array) -> jax.Array:
        return MLP(self.hidden, 1, 1.0, name="mlp")(privileged)[:, 0]


class ActorCriticParams(NamedTuple):
    """Variables of the three networks."""

    encoder: Variables
    actor: Variables
    critic: Variables


class PolicyOutput(NamedTuple):
    """What the actor side produces for a batch of histories."""

    action_mean: jax.Array
    """``[B, A]`` mean of the Gaussian policy."""
    action_log_std: jax.Array
    """``[A]`` its log standard deviation."""
    velocity_estimate: jax.Array
    """``[B, 3]`` ``v_hat``."""


@dataclass(frozen=True)
class ActorCritic:
    """The three networks plus the observation normalisation they are applied behind.

    Every method is a pure function of its arguments; the object only carries static structure, so it
    can be a static (hashable) field of a jitted pytree.
    """

    encoder: EstimatorEncoder
    actor: Actor
    critic: Critic
    normalize_observations: bool
    normalizer_epsilon: float
    observation_clip: float | None

    def init(self, rng: jax.Array, history_len: int, n_obs: int, n_priv: int) -> ActorCriticParams:
        """Fresh parameters for histories ``[B, history_len, n_obs]`` and privileged obs ``[B, n_priv]``."""
        encoder_rng, actor_rng, critic_rng = jax.random.split(rng, 3)
        encoder = self.encoder.init(encoder_rng, jnp.zeros((1, history_len * n_obs)))
        actor_input = jnp.zeros((1, n_obs + VELOCITY_DIM + self.encoder.latent_dim))
        return ActorCriticParams(
            encoder=encoder,
            actor=self.actor.init(actor_rng, actor_input),
            critic=self.critic.init(critic_rng, jnp.zeros((1, n_priv))),
        )

    def _normalize(self, state: NormalizerState, x: jax.Array) -> jax.Array:
        if not self.normalize_observations:
            return x
        return normalize(state, x, self.normalizer_epsilon, self.observation_clip)

    def policy(
        self, params: ActorCriticParams, obs_normalizer: NormalizerState, history: jax.Array
    ) -> PolicyOutput:
        """Gaussian policy and velocity estimate from raw histories.

        Args:
            params: network variables.
            obs_normalizer: statistics of the policy observation (``[n_obs]`` features).
            history: ``[B, H, n_obs]`` raw observation history, oldest first.
        """
        history = self._normalize(obs_normalizer, history)
        velocity, latent = self.encoder.apply(params.encoder, history.reshape(history.shape[0], -1))
        mean, log_std = self.actor.apply(
            params.actor, jnp.concatenate([history[:, -1], velocity, latent], -1)
        )
        return PolicyOutput(mean, log_std, velocity)

    def action_log_std(self, params: ActorCriticParams) -> jax.Array:
        """``[A]`` the policy's log standard deviation, as :meth:`policy` uses it (capped)."""
        return capped_log_std(params.actor["params"]["log_std"], self.actor.max_action_std)

    def policy_mean(
        self, params: ActorCriticParams, obs_normalizer: NormalizerState, history: jax.Array
    ) -> jax.Array:
        """The deployed policy (what ONNX exports): ``[B, H, n_obs]`` raw history -> ``[B, A]`` mean."""
        return self.policy(params, obs_normalizer, history).action_mean

    def value(
        self, params: ActorCriticParams, privileged_normalizer: NormalizerState, privileged: jax.Array
    ) -> jax.Array:
        """``[B, n_priv]`` raw privileged observation -> ``[B]`` value ``V(s)``."""
        return self.critic.apply(params.critic, self._normalize(privileged_normalizer, privileged))


def make_actor_critic(config: PPOConfig, n_actions: int) -> ActorCritic:
    """The networks of ``config`` for an ``n_actions``-dimensional action space."""
    return ActorCritic(
        encoder=EstimatorEncoder(config.encoder_hidden, config.latent_dim),
        actor=Actor(config.actor_hidden, n_actions, config.init_action_std, config.max_action_std),
        critic=Critic(config.critic_hidden),
        normalize_observations=config.normalize_observations,
        normalizer_epsilon=config.normalizer_epsilon,
        observation_clip=config.observation_clip,
    )
