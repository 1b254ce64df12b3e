"""deploy_g1.py against sim_robot.py over DDS on the loopback interface, as a user runs them (each test
in its own DDS domain, both in lockstep so that a loaded machine walks the same walk), beside the same
simulated robot and runner stepped in one process without DDS (``walk_in_process``). deploy_g1.py runs
with JAX, Warp and MuJoCo made unimportable, as on the robot's computer. Bad inputs of both scripts are
in ``test_bad_inputs.py``."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import pathlib
import signal
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from configs.env import G1_MOTORS
from qw_warp.robot.g1_runner import MotorCommand, MotorLayout, SafetyLimits, ScriptedRemote
from qw_warp.robot.sim_robot import UNITREE_MUJOCO, SimOptions, SimRobot, walk_in_process

ROOT = pathlib.Path(__file__).resolve().parents[1]
QUIET = ROOT / "policies" / "quiet"
SIM = ROOT / "scripts" / "sim_robot.py"
DEPLOY = ROOT / "scripts" / "deploy_g1.py"
DT = 0.02
WALK = [
    {"t": 0.5, "keys": ["start"]},
    {"t": 0.7},
    {"t": 4.0, "keys": ["A"]},
    {"t": 4.2, "ly": 0.43},  # vx 0.4 m/s
]
"""Stand up on the gantry (which lets go at 3.5 s), walk from 4 s at 0.4 m/s."""
WALK_S, MEASURE_FROM = 14.2, 6.2
"""10 s of walking; the last 8 s measured."""
TOLERANCE = 0.05
NO_JAX = "import runpy, sys; sys.modules.update(jax=None, warp=None, mujoco=None, mujoco_warp=None); "


def domain(test: int) -> int:
    """A DDS domain of this test alone (and of this session: sessions on one machine differ by pid)."""
    return 20 + (os.getpid() % 8) * 24 + test


@dataclasses.dataclass
class DdsRun:
    sim: dict[str, Any]
    deploy: dict[str, Any]
    deploy_output: str

    def states_after(self, time: float) -> list[str]:
        steps = self.deploy["steps"]
        return [s for t, s in zip(steps["time"], steps["state"], strict=True) if t > time]

    def first_damping(self, after: float) -> float:
        """When the simulated motors first got a damping command (kp 0) at or after ``after`` (s)."""
        applied = self.sim["applied"]
        return next(
            t
            for t, kp in zip(applied["time"], applied["kp"], strict=True)
            if t >= after - 1e-9 and not any(kp)
        )


def start_sim_robot(cwd: pathlib.Path, *args: object) -> subprocess.Popen[str]:
    """sim_robot.py on the shipped quiet policy with ``args``, started in ``cwd``, once it has said that
    it is up (its first line); its stderr is the failure's message if it never does."""
    sim = subprocess.Popen(
        [sys.executable, str(SIM), QUIET, *map(str, args)],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    ready = sim.stdout.readline()
    if not ready.startswith("sim_robot:"):
        sim.kill()
        raise AssertionError(ready + sim.stderr.read())
    return sim


def deploy_command(*args: object) -> list[str]:
    """deploy_g1.py ``args``, started with JAX, Warp and MuJoCo unimportable."""
    argv = [str(DEPLOY), *map(str, args)]
    return [
        sys.executable,
        "-c",
        NO_JAX + f"sys.argv = {argv!r}; runpy.run_path({str(DEPLOY)!r}, run_name='__main__')",
    ]


def over_dds(
    tmp: pathlib.Path,
    test: int,
    remote: list[dict[str, Any]],
    seconds: float,
    sim_args: tuple[str, ...] = (),
    measure_from: float | None = None,
) -> DdsRun:
    """sim_robot.py --lockstep, then deploy_g1.py --lockstep for ``seconds`` against it."""
    (tmp / "remote.json").write_text(json.dumps(remote))
    net = ("--net", "lo", "--domain", str(domain(test)))
    measure = () if measure_from is None else ("--measure-from", str(measure_from))
    sim = start_sim_robot(
        tmp,
        *net,
        "--lockstep",
        "--seconds",
        f"{seconds + DT:g}",
        "--remote",
        "remote.json",
        "--out",
        "sim.json",
        *measure,
        *sim_args,
    )
    try:
        deploy = subprocess.run(
            deploy_command(
                QUIET, *net, "--lockstep", "--seconds", seconds, "--out", "deploy.json", "--wait-s", 120
            ),
            cwd=tmp,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert deploy.returncode == 0, deploy.stderr[-3000:]
        _, err = sim.communicate(timeout=300)
        assert sim.returncode == 0, err[-3000:]
    finally:
        sim.kill()
    return DdsRun(
        json.loads((tmp / "sim.json").read_text()),
        json.loads((tmp / "deploy.json").read_text()),
        deploy.stdout,
    )


def in_process(remote: list[dict[str, Any]], seconds: float, measure_from: float) -> dict[str, Any]:
    robot, _, _ = walk_in_process(
        QUIET,
        ScriptedRemote.from_entries(remote, "test"),
        seconds,
        SimOptions(),
        SafetyLimits(),
        measure_from,
    )
    return robot.summary(np.asarray(robot.meta["nominal_command"], float))


def touchdown_velocity(summary: dict[str, Any], side: str = "both") -> float:
    """The mean impact velocity at touchdowns (m/s), of both feet pooled unless ``side`` says.

    Why touchdowns, both feet: over 10 s a foot lands 10-12 times, and the float32 of the messages
    lets the DDS walk part from the in-process one by a few millimetres after some 8 s (the gait is
    chaotic), after which the two are two samples of the same gait; a foot's 10 landings then differ
    by up to 4 % between them, the 20 of both feet by 2 %. A re-contact (about one per 10 s for the
    quiet policy, at 0.05 m/s) more or less moves the pool of all impacts by 5-7 %."""
    return summary["impacts"][side]["touchdown"]["velocity"]["mean"]


@dataclasses.dataclass(frozen=True)
class Scenario:
    test: int
    """Its DDS domain (:func:`domain`)."""
    remote: list[dict[str, Any]]
    seconds: float
    sim_args: tuple[str, ...] = ()
    measure_from: float | None = None


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, DdsRun]:
    """Every scenario over DDS, four pairs of processes at a time (lockstep: the load changes nothing)."""
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        futures = {
            name: pool.submit(
                over_dds,
                tmp_path_factory.mktemp("dds"),
                s.test,
                s.remote,
                s.seconds,
                s.sim_args,
                s.measure_from,
            )
            for name, s in SCENARIOS.items()
        }
    return {name: future.result() for name, future in futures.items()}


@pytest.fixture(scope="module")
def quiet_walk(runs: dict[str, DdsRun]) -> tuple[DdsRun, dict[str, Any]]:
    """The shipped quiet policy's 10 s walk at 0.4 m/s over DDS, and in-process."""
    return runs["walk"], in_process(WALK, WALK_S, MEASURE_FROM)


def test_quiet_policy_walks_over_dds_as_in_process(quiet_walk: tuple[DdsRun, dict[str, Any]]) -> None:
    dds, reference = quiet_walk
    summary = dds.sim["summary"]
    assert not dds.sim["fallen"] and summary["falls"] == 0 and dds.sim["rejected"] == 0
    assert [(t["to"], t["cause"]) for t in dds.deploy["transitions"]] == [
        ("stand", "start button"),
        ("hold", "standing pose reached"),
        ("walk", "A button"),
        ("damping", "the runner stops"),
    ]
    output = dds.deploy_output  # what it will do, before the first command
    assert output.index("now: passive (damping)") < output.index("[   0.000 s] passive")
    walking = [
        c
        for c, s in zip(dds.deploy["steps"]["command"], dds.deploy["steps"]["state"], strict=True)
        if s == "walk"
    ]
    assert walking[-1] == pytest.approx([0.4, 0.0, 0.0, 0.73, 1.0])
    vx, reference_vx = summary["tracking"]["vx"]["mean"], reference["tracking"]["vx"]["mean"]
    assert vx == pytest.approx(0.4, rel=0.1)
    assert vx == pytest.approx(reference_vx, rel=TOLERANCE)
    assert summary["impacts"]["both"]["touchdown"]["events"] >= 16
    assert touchdown_velocity(summary) == pytest.approx(touchdown_velocity(reference), rel=TOLERANCE)
    for side in ("left", "right"):
        assert touchdown_velocity(summary, side) == pytest.approx(
            touchdown_velocity(reference, side), rel=0.1
        )


def test_stand_up_over_dds_never_exceeds_its_joint_speed_limit(
    quiet_walk: tuple[DdsRun, dict[str, Any]],
) -> None:
    dds, _ = quiet_walk
    stand = next(t for t in dds.deploy["transitions"] if t["to"] == "stand")["time"]
    hold = next(t for t in dds.deploy["transitions"] if t["to"] == "hold")["time"]
    applied = dds.sim["applied"]
    motors = MotorLayout.from_policy(json.loads((QUIET / "policy.json").read_text())).motor
    targets = np.array([q for t, q in zip(applied["time"], applied["q"], strict=True) if stand <= t <= hold])
    assert len(targets) >= 2.5 / DT
    speed = np.abs(np.diff(targets[:, motors], axis=0)).max() / DT
    assert 0.0 < speed <= SafetyLimits().stand_speed + 1e-6


K_REMOTE = [
    {"t": 0.5, "keys": ["start"]},
    {"t": 0.7},
    {"t": 1.0, "ry": -1.0},  # K from 1 to 0 at 0.5 per second
    {"t": 3.0, "ry": 0.0},
    {"t": 3.1, "keys": ["up"]},  # the base height 1 cm up and back
    {"t": 3.2},
    {"t": 3.3, "keys": ["down"]},
    {"t": 3.4},
    *WALK[2:],
]


def test_k_and_height_on_the_remote_reach_the_policy_and_k_changes_impacts_as_in_process(
    runs: dict[str, DdsRun], quiet_walk: tuple[DdsRun, dict[str, Any]]
) -> None:
    dds = runs["K 0"]
    steps = dds.deploy["steps"]
    commands = np.array(steps["command"])
    heights = [c[3] for t, c in zip(steps["time"], commands, strict=True) if 3.1 < t < 3.3]
    assert heights[-1] == pytest.approx(0.74)
    walking = commands[np.array(steps["state"]) == "walk"]
    assert walking[-1] == pytest.approx([0.4, 0.0, 0.0, 0.73, 0.0])
    reference = in_process(K_REMOTE, WALK_S, MEASURE_FROM)
    k1_dds, k1_reference = quiet_walk[0].sim["summary"], quiet_walk[1]
    k0 = touchdown_velocity(dds.sim["summary"])
    assert k0 == pytest.approx(touchdown_velocity(reference), rel=TOLERANCE)
    response = k0 / touchdown_velocity(k1_dds)
    reference_response = touchdown_velocity(reference) / touchdown_velocity(k1_reference)
    assert reference_response > 1.03  # in-process, K = 1 lands slower than K = 0
    assert response == pytest.approx(reference_response, rel=TOLERANCE)


TRIGGER_S = 3.4
FAST_WALK = [
    {"t": 0.1, "keys": ["start"]},
    {"t": 0.3},
    {"t": 2.8, "keys": ["A"], "ly": 0.43},
    {"t": 2.9},
]
"""Stand up at 0.1 s (in hold at 2.6 s, off the gantry at 2.7 s), walk from 2.8 s."""
AFTER = [{"t": 3.8, "keys": ["A"]}, {"t": 3.9}]
"""A and the stick forward after the stop: not the operator's way back to walking."""
COMEBACK = [{"t": 4.0, "keys": ["start"]}, {"t": 4.1}]
"""The operator's start after the stop."""
FAULT_WALK_S = 4.4
FAULTS = {
    "stop button": ([{"t": TRIGGER_S, "keys": ["select"]}, {"t": TRIGGER_S + 0.1}], (), "stop button"),
    "lost LowState_": ([], ("--silence-at", TRIGGER_S), "LowState_ lost"),
    "tilt": ([], ("--push-at", TRIGGER_S, "--push-n", 1000), "tilt"),
    "joint range": ([], ("--joint-fault-at", TRIGGER_S), "left_knee_joint at"),
    "non-finite action": ([], ("--nan-at", TRIGGER_S), "the policy returned a non-finite action"),
}


@pytest.mark.parametrize("way", list(FAULTS))
def test_each_way_into_damping_begins_within_3_periods_and_only_the_operator_leaves_it(
    runs: dict[str, DdsRun], way: str
) -> None:
    dds = runs[way]
    cause = FAULTS[way][2]
    transitions = [(t["from"], t["to"]) for t in dds.deploy["transitions"]]
    assert transitions[:4] == [("passive", "stand"), ("stand", "hold"), ("hold", "walk"), ("walk", "damping")]
    stop = dds.deploy["transitions"][3]
    assert stop["cause"].startswith(cause), stop
    applied = dds.sim["applied"]
    if way == "tilt":  # the fault begins when the pelvis passes the limit
        begins = next(
            t for t, a in zip(applied["time"], applied["tilt"], strict=True) if a > SafetyLimits().max_tilt
        )
    else:
        begins = TRIGGER_S
    assert begins >= TRIGGER_S - 1e-9 and dds.first_damping(begins) - begins <= 3 * DT + 1e-9
    assert "walk" not in dds.states_after(stop["time"])  # A and the stick forward did not walk
    if way == "stop button":  # the operator's start does leave damping (the robot, fallen, tilts)
        assert transitions[4:6] == [("damping", "stand"), ("stand", "damping")]


SCENARIOS = {
    "walk": Scenario(0, WALK, WALK_S, measure_from=MEASURE_FROM),
    "K 0": Scenario(1, K_REMOTE, WALK_S, measure_from=MEASURE_FROM),
    **{
        way: Scenario(
            2 + i,
            FAST_WALK + script + AFTER + (COMEBACK if way == "stop button" else []),
            FAULT_WALK_S,
            tuple(map(str, ("--gantry-s", 2.7, *sim_args))),
        )
        for i, (way, (script, sim_args, _)) in enumerate(FAULTS.items())
    },
}


def test_a_lowcmd_with_a_bad_crc_moves_nothing(tmp_path: pathlib.Path) -> None:
    """A damping LowCmd_, five with a wrong CRC that would pull every joint, then the same pull with
    the right CRC: the simulated robot rejects the five, and applies the other two."""
    net = ("--net", "lo", "--domain", str(domain(7)))
    sim = start_sim_robot(tmp_path, *net, "--lockstep", "--seconds", "0.04", "--out", "sim.json")
    sender = f"""
import time
import numpy as np
from qw_warp.robot import g1_dds
from qw_warp.robot.g1_runner import MotorCommand
kit = g1_dds.connect("lo", {domain(7)})
link = g1_dds.RobotLink(kit)
assert link.wait_newer(-1, 60) is not None
n = 29
def command(kp):
    zeros = np.zeros(n)
    return MotorCommand(np.full(n, 0.5), zeros, np.full(n, kp), np.ones(n), zeros, np.ones(n, bool), 5)
link.send(command(0.0))
link.wait_newer(0, 10)
for _ in range(5):
    g1_dds.fill_low_cmd(kit, link.msg, command(100.0))
    link.msg.crc ^= 1
    link.writer.Write(link.msg)
    time.sleep(0.05)
link.send(command(100.0))
time.sleep(0.5)
"""
    try:
        sent = subprocess.run([sys.executable, "-c", sender], capture_output=True, text=True, timeout=120)
        assert sent.returncode == 0, sent.stderr[-3000:]
        _, err = sim.communicate(timeout=60)
        assert sim.returncode == 0, err[-3000:]
    finally:
        sim.kill()
    out = json.loads((tmp_path / "sim.json").read_text())
    assert out["rejected"] == 5 and out["received"] == 2
    assert [max(kp) for kp in out["applied"]["kp"]] == [0.0, 100.0]
    assert out["time"] == pytest.approx(0.04)


def test_deploy_refuses_a_robot_whose_motors_do_not_match(tmp_path: pathlib.Path) -> None:
    net = ("--net", "lo", "--domain", str(domain(8)))
    sim = start_sim_robot(tmp_path, *net, "--lockstep", "--mode-machine", "10")
    try:
        result = subprocess.run(
            deploy_command(QUIET, *net, "--wait-s", 120),
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        sim.kill()
    assert result.returncode == 2 and "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(
        "error: the robot's motors do not match policy.json: mode_machine 10 is a G1 with 23"
    )
    assert "LowCmd_" not in result.stdout and not result.stdout


def standing_command(layout: MotorLayout) -> MotorCommand:
    """The standing pose with policy.json's gains on every motor it commands."""
    n = len(G1_MOTORS)
    cmd = MotorCommand(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, bool), 0)
    cmd.q[layout.motor], cmd.kp[layout.motor], cmd.kd[layout.motor] = layout.stand, layout.kp, layout.kd
    cmd.enabled[layout.motor] = True
    return cmd


def test_like_unitree_mujoco_evaluates_each_command_once_on_its_sensors_and_holds_the_torque() -> None:
    """Unitree's simulator computes ``tau + kp (q* - q) + kd (dq* - dq)`` once, when a LowCmd_ arrives,
    from its sensors (the state at the start of the last physics step), and holds it; the robot's
    drivers evaluate the law at every step on that step's state. Its LowState_ reports those sensors,
    with tick 0."""
    layout = MotorLayout.from_policy(json.loads((QUIET / "policy.json").read_text()))
    cmd = standing_command(layout)
    remote = ScriptedRemote.from_entries(WALK, "test")

    def law(robot: SimRobot, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        return cmd.kp * (cmd.q - qpos[robot.qpos_adr]) + cmd.kd * (cmd.dq - qvel[robot.dof_adr])

    for like in (None, UNITREE_MUJOCO):
        robot = SimRobot(QUIET, SimOptions(physics_hz=500.0, like=like, gantry_s=0.0), remote)
        robot.advance(0.02)  # no command yet: no torque, the robot falls
        sensed = robot.data.qpos.copy(), robot.data.qvel.copy()  # where the next step starts
        robot.advance(0.002)
        assert robot.receive(cmd)
        robot.advance(0.004)  # the command takes effect at the first of these steps
        last = robot.data.qpos.copy(), robot.data.qvel.copy()
        robot.advance(0.002)
        torque = robot.data.ctrl[robot.actuator]
        once, every_step = law(robot, *sensed), law(robot, *last)
        assert np.abs(once - every_step).max() > 0.1  # the robot moved in between
        np.testing.assert_allclose(torque, once if like else every_step, rtol=1e-12, atol=1e-12)
        state = robot.state()
        reported = last if like else (robot.data.qpos, robot.data.qvel)
        np.testing.assert_array_equal(state.q, reported[0][robot.qpos_adr])
        np.testing.assert_array_equal(state.quaternion, reported[0][3:7])
        assert state.tick == (0 if like else 28)


def test_in_process_in_unitree_mujocos_ways_the_stand_up_fails_at_50_hz_and_walks_at_500() -> None:
    """The runner and the simulated robot in unitree_mujoco's ways (physics at 2 ms, SIMULATE_DT = 0.002)
    in one process: with a LowCmd_ every 20 ms the held torque sets the ankles oscillating and the
    stand-up ends in damping, as in Unitree's simulator; with one every 2 ms the robot stands and walks."""
    remote = ScriptedRemote.from_entries(WALK, "test")
    options = SimOptions(physics_hz=500.0, like=UNITREE_MUJOCO)
    robot, runner, _ = walk_in_process(QUIET, remote, 2.0, options, SafetyLimits(), send_hz=50.0)
    (stand, damping) = [(t.after.value, t.cause) for t in runner.transitions]
    assert stand == ("stand", "start button") and damping[0] == "damping"
    assert damping[1].startswith(("left_ankle_roll_joint at", "right_ankle_roll_joint at"))
    assert "outside its range" in damping[1] and runner.transitions[1].time < 1.0
    robot, runner, _ = walk_in_process(QUIET, remote, WALK_S, options, SafetyLimits(), send_hz=500.0)
    assert [(t.after.value, t.cause) for t in runner.transitions] == [
        ("stand", "start button"),
        ("hold", "standing pose reached"),
        ("walk", "A button"),
        ("damping", "the runner stops"),
    ]
    assert not robot.fallen() and robot.data.qpos[0] > 3.5  # 10 s at 0.4 m/s


LIKE_STATE_HZ = 200
"""sim_robot.py --like unitree-mujoco's LowState_ rate in these tests: unitree_mujoco's at its shipped
SIMULATE_DT (5 ms). At the 500 Hz of a 2 ms step the DDS serialisation of both processes (about 0.5 ms
of Python a LowState_ on each side) would take most of a core of a shared 2-core machine."""


def like_unitree_mujoco_over_dds(
    tmp: pathlib.Path, test: int, send_hz: float, seconds: float, measure_from: float | None = None
) -> DdsRun:
    """sim_robot.py --like unitree-mujoco in real time for ``seconds`` of its time (it may fall behind
    the clock, as unitree_mujoco does), and deploy_g1.py --sim unitree-mujoco against it at ``send_hz``
    until the simulator has ended (then SIGTERM: damping, exit 0). --lost-after 10 (200 ms): a stall
    of this shared machine is not what these tests are about."""
    (tmp / "remote.json").write_text(json.dumps(WALK))
    net = ("--net", "lo", "--domain", str(domain(test)))
    measure = () if measure_from is None else ("--measure-from", str(measure_from))
    sim = start_sim_robot(
        tmp,
        *net,
        "--like",
        UNITREE_MUJOCO,
        "--seconds",
        f"{seconds:g}",
        "--state-hz",
        str(LIKE_STATE_HZ),
        "--remote",
        "remote.json",
        "--out",
        "sim.json",
        *measure,
    )
    deploy = None
    try:
        deploy = subprocess.Popen(
            deploy_command(
                *(QUIET, *net, "--sim", UNITREE_MUJOCO, "--send-hz", send_hz, "--lost-after", 10),
                *("--out", "deploy.json", "--wait-s", 120),
            ),
            cwd=tmp,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _, err = sim.communicate(timeout=600)
        assert sim.returncode == 0, err[-3000:]
        deploy.send_signal(signal.SIGTERM)
        out, err = deploy.communicate(timeout=60)
        assert deploy.returncode == 0, err[-3000:]
    finally:
        sim.kill()
        if deploy is not None:
            deploy.kill()
    outputs = [json.loads((tmp / name).read_text()) for name in ("sim.json", "deploy.json")]
    return DdsRun(*outputs, out)


def test_over_dds_in_unitree_mujocos_ways_the_stand_up_fails_at_50_hz(tmp_path: pathlib.Path) -> None:
    dds = like_unitree_mujoco_over_dds(tmp_path, 14, 50.0, 2.0)
    (stand, damping) = [(t["to"], t["cause"]) for t in dds.deploy["transitions"][:2]]
    assert stand == ("stand", "start button") and damping[0] == "damping", dds.deploy["transitions"]
    assert "_joint at " in damping[1] and "outside its range" in damping[1], damping
    applied = dds.sim["applied"]
    kp = np.array(applied["kp"])
    assert kp.any() and dds.sim["rejected"] == 0


def test_over_dds_in_unitree_mujocos_ways_the_robot_walks_at_500_hz(tmp_path: pathlib.Path) -> None:
    dds = like_unitree_mujoco_over_dds(tmp_path, 15, 500.0, WALK_S, MEASURE_FROM)
    output = dds.deploy_output
    assert output.startswith(
        "deploy_g1: --sim unitree-mujoco: LowState_ taken unchecked (no CRC; tick 0 and mode_machine 0, "
    )
    assert "at 500 Hz" in output and "G1 with the 29 motors policy.json commands" in output
    transitions = [(t["to"], t["cause"]) for t in dds.deploy["transitions"]]
    assert transitions[:3] == [
        ("stand", "start button"),
        ("hold", "standing pose reached"),
        ("walk", "A button"),
    ]
    stop = transitions[3]  # the simulation's end, or the SIGTERM after it
    assert stop[0] == "damping" and stop[1].startswith(("LowState_ lost", "the runner stops")), stop
    sim, applied = dds.sim, dds.sim["applied"]
    walking = [t for t, kp in zip(applied["time"], applied["kp"], strict=True) if any(kp)]
    assert walking[-1] >= WALK_S - 0.05  # walked until the simulation's end
    assert not sim["fallen"] and sim["summary"]["falls"] == 0 and sim["pelvis"][0] > 2.0
    assert len(walking) / (walking[-1] - walking[0]) > 250  # LowCmd_ per second of the simulator's time
