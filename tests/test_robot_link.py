"""The runner's DDS edge (``qw_warp.robot.g1_dds.RobotLink``) against ``LowState_`` whose CRC is wrong,
as Unitree's simulator sends them (crc, tick and mode_machine 0): the wait for a state never ends on one,
and deploy_g1.py, finding none with a right CRC (here from sim_robot.py in unitree_mujoco's ways), waits
the whole ``--wait-s`` and says how many came."""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import sys
import time
import types

import numpy as np
from test_sim_robot import QUIET, deploy_command, domain, start_sim_robot

from configs.env import G1_MOTORS
from qw_warp.robot import g1_dds
from qw_warp.robot.g1_runner import MotorCommand
from qw_warp.robot.sim_robot import UNITREE_MUJOCO

WRONG_CRC_HZ = 200
"""unitree_mujoco's LowState_ rate (its default SIMULATE_DT, 5 ms)."""


def publisher_code(test: int, wrong_s: float, right: bool) -> str:
    """A program that publishes unitree_mujoco's LowState_ (crc 0) for ``wrong_s`` seconds, then, if
    ``right``, the same with its CRC (and tick 1) for a second."""
    return f"""
import time
from qw_warp.robot import g1_dds
kit = g1_dds.connect("lo", {domain(test)})
writer = g1_dds.publisher(kit, g1_dds.LOWSTATE_TOPIC, kit.LowState_)
msg = kit.new_state()
print("publishing", flush=True)
def publish(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        writer.Write(msg)
        time.sleep({1 / WRONG_CRC_HZ})
publish({wrong_s})
if {right}:
    msg.tick, msg.mode_machine = 1, 5
    msg.crc = kit.crc.Crc(msg)
    publish(1.0)
g1_dds.leave(0)
"""


def test_a_wrong_crc_never_ends_the_wait_for_a_state(tmp_path: pathlib.Path) -> None:
    """Half a second of states with a wrong CRC, then right ones: the wait, begun during the wrong ones,
    returns the first right one and has counted the wrong ones."""
    code = f"""
import subprocess, sys, time
from qw_warp.robot import g1_dds
kit = g1_dds.connect("lo", {domain(12)})
link = g1_dds.RobotLink(kit)
sender = subprocess.Popen([sys.executable, "-c", {publisher_code(12, 1.5, True)!r}], stdout=subprocess.PIPE)
sender.stdout.readline()
while link.states.refused == 0:
    time.sleep(0.01)
state = link.wait_newer(-1, 30.0)
print(state.tick, state.mode_machine, link.states.refused, link.states.arrived)
sender.wait()
link.close()
g1_dds.leave(0)
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    tick, mode_machine, refused, arrived = map(int, result.stdout.split())
    assert (tick, mode_machine) == (1, 5)
    assert refused >= 0.5 * WRONG_CRC_HZ and arrived > refused


def test_deploy_waits_the_whole_wait_s_and_counts_the_states_with_a_wrong_crc(tmp_path: pathlib.Path) -> None:
    """Against sim_robot.py in unitree_mujoco's ways (crc 0) without --sim: the runner waits its whole
    --wait-s for a right CRC, and its one line says how many came and what to do."""
    net = ("--net", "lo", "--domain", str(domain(13)))
    sim = start_sim_robot(tmp_path, *net, "--like", UNITREE_MUJOCO, "--state-hz", str(WRONG_CRC_HZ))
    try:
        started = time.monotonic()
        result = subprocess.run(
            deploy_command(QUIET, *net, "--wait-s", 3),
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        waited = time.monotonic() - started
    finally:
        sim.kill()
    assert result.returncode == 2 and not result.stdout, result.stdout + result.stderr[-3000:]
    (line,) = result.stderr.splitlines()
    prefix = "error: no LowState_ with a right CRC arrived on rt/lowstate within 3 s (--net lo --domain "
    assert line.startswith(prefix), line
    count = int(line.split(": ")[2].split()[0])
    assert line.endswith(
        f"{count} arrived with a wrong CRC; Unitree's simulator (unitree_mujoco) sends none: against it, "
        "run with --sim unitree-mujoco (never on a robot)"
    )
    assert waited >= 3.0 and count >= WRONG_CRC_HZ  # the whole wait (a loaded machine: >= 1 s of them)


def test_every_lowcmd_sent_is_the_one_its_command_makes() -> None:
    """RobotLink fills the message again only when the command differs from the last one: whatever
    changes (a target, a gain, a motor's mode, mode_machine) or not, the bytes written are those of the
    command filled into a fresh message, its CRC with them."""
    kit = g1_dds.sdk()
    written: list[bytes] = []
    link = object.__new__(g1_dds.RobotLink)  # its messages, without DDS
    link.kit, link.msg, link._filled = kit, kit.new_cmd(), None
    link.writer = types.SimpleNamespace(Write=lambda msg: written.append(msg.serialize()))
    n = len(G1_MOTORS)
    zeros = np.zeros(n)
    base = MotorCommand(zeros, zeros, np.full(n, 40.0), np.ones(n), zeros, np.ones(n, bool), 5)
    changes = [{}, {}, {"q": 0.1}, {"q": 0.1}, {}, {"kp": 0.0}, {}, {"enabled": False}, {}]
    changes.append({"mode_machine": 0})  # each a change from the command before it, of one field
    expected = []
    for change in changes:
        cmd = dataclasses.replace(base, **{k: v for k, v in change.items() if k == "mode_machine"})
        for name, value in change.items():
            if name != "mode_machine":
                field = getattr(cmd, name).copy()
                field[3] = value
                setattr(cmd, name, field)
        link.send(cmd)
        fresh = kit.new_cmd()
        g1_dds.fill_low_cmd(kit, fresh, cmd)
        expected.append(fresh.serialize())
    assert written == expected and len(set(written)) == 5
