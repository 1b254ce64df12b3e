"""The web front end of the viewer, on Viser: the G1 of every policy with its meshes and sole corners,
sliders for the command and K, push, pause, step and reset, a status line and live impact plots
(uPlot). Viser serves its own built client (shipped in its wheel), so the page works offline.

The front end only queues requests to the ``PlayLoop`` and draws its snapshots: the robots at up to
``frame_rate`` frames per second, the plots and the status line ``plot_rate`` times a second.
"""

from __future__ import annotations

import contextlib
import io
import math
import threading
import time
from typing import Any

import numpy as np

from qw_warp.errors import ConfigError
from qw_warp.policy.onnx_policy import COMMANDS
from qw_warp.viewer.drawing import MESH_REDUCTION, RobotPose, corner_bodies, geom_mesh, geom_rgb, mesh_geoms
from qw_warp.viewer.loop import PlayLoop, Push, Snapshot
from qw_warp.viewer.options import SPEEDS, check_port_free

POLICY_COLORS = ("#1f77b4", "#d95f02", "#2ca02c", "#9467bd")
"""Plot colour of each policy (the first is the one played; the others from ``--compare``)."""
FOOT_COLORS = (("#1f77b4", "#7fb8e6"), ("#d95f02", "#f5b07a"), ("#2ca02c", "#98df8a"), ("#9467bd", "#c5b0d5"))
REFERENCE_COLOR = "#7f7f7f"
CORNER_RGB = (255, 80, 0)
SLIDER_STEPS = {"vx": 0.05, "vy": 0.05, "yaw_rate": 0.05, "base_height": 0.005, "K": 0.05}
SLIDER_LABELS = {
    "vx": "vx (m/s)",
    "vy": "vy (m/s)",
    "yaw_rate": "yaw rate (rad/s)",
    "base_height": "base height (m)",
    "K": "K (quietness)",
}


class WebViewer:
    """A Viser server showing ``loop``: call ``run`` (blocking) or ``start`` / ``stop``."""

    def __init__(
        self,
        loop: PlayLoop,
        host: str = "127.0.0.1",
        port: int = 8080,
        frame_rate: float = 30.0,
        plot_rate: float = 10.0,
        names: tuple[str, ...] | None = None,
    ):
        import viser

        check_port_free(host, port)
        self.loop = loop
        self.frame_rate, self.plot_rate = frame_rate, plot_rate
        self.names = names or tuple(robot.folder.name for robot in loop.robots)
        with contextlib.redirect_stdout(io.StringIO()):  # Viser's banner; run() prints the address
            self.server = viser.ViserServer(host=host, port=port, label="qw-warp play", verbose=False)
        if self.server.get_port() != port:  # taken between the check and the start
            self.server.stop()
            raise ConfigError(f"--port {port} is in use on {host}; pick another with --port")
        self.url = f"http://{host}:{port}"
        self.frames_sent = 0
        self.plots_sent = 0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._follow_anchor: np.ndarray | None = None
        self.poses = [RobotPose(robot.sim.config, robot.offset) for robot in loop.robots]
        self._build_scene()
        self._build_gui()

    # ---------------------------------------------------------------- scene
    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        # Image-based lighting and shadows cost a browser without a GPU most: 30 frames a second
        # instead of one in software WebGL.
        scene.configure_environment_map(None)
        scene.configure_default_lights(cast_shadow=False)
        scene.add_light_hemisphere(
            "/sky", sky_color=(255, 255, 255), ground_color=(120, 120, 130), intensity=2.0
        )
        scene.add_grid("/floor", width=40.0, height=40.0, cell_size=0.5, section_size=1.0, plane="xy")
        self.body_frames: list[dict[int, Any]] = []
        for r, pose in enumerate(self.poses):
            model = pose.model
            frames = {}
            corners = dict(corner_bodies(pose.layout))
            data = pose.pose(self.loop.robots[r].datas[0].qpos)
            for body in range(1, model.nbody):
                geoms = mesh_geoms(model, body)
                if not geoms and body not in corners:
                    continue
                path = f"/robot{r}/{model.body(body).name}"
                frames[body] = scene.add_frame(
                    path, show_axes=False, position=data.xpos[body], wxyz=data.xquat[body]
                )
                for g in geoms:
                    vertices, faces = geom_mesh(model, g, MESH_REDUCTION)
                    scene.add_mesh_simple(
                        f"{path}/mesh{g}",
                        vertices,
                        faces,
                        color=geom_rgb(model, g),
                        position=model.geom_pos[g],
                        wxyz=model.geom_quat[g],
                        cast_shadow=False,
                        receive_shadow=False,
                    )
                if body in corners:
                    scene.add_point_cloud(
                        f"{path}/sole_corners",
                        points=corners[body].astype(np.float32),
                        colors=CORNER_RGB,
                        point_size=0.025,
                        point_shape="circle",
                    )
            self.body_frames.append(frames)
        self.push_arrow = scene.add_line_segments(
            "/push",
            points=np.zeros((1, 2, 3), np.float32),
            colors=(220, 30, 30),
            thickness=0.03,
            visible=False,
        )
        first = self.loop.robots[0].datas[0].qpos
        self.server.initial_camera.position = (first[0] - 1.6, first[1] - 2.6, 1.4)
        self.server.initial_camera.look_at = (first[0], first[1] + 0.5 * (len(self.poses) - 1), 0.6)

    def draw_robots(self, snapshot: Snapshot) -> None:
        """Every robot at its latest pose (and the push while it lasts), in one update."""
        with self.server.atomic():
            for r, pose in enumerate(self.poses):
                data = pose.pose(snapshot.qpos[r])
                for body, frame in self.body_frames[r].items():
                    frame.position = data.xpos[body]
                    frame.wxyz = data.xquat[body]
            base = self.poses[0].data.xpos[self.poses[0].layout.base_body]
            force = self.loop.robots[0].push_force[0]
            if snapshot.pushing and np.any(force):
                # A line into the pelvis along the force, 0.6 m per 100 N.
                self.push_arrow.points = np.array([[base - 0.006 * force, base]], np.float32)
                self.push_arrow.visible = True
            else:
                self.push_arrow.visible = False
        if self.follow.value:
            self._follow(np.array(snapshot.qpos[0][:3]))
        self.frames_sent += 1

    def show_robots(self, visible: bool) -> None:
        """Show or hide every robot (its meshes and sole corners)."""
        with self.server.atomic():
            for frames in self.body_frames:
                for frame in frames.values():
                    frame.visible = visible

    def _follow(self, pelvis: np.ndarray) -> None:
        """Move every client's camera with the first robot's pelvis (the user's orbit is kept)."""
        anchor = np.array([pelvis[0], pelvis[1], 0.0])
        if self._follow_anchor is None:
            self._follow_anchor = anchor
        delta = anchor - self._follow_anchor
        if np.linalg.norm(delta) < 0.02:
            return
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.look_at = client.camera.look_at + delta
                client.camera.position = client.camera.position + delta
        self._follow_anchor = anchor

    # ---------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        import viser.uplot as up

        gui = self.server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        loop = self.loop
        self.status = gui.add_markdown("starting ...")
        self.sliders = {}
        with gui.add_folder("Command (applied at the next control step)"):
            for i, name in enumerate(COMMANDS):
                low, high = loop.ranges[i]
                slider = gui.add_slider(
                    SLIDER_LABELS[name],
                    min=float(low),
                    max=float(high),
                    step=SLIDER_STEPS[name],
                    initial_value=float(loop.command[i]),
                    disabled=low == high,
                    hint=f"policy.json's range {low:g} to {high:g}",
                )
                slider.on_update(lambda event, name=name: loop.request_command(name, event.target.value))
                self.sliders[name] = slider
        history = loop.history
        time_scale = {"x": up.Scale(time=False, auto=False, range=(-history.history_s, 0.0))}
        x_axis = up.Axis(label="seconds ago")
        empty = np.zeros(0)
        with gui.add_folder("Impacts"):
            event_series = [up.Series(label="t")]
            for r, name in enumerate(self.names):
                for foot, side in enumerate(("left", "right")):
                    event_series.append(
                        up.Series(
                            label=f"{name} {side}",
                            stroke=FOOT_COLORS[r % 4][foot],
                            width=0,
                            points=up.Series_Points(show=True, size=7, fill=FOOT_COLORS[r % 4][foot]),
                        )
                    )
            self.events_plot = gui.add_uplot(
                data=tuple(empty for _ in event_series),
                series=tuple(event_series),
                title="impact velocity of each landing (m/s)",
                scales={**time_scale, "y": up.Scale(auto=False, range=(0.0, 1.0))},
                axes=(x_axis, up.Axis(label="m/s")),
                aspect=2.6,
            )
            window = f"last {history.window_s:g} s"
            velocity_series = [up.Series(label="t")]
            for r, name in enumerate(self.names):
                velocity_series.append(up.Series(label=name, stroke=POLICY_COLORS[r % 4], width=2))
            velocity_series.append(
                up.Series(label=f"{self.names[0]} K = 0", stroke=REFERENCE_COLOR, width=2, dash=(6.0, 4.0))
            )
            self.velocity_plot = gui.add_uplot(
                data=tuple(empty for _ in velocity_series),
                series=tuple(velocity_series),
                title=f"mean impact velocity, {window} (m/s)",
                scales={**time_scale, "y": up.Scale(auto=False, range=(0.0, 1.0))},
                axes=(x_axis, up.Axis(label="m/s")),
                aspect=2.6,
            )
            level_series = [up.Series(label="t")]
            for r, name in enumerate(self.names):
                level_series.append(up.Series(label=name, stroke=POLICY_COLORS[r % 4], width=2))
            self.level_plot = gui.add_uplot(
                data=tuple(empty for _ in level_series),
                series=tuple(level_series),
                title=f"impulse sound proxy vs {self.names[0]} at K = 0, {window} (dB)",
                scales={**time_scale, "y": up.Scale(auto=False, range=(0.0, 1.0))},
                axes=(x_axis, up.Axis(label="dB")),
                aspect=2.6,
            )

        with gui.add_folder("Push"):
            self.push_force = gui.add_slider("force (N)", min=0.0, max=300.0, step=10.0, initial_value=100.0)
            self.push_direction = gui.add_slider(
                "direction (deg, 90 = to its left)", min=-180.0, max=180.0, step=15.0, initial_value=90.0
            )
            push = gui.add_button("Push for 0.5 s")
            push.on_click(lambda _: loop.request_push(Push(self.push_force.value, self.push_direction.value)))
        with gui.add_folder("Simulation"):
            self.pause = gui.add_button("Resume" if loop.paused else "Pause")
            self.pause.on_click(lambda _: self._toggle_pause())
            step = gui.add_button("Single step (paused)")
            step.on_click(lambda _: loop.request_single_step())
            reset = gui.add_button("Reset")
            reset.on_click(lambda _: loop.request_reset())
            labels = tuple(f"{s:g} x real time" for s in SPEEDS)
            speed = gui.add_dropdown("speed", options=labels, initial_value=labels[SPEEDS.index(loop.speed)])
            speed.on_update(lambda event: loop.request_speed(SPEEDS[labels.index(event.target.value)]))
            self.follow = gui.add_checkbox("camera follows the robot", initial_value=True)

    def _set_y_range(self, plot: Any, values: np.ndarray, floor: float | None) -> None:
        current = tuple(plot.scales["y"].get("range", (0.0, 0.0)))
        wanted = y_range(values, current, floor)
        if wanted != current:  # rarely: a new range redraws the plot from scratch
            plot.scales = {**plot.scales, "y": {"auto": False, "range": wanted}}

    def _toggle_pause(self) -> None:
        paused = self.pause.label == "Pause"
        self.loop.request_pause(paused)
        self.pause.label = "Resume" if paused else "Pause"

    def draw_plots(self, snapshot: Snapshot) -> None:
        """The plots and the status line from the loop's history."""
        events, running = self.loop.plot_series()
        now = snapshot.session_s
        columns = 2 * len(self.names)
        if events:
            times = sorted({t for t, _, _, _ in events})
            row = {t: i for i, t in enumerate(times)}
            values = np.full((columns, len(times)), np.nan)
            for t, r, foot, velocity in events:
                values[2 * r + foot, row[t]] = velocity
            self.events_plot.data = (np.array(times) - now, *values)
            self._set_y_range(self.events_plot, values, 0.0)
        if running:
            times = np.array([t for t, _, _, _ in running]) - now
            velocity = np.array([v for _, v, _, _ in running]).T
            reference = np.array([ref for _, _, ref, _ in running])
            level = np.array([db for _, _, _, db in running]).T
            self.velocity_plot.data = (times, *velocity, reference)
            self._set_y_range(self.velocity_plot, np.concatenate([velocity.ravel(), reference]), 0.0)
            self.level_plot.data = (times, *level)
            self._set_y_range(self.level_plot, level, None)
        self.status.content = status_text(snapshot, self.names)
        self.plots_sent += 1

    # ---------------------------------------------------------------- running
    def start(self, duration_s: float | None = None) -> None:
        """The loop and the drawing in threads of their own."""
        self._threads = [
            threading.Thread(target=self.loop.run, args=(self._stop, duration_s), daemon=True, name="loop"),
            threading.Thread(target=self._draw, daemon=True, name="draw"),
        ]
        for thread in self._threads:
            thread.start()

    def _draw(self) -> None:
        next_frame = next_plot = time.perf_counter()
        drawn = np.zeros(0)
        while not self._stop.is_set():
            now = time.perf_counter()
            snapshot = self.loop.snapshot()
            pose = np.concatenate(snapshot.qpos)
            if now >= next_frame and not np.array_equal(pose, drawn):  # nothing moved while paused
                self.draw_robots(snapshot)
                drawn = pose
                next_frame = max(next_frame + 1.0 / self.frame_rate, now)
            if now >= next_plot:
                self.draw_plots(snapshot)
                next_plot = max(next_plot + 1.0 / self.plot_rate, now)
            self._stop.wait(max(0.0, min(next_frame, next_plot) - time.perf_counter()))

    def wait(self) -> None:
        """Until the loop ends (``duration_s``) or Ctrl-C."""
        try:
            while self._threads[0].is_alive():
                self._threads[0].join(0.2)
        except KeyboardInterrupt:
            pass

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(5.0)
        with contextlib.redirect_stdout(io.StringIO()):  # Viser's goodbye line
            self.server.stop()


def y_range(values: np.ndarray, current: tuple[float, float], floor: float | None) -> tuple[float, float]:
    """A plot's y range for ``values`` (NaN where a series has no value; uPlot cannot range those
    itself): ``current`` while the finite values fill more than a third of it and stay inside, else a
    new one with a margin (from ``floor`` up where given)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return current
    low, high = float(finite.min()), float(finite.max())
    span = current[1] - current[0]
    if current[0] <= low and high <= current[1] and high - low > span / 3:
        return current
    margin = max(0.1 * (high - low), 0.05)
    low = floor if floor is not None else math.floor((low - margin) * 20) / 20
    return low, math.ceil((high + margin) * 20) / 20


def status_text(snapshot: Snapshot, names: tuple[str, ...]) -> str:
    """The status line: per policy its speed, commanded and actual height, falls; then K, time and
    how fast the simulation runs."""
    parts = []
    for r, name in enumerate(names):
        seen = snapshot.seen_commands[r]
        height = f"commanded {seen[3]:.3f}" if math.isfinite(seen[3]) else "no height command"
        parts.append(
            f"**{name}**: {snapshot.speed_mps[r]:.2f} m/s (commanded {math.hypot(seen[0], seen[1]):.2f}), "
            f"height {snapshot.height_m[r]:.3f} m ({height}), falls {snapshot.falls[r]}"
        )
    state = "paused" if snapshot.paused else f"{snapshot.real_time_factor:.2f} x real time"
    parts.append(f"K {snapshot.command[4]:.2f} · t = {snapshot.time_s:.1f} s · {state}")
    return "  \n".join(parts)
