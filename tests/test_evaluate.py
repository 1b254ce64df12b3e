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
from test_sim2sim import export_fields

from configs.env import EnvConfig
from configs.ppo import PPOConfig
from qw_warp.agents.networks import make_actor_critic
from qw_warp.agents.normalizer import NormalizerState, init_normalizer
from qw_warp.evaluation.evaluate import Recording, Setting, summarize, swing_clearances
from qw_warp.evaluation.report import check_targets
from qw_warp.evaluation.stats import mean_ci, relative_level_db
from qw_warp.kernels.observations import observation_terms, terms_size
from qw_warp.policy.export import policy_to_onnx, write_policy
from qw_warp.policy.jax_policy import load_policy
from qw_warp.sim.env import INFO_FIELDS
from qw_warp.sim.metadata import deployment_metadata
from qw_warp.sim.metrics import FEET
from qw_warp.sim.model import build_model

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
        **export_fields(model, networks, params, normalizer, HISTORY, N_OBS),
        **deployment_metadata(EnvConfig(), *build_model(EnvConfig())),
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


def test_confidence_interval_and_relative_level_match_numpy() -> None:
    values = np.array([0.30, 0.32, 0.29, 0.35, np.nan])  # NaN: an episode without such an event
    ci = mean_ci(values)
    finite = values[:4]
    assert ci["n"] == 4 and ci["mean"] == pytest.approx(finite.mean())
    assert ci["ci95"] == pytest.approx(3.182 * finite.std(ddof=1) / 2.0)  # t_{0.975, 3} = 3.182
    assert math.isnan(mean_ci(np.array([0.3]))["ci95"])
    energy = np.full(8, 4.0)
    level = relative_level_db(energy, energy / 2.0)
    assert level["db"] == pytest.approx(10 * math.log10(2.0))
    assert level["low"] == pytest.approx(level["db"]) and level["high"] == pytest.approx(level["db"])
    assert math.isnan(relative_level_db(np.array([]), energy)["db"])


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


def _recording(steps: int, episodes: int, rng: np.random.Generator) -> tuple[Recording, dict]:
    """A recording of one setting with random event sums, and the per-episode truth in plain numpy."""
    info = np.zeros((steps, episodes, len(INFO_FIELDS)), np.float32)
    col = INFO_FIELDS.index
    truth = {}
    for kind in ("touchdown", "recontact"):
        for side in ("left", "right"):
            count = (rng.random((steps, episodes)) < (0.06 if kind == "touchdown" else 0.02)).astype(
                np.float32
            )
            speed = rng.uniform(0.1, 0.9, (steps, episodes)).astype(np.float32)
            impulse = rng.uniform(1.0, 6.0, (steps, episodes)).astype(np.float32)
            info[..., col(f"{kind}_count_{side}")] = count
            info[..., col(f"{kind}_velocity_{side}")] = count * speed
            info[..., col(f"{kind}_velocity_sq_{side}")] = count * speed**2
            info[..., col(f"{kind}_closed_{side}")] = count
            info[..., col(f"{kind}_peak_force_{side}")] = count * 400.0
            info[..., col(f"{kind}_impulse_{side}")] = count * impulse
            info[..., col(f"{kind}_impulse_sq_{side}")] = count * impulse**2
            truth[kind, side] = (count, speed, impulse)
    info[..., col("torque_max_4")] = 10.0
    info[..., col("torque_min_4")] = -25.0
    force = rng.uniform(0.0, 600.0, (steps, episodes)).astype(np.float32)
    info[..., col("peak_force_left")] = force
    v_max = rng.uniform(0.0, 0.5, (steps, episodes)).astype(np.float32)
    info[..., col("v_max_left")] = v_max
    info[..., col("h_at_v_max_left")] = rng.uniform(-0.01, 0.15, (steps, episodes))
    info[..., col("leg_work")] = 2.0
    lin_vel = np.zeros((steps, episodes, 3), np.float32)
    lin_vel[..., 0] = rng.uniform(0.3, 0.45, episodes)
    done = np.zeros((steps, episodes), np.float32)
    done[steps - 10, 0] = 1.0  # episode 0 falls 10 steps before the end
    info[steps - 10, 0, col("fell")] = 1.0
    recording = Recording(
        info=info,
        base_lin_vel=lin_vel,
        yaw_rate=np.zeros((steps, episodes), np.float32),
        base_height=np.full((steps, episodes), 0.70, np.float32),
        foot_force=np.zeros((steps, episodes, 2), np.float32),
        foot_contact=(rng.random((steps, episodes, 2)) < 0.5).astype(np.float32),
        corner_vel=np.zeros((steps, episodes, 2, 4, 3), np.float32),
        done=done,
        commands=np.tile(np.array([0.4, 0.0, 0.0, 0.72, 1.0], np.float32), (episodes, 1)),
        control_dt=0.02,
        settings=(Setting(vx=0.4, k=1.0),),
        episodes=episodes,
    )
    return recording, {"truth": truth, "force": force, "v_max": v_max, "vx": lin_vel[0, :, 0]}


def test_summary_statistics_match_numpy_per_episode() -> None:
    steps, episodes, warmup = 200, 5, 20
    recording, ref = _recording(steps, episodes, np.random.default_rng(2))
    summary = summarize(recording, 0, warmup * 0.02, tuple(EnvConfig().robot.leg_joints), h_max=0.1)
    steady = np.zeros((steps, episodes), bool)
    steady[warmup:] = True
    steady[steps - 9 :, 0] = False  # episode 0 ends with its fall (the falling step counts)
    seconds = steady.sum(0) * 0.02
    assert summary["falls"] == 1 and summary["episodes"] == episodes
    # Touchdowns and re-contacts pooled per episode, then averaged over episodes (both feet).
    count = sum(ref["truth"][kind, side][0] * steady for kind in ("touchdown", "recontact") for side in FEET)
    velocity = sum(
        (ref["truth"][kind, side][0] * ref["truth"][kind, side][1] * steady)
        for kind in ("touchdown", "recontact")
        for side in FEET
    )
    per_episode = velocity.sum(0) / count.sum(0)
    both = summary["impacts"]["both"]["impacts"]
    assert both["velocity"]["mean"] == pytest.approx(per_episode.mean(), rel=1e-5)
    assert both["velocity"]["ci95"] == pytest.approx(2.776 * per_episode.std(ddof=1) / math.sqrt(5), rel=1e-4)
    assert both["rate_per_s"]["mean"] == pytest.approx((count.sum(0) / seconds / 2).mean(), rel=1e-5)
    assert both["events"] == int(count.sum())
    impulse_sq = sum(
        ref["truth"][kind, side][0] * ref["truth"][kind, side][2] ** 2 * steady
        for kind in ("touchdown", "recontact")
        for side in FEET
    )
    np.testing.assert_allclose(both["impulse_sq_per_s"], impulse_sq.sum(0) / seconds, rtol=1e-5)
    # One kind, one foot: the re-contacts of the right foot alone.
    rc_count, rc_speed, _ = ref["truth"]["recontact", "right"]
    rc = summary["impacts"]["right"]["recontact"]
    with np.errstate(invalid="ignore"):
        expected = (rc_count * rc_speed * steady).sum(0) / (rc_count * steady).sum(0)
    assert rc["velocity"]["mean"] == pytest.approx(np.nanmean(expected), rel=1e-5)
    # Table 3 and Table 2 pool the per-step values of the steady part.
    force = ref["force"][steady]
    assert summary["left"]["impact_force"]["mean"] == pytest.approx(force[force > 330.0].mean(), rel=1e-5)
    v_max = (ref["v_max"] * steady).sum(0) / steady.sum(0)
    assert summary["left"]["v_max_mean"]["mean"] == pytest.approx(v_max.mean(), rel=1e-5)
    assert summary["tracking"]["vx"]["mean"] == pytest.approx(ref["vx"].mean(), rel=1e-5)
    assert summary["tracking"]["height_rmse"]["mean"] == pytest.approx(0.02, abs=1e-6)  # 0.70 against 0.72
    work_per_m = 2.0 * steady.sum(0) / (ref["vx"] * seconds)
    assert summary["work_per_m"]["mean"] == pytest.approx(work_per_m.mean(), rel=1e-4)
    assert summary["joints"]["left_ankle_pitch_joint"]["torque_abs"] == 25.0


def test_evaluate_script_writes_the_report(policy_dir: pathlib.Path, tmp_path: pathlib.Path) -> None:
    out = tmp_path / "report"
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "evaluate.py"),
            str(policy_dir),
            "--episodes",
            "2",
            "--duration-s",
            "0.6",
            "--warmup-s",
            "0.2",
            "--quick",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert set(report["main"]) == {f"quiet K={k}" for k in ("0", "0.25", "0.5", "0.75", "1")}
    assert list(report["k_sweep"]["quiet"]) == ["0", "0.25", "0.5", "0.75", "1"]
    assert set(report["sim2sim"]) == {"quiet K=0", "quiet K=1"}  # C MuJoCo at the ends of the sweep
    text = (out / "report.md").read_text()
    assert "Stiff-contact reference" in text and "## Targets" in text
    for figure in (
        "fig4_left_foot_velocity.png",
        "fig5_tracking.png",
        "fig6_right_foot_force.png",
        "k_sweep.png",
    ):
        assert (out / figure).stat().st_size > 1000


def _main(velocity: float, vx: float, falls: int = 0) -> dict:
    figures = {"velocity": {"mean": velocity, "ci95": 0.01}}
    kinds = {kind: figures for kind in ("impacts", "touchdown", "recontact")}
    return {
        "impacts": {where: kinds for where in ("left", "right", "both")},
        "tracking": {"vx": {"mean": np.float64(vx)}},
        "falls": np.int64(falls),
        "episodes": 16,
    }


def test_targets_are_checked_against_the_issue_thresholds() -> None:
    sweep = {
        f"{k:g}": {"impact_velocity": {"mean": v, "ci95": 0.01}}
        for k, v in zip((0, 0.25, 0.5, 0.75, 1), (0.40, 0.35, 0.30, 0.25, 0.20), strict=True)
    }
    results = {
        "main": {
            "baseline": _main(0.60, 0.40),
            "quiet K=0": _main(0.40, 0.30, falls=1),
            "quiet K=1": _main(0.20, 0.38),
        },
        "k_sweep": {"quiet": sweep},
        "sound": {"quiet K=1": {"stiff": {"impulse": {"db": -6.0, "low": -7.0, "high": -5.0}}}},
        "height": {"quiet": {"rmse_over_range": 0.025}},
        "velocity": {
            "quiet": {
                "vy +0.3": {"ratio": {"mean": 0.95}},
                "vy -0.3": {"ratio": {"mean": 0.85}},
                "yaw +0.5": {"ratio": {"mean": 0.92}},
            }
        },
        "pushes": {
            "quiet": {"leftward K=0": {"falls": 0, "trials": 20}, "rightward K=0": {"falls": 2, "trials": 20}}
        },
    }
    met = {target: ok for target, _, ok in check_targets(results)}
    assert all(type(ok) is bool for ok in met.values())
    assert met["baseline walks: >= 90 % of 0.4 m/s, no falls"]
    assert not met["quiet K=0 walks: >= 90 % of 0.4 m/s, no falls"]  # 75 % and a fall
    assert met["quiet K=1 impact velocity <= 0.25 m/s, both feet (every impact)"]
    assert met["quiet K=1 impact velocity >= 60 % below the baseline's"]  # 0.20 against 0.60: 67 %
    assert met["quiet K=1 actual speed >= 0.36 m/s"]
    assert met["quiet K=1 impulse sound proxy (stiff contact) >= 5 dB under the baseline"]
    assert met["quiet: impact velocity falls over K = 0, 0.25, ..., 1, each step beyond its CI"]
    assert met["quiet: impact velocity at K = 1 >= 30 % below K = 0"]
    assert not met["quiet: base height RMSE <= 0.02 m over 0.62-0.76 m at 0.4 m/s"]
    assert not met["quiet: lateral >= 90 % of the command, both ways"]  # 0.85 one way
    assert met["quiet: yaw rate >= 90 % of the command, both ways"]
    assert not met["quiet: falls under 100 N x 0.5 s pushes <= 1 of 20, each side and K"]
    # Overlapping intervals are not a monotonic fall, nor is a 25 % drop enough.
    sweep["0.5"]["impact_velocity"] = {"mean": 0.345, "ci95": 0.01}
    sweep["1"]["impact_velocity"] = {"mean": 0.30, "ci95": 0.01}
    met = {target: ok for target, _, ok in check_targets(results)}
    assert not met["quiet: impact velocity falls over K = 0, 0.25, ..., 1, each step beyond its CI"]
    assert not met["quiet: impact velocity at K = 1 >= 30 % below K = 0"]


def test_policy_whose_onnx_disagrees_with_its_env_config_is_a_clear_error(tmp_path: pathlib.Path) -> None:
    networks = make_actor_critic(PPOConfig(encoder_hidden=(8,), actor_hidden=(8,), latent_dim=2), 12)
    params = networks.init(jax.random.PRNGKey(0), HISTORY, N_OBS - 2, 85)  # no clock in the ONNX
    model = policy_to_onnx(networks, params, init_normalizer(N_OBS - 2), HISTORY, N_OBS - 2)
    metadata = {"env_config": dataclasses.asdict(EnvConfig()), "training": {"config": "quiet"}}  # clock on
    from qw_warp.errors import ConfigError

    with pytest.raises(ConfigError, match="it has no format"):  # the exporter writes no such folder
        write_policy(tmp_path, model, metadata)
    (tmp_path / "policy.onnx").write_bytes(model.SerializeToString())
    (tmp_path / "policy.json").write_text(json.dumps(metadata))

    with pytest.raises(ConfigError, match="takes 47 observation values, its env_config builds 49"):
        _ = load_policy(tmp_path).env_config
