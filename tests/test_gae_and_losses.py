"""GAE, each PPO loss term and the adaptive-rate rule against independent numpy references."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qw_warp.agents.losses import (
    adaptive_learning_rate,
    compute_gae,
    gaussian_entropy,
    gaussian_kl,
    gaussian_log_prob,
    normalize_advantages,
    ppo_loss,
)

T, B, A = 24, 13, 5
GAMMA, LAM = 0.99, 0.95


def numpy_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    bootstrap_value: np.ndarray,
    dones: np.ndarray,
    timeouts: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """rsl_rl's ``RolloutStorage.compute_returns`` loop, with its timeout bootstrap, in float64."""
    rewards = rewards + gamma * values * timeouts
    advantages = np.zeros_like(rewards)
    advantage = np.zeros(rewards.shape[1])
    for t in reversed(range(rewards.shape[0])):
        next_values = bootstrap_value if t == rewards.shape[0] - 1 else values[t + 1]
        not_terminal = 1.0 - dones[t]
        delta = rewards[t] + not_terminal * gamma * next_values - values[t]
        advantage = delta + not_terminal * gamma * lam * advantage
        advantages[t] = advantage
    return advantages, advantages + values


def random_rollout(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    dones = (rng.random((T, B)) < 0.15).astype(np.float64)
    timeouts = dones * (rng.random((T, B)) < 0.5)
    return {
        "rewards": rng.normal(size=(T, B)),
        "values": rng.normal(size=(T, B)),
        "bootstrap_value": rng.normal(size=B),
        "dones": dones,
        "timeouts": timeouts,
    }


def run_gae(rollout: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    advantages, returns = compute_gae(
        **{k: jnp.asarray(v, jnp.float32) for k, v in rollout.items()}, gamma=GAMMA, lam=LAM
    )
    return np.asarray(advantages), np.asarray(returns)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gae_matches_numpy_loop(seed: int) -> None:
    rollout = random_rollout(seed)
    assert rollout["timeouts"].sum() > 0 and (rollout["dones"] - rollout["timeouts"]).sum() > 0
    advantages, returns = run_gae(rollout)
    ref_advantages, ref_returns = numpy_gae(**rollout, gamma=GAMMA, lam=LAM)
    np.testing.assert_allclose(advantages, ref_advantages, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(returns, ref_returns, rtol=1e-5, atol=1e-5)


def test_gae_timeout_bootstraps_but_fall_does_not() -> None:
    """One world, 3 steps, episode ends in step 1: by a fall, or by the time limit."""
    rewards = np.array([[1.0], [2.0], [3.0]])
    values = np.array([[0.5], [4.0], [0.25]])
    bootstrap_value = np.array([10.0])
    dones = np.array([[0.0], [1.0], [0.0]])
    fall = {"rewards": rewards, "values": values, "bootstrap_value": bootstrap_value, "dones": dones}
    adv_fall, _ = run_gae({**fall, "timeouts": np.zeros_like(dones)})
    adv_timeout, _ = run_gae({**fall, "timeouts": dones})

    g, gl = GAMMA, GAMMA * LAM
    a2 = 3.0 + g * 10.0 - 0.25  # the new episode, bootstrapped from V(s_T)
    a1_fall = 2.0 - 4.0  # no value after a fall, recursion cut
    a1_timeout = 2.0 + g * 4.0 - 4.0  # rsl_rl: V(s_t) stands in for the lost V(s_{t+1})
    for a1, adv in ((a1_fall, adv_fall), (a1_timeout, adv_timeout)):
        a0 = 1.0 + g * 4.0 - 0.5 + gl * a1
        np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-6)
    assert adv_timeout[1, 0] - adv_fall[1, 0] == pytest.approx(g * 4.0, rel=1e-6)


def test_gae_without_dones_is_discounted_td_sum() -> None:
    rng = np.random.default_rng(3)
    rollout = {
        "rewards": rng.normal(size=(T, B)),
        "values": rng.normal(size=(T, B)),
        "bootstrap_value": rng.normal(size=B),
        "dones": np.zeros((T, B)),
        "timeouts": np.zeros((T, B)),
    }
    advantages, _ = run_gae(rollout)
    next_values = np.concatenate([rollout["values"][1:], rollout["bootstrap_value"][None]], axis=0)
    deltas = rollout["rewards"] + GAMMA * next_values - rollout["values"]
    weights = (GAMMA * LAM) ** np.arange(T)
    expected = np.array([np.sum(weights[: T - t, None] * deltas[t:], axis=0) for t in range(T)])
    np.testing.assert_allclose(advantages, expected, rtol=1e-4, atol=1e-4)


def numpy_gaussian_log_prob(a: np.ndarray, mu: np.ndarray, log_std: np.ndarray) -> np.ndarray:
    var = np.exp(2 * log_std)
    return np.sum(-((a - mu) ** 2) / (2 * var) - 0.5 * np.log(2 * np.pi * var), axis=-1)


def random_batch(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    old_mean = rng.normal(size=(B, A))
    old_log_std = rng.normal(scale=0.3, size=A)
    return {
        "action_mean": old_mean + rng.normal(scale=0.2, size=(B, A)),
        "action_log_std": old_log_std + rng.normal(scale=0.1, size=A),
        "values": rng.normal(size=B),
        "velocity_estimate": rng.normal(size=(B, 3)),
        "actions": old_mean + np.exp(old_log_std) * rng.normal(size=(B, A)),
        "old_action_mean": old_mean,
        "old_action_log_std": old_log_std,
        "old_values": rng.normal(size=B),
        "advantages": rng.normal(size=B),
        "returns": rng.normal(size=B),
        "base_velocity": rng.normal(size=(B, 3)),
    }


def numpy_ppo_terms(batch: dict[str, np.ndarray], eps: float, clip_value: bool) -> dict[str, float]:
    ratio = np.exp(
        numpy_gaussian_log_prob(batch["actions"], batch["action_mean"], batch["action_log_std"])
        - numpy_gaussian_log_prob(batch["actions"], batch["old_action_mean"], batch["old_action_log_std"])
    )
    adv = batch["advantages"]
    policy = -np.mean(np.minimum(ratio * adv, np.clip(ratio, 1 - eps, 1 + eps) * adv))
    v, v_old, ret = batch["values"], batch["old_values"], batch["returns"]
    value_err = (v - ret) ** 2
    if clip_value:
        value_err = np.maximum(value_err, (v_old + np.clip(v - v_old, -eps, eps) - ret) ** 2)
    sigma = np.exp(batch["action_log_std"])
    entropy = np.sum(0.5 * (1 + np.log(2 * np.pi * sigma**2)))
    s_old, s_new = np.exp(batch["old_action_log_std"]), sigma
    kl = np.sum(
        np.log(s_new / s_old)
        + (s_old**2 + (batch["old_action_mean"] - batch["action_mean"]) ** 2) / (2 * s_new**2)
        - 0.5,
        axis=-1,
    )
    return {
        "policy_loss": policy,
        "value_loss": np.mean(value_err),
        "entropy": entropy,
        "entropy_loss": -entropy,
        "estimator_loss": np.mean(np.sum((batch["velocity_estimate"] - batch["base_velocity"]) ** 2, -1)),
        "kl": np.mean(kl),
        "clip_fraction": np.mean(np.abs(ratio - 1) > eps),
    }


@pytest.mark.parametrize(("seed", "clip_value"), [(0, True), (1, False), (2, True)])
def test_ppo_loss_terms_match_numpy(seed: int, clip_value: bool) -> None:
    batch = random_batch(seed)
    coefs = {"value_coef": 0.7, "entropy_coef": 0.01, "estimator_coef": 2.0}
    loss, metrics = ppo_loss(
        **{k: jnp.asarray(v, jnp.float32) for k, v in batch.items()},
        clip_epsilon=0.2,
        clip_value_loss=clip_value,
        **coefs,
    )
    ref = numpy_ppo_terms(batch, 0.2, clip_value)
    for name, value in ref.items():
        np.testing.assert_allclose(float(metrics[name]), value, rtol=1e-5, atol=1e-6, err_msg=name)
    expected = (
        ref["policy_loss"]
        + coefs["value_coef"] * ref["value_loss"]
        + coefs["entropy_coef"] * ref["entropy_loss"]
        + coefs["estimator_coef"] * ref["estimator_loss"]
    )
    np.testing.assert_allclose(float(loss), expected, rtol=1e-5)
    assert 0.0 < ref["clip_fraction"] < 1.0, "the batch should exercise both ratio branches"


def test_entropy_gradient_sign_widens_policy() -> None:
    """Zero advantages, c_v = c_est = 0, c_e = 1: d loss / d log-std = -1, so descent widens the policy."""
    batch = {k: jnp.asarray(v, jnp.float32) for k, v in random_batch(4).items()}
    batch["advantages"] = jnp.zeros(B)

    def loss_of_log_std(log_std: jax.Array) -> jax.Array:
        loss, _ = ppo_loss(
            **{**batch, "action_log_std": log_std},
            clip_epsilon=0.2,
            value_coef=0.0,
            entropy_coef=1.0,
            estimator_coef=0.0,
            clip_value_loss=True,
        )
        return loss

    grad = jax.grad(loss_of_log_std)(batch["action_log_std"])
    np.testing.assert_allclose(np.asarray(grad), -np.ones(A), rtol=1e-6)


def test_log_prob_entropy_kl_match_numpy() -> None:
    batch = random_batch(5)
    np.testing.assert_allclose(
        np.asarray(
            gaussian_log_prob(*(jnp.asarray(batch[k]) for k in ("actions", "action_mean", "action_log_std")))
        ),
        numpy_gaussian_log_prob(batch["actions"], batch["action_mean"], batch["action_log_std"]),
        rtol=1e-5,
    )
    np.testing.assert_allclose(
        float(gaussian_entropy(jnp.asarray(batch["action_log_std"]))),
        numpy_ppo_terms(batch, 0.2, True)["entropy"],
        rtol=1e-6,
    )
    same = gaussian_kl(*(jnp.asarray(batch[k]) for k in ("action_mean", "action_log_std") * 2))
    np.testing.assert_allclose(np.asarray(same), 0.0, atol=1e-6)


def test_normalize_advantages() -> None:
    x = np.random.default_rng(6).normal(3.0, 2.0, size=(T, B))
    y = np.asarray(normalize_advantages(jnp.asarray(x, jnp.float32)))
    np.testing.assert_allclose(y, (x - x.mean()) / (x.std() + 1e-8), rtol=1e-4, atol=1e-5)


def numpy_kl_rule(lr: float, kl: float, desired: float) -> float:
    if kl > 2 * desired:
        return max(1e-5, lr / 1.5)
    if 0.0 < kl < desired / 2:
        return min(1e-2, lr * 1.5)
    return lr


@pytest.mark.parametrize("lr", [1e-5, 3e-4, 1e-3, 8e-3, 1e-2])
@pytest.mark.parametrize("kl", [0.0, 1e-4, 0.004, 0.006, 0.01, 0.019, 0.021, 0.5])
def test_adaptive_learning_rate_rule(lr: float, kl: float) -> None:
    new_lr = adaptive_learning_rate(jnp.float32(lr), jnp.float32(kl), desired_kl=0.01)
    assert float(new_lr) == pytest.approx(numpy_kl_rule(lr, kl, 0.01), rel=1e-6)


def test_entropy_constant() -> None:
    assert float(gaussian_entropy(jnp.zeros(1))) == pytest.approx(0.5 * (1 + math.log(2 * math.pi)))


def test_action_std_cap_limits_the_policy_and_blocks_the_entropy_push() -> None:
    from configs.ppo import PPOConfig
    from qw_warp.agents.networks import make_actor_critic
    from qw_warp.agents.normalizer import init_normalizer

    networks = make_actor_critic(PPOConfig(max_action_std=0.5, latent_dim=2, encoder_hidden=(8,)), A)
    params = networks.init(jax.random.PRNGKey(0), 2, 4, 3)
    raw = jnp.log(jnp.array([0.1, 0.4, 0.6, 2.0, 8.0]))
    params = params._replace(actor={"params": {**params.actor["params"], "log_std": raw}})
    expected = np.log([0.1, 0.4, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(networks.action_log_std(params), expected, rtol=1e-6)
    policy = networks.policy(params, init_normalizer(4), jnp.zeros((3, 2, 4)))
    np.testing.assert_allclose(policy.action_log_std, expected, rtol=1e-6)

    # Above the cap the entropy bonus no longer reaches the parameter; below it, it does.
    def entropy(log_std: jax.Array) -> jax.Array:
        capped = params._replace(actor={"params": {**params.actor["params"], "log_std": log_std}})
        return gaussian_entropy(networks.action_log_std(capped))

    np.testing.assert_array_equal(jax.grad(entropy)(raw), [1.0, 1.0, 0.0, 0.0, 0.0])
