"""Sim-to-sim: the C MuJoCo runner builds the same observation as the Warp env and runs a policy."""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest
from conftest import quiet_test_config

from configs.env import GaitConfig
from configs.ppo import PPOConfig
from qw_warp.agents.networks import make_actor_critic
from qw_warp.agents.normalizer import init_normalizer
from qw_warp.env import QuietWalkEnv
from qw_warp.export import policy_to_onnx, write_policy
from qw_warp.sim2sim import PolicyRunner, run_sim2sim


def write_untrained_policy(folder) -> None:
    """A small untrained ``quiet`` policy for the test env, exported into ``folder``."""
    env = QuietWalkEnv(quiet_test_config(), num_envs=1, device="cpu")
    networks = make_actor_critic(PPOConfig(encoder_hidden=(16,), actor_hidden=(16,), critic_hidden=(16,)), 12)
    params = networks.init(jax.random.PRNGKey(1), env.history_length, env.num_obs, env.num_privileged)
    model = policy_to_onnx(networks, params, init_normalizer(env.num_obs), env.history_length, env.num_obs)
    write_policy(folder, model, {**env.deployment_metadata(), "training": {"config": "quiet"}})


@pytest.mark.parametrize("gait_clock", [False, True])
def test_runner_observation_equals_the_env_observation(tmp_path, gait_clock: bool) -> None:
    config = quiet_test_config(gait=GaitConfig(clock=gait_clock, period_s=0.7))
    env = QuietWalkEnv(config, num_envs=3, device="cpu", seed=4)
    env.reset()
    actions = 0.5 * jax.random.normal(jax.random.PRNGKey(0), (3, 12))
    for _ in range(3):
        out = env.step(actions)
    assert env.num_obs == 47 + 2 * gait_clock
    networks = make_actor_critic(PPOConfig(encoder_hidden=(16,), actor_hidden=(16,), critic_hidden=(16,)), 12)
    params = networks.init(jax.random.PRNGKey(1), env.history_length, env.num_obs, env.num_privileged)
    model = policy_to_onnx(networks, params, init_normalizer(env.num_obs), env.history_length, env.num_obs)
    metadata = {**env.deployment_metadata(), "training": {"config": "quiet"}}
    write_policy(tmp_path, model, metadata)

    runner = PolicyRunner(tmp_path, env.mj_model)
    data = mujoco.MjData(env.mj_model)
    qpos, qvel = env.d.qpos.numpy(), env.d.qvel.numpy()
    for w in range(3):
        data.qpos[:], data.qvel[:] = qpos[w], qvel[w]
        runner.last_action = env.action.numpy()[w]
        runner.history = None
        runner.episode_step = int(env.episode_step.numpy()[w])
        obs = runner.observe(data, env.command.numpy()[w])
        np.testing.assert_allclose(obs, np.asarray(out.obs)[w], rtol=1e-5, atol=1e-5)

    # The whole loop runs and reports the metrics (an untrained policy falls; that is not the point).
    result = run_sim2sim(tmp_path, vx=0.4, k=1.0, seconds=1.0, warmup_s=0.2).summary()
    assert set(result) >= {"left", "right", "fell", "actual_vx"}
    assert result["seconds"] > 0.0


def test_video_of_the_walk_with_the_visual_meshes(tmp_path) -> None:
    import os

    import pytest
    from PIL import Image

    from qw_warp.errors import ConfigError

    if os.environ.get("MUJOCO_GL") is None:
        pytest.skip("set MUJOCO_GL=egl (or osmesa) to test offscreen rendering")
    write_untrained_policy(tmp_path)
    video = tmp_path / "walk.gif"
    try:
        run_sim2sim(tmp_path, vx=0.4, k=1.0, seconds=0.4, warmup_s=0.0, video=video)
    except ConfigError as err:
        pytest.skip(str(err))
    frames = Image.open(video)
    assert frames.n_frames == 10 and frames.size == (480, 360) and frames.info["duration"] == 40

    # A smaller, slower video: every 4th control step (12.5 frames/s, 80 ms each) at 240 x 180.
    run_sim2sim(
        tmp_path, vx=0.4, k=1.0, seconds=0.4, warmup_s=0.0, video=video, video_fps=12.5, video_size=(240, 180)
    )
    frames = Image.open(video)
    assert frames.n_frames == 5 and frames.size == (240, 180) and frames.info["duration"] == 80


def test_video_settings_out_of_range_are_refused_before_anything_runs(tmp_path) -> None:
    import pytest

    from qw_warp.errors import ConfigError

    write_untrained_policy(tmp_path)
    for fps, size, message in (
        (0.0, (480, 360), "fps"),
        (100.0, (480, 360), "fps"),
        (25.0, (8, 360), "too small"),
    ):
        with pytest.raises(ConfigError, match=message):
            run_sim2sim(
                tmp_path, vx=0.4, k=1.0, seconds=0.4, video=tmp_path / "w.gif", video_fps=fps, video_size=size
            )
    assert not (tmp_path / "w.gif").exists()


def _summary(left: float, right: float, fell: bool = False) -> dict:
    foot = lambda td: {"touchdown_velocity_mean": td}  # noqa: E731
    return {"fell": fell, "left": foot(left), "right": foot(right)}


def test_sim2sim_check_is_within_25_percent_per_foot_and_no_fall() -> None:
    from qw_warp.metrics import compare_with_evaluation, evaluation_label

    warp = {side: {"touchdown_velocity": {"mean": 0.5}} for side in ("left", "right")}
    close = compare_with_evaluation(_summary(0.6, 0.4), warp)  # +20 %, -20 %
    assert close["passed"] and close["relative_touchdown_velocity"]["left"] == pytest.approx(0.2)
    assert not compare_with_evaluation(_summary(0.64, 0.5), warp)["passed"]  # +28 % on the left
    assert not compare_with_evaluation(_summary(0.5, 0.5, fell=True), warp)["passed"]
    assert not compare_with_evaluation(_summary(float("nan"), 0.5), warp)["passed"]  # no touchdown
    uniform = {"training": {"config": "quiet"}, "env_config": {"noise_penalty": {"k_mode": "uniform"}}}
    fixed = {"training": {"config": "ablation"}, "env_config": {"noise_penalty": {"k_mode": "fixed"}}}
    assert evaluation_label(uniform, 1.0) == "quiet K=1" and evaluation_label(uniform, 0.25) == "quiet K=0.25"
    assert evaluation_label(fixed, 1.0) == "ablation"


def test_play_mujoco_report_errors_are_one_line(tmp_path) -> None:
    import json
    import pathlib
    import subprocess
    import sys

    write_untrained_policy(tmp_path)
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"vx_0.4": {"baseline": {}}}))
    play = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "play_mujoco.py"
    for flags, message in (
        (["--report", str(report)], "has no 'quiet K=1' (it has: baseline)"),
        (["--report", str(report), "--vx", "0.3"], "not --vx 0.3"),
        (["--report", str(tmp_path / "missing.json")], "missing.json"),
    ):
        command = [sys.executable, str(play), str(tmp_path), "--seconds", "0.1", *flags]
        result = subprocess.run(command, capture_output=True, text=True)
        assert result.returncode == 2 and message in result.stderr, result.stderr[-2000:]
        assert "Traceback" not in result.stderr
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "policy.json").write_text("{not json")
    command = [sys.executable, str(play), str(broken), "--report", str(report)]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 2 and "policy metadata" in result.stderr and "Traceback" not in result.stderr
