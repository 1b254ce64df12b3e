"""PPO learns: on the point-mass velocity-tracking task the per-step reward rises well above chance."""

from __future__ import annotations

import time

import jax
import numpy as np
import point_mass

from configs.ppo import PPOConfig
from qw_warp.agents.ppo import init_train_state, make_train_iteration

NUM_ENVS = 64
ITERATIONS = 60


def test_ppo_improves_tracking_reward_on_point_mass() -> None:
    config = PPOConfig(
        num_steps=32,
        num_minibatches=4,
        num_epochs=4,
        learning_rate=3e-4,
        latent_dim=4,
        encoder_hidden=(64, 64),
        actor_hidden=(64, 64),
        critic_hidden=(64, 64),
        init_action_std=0.5,
        entropy_coef=0.0,
    )
    env_state, first = point_mass.reset(jax.random.PRNGKey(0), NUM_ENVS)
    state = init_train_state(
        jax.random.PRNGKey(1),
        config,
        point_mass.N_OBS,
        point_mass.HISTORY_LEN,
        point_mass.N_PRIV,
        point_mass.N_ACTIONS,
        first,
    )
    iteration = jax.jit(make_train_iteration(point_mass.step, config))
    rewards, estimator = [], []
    start = time.perf_counter()
    for _ in range(ITERATIONS):
        state, env_state, metrics = iteration(state, env_state)
        rewards.append(float(metrics["reward_terms"][0]))  # exp(-|v - c|^2) per step
        estimator.append(float(metrics["estimator_loss"]))
    elapsed = time.perf_counter() - start
    early, late = np.mean(rewards[:5]), np.mean(rewards[-5:])
    # An untrained policy tracks random commands poorly (about 0.3); a learnt one closely (> 0.7).
    assert early < 0.45, early
    assert late > early + 0.3, (early, late)
    # The estimator learns the velocity from the noisy history (Eq. 4).
    assert np.mean(estimator[-5:]) < 0.3 * np.mean(estimator[:5])
    assert int(state.iteration) == ITERATIONS
    assert float(state.env_steps) == ITERATIONS * NUM_ENVS * config.num_steps
    assert elapsed < 120
