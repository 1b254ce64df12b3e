"""Data-parallel training over several devices: one process per device, JAX's distributed runtime.

Every process owns exactly one device (a GPU, or with ``--device cpu`` a CPU process), one MuJoCo
Warp ``Model``/``Data`` of ``num_envs / num_processes`` worlds and one CUDA context, so the env's
``wp.jax_callable`` needs no change: Warp maps the process's JAX GPU to its Warp device by local
ordinal, which is 0 in every process since each sees one GPU (``CUDA_VISIBLE_DEVICES``). The
processes meet through ``jax.distributed`` (a coordinator at ``HOST:PORT``, process 0); the learner
runs under ``jax.shard_map`` over a 1-D mesh of the processes' devices (axis :data:`AXIS`), with the
parameters, optimiser, normalisers and RNG replicated and the per-world arrays split, and reduces
gradients, advantage and observation statistics and metrics with JAX's collectives (NCCL on GPUs,
gloo between CPU processes). One host or several is the same code path: only the coordinator address
and the process ids change. On one process the mesh has one device and the collectives are identities.

Files: process 0 alone reads and writes the run folder. Checkpoints hold every world: the per-world
state is gathered to process 0 in global world order (:func:`gather_worlds`), and on resume process 0
reads the checkpoint and broadcasts it (:func:`broadcast_from_main`), each process taking its worlds
(:func:`local_worlds`); so a run may resume on another number of processes.

:func:`launch` starts the processes of one host (``scripts/train_warp.py --num-gpus N``) and stops
them all, with one line saying which failed, as soon as one fails.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal, TypeVar

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh

from qw_warp.errors import EXIT_STATUS, ConfigError, DeviceError, DistributedError, QwWarpError, error_line

AXIS = "data"
"""Name of the mesh axis the worlds are split over."""
CONNECT_TIMEOUT_S = 300
"""Seconds a process waits for all others to reach the coordinator before it gives up."""
HEARTBEAT_TIMEOUT_S = 60
"""Seconds without a heartbeat after which the coordinator declares a process dead and stops the run."""
REPORT_GRACE_S = 10.0
"""Seconds the launcher waits, after a worker failed, for process 0 to report its own error first."""
T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class Cluster:
    """The processes of one run (one per device) and the share of them started on this host."""

    num_local: int = 1
    """Processes started on this host (``--num-gpus``): one per GPU."""
    num_processes: int = 1
    """Processes of the whole run, over all hosts."""
    first_process: int = 0
    """Id of this host's first process; the process with id 0 writes the run folder."""
    coordinator: str | None = None
    """``HOST:PORT`` where process 0 listens; chosen on this host when the run has one host."""

    def validate(self, num_envs: int) -> None:
        """Raise ``ConfigError`` for a layout that cannot run (before anything is started or written)."""
        if self.num_local < 1:
            raise ConfigError(f"--num-gpus must be >= 1, got {self.num_local}")
        if self.num_processes < self.num_local:
            raise ConfigError(
                f"--num-processes {self.num_processes} is below --num-gpus {self.num_local} of this host"
            )
        if not 0 <= self.first_process <= self.num_processes - self.num_local:
            raise ConfigError(
                f"--process-id {self.first_process} with --num-gpus {self.num_local} exceeds "
                f"--num-processes {self.num_processes} (ids run from 0 to {self.num_processes - 1})"
            )
        if self.num_processes > self.num_local and self.coordinator is None:
            raise ConfigError("a run over several hosts needs --coordinator HOST:PORT (process 0's host)")
        if self.coordinator is not None and not _is_address(self.coordinator):
            raise ConfigError(f"--coordinator {self.coordinator!r} is not HOST:PORT")
        if num_envs % self.num_processes:
            raise ConfigError(
                f"--num-envs {num_envs} must be a multiple of the number of processes "
                f"({self.num_processes}): every device simulates the same number of worlds"
            )

    @property
    def writes(self) -> bool:
        """Whether this host runs process 0, the one that writes the run folder."""
        return self.first_process == 0


def _is_address(address: str) -> bool:
    host, _, port = address.rpartition(":")
    return bool(host) and port.isdigit() and 0 < int(port) < 65536


def initialize(cluster: Cluster, device: Literal["cuda", "cpu"]) -> None:
    """Join the run's processes through ``jax.distributed`` (nothing to do for a single process).

    Must run before anything initialises a JAX backend. CPU processes exchange data with gloo.

    Raises:
        DistributedError: if the coordinator is not reached within :data:`CONNECT_TIMEOUT_S`.
        DeviceError: if this process sees more than one device (each must see exactly one GPU).
    """
    if cluster.num_processes == 1:
        return
    if device == "cpu":
        jax.config.update("jax_platforms", "cpu")
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            cluster.coordinator,
            num_processes=cluster.num_processes,
            process_id=cluster.first_process,
            initialization_timeout=CONNECT_TIMEOUT_S,
            heartbeat_timeout_seconds=HEARTBEAT_TIMEOUT_S,
        )
    except Exception as err:  # jaxlib raises its own XlaRuntimeError with a long status text
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DistributedError(
            f"process {cluster.first_process} could not join the {cluster.num_processes} processes at "
            f"{cluster.coordinator}: {message[:300]}"
        ) from err
    if jax.local_device_count() != 1:
        raise DeviceError(
            f"process {cluster.first_process} sees {jax.local_device_count()} devices; each process must "
            "see exactly one GPU (CUDA_VISIBLE_DEVICES=i; --num-gpus sets it for the processes it starts)"
        )


@contextlib.contextmanager
def fail_fast(cluster: Cluster) -> Iterator[None]:
    """In a run of several processes, end this process at once when the body raises.

    The others may be waiting in a collective for this one, and JAX's orderly shutdown at exit is a
    barrier with them that would hang until its timeout: so the error is printed (one ``error:`` line
    for a ``QwWarpError``, else the traceback) and the process exits without it; the launcher, or the
    coordinator's missed heartbeats, then stop the others. A single process exits normally.
    """
    if cluster.num_processes == 1:
        yield
        return
    try:
        yield
    except QwWarpError as err:
        print(error_line(err), file=sys.stderr, flush=True)
        os._exit(EXIT_STATUS)
    except BaseException:
        traceback.print_exc()
        sys.stderr.flush()
        os._exit(1)


def device_mesh() -> Mesh:
    """The 1-D mesh (axis :data:`AXIS`) of the first device of every process, in process order."""
    devices = [jax.local_devices(process_index=p)[0] for p in range(jax.process_count())]
    return Mesh(np.array(devices), (AXIS,))


def is_main() -> bool:
    """Whether this is process 0, which alone reads and writes the run folder."""
    return jax.process_index() == 0


def to_global(tree: T, specs: Any, mesh: Mesh) -> T:
    """This process's arrays as global arrays on ``mesh``: a leaf with spec ``P(AXIS)`` holds this
    process's share along its first axis, a leaf with ``P()`` the same value in every process."""
    return multihost_utils.host_local_array_to_global_array(tree, mesh, specs)


def gather(tree: T) -> T:
    """Global arrays on :func:`device_mesh` as host numpy arrays of their global value.

    A collective: every process must call it.
    """
    if jax.process_count() == 1:
        return jax.device_get(tree)
    return multihost_utils.process_allgather(tree, tiled=True)  # arrays spanning every process


def host_replicated(tree: T) -> T:
    """Replicated global arrays as host numpy arrays (this process's copy; no communication)."""
    return jax.tree.map(lambda x: np.asarray(x.addressable_data(0)), tree)


def gather_worlds(tree: T, runs: int = 1) -> T:
    """Every process's per-world host arrays (leading axis: its worlds, run-major when it holds
    ``runs`` runs' shares) joined in global world order: run-major, each run's worlds in their global
    order (:func:`run_major`).

    A collective: every process must call it.
    """
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    stacked = multihost_utils.process_allgather(tree)  # [num_processes, worlds, ...] per leaf
    return jax.tree.map(lambda x: run_major(x.reshape(-1, *x.shape[2:]), jax.process_count(), runs), stacked)


def run_major(x: np.ndarray, processes: int, runs: int) -> np.ndarray:
    """Per-world values joined process by process (``[P, R, N / P, ...]`` flattened, as a world-split
    global array holds them) in run-major order (``[R, P, N / P, ...]`` flattened: each run's worlds
    together, in their order within the run)."""
    shaped = x.reshape(processes, runs, -1, *x.shape[1:])
    return np.swapaxes(shaped, 0, 1).reshape(x.shape)


def local_worlds(tree: T, offset: int, count: int, runs: int = 1) -> T:
    """Worlds ``offset ... offset + count - 1`` of every run, out of per-world arrays in run-major
    global order (run-major again: what a process holding those worlds of each run steps)."""

    def local(x: np.ndarray) -> np.ndarray:
        per_run = x.reshape(runs, -1, *x.shape[1:])
        return per_run[:, offset : offset + count].reshape(-1, *x.shape[1:])

    return jax.tree.map(local, tree)


def broadcast_from_main(load: Callable[[], T], template: T) -> T:
    """``load()`` run on process 0 and its result sent to every process (``template``: its shapes).

    A ``QwWarpError`` of ``load`` is raised on process 0 and, as a ``DistributedError`` that points to
    it, on the others, so that no process waits for data that never comes.
    """
    error: QwWarpError | None = None
    value = template
    if is_main():
        try:
            value = load()
        except QwWarpError as err:
            error = err
    if jax.process_count() == 1:
        if error is not None:
            raise error
        return value
    failed = bool(multihost_utils.broadcast_one_to_all(np.int32(error is not None)))
    if error is not None:
        raise error
    if failed:
        raise DistributedError("process 0 could not restore the run (its error line says why)")
    return multihost_utils.broadcast_one_to_all(value)


def agree(flag: bool) -> bool:
    """Process 0's ``flag`` in every process (for decisions taken on local clocks)."""
    if jax.process_count() == 1:
        return flag
    return bool(multihost_utils.broadcast_one_to_all(np.int32(flag)))


def agree_float(value: float) -> float:
    """Process 0's ``value`` in every process, exactly (sent as the two int32 words of its float64:
    JAX without x64 would round a float64 to float32)."""
    if jax.process_count() == 1:
        return value
    bits = multihost_utils.broadcast_one_to_all(np.array([value], np.float64).view(np.int32))
    return float(np.asarray(bits, np.int32).view(np.float64)[0])


# ---------------------------------------------------------------------------------- launcher
def free_port() -> int:
    """A TCP port free on this host now (for a coordinator on localhost)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


def worker_devices(num_local: int, device: Literal["cuda", "cpu"]) -> list[dict[str, str]]:
    """Environment variables of each worker: its own GPU (the i-th of ``CUDA_VISIBLE_DEVICES`` if set).

    Raises:
        ConfigError: if fewer GPUs are visible than workers are asked for.
    """
    if device == "cpu":
        return [{} for _ in range(num_local)]
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    gpus = (
        [g.strip() for g in visible.split(",") if g.strip()] if visible else list(map(str, range(num_local)))
    )
    if len(gpus) < num_local:
        raise ConfigError(f"--num-gpus {num_local} but CUDA_VISIBLE_DEVICES={visible} names {len(gpus)}")
    return [{"CUDA_VISIBLE_DEVICES": gpus[i]} for i in range(num_local)]


def launch(commands: Sequence[Sequence[str]], environments: Sequence[dict[str, str]]) -> None:
    """Run one worker per command and wait for all; the first worker is process 0 of this host.

    Worker 0 prints to this terminal (progress, its own ``error:`` line); the others write to log
    files in a temporary folder. When one fails, the others are stopped and the run fails with one
    line naming it and the folder, unless worker 0 reported its own error within
    :data:`REPORT_GRACE_S` (then its line is the one shown, and the folder is removed as on success).

    Raises:
        DistributedError: a worker failed (the message names it, its exit status and last log line).
        SystemExit: with status 2 when worker 0 failed with an error line of its own.
    """
    log_dir = pathlib.Path(tempfile.mkdtemp(prefix="qw_warp_workers_"))
    with contextlib.ExitStack() as files:
        logs = [
            None,
            *(files.enter_context(open(log_dir / f"worker{i}.log", "w")) for i in range(1, len(commands))),
        ]
        processes = [
            subprocess.Popen(
                list(command),
                env={**os.environ, **extra},
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT if log else None,
            )
            for command, extra, log in zip(commands, environments, logs, strict=True)
        ]
        try:
            codes = _first_failure(processes)
            if codes is not None:  # give worker 0 the time to report an error of its own
                deadline = time.monotonic() + REPORT_GRACE_S
                while processes[0].poll() is None and time.monotonic() < deadline:
                    time.sleep(0.2)
        finally:
            _stop(processes)
    if codes is None or processes[0].returncode == EXIT_STATUS:
        shutil.rmtree(log_dir, ignore_errors=True)  # kept only when the error line points to them
    if codes is None:
        return
    if processes[0].returncode == EXIT_STATUS:  # worker 0 printed its own `error:` line
        raise SystemExit(EXIT_STATUS)
    # The cause first: a worker killed by a signal or stopped by its own error line comes before those
    # that then lost their peer in a collective (status 1).
    culprit = min((i for i, code in enumerate(codes) if code), key=lambda i: (0 < codes[i] != EXIT_STATUS, i))
    code = codes[culprit]
    status = f"signal {-code}" if code < 0 else f"status {code}"
    where = (
        "its output is above"
        if culprit == 0
        else f"last line: {_last_line(log_dir / f'worker{culprit}.log')}"
    )
    raise DistributedError(
        f"worker {culprit} of {len(commands)} exited with {status} ({where}); worker logs in {log_dir}"
    )


def _first_failure(processes: Sequence[subprocess.Popen]) -> list[int | None] | None:
    """Wait until every worker succeeded (``None``) or one failed (the exit codes at that moment)."""
    while True:
        codes = [process.poll() for process in processes]
        if all(code == 0 for code in codes):
            return None
        if any(code not in (None, 0) for code in codes):
            return codes
        time.sleep(0.2)


def _stop(processes: Sequence[subprocess.Popen]) -> None:
    """Terminate the workers still running (these are our children), killing any that linger."""
    for process in processes:
        if process.poll() is None:
            process.terminate()
    for process in processes:
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _last_line(path: pathlib.Path) -> str:
    """The error line of a worker's log, else its last non-empty line."""
    lines = collections.deque((line.strip() for line in path.read_text(errors="replace").splitlines()), 200)
    errors = [line.removeprefix("error: ") for line in lines if line.startswith("error: ")]
    text = [line for line in lines if line]
    return (errors or text or ["(empty log)"])[-1][:300]
