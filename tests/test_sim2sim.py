"""Sim-to-sim: the C MuJoCo runner builds the same observation as the Warp env, measures the feet with
MuJoCo's API into the same event definitions, and its script walks and compares with a report (its bad
inputs are in ``test_bad_inputs.py``)."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
from typing import Any

import jax
import mujoco
import numpy as np
import onnx
import pytest
from conftest import quiet_test_config

from configs.env import GaitConfig
from configs.ppo import PPOConfig
from qw_warp.agents.networks import ActorCritic, ActorCriticParams, make_actor_critic
from qw_warp.agents.normalizer import NormalizerState, init_normalizer
from qw_warp.evaluation.evaluate import Setting, summarize
from qw_warp.evaluation.report import sim2sim_check
from qw_warp.evaluation.sim2sim import PolicyRunner, VideoWriter, stiff_contact_config, walk_mujoco
from qw_warp.policy.export import POLICY_FORMAT, policy_to_onnx, verify_onnx, write_policy
from qw_warp.sim.env import QuietWalkEnv

PLAY = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "play_mujoco.py"


def export_fields(
    model: onnx.ModelProto,
    networks: ActorCritic,
    params: ActorCriticParams,
    normalizer: NormalizerState,
    history_length: int,
    num_obs: int,
) -> dict[str, Any]:
    """``policy.json``'s format, ``onnx`` and ``training`` of an untrained ``quiet`` policy, as the
    exporter writes them (its ONNX checked against JAX)."""
    error = verify_onnx(model, networks, params, normalizer, history_length, num_obs)
    return {
        "format": POLICY_FORMAT,
        "onnx": {
            "file": "policy.onnx",
            "inputs": {"history": ["batch", history_length, num_obs]},
            "outputs": {"actions": ["batch", 12], "velocity_estimate": ["batch", 3]},
            "max_abs_error_vs_jax": error,
        },
        "training": {"config": "quiet", "iteration": 0, "env_steps": 0},
    }


def write_untrained_policy(folder: pathlib.Path, env: QuietWalkEnv | None = None) -> None:
    """A small untrained ``quiet`` policy for the test env, exported into ``folder``."""
    env = env or QuietWalkEnv(quiet_test_config(), num_envs=1, device="cpu")
    networks = make_actor_critic(PPOConfig(encoder_hidden=(16,), actor_hidden=(16,), critic_hidden=(16,)), 12)
    params = networks.init(jax.random.PRNGKey(1), env.history_length, env.num_obs, env.num_privileged)
    normalizer = init_normalizer(env.num_obs)
    model = policy_to_onnx(networks, params, normalizer, env.history_length, env.num_obs)
    header = export_fields(model, networks, params, normalizer, env.history_length, env.num_obs)
    write_policy(folder, model, {**header, **env.deployment_metadata()})


@pytest.mark.parametrize("gait_clock", [False, True])
def test_runner_observation_equals_the_env_observation(tmp_path, gait_clock: bool) -> None:
    config = quiet_test_config(gait=GaitConfig(clock=gait_clock, period_s=0.7))
    env = QuietWalkEnv(config, num_envs=3, device="cpu", seed=4)
    env.reset()
    actions = 0.5 * jax.random.normal(jax.random.PRNGKey(0), (3, 12))
    for _ in range(3):
        out = env.step(actions)
    assert env.num_obs == 47 + 2 * gait_clock
    write_untrained_policy(tmp_path, env)
    runner = PolicyRunner(tmp_path, env.mj_model, walks=3)
    datas = [mujoco.MjData(env.mj_model) for _ in range(3)]
    qpos, qvel = env.d.qpos.numpy(), env.d.qvel.numpy()
    for w, data in enumerate(datas):
        data.qpos[:], data.qvel[:] = qpos[w], qvel[w]
    runner.last_action = env.action.numpy()
    runner.episode_step = int(env.episode_step.numpy()[0])
    obs = runner.observe(datas, env.command_manager.command.numpy())
    np.testing.assert_allclose(obs, np.asarray(out.obs), rtol=1e-5, atol=1e-5)
    assert runner.history.shape == (3, env.history_length, env.num_obs)
    np.testing.assert_allclose(runner.history[:, 0], obs)  # filled with the first observation


def test_walk_runs_every_setting_and_the_stiff_reference_changes_only_the_contact(
    untrained_policy_folder: pathlib.Path,
) -> None:
    policy = untrained_policy_folder
    settings = [Setting(vx=0.4, k=1.0), Setting(vx=0.0, k=0.0, push_y=100.0, push_start_s=0.1)]
    recording, series = walk_mujoco(policy, settings, episodes=2, seconds=0.4, series=True)
    assert recording.info.shape[:2] == (20, 4) and recording.commands[2, 4] == 0.0
    assert series["force"].shape == (80, 2) and series["time"][1] == pytest.approx(0.005)
    summary = summarize(recording, 0, 0.0, tuple(f"j{j}" for j in range(12)), 0.1)
    assert summary["episodes"] == 2 and set(summary["impacts"]) == {"left", "right", "both"}
    config, solref = stiff_contact_config(quiet_test_config())
    assert config.sim.timestep == pytest.approx(0.001) and config.sim.substeps == 20
    assert config.sim.control_dt == pytest.approx(0.02) and solref[0] == pytest.approx(0.003)
    _, stiff = walk_mujoco(policy, settings[:1], episodes=1, seconds=0.1, stiff=True, series=True)
    assert stiff["force"].shape == (100, 2) and stiff["time"][1] == pytest.approx(0.001)


def test_video_of_the_walk_with_the_visual_meshes(tmp_path, untrained_policy_folder: pathlib.Path) -> None:
    from PIL import Image

    from qw_warp.errors import ConfigError

    if os.environ.get("MUJOCO_GL") is None:
        pytest.skip("set MUJOCO_GL=egl (or osmesa) to test offscreen rendering")
    path = tmp_path / "walk.gif"
    try:
        video = VideoWriter(quiet_test_config(), stride=2, fps=25.0)
    except ConfigError as err:
        pytest.skip(str(err))
    walk_mujoco(untrained_policy_folder, [Setting()], episodes=1, seconds=0.4, video=video)
    video.save(path)
    frames = Image.open(path)
    assert frames.n_frames == 10 and frames.size == (480, 360) and frames.info["duration"] == 40


def test_sim2sim_check_is_within_2_percent_per_foot_and_no_more_falls() -> None:
    def summary(left: float, right: float, falls: int = 0) -> dict:
        def figures(v: float) -> dict:
            return {kind: {"velocity": {"mean": v}} for kind in ("impacts", "touchdown")}

        return {"impacts": {"left": figures(left), "right": figures(right)}, "falls": falls, "episodes": 16}

    warp = summary(0.5, 0.3)
    close = sim2sim_check(warp, summary(0.509, 0.295))  # +1.8 %, -1.7 %
    assert close["passed"] and close["relative_impact_velocity"]["left"] == pytest.approx(0.018)
    assert not sim2sim_check(warp, summary(0.515, 0.3))["passed"]  # +3 % on the left
    assert not sim2sim_check(warp, summary(0.5, 0.3, falls=1))["passed"]
    assert not sim2sim_check(warp, summary(float("nan"), 0.3))["passed"]  # no impact


def play(*args: str | pathlib.Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(PLAY), *map(str, args)], capture_output=True, text=True, timeout=300
    )


def test_play_mujoco_walks_and_compares_with_a_report(
    tmp_path, untrained_policy_folder: pathlib.Path
) -> None:
    policy = untrained_policy_folder
    out = tmp_path / "summary.json"
    result = play(policy, "--seconds", "0.3", "--warmup-s", "0.1", "--episodes", "2", "--out", out)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(out.read_text())
    assert summary["label"] == "quiet K=1" and summary["episodes"] == 2 and "impacts" in summary
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"main": {"quiet K=1": {**summary, "falls": 2}}}))
    compared = play(policy, "--seconds", "0.3", "--warmup-s", "0.1", "--episodes", "2", "--report", report)
    assert compared.returncode == 0 and "vs the Warp evaluation (quiet K=1)" in compared.stdout
