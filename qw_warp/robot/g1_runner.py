"""The G1 runner: a safety state machine around the policy, driven by the robot's state and its remote.

It knows the G1 (its 29 motors by joint name, its types by ``mode_machine``) and ``policy.json``; it
knows nothing of DDS: ``qw_warp.robot.g1_dds`` turns ``LowState_`` into :class:`RobotState` and
:class:`MotorCommand` into ``LowCmd_``, and ``scripts/deploy_g1.py`` runs the loop. Like the policy it
steps (``qw_warp.policy.onnx_policy``), it needs numpy and onnxruntime only.

States, each a name in the log::

    passive --start--> stand --pose reached--> hold --A--> walk
       ^                 |                       |           |
       +---- damping <---+-----------------------+-----------+   stop (select), lost LowState_, tilt,
                                                                 joint out of range, non-finite action,
                                                                 a command that fails its check

* ``passive`` and ``damping``: every motor damps (kp 0, the policy's kd). ``passive`` is the start,
  ``damping`` follows a stop or a fault; from either only the start button leaves, to ``stand``.
* ``stand``: from where the joints are to the standing pose of ``policy.json`` (legs and held joints),
  a smooth step of at least ``stand_s`` that no joint follows faster than ``stand_speed``.
* ``hold``: the standing pose, until the operator presses A.
* ``walk``: the policy at 50 Hz, its command from the sticks (vx, vy, yaw rate), K and the base height.

From ``walk`` (and ``stand``, ``hold``) the runner goes to ``damping`` on the stop button, when
``LowState_`` is older than ``lost_after`` control periods, when the pelvis tilts past ``max_tilt``,
when a joint leaves its range by more than ``joint_margin``, or (in ``walk``) when the policy returns a
non-finite action or not one per leg joint; the checks are :func:`fault`, apart from the control law.
Nothing but the start button leaves ``damping``, and nothing but A leaves ``hold``: no command brings
the robot back to walking without the operator.

The runner sends ``LowCmd_`` more often than the policy steps (:func:`control_loop`: by default
:data:`SEND_HZ` a second, ten per control period): between two control steps :meth:`G1Runner.between`
checks the latest state as a step does and sends the command of the state the runner is in, so that a
fault reaches the next ``LowCmd_``. Every ``LowCmd_`` the runner sends is made by
:meth:`G1Runner.outgoing`, which checks it (:func:`command_fault`: finite numbers, gains and torques
within ``policy.json``'s limits, targets within what the policy can ask for) and sends damping instead of
one that fails, which latches as a fault does. However :func:`control_loop` ends (its steps done, Ctrl-C,
SIGTERM or SIGHUP, or an exception in the policy, the observation or the messages), the runner goes to
damping and sends it for :data:`DAMPING_HOLD_S`; an exception is then reported.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import math
import os
import pathlib
import signal
import struct
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from configs.env import G1_MOTORS
from qw_warp.errors import ConfigError, exception_line
from qw_warp.policy.onnx_policy import OnnxPolicy, projected_gravity

_WAIST_ROLL_PITCH = ("waist_roll_joint", "waist_pitch_joint")
_WRISTS = tuple(f"{side}_wrist_{axis}_joint" for side in ("left", "right") for axis in ("pitch", "yaw"))
G1_TYPES: dict[int, tuple[str, tuple[str, ...]]] = {
    **{m: ("G1 with 23 motors", _WAIST_ROLL_PITCH + _WRISTS) for m in (1, 4, 10)},
    **{m: ("G1 with 29 motors", ()) for m in (2, 5, 11, 13, 15)},
    **{m: ("G1 with 29 motors and a locked waist", _WAIST_ROLL_PITCH) for m in (3, 6, 12, 14, 16)},
    9: ("G1 dual-arm (no legs)", G1_MOTORS[:15]),
}
"""``mode_machine`` (what ``LowState_`` reports) -> the G1 type and the motors it lacks, as the table of
Unitree's ``g1_description`` gives them."""

SIM_MODE_MACHINE = 5
"""The ``mode_machine`` of the G1 the menagerie model is (29 motors, rev 1.0): ``sim_robot.py``'s."""

REMOTE_KEYS = ("R1", "L1", "start", "select", "R2", "L2", "F1", "F2", "A", "B", "X", "Y")
REMOTE_KEYS += ("up", "right", "down", "left")
"""Bits 0-15 of the 16-bit key word at bytes 2-3 of ``wireless_remote``."""
_REMOTE_AXES = {"lx": 4, "rx": 8, "ry": 12, "ly": 20}
"""Byte offsets of the stick axes (little-endian float32) in ``wireless_remote``."""
REMOTE_BYTES = 40


class State(enum.Enum):
    PASSIVE = "passive"
    STAND = "stand"
    HOLD = "hold"
    WALK = "walk"
    DAMPING = "damping"


ACTIVE = (State.STAND, State.HOLD, State.WALK)
"""The states that move the robot, which every fault ends."""


@dataclasses.dataclass(frozen=True)
class Remote:
    """The remote's sticks (each in [-1, 1]; ly up and lx right positive) and the keys held down."""

    lx: float = 0.0
    ly: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    keys: frozenset[str] = frozenset()


def parse_remote(data: bytes | list[int]) -> Remote:
    """The remote in ``LowState_.wireless_remote`` (40 bytes).

    The layout is Unitree's (the SDK's ``utils/joystick.py`` reads the same bytes, but imports pygame
    and low-passes the sticks, so it is not used): a 16-bit key word at bytes 2-3 (bit order
    :data:`REMOTE_KEYS`), the sticks as float32 at bytes 4 (lx), 8 (rx), 12 (ry) and 20 (ly).
    """
    raw = bytes(data)
    (word,) = struct.unpack_from("<H", raw, 2)
    axes = {name: struct.unpack_from("<f", raw, offset)[0] for name, offset in _REMOTE_AXES.items()}
    keys = frozenset(key for bit, key in enumerate(REMOTE_KEYS) if word >> bit & 1)
    return Remote(keys=keys, **axes)


def encode_remote(remote: Remote) -> list[int]:
    """``wireless_remote``'s 40 bytes for ``remote`` (the inverse of :func:`parse_remote`)."""
    raw = bytearray(REMOTE_BYTES)
    struct.pack_into("<H", raw, 2, sum(1 << REMOTE_KEYS.index(key) for key in remote.keys))
    for name, offset in _REMOTE_AXES.items():
        struct.pack_into("<f", raw, offset, getattr(remote, name))
    return list(raw)


STICKS = ("lx", "ly", "rx", "ry")
DEMO_REMOTE = [
    {"t": 0.5, "keys": ["start"]},
    {"t": 0.7},
    {"t": 4.0, "keys": ["A"]},
    {"t": 4.2, "ly": 0.43},
]
"""The remote when no script is given: stand up at 0.5 s (on the gantry, which lets go at 3.5 s), walk
at 4 s, at 0.4 m/s from 4.2 s (``ly`` 0.43 past the 0.05 deadband of a policy whose vx range ends at
1 m/s)."""


@dataclasses.dataclass(frozen=True)
class ScriptedRemote:
    """The remote over time: from each entry's ``t`` (s since the runner's first ``LowCmd_``) until the
    next, the sticks it names (others keep their value) and the keys it lists held down."""

    entries: tuple[tuple[float, Remote], ...]

    @classmethod
    def from_entries(cls, entries: Any, where: str) -> ScriptedRemote:
        """From a list of ``{"t": s, "lx"/"ly"/"rx"/"ry": [-1, 1], "keys": [...]}`` objects in time order;
        ``ConfigError`` naming ``where`` for anything else."""
        if not isinstance(entries, list) or not entries:
            raise ConfigError(f"{where}: a scripted remote is a non-empty JSON list of entries")
        sticks = dict.fromkeys(STICKS, 0.0)
        out, last = [], -np.inf
        for i, entry in enumerate(entries):
            if not isinstance(entry, dict):
                raise ConfigError(f"{where}: entry {i} is not an object")
            unknown = set(entry) - {"t", "keys", *STICKS}
            if unknown:
                raise ConfigError(f"{where}: entry {i} has unknown field(s) {', '.join(sorted(unknown))}")
            t = entry.get("t")
            if not isinstance(t, int | float) or isinstance(t, bool) or not np.isfinite(t) or t < last:
                raise ConfigError(f"{where}: entry {i} needs a finite time t (s) no earlier than the last")
            for name in STICKS:
                if name in entry:
                    value = entry[name]
                    if not isinstance(value, int | float) or isinstance(value, bool) or not -1 <= value <= 1:
                        raise ConfigError(f"{where}: entry {i}'s {name} must be a number in [-1, 1]")
                    sticks[name] = float(value)
            keys = entry.get("keys", [])
            if not isinstance(keys, list) or any(key not in REMOTE_KEYS for key in keys):
                raise ConfigError(f"{where}: entry {i}'s keys must be a list of {', '.join(REMOTE_KEYS)}")
            out.append((float(t), Remote(keys=frozenset(keys), **sticks)))
            last = t
        return cls(tuple(out))

    @classmethod
    def read(cls, path: pathlib.Path) -> ScriptedRemote:
        from qw_warp.files import read_json

        return cls.from_entries(read_json(path, "--remote"), f"--remote {path}")

    def at(self, t: float) -> Remote:
        current = Remote()
        for start, remote in self.entries:
            if start > t:
                break
            current = remote
        return current


@dataclasses.dataclass
class RobotState:
    """One ``LowState_``: motors in ``configs.env.G1_MOTORS`` order, the pelvis IMU and the remote."""

    tick: int
    """The robot's millisecond counter."""
    mode_machine: int
    q: np.ndarray
    """``[29]`` joint positions (rad)."""
    dq: np.ndarray
    """``[29]`` joint velocities (rad/s)."""
    tau: np.ndarray
    """``[29]`` estimated joint torques (N m)."""
    quaternion: np.ndarray
    """``[4]`` pelvis orientation (w, x, y, z), pelvis to world."""
    gyro: np.ndarray
    """``[3]`` pelvis angular velocity in the pelvis frame (rad/s)."""
    accel: np.ndarray
    """``[3]`` specific force in the pelvis frame (m/s^2; +9.81 up at rest)."""
    remote: Remote
    received: float = 0.0
    """When it arrived, on the runner's clock (s)."""


@dataclasses.dataclass
class MotorCommand:
    """One ``LowCmd_``'s motor part, in ``configs.env.G1_MOTORS`` order: the motor drivers apply
    ``tau = kp (q - q_measured) + kd (dq - dq_measured) + tau_ff`` to every enabled motor."""

    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray
    enabled: np.ndarray
    """``[29]`` bool: the motor's mode (1 enabled, 0 off)."""
    mode_machine: int
    """Echoed from ``LowState_``, as the robot expects."""


@dataclasses.dataclass(frozen=True)
class MotorLayout:
    """The policy's joints on the G1's motors: the 12 leg joints first, then the held joints."""

    names: tuple[str, ...]
    motor: np.ndarray
    """``[n]`` motor index of each joint."""
    kp: np.ndarray
    kd: np.ndarray
    """``[n]`` the gains of ``policy.json``: the most the runner ever commands."""
    effort: np.ndarray
    """``[n]`` effort limits (N m)."""
    stand: np.ndarray
    """``[n]`` the standing pose: ``standing_pose`` for the legs, each held joint's target."""
    low: np.ndarray
    high: np.ndarray
    """``[n]`` joint range (rad)."""
    reach_low: np.ndarray
    reach_high: np.ndarray
    """``[n]`` the targets a command may hold (rad): a held joint's range; for a policy joint, its range
    widened to all that its clipped action reaches from the standing pose (``standing_pose +-
    action_clip x action_scale``). A PD target past the joint's stop presses the joint against it, as
    the policy did in training (``q_des`` is not clamped there), so the runner sends the policy's
    targets as they come; one beyond what the policy can ask for is no policy's and goes to damping."""

    @classmethod
    def from_policy(cls, meta: dict[str, Any]) -> MotorLayout:
        """From a ``policy.json`` that passed ``qw_warp.policy.folder``'s check; ``ConfigError`` if a
        joint is not a G1 motor."""
        entries = [*meta["pd_gains"], *meta["held_joints"]]
        names = [e["joint"] for e in entries]
        unknown = [n for n in names if n not in G1_MOTORS]
        if unknown:
            raise ConfigError(f"policy.json commands joints that are not G1 motors: {', '.join(unknown)}")
        ranges = np.array([e["joint_range"] for e in entries], float)
        stand = np.array([*meta["standing_pose"], *(e["target"] for e in meta["held_joints"])], float)
        reach = np.zeros(len(entries))
        reach[: len(meta["pd_gains"])] = float(meta["action_clip"]) * float(meta["action_scale"])
        return cls(
            names=tuple(names),
            motor=np.array([G1_MOTORS.index(n) for n in names]),
            kp=np.array([e["kp"] for e in entries], float),
            kd=np.array([e["kd"] for e in entries], float),
            effort=np.array([e["effort_limit"] for e in entries], float),
            stand=stand,
            low=ranges[:, 0],
            high=ranges[:, 1],
            reach_low=np.minimum(ranges[:, 0], stand - reach),
            reach_high=np.maximum(ranges[:, 1], stand + reach),
        )


def check_robot_motors(layout: MotorLayout, mode_machine: int) -> str:
    """The robot's type for ``mode_machine``; ``ConfigError`` if it lacks a motor the policy commands
    or is not a G1 this runner knows."""
    if mode_machine not in G1_TYPES:
        raise ConfigError(
            f"the robot reports mode_machine {mode_machine}, not a G1 type this runner knows "
            f"({', '.join(map(str, sorted(G1_TYPES)))})"
        )
    kind, absent = G1_TYPES[mode_machine]
    missing = [name for name in layout.names if name in absent]
    if missing:
        raise ConfigError(
            f"the robot's motors do not match policy.json: mode_machine {mode_machine} is a {kind}, "
            f"without {', '.join(missing)}, which the policy commands"
        )
    return kind


@dataclasses.dataclass(frozen=True)
class SafetyLimits:
    """Where the runner stops (goes to ``damping``), and how it stands up."""

    lost_after: float = 3.0
    """``LowState_`` this many control periods old (or older) is lost."""
    max_tilt: float = 0.5
    """Largest angle (rad) between the pelvis's z axis and the vertical."""
    joint_margin: float = 0.1
    """How far (rad) a joint may read outside its range."""
    stand_s: float = 2.5
    """Shortest stand-up (s)."""
    stand_speed: float = 1.0
    """Fastest joint motion of the stand-up (rad/s)."""


def tilt(quaternion: np.ndarray) -> float:
    """Angle (rad) between the body's z axis and the vertical, for a (w, x, y, z) orientation."""
    up = -projected_gravity(quaternion)[2]
    return math.acos(max(-1.0, min(1.0, up)))


def fault(
    state: RobotState | None,
    age_periods: float,
    layout: MotorLayout,
    limits: SafetyLimits,
    targets: np.ndarray | None = None,
) -> str | None:
    """Why the robot must stop now, or ``None``: every way into damping but the stop button.

    Args:
        state: the latest robot state (``None``: none yet).
        age_periods: how old it is, in control periods.
        layout: the commanded joints and their ranges.
        limits: the limits.
        targets: the policy's joint targets this step (walking only).
    """
    if state is None or not age_periods < limits.lost_after:
        return f"LowState_ lost (none for {limits.lost_after:g} control periods)"
    angle = tilt(state.quaternion) if np.all(np.isfinite(state.quaternion)) else math.nan
    if not angle <= limits.max_tilt:
        return f"tilt {angle:.2f} rad past {limits.max_tilt:g} rad"
    q = state.q[layout.motor]
    outside = ~((q >= layout.low - limits.joint_margin) & (q <= layout.high + limits.joint_margin))
    if outside.any():
        j = int(np.argmax(outside))
        return (
            f"{layout.names[j]} at {q[j]:.3f} rad, outside its range [{layout.low[j]:.3f}, "
            f"{layout.high[j]:.3f}] by more than {limits.joint_margin:g} rad"
        )
    if targets is not None and targets.shape != (12,):
        return f"the policy returned {targets.size} actions, not 12"
    if targets is not None and not np.all(np.isfinite(targets)):
        return "the policy returned a non-finite action"
    return None


def command_fault(cmd: MotorCommand, layout: MotorLayout) -> str | None:
    """Why ``cmd`` must not go to the robot, or ``None``: every ``LowCmd_`` the runner sends passes this
    check first (``G1Runner.outgoing``), whatever state and rate it is sent at.

    A command is good when its targets, velocities, gains and feed-forward torques are finite numbers,
    one per motor; only the motors ``policy.json`` commands are enabled or given gains or torque; each
    of those has gains within ``[0, policy.json's]``, a torque within its effort limit, and, where it
    holds a position (kp > 0), a target within its joint range, or for a policy joint within what the
    policy can ask for (:attr:`MotorLayout.reach_low`).
    """
    n = len(G1_MOTORS)
    for name in ("q", "dq", "kp", "kd", "tau"):
        values = np.asarray(getattr(cmd, name), float)
        if values.shape != (n,):
            return f"its {name} holds {values.size} values, not one per motor ({n})"
        bad = ~np.isfinite(values)
        if bad.any():
            m = int(np.argmax(bad))
            return f"its {name} of {G1_MOTORS[m]} is {values[m]}, not a finite number"
    commanded = np.zeros(n, bool)
    commanded[layout.motor] = True
    stray = ~commanded & (np.asarray(cmd.enabled, bool) | (cmd.kp != 0) | (cmd.kd != 0) | (cmd.tau != 0))
    if stray.any():
        return f"it drives {G1_MOTORS[int(np.argmax(stray))]}, which policy.json does not command"
    motor = layout.motor
    rules = (
        ("kp", cmd.kp[motor], 0.0, layout.kp),
        ("kd", cmd.kd[motor], 0.0, layout.kd),
        ("tau", cmd.tau[motor], -layout.effort, layout.effort),
    )
    for name, values, low, high in rules:
        outside = ~((values >= low) & (values <= high))
        if outside.any():
            j = int(np.argmax(outside))
            return (
                f"its {name} of {layout.names[j]} is {values[j]:g}, outside "
                f"[{np.broadcast_to(low, values.shape)[j]:g}, {high[j]:g}] (policy.json's limits)"
            )
    q = cmd.q[motor]
    outside = (cmd.kp[motor] > 0) & ~((q >= layout.reach_low) & (q <= layout.reach_high))
    if outside.any():
        j = int(np.argmax(outside))
        return (
            f"its target of {layout.names[j]} is {q[j]:.3f} rad, outside "
            f"[{layout.reach_low[j]:.3f}, {layout.reach_high[j]:.3f}] (the joint's range and what the "
            "policy's clipped action reaches)"
        )
    return None


@dataclasses.dataclass(frozen=True)
class StandUp:
    """A smooth step (``3 s^2 - 2 s^3``) from ``start`` to ``goal`` ``[n]`` over ``duration`` seconds;
    its fastest joint moves at ``1.5 |goal - start| / duration``."""

    start: np.ndarray
    goal: np.ndarray
    duration: float

    @classmethod
    def towards(cls, start: np.ndarray, goal: np.ndarray, limits: SafetyLimits) -> StandUp:
        """The stand-up of at least ``limits.stand_s`` that keeps every joint under
        ``limits.stand_speed``."""
        distance = float(np.max(np.abs(goal - start)))
        return cls(start, goal, max(limits.stand_s, 1.5 * distance / limits.stand_speed))

    def target(self, t: float) -> np.ndarray:
        s = min(max(t / self.duration, 0.0), 1.0)
        return self.start + (self.goal - self.start) * (3 * s * s - 2 * s * s * s)


@dataclasses.dataclass(frozen=True)
class Sticks:
    """How the remote becomes the policy's command ``[vx, vy, yaw_rate, base_height, K]``: ly, lx and
    rx set vx, vy and the yaw rate (full stick: the ends of ``policy.json``'s ranges) past a deadband;
    ry turns K at ``k_rate`` per second at full stick; up and down step the base height."""

    ranges: dict[str, tuple[float, float]]
    deadband: float = 0.05
    k_rate: float = 0.5
    height_step: float = 0.01

    def axis(self, value: float, name: str) -> float:
        """Stick ``value`` (in [-1, 1]) as a command within ``ranges[name]``: 0 inside the deadband,
        then linear to the range's end."""
        magnitude = (abs(value) - self.deadband) / (1.0 - self.deadband)
        if not magnitude > 0.0:  # inside the deadband (or not a number)
            return 0.0
        low, high = self.ranges[name]
        return min(magnitude, 1.0) * (high if value > 0 else low)

    def command(self, remote: Remote, pressed: frozenset[str], last: np.ndarray, dt: float) -> np.ndarray:
        """The command after ``last`` for this ``remote`` (``pressed``: keys that went down this step)."""
        k_low, k_high = self.ranges["K"]
        h_low, h_high = self.ranges["base_height"]
        k = last[4] + self.k_rate * dt * self.axis(remote.ry, "unit")
        height = last[3] + self.height_step * (("up" in pressed) - ("down" in pressed))
        return np.array(
            [
                self.axis(remote.ly, "vx"),
                0.0 - self.axis(remote.lx, "vy"),
                0.0 - self.axis(remote.rx, "yaw_rate"),
                min(max(height, h_low), h_high),
                min(max(k, k_low), k_high),
            ]
        )


def command_ranges(meta: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """``policy.json``'s command ranges, with the ``unit`` range [-1, 1] of the K knob's stick."""
    ranges = {name: (float(low), float(high)) for name, (low, high) in meta["command_ranges"].items()}
    return {**ranges, "unit": (-1.0, 1.0)}


@dataclasses.dataclass(frozen=True)
class Transition:
    time: float
    tick: int
    before: State
    after: State
    cause: str

    def line(self) -> str:
        return f"[{self.time:8.3f} s] {self.before.value} -> {self.after.value}: {self.cause}"


class G1Runner:
    """The state machine, the policy and the remote, stepped once per control period.

    Args:
        policy: the policy (one walk).
        limits: the safety limits.
        sticks: the remote's mapping (default: :class:`Sticks` on ``policy.json``'s command ranges).
    """

    def __init__(self, policy: OnnxPolicy, limits: SafetyLimits, sticks: Sticks | None = None):
        self.policy = policy
        self.layout = MotorLayout.from_policy(policy.meta)
        self.limits = limits
        self.sticks = sticks or Sticks(command_ranges(policy.meta))
        self.dt = policy.control_dt
        self.state = State.PASSIVE
        self.transitions: list[Transition] = []
        self.command = np.asarray(policy.meta["nominal_command"], float)
        """The policy's command ``[5]``, kept in every state (K and the height can be set in hold)."""
        self.keys: frozenset[str] | None = None
        """The keys held at the last step (``None`` before the first: keys held then are no press)."""
        self.stand_up: StandUp | None = None
        self.entered = 0.0
        self.targets: np.ndarray | None = None
        """The last walking step's leg targets ``[12]``."""

    def _go(self, after: State, cause: str, now: float, robot: RobotState | None) -> None:
        self.transitions.append(Transition(now, robot.tick if robot else -1, self.state, after, cause))
        self.state, self.entered = after, now
        if after is State.STAND:
            assert robot is not None
            start = np.clip(robot.q[self.layout.motor], self.layout.low, self.layout.high)
            self.stand_up = StandUp.towards(start, self.layout.stand, self.limits)
        if after is State.WALK:
            self.policy.restart()

    def _age(self, robot: RobotState | None, now: float) -> float:
        """How old ``robot`` is at ``now``, in control periods (none: infinitely)."""
        return math.inf if robot is None else (now - robot.received) / self.dt

    def _watch(self, robot: RobotState | None, now: float) -> None:
        """In a state that moves the robot, the stop button and :func:`fault` on the latest state."""
        if self.state not in ACTIVE:
            return
        remote = robot.remote if robot is not None else Remote()
        age = self._age(robot, now)
        cause = "stop button" if "select" in remote.keys else fault(robot, age, self.layout, self.limits)
        if cause is not None:
            self._go(State.DAMPING, cause, now, robot)

    def step(self, robot: RobotState | None, now: float) -> MotorCommand:
        """One control period at ``now`` (s, the runner's clock) with the latest robot state: the
        transitions it causes (appended to :attr:`transitions`), then the command of the state reached."""
        remote = robot.remote if robot is not None else Remote()
        pressed = frozenset() if self.keys is None else remote.keys - self.keys
        self.keys = remote.keys
        self.command = self.sticks.command(remote, pressed, self.command, self.dt)
        age = self._age(robot, now)
        self._watch(robot, now)
        if self.state in (State.PASSIVE, State.DAMPING):
            fresh = robot is not None and age < self.limits.lost_after
            if "start" in pressed and "select" not in remote.keys and fresh:
                self._go(State.STAND, "start button", now, robot)
        elif self.state is State.STAND and now - self.entered >= self.stand_up.duration:
            self._go(State.HOLD, "standing pose reached", now, robot)
        elif self.state is State.HOLD and "A" in pressed:
            self._go(State.WALK, "A button", now, robot)
        if self.state is State.WALK:
            assert robot is not None
            self.targets = self._walk_targets(robot)
            cause = fault(robot, age, self.layout, self.limits, self.targets)
            if cause is not None:
                self._go(State.DAMPING, cause, now, robot)
        return self.outgoing(now, robot)

    def between(self, robot: RobotState | None, now: float) -> MotorCommand:
        """A command between two control steps, at ``now`` with the latest robot state: the stop button
        and the faults checked on that state (so that a fault reaches the next ``LowCmd_``, not the next
        control period), then the command of the state the runner is in, the stand-up's target moving on
        with ``now``, the policy's targets those of the last step."""
        self._watch(robot, now)
        return self.outgoing(now, robot)

    def _walk_targets(self, robot: RobotState) -> np.ndarray:
        legs = self.layout.motor[:12]
        obs = self.policy.observation(
            robot.gyro, projected_gravity(robot.quaternion), robot.q[legs], robot.dq[legs], self.command
        )
        self.policy.push(obs[None])
        return self.policy.infer()[0]

    def outgoing(self, now: float, robot: RobotState | None) -> MotorCommand:
        """The ``LowCmd_`` of the state the runner is in at ``now``, checked (:func:`command_fault`):
        every command the runner sends is made here. One that fails the check is replaced by damping,
        which latches as every fault does; should damping itself fail it (a layout that never passed
        ``policy.json``'s check), every motor is switched off."""
        cmd = self._motor_command(now, robot)
        cause = command_fault(cmd, self.layout)
        if cause is None:
            return cmd
        self._go(State.DAMPING, f"a bad command withheld: {cause}", now, robot)
        cmd = self._motor_command(now, robot)
        if command_fault(cmd, self.layout) is None:
            return cmd
        off = np.zeros(len(G1_MOTORS))
        return MotorCommand(off, off, off, off, off, np.zeros(len(G1_MOTORS), bool), cmd.mode_machine)

    def _motor_command(self, now: float, robot: RobotState | None) -> MotorCommand:
        """The command of the state the runner is in: damping, the stand-up, the standing pose, or the
        policy's leg targets as they come (:attr:`MotorLayout.reach_low`)."""
        n = len(G1_MOTORS)
        layout = self.layout
        cmd = MotorCommand(
            q=np.zeros(n),
            dq=np.zeros(n),
            kp=np.zeros(n),
            kd=np.zeros(n),
            tau=np.zeros(n),
            enabled=np.zeros(n, bool),
            mode_machine=robot.mode_machine if robot is not None else 0,
        )
        cmd.enabled[layout.motor] = True
        cmd.kd[layout.motor] = layout.kd
        if self.state in (State.PASSIVE, State.DAMPING):
            return cmd  # damping: kp 0, the policy's kd, no target
        cmd.kp[layout.motor] = layout.kp
        if self.state is State.STAND:
            cmd.q[layout.motor] = self.stand_up.target(now - self.entered)
        else:
            cmd.q[layout.motor] = layout.stand
        if self.state is State.WALK:
            cmd.q[layout.motor[:12]] = self.targets
        return cmd

    def stop(self, now: float, cause: str) -> None:
        """Go to ``damping`` (from a state that moves the robot) for ``cause``."""
        if self.state in ACTIVE:
            self._go(State.DAMPING, cause, now, None)

    def status(self) -> str:
        """The current state and command, for the once-a-second line."""
        vx, vy, yaw, height, k = self.command
        return (
            f"{self.state.value:8s} vx {vx:+.2f} m/s  vy {vy:+.2f} m/s  yaw {yaw:+.2f} rad/s  "
            f"height {height:.3f} m  K {k:.2f}"
        )


class Link(Protocol):
    """Where the runner's states come from and its commands go (``qw_warp.robot.g1_dds.RobotLink``)."""

    def latest(self, since: float) -> RobotState | None:
        """The latest robot state, its ``received`` on the clock that started at ``since``
        (``time.monotonic``)."""

    def wait_newer(self, tick: int, timeout: float) -> RobotState | None:
        """The first state with a tick past ``tick``, or ``None`` after ``timeout`` s."""

    def send(self, cmd: MotorCommand) -> None: ...


def use_realtime_priority(priority: int) -> None:
    """Run this process under Linux's ``SCHED_FIFO`` at ``priority`` (1-99) so that other work on the
    machine does not delay its deadlines; ``ConfigError`` where that is not permitted (it needs root
    or ``CAP_SYS_NICE``)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as err:
        raise ConfigError(f"--rt-priority {priority}: SCHED_FIFO is not available here ({err})") from None


def stop_on_terminate() -> None:
    """Make SIGTERM (``kill``) and SIGHUP (the terminal closing) interrupt this process as Ctrl-C does,
    so that a runner told to stop goes to damping (and a simulator writes its ``--out``) before it
    exits, where either signal would end it at once."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    for number in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(number, interrupt)


LOCKSTEP_WAIT_S = 1.0
"""How long a lockstep runner waits for the next state before it counts the period as missing."""
SEND_HZ = 500.0
"""How many ``LowCmd_`` a second the runner sends by default, the policy stepping at its own control rate
in between: Unitree's own low-level examples send one every 2 ms, and Unitree's simulator applies each
``LowCmd_`` once, holding its torque until the next (the README, "On the robot")."""
SEND_HZ_RANGE = (50.0, 1000.0)


def messages_per_step(send_hz: float, control_dt: float) -> int:
    """How many ``LowCmd_`` go out per control period at ``send_hz``; ``ConfigError`` unless that is a
    whole number."""
    count = send_hz * control_dt
    if not count >= 1 or abs(count - round(count)) > 1e-9:
        raise ConfigError(
            f"--send-hz {send_hz:g} must be a whole multiple of the policy's control rate "
            f"({1 / control_dt:g} Hz)"
        )
    return int(round(count))


@dataclasses.dataclass
class LoopReport:
    """What one run of :func:`control_loop` did, per control step, per message and in sum."""

    period: float
    """The time between two ``LowCmd_`` (s)."""
    time: list[float] = dataclasses.field(default_factory=list)
    state: list[str] = dataclasses.field(default_factory=list)
    command: list[list[float]] = dataclasses.field(default_factory=list)
    """The policy's command ``[5]`` at each control step."""
    lateness: list[float] = dataclasses.field(default_factory=list)
    """Real time only: how late (s) each ``LowCmd_`` was sent, after its deadline."""
    skipped: int = 0
    """Real time only: ``LowCmd_`` never sent, their deadline passed by more than a period."""
    error: str | None = None
    """The exception that ended the loop (its type and message), if one did."""

    def lateness_figures(self) -> dict[str, float | int]:
        """p50, p99 and the worst lateness (ms) over the messages, those late by more than a period
        (missed) and those skipped."""
        late = np.asarray(self.lateness) * 1e3
        if late.size == 0:
            return {}
        return {
            "messages": int(late.size),
            "period_ms": 1e3 * self.period,
            "p50_ms": float(np.percentile(late, 50)),
            "p99_ms": float(np.percentile(late, 99)),
            "worst_ms": float(late.max()),
            "missed": int((late > 1e3 * self.period).sum()),
            "skipped": self.skipped,
        }


DAMPING_HOLD_S = 1.0
"""How long (s) a runner keeps sending damping when it stops, whatever stopped it: a single last
command could be lost, and the robot keeps the last one it got."""


def control_loop(
    runner: G1Runner,
    link: Link,
    steps: int | None,
    lockstep: bool,
    say: Callable[[str], None],
    send_hz: float | None = None,
) -> LoopReport:
    """Send ``runner``'s command ``send_hz`` times a second (default: once per control period), stepping
    it once per control period, for ``steps`` control periods (``None``: until interrupted), then damp.

    Every message has its slot on a grid of ``1 / send_hz``; the first of each control period is a control
    step (:meth:`G1Runner.step`), the others :meth:`G1Runner.between`, which checks the latest state too.
    In real time (the robot's way) each message has its slot's deadline on ``time.monotonic`` and takes
    the latest state; one that leaves more than a period late skips the slots whose deadlines it passed
    (the grid stays; a control period without its slot steps at the first slot it has). In ``lockstep``
    (``sim_robot.py --lockstep``) each message waits for the state that answers the last; the clock is the
    slot count, and a state that does not come within :data:`LOCKSTEP_WAIT_S` leaves the slot without one.
    Transitions and, once a second, the command go to ``say``.

    However the loop ends (its steps done, Ctrl-C or a signal, or an exception anywhere in it: the
    policy, the observation, the messages), the runner goes to damping and sends it for
    :data:`DAMPING_HOLD_S`; an exception is then in the report's ``error``.
    """
    per_step = messages_per_step(send_hz or 1.0 / runner.dt, runner.dt)
    period = runner.dt / per_step
    report = LoopReport(period)
    start = time.monotonic()
    robot: RobotState | None = None
    shown = 0
    slot = 0
    stepped = -1  # the control period last stepped
    try:
        while steps is None or slot < steps * per_step:
            now = slot * period
            if lockstep:
                newer = link.wait_newer(robot.tick if robot else -1, LOCKSTEP_WAIT_S)
                if newer is not None:
                    robot = dataclasses.replace(newer, received=now)
            else:
                time.sleep(max(0.0, start + now - time.monotonic()))
                robot = link.latest(start)
            control = slot // per_step != stepped
            if control:
                stepped = slot // per_step
            link.send(runner.step(robot, now) if control else runner.between(robot, now))
            slot += 1
            if not lockstep:
                sent = time.monotonic() - start
                report.lateness.append(sent - now)
                behind = int(sent / period) - slot  # slots whose deadline passed by more than a period
                if behind > 0:
                    report.skipped += behind
                    slot += behind
            if control:
                report.time.append(now)
                report.state.append(runner.state.value)
                report.command.append([float(c) for c in runner.command])
                if (len(report.time) - 1) % int(round(1.0 / runner.dt)) == 0:
                    say(f"[{now:8.3f} s] {runner.status()}")
            for transition in runner.transitions[shown:]:
                say(transition.line())
            shown = len(runner.transitions)
    except KeyboardInterrupt:
        say("interrupted")
    except Exception as err:  # whatever it is, the robot must not keep the last command
        report.error = exception_line(err)
    now = (slot * period) if lockstep else time.monotonic() - start
    runner.stop(now, "the runner stops" if report.error is None else f"an error: {report.error}")
    failure = hold_damping(runner, link, robot, now, period)
    if report.error is None and failure is not None:
        report.error = f"damping could not be sent ({failure})"
    for transition in runner.transitions[shown:]:
        say(transition.line())
    return report


def hold_damping(
    runner: G1Runner, link: Link, robot: RobotState | None, now: float, period: float
) -> str | None:
    """Send the runner's command (damping: it has stopped) every ``period`` for :data:`DAMPING_HOLD_S`
    of wall time, through a second Ctrl-C and past a send that fails; returns the first failure
    (:func:`qw_warp.errors.exception_line`), if any."""
    failure = None
    start = time.monotonic()
    for i in range(int(math.ceil(DAMPING_HOLD_S / period)) + 1):
        with contextlib.suppress(KeyboardInterrupt):  # stopping already
            time.sleep(max(0.0, start + i * period - time.monotonic()))
        try:
            link.send(runner.outgoing(now + i * period, robot))
        except Exception as err:  # the next period tries again
            failure = failure or exception_line(err)
    return failure
