"""The G1 runner's parts without DDS: the remote's bytes, the sticks, the stand-up's speed limit, every
fault check, and the state machine, which never walks again without the operator (the runs over DDS
against sim_robot.py are in ``test_sim_robot.py``)."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from configs.env import G1_MOTORS
from qw_warp.errors import ConfigError
from qw_warp.policy.onnx_policy import OnnxPolicy
from qw_warp.robot.g1_runner import (
    DAMPING_HOLD_S,
    G1Runner,
    MotorCommand,
    MotorLayout,
    Remote,
    RobotState,
    SafetyLimits,
    StandUp,
    State,
    Sticks,
    check_robot_motors,
    command_fault,
    command_ranges,
    control_loop,
    encode_remote,
    fault,
    parse_remote,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]
QUIET = ROOT / "policies" / "quiet"
META = json.loads((QUIET / "policy.json").read_text())
LAYOUT = MotorLayout.from_policy(META)
LIMITS = SafetyLimits()


IDLE = Remote()


def standing(remote: Remote = IDLE, received: float = 0.0) -> RobotState:
    """The robot at its standing pose, upright and still."""
    q = np.zeros(29)
    q[LAYOUT.motor] = LAYOUT.stand
    zeros = np.zeros(29)
    return RobotState(
        tick=int(received * 1000),
        mode_machine=5,
        q=q,
        dq=zeros,
        tau=zeros,
        quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
        gyro=np.zeros(3),
        accel=np.array([0.0, 0.0, 9.81]),
        remote=remote,
        received=received,
    )


def test_the_remote_reads_unitrees_layout_and_round_trips() -> None:
    raw = bytearray(40)
    raw[2], raw[3] = 0b0000_0100, 0b0000_0001  # start (bit 2) and A (bit 8)
    raw[4:8] = np.float32(0.25).tobytes()  # lx
    raw[20:24] = np.float32(-0.5).tobytes()  # ly
    remote = parse_remote(raw)
    assert remote.keys == {"start", "A"} and remote.lx == 0.25 and remote.ly == -0.5 and remote.rx == 0.0
    back = Remote(lx=0.5, ly=-1.0, rx=0.25, ry=1.0, keys=frozenset({"select", "up", "L2"}))
    assert parse_remote(encode_remote(back)) == back


def test_sticks_map_into_the_command_ranges_past_the_deadband() -> None:
    sticks = Sticks(command_ranges(META), deadband=0.05)
    last = np.array(META["nominal_command"], float)
    command = sticks.command(Remote(ly=0.43, lx=1.0, rx=-0.04), frozenset(), last, 0.02)
    assert command[0] == pytest.approx(0.4)  # (0.43 - 0.05) / 0.95 of vx's 1 m/s
    assert command[1] == pytest.approx(-0.3)  # right is negative vy, at the end of its range
    assert command[2] == 0.0  # inside the deadband
    assert sticks.command(Remote(ly=-1.0), frozenset(), last, 0.02)[0] == pytest.approx(-0.5)
    # ry turns K at 0.5 per second at full stick, inside [0, 1]; up and down step the height.
    k = last.copy()
    for _ in range(50):
        k = sticks.command(Remote(ry=-1.0), frozenset(), k, 0.02)
    assert k[4] == pytest.approx(0.5)
    assert sticks.command(Remote(ry=1.0), frozenset(), last, 0.02)[4] == 1.0
    assert sticks.command(Remote(), frozenset({"up"}), last, 0.02)[3] == pytest.approx(0.74)
    top = np.array([0.0, 0.0, 0.0, 0.76, 1.0])
    assert sticks.command(Remote(), frozenset({"up"}), top, 0.02)[3] == 0.76


def test_stand_up_never_exceeds_its_joint_speed_limit() -> None:
    limits = SafetyLimits(stand_s=2.0, stand_speed=0.8)
    start = LAYOUT.stand.copy()
    start[3] += 2.4  # a knee far from its standing angle: the speed limit, not stand_s, sets the time
    stand = StandUp.towards(start, LAYOUT.stand, limits)
    assert stand.duration == pytest.approx(1.5 * 2.4 / 0.8)
    dt = 0.02
    targets = np.array([stand.target(t) for t in np.arange(0.0, stand.duration + 2 * dt, dt)])
    speed = np.abs(np.diff(targets, axis=0)).max() / dt
    assert speed <= limits.stand_speed + 1e-9 and speed > 0.95 * limits.stand_speed
    np.testing.assert_allclose(targets[0], start)
    np.testing.assert_allclose(targets[-1], LAYOUT.stand)
    near = StandUp.towards(LAYOUT.stand + 0.01, LAYOUT.stand, limits)
    assert near.duration == limits.stand_s


def test_every_fault_check() -> None:
    state = standing()
    assert fault(state, 0.0, LAYOUT, LIMITS) is None
    assert fault(None, 0.0, LAYOUT, LIMITS).startswith("LowState_ lost")
    assert fault(state, 3.0, LAYOUT, LIMITS).startswith("LowState_ lost")
    assert fault(state, 2.9, LAYOUT, LIMITS) is None
    tilted = dataclasses.replace(state, quaternion=np.array([math.cos(0.3), math.sin(0.3), 0.0, 0.0]))
    assert fault(tilted, 0.0, LAYOUT, LIMITS).startswith("tilt 0.60 rad")
    slight = dataclasses.replace(state, quaternion=np.array([math.cos(0.2), 0.0, math.sin(0.2), 0.0]))
    assert fault(slight, 0.0, LAYOUT, LIMITS) is None
    nan_imu = dataclasses.replace(state, quaternion=np.full(4, np.nan))
    assert fault(nan_imu, 0.0, LAYOUT, LIMITS).startswith("tilt nan")
    knee = G1_MOTORS.index("left_knee_joint")
    high = LAYOUT.high[LAYOUT.names.index("left_knee_joint")]
    for reading, stops in ((high + 0.09, False), (high + 0.11, True), (np.nan, True)):
        q = state.q.copy()
        q[knee] = reading
        cause = fault(dataclasses.replace(state, q=q), 0.0, LAYOUT, LIMITS)
        assert (cause is not None) == stops and (not stops or cause.startswith("left_knee_joint"))
    targets = np.zeros(12)
    assert fault(state, 0.0, LAYOUT, LIMITS, targets) is None
    targets[4] = np.inf
    assert fault(state, 0.0, LAYOUT, LIMITS, targets) == "the policy returned a non-finite action"


def test_robot_types_by_mode_machine() -> None:
    assert check_robot_motors(LAYOUT, 5) == "G1 with 29 motors"
    with pytest.raises(
        ConfigError, match="mode_machine 10 is a G1 with 23 motors, without left_wrist_pitch_joint"
    ):
        check_robot_motors(LAYOUT, 10)
    with pytest.raises(ConfigError, match="locked waist"):
        check_robot_motors(LAYOUT, 6)
    with pytest.raises(ConfigError, match="not a G1 type this runner knows"):
        check_robot_motors(LAYOUT, 77)


def test_layout_maps_policy_joints_onto_motors_by_name() -> None:
    assert LAYOUT.motor[:12].tolist() == list(range(12))
    held = {name: motor for name, motor in zip(LAYOUT.names, LAYOUT.motor, strict=True)}
    assert held["right_elbow_joint"] == 25 and held["waist_pitch_joint"] == 14
    assert sorted(LAYOUT.motor.tolist()) == list(range(29))
    old = json.loads(json.dumps(META))
    old["held_joints"][0]["joint"] = "tail_joint"
    with pytest.raises(ConfigError, match="not G1 motors: tail_joint"):
        MotorLayout.from_policy(old)


def test_the_state_machine_needs_the_operator_to_walk_again() -> None:
    runner = G1Runner(OnnxPolicy(QUIET), LIMITS)
    dt, now = runner.dt, 0.0

    def step(remote: Remote = IDLE, age: float = 0.0, **change: object) -> State:
        nonlocal now
        now += dt
        state = dataclasses.replace(standing(remote, now - age * dt), **change)
        cmd = runner.step(state, now)
        damping = runner.state in (State.PASSIVE, State.DAMPING)
        assert (cmd.kp[LAYOUT.motor] == 0).all() == damping and (cmd.kd[LAYOUT.motor] > 0).all()
        assert cmd.mode_machine == 5
        return runner.state

    start, walk, stop = (Remote(keys=frozenset({k})) for k in ("start", "A", "select"))
    assert step(start) is State.PASSIVE  # held at the first step: not a press
    assert step() is State.PASSIVE and step(walk) is State.PASSIVE  # A does nothing before standing
    assert step(start) is State.STAND
    while runner.state is State.STAND:
        step(walk)  # A held through the stand-up: no press once in hold
    assert runner.state is State.HOLD and step(walk) is State.HOLD
    assert step() is State.HOLD and step(walk) is State.WALK
    assert step(stop) is State.DAMPING and runner.transitions[-1].cause == "stop button"
    for remote in (walk, Remote(), walk, Remote(ly=1.0), walk):  # nothing but start leaves damping
        assert step(remote) is State.DAMPING
    assert step(start) is State.STAND
    assert step(age=3.0) is State.DAMPING and runner.transitions[-1].cause.startswith("LowState_ lost")
    assert step(start, age=3.0) is State.DAMPING  # no stand-up on a stale state
    assert [t.after for t in runner.transitions].count(State.WALK) == 1


def test_runner_imports_and_walks_without_jax_warp_or_mujoco() -> None:
    """The robot's computer has numpy, onnxruntime and the SDK: the runner, its policy stepper and
    its DDS edge import with JAX, Warp and MuJoCo unimportable, and step the shipped policy."""
    code = f"""
import sys
sys.modules.update(jax=None, warp=None, mujoco=None, mujoco_warp=None)
import pathlib
import numpy as np
from qw_warp.robot import g1_dds
from qw_warp.robot.g1_runner import G1Runner, SafetyLimits, State
from qw_warp.policy.onnx_policy import OnnxPolicy
sys.path.insert(0, {str(ROOT / "tests")!r})
from test_g1_runner import standing
from qw_warp.robot.g1_runner import Remote
runner = G1Runner(OnnxPolicy(pathlib.Path({str(QUIET)!r})), SafetyLimits())
runner.state = State.HOLD
cmd = runner.step(standing(Remote(keys=frozenset({{"A"}}))), 0.0)
cmd = runner.step(standing(), 0.02)
cmd = runner.step(standing(Remote(keys=frozenset({{"A"}})), received=0.04), 0.04)
assert runner.state is State.WALK and np.isfinite(cmd.q).all(), runner.state
for name in ("jax", "warp", "mujoco"):
    assert sys.modules[name] is None, name
print("walks", runner.targets.round(3).tolist())
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.startswith("walks")


def walking_command() -> MotorCommand:
    """A command as the runner sends it while walking: the standing pose with the policy's gains."""
    n = len(G1_MOTORS)
    cmd = MotorCommand(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, bool), 5)
    cmd.q[LAYOUT.motor], cmd.kp[LAYOUT.motor], cmd.kd[LAYOUT.motor] = LAYOUT.stand, LAYOUT.kp, LAYOUT.kd
    cmd.enabled[LAYOUT.motor] = True
    return cmd


def test_the_command_check_refuses_every_kind_of_bad_command() -> None:
    assert command_fault(walking_command(), LAYOUT) is None
    knee = G1_MOTORS.index("left_knee_joint")
    j = LAYOUT.names.index("left_knee_joint")
    cases = [
        ("q", np.nan, "its q of left_knee_joint is nan, not a finite number"),
        ("dq", np.inf, "its dq of left_knee_joint is inf"),
        ("kd", -np.inf, "its kd of left_knee_joint is -inf"),
        ("tau", np.nan, "its tau of left_knee_joint is nan"),
        ("kp", LAYOUT.kp[j] + 1.0, "its kp of left_knee_joint is 151, outside [0, 150]"),
        ("kp", -1.0, "its kp of left_knee_joint is -1, outside [0, 150]"),
        ("kd", LAYOUT.kd[j] * 2, "its kd of left_knee_joint is 8, outside [0, 4]"),
        ("tau", LAYOUT.effort[j] + 1.0, "its tau of left_knee_joint is 140, outside [-139, 139]"),
        # A policy joint's target may lie past its stop, up to what the clipped action reaches from the
        # standing pose: 10 x 0.25 rad about the knee's 0.669, past the stop at 2.880 up to 3.169.
        ("q", 3.169 + 0.01, "its target of left_knee_joint is 3.179 rad, outside [-1.831, 3.169]"),
        ("q", -1.831 - 0.01, "its target of left_knee_joint is -1.841 rad, outside [-1.831, 3.169]"),
    ]
    waist = G1_MOTORS.index("waist_yaw_joint")
    w = LAYOUT.names.index("waist_yaw_joint")
    held = walking_command()
    held.q[waist] = LAYOUT.high[w] + 0.01  # a held joint: its range alone
    assert command_fault(held, LAYOUT).startswith("its target of waist_yaw_joint is")
    for field, value, message in cases:
        cmd = walking_command()
        getattr(cmd, field)[knee] = value
        assert command_fault(cmd, LAYOUT).startswith(message), (field, value)
    damping = walking_command()
    damping.kp[:] = 0.0
    damping.q[knee] = 10.0  # no position held: the target is not one
    assert command_fault(damping, LAYOUT) is None
    short = dataclasses.replace(walking_command(), q=np.zeros(28))
    assert command_fault(short, LAYOUT) == "its q holds 28 values, not one per motor (29)"
    legs_only = MotorLayout.from_policy({**META, "held_joints": []})
    assert command_fault(walking_command(), legs_only).startswith("it drives waist_yaw_joint, which")


def walking_runner() -> tuple[G1Runner, float]:
    runner = G1Runner(OnnxPolicy(QUIET), LIMITS)
    runner.state, now = State.HOLD, 0.0
    for keys in ({"A"}, set(), {"A"}):
        now += runner.dt
        runner.step(standing(Remote(keys=frozenset(keys)), now), now)
    assert runner.state is State.WALK
    return runner, now


def test_a_command_that_fails_the_check_is_replaced_by_damping_which_latches() -> None:
    """A NaN in the standing pose (which the check of policy.json refuses) never reaches the robot."""
    runner = G1Runner(OnnxPolicy(QUIET), LIMITS)
    runner.state = State.HOLD
    stand = runner.layout.stand.copy()
    stand[3] = np.nan
    runner.layout = dataclasses.replace(runner.layout, stand=stand)
    cmd = runner.step(standing(received=0.02), 0.02)
    assert runner.state is State.DAMPING and command_fault(cmd, runner.layout) is None
    assert (cmd.kp == 0).all() and (cmd.kd[LAYOUT.motor] == LAYOUT.kd).all()
    assert runner.transitions[-1].cause == (
        "a bad command withheld: its q of left_knee_joint is nan, not a finite number"
    )
    assert runner.step(standing(Remote(keys=frozenset({"A"})), 0.04), 0.04).kp.max() == 0.0  # latched
    # Should damping itself fail the check (a layout no policy.json check passed), every motor is off.
    runner.layout = dataclasses.replace(runner.layout, kd=np.full_like(LAYOUT.kd, np.nan))
    off = runner.outgoing(0.06, standing(received=0.06))
    assert not off.enabled.any() and not np.any([off.q, off.dq, off.kp, off.kd, off.tau])


def test_walking_targets_past_a_joint_stop_go_as_they_come_and_beyond_reach_to_damping() -> None:
    """The shipped policies ask for an ankle up to 0.63 rad past its range while walking, as they did
    in training (whose targets are not clamped): the runner sends them as they come. A target beyond
    what the clipped action reaches from the standing pose is no policy's: damping."""
    runner, now = walking_runner()
    meta = runner.policy.meta
    reach = meta["action_clip"] * meta["action_scale"]
    ankles = np.array([4, 5, 10, 11])  # pitch and roll of each foot: ranges of 0.5-1.4 rad
    past_stop = LAYOUT.stand[:12].copy()
    past_stop[ankles] = np.where(ankles % 2, LAYOUT.high[ankles] + 0.5, LAYOUT.low[ankles] - 0.5)
    assert np.all(np.abs(past_stop - LAYOUT.stand[:12]) <= reach)  # what a policy can ask for
    runner.targets = past_stop
    cmd = runner._motor_command(now, standing(received=now))
    np.testing.assert_array_equal(cmd.q[LAYOUT.motor[:12]], past_stop)
    assert command_fault(cmd, LAYOUT) is None
    runner.targets = LAYOUT.stand[:12] + np.where(np.arange(12) == 4, reach + 0.01, 0.0)
    cmd = runner.outgoing(now, standing(received=now))
    assert runner.state is State.DAMPING and "left_ankle_pitch_joint" in runner.transitions[-1].cause
    assert not np.any(cmd.kp) and command_fault(cmd, LAYOUT) is None


def test_the_stand_up_starts_from_the_joints_held_to_their_ranges() -> None:
    """A knee read just past its range (within the fault margin) stands up from the range's end."""
    runner = G1Runner(OnnxPolicy(QUIET), LIMITS)
    knee = G1_MOTORS.index("left_knee_joint")
    j = LAYOUT.names.index("left_knee_joint")
    first = standing(received=0.02)
    first.q[knee] = LAYOUT.high[j] + 0.05
    runner.step(first, 0.02)
    pressed = standing(Remote(keys=frozenset({"start"})), received=0.04)
    pressed.q[knee] = LAYOUT.high[j] + 0.05
    cmd = runner.step(pressed, 0.04)
    assert runner.state is State.STAND and cmd.q[knee] == LAYOUT.high[j]
    assert command_fault(cmd, LAYOUT) is None


def test_a_wrong_sized_action_is_a_fault() -> None:
    state = standing()
    assert fault(state, 0.0, LAYOUT, LIMITS, np.zeros(11)) == "the policy returned 11 actions, not 12"


def test_a_fault_between_two_control_steps_reaches_the_next_command() -> None:
    """Between control steps the runner sends the last step's targets without stepping the policy, but
    checks every state it reads: a joint out of range, a stale state and the stop button go to damping
    at the next command, not the next control period."""
    knee = G1_MOTORS.index("left_knee_joint")
    high = LAYOUT.high[LAYOUT.names.index("left_knee_joint")]
    out_of_range = standing()
    out_of_range.q[knee] = high + 0.2
    for state, cause in (
        (out_of_range, "left_knee_joint at"),
        (standing(Remote(keys=frozenset({"select"}))), "stop button"),
        (None, "LowState_ lost"),
    ):
        runner, now = walking_runner()
        steps, targets = runner.policy.episode_step, runner.targets.copy()
        fresh = standing(received=now + 0.002)
        cmd = runner.between(fresh, now + 0.002)
        assert runner.state is State.WALK and runner.policy.episode_step == steps
        np.testing.assert_array_equal(cmd.q[LAYOUT.motor[:12]], targets)
        assert (cmd.kp[LAYOUT.motor] == LAYOUT.kp).all()
        if state is not None:
            state = dataclasses.replace(state, received=now + 0.004)
        cmd = runner.between(state, now + 0.004)
        assert runner.state is State.DAMPING and runner.transitions[-1].cause.startswith(cause), cause
        assert not cmd.kp.any() and command_fault(cmd, LAYOUT) is None


class ScriptedLink:
    """A robot that answers every command at once, upright with its joints at 0 (the remote and faults
    from given command numbers on), recording what it was sent."""

    def __init__(
        self, remote: dict[int, Remote], bad_knee_at: int | None = None, stall_at: int | None = None
    ):
        self.remote, self.bad_knee_at, self.stall_at = remote, bad_knee_at, stall_at
        self.sent: list[MotorCommand] = []
        self.current = Remote()

    def _state(self) -> RobotState:
        n = len(self.sent)
        self.current = self.remote.get(n, self.current)
        state = standing(self.current)
        state.tick, state.q[:] = n + 1, 0.0  # straight joints: the stand-up has a way to go
        if self.bad_knee_at is not None and n >= self.bad_knee_at:
            state.q[G1_MOTORS.index("left_knee_joint")] = 3.5
        return state

    def latest(self, since: float) -> RobotState:
        return dataclasses.replace(self._state(), received=time.monotonic() - since)

    def wait_newer(self, tick: int, timeout: float) -> RobotState:
        return self._state()

    def send(self, cmd: MotorCommand) -> None:
        if len(self.sent) == self.stall_at:
            time.sleep(0.009)
        self.sent.append(cmd)


def test_the_loop_sends_every_slot_and_steps_the_policy_once_per_control_period() -> None:
    """At 500 Hz in lockstep: ten commands per control period, each checked; the stand-up's target moves
    at every one of them; the policy steps once per period; a fault in the state read before command k
    makes command k damping."""
    remote = {3: Remote(keys=frozenset({"start"})), 15: Remote()}  # a press held across a control step
    remote |= {1403: Remote(keys=frozenset({"A"})), 1415: Remote()}
    runner = G1Runner(OnnxPolicy(QUIET), LIMITS)
    link = ScriptedLink(remote, bad_knee_at=1425)
    report = control_loop(runner, link, 200, lockstep=True, say=lambda line: None, send_hz=500.0)
    hold = DAMPING_HOLD_S / 0.002 + 1  # the second of damping after the run
    assert len(link.sent) == 2000 + hold and len(report.time) == 200
    assert report.time[:3] == pytest.approx([0.0, 0.02, 0.04])
    assert all(command_fault(cmd, LAYOUT) is None for cmd in link.sent)
    times = {t.after: t.time for t in runner.transitions}
    assert times[State.STAND] == pytest.approx(0.02)  # the press read before command 3, at the next step
    assert times[State.HOLD] == pytest.approx(2.52) and times[State.WALK] == pytest.approx(2.82)
    moving = [cmd.q[LAYOUT.motor] for cmd in link.sent[10:1260]]  # the stand-up: 2.5 s from 0.02 s
    assert all(np.any(a != b) for a, b in zip(moving, moving[1:], strict=False))
    assert runner.policy.episode_step == 2  # stepped at 2.82 and 2.84 s, then the fault at command 1425
    damping = runner.transitions[-1]  # damping latched: the end of the run moves nothing
    assert damping.after is State.DAMPING and damping.cause.startswith("left_knee_joint at 3.500 rad")
    assert damping.time == pytest.approx(1425 * 0.002)
    assert link.sent[1424].kp.any() and not any(cmd.kp.any() for cmd in link.sent[1425:])


def test_a_late_command_skips_the_slots_it_passed_and_keeps_the_grid() -> None:
    runner = G1Runner(OnnxPolicy(QUIET), LIMITS)
    link = ScriptedLink({}, stall_at=52)
    report = control_loop(runner, link, 25, lockstep=False, say=lambda line: None, send_hz=500.0)
    figures = report.lateness_figures()
    assert figures["messages"] + figures["skipped"] == 250 and figures["skipped"] >= 3
    assert figures["period_ms"] == pytest.approx(2.0) and figures["missed"] >= 1
    slots = np.array(report.time) / 0.002
    np.testing.assert_allclose(slots, np.round(slots), atol=1e-6)  # every command on the grid
    periods = np.floor(np.round(slots) / 10)
    assert (np.diff(periods) >= 1).all() and len(periods) >= 24  # at most one step per control period
