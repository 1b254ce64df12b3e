"""Walk the shipped policies in the G1 environment on MuJoCo Warp and print how softly they land.

    python scripts/rollout.py                                   # quiet (K = 1) beside the baseline, CPU
    python scripts/rollout.py policies/quiet --k 0 --episodes 8 --seconds 10
    python scripts/rollout.py --actions zero --num-envs 8       # the bare env, every reward term
    python scripts/rollout.py --actions random --config ablation --device cuda --num-envs 4096

With policies (the default), each walks ``--episodes`` independent episodes at 0.4 m/s and prints per
foot the impact velocity of every contact onset, touchdowns and re-contacts per second, and falls
(the evaluation's definitions, ``qw_warp.evaluation.evaluate``). With ``--actions zero`` or ``random`` the env
runs without a policy (the PD holds the standing pose, which is not passively stable: the robot tips
over after a second or so) and every reward term is printed.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Literal

import numpy as np
import tyro

from configs.validation import validate
from qw_warp.checks import check_finite
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.policy.folder import check_policy_folder

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = (ROOT / "policies" / "quiet", ROOT / "policies" / "baseline")


@dataclasses.dataclass(frozen=True)
class RolloutArgs:
    policies: tyro.conf.Positional[tuple[pathlib.Path, ...]] = SHIPPED
    """Policy folders to walk (default: the shipped quiet policy and the shipped baseline)."""
    actions: Literal["policy", "zero", "random"] = "policy"
    """``policy``: walk the policies; ``zero``: hold the standing pose; ``random``: N(0, action_std^2)."""
    device: Literal["cuda", "cpu"] = "cpu"
    """Warp and JAX device."""
    episodes: int = 4
    """Episodes per policy."""
    seconds: float = 6.0
    """Simulated seconds per episode."""
    warmup_s: float = 2.0
    """Seconds left out of the statistics (the gait's start)."""
    vx: float = 0.4
    """Commanded forward velocity (m/s)."""
    k: float | None = None
    """Quietness command K (default: 1 for a policy trained on a K range, else its trained K)."""
    num_envs: int = 8
    """Worlds (zero or random actions)."""
    steps: int = 100
    """Control steps (50 Hz) to run (zero or random actions)."""
    config: Literal["quiet", "baseline", "ablation"] = "quiet"
    """Environment variant (zero or random actions)."""
    action_std: float = 0.5
    """Standard deviation of random actions."""
    seed: int = 0
    """Seed of the env and of the random actions."""


def validate_args(args: RolloutArgs) -> None:
    check_finite(args.episodes, "--episodes", 1, 65536, integer=True)
    check_finite(args.seconds, "--seconds", 0.0, 3600.0, low_open=True)
    check_finite(args.warmup_s, "--warmup-s", 0.0, args.seconds, high_open=True)
    check_finite(args.vx, "--vx", -2.0, 2.0)
    if args.k is not None:
        check_finite(args.k, "--k", 0.0, 1.0)
    check_finite(args.num_envs, "--num-envs", 1, 1 << 20, integer=True)
    check_finite(args.steps, "--steps", 1, 1 << 24, integer=True)
    check_finite(args.action_std, "--action-std", 0.0, 10.0)
    check_finite(args.seed, "--seed", 0, 2**31 - 1, integer=True)
    if args.actions == "policy":
        if not args.policies:
            raise ConfigError("give at least one policy folder, or --actions zero")
        from qw_warp.sim.metadata import check_against_model

        for path in args.policies:
            check_policy_folder(path, "POLICY", check_against_model)


def walk_policies(args: RolloutArgs) -> None:
    from qw_warp.evaluation.evaluate import Setting, record, summarize
    from qw_warp.policy.jax_policy import load_policy
    from qw_warp.sim.metrics import FEET, trained_ks

    t0 = time.perf_counter()
    rows = []
    for path in args.policies:
        policy = load_policy(path)
        ks = trained_ks(policy.metadata)
        k = args.k if args.k is not None else ks[-1]
        recording = record(
            policy, [Setting(vx=args.vx, k=k)], args.episodes, args.seconds, args.device, args.seed
        )
        summary = summarize(
            recording,
            0,
            args.warmup_s,
            tuple(policy.metadata["joint_names"]),
            policy.env_config.noise_penalty.h_max,
        )
        name = f"{policy.variant} K={k:g}" if len(ks) > 1 else policy.variant
        rows.append((name, summary))
    steady = args.seconds - args.warmup_s
    print(
        f"{args.episodes} episode(s) each at vx = {args.vx:g} m/s, {steady:g} s measured after "
        f"{args.warmup_s:g} s, on {args.device}"
    )
    columns = ("impact velocity L / R (m/s)", "impacts/s per foot", "re-contacts/s", "vx (m/s)", "falls")
    widths = (28, 19, 14, 9, 6)
    print(f"{'policy':<14} " + " ".join(f"{c:>{w}}" for c, w in zip(columns, widths, strict=True)))
    for name, s in rows:
        impacts = s["impacts"]
        velocity = " / ".join(f"{impacts[side]['impacts']['velocity']['mean']:.3f}" for side in FEET)
        impact_rate = impacts["both"]["impacts"]["rate_per_s"]["mean"]
        recontact_rate = impacts["both"]["recontact"]["rate_per_s"]["mean"]
        print(
            f"{name:<14} {velocity:>28} {impact_rate:>19.2f} {recontact_rate:>14.2f} "
            f"{s['tracking']['vx']['mean']:>9.3f} {s['falls']:>3}/{s['episodes']}"
        )
    print(f"wall time {time.perf_counter() - t0:.1f} s including kernel compilation")


def bare_env(args: RolloutArgs) -> None:
    import jax
    import jax.numpy as jnp

    from configs import get_env_config
    from qw_warp.kernels.rewards import REWARD_TERMS
    from qw_warp.sim.env import INFO_FIELDS, QuietWalkEnv

    config = get_env_config(args.config)
    validate(config)
    env = QuietWalkEnv(config, num_envs=args.num_envs, device=args.device, seed=args.seed)
    t0 = time.perf_counter()
    env.reset()
    shape = (args.steps, args.num_envs, env.num_actions)
    if args.actions == "zero":
        actions = jnp.zeros(shape)
    else:
        actions = args.action_std * jax.random.normal(jax.random.PRNGKey(args.seed), shape)
    step = jax.jit(env.step)
    terms, done, info = [], [], []
    for action in actions:
        out = step(action)
        terms.append(np.asarray(out.reward_terms))
        done.append(np.asarray(out.done))
        info.append(np.asarray(out.info))
    terms, done, info = np.stack(terms), np.stack(done), np.stack(info)
    elapsed = time.perf_counter() - t0
    env.check_overflow(info)
    seconds = args.steps * env.control_dt
    print(
        f"{args.config}, {args.actions} actions: {args.num_envs} worlds x {args.steps} steps "
        f"({seconds:.1f} s) on {args.device}"
    )
    print(f"{'reward term':<18} {'per step':>12} {'per second':>12}")
    for i, name in enumerate(REWARD_TERMS):
        per_step = terms[..., i].mean()
        print(f"{name:<18} {per_step:>12.5f} {per_step / env.control_dt:>12.4f}")
    print(f"{'total':<18} {terms.sum(-1).mean():>12.5f} {terms.sum(-1).mean() / env.control_dt:>12.4f}")
    column = {name: info[..., INFO_FIELDS.index(name)] for name in INFO_FIELDS}
    falls = int(column["fell"].sum())
    print(f"episodes ended: {int(done.sum())} ({falls} falls, {int(column['nan_reset'].sum())} NaN resets)")
    print(f"wall time {elapsed:.1f} s including compilation")


def main(args: RolloutArgs) -> None:
    validate_args(args)
    if args.actions == "policy":
        walk_policies(args)
    else:
        bare_env(args)


if __name__ == "__main__":
    run(main, RolloutArgs, description=__doc__)
