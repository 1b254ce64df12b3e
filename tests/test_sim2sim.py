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
    env = QuietWalkEnv(quiet_test_config(), num_envs=1, device="cpu")
    networks = make_actor_critic(PPOConfig(encoder_hidden=(16,), actor_hidden=(16,), critic_hidden=(16,)), 12)
    params = networks.init(jax.random.PRNGKey(1), env.history_length, env.num_obs, env.num_privileged)
    model = policy_to_onnx(networks, params, init_normalizer(env.num_obs), env.history_length, env.num_obs)
    write_policy(tmp_path, model, {**env.deployment_metadata(), "training": {"config": "quiet"}})
    video = tmp_path / "walk.gif"
    try:
        run_sim2sim(tmp_path, vx=0.4, k=1.0, seconds=0.4, warmup_s=0.0, video=video)
    except ConfigError as err:
        pytest.skip(str(err))
    frames = Image.open(video)
    assert frames.n_frames == 10 and frames.size == (480, 360)
