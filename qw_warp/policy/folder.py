"""The one check of a policy folder (``policy.onnx`` + ``policy.json``), made by every script that takes
one before it does anything else, and by the exporter of what it writes.

It checks, in this order, and stops at the first fault with a ``ConfigError`` of one line that names
the flag, the file, the field and the reason:

1. ``policy.json`` against the JSON Schema shipped beside this module (``policy.schema.json``), with
   the ``jsonschema`` library, after every number in it is found finite. The schema is a file of its
   own so that a runner in another language can check a policy with the same rules;
2. what a schema cannot say (:func:`check_consistency`): joints that must match across fields, targets
   within joint ranges, the nominal command within its ranges, and ``env_config`` a complete
   ``EnvConfig`` that ``configs.validation`` accepts;
3. ``policy.onnx`` (:func:`check_policy_graph`): a valid ONNX graph whose input is the history of
   ``history_length`` observations of the size ``observation_terms`` adds up to and whose output is one
   action per joint, and which onnxruntime runs to that many finite actions;
4. optionally, ``against``: a check of the file against the model its ``env_config`` builds, which the
   caller passes (``qw_warp.sim.metadata.check_against_model``) where it simulates the robot.

Parts 1-3 need numpy, onnx, onnxruntime and jsonschema only, neither JAX, Warp nor MuJoCo: the robot's
runner (``scripts/deploy_g1.py``) makes them.

A script that also runs policies of Unitree's ``unitree_rl_lab`` (``exported/policy.onnx`` +
``params/deploy.yaml``) checks with :func:`check_policy_or_unitree_folder`, which hands such a folder to
their reader's own check (``qw_warp.policy.unitree.check_unitree_folder``); :func:`check_policy_folder`
refuses one, saying which scripts run it.
"""

from __future__ import annotations

import functools
import json
import math
import pathlib
from collections.abc import Callable, Iterable
from typing import Any

from configs.env import EnvConfig
from configs.serialize import from_dict
from configs.validation import validate
from qw_warp.errors import ConfigError
from qw_warp.files import read_json
from qw_warp.policy.onnx_policy import COMMANDS, METADATA_FILE, ONNX_FILE
from qw_warp.policy.unitree import DEPLOY_FILE, DeployConfig, check_unitree_folder, is_unitree_folder

UNITREE_SCRIPTS = "evaluate.py, play.py --compare and play_mujoco.py"
"""The scripts that run a ``unitree_rl_lab`` policy folder."""

SCHEMA_FILE = pathlib.Path(__file__).with_name("policy.schema.json")
"""The JSON Schema of ``policy.json`` (shipped with the package)."""

ModelCheck = Callable[[dict[str, Any], str], None]
"""A check of ``policy.json`` (the contents, where it is for the messages) against something beyond the
folder: the simulated model."""


@functools.cache
def policy_schema() -> dict[str, Any]:
    """The contents of :data:`SCHEMA_FILE`."""
    return json.loads(SCHEMA_FILE.read_text())


POLICY_FORMAT: str = policy_schema()["properties"]["format"]["const"]
"""The format of today's ``policy.json`` (its ``format`` field)."""


@functools.cache
def _validator(earlier: bool) -> Any:
    """The schema's validator: of today's ``policy.json``, or (``earlier``) of what
    ``scripts/upgrade_policy.py`` needs of one of an earlier format (the schema's ``$defs/upgradable``)."""
    import jsonschema
    import referencing

    schema = policy_schema()
    registry = referencing.Registry().with_resource(schema["$id"], referencing.Resource.from_contents(schema))
    root = {"$ref": f"{schema['$id']}#/$defs/upgradable"} if earlier else schema
    return jsonschema.Draft202012Validator(root, registry=registry)


def field_name(path: Iterable[str | int]) -> str:
    """A JSON path as the messages spell it: ``pd_gains[3].kp``."""
    name = ""
    for part in path:
        name += f"[{part}]" if isinstance(part, int) else (f".{part}" if name else str(part))
    return name


def _short(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, list | dict) else repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


def _schema_message(error: Any) -> str:
    """One schema error as ``<field> <what is wrong>`` (``jsonschema.ValidationError``)."""
    field = field_name(error.absolute_path)
    value, expected = error.instance, error.validator_value
    if error.validator == "required":
        missing = next(name for name in expected if name not in value)
        return f"it has no {field_name([*error.absolute_path, missing])}"
    where = field or "the file"
    if error.validator == "type":
        kinds = " or ".join(expected) if isinstance(expected, list) else expected
        return f"{where} must be of type {kinds}, got {_short(value)}"
    if error.validator in ("minItems", "maxItems"):
        schema = error.schema
        low, high = schema.get("minItems", 0), schema.get("maxItems")
        count = f"{low}" if low == high else (f"at least {low}" if high is None else f"{low} to {high}")
        return f"{where} must hold {count} entries, got {len(value)}"
    bounds = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}
    if error.validator in bounds:
        return f"{where} must be {bounds[error.validator]} {expected:g}, got {_short(value)}"
    if error.validator == "const":
        upgrade = " (scripts/upgrade_policy.py brings a folder of an earlier format up to date)"
        return f"{where} must be {_short(expected)}, got {_short(value)}" + (
            upgrade if field == "format" else ""
        )
    if error.validator == "enum":
        return f"{where} must be one of {', '.join(map(_short, expected))}, got {_short(value)}"
    if error.validator == "uniqueItems":
        return f"{where} must not repeat an entry"
    if error.validator == "contains":
        name = expected.get("properties", {}).get("name", {}).get("const")
        return f"{where} must hold an entry named {name!r}" if name else f"{where}: {error.message[:200]}"
    return f"{where}: {error.message[:200]}"


def _non_finite(value: Any, path: tuple[str | int, ...] = ()) -> tuple[str | int, ...] | None:
    """The path of the first number in ``value`` that is not finite (NaN, inf: what Python's JSON
    reader makes of ``NaN``, ``Infinity`` and numbers beyond a double), or ``None``."""
    if isinstance(value, float) and not math.isfinite(value):
        return path
    children = (
        value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    )
    for key, child in children:
        found = _non_finite(child, (*path, key))
        if found is not None:
            return found
    return None


def _in(value: float, interval: list[float]) -> bool:
    return interval[0] <= value <= interval[1]


def check_consistency(metadata: dict[str, Any], complete: bool = True) -> None:
    """What the schema cannot say of a ``policy.json`` that passed it: the joints and sizes that must
    agree across fields, the targets within their joint ranges, and ``env_config`` an ``EnvConfig``
    within ``configs.validation``'s rules whose leg joints are ``joint_names`` (with ``complete``, one
    that holds every field of today's).

    Raises:
        ConfigError: ``<field> <what is wrong>``.
    """
    joints = metadata["joint_names"]
    for i, (name, entry) in enumerate(zip(joints, metadata["pd_gains"], strict=True)):
        if entry["joint"] != name:
            raise ConfigError(
                f"pd_gains[{i}].joint is {entry['joint']!r}, not joint_names[{i}] {name!r} "
                "(pd_gains follow joint_names)"
            )
    seen = set(joints)
    for i, entry in enumerate(metadata["held_joints"]):
        if entry["joint"] in seen:
            raise ConfigError(
                f"held_joints[{i}].joint {entry['joint']!r} is already a joint of joint_names or held_joints"
            )
        seen.add(entry["joint"])
    for table in ("pd_gains", "held_joints"):
        for i, entry in enumerate(metadata[table]):
            low, high = entry["joint_range"]
            if not low < high:
                raise ConfigError(f"{table}[{i}].joint_range must have low < high, got [{low:g}, {high:g}]")
    stands = [
        (f"standing_pose[{i}]", v, f"pd_gains[{i}]", e)
        for i, (v, e) in enumerate(zip(metadata["standing_pose"], metadata["pd_gains"], strict=True))
    ]
    stands += [
        (f"held_joints[{i}].target", e["target"], f"held_joints[{i}]", e)
        for i, e in enumerate(metadata["held_joints"])
    ]
    for field, value, table, entry in stands:
        if not _in(value, entry["joint_range"]):
            low, high = entry["joint_range"]
            raise ConfigError(
                f"{field} {value:g} lies outside {table}.joint_range [{low:g}, {high:g}] of "
                f"{entry['joint']}: the stand-up would command it"
            )
    ranges = metadata["command_ranges"]
    for i, (name, value) in enumerate(zip(COMMANDS, metadata["nominal_command"], strict=True)):
        low, high = ranges[name]
        if low > high:
            raise ConfigError(f"command_ranges.{name} must have low <= high, got [{low:g}, {high:g}]")
        if not _in(value, ranges[name]):
            raise ConfigError(
                f"nominal_command[{i}] {value:g} lies outside command_ranges.{name} [{low:g}, {high:g}]"
            )
    names = [term["name"] for term in metadata["observation_terms"]]
    for i, name in enumerate(names):
        if name in names[:i]:
            raise ConfigError(f"observation_terms[{i}].name {name!r} repeats an earlier term")
    if metadata["gait"]["clock"] != ("gait_clock" in names):
        raise ConfigError(
            f"gait.clock is {metadata['gait']['clock']}, but observation_terms "
            f"{'lack' if metadata['gait']['clock'] else 'hold'} gait_clock"
        )
    ratio = metadata["pd_rate_hz"] / metadata["control_rate_hz"]
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"pd_rate_hz {metadata['pd_rate_hz']:g} must be a whole multiple of control_rate_hz "
            f"{metadata['control_rate_hz']:g}"
        )
    _check_actuators(metadata)
    config = from_dict(EnvConfig, metadata["env_config"], where="env_config", complete=complete)
    validate(config, "env_config.")
    if list(config.robot.leg_joints) != joints:
        raise ConfigError(
            "joint_names must be env_config.robot.leg_joints, the joints training drove, in their order "
            f"({', '.join(config.robot.leg_joints)})"
        )


def _check_actuators(metadata: dict[str, Any]) -> None:
    """``simulation.actuators`` drive the joints of ``joint_names`` and ``held_joints``, each with the
    gains and effort limit given there."""
    entries = {e["joint"]: e for e in [*metadata["pd_gains"], *metadata["held_joints"]]}
    driven = set()
    for i, actuator in enumerate(metadata["simulation"]["actuators"]):
        entry = entries.get(actuator["joint"])
        if entry is None or actuator["joint"] in driven:
            raise ConfigError(
                f"simulation.actuators[{i}].joint {actuator['joint']!r} is not one more joint of "
                "joint_names or held_joints"
            )
        driven.add(actuator["joint"])
        for key in ("kp", "kd", "effort_limit"):
            if actuator[key] != entry[key]:
                raise ConfigError(
                    f"simulation.actuators[{i}].{key} {actuator[key]:g} is not the {key} {entry[key]:g} "
                    f"that pd_gains or held_joints give {actuator['joint']}"
                )
    missing = [joint for joint in entries if joint not in driven]
    if missing:
        raise ConfigError(f"simulation.actuators drive none of {', '.join(missing)}")


def check_policy_metadata(metadata: Any, where: str, upgradable: bool = False) -> None:
    """Parts 1 and 2 of the check (the module's docstring) of the contents ``metadata`` of the
    ``policy.json`` that ``where`` names. ``upgradable``, for the input of
    ``scripts/upgrade_policy.py``, which derives every field but ``onnx`` and ``training`` from
    ``env_config``: a file of today's format may hold an ``env_config`` of an earlier version (fields
    missing), and of a file of an earlier format only what the upgrade reads is checked.

    Raises:
        ConfigError: ``<where>: <field> <what is wrong>``.
    """
    if not isinstance(metadata, dict):
        raise ConfigError(f"{where} holds a JSON {type(metadata).__name__}, not an object")
    path = _non_finite(metadata)
    if path is not None:
        value = _short(_at(metadata, path))
        raise ConfigError(f"{where}: {field_name(path)} must be a finite number, got {value}")
    earlier = upgradable and metadata.get("format") != POLICY_FORMAT
    errors = list(_validator(earlier).iter_errors(metadata))
    if errors:  # the one nearest the top of the file, the first of those in the file's order
        error = min(enumerate(errors), key=lambda e: (len(e[1].absolute_path), e[0]))[1]
        raise ConfigError(f"{where}: {_schema_message(error)}")
    try:
        if earlier:
            validate(from_dict(EnvConfig, metadata["env_config"], where="env_config"), "env_config.")
        else:
            check_consistency(metadata, complete=not upgradable)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


def _at(value: Any, path: tuple[str | int, ...]) -> Any:
    for key in path:
        value = value[key]
    return value


def _dims(value_info: Any) -> list[int | str]:
    return [
        d.dim_value if d.HasField("dim_value") else (d.dim_param or "?")
        for d in value_info.type.tensor_type.shape.dim
    ]


def check_policy_graph(onnx_bytes: bytes, metadata: dict[str, Any], where: str, json_where: str) -> None:
    """Part 3 of the check: the ONNX graph ``onnx_bytes`` (of the file ``where`` names) maps the history
    that ``metadata`` (``policy.json``, at ``json_where``, already checked) describes to one action
    per joint, as declared and as onnxruntime computes it on a history of zeros: finite, of that size.

    Raises:
        ConfigError: naming the file and the shapes.
    """
    import numpy as np
    import onnx
    import onnxruntime

    try:
        model = onnx.load_model_from_string(onnx_bytes)
        onnx.checker.check_model(model)
    except Exception as err:  # protobuf's DecodeError, onnx's ValidationError
        raise ConfigError(f"{where} is not a valid ONNX model ({type(err).__name__})") from None
    history = [metadata["history_length"], sum(term["size"] for term in metadata["observation_terms"])]
    actions = [len(metadata["joint_names"])]
    constants = {tensor.name for tensor in model.graph.initializer}
    inputs = {i.name: _dims(i) for i in model.graph.input if i.name not in constants}
    outputs = {o.name: _dims(o) for o in model.graph.output}
    if list(inputs) != ["history"] or len(inputs["history"]) != 3 or inputs["history"][1:] != history:
        raise ConfigError(
            f"{where}: expected one input history [batch, {history[0]}, {history[1]}] (policy.json's "
            f"history_length, and the sizes of its observation_terms added up), got {inputs}"
        )
    expected = {"actions": actions, "velocity_estimate": [3]}
    if "actions" not in outputs or any(
        len(outputs[name]) != 2 or outputs[name][1:] != shape
        for name, shape in expected.items()
        if name in outputs
    ):
        raise ConfigError(
            f"{where}: expected an output actions [batch, {actions[0]}] (one per joint of policy.json's "
            f"joint_names; velocity_estimate [batch, 3] beside it), got {outputs}"
        )
    declared = metadata["onnx"]
    for section, graph in (("inputs", inputs), ("outputs", outputs)):
        for name, shape in declared.get(section, {}).items():
            if name not in graph or shape[1:] != graph[name][1:]:
                raise ConfigError(
                    f"{json_where}: onnx.{section}.{name} {shape} is not the graph's {graph.get(name)}"
                )
    options = onnxruntime.SessionOptions()
    options.log_severity_level = 3  # errors only: a check prints one line
    zeros = np.zeros((1, *history), np.float32)
    try:
        session = onnxruntime.InferenceSession(onnx_bytes, options, providers=["CPUExecutionProvider"])
        (computed,) = session.run(["actions"], {"history": zeros})
    except Exception as err:  # onnxruntime's own exception types
        raise ConfigError(
            f"{where} is not a graph onnxruntime can run on a history [1, {history[0]}, {history[1]}] "
            f"({type(err).__name__})"
        ) from None
    if list(computed.shape) != [1, *actions]:
        raise ConfigError(
            f"{where} computes actions of shape {list(computed.shape)} from a history [1, {history[0]}, "
            f"{history[1]}], not [1, {actions[0]}] (one per joint of policy.json's joint_names)"
        )
    if not np.all(np.isfinite(computed)):
        raise ConfigError(f"{where} returns non-finite actions for a history of zeros")


def check_policy(
    metadata: Any,
    onnx_bytes: bytes,
    json_where: str,
    onnx_where: str,
    against: ModelCheck | None = None,
    upgradable: bool = False,
) -> None:
    """The whole check (the module's docstring) of a policy given as the contents of its two files;
    ``json_where`` and ``onnx_where`` name them in the messages. ``upgradable`` as
    :func:`check_policy_metadata` takes it; of a file of an earlier format the graph is only checked
    to be a valid ONNX model (what it must take is derived by the upgrade and checked then)."""
    check_policy_metadata(metadata, json_where, upgradable)
    if upgradable and metadata.get("format") != POLICY_FORMAT:
        import onnx

        try:
            onnx.checker.check_model(onnx.load_model_from_string(onnx_bytes))
        except Exception as err:  # protobuf's DecodeError, onnx's ValidationError
            raise ConfigError(f"{onnx_where} is not a valid ONNX model ({type(err).__name__})") from None
        return
    check_policy_graph(onnx_bytes, metadata, onnx_where, json_where)
    if against is not None:
        against(metadata, json_where)


def check_policy_folder(
    path: pathlib.Path, flag: str, against: ModelCheck | None = None, upgradable: bool = False
) -> dict[str, Any]:
    """The ``policy.json`` of the policy folder ``path`` (named by ``flag``), after the whole check of
    the folder (the module's docstring); ``against`` and ``upgradable`` as :func:`check_policy` takes
    them.

    Raises:
        ConfigError: naming ``flag``, the file, the field and what is wrong.
    """
    if not path.is_dir():
        raise ConfigError(
            f"{flag} {path} is not a folder (a policy folder holds {ONNX_FILE} and {METADATA_FILE})"
        )
    if is_unitree_folder(path):
        raise ConfigError(
            f"{flag} {path} is a unitree_rl_lab policy ({DEPLOY_FILE}, no {METADATA_FILE}): this script runs "
            f"qw-warp's own policies only ({UNITREE_SCRIPTS} run unitree_rl_lab's)"
        )
    for name in (ONNX_FILE, METADATA_FILE):
        if not (path / name).is_file():
            raise ConfigError(
                f"{flag} {path} has no {name}: a policy folder holds {ONNX_FILE} and {METADATA_FILE} "
                "(scripts/export_onnx.py writes them into a run folder)"
            )
    json_where, onnx_where = f"{flag} {path / METADATA_FILE}", f"{flag} {path / ONNX_FILE}"
    metadata = read_json(path / METADATA_FILE, flag)
    try:
        onnx_bytes = (path / ONNX_FILE).read_bytes()
    except OSError as err:
        raise ConfigError(f"{onnx_where}: {err.strerror or err}") from None
    check_policy(metadata, onnx_bytes, json_where, onnx_where, against, upgradable)
    return metadata


def check_policy_or_unitree_folder(
    path: pathlib.Path, flag: str, against: ModelCheck | None = None
) -> dict[str, Any] | DeployConfig:
    """A policy folder of either kind, checked: qw-warp's ``policy.json`` (:func:`check_policy_folder`,
    with ``against``) or, for a ``unitree_rl_lab`` folder, its ``deploy.yaml`` (``check_unitree_folder``).

    Raises:
        ConfigError: naming ``flag``, if ``path`` is neither kind or what it holds is wrong.
    """
    if path.is_dir() and is_unitree_folder(path):
        return check_unitree_folder(path, flag)
    if path.is_dir() and not (path / METADATA_FILE).is_file():
        raise ConfigError(
            f"{flag} {path} has neither {METADATA_FILE} (a qw-warp policy: {ONNX_FILE} + {METADATA_FILE}) "
            f"nor {DEPLOY_FILE} (a unitree_rl_lab policy: exported/policy.onnx + {DEPLOY_FILE})"
        )
    return check_policy_folder(path, flag, against)
