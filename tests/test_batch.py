"""Several runs in one process (``train_warp.py --runs``): a run in the batch is the run alone, every run
keeps its own folder that the other scripts read, and a killed batch resumes every run.

The tolerance of "the run alone": the batch's learners are one ``jax.vmap`` over the run axis, whose
float32 matrix products round differently for two runs than for one (by an ulp or two, about 1e-7 of
a parameter), so the first rollout's actions, and from them the physics, differ at that level. Over
three iterations of 24 control steps the physics amplifies it to at most about 1e-5 of a logged figure;
the parameters stay within 2e-7. The tests allow ten times that: 1e-4 of every figure (1e-6 absolute
near zero) and 2e-6 of a parameter. A mistake in the keying is no rounding error: a world given another
run's seed or another index moves the figures by whole percents.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from script_runs import SCRIPTS, run

TRAIN = SCRIPTS / "train_warp.py"
SMALL = ["--device", "cpu", "--num-envs", "8", "--no-progress"]
RUNS = ["quiet:0", "ablation:1"]
ALONE = {
    "quiet_s0": ["--config", "quiet", "--seed", "0"],
    "ablation_s1": ["--config", "ablation", "--seed", "1"],
}
ITERATIONS = 3


def metrics(run_dir: pathlib.Path) -> list[dict[str, float]]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def params(checkpoints: pathlib.Path, run_index: int = 0, step: int | None = None) -> dict[str, np.ndarray]:
    """The policy parameters of run ``run_index`` in the checkpoint ``step`` (default: the newest)."""
    from configs.ppo import PPOConfig
    from qw_warp.agents.networks import make_actor_critic
    from qw_warp.training.checkpoint import Checkpointer

    policy = Checkpointer(checkpoints).restore_policy(make_actor_critic(PPOConfig(), 12), step, run=run_index)
    leaves = jax.tree_util.tree_flatten_with_path(policy.params)[0]
    return {jax.tree_util.keystr(path): np.asarray(leaf) for path, leaf in leaves}


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """The batch of :data:`RUNS` and each run alone, ``ITERATIONS`` iterations of 8 worlds each."""
    folder = tmp_path_factory.mktemp("batch")
    common = [*SMALL, "--iterations", str(ITERATIONS), "--checkpoint-every", "1"]
    batch = run(TRAIN, "--runs", *RUNS, *common, "--out", "batch", cwd=folder)
    assert batch.returncode == 0, batch.stderr[-3000:]
    assert f"done: iteration {ITERATIONS}, {ITERATIONS * 8 * 24} env steps per run (2 runs)" in batch.stdout
    for name, flags in ALONE.items():
        alone = run(TRAIN, *flags, *common, "--out", name, cwd=folder)
        assert alone.returncode == 0, alone.stderr[-3000:]
    return folder


def test_a_run_in_the_batch_is_the_run_alone(trained: pathlib.Path) -> None:
    batch = trained / "batch"
    assert json.loads((batch / "batch.json").read_text())["runs"] == list(ALONE)
    for index, name in enumerate(ALONE):
        together, alone = metrics(batch / name), metrics(trained / name)
        assert [m["iteration"] for m in together] == [m["iteration"] for m in alone] == [1, 2, 3]
        for in_batch, by_itself in zip(together, alone, strict=True):
            for key, value in by_itself.items():
                if key.startswith(("time/", "perf/")) or value is None:
                    continue
                assert in_batch[key] == pytest.approx(value, rel=1e-4, abs=1e-6), (
                    name,
                    in_batch["iteration"],
                    key,
                )
        ours, theirs = params(batch / "checkpoints", index), params(trained / name / "checkpoints")
        for key in theirs:
            np.testing.assert_allclose(ours[key], theirs[key], rtol=0, atol=2e-6, err_msg=f"{name} {key}")
        # Its own folder, read as a single run's: config, TensorBoard, the exported policy.
        config = json.loads((batch / name / "config.json").read_text())
        assert (config["config"], config["seed"]) == (name.split("_s")[0], int(name[-1]))
        assert config == json.loads((trained / name / "config.json").read_text())
        assert list((batch / name / "tb").glob("events.out.tfevents.*"))
        policy = json.loads((batch / name / "policy.json").read_text())
        assert policy["training"] == {**json.loads((trained / name / "policy.json").read_text())["training"]}
        assert not (batch / name / "checkpoints").exists()  # the batch holds them
    # The runs differ: the quiet run prices the corners with K ~ U[0, 1], the ablation K = 1.
    assert (
        metrics(batch / "quiet_s0")[0]["command/k_mean"]
        != metrics(batch / "ablation_s1")[0]["command/k_mean"]
    )


def test_the_scripts_read_a_run_of_the_batch(trained: pathlib.Path) -> None:
    run_dir = trained / "batch" / "ablation_s1"
    before = (run_dir / "policy.onnx").read_bytes()
    exported = run(SCRIPTS / "export_onnx.py", run_dir, cwd=trained)
    assert exported.returncode == 0, exported.stderr[-3000:]
    assert (run_dir / "policy.onnx").read_bytes() == before  # the same checkpoint, the same graph
    shipped = run(SCRIPTS / "ship_policy.py", run_dir, trained / "shipped", cwd=trained)
    assert shipped.returncode == 0, shipped.stderr[-3000:]
    card = (trained / "shipped" / "MODEL_CARD.md").read_text()
    assert "ablation" in card and f"env steps {ITERATIONS * 8 * 24}" in card


def test_a_killed_batch_resumes_every_run(trained: pathlib.Path) -> None:
    """Killed with SIGKILL once its second checkpoint is written, the batch resumes every run from its
    newest complete checkpoint and ends where the uninterrupted batch ended."""
    folder = trained / "killed"
    folder.mkdir()
    command = [sys.executable, str(TRAIN), "--runs", *RUNS, *SMALL, "--iterations", "100"]
    command += ["--checkpoint-every", "1", "--no-export", "--out", "batch"]
    process = subprocess.Popen(
        command, cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=os.environ
    )
    manifest = folder / "batch" / "checkpoints" / "2" / "checksums.json"
    deadline = time.monotonic() + 300
    while not manifest.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert manifest.exists(), process.stderr.read().decode()[-3000:] if process.stderr else ""
    assert not (manifest.parent.parent / "3" / "checksums.json").exists()  # killed within iteration 3
    resumed = run(
        TRAIN, "--resume", "--out", "batch", "--iterations", str(ITERATIONS), "--no-progress", cwd=folder
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    for index, name in enumerate(ALONE):
        assert [m["iteration"] for m in metrics(folder / "batch" / name)] == [1, 2, 3]
        ours, straight = (
            params(folder / "batch" / "checkpoints", index),
            params(trained / "batch" / "checkpoints", index),
        )
        for key in straight:
            np.testing.assert_allclose(
                ours[key], straight[key], rtol=1e-5, atol=1e-6, err_msg=f"{name} {key}"
            )
    refused = run(TRAIN, "--resume", "--out", "batch", "--runs", "quiet:0", "baseline:1", cwd=folder)
    assert refused.returncode == 2 and "differs from the runs of the batch" in refused.stderr


def test_the_memory_formula_is_what_a_batch_allocates() -> None:
    """``fixed + per_world x R N`` from envs of one and two worlds equals the buffers of a batch of two
    runs of three worlds (every Warp array, counted once)."""
    from configs import get_env_config
    from configs.train import TrainConfig
    from qw_warp.kernels.rewards import REWARD_TERMS
    from qw_warp.sim.env import INFO_FIELDS, QuietWalkEnv
    from qw_warp.training.memory import batch_bytes, env_buffer_bytes

    config = TrainConfig(device="cpu", num_envs=3)
    batch = QuietWalkEnv(
        [get_env_config("quiet"), get_env_config("ablation")], num_envs=3, device="cpu", seed=[0, 1]
    )
    need = batch_bytes(config, num_runs=2)
    assert need["worlds"] == 6
    assert env_buffer_bytes(batch) == need["simulator_fixed"] + 6 * need["simulator_per_world"]
    assert need["simulator_per_world"] > 50_000  # MuJoCo Warp's per-world data, the constraint rows most
    # A transition: history, privileged, base velocity, action and mean, value, reward, done, timeout,
    # the reward terms and info; its minibatch copy: the first six, advantage and return.
    history = config.env.observations.history_length * batch.num_obs
    transition = history + batch.num_privileged + 3 + 2 * 12 + 4 + len(REWARD_TERMS) + len(INFO_FIELDS)
    minibatch = history + batch.num_privileged + 3 + 2 * 12 + 3
    assert need["rollout_per_world"] == config.ppo.num_steps * 4 * (transition + minibatch)
