"""Data-parallel training gives the one-device result: PPO under shard_map, the split Warp env, the CLI.

The PPO test runs in a subprocess with two host devices (``--xla_force_host_platform_device_count``
must be set before JAX starts); the CLI tests run ``scripts/train_warp.py --num-gpus 2`` as two CPU
processes talking through gloo.

What "equal" means: one iteration on two devices computes what one device computes, except for the
rounding of sums split in two (about 1e-7 relative in the rollout statistics). Twenty Adam steps per
iteration magnify that in parameters whose gradient nearly cancels (Adam divides by its magnitude),
and a later rollout from slightly different parameters drifts through the contact dynamics; the CLI
test therefore compares each parameter tensor to 1e-3 of its largest entry after two short iterations,
and the first rollout's statistics to 1e-5.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from test_train_cli import OPEN_GATE, TRAIN, _params, error_line, run

from configs.env import NoisePenaltyConfig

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
    from qw_warp.agents.ppo import HostLoopIteration, make_sharded_train_iteration, make_train_iteration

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
    state, env_state = point_mass.fresh_learner(config, 16)
    mesh = jax.sharding.Mesh(np.array(jax.devices()), ("worlds",))
    one = jax.jit(make_train_iteration(point_mass.step, config))
    two = jax.jit(make_sharded_train_iteration(point_mass.step, config, mesh))
    two_host_loop = HostLoopIteration(point_mass.step, config, mesh)
    results = []
    for iteration in (one, two, two_host_loop):
        train, env, metrics = state, env_state, []
        for _ in range(2):
            train, env, step_metrics = iteration(train, env)
            metrics.append(step_metrics)
        results.append(jax.device_get((train, env, metrics)))
    flat_1 = jax.tree_util.tree_flatten_with_path(results[0])[0]
    for sharded in results[1:]:
        for (path, a), b in zip(flat_1, jax.tree.leaves(sharded), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=jax.tree_util.keystr(path))
    train_2, _, metrics_2 = results[1]
    assert sum(float(m["episodes"][0]) for m in metrics_2) > 0  # resets drew from the per-world streams
    assert int(train_2.iteration[0]) == 2 and float(train_2.env_steps[0]) == 2 * 16 * config.num_steps
    print("two shards equal one, scan and host loop")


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
    from qw_warp.sim.env import QuietWalkEnv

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


SMALL = [
    "--device", "cpu", "--num-envs", "8", "--ppo.num-steps", "8", "--checkpoint-every", "1",
    "--no-progress", "--no-export",
]  # fmt: skip


def _assert_close_params(run_a: pathlib.Path, run_b: pathlib.Path, step: int) -> None:
    a, b = _params(run_a, step), _params(run_b, step)
    assert a.keys() == b.keys()
    for name in a:
        scale = np.max(np.abs(a[name]))
        assert np.max(np.abs(a[name] - b[name])) <= 1e-3 * scale, (step, name)


def _metrics(run_dir: pathlib.Path) -> list[dict[str, float]]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_two_processes_train_like_one_and_resume_across_process_counts(tmp_path: pathlib.Path) -> None:
    # One process for an iteration, then resumed on two (the checkpoint holds every world) ...
    one = tmp_path / "one"
    result = run(TRAIN, *SMALL, *OPEN_GATE, "--iterations", "1", "--out", one, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    resume = ["--resume", "--iterations", "2", "--no-progress", "--num-gpus", "2", "--out", one]
    result = run(TRAIN, *resume, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "8 envs on 2 x cpu" in result.stdout and "done: iteration 2, 128 env steps" in result.stdout
    # ... against two CPU processes of 4 worlds each from the start.
    two = tmp_path / "two"
    result = run(
        TRAIN, *SMALL, *OPEN_GATE, "--num-gpus", "2", "--iterations", "2", "--out", two, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]

    # One run folder written by process 0 alone: a checkpoint per iteration, one metrics line each.
    assert sorted(p.name for p in (two / "checkpoints").iterdir() if p.name.isdigit()) == ["1", "2"]
    assert len(list((two / "tb").glob("events.out.tfevents.*"))) == 1
    sessions = [json.loads(line) for line in (one / "sessions.jsonl").read_text().splitlines()]
    assert [s["num_processes"] for s in sessions] == [1, 2]
    logged = {run_dir.name: _metrics(run_dir) for run_dir in (one, two)}
    for lines in logged.values():
        assert [line["iteration"] for line in lines] == [1, 2]
        assert [line["env_steps"] for line in lines] == [64, 128]
    # The first rollout on one process and on two: the same statistics, the same update.
    for name, value in logged["one"][0].items():
        if name.startswith(("reward/", "learner/", "episode/", "command/")) and value is not None:
            np.testing.assert_allclose(logged["two"][0][name], value, rtol=1e-5, atol=1e-7, err_msg=name)
    _assert_close_params(one, two, step=1)
    _assert_close_params(one, two, step=2)
    # The K curriculum (its gate open) rose after each iteration; process 0 saved the level, and the
    # run resumed on two processes went on from it.
    for run_dir in (one, two):
        step = NoisePenaltyConfig().k_curriculum_step
        assert [line["command/k_level"] for line in logged[run_dir.name]] == pytest.approx([0.0, step])
        saved = json.loads((run_dir / "checkpoints" / "2" / "metadata" / "metadata").read_text())
        assert saved["k_level"] == pytest.approx([2 * step])


def test_a_batch_on_two_processes_trains_like_one(tmp_path: pathlib.Path) -> None:
    """Two runs on two CPU processes (each holding 4 worlds of each run) and on one: the same per-run
    logs and parameters, a batch checkpoint in run-major order that the one-process batch resumes."""
    batch = ["--runs", "quiet:0", "baseline:1"]
    one, two = tmp_path / "one", tmp_path / "two"
    result = run(TRAIN, *SMALL, *batch, "--iterations", "2", "--out", one, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    result = run(TRAIN, *SMALL, *batch, "--num-gpus", "2", "--iterations", "1", "--out", two, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "8 envs per run on 2 x cpu" in result.stdout
    result = run(TRAIN, "--resume", "--iterations", "2", "--no-progress", "--out", two, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    for name in ("quiet_s0", "baseline_s1"):
        first_one, first_two = _metrics(one / name)[0], _metrics(two / name)[0]
        for key, value in first_one.items():
            if key.startswith(("reward/", "learner/", "episode/", "command/")) and value is not None:
                np.testing.assert_allclose(
                    first_two[key], value, rtol=1e-5, atol=1e-7, err_msg=f"{name} {key}"
                )
    for index in range(2):
        for step in (1, 2):
            a = _batch_params(one / "checkpoints", index, step)
            b = _batch_params(two / "checkpoints", index, step)
            for key in a:
                assert np.max(np.abs(a[key] - b[key])) <= 1e-3 * np.max(np.abs(a[key])), (index, step, key)


def _batch_params(checkpoints: pathlib.Path, run_index: int, step: int) -> dict[str, np.ndarray]:
    import jax

    from configs.ppo import PPOConfig
    from qw_warp.agents.networks import make_actor_critic
    from qw_warp.training.checkpoint import Checkpointer

    policy = Checkpointer(checkpoints).restore_policy(make_actor_critic(PPOConfig(), 12), step, run=run_index)
    leaves = jax.tree_util.tree_flatten_with_path(policy.params)[0]
    return {jax.tree_util.keystr(path): np.asarray(leaf) for path, leaf in leaves}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--num-envs", "7"], "--num-envs 7 must be a multiple of the number of processes (2)"),
        (["--num-processes", "4"], "needs --coordinator HOST:PORT"),
        (["--coordinator", "nowhere"], "is not HOST:PORT"),
    ],
)
def test_invalid_cluster_is_one_line_and_writes_nothing(
    tmp_path: pathlib.Path, args: list[str], message: str
) -> None:
    out = tmp_path / "run"
    result = run(
        TRAIN, "--device", "cpu", "--num-envs", "8", "--num-gpus", "2", "--out", out, *args, cwd=tmp_path
    )
    assert message in error_line(result)
    assert not out.exists()


def test_a_failing_worker_stops_the_run_with_one_line(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "run"
    result = run(TRAIN, *SMALL, "--device", "cuda", "--num-gpus", "2", "--out", out, cwd=tmp_path)
    assert "--device cuda was requested" in error_line(result)
    assert not out.exists()


if __name__ == "__main__":
    compare_two_shards_with_one()
