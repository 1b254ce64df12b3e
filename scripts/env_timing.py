"""The timings of ``bench_env.py`` (and the env column of ``bench_train.py``): the same control step of
the same worlds driven four ways, every window started from the same state (module docstring of
``bench_env.py``).

Imported by the benchmark scripts only after their arguments are checked: it loads JAX, Warp and the
simulator.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
import mujoco_warp as mjw
import numpy as np
import warp as wp

from configs import get_env_config
from configs.physics import parse_setting
from qw_warp.sim.env import QuietWalkEnv


@dataclasses.dataclass(frozen=True)
class TimingPlan:
    """What every timed column measures: the env variant and physics setting, on which device, with
    rollouts of how many control steps, repeated how often (``bench_env.py`` and ``bench_train.py``
    build it from their arguments)."""

    device: Literal["cuda", "cpu"]
    config: Literal["quiet", "baseline", "ablation"]
    setting: str
    rollout_steps: int
    repeats: int


def measure_env(
    plan: TimingPlan, num_envs: int
) -> tuple[QuietWalkEnv, dict[str, np.ndarray], dict[str, float], np.ndarray]:
    """Build, reset, compile and time the jitted ``lax.scan`` rollout of the full env step.

    Every timed rollout starts from the state after the first (untimed, graph-capturing) one, which is
    returned so that the other columns' windows start from it too: all columns step the same states
    with the same actions (on the GPU the solver's iteration count, and so its cost, depends on the
    state).
    """
    env_config = dataclasses.replace(get_env_config(plan.config), sim=parse_setting(plan.setting))
    t0 = time.perf_counter()
    env = QuietWalkEnv(env_config, num_envs=num_envs, device=plan.device, seed=0)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.reset()
    first_reset_s = time.perf_counter() - t0

    actions = 0.3 * jax.random.normal(jax.random.PRNGKey(0), (plan.rollout_steps, num_envs, env.num_actions))
    t0 = time.perf_counter()
    compiled = jax.jit(scan_rollout(env)).lower(actions).compile()
    jax_compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    compiled(actions).block_until_ready()  # first call: CUDA graph capture
    first_rollout_s = time.perf_counter() - t0
    start = env.simulator_state()
    env_time = time_jax_windows(env, start, plan.repeats, lambda: compiled(actions))
    return (
        env,
        start,
        {
            "num_envs": num_envs,
            "env_steps_per_s": num_envs * plan.rollout_steps * plan.repeats / env_time,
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
    plan: TimingPlan, env: QuietWalkEnv, start: dict[str, np.ndarray], actions: np.ndarray
) -> dict[str, float]:
    """Env steps/s of the same JAX env step called from a Python loop, one jitted call per step, as
    ``PPOConfig.rollout = "host_loop"`` drives it in training.

    On an H200 (docs/BENCHMARKS.md, 2026-12-16) this ran at twice the speed of the ``lax.scan``, and a
    fully unrolled scan no faster than the rolled one: the cost lies in calling the Warp callable from
    inside one XLA program, not in XLA's while loop.
    """
    steps = plan.rollout_steps * plan.repeats * env.num_envs
    device_actions = jnp.asarray(actions)
    per_step = [device_actions[t] for t in range(len(actions))]
    step = jax.jit(lambda action: env.step(action).reward.sum())

    def loop() -> jax.Array:
        totals = [step(action) for action in per_step]
        return totals[-1]

    env.load_simulator_state(start)
    loop().block_until_ready()  # compile and capture the graph
    return {"env_loop_steps_per_s": steps / time_jax_windows(env, start, plan.repeats, loop)}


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
    plan: TimingPlan, env: QuietWalkEnv, start: dict[str, np.ndarray], actions: np.ndarray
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

    elapsed = time_control_windows(env, start, actions, plan.repeats, physics)
    return env.num_envs * len(actions) * plan.repeats * env.config.sim.substeps / elapsed


def measure_warp_step(
    plan: TimingPlan, env: QuietWalkEnv, start: dict[str, np.ndarray], actions: np.ndarray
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

    elapsed = time_control_windows(env, start, actions, plan.repeats, control_step)
    return env.num_envs * len(actions) * plan.repeats / elapsed


def measure_columns(plan: TimingPlan, num_envs: int) -> dict[str, float]:
    """Every column of ``bench_env.py``'s table for ``num_envs`` worlds."""
    env, start, row, actions = measure_env(plan, num_envs)
    row.update(measure_env_loop(plan, env, start, actions))
    row["warp_env_steps_per_s"] = measure_warp_step(plan, env, start, actions)
    physics_steps_per_s = measure_raw_physics(plan, env, start, actions)
    row["raw_physics_steps_per_s"] = physics_steps_per_s
    row["raw_env_steps_per_s"] = physics_steps_per_s / env.config.sim.substeps
    row["fraction_of_physics"] = row["env_steps_per_s"] / row["raw_env_steps_per_s"]
    row["loop_fraction_of_physics"] = row["env_loop_steps_per_s"] / row["raw_env_steps_per_s"]
    row["warp_fraction_of_physics"] = row["warp_env_steps_per_s"] / row["raw_env_steps_per_s"]
    return row
