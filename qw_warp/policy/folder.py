"""The check of a policy folder (``policy.onnx`` + ``policy.json``) that every script taking one makes
before it does anything else. Like ``qw_warp.checks``, it raises ``ConfigError`` naming the flag, and
imports neither JAX nor Warp.

A script that also runs policies of Unitree's ``unitree_rl_lab`` (``exported/policy.onnx`` +
``params/deploy.yaml``) checks with :func:`check_policy_or_unitree_folder`, which hands such a folder to
their reader's own check (``qw_warp.policy.unitree.check_unitree_folder``); :func:`check_policy_folder`
refuses one, saying which scripts run it."""

from __future__ import annotations

import pathlib
from typing import Any

from configs.env import LEG_JOINTS, EnvConfig
from configs.serialize import from_dict
from qw_warp.checks import check_finite, read_json_object
from qw_warp.errors import ConfigError
from qw_warp.policy.onnx_policy import METADATA_FILE, ONNX_FILE
from qw_warp.policy.unitree import DEPLOY_FILE, DeployConfig, check_unitree_folder, is_unitree_folder

UNITREE_SCRIPTS = "evaluate.py, play.py --compare and play_mujoco.py"
"""The scripts that run a ``unitree_rl_lab`` policy folder."""

POLICY_KEYS = (
    "format",
    "onnx",
    "training",
    "joint_names",
    "history_length",
    "control_rate_hz",
    "pd_rate_hz",
    "observation_terms",
    "command_layout",
)
"""Keys of ``policy.json`` that every reader of a policy folder relies on."""


def check_policy_folder(path: pathlib.Path, flag: str) -> dict[str, Any]:
    """The ``policy.json`` of the policy folder ``path``, after checking the folder: ``policy.json`` is
    a JSON object with :data:`POLICY_KEYS`, the 12 leg joints of ``configs.env.LEG_JOINTS`` in their
    order, a history length >= 1 and an ``env_config`` of this version, and ``policy.onnx`` is a valid
    ONNX model whose ``history`` input takes that many frames.

    Raises:
        ConfigError: naming ``flag`` and what is wrong.
    """
    import onnx  # loads in about a second; only a policy check needs it

    if not path.is_dir():
        raise ConfigError(
            f"{flag} {path} is not a folder (a policy folder holds {ONNX_FILE} and {METADATA_FILE})"
        )
    if is_unitree_folder(path):
        raise ConfigError(
            f"{flag} {path} is a unitree_rl_lab policy ({DEPLOY_FILE}, no {METADATA_FILE}): this script runs "
            f"qw-warp's own policies only ({UNITREE_SCRIPTS} run unitree_rl_lab's)"
        )
    json_path, onnx_path = path / METADATA_FILE, path / ONNX_FILE
    for name in (ONNX_FILE, METADATA_FILE):
        if not (path / name).is_file():
            raise ConfigError(
                f"{flag} {path} has no {name}: a policy folder holds {ONNX_FILE} and {METADATA_FILE} "
                "(scripts/export_onnx.py writes them into a run folder)"
            )
    metadata = read_json_object(json_path, flag, "a policy.json of qw-warp's exporter", POLICY_KEYS)
    if metadata["joint_names"] != list(LEG_JOINTS):
        raise ConfigError(
            f"{flag} {json_path}: joint_names must be the {len(LEG_JOINTS)} leg joints "
            f"{', '.join(LEG_JOINTS)} in this order, got {metadata['joint_names']!r}"
        )
    check_finite(metadata["history_length"], f"{flag} {json_path}: history_length", 1, integer=True)
    if not isinstance(metadata.get("env_config"), dict) or not metadata["env_config"]:
        raise ConfigError(f"{flag} {json_path} has no env_config (the simulation to rebuild)")
    from_dict(EnvConfig, metadata["env_config"], where=f"{flag} {json_path} env_config")
    try:
        model = onnx.load(str(onnx_path))
        onnx.checker.check_model(model)
    except Exception as err:  # protobuf's DecodeError, onnx's ValidationError, OSError
        raise ConfigError(f"{flag} {onnx_path} is not a valid ONNX model ({type(err).__name__})") from None
    inputs = {i.name: [d.dim_value for d in i.type.tensor_type.shape.dim] for i in model.graph.input}
    if len(inputs.get("history", ())) != 3 or inputs["history"][1] != metadata["history_length"]:
        raise ConfigError(
            f"{flag} {onnx_path}: expected an input history [batch, {metadata['history_length']}, obs] "
            f"(policy.json's history_length), got {inputs}"
        )
    return metadata


def check_policy_or_unitree_folder(path: pathlib.Path, flag: str) -> dict[str, Any] | DeployConfig:
    """A policy folder of either kind, checked: qw-warp's ``policy.json`` (:func:`check_policy_folder`)
    or, for a ``unitree_rl_lab`` folder, its ``deploy.yaml`` (``check_unitree_folder``).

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
    return check_policy_folder(path, flag)
