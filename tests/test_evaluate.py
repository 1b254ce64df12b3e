"""Evaluation: the shipped-policy reader against onnxruntime, the paper's statistics against numpy."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import onnxruntime
import pytest

from configs.env import EnvConfig
from configs.ppo import PPOConfig
from qw_warp.agents.networks import make_actor_critic
from qw_warp.agents.normalizer import NormalizerState, init_normalizer
from qw_warp.env import INFO_FIELDS
from qw_warp.evaluate import (
    Recording,
    Setting,
    relative_sound_level_db,
    summarize,
    swing_clearances,
    touchdown_velocities,
)
from qw_warp.export import policy_to_onnx, write_policy
from qw_warp.kernels.observations import observation_terms, terms_size
from qw_warp.policy import load_policy

ROOT = pathlib.Path(__file__).resolve().parents[1]
HISTORY = 6
N_OBS = terms_size(observation_terms(EnvConfig().gait.clock))


@pytest.fixture(scope="module")
def policy_dir(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A random (untrained) policy written the way training writes one."""
    config = PPOConfig(encoder_hidden=(32,), actor_hidden=(32, 32), critic_hidden=(32,), latent_dim=4)
    networks = make_actor_critic(config, n_actions=12)
    params = networks.init(jax.random.PRNGKey(0), HISTORY, N_OBS, 85)
    rng = np.random.default_rng(0)
    normalizer = NormalizerState(
        jnp.asarray(rng.normal(size=N_OBS), jnp.float32),
        jnp.asarray(rng.uniform(0.1, 2.0, size=N_OBS), jnp.float32),
        jnp.float32(10.0),
    )
    folder = tmp_path_factory.mktemp("policy")
    model = policy_to_onnx(networks, params, normalizer, HISTORY, N_OBS)
    metadata = {
        "joint_names": list(EnvConfig().robot.leg_joints),
        "training": {"config": "quiet"},
        "env_config": dataclasses.asdict(EnvConfig()),
    }
    write_policy(folder, model, metadata)
    return folder


def test_shipped_policy_matches_onnxruntime(policy_dir: pathlib.Path) -> None:
    policy = load_policy(policy_dir)
    assert (policy.history_length, policy.num_obs) == (HISTORY, N_OBS)
    history = np.random.default_rng(1).normal(scale=2.0, size=(16, HISTORY, N_OBS)).astype(np.float32)
    session = onnxruntime.InferenceSession(
        str(policy_dir / "policy.onnx"), providers=["CPUExecutionProvider"]
    )
    (expected,) = session.run(["actions"], {"history": history})
    with jax.default_matmul_precision("highest"):
        actions = np.asarray(policy.actions(jnp.asarray(history)))
    np.testing.assert_allclose(actions, expected, atol=1e-5)


def test_missing_or_foreign_policy_is_a_clear_error(tmp_path: pathlib.Path) -> None:
    from qw_warp.errors import ConfigError

    with pytest.raises(ConfigError, match="policy.onnx"):
        load_policy(tmp_path)
    (tmp_path / "policy.onnx").write_bytes(b"not onnx")
    (tmp_path / "policy.json").write_text("{}")
    with pytest.raises(ConfigError, match="not a valid ONNX"):
        load_policy(tmp_path)


def test_sound_level_follows_velocity_squared() -> None:
    v = np.array([0.2, 0.3, 0.4])
    assert relative_sound_level_db(2 * v, v) == pytest.approx(20 * math.log10(2))
    assert relative_sound_level_db(v, v) == pytest.approx(0.0)
    assert math.isnan(relative_sound_level_db(np.array([]), v))


def test_swing_clearance_is_the_highest_point_of_each_complete_swing() -> None:
    #              stance, swing (3 steps, peak 0.05), stance, swing cut by the end of the recording
    contact = np.array([1, 0, 0, 0, 1, 1, 0, 0], bool)[:, None]
    height = np.array([0.0, 0.02, 0.05, 0.01, 0.0, 0.0, 0.03, 0.04])[:, None]
    alive = np.ones_like(contact)
    np.testing.assert_allclose(swing_clearances(contact, height, alive), [0.05])
    # A second world that falls (alive ends) in mid-swing contributes nothing.
    two = np.concatenate([contact, contact], 1), np.concatenate([height, height], 1)
    alive = np.stack([np.ones(8, bool), np.arange(8) < 3], 1)
    np.testing.assert_allclose(swing_clearances(*two, alive), [0.05])


def test_summary_statistics_match_numpy() -> None:
    steps, worlds, dt = 100, 3, 0.02
    rng = np.random.default_rng(2)
    info = np.zeros((steps, worlds, len(INFO_FIELDS)), np.float32)
    col = INFO_FIELDS.index
    touch = rng.random((steps, worlds)) < 0.1
    speed = rng.uniform(0.1, 0.6, (steps, worlds))
    force = rng.uniform(0.0, 600.0, (steps, worlds))
    info[..., col("touchdown_left")] = touch
    info[..., col("touchdown_velocity_left")] = speed * touch
    info[..., col("peak_force_left")] = force
    info[..., col("v_max_left")] = speed
    info[..., col("torque_max_4")] = 10.0
    info[..., col("torque_min_4")] = -25.0
    base_lin_vel = np.zeros((steps, worlds, 3), np.float32)
    base_lin_vel[..., 0] = 0.38
    recording = Recording(
        info=info,
        base_lin_vel=base_lin_vel,
        foot_force=np.zeros((steps, worlds, 2)),
        foot_contact=np.zeros((steps, worlds, 2)),
        corner_vel=np.zeros((steps, worlds, 2, 4, 3)),
        done=np.zeros((steps, worlds)),
        control_dt=dt,
    )
    warmup = 0.4  # 20 steps
    height = rng.uniform(-0.01, 0.15, (steps, worlds))  # some above h_max = 0.1 (no cost), some below 0
    info[..., col("h_at_v_max_left")] = height
    contact = rng.random((steps, worlds)) < 0.5
    recording.foot_contact[..., 0] = contact
    leg_joints = tuple(EnvConfig().robot.leg_joints)
    summary = summarize(recording, Setting(vx=0.4, k=1.0), warmup, leg_joints, h_max=0.1)
    steady = slice(20, None)
    td = speed[steady][touch[steady]]
    assert summary["left"]["touchdown_velocity"]["mean"] == pytest.approx(td.mean(), rel=1e-5)
    assert summary["left"]["touchdown_velocity"]["std"] == pytest.approx(td.std(), rel=1e-4)
    impacts = force[steady][force[steady] > 330.0]
    assert summary["left"]["impact_force"]["mean"] == pytest.approx(impacts.mean(), rel=1e-5)
    assert summary["left"]["impact_force"]["max"] == pytest.approx(impacts.max(), rel=1e-5)
    assert summary["left"]["v_max_mean"] == pytest.approx(speed[steady].mean(), rel=1e-5)
    assert summary["tracking"]["ratio"] == pytest.approx(0.95)
    assert summary["joints"]["left_ankle_pitch_joint"]["torque_abs"] == 25.0
    assert summary["falls"] == 0
    np.testing.assert_allclose(np.sort(touchdown_velocities(recording, warmup)), np.sort(td), rtol=1e-6)
    # Eq. 12's cost by gait phase, step by step in plain Python.
    phase_cost = {"touchdown": 0.0, "stance": 0.0, "swing": 0.0}
    for t in range(20, steps):
        for w in range(worlds):
            h = max(0.0, float(np.float32(height[t, w])))  # the kernel's weight is 1 below the ground
            cost = float(np.float32(speed[t, w])) ** 2 * (1 - h / 0.1) ** 2 if h < 0.1 else 0.0
            phase = "touchdown" if touch[t, w] else "stance" if contact[t, w] else "swing"
            phase_cost[phase] += cost
    total = sum(phase_cost.values())
    noise = summary["left"]["noise_cost"]
    assert noise["per_s"] == pytest.approx(total / ((steps - 20) * worlds) / dt, rel=1e-5)
    for phase, cost in phase_cost.items():
        assert noise[phase] == pytest.approx(cost / total, rel=1e-5)


def test_evaluate_script_writes_the_report(policy_dir: pathlib.Path, tmp_path: pathlib.Path) -> None:
    out = tmp_path / "report"
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "evaluate.py"),
            str(policy_dir),
            "--num-envs",
            "2",
            "--duration-s",
            "0.6",
            "--warmup-s",
            "0.2",
            "--no-speeds",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert set(report["vx_0.4"]) == {"quiet K=0", "quiet K=1"}
    assert list(report["k_sweep"]) == ["0", "0.25", "0.5", "0.75", "1"]
    assert "Table 3" in (out / "report.md").read_text() and "## Targets" in (out / "report.md").read_text()
    assert any(
        target.startswith("touchdown velocity falls monotonically") for target, _, _ in report["targets"]
    )
    for figure in (
        "fig4_left_foot_velocity.png",
        "fig5_tracking.png",
        "fig6_right_foot_force.png",
        "k_sweep.png",
    ):
        assert (out / figure).stat().st_size > 1000


def _summary(touchdown: float, vx: float, falls: int = 0, peak: float = math.nan) -> dict:
    foot = {
        "touchdown_velocity": {
            "mean": np.float64(touchdown),
            "std": 0.0,
            "count": 0 if math.isnan(touchdown) else 9,
        },
        "impact_force": {"mean": peak, "max": peak},
    }
    return {  # numpy scalars, as qw_warp.evaluate.summarize returns them
        "left": foot,
        "right": foot,
        "tracking": {"actual_vx": np.float64(vx), "ratio": np.float64(vx / 0.4)},
        "falls": np.int64(falls),
        "worlds": 4,
    }


def test_targets_are_checked_against_the_issue_thresholds() -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("evaluate_script", ROOT / "scripts" / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["evaluate_script"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    quiet_k1 = _summary(0.20, 0.38, peak=600.0) | {"sound_db_vs_baseline": -6.0}
    results = {
        "vx_0.4": {
            "baseline": _summary(0.5, 0.40),
            "quiet K=0": _summary(0.4, 0.30, falls=1),
            "quiet K=1": quiet_k1,
        },
        "k_sweep": {"0": {"touchdown": 0.4}, "0.5": {"touchdown": 0.3}, "1": {"touchdown": 0.2}},
    }
    met = {target: ok for target, _, ok in module.check_targets(results)}
    assert all(type(ok) is bool for ok in met.values())
    assert met["baseline walks: tracks >= 90 % of 0.4 m/s, no falls"]
    assert not met["quiet K=0 walks: tracks >= 90 % of 0.4 m/s, no falls"]  # 75 % and a fall
    assert met["quiet K=1 touchdown velocity <= 0.25 m/s, both feet"]
    assert not met["quiet K=1 peak impact force <= 550 N (while stepping)"]  # 600 N
    assert met["quiet K=1 actual speed >= 0.36 m/s"]
    assert met["quiet K=1 at least 5 dB under the baseline"]
    assert met["touchdown velocity falls monotonically over the K sweep"]
    assert met["quiet K=0 quieter than the baseline (touchdown velocity)"]
    # A quiet policy that stands at K = 1 has no impacts, and still misses the force target.
    results["vx_0.4"]["quiet K=1"] = _summary(math.nan, 0.0, peak=math.nan)
    standing = {t: ok for t, _, ok in module.check_targets(results)}
    assert not standing["quiet K=1 peak impact force <= 550 N (while stepping)"]
    results["k_sweep"]["0.5"]["touchdown"] = 0.45
    assert not dict((t, ok) for t, _, ok in module.check_targets(results))[
        "touchdown velocity falls monotonically over the K sweep"
    ]


def test_policy_whose_onnx_disagrees_with_its_env_config_is_a_clear_error(tmp_path: pathlib.Path) -> None:
    networks = make_actor_critic(PPOConfig(encoder_hidden=(8,), actor_hidden=(8,), latent_dim=2), 12)
    params = networks.init(jax.random.PRNGKey(0), HISTORY, N_OBS - 2, 85)  # no clock in the ONNX
    model = policy_to_onnx(networks, params, init_normalizer(N_OBS - 2), HISTORY, N_OBS - 2)
    metadata = {"env_config": dataclasses.asdict(EnvConfig()), "training": {"config": "quiet"}}  # clock on
    write_policy(tmp_path, model, metadata)
    from qw_warp.errors import ConfigError

    with pytest.raises(ConfigError, match="takes 47 observation values, its env_config builds 49"):
        _ = load_policy(tmp_path).env_config
