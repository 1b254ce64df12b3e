"""The desktop front end of the viewer: MuJoCo's own passive viewer (``mujoco.viewer``) drawing the
``PlayLoop``'s robots, with keys for the command, K, pushes, pause, single step, speed and reset.
It has no plots (the web viewer has them). The camera tracks the first robot's pelvis; every further
robot is drawn into the same scene beside it (``mjv_addGeoms``)."""

from __future__ import annotations

import threading
import time

from qw_warp.policy.onnx_policy import COMMANDS
from qw_warp.viewer.drawing import RobotPose
from qw_warp.viewer.loop import PlayLoop, Push
from qw_warp.viewer.options import SPEEDS

# GLFW key codes (mujoco.viewer passes them to the key callback).
KEY_SPACE, KEY_COMMA, KEY_MINUS, KEY_PERIOD, KEY_EQUAL = 32, 44, 45, 46, 61
KEY_LEFT_BRACKET, KEY_RIGHT_BRACKET = 91, 93
KEY_ENTER, KEY_INSERT, KEY_DELETE = 257, 260, 261
KEY_RIGHT, KEY_LEFT, KEY_DOWN, KEY_UP = 262, 263, 264, 265
KEY_PAGE_UP, KEY_PAGE_DOWN, KEY_HOME, KEY_END = 266, 267, 268, 269

COMMAND_KEYS: dict[int, tuple[str, float]] = {
    KEY_UP: ("vx", 0.1),
    KEY_DOWN: ("vx", -0.1),
    KEY_COMMA: ("vy", 0.05),
    KEY_PERIOD: ("vy", -0.05),
    KEY_LEFT: ("yaw_rate", 0.1),
    KEY_RIGHT: ("yaw_rate", -0.1),
    KEY_RIGHT_BRACKET: ("base_height", 0.01),
    KEY_LEFT_BRACKET: ("base_height", -0.01),
    KEY_EQUAL: ("K", 0.1),
    KEY_MINUS: ("K", -0.1),
}
"""Key -> (command entry, change per press)."""
PUSH_KEYS: dict[int, Push] = {KEY_INSERT: Push(100.0, 90.0), KEY_DELETE: Push(100.0, -90.0)}
KEY_HELP = (
    "keys: Up/Down vx, comma/period vy, Left/Right yaw rate, ]/[ base height, =/- K, Insert/Delete push "
    "left/right (100 N, 0.5 s), Space pause, Page Down single step, Home/End faster/slower, Enter reset"
)


def handle_key(loop: PlayLoop, key: int) -> None:
    """Queue the request of ``key`` (keys without one are MuJoCo's own)."""
    snapshot = loop.snapshot()
    if key in COMMAND_KEYS:
        name, change = COMMAND_KEYS[key]
        loop.request_command(name, snapshot.command[COMMANDS.index(name)] + change)
    elif key in PUSH_KEYS:
        loop.request_push(PUSH_KEYS[key])
    elif key == KEY_SPACE:
        loop.request_pause(not snapshot.paused)
    elif key == KEY_PAGE_DOWN:
        loop.request_single_step()
    elif key in (KEY_HOME, KEY_END):
        index = SPEEDS.index(snapshot.speed) + (-1 if key == KEY_HOME else 1)
        loop.request_speed(SPEEDS[min(max(index, 0), len(SPEEDS) - 1)])
    elif key == KEY_ENTER:
        loop.request_reset()


def overlay(loop: PlayLoop) -> tuple[str, str]:
    """The text drawn in the window's corner: the command, what each robot does, the run state."""
    s = loop.snapshot()
    names = [robot.folder.name for robot in loop.robots]
    left = ["vx", "vy", "yaw rate", "height", "K", *names, "", "speed"]
    right = [
        *(f"{v:.2f}" for v in s.command[:3]),
        f"{s.command[3]:.3f}",
        f"{s.command[4]:.2f}",
        *(f"{s.speed_mps[r]:.2f} m/s, {s.height_m[r]:.3f} m, falls {s.falls[r]}" for r in range(len(names))),
        "",
        "paused" if s.paused else f"{s.real_time_factor:.2f} x real time (set {s.speed:g})",
    ]
    return "\n".join(left), "\n".join(right)


def run_native(loop: PlayLoop, duration_s: float | None = None, frame_rate: float = 60.0) -> None:
    """Open the passive viewer and run ``loop`` until the window closes or ``duration_s`` passes."""
    import mujoco.viewer

    poses = [RobotPose(robot.sim.config, robot.offset) for robot in loop.robots]
    first = poses[0]
    first.pose(loop.robots[0].datas[0].qpos)
    mujoco.mj_forward(first.model, first.data)
    stop = threading.Event()
    thread = threading.Thread(target=loop.run, args=(stop, duration_s), daemon=True, name="loop")
    options, perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
    print(KEY_HELP, flush=True)
    with mujoco.viewer.launch_passive(
        first.model,
        first.data,
        key_callback=lambda key: handle_key(loop, key),
        show_left_ui=False,
        show_right_ui=False,
    ) as viewer:
        viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        viewer.cam.trackbodyid = first.layout.base_body
        viewer.cam.distance, viewer.cam.elevation, viewer.cam.azimuth = 4.0, -15.0, 135.0
        thread.start()
        while viewer.is_running() and thread.is_alive():
            started = time.perf_counter()
            snapshot = loop.snapshot()
            with viewer.lock():
                first.pose(snapshot.qpos[0])
                viewer.user_scn.ngeom = 0
                for r, pose in enumerate(poses[1:], start=1):
                    pose.pose(snapshot.qpos[r])
                    mujoco.mjv_addGeoms(
                        pose.model,
                        pose.data,
                        options,
                        perturb,
                        mujoco.mjtCatBit.mjCAT_DYNAMIC,
                        viewer.user_scn,
                    )
            # Not under viewer.lock(): set_texts takes the viewer's own lock (a crash inside ours).
            viewer.set_texts(
                (mujoco.mjtFontScale.mjFONTSCALE_150, mujoco.mjtGridPos.mjGRID_TOPLEFT, *overlay(loop))
            )
            viewer.sync()
            time.sleep(max(0.0, 1.0 / frame_rate - (time.perf_counter() - started)))
    stop.set()
    thread.join(5.0)
    # Closing returns before the viewer's own thread has destroyed its window; an interpreter that
    # exits meanwhile crashes in it. That thread is named after its target (_launch_internal).
    for viewer_thread in threading.enumerate():
        if viewer_thread.name.endswith("(_launch_internal)"):
            viewer_thread.join(5.0)
