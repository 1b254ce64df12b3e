"""The deployed policy as ONNX (``onnx.helper`` graph) plus the ``policy.json`` a robot runner needs.

The graph computes exactly :meth:`ActorCritic.policy_mean`:

    history [B, H, n_obs] (raw, oldest frame first)
      -> (x - mean) / (sqrt(var) + eps), clipped               (observation normaliser)
      -> flatten [B, H * n_obs] -> encoder MLP (ELU)           -> v_hat [B, 3], z [B, latent]
      -> concat(newest normalised frame, v_hat, z) -> actor MLP (ELU) -> actions [B, 12]

and also returns ``velocity_estimate`` (``v_hat``, base frame, m/s) for monitoring. Actions are the
raw policy mean; ``policy.json`` states how they become PD targets (Eq. 5, with the clip). The export
is checked against the JAX policy with onnxruntime on random histories (``verify_onnx``).
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

import jax
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from qw_warp.agents.networks import VELOCITY_DIM, ActorCritic, ActorCriticParams
from qw_warp.agents.normalizer import NormalizerState
from qw_warp.files import write_atomically, write_json
from qw_warp.policy.folder import POLICY_FORMAT as POLICY_FORMAT
from qw_warp.policy.folder import check_policy
from qw_warp.policy.onnx_policy import METADATA_FILE, ONNX_FILE

OPSET = 17


class _Graph:
    """Accumulates nodes and initialisers with unique names."""

    def __init__(self) -> None:
        self.nodes: list[onnx.NodeProto] = []
        self.initializers: list[onnx.TensorProto] = []

    def constant(self, name: str, value: np.ndarray) -> str:
        self.initializers.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def node(self, op: str, inputs: list[str], output: str, **attributes: Any) -> str:
        self.nodes.append(helper.make_node(op, inputs, [output], name=output, **attributes))
        return output

    def mlp(self, prefix: str, params: dict[str, Any], x: str) -> str:
        """Dense layers ``hidden_0 .. hidden_{n-1}`` with ELU, then the linear ``output`` layer."""
        layers = sorted((k for k in params if k.startswith("hidden_")), key=lambda k: int(k.split("_")[1]))
        for name in [*layers, "output"]:
            kernel = np.asarray(params[name]["kernel"], np.float32)
            bias = np.asarray(params[name]["bias"], np.float32)
            w = self.constant(f"{prefix}.{name}.kernel", kernel)
            b = self.constant(f"{prefix}.{name}.bias", bias)
            x = self.node("Gemm", [x, w, b], f"{prefix}.{name}")
            if name != "output":
                x = self.node("Elu", [x], f"{prefix}.{name}.elu", alpha=1.0)
        return x


def policy_to_onnx(
    networks: ActorCritic,
    params: ActorCriticParams,
    obs_normalizer: NormalizerState,
    history_length: int,
    num_obs: int,
) -> onnx.ModelProto:
    """The ONNX model of ``networks.policy_mean(params, obs_normalizer, history)``."""
    g = _Graph()
    latent = networks.encoder.latent_dim
    x = "history"
    if networks.normalize_observations:
        mean = np.asarray(obs_normalizer.mean, np.float32)
        scale = (
            np.sqrt(np.asarray(obs_normalizer.var, np.float32)) + np.float32(networks.normalizer_epsilon)
        ).astype(np.float32)
        x = g.node("Sub", [x, g.constant("normalizer.mean", mean)], "normalizer.centred")
        x = g.node("Div", [x, g.constant("normalizer.scale", scale)], "normalizer.scaled")
        if networks.observation_clip is not None:
            clip = np.float32(networks.observation_clip)
            lo, hi = g.constant("normalizer.clip_low", -clip), g.constant("normalizer.clip_high", clip)
            x = g.node("Clip", [x, lo, hi], "normalizer.clipped")
    flat_shape = g.constant("flat_shape", np.array([-1, history_length * num_obs], np.int64))
    flat = g.node("Reshape", [x, flat_shape], "history_flat")
    encoded = g.mlp("encoder", params.encoder["params"]["mlp"], flat)
    split = g.constant("encoder.split", np.array([VELOCITY_DIM, latent], np.int64))
    g.nodes.append(
        helper.make_node(
            "Split", [encoded, split], ["velocity_estimate", "latent"], name="encoder.split", axis=1
        )
    )
    newest = g.node(
        "Gather", [x, g.constant("newest_index", np.array(history_length - 1, np.int64))], "newest", axis=1
    )
    actor_input = g.node("Concat", [newest, "velocity_estimate", "latent"], "actor_input", axis=1)
    g.node("Identity", [g.mlp("actor", params.actor["params"]["mlp"], actor_input)], "actions")

    graph = helper.make_graph(
        g.nodes,
        "qw_warp_policy",
        [helper.make_tensor_value_info("history", TensorProto.FLOAT, ["batch", history_length, num_obs])],
        [
            helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["batch", networks.actor.n_actions]),
            helper.make_tensor_value_info("velocity_estimate", TensorProto.FLOAT, ["batch", VELOCITY_DIM]),
        ],
        g.initializers,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="qw-warp")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def verify_onnx(
    model: onnx.ModelProto,
    networks: ActorCritic,
    params: ActorCriticParams,
    obs_normalizer: NormalizerState,
    history_length: int,
    num_obs: int,
    samples: int = 64,
    seed: int = 0,
) -> float:
    """Largest |onnxruntime - JAX| over random histories (raw observations around the running mean).

    The difference is taken relative to the output's scale, ``max|diff| / max(1, max|output|)``:
    absolute for actions of order one, relative where float32 sums of large activations differ in
    the last bits between the two runtimes.
    """
    import onnxruntime

    rng = np.random.default_rng(seed)
    std = np.sqrt(np.asarray(obs_normalizer.var))
    history = np.asarray(obs_normalizer.mean) + std * rng.normal(size=(samples, history_length, num_obs))
    history = history.astype(np.float32)
    session = onnxruntime.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    actions, velocity = session.run(["actions", "velocity_estimate"], {"history": history})
    with jax.default_matmul_precision("highest"):
        reference = networks.policy(params, obs_normalizer, history)
    errors = []
    for got, want in ((actions, reference.action_mean), (velocity, reference.velocity_estimate)):
        want = np.asarray(want)
        errors.append(np.abs(got - want).max() / max(1.0, np.abs(want).max()))
    return float(max(errors))


def write_policy(
    directory: pathlib.Path,
    model: onnx.ModelProto,
    metadata: dict[str, Any],
) -> tuple[pathlib.Path, pathlib.Path]:
    """``policy.onnx`` and ``policy.json`` into ``directory``, each atomically, once they pass the one
    check of a policy folder (``qw_warp.policy.folder``): nothing is written that a runner would refuse.

    Raises:
        ConfigError: naming the field of ``metadata`` or the shape of ``model`` that is wrong.
    """
    onnx_path, json_path = directory / ONNX_FILE, directory / METADATA_FILE
    graph = model.SerializeToString()
    written = json.loads(json.dumps(metadata, default=float))  # what policy.json will hold
    check_policy(written, graph, f"the {json_path} to write", f"the {onnx_path} to write")
    directory.mkdir(parents=True, exist_ok=True)
    write_atomically(onnx_path, graph)
    write_json(json_path, metadata)
    return onnx_path, json_path
