"""Data-parallel training gives the one-device result: the Warp env split over processes."""

from __future__ import annotations

import numpy as np

from qw_warp.env import QuietWalkEnv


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
