"""The interactive viewer's simulation loop, which either front end (Viser in the browser,
``mujoco.viewer`` on a desktop) drives and draws, and the tests drive without any viewer.

As mjlab's ``BaseViewer``: one loop steps the simulation; the front ends only queue requests (a
command, a push, reset, pause, single step, speed) and read snapshots of its state. A request is
applied at the start of the next control step, on the loop's thread.

The simulation is the sim-to-sim runner's, not a copy of it: C MuJoCo models and start states from
``qw_warp.evaluation.sim2sim`` (``mujoco_walk_model``, ``start_walks``), the policy through its
``PolicyRunner``
and each control step's physics and foot measurements through ``step_physics`` and its
``FootMeter``, exactly as ``scripts/play_mujoco.py`` walks (``tests/test_play.py`` checks that the
same episode measures the same). Every policy shown walks its own simulation; a policy trained on a
K range also walks an unseen twin at K = 0 under the same commands and pushes, the session's
reference of the impact velocity and the impulse sound proxy (``PlotHistory``). A policy of Unitree's
``unitree_rl_lab`` walks beside the first through its ``UnitreeRunner`` (``simulated_policy`` tells the
folders apart); it gets the velocity command within its ranges and no base height or K, which it does
not take.

The figures the plots show come from the evaluation's own definitions: the impact events of the foot
kernels (the ``<kind>_count_<foot>`` and ``<kind>_velocity_<foot>`` columns of each step's ``info``),
their running mean and impulse energy rate from ``qw_warp.evaluation.evaluate.event_sums`` and
``impact_figures``, and the level in dB from ``qw_warp.evaluation.stats.relative_level_db``.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import pathlib
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from qw_warp.errors import ConfigError, LoopError, exception_line
from qw_warp.evaluation.evaluate import PUSH_DURATION_S, Recording, Setting, event_sums, impact_figures
from qw_warp.evaluation.sim2sim import (
    FootMeter,
    MujocoWalkModel,
    PolicyRunner,
    UnitreeRunner,
    base_rotation,
    observation_noise_levels,
    read_policy_metadata,
    simulated_policy,
    start_walks,
    step_physics,
)
from qw_warp.evaluation.stats import relative_level_db
from qw_warp.kernels.foot_contact import EVENT_KINDS
from qw_warp.policy.onnx_policy import COMMANDS
from qw_warp.policy.unitree import read_deploy_config
from qw_warp.sim.env import INFO_FIELDS
from qw_warp.sim.metrics import FEET
from qw_warp.viewer.options import SPEEDS

FALL_RESET_S = 1.0
"""How long a fallen robot lies before the loop resets every robot to the start state."""


def command_ranges(meta: dict[str, Any]) -> np.ndarray:
    """``[5, 2]`` low and high of each command entry, from ``policy.json``'s ``command_ranges``."""
    ranges = meta["command_ranges"]
    return np.array([ranges[name] for name in COMMANDS], float)


def default_command(meta: dict[str, Any]) -> np.ndarray:
    """The evaluation's main setting (``Setting()``: 0.4 m/s forward) at ``policy.json``'s nominal
    height, K at the top of its range; each held to the policy's ranges."""
    ranges = command_ranges(meta)
    command = np.array(meta["nominal_command"], float)
    command[0] = Setting().vx
    command[4] = ranges[4, 1]
    return np.clip(command, ranges[:, 0], ranges[:, 1])


@dataclasses.dataclass(frozen=True)
class Push:
    """A push of the pelvis for ``PUSH_DURATION_S`` (the evaluation's duration)."""

    force_n: float
    """Horizontal force (N)."""
    direction_deg: float
    """Direction relative to the robot's heading as the push starts: 0 forward, 90 to its left."""


class PolicyWalks:
    """One policy in the viewer: the walk that is shown and, for a policy trained on a K range that
    starts at 0, its K = 0 reference walk (unseen), under the same commands and pushes.

    Each walk has its own runner (its own observation noise stream, seeded as ``walk_mujoco`` seeds
    it), so the shown walk steps exactly as ``play_mujoco.py``'s one episode; both share one
    ``FootMeter``. Every walk starts from the same state (``start_walks`` with ``seed``). A
    ``unitree_rl_lab`` policy has no ``meta`` (``policy.json``), and NaN for the ranges of the base
    height and K it does not take.
    """

    def __init__(self, folder: pathlib.Path, seed: int, stiff: bool, offset_y: float, keep_s: float):
        self.folder = folder
        self.policy = simulated_policy(folder, stiff)
        self.sim: MujocoWalkModel = self.policy.sim
        self.meta: dict[str, Any] | None = None
        if self.policy.unitree:
            velocity = read_deploy_config(folder).command_ranges
            self.ranges = np.vstack([velocity, np.full((len(COMMANDS) - len(velocity), 2), np.nan)])
        else:
            self.meta = read_policy_metadata(folder)
            self.ranges = command_ranges(self.meta)
            terms = self.meta["observation_terms"]
            start = sum(t["size"] for t in terms[: [t["name"] for t in terms].index("command")])
            self.command_slice = slice(start, start + len(COMMANDS))
            self.command_scale = np.asarray(self.meta["observation_scales"]["command"], float)
        self.has_reference = bool(self.ranges[4, 0] == 0.0 < self.ranges[4, 1])
        self.walks = 2 if self.has_reference else 1
        self.seed = seed
        self.offset = np.array([0.0, offset_y, 0.0])
        self.rows: collections.deque[dict[str, np.ndarray]] = collections.deque(
            maxlen=max(1, int(round(keep_s / self.sim.control_dt)))
        )
        """What ``walk_mujoco`` records, per control step of the last ``keep_s`` since the start."""
        self.restart()

    def restart(self) -> None:
        """Every walk at the start state, the policy's history and the meter's contact state fresh."""
        sim = self.sim
        self.datas = [
            start_walks(sim, 1, np.random.default_rng(self.seed), True)[0] for _ in range(self.walks)
        ]
        levels = observation_noise_levels(sim.config, True)
        self.runners: list[PolicyRunner | UnitreeRunner] = [
            self.policy.runner(1, levels, seed=self.seed + 1) for _ in range(self.walks)
        ]
        self.meter = FootMeter(sim.config, sim.model, sim.layout, self.walks, sim.model.opt.timestep)
        self.alive = np.ones(self.walks, bool)
        self.seen = np.full((self.walks, len(COMMANDS)), np.nan)
        self.push_force = np.zeros((self.walks, 3))
        self.push_steps_left = 0
        self.rows.clear()

    def commands(self, command: np.ndarray) -> np.ndarray:
        """``[walks, 5]``: ``command`` clipped to this policy's ranges; the reference walk at K = 0."""
        shown = np.clip(command, self.ranges[:, 0], self.ranges[:, 1])
        commands = np.repeat(shown[None], self.walks, axis=0)
        if self.has_reference:
            commands[1, 4] = 0.0
        return commands

    def heading(self, walk: int) -> float:
        """Yaw (rad) of a walk's pelvis."""
        rotation = base_rotation(self.datas[walk].qpos)
        return math.atan2(rotation[1, 0], rotation[0, 0])

    def start_push(self, push: Push) -> None:
        for walk in range(self.walks):
            angle = self.heading(walk) + math.radians(push.direction_deg)
            self.push_force[walk] = push.force_n * np.array([math.cos(angle), math.sin(angle), 0.0])
        self.push_steps_left = int(round(PUSH_DURATION_S / self.sim.control_dt))

    def step(self, command: np.ndarray) -> np.ndarray:
        """One control step of every walk still standing: observe, act, push, physics. Returns
        ``fell`` ``[walks]``."""
        commands = self.commands(command)
        base = self.sim.layout.base_body
        pushing = self.push_steps_left > 0
        for walk in np.flatnonzero(self.alive):
            runner, data = self.runners[walk], self.datas[walk]
            observation = runner.observe([data], commands[walk][None])[0]
            self.seen[walk] = self._command_seen(runner, observation)
            runner.act([data])
            data.xfrc_applied[base, :] = 0.0
            data.xfrc_applied[base, :3] = self.push_force[walk] if pushing else 0.0
        self.push_steps_left = max(0, self.push_steps_left - 1)
        measured = step_physics(self.sim, self.datas, self.alive, self.meter, commands[:, 4])
        self.rows.append(
            {
                "info": measured.info,
                "lin_vel": np.stack([base_rotation(d.qpos).T @ d.qvel[:3] for d in self.datas]),
                "yaw": np.array([d.qvel[5] for d in self.datas]),
                "height": np.array([d.qpos[2] for d in self.datas]),
                "force": measured.force,
                "contact": (measured.force > self.sim.config.noise_penalty.contact_force_threshold).astype(
                    float
                ),
                "done": measured.fell,
                "commands": commands,
            }
        )
        self.alive &= measured.fell == 0
        return measured.fell

    def _command_seen(self, runner: PolicyRunner | UnitreeRunner, observation: np.ndarray) -> np.ndarray:
        """``[5]``: the command in ``observation``, unscaled (for a ``unitree_rl_lab`` policy the newest
        frame of its velocity command, then NaN for the base height and K)."""
        if isinstance(runner, UnitreeRunner):
            assert runner.history is not None
            seen = np.full(len(COMMANDS), np.nan)
            seen[:3] = runner.history["velocity_commands"][0, -1]
            return seen
        return observation[self.command_slice] / self.command_scale

    def seen_command(self, walk: int = 0) -> np.ndarray:
        """The command in the walk's last observation, unscaled: what the policy was given (a copy: a
        snapshot keeps the step it was taken at while the loop steps on)."""
        return self.seen[walk].copy()

    def recording(self, steps: int | None = None) -> Recording:
        """The last ``steps`` control steps since the start (all kept with ``None``) as a ``Recording``,
        one setting per walk (the command of the last step), as ``walk_mujoco`` records."""
        rows = list(self.rows)[-steps:] if steps else list(self.rows)
        stack = lambda key: np.stack([row[key] for row in rows])  # noqa: E731
        commands = rows[-1]["commands"]
        return Recording(
            info=stack("info"),
            base_lin_vel=stack("lin_vel"),
            yaw_rate=stack("yaw"),
            base_height=stack("height"),
            foot_force=stack("force"),
            foot_contact=stack("contact"),
            corner_vel=np.zeros((len(rows), self.walks, 2, 4, 3)),
            done=stack("done"),
            commands=commands,
            control_dt=self.sim.control_dt,
            settings=tuple(Setting(vx=c[0], vy=c[1], yaw_rate=c[2], height=c[3], k=c[4]) for c in commands),
            episodes=1,
        )


def step_impacts(info: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per walk and foot ``[walks, 2]``: the impact events (touchdowns and re-contacts) of one control
    step's ``info`` rows and their mean impact velocity (m/s; NaN without an event)."""
    column = INFO_FIELDS.index
    count = np.zeros(info.shape[:-1] + (2,))
    total = np.zeros_like(count)
    for foot, side in enumerate(FEET):
        for kind in EVENT_KINDS:
            count[..., foot] += info[..., column(f"{kind}_count_{side}")]
            total[..., foot] += info[..., column(f"{kind}_velocity_{side}")]
    with np.errstate(invalid="ignore", divide="ignore"):
        return count, np.where(count > 0, total / count, np.nan)


def running_figures(recording: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Per walk of ``recording``: the mean impact velocity of its events (m/s, both feet, touchdowns
    and re-contacts pooled; NaN without one) and their impulse energy rate ``sum J^2`` per second (the
    impulse sound proxy's, ``impact_figures``'s ``impulse_sq_per_s``)."""
    steps, walks = recording.info.shape[:2]
    sums = event_sums(recording, np.ones((steps, walks), bool))
    velocity, energy = np.full(walks, np.nan), np.full(walks, np.nan)
    seconds = np.array([steps * recording.control_dt])
    for walk in range(walks):
        figures = impact_figures({k: v[walk : walk + 1] for k, v in sums.items()}, seconds)["both"]["impacts"]
        velocity[walk] = figures["velocity"]["mean"]
        energy[walk] = figures["impulse_sq_per_s"][0]
    return velocity, energy


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """The loop's state after a control step, for drawing (one entry per policy, its shown walk)."""

    step: int
    time_s: float
    """Simulated time since the last reset."""
    session_s: float
    """Simulated time since the viewer started (the plots' clock)."""
    qpos: tuple[np.ndarray, ...]
    offsets: tuple[np.ndarray, ...]
    command: np.ndarray
    seen_commands: tuple[np.ndarray, ...]
    """What each policy's last observation held as its command (unscaled)."""
    speed_mps: tuple[float, ...]
    """Horizontal speed of each pelvis (m/s)."""
    height_m: tuple[float, ...]
    falls: tuple[int, ...]
    pushing: bool
    paused: bool
    speed: float
    real_time_factor: float
    """Simulated seconds per wall-clock second over the last second of running."""


class PlotHistory:
    """The last ``history_s`` of what the plots show, on the session's clock.

    * ``events``: every control step with an impact: time, policy, foot, mean impact velocity;
    * ``running``: every ``every_steps`` control steps, per policy, the running mean impact velocity
      and impulse energy rate over the last ``window_s`` (``running_figures``), the same for the
      reference walk at K = 0 of the first policy, and each policy's impulse sound proxy against that
      reference in dB (``relative_level_db``).
    """

    def __init__(self, robots: int, control_dt: float, history_s: float, window_s: float, every_steps: int):
        self.robots = robots
        self.window_steps = max(1, int(round(window_s / control_dt)))
        self.every_steps = every_steps
        self.history_s = history_s
        self.window_s = window_s
        self.events: collections.deque[tuple[float, int, int, float]] = collections.deque()
        self.running: collections.deque[tuple[float, np.ndarray, float, np.ndarray]] = collections.deque()

    def add_step(self, session_s: float, step: int, robots: Sequence[PolicyWalks]) -> None:
        for r, robot in enumerate(robots):
            count, velocity = step_impacts(robot.rows[-1]["info"][0])
            for foot in np.flatnonzero(count > 0):
                self.events.append((session_s, r, int(foot), float(velocity[foot])))
        if step % self.every_steps == 0:
            self.running.append((session_s, *self.figures(robots)))
        while self.events and self.events[0][0] < session_s - self.history_s:
            self.events.popleft()
        while self.running and self.running[0][0] < session_s - self.history_s:
            self.running.popleft()

    def figures(self, robots: Sequence[PolicyWalks]) -> tuple[np.ndarray, float, np.ndarray]:
        """Per policy the running mean impact velocity, the reference's, and each policy's impulse
        proxy against the reference (dB; NaN where the reference or the policy had no impact)."""
        velocity, energy = np.full(len(robots), np.nan), np.full(len(robots), np.nan)
        reference_velocity, reference_energy = math.nan, math.nan
        for r, robot in enumerate(robots):
            v, e = running_figures(robot.recording(self.window_steps))
            velocity[r], energy[r] = v[0], e[0]
            if r == 0:
                # The reference: the twin at K = 0, or the policy itself where its only K is 0.
                if robot.has_reference and robot.alive[1]:
                    reference_velocity, reference_energy = v[1], e[1]
                elif robot.ranges[4, 1] == 0.0:
                    reference_velocity, reference_energy = v[0], e[0]
        level = np.array(
            [relative_level_db(np.array([e]), np.array([reference_energy]))["db"] for e in energy]
        )
        return velocity, reference_velocity, level


class PlayLoop:
    """The viewer's simulation: one ``PolicyWalks`` per policy (the first at y = 0, each next one a
    metre to the left), one command for all (each policy gets it clipped to its own ranges), pushes,
    reset, pause, single steps and a speed of real time or slower.

    ``step`` runs one control step on the caller's thread; ``run`` paces steps against the wall
    clock until stopped. The ``request_*`` methods may be called from any thread.
    """

    def __init__(
        self,
        policies: Sequence[pathlib.Path],
        command: Sequence[float] | None = None,
        seed: int = 0,
        stiff: bool = False,
        history_s: float = 10.0,
        window_s: float = 4.0,
        plot_every_s: float = 0.1,
    ):
        keep_s = max(history_s, window_s)
        self.robots = [
            PolicyWalks(folder, seed, stiff, offset_y=float(i), keep_s=keep_s)
            for i, folder in enumerate(policies)
        ]
        self.control_dt = self.robots[0].sim.control_dt
        first = self.robots[0].meta
        if first is None:
            raise ConfigError(
                f"{policies[0]}: the first policy sets the command's ranges, and a unitree_rl_lab policy has "
                "no base-height or K command; show it beside a qw-warp policy"
            )
        self.command = default_command(first) if command is None else np.array(command, float)
        self.ranges = command_ranges(first)
        self.history = PlotHistory(
            len(self.robots),
            self.control_dt,
            history_s,
            window_s,
            max(1, int(round(plot_every_s / self.control_dt))),
        )
        self.falls = [0] * len(self.robots)
        self.steps_since_reset = 0
        self.session_steps = 0
        self.paused = False
        self.speed = 1.0
        self.fallen_at: int | None = None
        self._requests: collections.deque[tuple[str, Any]] = collections.deque()
        self._lock = threading.Lock()
        self._rtf_marks: collections.deque[tuple[float, int]] = collections.deque()
        self._snapshot = self._take_snapshot()
        self.failure: Exception | None = None
        """The exception that ended :meth:`run`, if one did."""

    # ---------------------------------------------------------------- requests (any thread)
    def request_command(self, name: str, value: float) -> None:
        """Set one command entry (``COMMANDS``), applied at the next control step."""
        self._requests.append(("command", (COMMANDS.index(name), float(value))))

    def request_push(self, push: Push) -> None:
        self._requests.append(("push", push))

    def request_reset(self) -> None:
        self._requests.append(("reset", None))

    def request_pause(self, paused: bool) -> None:
        self._requests.append(("pause", paused))

    def request_single_step(self) -> None:
        """One control step while paused."""
        self._requests.append(("single_step", None))

    def request_speed(self, speed: float) -> None:
        self._requests.append(("speed", float(speed)))

    # ---------------------------------------------------------------- the loop's thread
    def _apply_requests(self) -> int:
        """Apply the queued requests; returns how many single steps were asked for."""
        single = 0
        while self._requests:
            kind, payload = self._requests.popleft()
            if kind == "command":
                index, value = payload
                self.command[index] = np.clip(value, *self.ranges[index])
            elif kind == "push":
                for robot in self.robots:
                    robot.start_push(payload)
            elif kind == "reset":
                self.reset()
            elif kind == "pause":
                self.paused = payload
            elif kind == "single_step":
                single += 1
            elif kind == "speed":
                self.speed = min(SPEEDS, key=lambda s: abs(s - payload))
        return single

    def reset(self) -> None:
        """Every robot back to the start state (the session's plots and fall count go on)."""
        for robot in self.robots:
            robot.restart()
        self.steps_since_reset = 0
        self.fallen_at = None

    def step(self) -> Snapshot:
        """Apply the queued requests, then one control step of every policy."""
        self._apply_requests()
        return self._step()

    def _step(self) -> Snapshot:
        for r, robot in enumerate(self.robots):
            fell = robot.step(self.command)
            if fell[0]:
                self.falls[r] += 1
                self.fallen_at = self.steps_since_reset if self.fallen_at is None else self.fallen_at
        self.steps_since_reset += 1
        self.session_steps += 1
        with self._lock:
            self.history.add_step(self.session_steps * self.control_dt, self.session_steps, self.robots)
        if (
            self.fallen_at is not None
            and self.steps_since_reset - self.fallen_at >= FALL_RESET_S / self.control_dt
        ):
            self.reset()
        snapshot = self._take_snapshot()
        with self._lock:
            self._snapshot = snapshot
        return snapshot

    def _take_snapshot(self) -> Snapshot:
        now = time.perf_counter()
        self._rtf_marks.append((now, self.session_steps))
        while len(self._rtf_marks) > 2 and self._rtf_marks[0][0] < now - 1.0:
            self._rtf_marks.popleft()
        (t0, s0), (t1, s1) = self._rtf_marks[0], self._rtf_marks[-1]
        rtf = (s1 - s0) * self.control_dt / (t1 - t0) if t1 > t0 else 0.0
        return Snapshot(
            step=self.session_steps,
            time_s=self.steps_since_reset * self.control_dt,
            session_s=self.session_steps * self.control_dt,
            qpos=tuple(robot.datas[0].qpos.copy() for robot in self.robots),
            offsets=tuple(robot.offset for robot in self.robots),
            command=self.command.copy(),
            seen_commands=tuple(robot.seen_command() for robot in self.robots),
            speed_mps=tuple(float(np.linalg.norm(robot.datas[0].qvel[:2])) for robot in self.robots),
            height_m=tuple(float(robot.datas[0].qpos[2]) for robot in self.robots),
            falls=tuple(self.falls),
            pushing=self.robots[0].push_steps_left > 0,
            paused=self.paused,
            speed=self.speed,
            real_time_factor=rtf if not self.paused else 0.0,
        )

    def plot_series(
        self,
    ) -> tuple[list[tuple[float, int, int, float]], list[tuple[float, np.ndarray, float, np.ndarray]]]:
        """Copies of ``history.events`` and ``history.running`` (any thread)."""
        with self._lock:
            return list(self.history.events), list(self.history.running)

    def snapshot(self) -> Snapshot:
        """The state after the latest control step (any thread)."""
        with self._lock:
            return self._snapshot

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Step in real time (or ``speed`` times it) until ``stop`` is set or ``duration_s`` of simulated
        time has passed. Paused, it steps only on single-step requests. Behind the wall clock (a
        machine too slow for the speed), it runs as fast as it can, never catching up in a burst.

        An exception ends it, kept for :meth:`raise_failure` (this runs on a thread of its own, whose
        exception would otherwise be lost while the viewer stayed up)."""
        try:
            self._run(stop, duration_s)
        except Exception as err:  # a diverged simulation, or any other: the viewer must end with it
            self.failure = err

    def raise_failure(self) -> None:
        """Raise ``LoopError`` (one line) for the exception that ended :meth:`run`, if one did."""
        if self.failure is not None:
            raise LoopError(f"the viewer's simulation stopped: {exception_line(self.failure)}")

    def _run(self, stop: threading.Event, duration_s: float | None) -> None:
        next_due = time.perf_counter()
        while not stop.is_set():
            if duration_s is not None and self.session_steps * self.control_dt >= duration_s - 1e-9:
                return
            single = self._apply_requests()
            if self.paused:
                for _ in range(single):
                    self._step()
                with self._lock:
                    self._snapshot = self._take_snapshot()
                stop.wait(0.01)
                next_due = time.perf_counter()
                continue
            self._step()
            next_due += self.control_dt / self.speed
            delay = next_due - time.perf_counter()
            if delay > 0:
                stop.wait(delay)
            elif delay < -0.1:
                next_due = time.perf_counter()
