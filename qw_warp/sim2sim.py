"""Sim-to-sim: a shipped policy in plain C MuJoCo on the CPU (no Warp, no JAX), as a robot runner would.

The runner side reads only ``policy.json`` (joint order, standing pose, scales, gains, rates, command
layout) and ``policy.onnx`` (through onnxruntime). The simulator side is the same G1 model, built by
``qw_warp.model`` from the env config stored in ``policy.json``. Per policy step (50 Hz): build
``o_t`` (Eq. 3), shift the history, run the ONNX policy, set the PD targets (Eq. 5), then four
200 Hz ``mj_step``. After each ``mj_step`` the sole corners' velocities (Eq. 2, via
``mj_objectVelocity``) and the feet's floor forces (``mj_contactForce``) give the same touchdown
metrics as the Warp evaluation, at physics-substep resolution.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

import mujoco
import numpy as np

from configs.env import EnvConfig
from configs.serialize import from_dict
from qw_warp.errors import ConfigError
from qw_warp.metrics import FEET, IMPACT_FORCE_N, touchdown_min_air_substeps
from qw_warp.model import build_model


@dataclasses.dataclass
class Sim2SimResult:
    seconds: float
    fell: bool
    actual_vx: float
    touchdown_velocity: dict[str, list[float]]
    v_max_mean: dict[str, float]
    impact_forces: dict[str, list[float]]
    peak_force: dict[str, float]

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"seconds": self.seconds, "fell": self.fell, "actual_vx": self.actual_vx}
        for side in FEET:
            td = np.asarray(self.touchdown_velocity[side])
            impacts = np.asarray(self.impact_forces[side])
            out[side] = {
                "touchdowns": int(td.size),
                "touchdown_velocity_mean": float(td.mean()) if td.size else float("nan"),
                "touchdown_velocity_std": float(td.std()) if td.size else float("nan"),
                "v_max_mean": self.v_max_mean[side],
                "impact_force_mean": float(impacts.mean()) if impacts.size else float("nan"),
                "peak_force": self.peak_force[side],
            }
        return out


def base_rotation(qpos: np.ndarray) -> np.ndarray:
    """``[3, 3]`` pelvis-to-world rotation from the free joint's (w, x, y, z) quaternion."""
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, qpos[3:7] / np.linalg.norm(qpos[3:7]))
    return rotation.reshape(3, 3)


class PolicyRunner:
    """Observation history, ONNX inference and PD targets from ``policy.json`` alone."""

    def __init__(self, folder: pathlib.Path, model: mujoco.MjModel):
        import onnxruntime

        self.meta = json.loads((folder / "policy.json").read_text())
        providers = ["CPUExecutionProvider"]
        self.session = onnxruntime.InferenceSession(str(folder / "policy.onnx"), providers=providers)
        meta = self.meta
        joints = meta["joint_names"]
        self.qpos_adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in joints])
        self.dof_adr = np.array([model.jnt_dofadr[model.joint(j).id] for j in joints])
        by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        self.actuator = np.array([by_joint[model.joint(j).id] for j in joints])
        self.held = [(by_joint[model.joint(h["joint"]).id], h["target"]) for h in meta["held_joints"]]
        self.stand = np.asarray(meta["standing_pose"])
        scales = meta["observation_scales"]
        self.scales = scales
        self.command_scale = np.asarray(scales["command"])
        self.history_length = meta["history_length"]
        self.num_obs = sum(t["size"] for t in meta["observation_terms"])
        self.action_scale, self.action_clip = meta["action_scale"], meta["action_clip"]
        self.last_action = np.zeros(len(joints))
        self.history: np.ndarray | None = None
        self.terms = [t["name"] for t in meta["observation_terms"]]
        self.control_dt = 1.0 / meta["control_rate_hz"]
        self.gait_period = meta.get("gait", {}).get("period_s")
        self.episode_step = 0
        """Control steps since the walk started (the gait clock's time); :meth:`act` advances it."""

    def observe(self, data: mujoco.MjData, command: np.ndarray) -> np.ndarray:
        gravity = base_rotation(data.qpos).T @ np.array([0.0, 0.0, -1.0])
        s = self.scales
        parts = {
            "base_ang_vel": data.qvel[3:6] * s["base_ang_vel"],
            "projected_gravity": gravity * s["projected_gravity"],
            "joint_pos": (data.qpos[self.qpos_adr] - self.stand) * s["joint_pos"],
            "joint_vel": data.qvel[self.dof_adr] * s["joint_vel"],
            "last_action": self.last_action * s["last_action"],
            "command": command * self.command_scale,
        }
        if "gait_clock" in self.terms:
            phase = (self.episode_step * self.control_dt / self.gait_period) % 1.0
            parts["gait_clock"] = np.array([np.sin(2 * np.pi * phase), np.cos(2 * np.pi * phase)])
        unknown = [name for name in self.terms if name not in parts]
        if unknown:
            raise ConfigError(f"policy.json observes {unknown}, which this runner cannot compute")
        obs = np.concatenate([parts[name] for name in self.terms]).astype(np.float32)
        if self.history is None:
            self.history = np.repeat(obs[None], self.history_length, axis=0)
        else:
            self.history = np.concatenate([self.history[1:], obs[None]])
        return obs

    def act(self, data: mujoco.MjData) -> None:
        (actions,) = self.session.run(["actions"], {"history": self.history[None]})
        action = np.clip(actions[0], -self.action_clip, self.action_clip)
        self.last_action = action
        self.episode_step += 1
        data.ctrl[self.actuator] = self.stand + action * self.action_scale
        for actuator, target in self.held:
            data.ctrl[actuator] = target


class VideoWriter:
    """Offscreen frames of the walk with the visual meshes, saved as an animated GIF (Pillow).

    The visual model has the same joints as the simulated one, so each frame copies ``qpos`` into it;
    the camera tracks the pelvis. Needs an OpenGL backend (``MUJOCO_GL=egl`` or ``osmesa``).
    """

    def __init__(
        self, env_config: EnvConfig, base_body: str, fps: float, width: int = 480, height: int = 360
    ):
        self.model, _ = build_model(env_config, visual=True)
        self.data = mujoco.MjData(self.model)
        try:
            self.renderer = mujoco.Renderer(self.model, height, width)
        except Exception as err:  # no OpenGL context on this machine
            raise ConfigError(
                f"offscreen rendering is unavailable ({err}); try MUJOCO_GL=egl or osmesa"
            ) from err
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = self.model.body(base_body).id
        self.camera.distance, self.camera.elevation, self.camera.azimuth = 2.5, -15.0, 120.0
        self.fps = fps
        self.frames: list[np.ndarray] = []

    def add(self, qpos: np.ndarray) -> None:
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        self.frames.append(self.renderer.render().copy())

    def save(self, path: pathlib.Path) -> None:
        from PIL import Image

        images = [Image.fromarray(frame) for frame in self.frames]
        tmp = path.with_name(f".{path.name}.tmp")
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / self.fps),
            loop=0,
        )
        tmp.replace(path)


def run_sim2sim(
    folder: pathlib.Path,
    vx: float,
    k: float,
    seconds: float,
    warmup_s: float = 2.0,
    video: pathlib.Path | None = None,
    video_fps: float = 25.0,
    video_size: tuple[int, int] = (480, 360),
) -> Sim2SimResult:
    """Walk the policy in ``folder`` at a constant command ``[vx, 0, 0, mid height, k]``.

    With ``video``, every ``round(control_rate / video_fps)``-th control step is rendered at
    ``video_size`` (width, height in pixels) and the walk is written there as an animated GIF that
    plays in real time (at ``control_rate`` divided by that stride, ``video_fps`` when it divides the
    control rate).
    """
    for name in ("policy.onnx", "policy.json"):
        if not (folder / name).is_file():
            raise ConfigError(f"{folder / name} not found: a policy folder holds policy.onnx and policy.json")
    meta = json.loads((folder / "policy.json").read_text())
    if video is not None and not 0.0 < video_fps <= meta["control_rate_hz"]:
        raise ConfigError(
            f"video fps {video_fps} must lie in (0, {meta['control_rate_hz']}] (the policy's rate)"
        )
    if video is not None and min(video_size) < 16:
        raise ConfigError(
            f"video size {video_size[0]} x {video_size[1]} is too small (at least 16 x 16 pixels)"
        )
    env_config = from_dict(EnvConfig, meta["env_config"], where="policy.json env_config")
    model, layout = build_model(env_config)
    substeps = int(round(meta["pd_rate_hz"] / meta["control_rate_hz"]))
    if abs(model.opt.timestep * substeps * meta["control_rate_hz"] - 1.0) > 1e-6:
        raise ConfigError("policy.json rates disagree with the model's timestep")
    data = mujoco.MjData(model)
    data.qpos[:] = layout.qpos_stand
    data.ctrl[:] = layout.ctrl_stand
    mujoco.mj_forward(model, data)
    runner = PolicyRunner(folder, model)
    low, high = meta["command_ranges"]["base_height"]
    command = np.array([vx, 0.0, 0.0, 0.5 * (low + high), k])

    floor = layout.floor_geom
    threshold = env_config.noise_penalty.contact_force_threshold
    min_air = touchdown_min_air_substeps(env_config)
    airborne = [0, 0]  # substeps since each foot's last contact (as the env's foot kernel counts)
    touchdowns: dict[str, list[float]] = {s: [] for s in FEET}
    impacts: dict[str, list[float]] = {s: [] for s in FEET}
    v_max_sum = dict.fromkeys(FEET, 0.0)
    peak = dict.fromkeys(FEET, 0.0)
    velocities: list[float] = []
    steps = int(round(seconds * meta["control_rate_hz"]))
    warmup = int(round(warmup_s * meta["control_rate_hz"]))
    fell = False
    frame_every = max(1, int(round(meta["control_rate_hz"] / video_fps)))
    writer = (
        VideoWriter(
            env_config, env_config.robot.base_body, meta["control_rate_hz"] / frame_every, *video_size
        )
        if video is not None
        else None
    )
    velocity = np.zeros(6)
    force6 = np.zeros(6)
    for step in range(steps):
        runner.observe(data, command)
        runner.act(data)
        step_v_max, step_force = [0.0, 0.0], [0.0, 0.0]
        for _ in range(substeps):
            mujoco.mj_step(model, data)
            forces = [0.0, 0.0]
            for c in range(data.ncon):
                contact = data.contact[c]
                geoms = (contact.geom1, contact.geom2)
                if floor not in geoms:
                    continue
                other = geoms[1] if geoms[0] == floor else geoms[0]
                foot = layout.geom_foot[other]
                if foot >= 0:
                    mujoco.mj_contactForce(model, data, c, force6)
                    forces[foot] += max(force6[0], 0.0)
            for foot, side in enumerate(FEET):
                body = layout.foot_body[foot]
                mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, velocity, 0)
                rotation = data.xmat[body].reshape(3, 3)
                corners = data.xpos[body] + layout.corner_local[foot] @ rotation.T
                corner_vel = velocity[3:] + np.cross(velocity[:3], corners - data.xpos[body])
                speed = max(0.0, float(-corner_vel[:, 2].min()))
                step_v_max[foot] = max(step_v_max[foot], speed)
                step_force[foot] = max(step_force[foot], forces[foot])
                if forces[foot] > threshold:
                    if airborne[foot] >= min_air and step >= warmup:
                        touchdowns[side].append(speed)
                    airborne[foot] = 0
                else:
                    airborne[foot] += 1
        if step >= warmup:
            for foot, side in enumerate(FEET):
                v_max_sum[side] += step_v_max[foot]
                peak[side] = max(peak[side], step_force[foot])
                if step_force[foot] > IMPACT_FORCE_N:
                    impacts[side].append(step_force[foot])
            velocities.append(float((base_rotation(data.qpos).T @ data.qvel[:3])[0]))
        if writer is not None and step % frame_every == 0:
            writer.add(data.qpos)
        if data.qpos[2] < env_config.termination.min_base_height or not np.all(np.isfinite(data.qpos)):
            fell = True
            break
    if writer is not None and writer.frames:
        writer.save(video)
    measured = max(1, len(velocities))
    return Sim2SimResult(
        seconds=(step + 1) / meta["control_rate_hz"],
        fell=fell,
        actual_vx=float(np.mean(velocities)) if velocities else float("nan"),
        touchdown_velocity=touchdowns,
        v_max_mean={side: v_max_sum[side] / measured for side in FEET},
        impact_forces=impacts,
        peak_force=peak,
    )
