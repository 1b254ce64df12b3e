"""A small synthetic unitree_rl_lab policy folder for the tests: a hand-written ``params/deploy.yaml`` and
an ``exported/policy.onnx`` of random weights with the shapes that file describes."""

from __future__ import annotations

import pathlib

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

SDK_DEFAULT = [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0, 0.0, 0.0, 0.0]
SDK_DEFAULT += [0.3, 0.25, 0.0, 0.97, 0.15, 0.0, 0.0, 0.3, -0.25, 0.0, 0.97, -0.15, 0.0, 0.0]
"""Unitree's default pose of the G1, in SDK motor order (so that this folder's joint_ids_map, the
identity, puts its policy joints in SDK order: another order than the reference policy's)."""
SDK_KP = [100.0, 100.0, 100.0, 150.0, 40.0, 40.0] * 2 + [200.0] * 3 + [40.0] * 14
SDK_KD = [2.0, 2.0, 2.0, 4.0, 2.0, 2.0] * 2 + [5.0] * 3 + [10.0] * 14


def _list(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def synthetic_deploy_yaml(
    action_term: str = "JointPositionAction",
    joint_names: str = "[.*]",
    extra_term: str = "",
) -> str:
    """The folder's ``deploy.yaml``, written as unitree_rl_lab's exporter writes one (the slice tag
    included), with histories of 2 and 1 frames, a clip on the gyro and 29 joints in SDK order.
    ``action_term``, ``joint_names`` and ``extra_term`` (an observation term's lines) spoil it."""
    ones = _list([1.0] * 29)
    return f"""joint_ids_map: {_list(list(range(29)))}
step_dt: 0.02
stiffness: {_list(SDK_KP)}
damping: {_list(SDK_KD)}
default_joint_pos: {_list(SDK_DEFAULT)}
commands:
  base_velocity:
    ranges:
      lin_vel_x: [-0.5, 1.0]
      lin_vel_y: [-0.3, 0.3]
      ang_vel_z: [-0.2, 0.2]
      heading: null
actions:
  {action_term}:
    clip: null
    joint_names: {joint_names}
    scale: {_list([0.25] * 29)}
    offset: {_list(SDK_DEFAULT)}
    joint_ids: !!python/object/apply:builtins.slice [null, null, null]
observations:
  base_ang_vel:
    params: {{}}
    clip: [-5.0, 5.0]
    scale: [0.2, 0.2, 0.2]
    history_length: 2
  projected_gravity:
    params: {{}}
    clip: null
    scale: [1.0, 1.0, 1.0]
    history_length: 2
  velocity_commands:
    params: {{command_name: base_velocity}}
    clip: null
    scale: [1.0, 1.0, 1.0]
    history_length: 1
  joint_pos_rel:
    params: {{}}
    clip: null
    scale: {ones}
    history_length: 2
  joint_vel_rel:
    params: {{}}
    clip: null
    scale: {_list([0.05] * 29)}
    history_length: 1
  last_action:
    params: {{}}
    clip: null
    scale: {ones}
    history_length: 1
{extra_term}"""


SYNTHETIC_OBSERVATION_SIZE = 3 * 2 + 3 * 2 + 3 + 29 * 2 + 29 + 29
"""The input size ``synthetic_deploy_yaml`` describes."""


def random_policy_onnx(inputs: int, outputs: int = 29, seed: int = 0) -> onnx.ModelProto:
    """One ELU layer of 32 and a linear output, small random weights: ``obs [1, inputs]`` ->
    ``actions [1, outputs]``, as unitree_rl_lab exports its actor (fixed batch of one, opset 11)."""
    rng = np.random.default_rng(seed)
    weights = [
        numpy_helper.from_array(rng.normal(0.0, 0.05, (32, inputs)).astype(np.float32), "actor.0.weight"),
        numpy_helper.from_array(np.zeros(32, np.float32), "actor.0.bias"),
        numpy_helper.from_array(rng.normal(0.0, 0.05, (outputs, 32)).astype(np.float32), "actor.2.weight"),
        numpy_helper.from_array(np.zeros(outputs, np.float32), "actor.2.bias"),
    ]
    nodes = [
        helper.make_node("Gemm", ["obs", "actor.0.weight", "actor.0.bias"], ["h"], transB=1),
        helper.make_node("Elu", ["h"], ["e"]),
        helper.make_node("Gemm", ["e", "actor.2.weight", "actor.2.bias"], ["actions"], transB=1),
    ]
    graph = helper.make_graph(
        nodes,
        "actor",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, inputs])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, outputs])],
        weights,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 11)])
    model.ir_version = 6
    onnx.checker.check_model(model)
    return model


def write_unitree_folder(
    folder: pathlib.Path, deploy_yaml: str | None = None, inputs: int = SYNTHETIC_OBSERVATION_SIZE
) -> pathlib.Path:
    """``folder`` as a unitree_rl_lab policy folder (``params/deploy.yaml``, ``exported/policy.onnx``)."""
    (folder / "params").mkdir(parents=True)
    (folder / "exported").mkdir()
    (folder / "params" / "deploy.yaml").write_text(
        synthetic_deploy_yaml() if deploy_yaml is None else deploy_yaml
    )
    onnx.save(random_policy_onnx(inputs), str(folder / "exported" / "policy.onnx"))
    return folder
