"""Running mean/variance observation normaliser as pure functions over a small pytree."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from qw_warp.agents.collectives import device_count, global_mean


class NormalizerState(NamedTuple):
    """Statistics of every sample seen so far, per feature.

    Attributes:
        mean: ``[D]`` running mean.
        var: ``[D]`` running population variance (``ddof = 0``); 1 before the first update.
        count: ``[]`` number of samples merged in (float32: JAX runs without 64-bit integers, and only
            the ratio of counts matters).
    """

    mean: jax.Array
    var: jax.Array
    count: jax.Array


def init_normalizer(size: int) -> NormalizerState:
    """Statistics of no data: zero mean, unit variance, zero count.

    Args:
        size: ``D``, the feature dimension.
    """
    return NormalizerState(jnp.zeros(size), jnp.ones(size), jnp.zeros(()))


def update_normalizer(
    state: NormalizerState,
    batch: jax.Array,
    axis_name: str | None = None,
    pinned: np.ndarray | None = None,
) -> NormalizerState:
    """Merge a batch into the statistics with Chan et al.'s parallel update.

    With ``n = n_a + n_b`` and ``delta = mean_b - mean_a``: ``mean = mean_a + delta * n_b / n`` and
    ``var = (n_a var_a + n_b var_b + delta^2 n_a n_b / n) / n``. A state of count 0 takes the batch's
    statistics whatever its mean and variance. When the worlds are split over the mesh axis
    ``axis_name``, the batch is the union of every device's ``[N, D]`` samples: ``n_b`` counts them
    all and ``mean_b``, ``var_b = mean((x - mean_b)^2)`` are taken over all of them, so every device
    ends with the same statistics.

    Args:
        state: statistics so far.
        batch: ``[N, D]`` new samples (of this device).
        axis_name: mesh axis of the devices, or ``None`` for one device.
        pinned: ``[D]`` bools, features that keep mean 0 and variance 1 whatever the data (so
            :func:`normalize` passes them through, divided by ``1 + epsilon``); ``None``: none.

    Returns:
        The statistics of all samples.
    """
    batch_count = jnp.asarray(batch.shape[0] * device_count(axis_name), jnp.float32)
    batch_mean = global_mean(batch, axis_name, axis=0)
    batch_var = global_mean((batch - batch_mean) ** 2, axis_name, axis=0)
    count = state.count + batch_count
    weight_a = state.count / count
    weight_b = batch_count / count
    delta = batch_mean - state.mean
    mean = state.mean + delta * weight_b
    var = weight_a * state.var + weight_b * batch_var + delta**2 * weight_a * weight_b
    if pinned is not None:
        mean = jnp.where(pinned, 0.0, mean)
        var = jnp.where(pinned, 1.0, var)
    return NormalizerState(mean, var, count)


def normalize(state: NormalizerState, x: jax.Array, epsilon: float, clip: float | None) -> jax.Array:
    """``clip((x - mean) / (sqrt(var) + epsilon), -clip, clip)``.

    Args:
        state: statistics over ``D`` features.
        x: ``[..., D]`` samples (e.g. ``[B, D]`` observations or ``[B, H, D]`` histories).
        epsilon: added to the standard deviation, bounds the gain on near-constant features.
        clip: bound on the normalised magnitude; ``None`` for no clipping.

    Returns:
        ``[..., D]`` normalised samples.
    """
    y = (x - state.mean) / (jnp.sqrt(state.var) + epsilon)
    return y if clip is None else jnp.clip(y, -clip, clip)
