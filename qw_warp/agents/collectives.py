"""Reductions over the worlds of every device, so that the learner's numbers do not depend on the split.

Under ``jax.shard_map`` each device holds an equal share of the ``B`` worlds and the devices are named
by the mesh axis ``axis_name`` (``qw_warp.training.distributed.AXIS``); with ``axis_name=None`` there is one
device and these are the plain reductions. A mean over all samples is the mean of the per-device means,
since every device holds equally many samples (shard_map splits evenly).
"""

from __future__ import annotations

from typing import TypeVar

import jax
import jax.numpy as jnp

Tree = TypeVar("Tree")


def cross_device_mean(tree: Tree, axis_name: str | None) -> Tree:
    """``tree`` averaged over the devices (``lax.pmean``); unchanged on one device."""
    return tree if axis_name is None else jax.lax.pmean(tree, axis_name)


def cross_device_sum(tree: Tree, axis_name: str | None) -> Tree:
    """``tree`` summed over the devices (``lax.psum``); unchanged on one device."""
    return tree if axis_name is None else jax.lax.psum(tree, axis_name)


def cross_device_max(tree: Tree, axis_name: str | None) -> Tree:
    """``tree``'s maximum over the devices (``lax.pmax``); unchanged on one device."""
    return tree if axis_name is None else jax.lax.pmax(tree, axis_name)


def global_mean(x: jax.Array, axis_name: str | None, axis: int | tuple[int, ...] | None = None) -> jax.Array:
    """``jnp.mean(x, axis)`` over the samples of every device (each holding the same number)."""
    return cross_device_mean(jnp.mean(x, axis=axis), axis_name)


def device_count(axis_name: str | None) -> int:
    """Number of devices the worlds are split over (1 without ``axis_name``)."""
    return 1 if axis_name is None else jax.lax.axis_size(axis_name)


def world_keys(key: jax.Array, num_worlds: int, axis_name: str | None) -> jax.Array:
    """``[B]`` keys ``fold_in(key, w)`` for the global index ``w`` of each of this device's worlds.

    Device ``d`` holds worlds ``d * B ... (d + 1) * B - 1``, so world ``w`` gets the same key however
    the worlds are split.
    """
    first = 0 if axis_name is None else jax.lax.axis_index(axis_name) * num_worlds
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, first + jnp.arange(num_worlds))
