"""Benchmark: the G1 runner's loop lateness on this machine, and its walk over DDS beside the same
simulator stepped in-process and beside training's physics.

    python scripts/bench_g1_runner.py --out docs/benchmarks/g1_runner_500hz.json --figure docs/robot_walk.png

Three walks of the shipped quiet policy with the default remote of sim_robot.py (stand up on the
gantry, hold, then 10 s at 0.4 m/s with K = 1):
  * over DDS in real time: ``sim_robot.py`` and ``deploy_g1.py`` as two processes on the loopback
    interface, as the robot and its computer; the runner's lateness (how late each LowCmd_ leaves
    after its slot, 500 a second by default: p50, p99, the worst, those more than a slot late and the
    slots skipped) is measured here;
  * the same simulated robot and runner in one process in lockstep, without DDS (``walk_in_process``);
  * ``play_mujoco.py``'s walk at training's physics: MuJoCo's position actuators at 200 Hz, their
    damping integrated implicitly, against sim_robot's explicit motor-driver law at 1 kHz.
The walks' speed and touchdown impact velocities come from the evaluation's summary (FootMeter); the
figure shows the forward velocity of the first two and the impact velocities of all three.

Then the same walk in one process with the simulated robot in Unitree's simulator's ways
(``SimOptions(like="unitree-mujoco")``: each LowCmd_'s torque held until the next), at physics steps of
5, 2 and 1 ms (unitree_mujoco's SIMULATE_DT) and LowCmd_ rates from 50 to 500 Hz: where it stops, and
whether it fell.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import tempfile
from typing import Any

import numpy as np

from qw_warp.checks import check_finite, check_output_file
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.policy.folder import check_policy_folder

SCRIPTS = pathlib.Path(__file__).resolve().parent
WALK_S = 14.2
"""The default remote stands up from 0.5 s and walks from 4 s: 10 s of walking."""
WALK_STARTS_S = 4.02
MEASURE_FROM_S = 6.2
"""The walks are measured from 2 s after the A button (the evaluation's warm-up)."""
FEET = ("left", "right", "both")
LIKE_PHYSICS_HZ = (200.0, 500.0, 1000.0)
"""unitree_mujoco's SIMULATE_DT of 5 ms (its shipped value), 2 ms and 1 ms."""
LIKE_SEND_HZ = (50.0, 100.0, 200.0, 500.0)


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    policy: pathlib.Path = SCRIPTS.parent / "policies" / "quiet"
    """Policy folder (default: the shipped quiet policy)."""
    net: str = "lo"
    """Network interface for DDS."""
    domain: int = 90
    """DDS domain id of the run."""
    state_hz: float = 250.0
    """sim_robot.py's LowState_ rate (its default; the robot's is 500 Hz)."""
    out: pathlib.Path | None = None
    """Write the figures as JSON here."""
    figure: pathlib.Path | None = None
    """Draw the walks here (PNG)."""
    rt_priority: int = 0
    """Run the runner under SCHED_FIFO at this priority (``deploy_g1.py --rt-priority``); 0: normal."""
    send_hz: float = 500.0
    """The runner's LowCmd_ rate (``deploy_g1.py --send-hz``)."""
    runs: int = 3
    """Real-time walks over DDS (each its own pair of processes): on a shared machine they differ."""


def validate(args: BenchArgs) -> dict[str, Any]:
    from qw_warp.robot.g1_dds import check_interface
    from qw_warp.robot.g1_runner import SEND_HZ_RANGE, MotorLayout, messages_per_step
    from qw_warp.sim.metadata import check_against_model

    meta = check_policy_folder(args.policy, "--policy", check_against_model)
    MotorLayout.from_policy(meta)
    check_finite(args.send_hz, "--send-hz", *SEND_HZ_RANGE)
    messages_per_step(args.send_hz, 1.0 / meta["control_rate_hz"])
    check_finite(args.domain, "--domain", 0, 232, integer=True)
    check_finite(args.state_hz, "--state-hz", meta["control_rate_hz"], 1000.0)
    check_finite(args.rt_priority, "--rt-priority", 0, 99, integer=True)
    check_finite(args.runs, "--runs", 1, 100, integer=True)
    for flag, path in (("--out", args.out), ("--figure", args.figure)):
        if path is not None:
            check_output_file(path, flag)
    if args.figure is not None and args.figure.suffix != ".png":
        raise ConfigError(f"--figure {args.figure}: the figure is a PNG file (.png)")
    check_interface(args.net)
    return meta


def over_dds(args: BenchArgs, folder: pathlib.Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """sim_robot.py and deploy_g1.py in real time; their ``--out`` JSONs."""
    net = ["--net", args.net, "--domain", str(args.domain)]
    sim = subprocess.Popen(
        [
            sys.executable,
            str(SCRIPTS / "sim_robot.py"),
            str(args.policy.resolve()),
            *net,
            "--seconds",
            f"{WALK_S + 0.02:g}",
        ]
        + ["--state-hz", f"{args.state_hz:g}", "--measure-from", f"{MEASURE_FROM_S:g}", "--out", "sim.json"],
        cwd=folder,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        if not sim.stdout.readline().startswith("sim_robot:"):
            raise ConfigError(f"sim_robot.py did not start: {sim.stderr.read()[-2000:]}")
        deploy = subprocess.run(
            [sys.executable, str(SCRIPTS / "deploy_g1.py"), str(args.policy.resolve()), *net]
            + ["--seconds", f"{WALK_S:g}", "--out", "deploy.json", "--wait-s", "60"]
            + ["--rt-priority", str(args.rt_priority), "--send-hz", f"{args.send_hz:g}"],
            cwd=folder,
            capture_output=True,
            text=True,
        )
        if deploy.returncode:
            raise ConfigError(f"deploy_g1.py failed: {deploy.stderr[-2000:]}")
        _, err = sim.communicate(timeout=600)
        if sim.returncode:
            raise ConfigError(f"sim_robot.py failed: {err[-2000:]}")
    finally:
        sim.kill()
    return json.loads((folder / "sim.json").read_text()), json.loads((folder / "deploy.json").read_text())


def like_unitree_mujoco(folder: pathlib.Path) -> list[dict[str, Any]]:
    """The default remote's walk in one process in unitree_mujoco's ways at every physics step and
    LowCmd_ rate of :data:`LIKE_PHYSICS_HZ` and :data:`LIKE_SEND_HZ`: the states reached, the first
    way into damping, whether the robot lies on the floor at the end, how far the pelvis went."""
    from qw_warp.robot.g1_runner import DEMO_REMOTE, SafetyLimits, ScriptedRemote, State
    from qw_warp.robot.sim_robot import UNITREE_MUJOCO, SimOptions, walk_in_process

    remote = ScriptedRemote.from_entries(DEMO_REMOTE, "the default remote")
    limits, rows = SafetyLimits(), []
    for physics_hz in LIKE_PHYSICS_HZ:
        for send_hz in LIKE_SEND_HZ:
            options = SimOptions(physics_hz=physics_hz, like=UNITREE_MUJOCO)
            robot, runner, _ = walk_in_process(folder, remote, WALK_S, options, limits, send_hz=send_hz)
            stop = next(t for t in runner.transitions if t.after is State.DAMPING)
            rows.append(
                {
                    "physics_hz": physics_hz,
                    "send_hz": send_hz,
                    "reached": [t.after.value for t in runner.transitions],
                    "damping": {"time": stop.time, "from": stop.before.value, "cause": stop.cause},
                    "fallen": robot.fallen(),
                    "pelvis_x": float(robot.data.qpos[0]),
                }
            )
            print(
                f"unitree_mujoco's ways, physics step {1e3 / physics_hz:g} ms, LowCmd_ at {send_hz:g} Hz: "
                f"{stop.before.value} -> damping at {stop.time:.2f} s ({stop.cause}); pelvis x "
                f"{robot.data.qpos[0]:.2f} m{', fallen' if robot.fallen() else ''}",
                flush=True,
            )
    return rows


def walk_figures(summary: dict[str, Any]) -> dict[str, Any]:
    impacts = summary["impacts"]
    return {
        "vx": summary["tracking"]["vx"]["mean"],
        "falls": summary["falls"],
        "touchdown_velocity": {f: impacts[f]["touchdown"]["velocity"]["mean"] for f in FEET},
        "touchdowns": {f: impacts[f]["touchdown"]["events"] for f in FEET},
        "impact_velocity": {f: impacts[f]["impacts"]["velocity"]["mean"] for f in FEET},
    }


def draw(
    path: pathlib.Path, walks: dict[str, dict[str, Any]], series: dict[str, list[float]], dt: float
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (speed, impacts) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [2, 1]})
    for name, vx in series.items():
        t = MEASURE_FROM_S - WALK_STARTS_S + dt * (1 + np.arange(len(vx)))
        speed.plot(t, vx, label=name, lw=1.2)
    speed.axhline(0.4, color="k", lw=0.6, ls=":", label="command 0.4 m/s")
    speed.set(xlabel="time since the A button (s)", ylabel="pelvis forward velocity (m/s)")
    speed.legend(fontsize=8, loc="lower right")
    width = 0.8 / len(walks)
    for i, (name, figures) in enumerate(walks.items()):
        values = [figures["touchdown_velocity"][f] for f in FEET]
        impacts.bar(np.arange(len(FEET)) + (i - (len(walks) - 1) / 2) * width, values, width, label=name)
    impacts.set_xticks(range(len(FEET)), FEET)
    impacts.set(ylabel="touchdown impact velocity (m/s)")
    impacts.legend(fontsize=7, loc="lower right")
    fig.suptitle(
        "quiet policy, K = 1, 0.4 m/s: sim_robot.py over DDS, the same simulator in-process, training physics"
    )
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def main(args: BenchArgs) -> None:
    meta = validate(args)
    from qw_warp.evaluation.evaluate import Setting, summarize
    from qw_warp.evaluation.sim2sim import walk_mujoco
    from qw_warp.files import write_json
    from qw_warp.provenance import machine
    from qw_warp.robot.g1_runner import DEMO_REMOTE, SafetyLimits, ScriptedRemote
    from qw_warp.robot.sim_robot import SimOptions, walk_in_process

    runs = []
    for _ in range(args.runs):
        load_before = os.getloadavg()[0]
        with tempfile.TemporaryDirectory() as tmp:
            sim, deploy = over_dds(args, pathlib.Path(tmp))
        runs.append((sim, deploy, [load_before, os.getloadavg()[0]]))
    remote = ScriptedRemote.from_entries(DEMO_REMOTE, "the default remote")
    robot, _, _ = walk_in_process(args.policy, remote, WALK_S, SimOptions(), SafetyLimits(), MEASURE_FROM_S)
    nominal = np.asarray(meta["nominal_command"], float)
    recording, _ = walk_mujoco(args.policy, [Setting(vx=0.4, k=1.0)], 1, 10.0, noise=False)
    h_max = meta["env_config"]["noise_penalty"]["h_max"]
    training = summarize(recording, 0, 2.0, tuple(meta["joint_names"]), h_max)
    reference = {
        "sim_robot in-process, lockstep": walk_figures(robot.summary(nominal)),
        "training physics (play_mujoco)": walk_figures(training),
    }
    real_time = []
    for i, (sim, deploy, load) in enumerate(runs):
        lateness = deploy["lateness"]
        real_time.append(
            {
                "lateness_ms": lateness,
                "load_average": load,
                "transitions": [f"{t['from']} -> {t['to']}: {t['cause']}" for t in deploy["transitions"]],
                "walk": walk_figures(sim["summary"]),
            }
        )
        print(
            f"run {i + 1}: runner loop lateness over {lateness['messages']} LowCmd_: p50 "
            f"{lateness['p50_ms']:.2f} ms, p99 {lateness['p99_ms']:.2f} ms, "
            f"worst {lateness['worst_ms']:.2f} ms, {lateness['missed']} more than a period late, "
            f"{lateness['skipped']} skipped (load average {load[0]:.1f} -> {load[1]:.1f}); "
            + "; ".join(real_time[-1]["transitions"][3:])
        )
    walks = {f"over DDS, real time, run {i + 1}": r["walk"] for i, r in enumerate(real_time)} | reference
    print(f"{'walk':34s} {'vx (m/s)':>9s} {'falls':>5s} " + " ".join(f"{'TD v ' + f:>12s}" for f in FEET))
    for name, w in walks.items():
        v = w["touchdown_velocity"]
        print(f"{name:34s} {w['vx']:9.3f} {w['falls']:5d} " + " ".join(f"{v[f]:12.3f}" for f in FEET))
    result = {
        "machine": {**machine(), "cores": os.cpu_count()},
        "policy": os.path.relpath(args.policy.resolve(), SCRIPTS.parent),
        "state_hz": args.state_hz,
        "rt_priority": args.rt_priority,
        "send_hz": args.send_hz,
        "real_time_runs": real_time,
        "walks": reference,
        "unitree_mujoco_in_process": like_unitree_mujoco(args.policy),
    }
    if args.out is not None:
        write_json(args.out, result)
    if args.figure is not None:
        walked = [i for i, r in enumerate(real_time) if r["walk"]["falls"] == 0]
        shown = walked[0] if walked else 0
        name = f"over DDS, real time, run {shown + 1}"
        series = {
            name: runs[shown][0]["forward_velocity"],
            "sim_robot in-process, lockstep": robot.forward_velocity(),
        }
        draw(args.figure, {name: walks[name]} | reference, series, robot.control_dt)


if __name__ == "__main__":
    run(main, BenchArgs, description=__doc__)
