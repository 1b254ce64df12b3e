"""Running normaliser against numpy statistics of all samples at once."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qw_warp.agents.normalizer import NormalizerState, init_normalizer, normalize, update_normalizer


def test_streamed_updates_match_numpy_over_concatenation() -> None:
    rng = np.random.default_rng(0)
    scales = np.array([1e-3, 0.5, 2.0, 30.0])
    batches = [rng.normal(loc=[5.0, -1.0, 0.0, 100.0], scale=scales, size=(n, 4)) for n in (1, 7, 64, 300, 3)]
    update = jax.jit(update_normalizer)
    state = init_normalizer(4)
    for batch in batches:
        state = update(state, jnp.asarray(batch, jnp.float32))
    everything = np.concatenate(batches)
    np.testing.assert_allclose(np.asarray(state.mean), everything.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(state.var), everything.var(0), rtol=1e-3)
    assert float(state.count) == everything.shape[0]


def test_first_update_takes_batch_statistics() -> None:
    batch = np.random.default_rng(1).normal(3.0, 0.1, size=(50, 2))
    state = update_normalizer(init_normalizer(2), jnp.asarray(batch, jnp.float32))
    np.testing.assert_allclose(np.asarray(state.mean), batch.mean(0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(state.var), batch.var(0), rtol=1e-4)


@pytest.mark.parametrize("clip", [None, 1.5])
def test_normalize_matches_numpy_and_broadcasts_over_history(clip: float | None) -> None:
    rng = np.random.default_rng(2)
    state = NormalizerState(
        jnp.asarray(rng.normal(size=3), jnp.float32),
        jnp.asarray(rng.uniform(0.0, 4.0, size=3), jnp.float32),
        jnp.float32(10.0),
    )
    x = rng.normal(scale=3.0, size=(5, 4, 3))
    y = np.asarray(normalize(state, jnp.asarray(x, jnp.float32), 1e-2, clip))
    expected = (x - np.asarray(state.mean)) / (np.sqrt(np.asarray(state.var)) + 1e-2)
    if clip is not None:
        expected = np.clip(expected, -clip, clip)
        assert np.abs(y).max() == pytest.approx(clip)
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-6)


def test_pinned_features_keep_unit_statistics_and_the_others_are_unchanged() -> None:
    batch = jnp.asarray(
        np.random.default_rng(2).normal([3.0, 0.2, -4.0], [2.0, 0.1, 5.0], (40, 3)), jnp.float32
    )
    pinned = np.array([False, True, False])
    free = update_normalizer(init_normalizer(3), batch)
    state = update_normalizer(
        update_normalizer(init_normalizer(3), batch, pinned=pinned), batch, pinned=pinned
    )
    twice = update_normalizer(free, batch)
    np.testing.assert_allclose(np.asarray(state.mean)[[0, 2]], np.asarray(twice.mean)[[0, 2]], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(state.var)[[0, 2]], np.asarray(twice.var)[[0, 2]], rtol=1e-5)
    assert float(state.mean[1]) == 0.0 and float(state.var[1]) == 1.0
    x = jnp.asarray([[0.0, 0.7, 0.0]])
    assert float(normalize(state, x, epsilon=0.01, clip=5.0)[0, 1]) == pytest.approx(0.7 / 1.01)
