"""A G1 policy trained elsewhere: Unitree's ``unitree_rl_lab`` (Isaac Lab), read from the folder its deploy
code runs, ``exported/policy.onnx`` beside ``params/deploy.yaml``.

Every rule below is Unitree's, taken from its deploy code and task config at commit ``e72a072`` of
github.com/unitreerobotics/unitree_rl_lab (paths relative to the repository), not guessed:

* **Joints.** ``joint_ids_map[i]`` is the SDK motor of policy joint ``i``: the state of motor
  ``joint_ids_map[i]`` is read into joint ``i`` (``deploy/include/unitree_articulation.h``) and action ``i``
  is sent to it (``deploy/robots/g1/src/State_RLBase.cpp``). A motor's name is Unitree's
  ``joint_sdk_names`` (``source/.../assets/robots/unitree.py``, the same table as
  ``configs.env.G1_MOTORS``), and each joint is found in the model by that name.
* **Orders.** ``stiffness`` and ``damping`` are in SDK order (``deploy/include/FSM/State_RLBase.h``:
  ``motor_cmd()[i].kp() = joint_stiffness[i]``); ``default_joint_pos`` and the action's ``scale``,
  ``offset`` and ``clip`` are in policy order (``deploy/include/isaaclab/envs/mdp/observations.h``,
  ``.../mdp/actions/joint_actions.h``).
* **Rate.** ``step_dt`` is the policy's period (the policy thread of ``State_RLBase.h``); Isaac Lab
  trained it as 4 physics steps of 5 ms (``velocity_env_cfg.py``).
* **Observation.** One vector, the terms in the file's order (``observation_manager.h`` walks the YAML
  map). Each term keeps its last ``history_length`` raw frames, oldest first, and on reset fills them
  with copies of the first frame (``manager_term_cfg.h``: ``reset``, ``add``, ``get``); it is read
  clipped to ``clip`` (when given), then multiplied by ``scale`` element by element, and the terms'
  histories are concatenated. The terms: ``base_ang_vel`` (the pelvis gyro, body frame, rad/s),
  ``projected_gravity`` (``R^T (0, 0, -1)``), ``velocity_commands`` ((vx, vy, yaw rate), each clamped to
  ``commands.base_velocity.ranges``), ``joint_pos_rel`` (``q - default_joint_pos``), ``joint_vel_rel``
  (``qdot``) and ``last_action`` (the network's raw output of the step before, 0 after a reset:
  ``action_manager.h``).
* **Action.** ``JointPositionAction`` only, the one action term the deploy code registers
  (``joint_actions.h``): ``q_target[i] = a[i] * scale[i] + offset[i]``, clamped to ``clip[i]`` when
  given, held until the next policy step.
* **Network.** One input ``obs`` ``[1, N]`` and one output ``actions`` ``[1, n]`` (``algorithms.h``).

Anything else the file holds (an observation term, action term, field or parameter this reader does
not know, ``gait_phase`` included, whose phase rule differs between the deploy code and training) is
refused by name: :func:`read_deploy_config` never guesses.

**Where it runs, and why.** In C MuJoCo, through the sim-to-sim runner
(``qw_warp.evaluation.sim2sim.UnitreeRunner``), not in the MuJoCo Warp env. The env's observation,
action and PD kernels are qw-warp's policy: 12 leg joints, Eq. 3's observation and history, a held
upper body. A policy that drives all 29 joints from an observation of its own would need a second env.
The C MuJoCo runner is numpy, so it takes this policy's observation as it is, and it already measures
with the same Warp function that defines the impact events in training (``foot_statistics_substep``
fed with ``mj_jac`` corner velocities and ``mj_contactForce`` sole forces; ``tests/test_sim2sim.py``
checks the measurements against the Warp kernels to 1e-5, and the shipped policies walk within 2 % of
the Warp evaluation). Its figures therefore have the definitions of ours: the same G1 model
(``qw_warp.sim.model``), the same foot kernels, event rules, fall rule and protocol. What that costs is
speed: one walk after another on the CPU, whatever device the Warp evaluation uses.

**Its PD.** Unitree's kp and kd on the model's position actuators: ``tau = kp (q_target - q) - kd qdot``,
clamped to the model's effort limits, at the model's 5 ms step. MuJoCo's ``implicitfast`` integrator
takes the ``-kd qdot`` term implicitly, as Isaac Lab's implicit drives do. As explicit torques it would
diverge: with the arms' kd of 10, ``dt kd / M`` (``M`` the joint's inertia in the standing pose,
armature included) is 2.9 at the shoulder yaw and 5.5-12.6 at the wrists, beyond the 2 where explicit
damping at a 5 ms step turns unstable, and the robot blows up while standing
(``tests/test_unitree.py``). The effort limits and armature are the model's (the motors' peak
torques; Isaac Lab trained with ankles capped at 20 N m and every armature at 0.01 kg m^2): the policy
drives the robot the evaluation models, as it would drive the real one.

**Noise and start.** Observation noise is the evaluation's (``configs.env.ObservationConfig``), which is
also the noise Unitree's task trains with (U(-0.2, 0.2) rad/s on the gyro, 0.05 on gravity, 0.01 rad on
joint positions, 1.5 rad/s on joint velocities), added to the raw frame before it enters the history
as Isaac Lab adds it. Each walk starts from ``default_joint_pos`` at rest, the soles on the floor, with
the evaluation's leg joint noise.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re
from typing import Any

import numpy as np

from configs.env import G1_MOTORS
from qw_warp.errors import ConfigError
from qw_warp.policy.onnx_policy import METADATA_FILE, runner_session

DEPLOY_FILE = pathlib.Path("params") / "deploy.yaml"
"""Where ``unitree_rl_lab`` writes a policy's deploy config in its folder (``export_deploy_cfg.py``)."""
ONNX_FILE = pathlib.Path("exported") / "policy.onnx"
"""Where ``unitree_rl_lab`` exports the network (and where ``State_RLBase.cpp`` loads it)."""
SOURCE = "unitree_rl_lab"
"""What the report calls a policy read by this module."""

_SLICE_TAG = "tag:yaml.org,2002:python/object/apply:builtins.slice"
TOP_LEVEL_FIELDS = (
    "joint_ids_map",
    "step_dt",
    "stiffness",
    "damping",
    "default_joint_pos",
    "commands",
    "actions",
    "observations",
)
"""``deploy.yaml``'s fields, every one of which this reader needs."""
ACTION_FIELDS = ("clip", "joint_names", "scale", "offset", "joint_ids")
"""The fields of an action term that ``export_deploy_cfg.py`` writes."""
TERM_FIELDS = ("params", "clip", "scale", "history_length")
"""The fields of an observation term that ``export_deploy_cfg.py`` writes."""
RANGE_FIELDS = ("lin_vel_x", "lin_vel_y", "ang_vel_z")
"""``commands.base_velocity.ranges`` read by the deploy code's ``velocity_commands``, in command order;
``heading`` is written too and not read."""
COMMAND_TERM_PARAMS = {"command_name": "base_velocity"}


def observation_term_sizes(joints: int) -> dict[str, int]:
    """The observation terms this reader computes and the size of each for a policy of ``joints``
    joints (the action covers every joint, as in the deploy code)."""
    return {
        "base_ang_vel": 3,
        "projected_gravity": 3,
        "velocity_commands": 3,
        "joint_pos_rel": joints,
        "joint_vel_rel": joints,
        "last_action": joints,
    }


@dataclasses.dataclass(frozen=True, eq=False)
class ObservationTerm:
    """One term of the observation: ``size`` values per frame, ``history_length`` frames oldest first,
    each clipped to ``clip`` (when not ``None``) and then multiplied by ``scale`` ``[size]``."""

    name: str
    size: int
    scale: np.ndarray
    clip: tuple[float, float] | None
    history_length: int


@dataclasses.dataclass(frozen=True, eq=False)
class DeployConfig:
    """``deploy.yaml`` read and checked, every per-joint list in policy order.

    Attributes:
        joint_names: the model joint of each policy joint (``G1_MOTORS[joint_ids_map[i]]``).
        motors: ``joint_ids_map``, the SDK motor of each policy joint.
        stiffness, damping: ``[n]`` kp (N m/rad) and kd (N m s/rad) of each policy joint.
        default_joint_pos: ``[n]`` rad; the start pose and ``joint_pos_rel``'s zero.
        action_scale, action_offset: ``[n]``: ``q_target = a * action_scale + action_offset``.
        action_clip: ``[n, 2]`` bounds of ``q_target``, or ``None``.
        step_dt: the policy period (s).
        terms: the observation terms in network order.
        command_ranges: ``[3, 2]`` bounds of (vx, vy, yaw rate), the velocity command is clamped to.
    """

    joint_names: tuple[str, ...]
    motors: tuple[int, ...]
    stiffness: np.ndarray
    damping: np.ndarray
    default_joint_pos: np.ndarray
    action_scale: np.ndarray
    action_offset: np.ndarray
    action_clip: np.ndarray | None
    step_dt: float
    terms: tuple[ObservationTerm, ...]
    command_ranges: np.ndarray

    @property
    def observation_size(self) -> int:
        """The network's input size: every term's size times its history."""
        return sum(term.size * term.history_length for term in self.terms)


def is_unitree_folder(path: pathlib.Path) -> bool:
    """Whether ``path`` is a ``unitree_rl_lab`` policy folder (``params/deploy.yaml``, no ``policy.json``)
    rather than one of qw-warp's."""
    return (path / DEPLOY_FILE).is_file() and not (path / METADATA_FILE).is_file()


def _yaml_loader() -> type:
    """PyYAML's safe loader with one more tag: the ``!!python/object/apply:builtins.slice`` that
    ``yaml.dump`` writes for an action's ``joint_ids`` (``slice(None)``: every joint). Nothing else that
    would run Python is accepted."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    def construct_slice(loader: yaml.SafeLoader, node: yaml.Node) -> slice:
        args = loader.construct_sequence(node) if isinstance(node, yaml.SequenceNode) else None
        if args is None or len(args) > 3 or not all(a is None or type(a) is int for a in args):
            raise ConfigError(f"builtins.slice takes up to 3 integers or nulls, got {args!r}")
        return slice(*args)

    Loader.add_constructor(_SLICE_TAG, construct_slice)
    return Loader


def load_deploy_yaml(path: pathlib.Path, where: str) -> dict[str, Any]:
    """``deploy.yaml`` as a mapping (in the file's order), or ``ConfigError`` naming ``where``."""
    import yaml

    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{where}: cannot read it as text ({err})") from None
    try:
        data = yaml.load(text, Loader=_yaml_loader())  # a SafeLoader with one more tag
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    except yaml.constructor.ConstructorError as err:
        if "constructor for the tag" not in str(err.problem):
            raise ConfigError(f"{where} is not YAML this reader can read ({err.problem})") from None
        raise ConfigError(
            f"{where} uses the YAML tag {err.problem.split('tag ')[-1]}: this reader accepts only "
            "!!python/object/apply:builtins.slice (an action's joint_ids), never one that runs other Python"
        ) from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or type(err).__name__
        raise ConfigError(f"{where} is not YAML ({problem}{at})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must hold a YAML mapping of fields, got {type(data).__name__}")
    return data


def _known(mapping: object, known: tuple[str, ...], where: str, what: str = "field") -> dict[str, Any]:
    """``mapping`` after checking it is a mapping whose keys are all ``known``."""
    if not isinstance(mapping, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(mapping).__name__}")
    unknown = [str(k) for k in mapping if k not in known]
    if unknown:
        raise ConfigError(
            f"{where}: unknown {what}(s) {', '.join(unknown)} (this reader knows {', '.join(known)})"
        )
    return mapping


def _numbers(value: object, size: int | None, where: str) -> np.ndarray:
    """``value`` as a float array of ``size`` finite numbers (any size with ``None``)."""
    if not isinstance(value, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in value
    ):
        raise ConfigError(f"{where} must be a list of finite numbers, got {value!r}"[:300])
    if size is not None and len(value) != size:
        raise ConfigError(f"{where} must hold {size} numbers, got {len(value)}")
    return np.asarray(value, float)


def _pair(value: object, where: str) -> tuple[float, float]:
    low, high = _numbers(value, 2, where)
    if low > high:
        raise ConfigError(f"{where} must be [low, high] with low <= high, got {value!r}")
    return float(low), float(high)


def _joints(data: dict[str, Any], where: str) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """``joint_ids_map`` and the model joint of each policy joint."""
    ids = data["joint_ids_map"]
    if not isinstance(ids, list) or not all(type(i) is int for i in ids):
        raise ConfigError(f"{where} joint_ids_map must be a list of SDK motor indices, got {ids!r}"[:300])
    outside = [i for i in ids if not 0 <= i < len(G1_MOTORS)]
    if outside:
        raise ConfigError(
            f"{where} joint_ids_map names motor(s) {outside}, which the G1 lacks (its motors are 0-"
            f"{len(G1_MOTORS) - 1})"
        )
    if sorted(ids) != list(range(len(G1_MOTORS))):
        missing = sorted(set(range(len(G1_MOTORS))) - set(ids))
        raise ConfigError(
            f"{where} joint_ids_map must name each of the G1's {len(G1_MOTORS)} motors once (the model "
            f"here is the 29-DoF G1); it has {len(ids)} entries and lacks motor(s) {missing}"
        )
    return tuple(ids), tuple(G1_MOTORS[i] for i in ids)


def _action(data: dict[str, Any], joints: tuple[str, ...], where: str) -> dict[str, Any]:
    """The one action term, checked: ``JointPositionAction`` over every joint."""
    actions = data["actions"]
    if not isinstance(actions, dict) or not actions:
        raise ConfigError(f"{where} actions must be a mapping of action terms, got {actions!r}"[:300])
    unknown = [str(name) for name in actions if name != "JointPositionAction"]
    if unknown:
        raise ConfigError(
            f"{where}: unknown action term(s) {', '.join(unknown)} (this reader knows JointPositionAction, "
            "the one Unitree's deploy code registers)"
        )
    term_where = f"{where} actions.JointPositionAction"
    term = _known(actions["JointPositionAction"], ACTION_FIELDS, term_where)
    missing = [name for name in ACTION_FIELDS if name not in term]
    if missing:
        raise ConfigError(f"{term_where} lacks {', '.join(missing)}")
    patterns = term["joint_names"]
    if not isinstance(patterns, list) or not patterns or not all(isinstance(p, str) for p in patterns):
        raise ConfigError(f"{term_where}.joint_names must be a list of joint name patterns, got {patterns!r}")
    matched: set[str] = set()
    for pattern in patterns:
        try:
            hits = {joint for joint in joints if re.fullmatch(pattern, joint)}
        except re.error as err:
            raise ConfigError(
                f"{term_where}.joint_names: {pattern!r} is not a regular expression ({err})"
            ) from None
        if not hits:
            raise ConfigError(
                f"{term_where}.joint_names: {pattern!r} names no joint of the G1 model (its joints: "
                f"{', '.join(G1_MOTORS)})"
            )
        matched |= hits
    ids = term["joint_ids"]
    if len(matched) != len(joints) or ids not in (slice(None), list(range(len(joints)))):
        raise ConfigError(
            f"{term_where}: joint_names match {len(matched)} of the {len(joints)} joints and joint_ids is "
            f"{ids!r}; this reader, as Unitree's deploy code, drives every joint of joint_ids_map"
        )
    return term


def _terms(data: dict[str, Any], joints: int, where: str) -> tuple[ObservationTerm, ...]:
    observations = data["observations"]
    if not isinstance(observations, dict) or not observations:
        raise ConfigError(f"{where} observations must be a mapping of observation terms")
    sizes = observation_term_sizes(joints)
    unknown = [str(name) for name in observations if name not in sizes]
    if unknown:
        raise ConfigError(
            f"{where}: unknown observation term(s) {', '.join(unknown)} (this reader computes "
            f"{', '.join(sizes)})"
        )
    terms = []
    for name, entry in observations.items():
        term_where = f"{where} observations.{name}"
        entry = _known(entry, TERM_FIELDS, term_where)
        if "scale" not in entry:
            raise ConfigError(f"{term_where} lacks scale (the deploy code requires it)")
        params = entry.get("params") or {}
        expected = COMMAND_TERM_PARAMS if name == "velocity_commands" else {}
        if not isinstance(params, dict) or any(params.get(k) != v for k, v in expected.items()):
            raise ConfigError(f"{term_where}.params must be {expected}, got {params!r}")
        extra = [str(k) for k in params if k not in expected]
        if extra:
            raise ConfigError(f"{term_where}.params: unknown parameter(s) {', '.join(extra)}")
        history = entry.get("history_length", 1)
        if type(history) is not int or not 1 <= history <= 1000:
            raise ConfigError(f"{term_where}.history_length must be an integer in [1, 1000], got {history!r}")
        clip = entry.get("clip")
        terms.append(
            ObservationTerm(
                name=str(name),
                size=sizes[name],
                scale=_numbers(entry["scale"], sizes[name], f"{term_where}.scale"),
                clip=None if clip is None else _pair(clip, f"{term_where}.clip"),
                history_length=history,
            )
        )
    return tuple(terms)


def read_deploy_config(folder: pathlib.Path, flag: str = "POLICY") -> DeployConfig:
    """``folder``'s ``params/deploy.yaml``, read and checked against the rules of the module's docstring.

    Raises:
        ConfigError: naming ``flag``, the file and the field that is wrong or unknown.
    """
    path = folder / DEPLOY_FILE
    where = f"{flag} {path}"
    data = load_deploy_yaml(path, where)
    _known(data, TOP_LEVEL_FIELDS, where)
    missing = [name for name in TOP_LEVEL_FIELDS if name not in data]
    if missing:
        raise ConfigError(f"{where} lacks {', '.join(missing)}")
    motors, joints = _joints(data, where)
    n = len(joints)
    sdk = {name: _numbers(data[name], len(G1_MOTORS), f"{where} {name}") for name in ("stiffness", "damping")}
    for name, values in sdk.items():
        if np.any(values < 0):
            raise ConfigError(f"{where} {name} must not be negative, got {values.min():g}")
    step_dt = data["step_dt"]
    if isinstance(step_dt, bool) or not isinstance(step_dt, int | float) or not 0 < step_dt <= 1:
        raise ConfigError(f"{where} step_dt must be a number of seconds in (0, 1], got {step_dt!r}")
    commands = _known(data["commands"], ("base_velocity",), f"{where} commands", "command term")
    velocity = _known(commands.get("base_velocity"), ("ranges",), f"{where} commands.base_velocity")
    ranges = _known(
        velocity.get("ranges"), (*RANGE_FIELDS, "heading"), f"{where} commands.base_velocity.ranges"
    )
    absent = [name for name in RANGE_FIELDS if name not in ranges]
    if absent:
        raise ConfigError(f"{where} commands.base_velocity.ranges lacks {', '.join(absent)}")
    term = _action(data, joints, where)
    action = f"{where} actions.JointPositionAction"
    clip = term["clip"]
    if clip is not None:
        if not isinstance(clip, list) or len(clip) != n:
            raise ConfigError(f"{action}.clip must be null or {n} [low, high] pairs, one per joint")
        clip = np.array([_pair(bounds, f"{action}.clip[{i}]") for i, bounds in enumerate(clip)])
    order = np.asarray(motors)
    return DeployConfig(
        joint_names=joints,
        motors=motors,
        stiffness=sdk["stiffness"][order],
        damping=sdk["damping"][order],
        default_joint_pos=_numbers(data["default_joint_pos"], n, f"{where} default_joint_pos"),
        action_scale=_numbers(term["scale"], n, f"{action}.scale"),
        action_offset=_numbers(term["offset"], n, f"{action}.offset"),
        action_clip=clip,
        step_dt=float(step_dt),
        terms=_terms(data, n, where),
        command_ranges=np.array(
            [_pair(ranges[name], f"{where} commands.base_velocity.ranges.{name}") for name in RANGE_FIELDS]
        ),
    )


def check_unitree_folder(path: pathlib.Path, flag: str) -> DeployConfig:
    """The ``deploy.yaml`` of the ``unitree_rl_lab`` policy folder ``path``, after checking the folder: the
    config as :func:`read_deploy_config` checks it, and ``exported/policy.onnx`` a valid ONNX model with
    one input ``obs`` of the observation's size and one output ``actions`` of one value per joint.

    This is the foreign reader's counterpart of ``qw_warp.policy.folder.check_policy_folder``: a script
    that takes a policy folder calls this one for a folder that :func:`is_unitree_folder`.

    Raises:
        ConfigError: naming ``flag`` and what is wrong.
    """
    import onnx  # loads in about a second; only a policy check needs it

    onnx_path = path / ONNX_FILE
    if not onnx_path.is_file():
        raise ConfigError(f"{flag} {path} has {DEPLOY_FILE} but no {ONNX_FILE} (unitree_rl_lab's layout)")
    deploy = read_deploy_config(path, flag)
    try:
        model = onnx.load(str(onnx_path))
        onnx.checker.check_model(model)
    except Exception as err:  # protobuf's DecodeError, onnx's ValidationError, OSError
        raise ConfigError(f"{flag} {onnx_path} is not a valid ONNX model ({type(err).__name__})") from None
    shapes = {
        kind: {v.name: [d.dim_value or d.dim_param for d in v.type.tensor_type.shape.dim] for v in values}
        for kind, values in (("input", model.graph.input), ("output", model.graph.output))
    }
    initialisers = {t.name for t in model.graph.initializer}
    inputs = {name: shape for name, shape in shapes["input"].items() if name not in initialisers}
    expected = {"input": ("obs", deploy.observation_size), "output": ("actions", len(deploy.joint_names))}
    for kind, found in (("input", inputs), ("output", shapes["output"])):
        name, size = expected[kind]
        if list(found) != [name] or len(found[name]) != 2 or found[name][1] != size:
            what = "the observation deploy.yaml describes" if kind == "input" else "one per joint"
            raise ConfigError(
                f"{flag} {onnx_path}: expected one {kind} {name} [batch, {size}] ({what}), got {found}"
            )
    return deploy


class UnitreeStepper:
    """Observation history, ONNX inference and joint targets of a ``unitree_rl_lab`` policy for a batch of
    walks, by the rules of the module's docstring (numpy and onnxruntime only).

    Args:
        folder: the policy folder (``params/deploy.yaml``, ``exported/policy.onnx``).
        walks: how many walks step in lockstep.
        observation_noise: ``[4]`` uniform noise levels (gyro, gravity, joint positions, joint velocities,
            in raw units) added to the raw frame; ``None``: none.
        seed: seed of the observation noise.
    """

    NOISY_TERMS = ("base_ang_vel", "projected_gravity", "joint_pos_rel", "joint_vel_rel")
    """The terms ``observation_noise`` applies to, in its order."""

    def __init__(
        self,
        folder: pathlib.Path,
        walks: int = 1,
        observation_noise: np.ndarray | None = None,
        seed: int = 0,
    ):
        self.deploy = read_deploy_config(folder)
        self.session = runner_session(folder / ONNX_FILE)
        # The exported graph has a fixed batch of one (as the deploy code feeds it): one call per walk.
        batch = self.session.get_inputs()[0].shape[0]
        self.batch_of_one = batch == 1
        self.walks = walks
        levels = np.zeros(4) if observation_noise is None else np.asarray(observation_noise, float)
        self.noise = dict(zip(self.NOISY_TERMS, levels, strict=True))
        self.rng = np.random.default_rng(seed)
        self.last_action = np.zeros((walks, len(self.deploy.joint_names)))
        self.history: dict[str, np.ndarray] | None = None

    def restart(self) -> None:
        """Start the walks afresh: no history, last action 0 (the deploy code's ``reset``)."""
        self.last_action = np.zeros_like(self.last_action)
        self.history = None

    def frame(
        self,
        ang_vel: np.ndarray,
        gravity: np.ndarray,
        joint_pos: np.ndarray,
        joint_vel: np.ndarray,
        command: np.ndarray,
        walk: int = 0,
    ) -> dict[str, np.ndarray]:
        """Each term's raw value for one walk (noise added, before clip and scale) from the pelvis's angular
        velocity ``[3]`` and gravity direction ``[3]`` in the pelvis frame, the joints' positions and
        velocities ``[n]`` in policy order, and the command ``[>= 3]`` (vx, vy, yaw rate; the rest is not
        read)."""
        d = self.deploy
        values = {
            "base_ang_vel": np.asarray(ang_vel, float),
            "projected_gravity": np.asarray(gravity, float),
            "velocity_commands": np.clip(command[:3], d.command_ranges[:, 0], d.command_ranges[:, 1]),
            "joint_pos_rel": np.asarray(joint_pos, float) - d.default_joint_pos,
            "joint_vel_rel": np.asarray(joint_vel, float),
            "last_action": self.last_action[walk].copy(),
        }
        for name, level in self.noise.items():
            if level:
                values[name] = values[name] + self.rng.uniform(-level, level, values[name].shape)
        return {term.name: values[term.name] for term in d.terms}

    def push(self, frames: list[dict[str, np.ndarray]]) -> None:
        """Shift every walk's frame (``frame``'s) into each term's history, which the first fills."""
        stacked = {name: np.stack([f[name] for f in frames]) for name in frames[0]}
        if self.history is None:
            self.history = {
                t.name: np.repeat(stacked[t.name][:, None], t.history_length, axis=1)
                for t in self.deploy.terms
            }
        else:
            self.history = {
                name: np.concatenate([h[:, 1:], stacked[name][:, None]], axis=1)
                for name, h in self.history.items()
            }

    def observation(self) -> np.ndarray:
        """``[walks, N]``: each term's history, oldest frame first, clipped and scaled, terms in order."""
        assert self.history is not None, "push a frame first"
        parts = []
        for term in self.deploy.terms:
            frames = self.history[term.name]
            if term.clip is not None:
                frames = np.clip(frames, *term.clip)
            parts.append((frames * term.scale).reshape(self.walks, -1))
        return np.concatenate(parts, axis=1).astype(np.float32)

    def infer(self) -> np.ndarray:
        """``[walks, n]`` joint targets in policy order from the network on the current observation; its raw
        actions become the next frame's last action. A non-finite action gives non-finite targets."""
        obs = self.observation()
        if self.batch_of_one:
            actions = np.concatenate([self.session.run(["actions"], {"obs": row[None]})[0] for row in obs])
        else:
            (actions,) = self.session.run(["actions"], {"obs": obs})
        self.last_action = actions.astype(float)
        d = self.deploy
        targets = self.last_action * d.action_scale + d.action_offset
        if d.action_clip is not None:
            targets = np.clip(targets, d.action_clip[:, 0], d.action_clip[:, 1])
        return targets
