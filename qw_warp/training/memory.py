"""The device memory that a batch of ``R x N`` worlds needs, measured from the buffers themselves.

Two parts grow with the worlds:

* the simulator's buffers: MuJoCo Warp's ``Model`` (its per-world randomised fields) and ``Data``
  (with ``nconmax`` contacts and ``njmax`` constraint rows per world) and the env's own per-world
  arrays. :func:`env_buffer_bytes` adds up every Warp array an env holds; the bytes are affine in the
  worlds, ``fixed + per_world x B`` (:func:`simulator_bytes` measures both terms from envs of one and two
  worlds, which takes a fraction of a second);
* the learner's rollout: ``ppo.num_steps`` transitions of every world (:func:`rollout_bytes`, exact from
  their shapes), and the minibatch copy the update makes of them.

The networks, optimiser and normalisers of each run are a few MB and are left out. XLA's own scratch
buffers of the update come on top (``scripts/bench_train.py`` reports XLA's figure for the compiled
update beside these).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

from configs.train import TrainConfig
from qw_warp.errors import ConfigError

BYTES_PER_FLOAT = 4


def env_buffer_bytes(env: Any) -> int:
    """Bytes of every Warp array that ``env`` (a ``QuietWalkEnv``) holds: its own, its managers', and
    those of MuJoCo Warp's ``Model`` and ``Data`` (each array once)."""
    import warp as wp

    seen: set[int] = set()

    def total(obj: Any) -> int:
        if id(obj) in seen:
            return 0
        seen.add(id(obj))
        if isinstance(obj, wp.array):
            return int(obj.capacity)
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            items = [getattr(obj, f.name) for f in dataclasses.fields(obj)]
        elif hasattr(obj, "__dict__") and type(obj).__module__.startswith(("qw_warp", "mujoco_warp")):
            items = list(vars(obj).values())
        else:
            return 0
        return sum(total(item) for item in items)

    return total(env)


def simulator_bytes(config: TrainConfig) -> tuple[int, int]:
    """``(fixed, per_world)`` bytes of the simulator's buffers of ``config``'s env on its device,
    measured on envs of one and of two worlds."""
    from qw_warp.sim.env import QuietWalkEnv

    one, two = (
        env_buffer_bytes(QuietWalkEnv(config.env, num_envs=n, device=config.device, seed=0)) for n in (1, 2)
    )
    return one - (two - one), two - one


def rollout_bytes(
    config: TrainConfig, num_obs: int, num_privileged: int, num_info: int, num_terms: int
) -> int:
    """Bytes of one world's rollout in the learner: ``ppo.num_steps`` transitions (history, privileged
    observation, base velocity, action, its mean, value, reward, done, timeout, the reward terms and
    ``info``), and the minibatch copy of the fields the update reads (history, privileged observation,
    base velocity, action, mean, value, advantage, return)."""
    history = config.env.observations.history_length * num_obs
    actions = 12
    transition = history + num_privileged + 3 + 2 * actions + 4 + num_terms + num_info
    minibatch = history + num_privileged + 3 + 2 * actions + 3
    return config.ppo.num_steps * (transition + minibatch) * BYTES_PER_FLOAT


def device_memory_bytes(device: str) -> int:
    """The memory of the device: the CUDA device's, or on the CPU the machine's physical memory."""
    if device == "cuda":
        import warp as wp

        return int(wp.get_device("cuda:0").total_memory)
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def batch_bytes(config: TrainConfig, num_runs: int, worlds: int | None = None) -> dict[str, int]:
    """The device memory of ``num_runs`` runs of ``worlds`` worlds each (default ``config.num_envs``):
    the simulator's buffers (measured, :func:`simulator_bytes`) and the rollout (:func:`rollout_bytes`)."""
    from qw_warp.kernels.rewards import NUM_TERMS
    from qw_warp.sim.env import INFO_FIELDS, QuietWalkEnv

    worlds = config.num_envs if worlds is None else worlds
    fixed, per_world = simulator_bytes(config)
    env = QuietWalkEnv(config.env, num_envs=1, device=config.device, seed=0)
    rollout = rollout_bytes(config, env.num_obs, env.num_privileged, len(INFO_FIELDS), NUM_TERMS)
    total_worlds = num_runs * worlds
    return {
        "worlds": total_worlds,
        "simulator_fixed": fixed,
        "simulator_per_world": per_world,
        "rollout_per_world": rollout,
        "total": fixed + total_worlds * (per_world + rollout),
    }


def check_fits_device(config: TrainConfig, num_runs: int, worlds: int) -> None:
    """Refuse ``num_runs x worlds`` worlds whose buffers (:func:`batch_bytes`) exceed the device's memory.

    Raises:
        ConfigError: saying what the worlds need and what the device has.
    """
    need = batch_bytes(config, num_runs, worlds)
    have = device_memory_bytes(config.device)
    if need["total"] > have:
        gib, per_world = 2.0**30, need["simulator_per_world"] + need["rollout_per_world"]
        raise ConfigError(
            f"{num_runs} run(s) x {worlds} worlds need about {need['total'] / gib:.1f} GiB of "
            f"{config.device} memory ({per_world / 2**10:.0f} KiB per world), more than its "
            f"{have / gib:.1f} GiB: lower --num-envs or train fewer runs at once"
        )
