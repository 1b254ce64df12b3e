"""Benchmark: env steps/s of the JAX-driven control step next to raw ``mujoco_warp.step`` throughput.

For each world count it measures, in the same process and on the same model:
  * raw physics: ``substeps`` x ``mujoco_warp.step`` per iteration (a CUDA graph on GPU), reported as
    physics steps/s and as the env steps/s it would allow (the physics limit);
  * the full environment step (``QuietWalkEnv.step``: PD, 4 substeps with the foot-corner, contact and
    joint kernels, rewards, masked reset, observations) in a jitted ``lax.scan`` rollout, and the same
    step jitted alone and called from a Python loop (the two ``PPOConfig.rollout`` modes);
  * the same control step launched from Warp without JAX (our kernels' cost against the raw physics);
  * compile times separately: the first env reset (Warp kernel compilation or cache load) and the
    JAX/XLA compilation of the rollout.

    python scripts/bench_env.py --device cuda --num-envs 1024 4096 8192 16384
    python scripts/bench_env.py --device cpu --num-envs 8 --rollout-steps 8 --repeats 2
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from collections.abc import Callable
from typing import Any, Literal

import jax
import jax.numpy as jnp
import mujoco_warp as mjw
import numpy as np
import tyro
import warp as wp

from configs import get_env_config
from qw_warp.env import QuietWalkEnv
from qw_warp.files import write_atomically


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    device: Literal["cuda", "cpu"] = "cuda"
    """Warp and JAX device."""
    num_envs: tuple[int, ...] = (1024, 4096, 8192, 16384)
    """World counts to measure."""
    rollout_steps: int = 24
    """Control steps per jitted rollout (the PPO horizon)."""
    repeats: int = 10
    """Timed rollouts per world count (after one warm-up)."""
    config: Literal["quiet", "baseline", "ablation"] = "quiet"
    """Environment variant."""
    out: str | None = None
    """Write the results as JSON to this file."""


def measure_env(
    args: BenchArgs, num_envs: int
) -> tuple[QuietWalkEnv, dict[str, np.ndarray], dict[str, float], np.ndarray]:
    """Build, reset, compile and time the jitted ``lax.scan`` rollout of the full env step.

    Every timed rollout starts from the state after the first (untimed, graph-capturing) one, which is
    returned so that the other columns' windows start from it too: all columns step the same states
    with the same actions (on the GPU the solver's iteration count, and so its cost, depends on the
    state).
    """
    env_config = get_env_config(args.config)
    t0 = time.perf_counter()
    env = QuietWalkEnv(env_config, num_envs=num_envs, device=args.device, seed=0)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.reset()
    first_reset_s = time.perf_counter() - t0

    actions = 0.3 * jax.random.normal(jax.random.PRNGKey(0), (args.rollout_steps, num_envs, env.num_actions))
    t0 = time.perf_counter()
    compiled = jax.jit(scan_rollout(env)).lower(actions).compile()
    jax_compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    compiled(actions).block_until_ready()  # first call: CUDA graph capture
    first_rollout_s = time.perf_counter() - t0
    start = env.simulator_state()
    env_time = time_jax_windows(env, start, args.repeats, lambda: compiled(actions))
    return (
        env,
        start,
        {
            "num_envs": num_envs,
            "env_steps_per_s": num_envs * args.rollout_steps * args.repeats / env_time,
            "env_build_s": build_s,
            "first_reset_s": first_reset_s,
            "jax_compile_s": jax_compile_s,
            "first_rollout_s": first_rollout_s,
        },
        np.asarray(actions),
    )


def scan_rollout(env: QuietWalkEnv) -> Callable[[jax.Array], jax.Array]:
    """``actions [T, B, 12] -> summed reward``: the env step in a ``lax.scan``."""

    def rollout(actions: jax.Array) -> jax.Array:
        def body(total: jax.Array, action: jax.Array) -> tuple[jax.Array, None]:
            return total + env.step(action).reward.sum(), None

        return jax.lax.scan(body, jnp.zeros(()), actions)[0]

    return rollout


def time_jax_windows(
    env: QuietWalkEnv, start: dict[str, np.ndarray], repeats: int, window: Callable[[], jax.Array]
) -> float:
    """Seconds of ``repeats`` calls of ``window`` (one rollout of JAX calls), each started from ``start``."""
    elapsed = 0.0
    for _ in range(repeats):
        env.load_simulator_state(start)
        t0 = time.perf_counter()
        window().block_until_ready()
        elapsed += time.perf_counter() - t0
    return elapsed


def measure_env_loop(
    args: BenchArgs, env: QuietWalkEnv, start: dict[str, np.ndarray], actions: np.ndarray
) -> dict[str, float]:
    """Env steps/s of the same JAX env step called from a Python loop, one jitted call per step, as
    ``PPOConfig.rollout = "host_loop"`` drives it in training.

    On an H200 (docs/BENCHMARKS.md, 2026-12-16) this ran at twice the speed of the ``lax.scan``, and a
    fully unrolled scan no faster than the rolled one: the cost lies in calling the Warp callable from
    inside one XLA program, not in XLA's while loop.
    """
    steps = args.rollout_steps * args.repeats * env.num_envs
    device_actions = jnp.asarray(actions)
    per_step = [device_actions[t] for t in range(len(actions))]
    step = jax.jit(lambda action: env.step(action).reward.sum())

    def loop() -> jax.Array:
        totals = [step(action) for action in per_step]
        return totals[-1]

    env.load_simulator_state(start)
    loop().block_until_ready()  # compile and capture the graph
    return {"env_loop_steps_per_s": steps / time_jax_windows(env, start, args.repeats, loop)}


def time_control_windows(
    env: QuietWalkEnv,
    start: dict[str, np.ndarray],
    actions: np.ndarray,
    repeats: int,
    control_step: Callable[[wp.array], None],
) -> float:
    """Seconds of ``repeats`` windows of ``control_step(action)`` over ``actions [T, B, 12]``, on Warp alone.

    Every window starts from ``start`` (:meth:`QuietWalkEnv.simulator_state`, the state the env's timed
    rollouts started from), so each one sees the states the env step saw. On CUDA the part of the step
    after writing the action is captured once as a graph and replayed, as ``mujoco_warp``'s own
    benchmarks do.
    """
    with wp.ScopedDevice(env.device):
        targets = [wp.array(a, dtype=float) for a in actions.astype(np.float32)]
        staged = wp.zeros_like(targets[0])
        env.load_simulator_state(start)
        control_step(staged)
        graph = None
        if env.device.is_cuda:
            with wp.ScopedCapture() as capture:
                control_step(staged)
            graph = capture.graph
        elapsed = 0.0
        for _ in range(repeats):
            env.load_simulator_state(start)
            t0 = time.perf_counter()
            for target in targets:
                wp.copy(staged, target)
                if graph is not None:
                    wp.capture_launch(graph)
                else:
                    control_step(staged)
            wp.synchronize_device()
            elapsed += time.perf_counter() - t0
        return elapsed


def measure_raw_physics(
    args: BenchArgs, env: QuietWalkEnv, start: dict[str, np.ndarray], actions: np.ndarray
) -> float:
    """Physics steps/s of bare ``mujoco_warp.step`` on ``env``'s model and worlds (a CUDA graph on GPU).

    The physics limit of the same work: the env's own ``Data`` is stepped with the same actions
    (turned into PD targets by the one-line ``apply_actions`` kernel), but without the foot, reward,
    reset and observation kernels.
    """

    def physics(action: wp.array) -> None:
        env._act(action)
        for _ in range(env.config.sim.substeps):
            mjw.step(env.m, env.d)

    elapsed = time_control_windows(env, start, actions, args.repeats, physics)
    return env.num_envs * len(actions) * args.repeats * env.config.sim.substeps / elapsed


def measure_warp_step(
    args: BenchArgs, env: QuietWalkEnv, start: dict[str, np.ndarray], actions: np.ndarray
) -> float:
    """Env steps/s of the full control step launched from Warp without JAX (a CUDA graph on GPU).

    The same kernels as ``QuietWalkEnv.step`` with the same actions, outside ``wp.jax_callable``: its gap
    to the raw physics is the cost of our kernels, its gap to the JAX-driven step the cost of the
    JAX interface (buffer staging, the callable's launch, XLA's scan).
    """
    with wp.ScopedDevice(env.device):
        outputs = [wp.zeros(shape, dtype=float) for shape in env._output_dims().values()]

    def control_step(action: wp.array) -> None:
        env._control_step(action, *outputs)

    elapsed = time_control_windows(env, start, actions, args.repeats, control_step)
    return env.num_envs * len(actions) * args.repeats / elapsed


def write_results(path: str, args: object, rows: list[dict[str, float]]) -> None:
    """The arguments and rows of a benchmark as JSON, written atomically."""
    write_atomically(
        pathlib.Path(path),
        (json.dumps({"args": dataclasses.asdict(args), "rows": rows}, indent=2) + "\n").encode(),
    )


Column = tuple[str, str, float, str]
"""A printed table column: header, row key, scale applied to the value, format spec (``d``: integer,
``s``: text, left-aligned)."""

COLUMNS: tuple[Column, ...] = (
    ("envs", "num_envs", 1, "d"),
    ("raw phys M/s", "raw_physics_steps_per_s", 1e-6, ".3f"),
    ("raw env k/s", "raw_env_steps_per_s", 1e-3, ".1f"),
    ("scan k/s", "env_steps_per_s", 1e-3, ".1f"),
    ("loop k/s", "env_loop_steps_per_s", 1e-3, ".1f"),
    ("warp k/s", "warp_env_steps_per_s", 1e-3, ".1f"),
    ("scan/raw", "fraction_of_physics", 100, ".1f"),
    ("loop/raw", "loop_fraction_of_physics", 100, ".1f"),
    ("warp/raw", "warp_fraction_of_physics", 100, ".1f"),
    ("build s", "env_build_s", 1, ".1f"),
    ("1st reset s", "first_reset_s", 1, ".1f"),
    ("jit s", "jax_compile_s", 1, ".1f"),
    ("1st roll s", "first_rollout_s", 1, ".2f"),
)


def table_header(columns: tuple[Column, ...]) -> str:
    return " | ".join(header for header, *_ in columns)


def table_row(columns: tuple[Column, ...], row: dict[str, Any]) -> str:
    """One row under ``table_header(columns)``, each cell as wide as its header."""
    cells = []
    for header, key, scale, fmt in columns:
        if fmt == "s":
            cells.append(f"{row[key]:<{len(header)}}")
        else:
            value = int(row[key]) if fmt == "d" else row[key] * scale
            cells.append(f"{value:>{len(header)}{fmt}}")
    return " | ".join(cells)


def main(args: BenchArgs) -> list[dict[str, float]]:
    """Measure every world count; each row is printed, and the JSON rewritten, as soon as it is measured
    (a call cut short by its time limit keeps the rows it finished)."""
    wp.config.quiet = True
    rows = []
    print(f"device: {args.device}, rollout {args.rollout_steps} steps x {args.repeats}, config {args.config}")
    print(table_header(COLUMNS), flush=True)
    for n in args.num_envs:
        env, start, row, actions = measure_env(args, n)
        row.update(measure_env_loop(args, env, start, actions))
        row["warp_env_steps_per_s"] = measure_warp_step(args, env, start, actions)
        physics_steps_per_s = measure_raw_physics(args, env, start, actions)
        row["raw_physics_steps_per_s"] = physics_steps_per_s
        row["raw_env_steps_per_s"] = physics_steps_per_s / env.config.sim.substeps
        row["fraction_of_physics"] = row["env_steps_per_s"] / row["raw_env_steps_per_s"]
        row["loop_fraction_of_physics"] = row["env_loop_steps_per_s"] / row["raw_env_steps_per_s"]
        row["warp_fraction_of_physics"] = row["warp_env_steps_per_s"] / row["raw_env_steps_per_s"]
        rows.append(row)
        print(table_row(COLUMNS, row), flush=True)
        if args.out:
            write_results(args.out, args, rows)
        del env
    print(
        "x/raw in %: env steps/s against bare mujoco_warp.step of the same worlds, same run. scan: the"
        " full JAX-driven env step in a jitted lax.scan; loop: the same step, one jitted call per step"
        " from Python, as training drives it (PPOConfig.rollout host_loop); warp: the same control step"
        " launched from Warp without JAX"
    )
    return rows


if __name__ == "__main__":
    main(tyro.cli(BenchArgs))
