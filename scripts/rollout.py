"""Run the G1 environment for a few seconds and print every reward term and the foot statistics.

    python scripts/rollout.py --device cpu --num-envs 8
    python scripts/rollout.py --device cuda --num-envs 4096 --actions random --config ablation

The actions are zero (the PD holds the standing pose; the robot is not passively stable and may tip
over after a second or so, which shows the termination terms) or Gaussian noise. The rollout is one
jitted ``lax.scan`` over the JAX env step, the same path training uses.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from configs import get_env_config
from qw_warp.cli import run
from qw_warp.env import INFO_FIELDS, QuietWalkEnv
from qw_warp.errors import ConfigError
from qw_warp.kernels.rewards import REWARD_TERMS


@dataclasses.dataclass(frozen=True)
class RolloutArgs:
    device: Literal["cuda", "cpu"] = "cpu"
    """Warp and JAX device."""
    num_envs: int = 8
    """Number of worlds."""
    steps: int = 100
    """Control steps (50 Hz) to run."""
    config: Literal["quiet", "baseline", "ablation"] = "quiet"
    """Environment variant."""
    actions: Literal["zero", "random"] = "zero"
    """Zero actions (hold the standing pose) or N(0, action_std^2) noise."""
    action_std: float = 0.5
    """Standard deviation of random actions."""
    seed: int = 0
    """Seed of the env and of the random actions."""


def main(args: RolloutArgs) -> None:
    if args.steps < 1:
        raise ConfigError(f"--steps must be >= 1, got {args.steps}")
    env = QuietWalkEnv(
        get_env_config(args.config), num_envs=args.num_envs, device=args.device, seed=args.seed
    )
    t0 = time.perf_counter()
    env.reset()
    shape = (args.steps, args.num_envs, env.num_actions)
    if args.actions == "zero":
        actions = jnp.zeros(shape)
    else:
        actions = args.action_std * jax.random.normal(jax.random.PRNGKey(args.seed), shape)

    @jax.jit
    def rollout(actions: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        def body(_: None, action: jax.Array) -> tuple[None, tuple[jax.Array, jax.Array, jax.Array]]:
            step = env.step(action)
            return None, (step.reward_terms, step.done, step.info)

        return jax.lax.scan(body, None, actions)[1]

    terms, done, info = (np.asarray(x) for x in rollout(actions))
    elapsed = time.perf_counter() - t0
    env.check_overflow(info)

    seconds = args.steps * env.control_dt
    print(f"{args.config}: {args.num_envs} worlds x {args.steps} steps ({seconds:.1f} s) on {args.device}")
    print(f"{'reward term':<18} {'per step':>12} {'per second':>12}")
    for i, name in enumerate(REWARD_TERMS):
        per_step = terms[..., i].mean()
        print(f"{name:<18} {per_step:>12.5f} {per_step / env.control_dt:>12.4f}")
    print(f"{'total':<18} {terms.sum(-1).mean():>12.5f} {terms.sum(-1).mean() / env.control_dt:>12.4f}")

    column = {name: info[..., INFO_FIELDS.index(name)] for name in INFO_FIELDS}
    for side in ("left", "right"):
        events = column[f"touchdown_{side}"] > 0
        speeds = column[f"touchdown_velocity_{side}"][events]
        forces = column[f"peak_force_{side}"][events]
        summary = f"{events.sum()} touchdowns"
        if events.any():
            summary += f", corner speed {speeds.mean():.3f} m/s (max {speeds.max():.3f})"
            summary += f", peak force {forces.max():.0f} N"
        print(f"{side} foot: {summary}")
    falls = int(column["fell"].sum())
    print(f"episodes ended: {int(done.sum())} ({falls} falls, {int(column['nan_reset'].sum())} NaN resets)")
    print(f"wall time {elapsed:.1f} s including compilation")


if __name__ == "__main__":
    run(main, RolloutArgs, description=__doc__)
