"""The shipped policy as every runner runs it: observation, history, ONNX inference and joint targets.

One builder of the observation from ``policy.json`` serves the C MuJoCo sim-to-sim runner
(``qw_warp.evaluation.sim2sim.PolicyRunner``), the robot runner (``qw_warp.robot.g1_runner``) and the viewer.
It needs
numpy and onnxruntime only (neither JAX nor Warp, nor MuJoCo): on the robot's computer it reads
nothing but ``policy.json`` and ``policy.onnx``.

Per control step (50 Hz): build ``o_t`` (Eq. 3) from what the robot measures (the pelvis's angular
velocity and the gravity direction in the pelvis frame, the 12 leg joints' positions and velocities)
and the command, shift the history, run the ONNX policy, and turn its actions into joint targets
(Eq. 5: ``q_des = standing_pose + clip(action) * action_scale``).
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

import numpy as np

from qw_warp.errors import ConfigError

ONNX_FILE = "policy.onnx"
METADATA_FILE = "policy.json"
POLICY_FILES = (ONNX_FILE, METADATA_FILE)
OBSERVATION_TERMS = (
    "base_ang_vel",
    "projected_gravity",
    "joint_pos",
    "joint_vel",
    "last_action",
    "gait_clock",
    "command",
)
"""The observation terms a runner can compute (``policy.json``'s ``observation_terms`` name them)."""
COMMANDS = ("vx", "vy", "yaw_rate", "base_height", "K")
"""The command's entries, in ``policy.json``'s ``command_layout`` order (keys of its
``command_ranges``)."""


def read_policy_metadata(folder: pathlib.Path) -> dict[str, Any]:
    """``policy.json`` of the policy folder ``folder`` (which must hold ``policy.onnx`` too)."""
    for name in POLICY_FILES:
        if not (folder / name).is_file():
            raise ConfigError(f"{folder / name} not found: a policy folder holds policy.onnx and policy.json")
    try:
        return json.loads((folder / "policy.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{folder / 'policy.json'}: {err}") from None


def projected_gravity(quaternion: np.ndarray) -> np.ndarray:
    """``[3]`` unit gravity direction in the body frame, ``R^T (0, 0, -1)``, for the body-to-world
    rotation given as the (w, x, y, z) quaternion ``quaternion`` (normalised here)."""
    w, x, y, z = np.asarray(quaternion, float) / np.linalg.norm(quaternion)
    # The third row of R (world z in body coordinates), negated.
    return -np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)])


def runner_session(path: pathlib.Path) -> Any:
    """An onnxruntime session of the policy graph at ``path`` as a runner steps it: on the CPU, one
    thread that does not spin (the network is small, and a runner shares its cores with the robot's
    other processes, or on a 2-core machine with the simulator)."""
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


class OnnxPolicy:
    """Observation history, ONNX inference and joint targets for a batch of walks, from ``policy.json``.

    Args:
        folder: the policy folder (``policy.onnx`` + ``policy.json``).
        walks: how many walks step in lockstep (one ONNX call per control step for all).
        observation_noise: ``[4]`` uniform noise levels (base angular velocity, gravity, joint positions,
            joint velocities, in unscaled units) added before scaling, as training does; zeros: none.
        seed: seed of the observation noise.
    """

    def __init__(
        self,
        folder: pathlib.Path,
        walks: int = 1,
        observation_noise: np.ndarray | None = None,
        seed: int = 0,
    ):
        self.meta = read_policy_metadata(folder)
        meta = self.meta
        self.session = runner_session(folder / ONNX_FILE)
        self.joint_names: list[str] = list(meta["joint_names"])
        self.stand = np.asarray(meta["standing_pose"], float)
        self.scales = meta["observation_scales"]
        self.command_scale = np.asarray(self.scales["command"], float)
        self.history_length = int(meta["history_length"])
        self.action_scale, self.action_clip = meta["action_scale"], meta["action_clip"]
        self.terms = [t["name"] for t in meta["observation_terms"]]
        self.control_dt = 1.0 / meta["control_rate_hz"]
        self.gait_period = meta.get("gait", {}).get("period_s")
        self.walks = walks
        self.noise = np.zeros(4) if observation_noise is None else np.asarray(observation_noise, float)
        self.rng = np.random.default_rng(seed)
        unknown = [name for name in self.terms if name not in OBSERVATION_TERMS]
        if unknown:
            raise ConfigError(f"policy.json observes {unknown}, which this runner cannot compute")
        self.last_action = np.zeros((walks, len(self.joint_names)))
        self.history: np.ndarray | None = None
        self.episode_step = 0
        """Control steps since the walks started (the gait clock's time); :meth:`infer` advances it."""

    def restart(self) -> None:
        """Start the walks afresh: no history, no last action, the gait clock at 0."""
        self.last_action = np.zeros_like(self.last_action)
        self.history = None
        self.episode_step = 0

    def _noise(self, level: float, size: int) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size) * level

    def observation(
        self,
        ang_vel: np.ndarray,
        gravity: np.ndarray,
        joint_pos: np.ndarray,
        joint_vel: np.ndarray,
        command: np.ndarray,
        walk: int = 0,
    ) -> np.ndarray:
        """``o_t`` of one walk (Eq. 3) from the pelvis's angular velocity ``[3]`` (rad/s) and gravity
        direction ``[3]``, both in the pelvis frame, the leg joints' positions and velocities ``[12]``
        (rad, rad/s, in ``joint_names`` order) and the command ``[5]`` (``command_layout``)."""
        s, n = self.scales, self.noise
        parts = {
            "base_ang_vel": (ang_vel + self._noise(n[0], 3)) * s["base_ang_vel"],
            "projected_gravity": (gravity + self._noise(n[1], 3)) * s["projected_gravity"],
            "joint_pos": (joint_pos - self.stand + self._noise(n[2], 12)) * s["joint_pos"],
            "joint_vel": (joint_vel + self._noise(n[3], 12)) * s["joint_vel"],
            "last_action": self.last_action[walk] * s["last_action"],
            "command": np.asarray(command) * self.command_scale,
        }
        if "gait_clock" in self.terms:
            phase = (self.episode_step * self.control_dt / self.gait_period) % 1.0
            parts["gait_clock"] = np.array([np.sin(2 * np.pi * phase), np.cos(2 * np.pi * phase)])
        return np.concatenate([parts[name] for name in self.terms]).astype(np.float32)

    def push(self, obs: np.ndarray) -> None:
        """Shift ``[walks, n_obs]`` observations into the history (which they fill at the start)."""
        if self.history is None:
            self.history = np.repeat(obs[:, None], self.history_length, axis=1)
        else:
            self.history = np.concatenate([self.history[:, 1:], obs[:, None]], axis=1)

    def infer(self) -> np.ndarray:
        """``[walks, 12]`` joint targets (Eq. 5) from the policy's clipped actions on the history; the
        actions become the next observation's last action and the gait clock advances one step. A
        non-finite action gives non-finite targets: a runner's safety check looks for them."""
        (actions,) = self.session.run(["actions"], {"history": self.history})
        actions = np.clip(actions, -self.action_clip, self.action_clip)
        self.last_action = actions
        self.episode_step += 1
        return self.stand + actions * self.action_scale
