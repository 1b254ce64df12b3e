"""A policy of Unitree's unitree_rl_lab in the evaluation (issue 42): its observation and joint mapping
against ones written out by hand from deploy.yaml's meaning, its PD's stability on the G1 model, and a
synthetic folder through scripts/evaluate.py."""

from __future__ import annotations

import json
import pathlib

import mujoco
import numpy as np
import onnxruntime
import pytest
from script_runs import ROOT, SCRIPTS, run
from unitree_folder import SYNTHETIC_OBSERVATION_SIZE, synthetic_deploy_yaml, write_unitree_folder

from qw_warp.errors import ConfigError
from qw_warp.evaluation.evaluate import Setting, summarize
from qw_warp.evaluation.sim2sim import UnitreeRunner, simulated_policy, start_walks, walk_mujoco
from qw_warp.policy.unitree import check_unitree_folder, read_deploy_config

REFERENCE = ROOT / "policies" / "reference" / "unitree-g1-velocity-v0"

# The reference policy's joints in policy order, with kp, kd and default position: Unitree's
# joint_ids_map [0, 6, 12, 1, 7, 13, ...] read through the G1's SDK motor table (left leg 0-5, right leg
# 6-11, waist 12-14, left arm 15-21, right arm 22-28), stiffness and damping in SDK order.
POLICY_JOINTS = (
    ("left_hip_pitch_joint", 100, 2, -0.1),
    ("right_hip_pitch_joint", 100, 2, -0.1),
    ("waist_yaw_joint", 200, 5, 0.0),
    ("left_hip_roll_joint", 100, 2, 0.0),
    ("right_hip_roll_joint", 100, 2, 0.0),
    ("waist_roll_joint", 200, 5, 0.0),
    ("left_hip_yaw_joint", 100, 2, 0.0),
    ("right_hip_yaw_joint", 100, 2, 0.0),
    ("waist_pitch_joint", 200, 5, 0.0),
    ("left_knee_joint", 150, 4, 0.3),
    ("right_knee_joint", 150, 4, 0.3),
    ("left_shoulder_pitch_joint", 40, 10, 0.3),
    ("right_shoulder_pitch_joint", 40, 10, 0.3),
    ("left_ankle_pitch_joint", 40, 2, -0.2),
    ("right_ankle_pitch_joint", 40, 2, -0.2),
    ("left_shoulder_roll_joint", 40, 10, 0.25),
    ("right_shoulder_roll_joint", 40, 10, -0.25),
    ("left_ankle_roll_joint", 40, 2, 0.0),
    ("right_ankle_roll_joint", 40, 2, 0.0),
    ("left_shoulder_yaw_joint", 40, 10, 0.0),
    ("right_shoulder_yaw_joint", 40, 10, 0.0),
    ("left_elbow_joint", 40, 10, 0.97),
    ("right_elbow_joint", 40, 10, 0.97),
    ("left_wrist_roll_joint", 40, 10, 0.15),
    ("right_wrist_roll_joint", 40, 10, -0.15),
    ("left_wrist_pitch_joint", 40, 10, 0.0),
    ("right_wrist_pitch_joint", 40, 10, 0.0),
    ("left_wrist_yaw_joint", 40, 10, 0.0),
    ("right_wrist_yaw_joint", 40, 10, 0.0),
)
NAMES = [name for name, *_ in POLICY_JOINTS]
DEFAULT = np.array([q for *_, q in POLICY_JOINTS])


def hand_written_frame(model: mujoco.MjModel, data: mujoco.MjData, command, last_action) -> list[np.ndarray]:
    """One frame of the reference's observation, term by term as deploy.yaml lists them, scaled: the
    pelvis gyro (body frame) x 0.2, gravity in the pelvis frame, the command clamped to the ranges, the
    joints' positions less the default and their velocities x 0.05 (read by joint name), the last raw
    action."""
    gravity = np.zeros(3)
    inverse = np.zeros(4)
    mujoco.mju_negQuat(inverse, data.qpos[3:7] / np.linalg.norm(data.qpos[3:7]))
    mujoco.mju_rotVecQuat(gravity, np.array([0.0, 0.0, -1.0]), inverse)
    q = np.array([data.qpos[model.joint(name).qposadr[0]] for name in NAMES])
    qd = np.array([data.qvel[model.joint(name).dofadr[0]] for name in NAMES])
    clamped = np.clip(command, [-0.5, -0.3, -0.2], [1.0, 0.3, 0.2])
    return [0.2 * data.qvel[3:6], gravity, clamped, q - DEFAULT, 0.05 * qd, np.asarray(last_action)]


def test_observation_of_two_steps_equals_the_hand_written_one() -> None:
    """From a recorded state of a walk, two consecutive observations: each term's 5 frames oldest first
    (the first observation five copies of its frame), terms in deploy.yaml's order."""
    policy = simulated_policy(REFERENCE)
    model = policy.sim.model
    walk = policy.runner(1)
    (data,) = start_walks(policy.sim, 1, np.random.default_rng(3), noise=True)
    command = np.array([1.2, -0.5, 0.1, np.nan, np.nan])  # vx and vy beyond the ranges: clamped
    for _ in range(25):  # half a second of walking: a state with every term non-trivial
        walk.observe([data], command[None])
        walk.act([data])
        for _ in range(policy.sim.substeps):
            mujoco.mj_step(model, data)
    runner = UnitreeRunner(REFERENCE, model)  # a fresh history, from the recorded state
    session = onnxruntime.InferenceSession(str(REFERENCE / "exported" / "policy.onnx"))

    first = hand_written_frame(model, data, command[:3], np.zeros(29))
    expected = np.concatenate([np.tile(term, 5) for term in first])
    observed = runner.observe([data], command[None])[0]
    np.testing.assert_allclose(observed, expected, atol=1e-6)
    (action,) = session.run(["actions"], {"obs": expected[None].astype(np.float32)})[0]
    runner.act([data])
    for _ in range(policy.sim.substeps):
        mujoco.mj_step(model, data)

    second = hand_written_frame(model, data, command[:3], action)
    expected = np.concatenate(
        [np.concatenate([*[old] * 4, new]) for old, new in zip(first, second, strict=True)]
    )
    observed = runner.observe([data], command[None])[0]
    assert expected.size == observed.size == 480
    np.testing.assert_allclose(observed, expected, atol=1e-5)


def test_each_target_and_gain_lands_on_the_joint_of_the_same_name() -> None:
    """The joint mapping by name: the actuator driving each named joint gets that joint's target
    (default + 0.25 x its action), kp and kd; the start pose is the default."""
    policy = simulated_policy(REFERENCE)
    model = policy.sim.model
    (data,) = start_walks(policy.sim, 1, np.random.default_rng(0), noise=False)
    runner = policy.runner(1)
    observation = runner.observe([data], np.array([[0.4, 0.0, 0.0, np.nan, np.nan]]))
    session = onnxruntime.InferenceSession(str(REFERENCE / "exported" / "policy.onnx"))
    (action,) = session.run(["actions"], {"obs": observation})[0]
    runner.act([data])
    actuator_of = {model.actuator_trnid[a, 0]: a for a in range(model.nu)}
    for i, (name, kp, kd, default) in enumerate(POLICY_JOINTS):
        joint = model.joint(name)
        actuator = actuator_of[joint.id]
        assert data.ctrl[actuator] == pytest.approx(default + 0.25 * action[i], abs=1e-6), name
        assert model.actuator_gainprm[actuator, 0] == kp and model.actuator_biasprm[actuator, 1] == -kp, name
        assert model.actuator_biasprm[actuator, 2] == -kd, name
        assert data.qpos[joint.qposadr[0]] == pytest.approx(default), name
    assert model.nu == 29  # every joint driven: nothing held


def test_unitree_policy_stands_5_s_and_walks_10_s_without_a_fall() -> None:
    """On the G1 model with Unitree's gains on position actuators (damping implicit): standing at
    vx = 0 and walking at 0.4 m/s, with the evaluation's joint and observation noise."""
    recording, _ = walk_mujoco(REFERENCE, [Setting(vx=0.0, k=None), Setting(vx=0.4, k=None)], 1, 10.0)
    joints = simulated_policy(REFERENCE).sim.config.robot.leg_joints
    stand, walk = (summarize(recording, i, 0.0, joints, 0.1) for i in (0, 1))
    assert stand["falls"] == walk["falls"] == 0
    assert abs(stand["tracking"]["vx"]["mean"]) < 0.05
    assert walk["tracking"]["vx"]["mean"] > 0.3
    assert recording.base_height[: int(5.0 / recording.control_dt), 0].min() > 0.7  # stood up for 5 s


def test_the_same_gains_as_explicit_torques_at_5_ms_diverge_standing() -> None:
    """Why the PD is implicit: the same kp and kd as torques from the state at each 5 ms step (the
    actuators' damping off, -kd qdot applied as a force) diverge on the light wrist and shoulder-yaw
    links while the policy stands at vx = 0: joint velocities beyond 100 rad/s (the G1's motors turn at
    most about 30), where the implicit form stands (test above)."""
    policy = simulated_policy(REFERENCE)
    model = policy.sim.model
    (data,) = start_walks(policy.sim, 1, np.random.default_rng(0), noise=False)
    runner = policy.runner(1)
    kd = -model.actuator_biasprm[runner.actuator, 2]
    model.actuator_biasprm[:, 2] = 0.0
    fastest = 0.0
    for _ in range(int(5.0 / policy.sim.control_dt)):
        runner.observe([data], np.zeros((1, 5)))
        runner.act([data])
        for _ in range(policy.sim.substeps):
            data.qfrc_applied[:] = 0.0
            data.qfrc_applied[runner.dof_adr] = -kd * data.qvel[runner.dof_adr]
            mujoco.mj_step(model, data)
        fastest = float(np.abs(data.qvel[runner.dof_adr]).max())
        if fastest > 100.0:  # diverged: stop before MuJoCo's own instability warnings
            break
    assert fastest > 100.0


def test_the_synthetic_folder_is_read_as_written(tmp_path: pathlib.Path) -> None:
    """Its identity joint_ids_map gives SDK order, its histories and clip are its own, and the ONNX
    input it is checked against is the size it describes."""
    folder = write_unitree_folder(tmp_path / "synthetic")
    deploy = check_unitree_folder(folder, "POLICY")
    assert deploy.joint_names[:3] == ("left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint")
    assert deploy.stiffness[12] == 200.0 and deploy.damping[28] == 10.0
    assert [t.history_length for t in deploy.terms] == [2, 2, 1, 2, 1, 1]
    assert deploy.terms[0].clip == (-5.0, 5.0)
    assert deploy.observation_size == SYNTHETIC_OBSERVATION_SIZE


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda text: text.replace("step_dt: 0.02", "step_dt: 0.02\nterrain: flat"),
            "unknown field(s) terrain",
        ),
        (
            lambda text: text.replace("  last_action:", "  gait_phase:"),
            "unknown observation term(s) gait_phase",
        ),
        (lambda text: text.replace("history_length: 1", "history_length: 0", 1), "history_length must be"),
        (
            lambda text: text.replace("params: {}", "params: {asset_cfg: {joint_ids: [0]}}", 1),
            "unknown parameter",
        ),
        (lambda text: text.replace("clip: null", "clip: [1]", 1), "clip must be null or 29"),
        (lambda text: text.replace("[0, 1, 2,", "[0, 0, 2,"), "lacks motor(s) [1]"),
        (lambda text: text.replace("[0, 1, 2,", "[0, 31, 2,"), "names motor(s) [31], which the G1 lacks"),
        (
            lambda text: text.replace("scale: [0.2, 0.2, 0.2]", "scale: [0.2, 0.2]"),
            "scale must hold 3 numbers",
        ),
        (lambda text: text.replace("ang_vel_z: [-0.2, 0.2]", "ang_vel_z: [0.2, -0.2]"), "low <= high"),
        (
            lambda text: text.replace("slice [null, null, null]", "slice [0, 12, null]"),
            "drives every joint of joint_ids_map",
        ),
        (
            lambda text: text.replace("!!python/object/apply:builtins.slice", "!!python/name:os.system"),
            "YAML tag",
        ),
    ],
)
def test_what_the_reader_does_not_know_is_refused_by_name(
    tmp_path: pathlib.Path, change, message: str
) -> None:
    folder = write_unitree_folder(tmp_path / "policy", change(synthetic_deploy_yaml()))
    with pytest.raises(
        ConfigError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
    ):
        read_deploy_config(folder)


def test_synthetic_folder_through_evaluate(tmp_path: pathlib.Path) -> None:
    """``evaluate.py --quick`` and the full protocol on the synthetic folder: its main row from C
    MuJoCo, no K, the settings it lacks the command for shown as not applicable."""
    folder = write_unitree_folder(tmp_path / "synthetic-g1")
    for extra in (["--quick"], ["--sweep-episodes", "1", "--push-trials", "1"]):
        out = tmp_path / f"report{len(extra)}"
        result = run(
            SCRIPTS / "evaluate.py",
            folder,
            *("--episodes", "1", "--warmup-s", "0", "--duration-s", "4.5", "--out", out),
            *extra,
            cwd=tmp_path,
        )
        assert result.returncode == 0, result.stderr[-3000:]
        report = json.loads((out / "report.json").read_text())
        assert list(report["main"]) == ["synthetic-g1"]
        assert report["policies"]["synthetic-g1"]["variant"] == "unitree_rl_lab"
        assert report["main"]["synthetic-g1"]["command"][:3] == [0.4, 0.0, 0.0]
        assert list(report["stiff"]) == ["synthetic-g1"] and report["sim2sim"] == {}
        text = (out / "report.md").read_text()
        assert "| synthetic-g1 | unitree_rl_lab | - | no K command | - | - |" in text
        assert (out / "fig4_left_foot_velocity.png").stat().st_size > 1000
    assert report["height"]["synthetic-g1"] == {"not_applicable": "no base-height command"}
    velocity = report["velocity"]["synthetic-g1"]
    assert "ratio" in velocity["vy +0.3"]
    assert velocity["yaw +0.5"] == {"not_applicable": "yaw rate beyond its range [-0.2, 0.2] rad/s"}
    assert set(report["pushes"]["synthetic-g1"]) == {"leftward", "rightward"}
    assert set(report["heatmap"]["synthetic-g1"]["0.2"]) == {"none"}
    assert "not applicable (no base-height command)" in text and "no K command" in text


def test_beside_a_qw_warp_baseline_in_one_report(tmp_path: pathlib.Path) -> None:
    """The synthetic folder with the shipped baseline in one ``--quick`` report: the baseline in MuJoCo
    Warp with its paired C MuJoCo check, the unitree_rl_lab policy in C MuJoCo without one, and its sound
    level on the stiff-contact reference against the baseline's."""
    folder = write_unitree_folder(tmp_path / "synthetic-g1")
    out = tmp_path / "report"
    result = run(
        SCRIPTS / "evaluate.py",
        ROOT / "policies" / "baseline",
        folder,
        *("--quick", "--episodes", "1", "--warmup-s", "0", "--duration-s", "1", "--out", out),
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert list(report["main"]) == ["baseline", "synthetic-g1"]
    assert list(report["sim2sim"]) == ["baseline"] and list(report["stiff"]) == ["baseline", "synthetic-g1"]
    sound = report["sound"]["synthetic-g1"]
    assert sound["reference"] == "baseline" and np.isfinite(sound["stiff"]["impulse"]["db"])
    assert "synthetic-g1 walks in C MuJoCo only" in (out / "report.md").read_text()
