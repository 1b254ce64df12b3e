"""The interactive viewer's simulation loop without any viewer (``qw_warp.viewer.loop``), its desktop
keys, and ``scripts/play.py`` serving its page (the page in a real browser: ``test_play_browser.py``;
bad inputs: ``test_bad_inputs.py``)."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from script_runs import ROOT, SCRIPTS, import_script

from qw_warp.errors import ConfigError
from qw_warp.sim.metrics import FEET
from qw_warp.viewer.loop import FALL_RESET_S, PlayLoop, Push
from qw_warp.viewer.native import KEY_EQUAL, KEY_INSERT, KEY_SPACE, KEY_UP, handle_key

QUIET = ROOT / "policies" / "quiet"
WALK = [0.4, 0.0, 0.0, 0.73, 1.0]
"""play_mujoco.py's default command for the quiet policy: 0.4 m/s at the nominal height, K = 1."""


def test_a_command_change_reaches_the_policy_at_the_next_control_step() -> None:
    loop = PlayLoop([QUIET], command=WALK)
    for _ in range(3):
        loop.step()
    robot = loop.robots[0]
    np.testing.assert_allclose(robot.seen_command(0), WALK, atol=1e-6)
    loop.request_command("K", 0.25)
    loop.request_command("vx", 0.6)
    loop.request_command("yaw_rate", 5.0)  # beyond policy.json's range: held at its end, 0.5
    np.testing.assert_allclose(loop.snapshot().seen_commands[0], WALK, atol=1e-6)  # not before the step
    snapshot = loop.step()
    np.testing.assert_allclose(snapshot.seen_commands[0], [0.6, 0.0, 0.5, 0.73, 0.25], atol=1e-6)
    np.testing.assert_allclose(robot.seen_command(1), [0.6, 0.0, 0.5, 0.73, 0.0], atol=1e-6)  # the K = 0 twin


def test_a_snapshot_keeps_the_step_it_was_taken_at() -> None:
    """The front ends read snapshots on their own threads while the loop steps on: a snapshot shares
    no array with the simulation (it once shared the command the policy was given, so that a page
    could read the new step's command beside the old step's)."""
    loop = PlayLoop([QUIET], command=WALK)
    before = loop.step()
    frozen = dataclasses.asdict(before)  # a deep copy
    loop.request_command("K", 0.0)
    loop.request_command("vx", 0.6)
    loop.step()
    np.testing.assert_equal(dataclasses.asdict(before), frozen)
    assert before.seen_commands[0][4] == pytest.approx(1.0) and before.command[4] == 1.0


def test_desktop_keys_queue_commands_pushes_and_pause() -> None:
    loop = PlayLoop([QUIET], command=[0.0, 0.0, 0.0, 0.73, 0.85])
    for key in (KEY_UP, KEY_UP, KEY_EQUAL):
        handle_key(loop, key)
        loop.step()  # each key reads the command the last step applied
    np.testing.assert_allclose(loop.snapshot().command, [0.2, 0.0, 0.0, 0.73, 0.95], atol=1e-9)
    handle_key(loop, KEY_EQUAL)
    loop.step()
    assert loop.snapshot().command[4] == 1.0  # K held at the top of its range
    handle_key(loop, KEY_INSERT)
    handle_key(loop, KEY_SPACE)
    snapshot = loop.step()
    assert snapshot.pushing and snapshot.paused


def pelvis_after(push: Push | None, steps: int) -> np.ndarray:
    loop = PlayLoop([QUIET], command=[0.0, 0.0, 0.0, 0.73, 1.0])
    for step in range(steps):
        if step == 5 and push is not None:
            loop.request_push(push)
        loop.step()
    return loop.robots[0].datas[0].qpos[:3].copy()


def test_a_push_moves_the_robot_the_way_it_pushes() -> None:
    still = pelvis_after(None, 40)
    left = pelvis_after(Push(150.0, 90.0), 40)
    assert abs(still[1]) < 0.05, still
    assert left[1] - still[1] > 0.1, (left, still)  # 90 degrees: to the robot's left, +y at the start


def test_reset_restores_the_start_state() -> None:
    loop = PlayLoop([QUIET], command=WALK)
    start = [d.qpos.copy() for d in loop.robots[0].datas]
    first = loop.step().qpos[0].copy()
    for _ in range(30):
        loop.step()
    assert np.linalg.norm(loop.robots[0].datas[0].qpos[:2] - start[0][:2]) > 0.05
    loop.request_reset()
    after = loop.step()  # the reset is applied at the next step, which then walks from the start
    np.testing.assert_array_equal(after.qpos[0], first)
    assert after.time_s == pytest.approx(loop.control_dt) and after.session_s == pytest.approx(
        32 * loop.control_dt
    )
    loop.reset()
    for data, qpos in zip(loop.robots[0].datas, start, strict=True):
        np.testing.assert_array_equal(data.qpos, qpos)


def test_a_fall_is_counted_and_every_robot_starts_again() -> None:
    loop = PlayLoop([QUIET], command=[0.0, 0.0, 0.0, 0.73, 1.0])
    loop.request_push(Push(300.0, 90.0))
    for _ in range(int(3.0 / loop.control_dt)):
        snapshot = loop.step()
        if snapshot.falls[0]:
            break
    assert snapshot.falls == (1,)
    for _ in range(int(round(FALL_RESET_S / loop.control_dt))):
        snapshot = loop.step()
    assert snapshot.time_s < 0.1 and abs(snapshot.qpos[0][1]) < 0.05  # back at the start
    assert snapshot.falls == (1,)


def test_plotted_impact_velocities_equal_play_mujocos_measurements(tmp_path: pathlib.Path) -> None:
    seconds = 4.0
    play_mujoco = import_script("play_mujoco")
    out = tmp_path / "walk.json"
    play_mujoco.main(play_mujoco.PlayArgs(QUIET, seconds=seconds, warmup_s=0.0, out=out))
    measured = json.loads(out.read_text())["impacts"]

    loop = PlayLoop([QUIET], command=WALK, history_s=seconds + 1.0)
    for _ in range(int(round(seconds / loop.control_dt))):
        loop.step()
    events, running = loop.plot_series()
    for foot, side in enumerate(FEET):
        plotted = [velocity for _, robot, f, velocity in events if robot == 0 and f == foot]
        counts, _ = loop_counts(loop, foot)
        figures = measured[side]["impacts"]
        assert figures["events"] == counts.sum() >= 4
        plotted_mean = np.sum(counts[counts > 0] * np.array(plotted)) / counts.sum()
        # The info rows are float32; the evaluation sums them in float32, the plot in float64.
        assert plotted_mean == pytest.approx(figures["velocity"]["mean"], rel=1e-6)
    assert len(running) >= 10 * seconds - 1  # the running figures, 10 per simulated second
    t, velocity, reference, level = running[-1]
    assert np.isfinite(velocity[0]) and np.isfinite(reference) and np.isfinite(level[0])


def test_a_unitree_rl_lab_policy_walks_beside_as_play_mujoco_walks_it() -> None:
    """``--compare`` with Unitree's reference policy: it gets the velocity command held to its own ranges
    and no base height or K, and walks exactly as ``walk_mujoco`` walks it from the same seed."""
    from qw_warp.evaluation.evaluate import Setting
    from qw_warp.evaluation.sim2sim import walk_mujoco

    reference = ROOT / "policies" / "reference" / "unitree-g1-velocity-v0"
    loop = PlayLoop([QUIET, reference], command=[0.4, 0.0, 0.5, 0.73, 1.0])
    unitree = loop.robots[1]
    assert unitree.walks == 1 and not unitree.has_reference
    steps = int(round(2.0 / loop.control_dt))
    for _ in range(steps):
        snapshot = loop.step()
    np.testing.assert_allclose(snapshot.seen_commands[1][:3], [0.4, 0.0, 0.2])  # yaw rate held at 0.2
    assert np.isnan(snapshot.seen_commands[1][3:]).all() and snapshot.falls == (0, 0)
    recording, _ = walk_mujoco(reference, [Setting(vx=0.4, yaw_rate=0.2, k=None)], 1, 2.0)
    np.testing.assert_allclose(unitree.recording().base_height[:, 0], recording.base_height[:, 0], atol=1e-12)
    with pytest.raises(ConfigError, match="show it beside a qw-warp policy"):
        PlayLoop([reference])


def loop_counts(loop: PlayLoop, foot: int) -> tuple[np.ndarray, np.ndarray]:
    """Events per control step of the shown walk's ``foot``, from the rows the loop kept."""
    from qw_warp.viewer.loop import step_impacts

    info = loop.robots[0].recording().info[:, 0]
    count, velocity = step_impacts(info)
    return count[:, foot], velocity[:, foot]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_play_serves_its_page_offline_and_stops_after_duration(tmp_path: pathlib.Path) -> None:
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, str(SCRIPTS / "play.py"), str(QUIET), "--viewer", "web", "--port", str(port)]
        + ["--duration-s", "1", "--no-open-browser"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    page = ""
    deadline = time.monotonic() + 120
    while not page and process.poll() is None and time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as response:
                page = response.read().decode()
        except OSError:
            time.sleep(0.2)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr[-3000:]
    assert f"play: open http://127.0.0.1:{port} in a browser" in stdout
    assert "<title>Viser</title>" in page  # Viser's own client, served from its wheel
    assert not stderr.strip(), stderr[-3000:]


def test_an_error_in_the_loop_ends_it_and_is_raised_as_one_line() -> None:
    """The loop runs on a thread of its own: an exception there ends it (the viewers wait for it) and
    play.py raises it as one line, rather than serving a page whose robot no longer moves."""
    import threading

    from qw_warp.errors import LoopError

    loop = PlayLoop([QUIET], command=WALK)
    loop.raise_failure()  # nothing failed yet
    steps = 0

    def step() -> object:
        nonlocal steps
        steps += 1
        if steps == 3:
            raise FloatingPointError("the state is NaN\nand more")
        return loop.snapshot()

    loop._step = step
    thread = threading.Thread(target=loop.run, args=(threading.Event(), 10.0))
    thread.start()
    thread.join(30.0)
    assert not thread.is_alive() and steps == 3
    with pytest.raises(
        LoopError, match=r"^the viewer's simulation stopped: FloatingPointError: the state is NaN$"
    ):
        loop.raise_failure()
