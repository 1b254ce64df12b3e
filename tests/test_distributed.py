"""Data-parallel training gives the one-device result: PPO under shard_map, the split Warp env, the CLI.

The PPO test runs in a subprocess with two host devices (``--xla_force_host_platform_device_count``
must be set before JAX starts); the CLI tests run ``scripts/train_warp.py --num-gpus 2`` as two CPU
processes talking through gloo.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent


def test_stratified_minibatches_take_every_world_equally() -> None:
    import jax
    import jax.numpy as jnp

    from qw_warp.agents.ppo import Minibatch, stratified_minibatches

    steps, worlds, minibatches = 6, 5, 3
    sample_id = jnp.arange(steps * worlds, dtype=jnp.float32).reshape(steps, worlds)  # = t * B + w
    samples = Minibatch(*[sample_id] * len(Minibatch._fields))
    split = stratified_minibatches(samples, jax.random.PRNGKey(0), minibatches)
    ids = np.asarray(split.advantages)
    assert ids.shape == (minibatches, steps // minibatches * worlds)
    np.testing.assert_array_equal(np.sort(ids.ravel()), np.arange(steps * worlds))  # each sample once
    for minibatch in ids.astype(int):
        np.testing.assert_array_equal(np.bincount(minibatch % worlds), [steps // minibatches] * worlds)
    other = np.asarray(stratified_minibatches(samples, jax.random.PRNGKey(1), minibatches).advantages)
    assert not np.array_equal(ids, other)  # the order is drawn from the key


def compare_two_shards_with_one() -> None:
    """Two PPO iterations on the point-mass task: 2 devices x 8 worlds against 1 device x 16 worlds."""
    import jax
    import point_mass

    from configs.ppo import PPOConfig
    from qw_warp.agents.ppo import init_train_state, make_sharded_train_iteration, make_train_iteration

    assert len(jax.devices()) == 2, jax.devices()
    config = PPOConfig(
        num_steps=16,
        num_minibatches=4,
        num_epochs=2,
        latent_dim=4,
        encoder_hidden=(32,),
        actor_hidden=(32, 32),
        critic_hidden=(32, 32),
        matmul_precision="highest",
    )
    env_state, first = point_mass.reset(jax.random.PRNGKey(0), 16)
    state = init_train_state(
        jax.random.PRNGKey(1),
        config,
        point_mass.N_OBS,
        point_mass.HISTORY_LEN,
        point_mass.N_PRIV,
        point_mass.N_ACTIONS,
        first,
    )
    mesh = jax.sharding.Mesh(np.array(jax.devices()), ("worlds",))
    one = jax.jit(make_train_iteration(point_mass.step, config))
    two = jax.jit(make_sharded_train_iteration(point_mass.step, config, mesh))
    results = []
    for iteration in (one, two):
        train, env, metrics = state, env_state, []
        for _ in range(2):
            train, env, step_metrics = iteration(train, env)
            metrics.append(step_metrics)
        results.append(jax.device_get((train, env, metrics)))
    flat_1 = jax.tree_util.tree_flatten_with_path(results[0])[0]
    flat_2 = jax.tree.leaves(results[1])
    for (path, a), b in zip(flat_1, flat_2, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=jax.tree_util.keystr(path))
    train_2, _, metrics_2 = results[1]
    assert sum(float(m["episodes"]) for m in metrics_2) > 0  # resets drew from the per-world streams
    assert int(train_2.iteration) == 2 and float(train_2.env_steps) == 2 * 16 * config.num_steps
    print("two shards equal one")


def test_ppo_on_two_devices_equals_one_device() -> None:
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(HERE.parent), env.get("PYTHONPATH", "")])
    result = subprocess.run(
        [sys.executable, __file__], cwd=HERE, env=env, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "two shards equal one" in result.stdout


def test_env_split_into_two_with_world_offsets_equals_one_env() -> None:
    """8 worlds as one env and as two envs of 4 (offsets 0 and 4): the same steps, bit for bit.

    Every random stream (reset noise, commands, pushes, friction and mass, observation noise) is drawn
    per global world index, and physics is per world. (Bit equality holds on the CPU from 4 worlds per
    env on: MuJoCo Warp's solver sums the Hessian in ``max(1, 6 // nworld)`` groups per world there,
    which is 1 for both; on GPUs the grouping, and so the rounding, depends on the world count.)
    """
    import dataclasses

    import jax.numpy as jnp

    from configs import get_env_config
    from configs.env import RandomizationConfig
    from qw_warp.env import QuietWalkEnv

    config = dataclasses.replace(
        get_env_config("quiet"),
        randomization=RandomizationConfig(push=True, push_interval_s=0.1, push_velocity=0.5),
    )
    whole = QuietWalkEnv(config, num_envs=8, device="cpu", seed=3)
    halves = [QuietWalkEnv(config, num_envs=4, device="cpu", seed=3, world_offset=o) for o in (0, 4)]
    actions = 2.0 * np.random.default_rng(0).normal(size=(30, 8, 12)).astype(np.float32)
    steps = [(whole.reset(), [half.reset() for half in halves])]
    for action in actions:
        steps.append(
            (
                whole.step(jnp.asarray(action)),
                [half.step(jnp.asarray(action[4 * i : 4 * i + 4])) for i, half in enumerate(halves)],
            )
        )
    for t, (one, two) in enumerate(steps):
        for name in one._fields:
            joined = np.concatenate([np.asarray(getattr(part, name)) for part in two])
            np.testing.assert_array_equal(np.asarray(getattr(one, name)), joined, err_msg=f"step {t} {name}")
    assert sum(float(np.sum(one.done)) for one, _ in steps) > 0  # episodes ended and were reset
    state, parts = whole.simulator_state(), [half.simulator_state() for half in halves]
    for name, value in state.items():
        if name in QuietWalkEnv.SHARED_STATE:
            assert all(np.array_equal(part[name], value) for part in parts), name
        else:
            np.testing.assert_array_equal(value, np.concatenate([part[name] for part in parts]), err_msg=name)


if __name__ == "__main__":
    compare_two_shards_with_one()
