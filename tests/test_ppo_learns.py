"""PPO learns: on the point-mass velocity-tracking task the per-step reward rises well above chance."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import point_mass

from configs.ppo import PPOConfig
from qw_warp.agents.ppo import PinnedFeatures, make_train_iteration

NUM_ENVS = 64
ITERATIONS = 60
SMALL = PPOConfig(
    num_steps=8,
    num_minibatches=2,
    num_epochs=1,
    latent_dim=2,
    encoder_hidden=(8,),
    actor_hidden=(8,),
    critic_hidden=(8,),
)
"""A learner small enough for tests of the iteration's plumbing rather than of learning."""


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
    state, env_state = point_mass.fresh_learner(config, NUM_ENVS)
    iteration = jax.jit(make_train_iteration(point_mass.step, config))
    rewards, estimator = [], []
    start = time.perf_counter()
    for _ in range(ITERATIONS):
        state, env_state, metrics = iteration(state, env_state)
        rewards.append(float(metrics["reward_terms"][0, 0]))  # exp(-|v - c|^2) per step
        estimator.append(float(metrics["estimator_loss"][0]))
    elapsed = time.perf_counter() - start
    early, late = np.mean(rewards[:5]), np.mean(rewards[-5:])
    # An untrained policy tracks random commands poorly (about 0.3); a learnt one closely (> 0.7).
    assert early < 0.45, early
    assert late > early + 0.3, (early, late)
    # The estimator learns the velocity from the noisy history (Eq. 4).
    assert np.mean(estimator[-5:]) < 0.3 * np.mean(estimator[:5])
    assert int(state.iteration[0]) == ITERATIONS
    assert float(state.env_steps[0]) == ITERATIONS * NUM_ENVS * config.num_steps
    assert elapsed < 120


def test_a_flag_raised_in_one_world_step_reaches_the_metrics() -> None:
    """The trainer checks MuJoCo Warp's overflow bits on ``info_max``: one world-step must suffice."""
    config = SMALL

    def step_with_spike(state: point_mass.PointMassState, actions: jax.Array):
        state, out = point_mass.step(state, actions)
        spike = (state.time == 3)[:, None] & (jnp.arange(out.info.shape[0]) == 2)[:, None]
        return state, out._replace(info=jnp.where(spike, 1000.0, out.info))

    state, env_state = point_mass.fresh_learner(config, NUM_ENVS)
    env_state = env_state._replace(time=jnp.zeros_like(env_state.time))
    _, _, metrics = jax.jit(make_train_iteration(step_with_spike, config))(state, env_state)
    np.testing.assert_array_equal(np.asarray(metrics["info_max"]), [[1000.0, 1000.0]])
    assert np.all(np.asarray(metrics["info"]) < 1000.0 / (NUM_ENVS * config.num_steps) + 10.0)


def test_pinned_command_features_bypass_the_running_normalisers() -> None:
    """The trainer pins the commands (``PPOConfig.normalize_commands`` off): their statistics stay at
    mean 0 and variance 1 while every other feature's follow the rollouts."""
    config = SMALL
    policy = np.array([False, False, True, True])  # point mass: [v + noise, c], c the command
    privileged = np.array([False, False, True, True, False])
    state, env_state = point_mass.fresh_learner(config, 16)
    pinned = PinnedFeatures(policy, privileged)
    iteration = jax.jit(make_train_iteration(point_mass.step, config, pinned_features=pinned))
    for _ in range(2):
        state, env_state, _ = iteration(state, env_state)
    for normalizer, mask in ((state.obs_normalizer, policy), (state.privileged_normalizer, privileged)):
        mean, var = np.asarray(normalizer.mean)[0], np.asarray(normalizer.var)[0]
        np.testing.assert_array_equal(mean[mask], 0.0)
        np.testing.assert_array_equal(var[mask], 1.0)
        assert np.all(var[~mask] != 1.0)  # the others moved to the data's statistics
    free_state, free_env = point_mass.fresh_learner(config, 16)
    free_state, _, _ = jax.jit(make_train_iteration(point_mass.step, config))(free_state, free_env)
    assert np.all(
        np.asarray(free_state.obs_normalizer.var)[0, policy] != 1.0
    )  # without pinning they move too


def test_host_loop_trains_like_the_scan() -> None:
    """``PPOConfig.rollout``: a step per jitted call from Python computes the scan's iteration."""
    import dataclasses

    import pytest

    from qw_warp.agents.ppo import compile_train_iteration
    from qw_warp.errors import ConfigError

    mesh = jax.sharding.Mesh(np.array(jax.devices()[:1]), ("worlds",))
    results = []
    for rollout in ("scan", "host_loop"):
        config = dataclasses.replace(SMALL, rollout=rollout)
        state, env_state = point_mass.fresh_learner(config, 16)
        iteration = compile_train_iteration(point_mass.step, config, mesh, state, env_state)
        metrics = []
        for _ in range(2):
            state, env_state, step_metrics = iteration(state, env_state)
            metrics.append(step_metrics)
        results.append(jax.device_get((state, env_state, metrics)))
    scan, host_loop = (jax.tree_util.tree_flatten_with_path(result)[0] for result in results)
    for (path, a), (_, b) in zip(scan, host_loop, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=jax.tree_util.keystr(path))
    assert int(results[1][0].iteration[0]) == 2
    with pytest.raises(ConfigError, match="ppo.rollout must be"):
        compile_train_iteration(
            point_mass.step, dataclasses.replace(SMALL, rollout="python"), mesh, state, env_state
        )
