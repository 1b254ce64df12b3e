"""A MuJoCo G1 that speaks the robot's DDS messages, to run deploy_g1.py against before the robot.

    python scripts/sim_robot.py policies/quiet --net lo &
    python scripts/deploy_g1.py policies/quiet --net lo

It publishes ``unitree_hg`` ``LowState_`` on ``rt/lowstate`` (motor q, dq and estimated torque; the
pelvis IMU's quaternion, gyro and accelerometer; ``wireless_remote`` from a script) and applies every
``LowCmd_`` from ``rt/lowcmd`` whose CRC is right with the motor drivers' law ``tau = kp (q* - q) +
kd (dq* - dq) + tau_ff``, clamped to the effort limits, at every physics step (1 kHz by default). The
model is play_mujoco.py's, from the policy's ``policy.json``. Time starts at the runner's first
``LowCmd_``: the remote script and the faults count from there; the pelvis hangs from a gantry until
``--gantry-s``.

In real time (the default) it publishes ``LowState_`` at ``--state-hz`` (250 Hz; the robot's is 500). With
``--lockstep`` it advances one control period per ``LowCmd_`` and then publishes one ``LowState_``:
with ``deploy_g1.py --lockstep`` the walk is the same on any machine, however loaded. ``--out`` writes
what it applied and, with ``--measure-from``, the walk's speed and foot impacts (the evaluation's
summary, measured by FootMeter).

``--like unitree-mujoco`` behaves towards the runner as Unitree's simulator (``unitree_mujoco``'s
``simulate_python``) does: ``LowState_`` without a CRC, with tick and mode_machine 0, from a timer every
physics step whether or not the physics kept up; every ``LowCmd_`` applied as it comes, whatever its CRC:
the drivers' law evaluated once, on the joint state at the start of the last physics step, its torque
held until the next ``LowCmd_``; one physics step per 1 / ``--physics-hz`` of wall time, falling behind
the clock rather than catching up. Its physics runs at 500 Hz by default (``SIMULATE_DT = 0.002``;
``--physics-hz 200`` is unitree_mujoco's shipped 0.005). Run ``deploy_g1.py --sim unitree-mujoco``
against it.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time
from typing import Literal

import numpy as np
import tyro

from qw_warp.checks import check_finite, check_output_file
from qw_warp.cli import run
from qw_warp.errors import EXIT_STATUS, ConfigError, QwWarpError, error_line
from qw_warp.policy.folder import check_policy_folder

LOCKSTEP_IDLE_S = 2.0
"""A lockstep simulation ends when no LowCmd_ has come for this long (the runner has stopped)."""
WAITING_STATE_S = 0.05
"""Before the runner's first LowCmd_, the initial LowState_ goes out this often in lockstep."""


@dataclasses.dataclass(frozen=True)
class SimArgs:
    policy: tyro.conf.Positional[pathlib.Path]
    """Policy folder (policy.json gives the model)."""
    net: str = "lo"
    """Network interface for DDS."""
    domain: int = 0
    """DDS domain id."""
    lockstep: bool = False
    """Advance one control period per LowCmd_ received (deterministic), instead of real time."""
    like: Literal["unitree-mujoco"] | None = None
    """Behave as Unitree's simulator does (unitree_mujoco's simulate_python): no CRC, tick and
    mode_machine 0, each LowCmd_'s torque held until the next; real time only."""
    seconds: float | None = None
    """Stop after this much simulated time (default: at Ctrl-C, or in lockstep when the runner stops)."""
    remote: pathlib.Path | None = None
    """Scripted remote: a JSON list of {"t": s, "lx"/"ly"/"rx"/"ry": [-1, 1], "keys": [...]}; default: stand
    up at 0.5 s, walk at 4 s at 0.4 m/s."""
    gantry_s: float = 3.5
    """The pelvis hangs from a gantry until then (s); 0: none."""
    physics_hz: float | None = None
    """Physics steps and motor-driver updates per second (a multiple of the control rate): 1000 by
    default, at least 1000; with --like unitree-mujoco 500 by default, at least 200."""
    state_hz: float | None = None
    """LowState_ messages per second in real time: 250 by default (the robot sends 500; the SDK's CRC
    takes about 0.5 ms of Python per LowState_, so on 2 cores the simulator keeps up with the clock more
    surely at 250); with --like unitree-mujoco the physics rate, as its timer's period is SIMULATE_DT."""
    latency_ms: float = 0.0
    """Each LowCmd_ takes effect this long after it arrives."""
    drop: float = 0.0
    """Probability that a LowCmd_ or LowState_ is lost."""
    noise_q: float = 0.0
    """Standard deviation of the noise on the reported joint positions (rad)."""
    noise_dq: float = 0.0
    """... on the joint velocities (rad/s)."""
    noise_gyro: float = 0.0
    """... on the gyro (rad/s)."""
    seed: int = 0
    """Seed of the losses and the noise."""
    mode_machine: int | None = None
    """The G1 type LowState_ reports (default 5: 29 motors, rev 1.0, the model's; 0 with --like
    unitree-mujoco)."""
    push_at: float | None = None
    """Push the pelvis sideways from then (s) for 0.2 s."""
    push_n: float = 300.0
    """The push's force (N)."""
    silence_at: float | None = None
    """Stop publishing LowState_ from then (s)."""
    nan_at: float | None = None
    """Report the left knee's velocity as NaN from then (s)."""
    joint_fault_at: float | None = None
    """Report the left knee 0.5 rad past its range from then (s)."""
    measure_from: float | None = None
    """Measure the walk from then (s) for --out."""
    out: pathlib.Path | None = None
    """Write what was applied (and the measured walk) here as JSON."""


@dataclasses.dataclass(frozen=True)
class Rates:
    """The simulator's rates and the type it reports, with their defaults filled in."""

    physics_hz: float
    state_hz: float
    mode_machine: int


def rates(args: SimArgs, meta: dict) -> Rates:
    """``--physics-hz``, ``--state-hz`` and ``--mode-machine``, or their defaults (another with
    ``--like``), checked."""
    from qw_warp.robot.g1_runner import SIM_MODE_MACHINE

    like = args.like is not None
    physics_hz = args.physics_hz if args.physics_hz is not None else (500.0 if like else 1000.0)
    check_finite(physics_hz, "--physics-hz", 200.0 if like else 1000.0, 20000.0)
    rate = meta["control_rate_hz"]
    if abs(physics_hz / rate - round(physics_hz / rate)) > 1e-9:
        raise ConfigError(f"--physics-hz {physics_hz:g} must be a whole multiple of the policy's {rate:g} Hz")
    state_hz = args.state_hz if args.state_hz is not None else (physics_hz if like else 250.0)
    check_finite(state_hz, "--state-hz", rate, physics_hz)
    mode_machine = args.mode_machine if args.mode_machine is not None else (0 if like else SIM_MODE_MACHINE)
    check_finite(mode_machine, "--mode-machine", 0, 255, integer=True)
    return Rates(physics_hz, state_hz, mode_machine)


def validate(args: SimArgs) -> tuple[dict, object]:
    """Every argument checked before DDS starts; policy.json and the scripted remote."""
    from qw_warp.robot.g1_dds import check_interface
    from qw_warp.robot.g1_runner import DEMO_REMOTE, ScriptedRemote
    from qw_warp.sim.metadata import check_against_model

    meta = check_policy_folder(args.policy, "POLICY", check_against_model)
    check_finite(args.domain, "--domain", 0, 232, integer=True)
    if args.seconds is not None:
        check_finite(args.seconds, "--seconds", 0.0, 86400.0, low_open=True)
    check_finite(args.gantry_s, "--gantry-s", 0.0, 3600.0)
    if args.like is not None and args.lockstep:
        raise ConfigError(
            "--like unitree-mujoco runs in real time, as Unitree's simulator does (its tick stays 0: no "
            "runner can step in lockstep with it); leave out --lockstep"
        )
    rates(args, meta)
    check_finite(args.latency_ms, "--latency-ms", 0.0, 1000.0)
    check_finite(args.drop, "--drop", 0.0, 1.0, high_open=True)
    for flag, value in (
        ("--noise-q", args.noise_q),
        ("--noise-dq", args.noise_dq),
        ("--noise-gyro", args.noise_gyro),
    ):
        check_finite(value, flag, 0.0, 10.0)
    check_finite(args.seed, "--seed", 0, 2**31 - 1, integer=True)
    check_finite(args.push_n, "--push-n", -5000.0, 5000.0)
    for flag, value in (
        ("--push-at", args.push_at),
        ("--silence-at", args.silence_at),
        ("--nan-at", args.nan_at),
        ("--joint-fault-at", args.joint_fault_at),
        ("--measure-from", args.measure_from),
    ):
        if value is not None:
            check_finite(value, flag, 0.0, 86400.0)
    if args.measure_from is not None and args.out is None:
        raise ConfigError("--measure-from measures for --out; give --out too")
    if args.out is not None:
        check_output_file(args.out, "--out")
    remote = (
        ScriptedRemote.from_entries(DEMO_REMOTE, "the default remote")
        if args.remote is None
        else ScriptedRemote.read(args.remote)
    )
    check_interface(args.net)
    return meta, remote


def main(args: SimArgs) -> None:
    meta, remote = validate(args)
    from qw_warp.robot import g1_dds
    from qw_warp.robot.g1_runner import stop_on_terminate

    stop_on_terminate()
    kit = g1_dds.connect(args.net, args.domain)
    try:
        simulate(args, meta, remote, kit)
    except QwWarpError as err:  # after DDS started: the same one line, then the same way out
        print(error_line(err), file=sys.stderr)
        g1_dds.leave(EXIT_STATUS)
    g1_dds.leave(0)


def simulate(args: SimArgs, meta: dict, remote: object, kit: object) -> None:
    """Serve the runner until the end, then write ``--out``."""
    from qw_warp.files import write_json
    from qw_warp.robot import g1_dds
    from qw_warp.robot.sim_robot import SimOptions, SimRobot

    rate = rates(args, meta)
    like = args.like is not None
    options = SimOptions(
        physics_hz=rate.physics_hz,
        like=args.like,
        latency_s=args.latency_ms / 1e3,
        drop=args.drop,
        noise_q=args.noise_q,
        noise_dq=args.noise_dq,
        noise_gyro=args.noise_gyro,
        seed=args.seed,
        mode_machine=rate.mode_machine,
        gantry_s=args.gantry_s,
        push_at=args.push_at,
        push_n=args.push_n,
        silence_at=args.silence_at,
        nan_at=args.nan_at,
        joint_fault_at=args.joint_fault_at,
    )
    robot = SimRobot(args.policy, options, remote, args.measure_from)
    states = g1_dds.publisher(kit, g1_dds.LOWSTATE_TOPIC, kit.LowState_)
    commands = g1_dds.Inbox(kit, g1_dds.LOWCMD_TOPIC, kit.LowCmd_, keep_all=True)
    message = kit.new_state()
    counts = {"received": 0, "rejected": 0, "lost": 0}

    def publish() -> None:
        state = robot.state()
        if state is not None:
            g1_dds.fill_low_state(kit, message, state, crc=not like)
            states.Write(message)

    def take(msg: object) -> bool:
        """Hand a LowCmd_ to the motors; whether it counted (a wrong CRC moves nothing, but in
        unitree_mujoco, which never looks at it)."""
        cmd = g1_dds.motor_command(kit, msg, check_crc=not like)
        if cmd is None:
            counts["rejected"] += 1
            return False
        counts["received"] += 1
        counts["lost"] += not robot.receive(cmd)
        return True

    mode = "lockstep" if args.lockstep else f"real time, LowState_ at {rate.state_hz:g} Hz"
    ways = "as unitree_mujoco: no CRC, tick 0, each LowCmd_'s torque held until the next; " if like else ""
    print(
        f"sim_robot: G1 (mode_machine {rate.mode_machine}) from {args.policy}, physics at "
        f"{rate.physics_hz:g} Hz, {mode}; {ways}DDS on {args.net} domain {args.domain}; waiting for "
        f"LowCmd_ on {g1_dds.LOWCMD_TOPIC}",
        flush=True,
    )
    ended = lambda: args.seconds is not None and robot.time >= args.seconds - 1e-9  # noqa: E731
    try:
        first = None
        while first is None:  # the initial state until the runner's first valid command
            publish()
            got = commands.next(WAITING_STATE_S if args.lockstep else 1.0 / rate.state_hz)
            if got is not None and take(got[0]):
                first = got
        if args.lockstep:
            robot.advance(robot.control_dt)
            publish()
            while not ended():
                got = commands.next(LOCKSTEP_IDLE_S)
                if got is None:
                    break
                if take(got[0]):
                    robot.advance(robot.control_dt)
                    publish()
        elif like:  # a timer for LowState_, a step per period that never catches up, LowCmd_ as they come
            step, state_period = 1.0 / rate.physics_hz, 1.0 / rate.state_hz
            next_step = next_state = time.monotonic()
            while not ended():
                now = time.monotonic()
                if now >= next_state:
                    publish()
                    next_state += state_period * (1 + int((now - next_state) / state_period))
                if now >= next_step:
                    robot.advance(step)
                    next_step = now + step
                got = commands.next(max(0.0, min(next_state, next_step) - time.monotonic()))
                while got is not None:  # every LowCmd_ that came: the last one's torque is held
                    take(got[0])
                    got = commands.next(0.0)
        else:
            start, next_state, step = time.monotonic(), 0.0, 1.0 / rate.physics_hz
            while not ended():
                while (got := commands.next(0.0)) is not None:
                    take(got[0])
                behind = time.monotonic() - start - robot.time
                if behind < step:
                    time.sleep(step - behind)
                    continue
                # Catch up with the clock, then publish the state reached: behind it (a loaded
                # machine), states go out less often rather than later.
                robot.advance(min(int(behind / step), robot.substeps) * step)
                if robot.time >= next_state - 1e-9:
                    publish()
                    next_state = max(next_state + 1.0 / rate.state_hz, robot.time)
    except KeyboardInterrupt:
        pass
    finally:
        commands.close()
    fallen = robot.fallen()
    print(
        f"sim_robot: {robot.time:.2f} s simulated, {counts['received']} LowCmd_ applied, "
        f"{counts['rejected']} rejected (CRC), pelvis at {np.round(robot.data.qpos[:3], 3).tolist()}"
        + (", fallen" if fallen else ""),
        flush=True,
    )
    if args.out is not None:
        result = {
            "time": robot.time,
            **counts,
            "fallen": fallen,
            "pelvis": robot.data.qpos[:3].tolist(),
            "applied": robot.log,
        }
        if args.measure_from is not None:
            from qw_warp.evaluation.report import slim

            result["summary"] = slim(robot.summary(np.asarray(meta["nominal_command"], float)))
            result["forward_velocity"] = robot.forward_velocity()
        write_json(args.out, result)


if __name__ == "__main__":
    run(main, SimArgs, description=__doc__)
