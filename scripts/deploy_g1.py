"""Run a shipped policy on a Unitree G1 over its DDS messages (or on sim_robot.py), K on the remote.

    python scripts/deploy_g1.py policies/quiet --net eth0          # the robot, on a gantry first
    python scripts/deploy_g1.py policies/quiet --net lo            # sim_robot.py on this machine

Reads only policy.json and policy.onnx, checked whole first (qw_warp.policy.folder); needs numpy, onnx,
onnxruntime, jsonschema and unitree_sdk2py (pip install -e ".[robot]"), neither JAX, Warp nor MuJoCo.
It waits for the robot's LowState_, checks that the robot's motors are the ones policy.json commands,
prints what it will do, and only then sends LowCmd_ on rt/lowcmd, 500 a second (--send-hz), the policy
stepping at 50 Hz: passive (damping) until the start button, a stand-up to the standing pose, hold until
A, then the policy. select (the stop button), every fault (checked on the latest LowState_ at every
LowCmd_) and every command that fails the runner's check go to damping; an exception in the loop
sends damping for a second, then ends the run with one error: line and exit status 2. See the README,
"On the robot".

Remote: left stick vx and vy, right stick left-right the yaw rate, right stick up-down turns K (0.5 per
second at full stick), up and down step the base height by 1 cm. The command is printed once a second,
every transition with its cause.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time
from typing import Any, Literal

import tyro

from qw_warp.checks import check_finite, check_output_file
from qw_warp.cli import run
from qw_warp.errors import EXIT_STATUS, ConfigError, LoopError, QwWarpError, error_line
from qw_warp.policy.folder import check_policy_folder


@dataclasses.dataclass(frozen=True)
class DeployArgs:
    policy: tyro.conf.Positional[pathlib.Path]
    """Policy folder (policy.onnx + policy.json)."""
    net: str
    """Network interface to the robot (lo for sim_robot.py on this machine)."""
    domain: int = 0
    """DDS domain id (the G1's is 0)."""
    wait_s: float = 2.0
    """How long to wait for the first LowState_."""
    seconds: float | None = None
    """Stop (to damping) after this long (default: at Ctrl-C)."""
    send_hz: float | None = None
    """LowCmd_ per second (50 to 1000, a whole multiple of the policy's control rate), the policy
    stepping at its control rate in between; default 500, and with --lockstep the control rate."""
    lockstep: bool = False
    """One LowCmd_ per LowState_, one per control period (against sim_robot.py --lockstep only, which
    advances a control period per LowCmd_; never on the robot)."""
    sim: Literal["unitree-mujoco"] | None = None
    """Run against Unitree's simulator (unitree_mujoco's simulate_python), whose LowState_ has no CRC,
    tick 0 and mode_machine 0: take every LowState_ unchecked and the robot's type from policy.json's
    motors. On a loopback interface only, in real time; never on a robot."""
    max_tilt: float = 0.5
    """Damping when the pelvis tilts past this (rad)."""
    joint_margin: float = 0.1
    """Damping when a joint reads further than this outside its range (rad)."""
    lost_after: float = 3.0
    """Damping when LowState_ is this many control periods old."""
    stand_s: float = 2.5
    """Shortest stand-up (s)."""
    stand_speed: float = 1.0
    """Fastest joint motion of the stand-up (rad/s)."""
    deadband: float = 0.05
    """Stick deadband (of full stick)."""
    rt_priority: int = 0
    """Run under Linux's SCHED_FIFO at this priority (1-99; root or CAP_SYS_NICE), as a robot's runner
    should; 0: the normal scheduler."""
    out: pathlib.Path | None = None
    """Write the run (transitions, the command at every step, loop lateness) here as JSON."""


def check_policy(folder: pathlib.Path) -> dict[str, Any]:
    """policy.json of a policy folder, after the one check of the folder (``qw_warp.policy.folder``,
    which needs numpy, onnx, onnxruntime and jsonschema only) and of its joints against the G1's
    motors."""
    from qw_warp.robot.g1_runner import MotorLayout

    meta = check_policy_folder(folder, "POLICY")
    try:
        MotorLayout.from_policy(meta)
    except ConfigError as err:
        raise ConfigError(f"POLICY {folder / 'policy.json'}: {err}") from None
    return meta


def validate(args: DeployArgs) -> dict[str, Any]:
    from qw_warp.robot.g1_dds import check_interface, is_loopback

    meta = check_policy(args.policy)
    check_finite(args.domain, "--domain", 0, 232, integer=True)
    check_finite(args.wait_s, "--wait-s", 0.0, 600.0, low_open=True)
    if args.seconds is not None:
        check_finite(args.seconds, "--seconds", 0.0, 86400.0, low_open=True)
    check_finite(args.max_tilt, "--max-tilt", 0.0, 1.5, low_open=True)
    check_finite(args.joint_margin, "--joint-margin", 0.0, 1.0)
    check_finite(args.lost_after, "--lost-after", 1.0, 50.0)
    check_finite(args.stand_s, "--stand-s", 0.5, 60.0)
    check_finite(args.stand_speed, "--stand-speed", 0.0, 5.0, low_open=True)
    check_finite(args.deadband, "--deadband", 0.0, 0.5, high_open=True)
    check_finite(args.rt_priority, "--rt-priority", 0, 99, integer=True)
    send_hz(args, meta)
    if args.out is not None:
        check_output_file(args.out, "--out")
    check_interface(args.net)
    if args.sim is not None and args.lockstep:
        raise ConfigError(
            f"--sim {args.sim}: unitree_mujoco's tick stays 0 and it steps on its own clock, so no runner "
            "can step in lockstep with it; leave out --lockstep"
        )
    if args.sim is not None and not is_loopback(args.net):
        raise ConfigError(
            f"--sim {args.sim} takes LowState_ unchecked, so it runs on a loopback interface only, where no "
            f'robot can be (unitree_mujoco\'s config.py: INTERFACE = "lo"), not on --net {args.net}'
        )
    return meta


def send_hz(args: DeployArgs, meta: dict[str, Any]) -> float:
    """The ``LowCmd_`` rate of ``args``, checked against the policy's control rate."""
    from qw_warp.robot.g1_runner import SEND_HZ, SEND_HZ_RANGE, messages_per_step

    rate = float(meta["control_rate_hz"])
    if args.send_hz is None:
        return rate if args.lockstep else SEND_HZ
    check_finite(args.send_hz, "--send-hz", *SEND_HZ_RANGE)
    if args.lockstep and args.send_hz != rate:
        raise ConfigError(
            f"--lockstep sends one LowCmd_ per control period (sim_robot.py --lockstep advances one per "
            f"LowCmd_): --send-hz {args.send_hz:g} must be the policy's {rate:g} Hz with it"
        )
    messages_per_step(args.send_hz, 1.0 / rate)
    return args.send_hz


def plan(runner: Any, kind: str, args: DeployArgs) -> str:
    """What the run will do, printed before anything is sent."""
    from configs.env import G1_MOTORS

    layout, limits, meta = runner.layout, runner.limits, runner.policy.meta
    legs = ", ".join(f"{G1_MOTORS[m].removesuffix('_joint')}={m}" for m in layout.motor[:12])
    ranges = meta["command_ranges"]
    return "\n".join(
        [
            f"deploy_g1: {args.policy} ({meta['training']['config']}) on a {kind}, "
            f"DDS {args.net} domain {args.domain}",
            f"  sends LowCmd_ on rt/lowcmd at {send_hz(args, meta):g} Hz (mode_pr 0, mode_machine echoed), "
            f"the policy at {meta['control_rate_hz']:g} Hz; reads LowState_ on rt/lowstate"
            + (" in lockstep" if args.lockstep else ""),
            f"  policy joints on motors: {legs}; {len(layout.motor) - 12} held joints at their targets",
            f"  gains kp {sorted(set(layout.kp.tolist()))}, kd {sorted(set(layout.kd.tolist()))}; "
            "damping: kp 0, the same kd",
            f"  damping on: select, LowState_ {limits.lost_after:g} periods old, tilt > "
            f"{limits.max_tilt:g} rad, a joint {limits.joint_margin:g} rad out of range, a non-finite "
            "or missing action, a command that fails the check (finite, gains and torques within "
            "policy.json's limits, targets within the joint ranges), an error (then exit)",
            f"  stand-up: >= {limits.stand_s:g} s, joints <= {limits.stand_speed:g} rad/s",
            "  remote: start = stand up, A = walk, select = stop (damping); left stick vx "
            f"{ranges['vx']} / vy {ranges['vy']}, right stick x yaw {ranges['yaw_rate']}, "
            f"y turns K {ranges['K']}, up/down base height {ranges['base_height']}",
            "  now: passive (damping)",
        ]
    )


def main(args: DeployArgs) -> None:
    validate(args)
    from qw_warp.policy.onnx_policy import OnnxPolicy

    serve(args, OnnxPolicy(args.policy))


def serve(args: DeployArgs, policy: Any) -> None:
    """Run ``policy`` (an ``OnnxPolicy``) on the robot of ``args``, then end the process: with 0, or
    with one ``error:`` line and exit status 2 when the robot is refused or the loop stopped on an
    error (after a second of damping)."""
    from qw_warp.robot import g1_dds
    from qw_warp.robot.g1_runner import (
        G1Runner,
        SafetyLimits,
        Sticks,
        command_ranges,
        stop_on_terminate,
        use_realtime_priority,
    )

    limits = SafetyLimits(
        lost_after=args.lost_after,
        max_tilt=args.max_tilt,
        joint_margin=args.joint_margin,
        stand_s=args.stand_s,
        stand_speed=args.stand_speed,
    )
    runner = G1Runner(policy, limits, Sticks(command_ranges(policy.meta), deadband=args.deadband))
    stop_on_terminate()
    if args.rt_priority:
        use_realtime_priority(args.rt_priority)
    kit = g1_dds.connect(args.net, args.domain)
    link = g1_dds.RobotLink(kit, check_crc=args.sim is None)
    try:
        run_on(args, runner, link)
    except QwWarpError as err:  # refused or failed once DDS runs: the same one line, then the same way out
        print(error_line(err), file=sys.stderr)
        g1_dds.leave(EXIT_STATUS)
    g1_dds.leave(0)


def no_state(args: DeployArgs, wrong_crc: int) -> str:
    """Why the wait for the first ``LowState_`` ended without one: none came, or every one that came
    had a wrong CRC (``wrong_crc`` of them)."""
    from qw_warp.robot import g1_dds

    where = f"on {g1_dds.LOWSTATE_TOPIC} within {args.wait_s:g} s (--net {args.net} --domain {args.domain})"
    if args.sim is not None:
        return (
            f'no LowState_ arrived {where}: is unitree_mujoco running, with ROBOT = "g1" and its '
            "DOMAIN_ID and INTERFACE those of --domain and --net?"
        )
    if wrong_crc == 0:
        return f"no LowState_ arrived {where}: is the robot (or sim_robot.py) on and in this domain?"
    return (
        f"no LowState_ with a right CRC arrived {where}: {wrong_crc} arrived with a wrong CRC; Unitree's "
        "simulator (unitree_mujoco) sends none: against it, run with --sim unitree-mujoco (never on a robot)"
    )


def run_on(args: DeployArgs, runner: Any, link: Any) -> None:
    """Wait for the robot, check it, say what will happen, run, report."""
    from qw_warp.robot.g1_runner import DAMPING_HOLD_S, check_robot_motors, control_loop

    try:
        first = link.wait_newer(-1, args.wait_s)
        if first is None:
            raise ConfigError(no_state(args, link.states.refused))
        if args.sim is None:
            kind = check_robot_motors(runner.layout, first.mode_machine)
        else:
            kind = f"G1 with the {len(runner.layout.motor)} motors policy.json commands ({args.sim})"
            print(
                f"deploy_g1: --sim {args.sim}: LowState_ taken unchecked (no CRC; tick {first.tick} and "
                f"mode_machine {first.mode_machine}, as unitree_mujoco sends them), the robot's type not "
                "checked: never on a robot",
                flush=True,
            )
        print(plan(runner, kind, args), flush=True)
        steps = None if args.seconds is None else int(round(args.seconds / runner.dt))
        say = lambda line: print(line, flush=True)  # noqa: E731
        report = control_loop(runner, link, steps, args.lockstep, say, send_hz(args, runner.policy.meta))
    finally:
        link.close()
    figures = report.lateness_figures()
    if figures:
        print(
            f"deploy_g1: loop lateness p50 {figures['p50_ms']:.2f} ms, p99 {figures['p99_ms']:.2f} ms, "
            f"worst {figures['worst_ms']:.2f} ms over {figures['messages']} LowCmd_ ({figures['missed']} "
            f"more than a period late, {figures['skipped']} skipped)",
            flush=True,
        )
    if args.out is not None:
        from qw_warp.files import write_json

        result = {
            "error": report.error,
            "transitions": [
                {
                    "time": t.time,
                    "tick": t.tick,
                    "from": t.before.value,
                    "to": t.after.value,
                    "cause": t.cause,
                }
                for t in runner.transitions
            ],
            "lateness": figures,
            "steps": {"time": report.time, "state": report.state, "command": report.command},
            "lateness_s": report.lateness,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        write_json(args.out, result)
    if report.error is not None:
        raise LoopError(
            f"the control loop stopped on {report.error}; the robot was sent damping for {DAMPING_HOLD_S:g} s"
        )


if __name__ == "__main__":
    run(main, DeployArgs, description=__doc__)
