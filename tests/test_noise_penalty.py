"""Eq. 12 against a numpy reference, and its Warp adjoint against finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import warp as wp

from qw_warp.kernels.noise_penalty import noise_penalty_cost, noise_penalty_jax

H_MAX = 0.1


def reference_cost(v_max, h_foot, k, h_max):
    """sum_feet |v_max|^2 (1 - h/h_max)^2 K with the weight 0 at or above h_max, 1 below ground."""
    h = np.maximum(h_foot, 0.0)
    weight = np.where(h >= h_max, 0.0, (1.0 - h / h_max) ** 2)
    return (v_max**2 * weight * k[:, None]).sum(axis=1)


def launch(v_max, h_foot, k, warp_cpu):
    out = wp.zeros(len(k), dtype=float, device=warp_cpu)
    wp.launch(
        noise_penalty_cost,
        dim=len(k),
        inputs=[
            wp.array(k.astype(np.float32), dtype=float, device=warp_cpu),
            wp.array(v_max.astype(np.float32), dtype=float, device=warp_cpu),
            wp.array(h_foot.astype(np.float32), dtype=float, device=warp_cpu),
            H_MAX,
        ],
        outputs=[out],
        device=warp_cpu,
    )
    return out.numpy()


def test_matches_numpy_on_random_inputs(warp_cpu):
    rng = np.random.default_rng(0)
    n = 512
    v_max = rng.uniform(0.0, 2.0, size=(n, 2))
    h_foot = rng.uniform(-0.01, 0.2, size=(n, 2))
    k = rng.uniform(0.0, 1.0, size=n)
    np.testing.assert_allclose(
        launch(v_max, h_foot, k, warp_cpu), reference_cost(v_max, h_foot, k, H_MAX), rtol=1e-5, atol=1e-8
    )


def test_edges(warp_cpu):
    v_max = np.array([[1.0, 1.0], [1.0, 1.0], [2.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    h_foot = np.array([[H_MAX, 0.5], [0.0, 0.0], [0.0, 0.0], [-0.01, 0.05], [H_MAX - 1e-4, 0.2]])
    k = np.array([1.0, 0.0, 1.0, 1.0, 1.0])
    cost = launch(v_max, h_foot, k, warp_cpu)
    assert cost[0] == 0.0  # at and above h_max the weight is 0
    assert cost[1] == 0.0  # K = 0 switches the penalty off
    assert cost[2] == pytest.approx(4.0)  # on the ground the weight is 1: |v|^2 K
    assert cost[3] == pytest.approx(1.0 + 0.25)  # below ground counts as on the ground
    assert 0.0 < cost[4] < 1e-5
    np.testing.assert_allclose(cost, reference_cost(v_max, h_foot, k, H_MAX), rtol=1e-5, atol=1e-7)


def test_warp_adjoint_matches_finite_differences(warp_cpu):
    rng = np.random.default_rng(1)
    n = 16
    v_max = jnp.asarray(rng.uniform(0.1, 1.5, size=(n, 2)), jnp.float32)
    h_foot = jnp.asarray(rng.uniform(0.005, 0.09, size=(n, 2)), jnp.float32)
    k = jnp.asarray(rng.uniform(0.1, 1.0, size=n), jnp.float32)
    cost = noise_penalty_jax(n)
    weights = jnp.asarray(rng.normal(size=n), jnp.float32)

    def objective(v, h, kk):
        return jnp.sum(cost(v, h, kk, H_MAX) * weights)

    grads = jax.grad(objective, argnums=(0, 1, 2))(v_max, h_foot, k)

    def numeric(which):
        args = [np.asarray(v_max, np.float64), np.asarray(h_foot, np.float64), np.asarray(k, np.float64)]
        g = np.zeros_like(args[which])
        eps = 1e-4
        for idx in np.ndindex(g.shape):
            plus = [a.copy() for a in args]
            minus = [a.copy() for a in args]
            plus[which][idx] += eps
            minus[which][idx] -= eps
            f = lambda a: (reference_cost(a[0], a[1], a[2], H_MAX) * np.asarray(weights)).sum()  # noqa: E731
            g[idx] = (f(plus) - f(minus)) / (2 * eps)
        return g

    for which, grad in enumerate(grads):
        np.testing.assert_allclose(np.asarray(grad), numeric(which), rtol=2e-3, atol=1e-4)
    # and the forward value through JAX equals the numpy reference
    np.testing.assert_allclose(
        np.asarray(cost(v_max, h_foot, k, H_MAX)),
        reference_cost(np.asarray(v_max), np.asarray(h_foot), np.asarray(k), H_MAX),
        rtol=1e-5,
    )
