"""The robot's messages, and nothing else: Unitree's SDK 2 (``unitree_sdk2py``) over DDS.

The G1 publishes ``unitree_hg`` ``LowState_`` on ``rt/lowstate`` (500 Hz) and applies the ``LowCmd_``
it receives on ``rt/lowcmd``; both carry a CRC32 over their packed fields, computed by the SDK's
``CRC``, and the robot drops a ``LowCmd_`` whose CRC is wrong. This module converts them to and from
``qw_warp.robot.g1_runner``'s :class:`RobotState` and :class:`MotorCommand`, for the runner
(``scripts/deploy_g1.py``) and for the simulated robot (``scripts/sim_robot.py``) alike. The message
definitions are the SDK's own.
"""

from __future__ import annotations

import os
import pathlib
import queue
import socket
import sys
import threading
import time
import types
from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np

from configs.env import G1_MOTORS
from qw_warp.errors import ConfigError
from qw_warp.robot.g1_runner import MotorCommand, RobotState, encode_remote, parse_remote

LOWSTATE_TOPIC = "rt/lowstate"
LOWCMD_TOPIC = "rt/lowcmd"
MODE_PR = 0
"""``LowCmd_.mode_pr``: the ankles (and waist) driven as pitch and roll joints, the joints of the policy
(1 would be the parallel A/B motors)."""
MOTOR_ENABLED = 1


def sdk() -> Any:
    """The SDK's message types, channels and CRC (``ConfigError`` when the SDK is not installed)."""
    try:
        from unitree_sdk2py.core import channel
        from unitree_sdk2py.idl import default
        from unitree_sdk2py.idl.unitree_hg.msg.dds_ import LowCmd_, LowState_
        from unitree_sdk2py.utils.crc import CRC
    except ImportError as err:
        raise ConfigError(
            f"Unitree's SDK is not installed ({err}); pip install -e '.[robot]' (see README, On the robot)"
        ) from None

    return types.SimpleNamespace(
        channel=channel,
        LowCmd_=LowCmd_,
        LowState_=LowState_,
        new_cmd=default.unitree_hg_msg_dds__LowCmd_,
        new_state=default.unitree_hg_msg_dds__LowState_,
        crc=CRC(),
    )


def leave(status: int) -> NoReturn:
    """End the process now with ``status``, its output flushed, skipping the interpreter's shutdown:
    Cyclone DDS's Python binding can crash (SIGSEGV) when its entities are torn down at shutdown while
    its threads still deliver samples, which would turn a finished run or a refusal into a crash."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def check_interface(net: str) -> None:
    """``ConfigError`` unless ``net`` names a network interface of this machine."""
    names = [name for _, name in socket.if_nameindex()]
    if net not in names:
        raise ConfigError(f"--net {net!r} is not a network interface here (there are: {', '.join(names)})")


IFF_LOOPBACK = 0x8
"""Linux's flag of a loopback interface (``/sys/class/net/<name>/flags``)."""


def is_loopback(net: str) -> bool:
    """Whether the network interface ``net`` (one of this machine's) is a loopback interface, on which
    no robot can be: by its flags on Linux, elsewhere by its name."""
    flags = pathlib.Path("/sys/class/net") / net / "flags"
    if flags.is_file():
        return bool(int(flags.read_text(), 16) & IFF_LOOPBACK)
    return net.startswith("lo")


def connect(net: str, domain: int) -> Any:
    """Join DDS domain ``domain`` on the interface ``net``; the SDK."""
    check_interface(net)
    kit = sdk()
    try:
        kit.channel.ChannelFactoryInitialize(domain, net)
    except Exception as err:  # the SDK raises a bare Exception when the domain cannot start
        raise ConfigError(f"DDS could not start on --net {net} --domain {domain} ({err})") from None
    return kit


def robot_state(msg: Any, received: float) -> RobotState:
    """A ``LowState_`` as a :class:`RobotState` (its first 29 motors)."""
    motors = msg.motor_state[: len(G1_MOTORS)]
    imu = msg.imu_state
    return RobotState(
        tick=int(msg.tick),
        mode_machine=int(msg.mode_machine),
        q=np.array([m.q for m in motors]),
        dq=np.array([m.dq for m in motors]),
        tau=np.array([m.tau_est for m in motors]),
        quaternion=np.array(imu.quaternion, float),
        gyro=np.array(imu.gyroscope, float),
        accel=np.array(imu.accelerometer, float),
        remote=parse_remote(msg.wireless_remote),
        received=received,
    )


def fill_low_state(kit: Any, msg: Any, state: RobotState, crc: bool = True) -> None:
    """Write ``state`` into the ``LowState_`` ``msg``, with its CRC (``crc`` off: 0, as Unitree's
    simulator sends it)."""
    msg.tick = state.tick % 2**32
    msg.mode_machine = state.mode_machine
    msg.mode_pr = MODE_PR
    for i, motor in enumerate(msg.motor_state[: len(G1_MOTORS)]):
        motor.mode = MOTOR_ENABLED
        motor.q, motor.dq, motor.tau_est = float(state.q[i]), float(state.dq[i]), float(state.tau[i])
    msg.imu_state.quaternion = [float(x) for x in state.quaternion]
    msg.imu_state.gyroscope = [float(x) for x in state.gyro]
    msg.imu_state.accelerometer = [float(x) for x in state.accel]
    msg.wireless_remote = encode_remote(state.remote)
    msg.crc = kit.crc.Crc(msg) if crc else 0


def fill_low_cmd(kit: Any, msg: Any, cmd: MotorCommand) -> None:
    """Write ``cmd`` into the ``LowCmd_`` ``msg``: ``mode_pr`` set, ``mode_machine`` echoed, the CRC."""
    msg.mode_pr = MODE_PR
    msg.mode_machine = cmd.mode_machine
    for i, motor in enumerate(msg.motor_cmd[: len(G1_MOTORS)]):
        motor.mode = MOTOR_ENABLED if cmd.enabled[i] else 0
        motor.q, motor.dq = float(cmd.q[i]), float(cmd.dq[i])
        motor.kp, motor.kd, motor.tau = float(cmd.kp[i]), float(cmd.kd[i]), float(cmd.tau[i])
    msg.crc = kit.crc.Crc(msg)


def same_command(a: MotorCommand, b: MotorCommand) -> bool:
    """Whether ``a`` and ``b`` make the same ``LowCmd_``."""
    fields = ("q", "dq", "kp", "kd", "tau", "enabled")
    return a.mode_machine == b.mode_machine and all(
        np.array_equal(getattr(a, name), getattr(b, name)) for name in fields
    )


def motor_command(kit: Any, msg: Any, check_crc: bool = True) -> MotorCommand | None:
    """The :class:`MotorCommand` of a ``LowCmd_``, or ``None`` when its CRC is wrong (the robot drops
    it; with ``check_crc`` off, as Unitree's simulator, it is not looked at)."""
    if check_crc and kit.crc.Crc(msg) != msg.crc:
        return None
    motors = msg.motor_cmd[: len(G1_MOTORS)]
    field = lambda name: np.array([getattr(m, name) for m in motors], float)  # noqa: E731
    return MotorCommand(
        q=field("q"),
        dq=field("dq"),
        kp=field("kp"),
        kd=field("kd"),
        tau=field("tau"),
        enabled=np.array([m.mode == MOTOR_ENABLED for m in motors]),
        mode_machine=int(msg.mode_machine),
    )


class Inbox:
    """Samples of one topic as they arrive (on the SDK's listener thread), each with its arrival time
    (``time.monotonic``): the latest one, or every one in order. With ``accept``, a sample for which it
    is false is counted (:attr:`refused`) and otherwise dropped, as if it had not come."""

    def __init__(
        self,
        kit: Any,
        topic: str,
        message_type: Any,
        keep_all: bool = False,
        accept: Callable[[Any], bool] | None = None,
    ):
        self._lock = threading.Condition()
        self._latest: tuple[Any, float] | None = None
        self._all: queue.Queue[tuple[Any, float]] | None = queue.Queue() if keep_all else None
        self._accept = accept
        self.arrived = 0
        """Samples that arrived, accepted or not."""
        self.refused = 0
        """Samples that ``accept`` refused."""
        self._subscriber = kit.channel.ChannelSubscriber(topic, message_type)
        self._subscriber.Init(self._arrived, 0)

    def _arrived(self, msg: Any) -> None:
        now = time.monotonic()
        accepted = self._accept is None or self._accept(msg)
        with self._lock:
            self.arrived += 1
            if not accepted:
                self.refused += 1
                return
            self._latest = (msg, now)
            self._lock.notify_all()
        if self._all is not None:
            self._all.put((msg, now))

    def latest(self) -> tuple[Any, float] | None:
        """The last sample accepted and its arrival time."""
        with self._lock:
            return self._latest

    def wait_for(self, ready: Callable[[Any], bool], timeout: float) -> tuple[Any, float] | None:
        """The latest sample once ``ready(sample)`` holds for it, or ``None`` after ``timeout`` s."""
        with self._lock:
            if self._lock.wait_for(lambda: self._latest is not None and ready(self._latest[0]), timeout):
                return self._latest
            return None

    def close(self) -> None:
        """Stop listening (before the interpreter exits: a sample arriving during its shutdown would
        call into it)."""
        self._subscriber.Close()

    def next(self, timeout: float) -> tuple[Any, float] | None:
        """The next sample in arrival order (``keep_all`` only), or ``None`` after ``timeout`` s."""
        assert self._all is not None
        try:
            return self._all.get(timeout=timeout)
        except queue.Empty:
            return None


def publisher(kit: Any, topic: str, message_type: Any) -> Any:
    writer = kit.channel.ChannelPublisher(topic, message_type)
    writer.Init()
    return writer


class RobotLink:
    """The runner's side: ``LowState_`` in, ``LowCmd_`` out (``qw_warp.robot.g1_runner.Link``).

    A ``LowState_`` whose CRC is wrong is checked as it arrives and ignored, as if it had not come:
    waiting for one never ends on it, and once running it counts as no state. With ``check_crc`` off
    (Unitree's simulator, which sends none) every ``LowState_`` is taken as it comes."""

    def __init__(self, kit: Any, check_crc: bool = True):
        self.kit = kit
        accept = (lambda msg: kit.crc.Crc(msg) == msg.crc) if check_crc else None
        self.states = Inbox(kit, LOWSTATE_TOPIC, kit.LowState_, accept=accept)
        self.writer = publisher(kit, LOWCMD_TOPIC, kit.LowCmd_)
        self.msg = kit.new_cmd()
        self._filled: MotorCommand | None = None

    def latest(self, since: float) -> RobotState | None:
        sample = self.states.latest()
        return None if sample is None else robot_state(sample[0], sample[1] - since)

    def wait_newer(self, tick: int, timeout: float) -> RobotState | None:
        sample = self.states.wait_for(lambda msg: msg.tick > tick, timeout)
        return None if sample is None else robot_state(sample[0], sample[1])

    def send(self, cmd: MotorCommand) -> None:
        """Send ``cmd`` (the message is filled and its CRC computed again only when ``cmd`` differs
        from the last: between control steps it is mostly the same)."""
        if self._filled is None or not same_command(cmd, self._filled):
            fill_low_cmd(self.kit, self.msg, cmd)
            self._filled = cmd
        self.writer.Write(self.msg)

    def close(self) -> None:
        self.states.close()
