"""Training checkpoints with orbax-checkpoint: atomic, rotated, validated on restore.

A checkpoint holds the learner (``TrainState``: parameters, optimiser, normalisers, RNG, counters and
the last env output; of a batch of runs, with a leading run axis: ``qw_warp.agents.ppo.stack_runs``),
the simulator state of every world (``QuietWalkEnv.simulator_state``) and a JSON record of the runs'
names and configs. A checkpoint of one run written before batches existed (no run axis, no ``runs``
record) restores as a batch of that one run. Orbax writes each one into a temporary folder and renames it when
complete; we then add a SHA-256 manifest of its files. A checkpoint counts only once its manifest
exists, so a run killed mid-save resumes from the one before, and a file damaged later is caught by
its checksum before orbax reads it.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
from typing import Any, NamedTuple, TypeVar

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import serialization

from qw_warp.agents.networks import ActorCritic, ActorCriticParams
from qw_warp.agents.normalizer import NormalizerState, init_normalizer
from qw_warp.agents.ppo import TrainState
from qw_warp.errors import CheckpointError
from qw_warp.training.run_folder import MANIFEST, newest_checkpoint


class Checkpointer:
    """Save and restore the run's checkpoints under ``directory`` (``RUN_DIR/checkpoints``).

    Only the process that creates it touches the files (in a run over several processes that is
    process 0, with the data of all of them: ``qw_warp.training.distributed``), so orbax synchronises with no
    other process.
    """

    def __init__(self, directory: pathlib.Path, keep: int = 2):
        self.directory = pathlib.Path(directory).absolute()
        this_process = jax.process_index()
        # Only this process takes part: no barrier waits for the others.
        multiprocessing = ocp.options.MultiprocessingOptions(
            primary_host=this_process, active_processes={this_process}
        )
        # Created here: orbax refuses create=True together with active_processes (some versions).
        self.directory.mkdir(parents=True, exist_ok=True)
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max(1, keep), create=False, multiprocessing_options=multiprocessing
        )
        handlers = {
            "state": ocp.StandardCheckpointHandler(multiprocessing_options=multiprocessing),
            "metadata": ocp.JsonCheckpointHandler(multiprocessing_options=multiprocessing),
        }
        self.manager = ocp.CheckpointManager(self.directory, options=options, item_handlers=handlers)

    def latest_iteration(self) -> int | None:
        """Iteration of the newest complete checkpoint (committed by orbax, manifest written), or ``None``."""
        return newest_checkpoint(self.directory)

    def save(
        self, train_state: TrainState, simulator: dict[str, np.ndarray], metadata: dict[str, Any]
    ) -> None:
        """Write the checkpoint of ``train_state.iteration`` (every run's, the same) and its checksum
        manifest."""
        step = int(np.asarray(train_state.iteration)[0])
        tree = {"train": serialization.to_state_dict(train_state), "simulator": simulator}
        self.manager.save(
            step,
            args=ocp.args.Composite(state=ocp.args.StandardSave(tree), metadata=ocp.args.JsonSave(metadata)),
        )
        self.manager.wait_until_finished()
        step_dir = self.directory / str(step)
        manifest = json.dumps(_checksums(step_dir), indent=1).encode()
        tmp = step_dir / f".{MANIFEST}.tmp"
        tmp.write_bytes(manifest)
        os.replace(tmp, step_dir / MANIFEST)

    def _restore_raw(self, step: int | None) -> tuple[int, dict[str, Any], dict[str, Any]]:
        step = self.latest_iteration() if step is None else step
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        self.verify(step)
        try:
            restored = self.manager.restore(
                step,
                args=ocp.args.Composite(
                    state=ocp.args.StandardRestore(self._local_target(step)),
                    metadata=ocp.args.JsonRestore(),
                ),
            )
            return step, restored["state"], restored["metadata"]
        except Exception as err:  # orbax and tensorstore raise many types for a damaged file
            reason = (
                str(err).splitlines()[0].split(". See full TensorStore")[0]
                if str(err)
                else type(err).__name__
            )
            raise CheckpointError(
                f"checkpoint {self.directory / str(step)} is unreadable (truncated or corrupt): "
                f"{reason[:300]}"
            ) from err

    def _local_target(self, step: int) -> Any:
        """The saved tree's shapes and dtypes, placed on this process's default device.

        Without a target orbax restores every array onto the device it was saved from, so a
        checkpoint written on ``cuda:0`` could not be read on a laptop's CPU (the export, the
        evaluation) or on a machine whose GPU is numbered differently. (The trainer saves host arrays,
        gathered from every process, which record no device; they too come back on this device.)
        """
        saved = self.manager.item_metadata(step)["state"]
        device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
        return jax.tree.map(lambda leaf: jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=device), saved)

    def verify(self, step: int) -> None:
        """Check every file of checkpoint ``step`` against the SHA-256 manifest written with it.

        Catches truncated and corrupted files before orbax reads them (its failures on damaged data
        are obscure and leave background threads behind).
        """
        step_dir = self.directory / str(step)
        try:
            expected = json.loads((step_dir / MANIFEST).read_text())
        except FileNotFoundError:
            raise CheckpointError(
                f"checkpoint {step_dir} has no {MANIFEST} (interrupted while saving?)"
            ) from None
        except json.JSONDecodeError:
            raise CheckpointError(f"checkpoint {step_dir}: {MANIFEST} is corrupt") from None
        found = _checksums(step_dir)
        damaged = sorted(name for name, digest in expected.items() if found.get(name) != digest)
        if damaged:
            raise CheckpointError(
                f"checkpoint {step_dir} is truncated or corrupt: {len(damaged)} file(s) differ from "
                f"{MANIFEST}, e.g. {damaged[0]}; delete that folder to resume from the one before"
            )

    def restore(
        self, template: TrainState, simulator_template: dict[str, np.ndarray], step: int | None = None
    ) -> tuple[TrainState, dict[str, np.ndarray], dict[str, Any]]:
        """The checkpoint ``step`` (default: the newest) in the structure and shapes of the templates.

        Raises:
            CheckpointError: no checkpoint, or one that is truncated, corrupt or shaped differently.
        """
        step, state, metadata = self._restore_raw(step)
        train = _validated(template, _with_run_axis(state["train"], metadata), f"checkpoint {step}")
        simulator = _validated(simulator_template, state["simulator"], f"checkpoint {step} simulator")
        return train, {k: np.asarray(v) for k, v in simulator.items()}, metadata

    def restore_policy(
        self, networks: ActorCritic, step: int | None = None, run: int = 0
    ) -> PolicyCheckpoint:
        """Only what the deployed policy of run ``run`` (its index in the batch) needs (no env or
        simulator required)."""
        step, state, metadata = self._restore_raw(step)
        train = _with_run_axis(state["train"], metadata)
        runs = int(np.shape(train["iteration"])[0])
        if not 0 <= run < runs:
            raise CheckpointError(f"checkpoint {step} holds {runs} run(s), not a run {run}")
        learner = {key: jax.tree.map(lambda x: x[run], train[key]) for key in ("params", "obs_normalizer")}
        try:
            obs_normalizer = serialization.from_state_dict(init_normalizer(1), learner["obs_normalizer"])
            num_obs = int(np.shape(obs_normalizer.mean)[0])
            history_length = int(np.shape(train["last_step"]["history"])[1])
            template = networks.init(
                jax.random.PRNGKey(0),
                history_length,
                num_obs,
                int(np.shape(train["last_step"]["privileged"])[1]),
            )
        except (KeyError, IndexError, TypeError) as err:
            raise CheckpointError(f"checkpoint {step} lacks the policy ({err})") from err
        params = _validated(template, learner["params"], f"checkpoint {step} parameters")
        return PolicyCheckpoint(
            params=params,
            obs_normalizer=obs_normalizer,
            num_obs=num_obs,
            iteration=int(metadata.get("iteration", step)),
            env_steps=int(metadata.get("env_steps", 0)),
        )


def _with_run_axis(train: dict[str, Any], metadata: dict[str, Any]) -> dict[str, Any]:
    """The saved learner with its run axis: as saved, or, from a one-run checkpoint written before
    batches existed (no ``runs`` in its metadata), with a run axis of 1 on every field but the last
    step."""
    if "runs" in metadata:
        return train
    return {
        key: value if key == "last_step" else jax.tree.map(lambda x: x[None], value)
        for key, value in train.items()
    }


def _checksums(step_dir: pathlib.Path) -> dict[str, str]:
    """SHA-256 of every file under ``step_dir`` except the manifest, by relative path."""
    digests = {}
    for path in sorted(step_dir.rglob("*")):
        if path.is_file() and path.name not in (MANIFEST, f".{MANIFEST}.tmp"):
            digests[str(path.relative_to(step_dir))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return digests


class PolicyCheckpoint(NamedTuple):
    params: ActorCriticParams
    obs_normalizer: NormalizerState
    num_obs: int
    iteration: int
    env_steps: int


T = TypeVar("T")


def _validated(template: T, restored: Any, what: str) -> T:
    """``restored`` (nested dicts) in the structure of ``template``, with every leaf's shape checked."""
    try:
        value = serialization.from_state_dict(template, restored)
    except (KeyError, ValueError, TypeError) as err:
        raise CheckpointError(f"{what} does not match this configuration: {err}") from err
    expected = jax.tree_util.tree_flatten_with_path(template)[0]
    for (path, want), got in zip(expected, jax.tree.leaves(value), strict=True):
        if np.shape(want) != np.shape(got):
            raise CheckpointError(
                f"{what}: {jax.tree_util.keystr(path)} has shape {np.shape(got)}, "
                f"this configuration needs {np.shape(want)}"
            )
    return value
