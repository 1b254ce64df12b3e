"""The ONNX policy equals the JAX policy (normaliser, estimator encoder and actor) to 1e-5."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import onnx
import onnxruntime
import pytest

from configs.ppo import PPOConfig
from qw_warp.agents.networks import make_actor_critic
from qw_warp.agents.normalizer import NormalizerState
from qw_warp.policy.export import policy_to_onnx, verify_onnx

HISTORY, N_OBS, N_PRIV = 6, 47, 85


@pytest.mark.parametrize("normalize", [True, False])
def test_onnx_matches_jax_on_random_histories(normalize: bool) -> None:
    networks = make_actor_critic(PPOConfig(normalize_observations=normalize), n_actions=12)
    params = networks.init(jax.random.PRNGKey(0), HISTORY, N_OBS, N_PRIV)
    # Perturb every parameter so the small actor head and zero biases do not hide mistakes.
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(jax.random.PRNGKey(1), len(leaves))
    params = jax.tree.unflatten(
        treedef, [x + 0.1 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys, strict=True)]
    )
    rng = np.random.default_rng(2)
    normalizer = NormalizerState(
        jnp.asarray(rng.normal(size=N_OBS), jnp.float32),
        jnp.asarray(rng.uniform(0.01, 4.0, size=N_OBS), jnp.float32),
        jnp.float32(100.0),
    )
    model = policy_to_onnx(networks, params, normalizer, HISTORY, N_OBS)
    onnx.checker.check_model(model)
    assert verify_onnx(model, networks, params, normalizer, HISTORY, N_OBS, samples=256) < 1e-5

    if not normalize:
        return
    # Far outside the training distribution the observation clip must act the same way in both.
    history = (20.0 * rng.normal(size=(8, HISTORY, N_OBS))).astype(np.float32)
    session = onnxruntime.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    (actions,) = session.run(["actions"], {"history": history})
    with jax.default_matmul_precision("highest"):
        expected = networks.policy_mean(params, normalizer, jnp.asarray(history))
    expected = np.asarray(expected)
    assert np.abs(actions - expected).max() <= 1e-5 * max(1.0, np.abs(expected).max())
