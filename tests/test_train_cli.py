"""End to end: scripts/train_warp.py on the CPU: run, checkpoint, logs, export, resume, bad input."""

from __future__ import annotations

import ast
import base64
import json
import pathlib

import numpy as np
import onnxruntime
import pytest
from script_runs import SCRIPTS, error_line, run

from configs.env import NoisePenaltyConfig
from qw_warp.training.train import touchdown_text

TRAIN = SCRIPTS / "train_warp.py"
EXPORT = SCRIPTS / "export_onnx.py"
SMALL = ["--device", "cpu", "--num-envs", "8", "--no-progress"]
OPEN_GATE = [  # the K curriculum on, its gate always open, episodes short enough to resample K each iteration
    "--env.noise-penalty.k-curriculum",
    "--env.noise-penalty.k-curriculum-tracking",
    "0",
    "--env.noise-penalty.k-curriculum-fall-rate",
    "1",
    "--env.termination.episode-length-s",
    "0.2",
]


def test_absent_cuda_is_one_line_and_writes_nothing(tmp_path: pathlib.Path) -> None:
    """On a machine without CUDA (every other bad input: tests/test_bad_inputs.py)."""
    result = run(TRAIN, "--device", "cuda", "--num-envs", "8", "--out", "run", cwd=tmp_path)
    assert "--device cuda was requested" in error_line(result)
    assert not any(tmp_path.iterdir())


def _params(run_dir: pathlib.Path, step: int | None = None) -> dict[str, np.ndarray]:
    """The policy parameters of checkpoint ``step`` (default: the newest) of a run."""
    from configs.ppo import PPOConfig  # noqa: F401  (import check: the package is installed)
    from qw_warp.agents.networks import make_actor_critic
    from qw_warp.training.checkpoint import Checkpointer
    from qw_warp.training.train import load_config

    config = load_config(run_dir)
    policy = Checkpointer(run_dir / "checkpoints").restore_policy(make_actor_critic(config.ppo, 12), step)
    import jax

    leaves = jax.tree_util.tree_flatten_with_path(policy.params)[0]
    return {jax.tree_util.keystr(path): np.asarray(leaf) for path, leaf in leaves}


def _pretend_saved_on_cuda(step_dir: pathlib.Path) -> None:
    """Mark the checkpoint's arrays as device arrays saved from ``cuda:0`` (and its manifest to match).

    The trainer now saves host arrays, which record no device; this is how the checkpoints of the
    one-process trainer before it (device arrays) look when written on a GPU.
    """
    from qw_warp.training.checkpoint import MANIFEST, _checksums

    metadata_file = step_dir / "state" / "_METADATA"
    metadata = json.loads(metadata_file.read_text())
    arrays = [
        key
        for key, leaf in metadata["tree_metadata"].items()
        if leaf["value_metadata"]["value_type"] == "np.ndarray"
    ]
    assert arrays
    for key in arrays:
        metadata["tree_metadata"][key]["value_metadata"]["value_type"] = "jax.Array"
    metadata_file.write_text(json.dumps(metadata))
    on_cuda = json.dumps({"sharding_type": "SingleDeviceSharding", "device_str": "cuda:0"})
    paths = [".".join(map(str, ast.literal_eval(key))) for key in arrays]  # key: "('train', 'params', ...)"
    shardings = {base64.b64encode(path.encode()).decode(): on_cuda for path in paths}
    (step_dir / "state" / "_sharding").write_text(json.dumps(shardings))
    (step_dir / MANIFEST).write_text(json.dumps(_checksums(step_dir)))


def test_train_checkpoint_export_resume_and_corruption(tmp_path: pathlib.Path) -> None:
    run_dir = tmp_path / "run"
    first = run(TRAIN, *SMALL, *OPEN_GATE, "--iterations", "2", "--out", run_dir, cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "done: iteration 2, 384 env steps" in first.stdout
    assert "return nan" not in first.stdout and "return none ended yet" not in first.stdout  # 0.2 s episodes

    config = json.loads((run_dir / "config.json").read_text())
    assert config["num_envs"] == 8 and config["env"]["noise_penalty"]["k_mode"] == "uniform"
    assert (run_dir / "checkpoints" / "2").is_dir()
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))

    # The exported policy runs in onnxruntime with the documented layout.
    metadata = json.loads((run_dir / "policy.json").read_text())
    assert metadata["joint_names"][0] == "left_hip_pitch_joint" and len(metadata["joint_names"]) == 12
    assert metadata["control_rate_hz"] == 50 and metadata["pd_rate_hz"] == 200
    assert metadata["onnx"]["max_abs_error_vs_jax"] <= 1e-5
    assert metadata["command_layout"][-1].startswith("K")
    session = onnxruntime.InferenceSession(str(run_dir / "policy.onnx"), providers=["CPUExecutionProvider"])
    history = np.zeros((3, metadata["history_length"], sum(t["size"] for t in metadata["observation_terms"])))
    actions, velocity = session.run(None, {"history": history.astype(np.float32)})
    assert actions.shape == (3, 12) and velocity.shape == (3, 3)
    # The commands (the last 5 values) bypass the running normaliser (PPOConfig.normalize_commands).
    from qw_warp.policy.jax_policy import load_policy

    weights = load_policy(run_dir).weights
    np.testing.assert_array_equal(weights["normalizer.mean"][-5:], 0.0)
    assert np.all(weights["normalizer.mean"][:-5] != 0.0)

    # A fresh run must not overwrite it.
    again = run(TRAIN, *SMALL, "--iterations", "2", "--out", run_dir, cwd=tmp_path)
    assert "already holds a run" in error_line(again)

    # As if written on a GPU as device arrays (orbax records their device): resume and export on the CPU.
    _pretend_saved_on_cuda(run_dir / "checkpoints" / "2")

    # Resume: continues at iteration 2 with the same counters, and equals an uninterrupted run.
    resumed = run(TRAIN, "--resume", "--out", run_dir, "--iterations", "3", "--no-progress", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "done: iteration 3, 576 env steps" in resumed.stdout
    logged = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [line["iteration"] for line in logged] == [1, 2, 3]
    assert [line["env_steps"] for line in logged] == [192, 384, 576]
    # The K curriculum, its gate open, rose one step per iteration, over the resume too.
    step = NoisePenaltyConfig().k_curriculum_step
    assert [line["command/k_level"] for line in logged] == pytest.approx([0.0, step, 2 * step])
    times = [line["time/train_s"] for line in logged]
    assert 0 < times[0] < times[1] < times[2]  # cumulative over the two invocations
    shipped = run(SCRIPTS / "ship_policy.py", run_dir, tmp_path / "ship", cwd=tmp_path)
    assert shipped.returncode == 0, shipped.stderr[-3000:]
    card = (tmp_path / "ship" / "MODEL_CARD.md").read_text()
    assert "PPO iterations 3, env steps 576, 8 worlds" in card and "2 invocation(s)" in card
    assert (tmp_path / "ship" / "policy.onnx").read_bytes() == (run_dir / "policy.onnx").read_bytes()
    straight_dir = tmp_path / "straight"
    straight = run(
        TRAIN, *SMALL, *OPEN_GATE, "--iterations", "3", "--no-export", "--out", straight_dir, cwd=tmp_path
    )
    assert straight.returncode == 0, straight.stderr[-3000:]
    resumed_params, straight_params = _params(run_dir), _params(straight_dir)
    assert resumed_params.keys() == straight_params.keys()
    for name in resumed_params:
        np.testing.assert_allclose(
            resumed_params[name], straight_params[name], rtol=1e-5, atol=1e-6, err_msg=name
        )

    # A truncated checkpoint is a clear error, for resume and for export alike.
    latest = run_dir / "checkpoints" / "3" / "state"
    victim = max((p for p in latest.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 3])
    broken = run(TRAIN, "--resume", "--out", run_dir, "--iterations", "4", "--no-progress", cwd=tmp_path)
    assert "checkpoint" in error_line(broken)
    broken_export = run(EXPORT, run_dir, cwd=tmp_path)
    assert "checkpoint" in error_line(broken_export)


def test_time_limit_stops_with_a_checkpoint(tmp_path: pathlib.Path) -> None:
    run_dir = tmp_path / "run"
    result = run(
        TRAIN,
        *SMALL,
        "--iterations",
        "50",
        "--max-minutes",
        "1e-4",
        "--no-export",
        "--out",
        run_dir,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "done: iteration 1, 192 env steps" in result.stdout
    assert (run_dir / "checkpoints" / "1" / "checksums.json").is_file()
    (logged,) = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    # The log line gives the latest finished episodes' return, and says so when none has ended yet.
    if logged["episode/count"] == 0:
        assert "return none ended yet" in result.stdout
    else:
        assert f"return {logged['episode/return']:.2f}" in result.stdout
    touchdown = [logged[f"feet/touchdown_velocity_{side}"] for side in ("left", "right")]
    assert f"td {touchdown_text(touchdown)} |" in result.stdout
    (session,) = [json.loads(line) for line in (run_dir / "sessions.jsonl").read_text().splitlines()]
    assert session["start_iteration"] == 0 and session["end_iteration"] == 1 and session["device"]
    assert session["wall_s"] > session["compile_s"] + session["train_s"]


def test_host_loop_and_scan_rollouts_train_the_same_policy(tmp_path: pathlib.Path) -> None:
    """``--ppo.rollout``: on the Warp env (side effects, resets, the K curriculum) both rollouts take
    the same steps and make the same update, Eq. 12's scale ramped over the two iterations in both."""
    runs = {}
    ramp = ("--env.noise-penalty.scale-ramp-iterations", "2")
    for rollout in ("host_loop", "scan"):
        runs[rollout] = tmp_path / rollout
        args = ("--ppo.rollout", rollout, "--iterations", "2", "--no-export", "--out", runs[rollout])
        result = run(TRAIN, *SMALL, *OPEN_GATE, *ramp, *args, cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-3000:]
        logged = [json.loads(line) for line in (runs[rollout] / "metrics.jsonl").read_text().splitlines()]
        assert [line["reward/noise_penalty_fraction"] for line in logged] == [0.5, 1.0]
    host_loop, scan = _params(runs["host_loop"]), _params(runs["scan"])
    assert host_loop.keys() == scan.keys()
    for name, value in host_loop.items():
        np.testing.assert_allclose(value, scan[name], rtol=1e-5, atol=1e-6, err_msg=name)


def test_touchdown_text_says_when_nothing_landed() -> None:
    nan = float("nan")
    assert touchdown_text([0.312, 0.2849]) == "0.31/0.28 m/s"
    assert touchdown_text([0.312, nan]) == "0.31/nan m/s"  # one foot landed: the other is shown as missing
    assert touchdown_text([nan, nan]) == "none landed"
