"""Shipped policies (``policy.onnx`` + ``policy.json``) read back as JAX functions.

The evaluation runs a policy inside the same jitted rollout as training, so it reads the weights of
the ONNX graph that ``qw_warp.policy.export`` wrote (initialisers named ``normalizer.*``, ``encoder.*`` and
``actor.*``) and applies them with the same arithmetic. ``tests/test_policy.py`` checks it against
onnxruntime on the file itself.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import onnx
from onnx import numpy_helper

from configs.env import EnvConfig
from configs.serialize import from_dict
from qw_warp.errors import ConfigError
from qw_warp.kernels.observations import observation_terms, terms_size
from qw_warp.policy.export import METADATA_FILE, ONNX_FILE
from qw_warp.sim.metrics import policy_variant


def _layers(weights: dict[str, np.ndarray], prefix: str) -> list[tuple[jax.Array, jax.Array]]:
    names = sorted(
        {k.split(".")[1] for k in weights if k.startswith(prefix + ".hidden_")},
        key=lambda n: int(n.split("_")[1]),
    )
    return [
        (jnp.asarray(weights[f"{prefix}.{n}.kernel"]), jnp.asarray(weights[f"{prefix}.{n}.bias"]))
        for n in [*names, "output"]
    ]


def _mlp(layers: list[tuple[jax.Array, jax.Array]], x: jax.Array) -> jax.Array:
    for i, (kernel, bias) in enumerate(layers):
        x = x @ kernel + bias
        if i < len(layers) - 1:
            x = jax.nn.elu(x)
    return x


@dataclasses.dataclass(frozen=True)
class ShippedPolicy:
    """A policy folder: its ONNX weights as a JAX function and its ``policy.json``."""

    name: str
    folder: pathlib.Path
    metadata: dict[str, Any]
    weights: dict[str, np.ndarray]
    history_length: int
    num_obs: int

    @property
    def env_config(self) -> EnvConfig:
        """The environment the policy was trained in.

        Raises:
            ConfigError: if that environment's observation is not the one the ONNX file takes.
        """
        config = from_dict(EnvConfig, self.metadata["env_config"], where=f"{self.name} env_config")
        built = terms_size(observation_terms(config.gait.clock))
        if built != self.num_obs:
            raise ConfigError(
                f"{self.name}: policy.onnx takes {self.num_obs} observation values, its env_config builds "
                f"{built} (policy.json from another version?)"
            )
        return config

    @property
    def variant(self) -> str:
        return policy_variant(self.metadata)

    def actions(self, history: jax.Array) -> jax.Array:
        """``[B, H, n_obs]`` raw history -> ``[B, 12]`` actions, as ``policy.onnx`` computes them."""
        w = self.weights
        x = history
        if "normalizer.mean" in w:
            x = (x - w["normalizer.mean"]) / w["normalizer.scale"]
            if "normalizer.clip_high" in w:
                x = jnp.clip(x, w["normalizer.clip_low"], w["normalizer.clip_high"])
        encoded = _mlp(_layers(w, "encoder"), x.reshape(x.shape[0], -1))
        actor_input = jnp.concatenate([x[:, -1], encoded], axis=-1)
        return _mlp(_layers(w, "actor"), actor_input)


def load_policy(path: str | pathlib.Path) -> ShippedPolicy:
    """Read ``policy.onnx`` and ``policy.json`` from a folder (or the ONNX file's folder).

    Raises:
        ConfigError: if either file is missing or not one that ``qw_warp.policy.export`` wrote.
    """
    path = pathlib.Path(path)
    folder = path.parent if path.suffix == ".onnx" else path
    onnx_path, json_path = folder / ONNX_FILE, folder / METADATA_FILE
    for required in (onnx_path, json_path):
        if not required.is_file():
            raise ConfigError(f"{required} not found: a policy folder holds {ONNX_FILE} and {METADATA_FILE}")
    try:
        model = onnx.load(str(onnx_path))
        metadata = json.loads(json_path.read_text())
    except (onnx.onnx_cpp2py_export.checker.ValidationError, json.JSONDecodeError, OSError) as err:
        raise ConfigError(f"{folder}: unreadable policy ({err})") from err
    except Exception as err:  # protobuf's DecodeError for a corrupt file
        raise ConfigError(f"{onnx_path}: not a valid ONNX file ({type(err).__name__})") from err
    weights = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    if "actor.output.kernel" not in weights or "encoder.output.kernel" not in weights:
        raise ConfigError(f"{onnx_path} was not written by qw-warp's exporter (no actor/encoder weights)")
    dims = model.graph.input[0].type.tensor_type.shape.dim
    return ShippedPolicy(
        name=folder.name,
        folder=folder,
        metadata=metadata,
        weights=weights,
        history_length=int(dims[1].dim_value),
        num_obs=int(dims[2].dim_value),
    )
