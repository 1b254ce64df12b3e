"""Training runs: the Warp env, the PPO iteration, logging, checkpoints and the final export.

One process trains a batch of ``R`` runs (``R = 1``: a single run): one MuJoCo Warp batch of ``R N``
worlds, ``N`` per run, one compiled iteration, and the ``R`` learners stacked along a run axis and
updated by one ``jax.vmap``-ed PPO step, each on its own run's worlds only (``qw_warp.agents.ppo``).
The runs may differ in their variant (Eq. 12's scale, its input, how K is drawn), their seed and
Eq. 12's scale ramp, and in nothing else (``configs.variants.VARIANT_FIELDS``), so that a batch is a
controlled comparison by construction; each world draws the random numbers it would draw in its run
alone.

Run folder layout (``RUN_DIR``)::

    config.json      the fully resolved TrainConfig (read back by --resume and export)
    checkpoints/     orbax checkpoints (learner, simulator state of every world, metadata)
    tb/              TensorBoard event files (every scalar below, per iteration)
    metrics.jsonl    the same scalars as one JSON line per iteration, with the cumulative training
                     time ``time/train_s`` over all invocations (compilation excluded)
    sessions.jsonl   one line per invocation: date, device, iterations, training, compile and wall time
    policy.onnx      the deployed policy (at the end, or by scripts/export_onnx.py)
    policy.json      what the robot-side runner needs beside it

A batch of several runs (``train_warp.py --runs``) writes ``OUT/batch.json`` (the run names),
``OUT/checkpoints/`` (one checkpoint for the whole batch) and one such folder per run, ``OUT/<name>/``,
without ``checkpoints/`` (``qw_warp.training.run_folder.checkpoint_of`` finds the batch's).

In a run over several processes (``qw_warp.training.distributed``) process 0 alone writes the folders, and
its checkpoints hold the state of every world of every process, in run-major order.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import pathlib
import time
from typing import Any

import jax
import numpy as np
import tensorboardX
from tqdm import tqdm

from configs.serialize import from_dict, to_dict
from configs.train import TrainConfig
from qw_warp.agents.networks import make_actor_critic
from qw_warp.agents.ppo import (
    PinnedFeatures,
    TrainState,
    compile_train_iteration,
    init_train_state,
    stack_runs,
    train_state_specs,
)
from qw_warp.errors import CheckpointError, ConfigError, SimulationError
from qw_warp.files import write_atomically
from qw_warp.kernels.episode import K_BINS
from qw_warp.kernels.foot_contact import EVENT_KINDS
from qw_warp.kernels.rewards import REWARD_TERMS
from qw_warp.policy.export import POLICY_FORMAT, policy_to_onnx, verify_onnx, write_policy
from qw_warp.sim.env import INFO_FIELDS, QuietWalkEnv, overflow_message, resolve_device
from qw_warp.sim.metadata import deployment_metadata
from qw_warp.sim.model import build_model
from qw_warp.training.batch import Run, check_batch
from qw_warp.training.checkpoint import Checkpointer
from qw_warp.training.curriculum import conditional_mean, next_k_level, noise_penalty_fraction
from qw_warp.training.distributed import (
    AXIS,
    agree,
    agree_float,
    broadcast_from_main,
    device_mesh,
    gather,
    gather_worlds,
    host_replicated,
    is_main,
    local_worlds,
    run_major,
    to_global,
)
from qw_warp.training.memory import check_fits_device
from qw_warp.training.run_folder import (
    METRICS_FILE,
    RUN_LENGTH_FIELDS,
    SESSIONS_FILE,
    TENSORBOARD_DIR,
    checkpoint_of,
    load_config,
    read_jsonl,
)

EXPORT_TOLERANCE = 1e-5


def _comparable(config: TrainConfig) -> dict[str, Any]:
    return {k: v for k, v in to_dict(config).items() if k not in RUN_LENGTH_FIELDS}


def _write_jsonl(path: pathlib.Path, records: list[dict[str, Any]]) -> None:
    write_atomically(path, "".join(json.dumps(r) + "\n" for r in records).encode())


def truncate_metrics(path: pathlib.Path, iteration: int) -> None:
    """Drop the lines of ``metrics.jsonl`` past ``iteration`` (logged after the checkpoint resumed)."""
    if path.exists():
        _write_jsonl(path, [r for r in read_jsonl(path) if r.get("iteration", math.inf) <= iteration])


def summarize(metrics: dict[str, Any], samples: int, control_dt: float) -> dict[str, float]:
    """Scalars for the logs from one iteration's metrics (``samples = T * B`` world steps)."""
    info = np.asarray(metrics["info"])
    column = dict(zip(INFO_FIELDS, info, strict=True))
    episodes = float(metrics["episodes"])
    per_episode = samples / episodes if episodes else math.nan
    out = {
        "episode/return": column["episode_return"] * per_episode,
        "episode/length_s": column["episode_length"] * per_episode * control_dt,
        "episode/count": episodes,
        "episode/falls": float(metrics["falls"]),
        "episode/timeouts": float(metrics["timeouts"]),
        "episode/overflow_resets": column["overflow_reset"] * samples,
        "episode/nan_resets": column["nan_reset"] * samples,
        "sim/max_contacts": float(np.asarray(metrics["info_max"])[INFO_FIELDS.index("contacts")]),
        "sim/max_constraint_rows": float(
            np.asarray(metrics["info_max"])[INFO_FIELDS.index("constraint_rows")]
        ),
        "command/k_mean": column["k"],
        "command/tracking_vx": column["tracking_vx"],
        "command/tracking_vx_upper_k": conditional_mean(column["upper_k"], column["tracking_vx_upper_k"]),
        "reward/step": float(metrics["reward"]),
    }
    for b in range(K_BINS):
        inside = column[f"k_bin_{b}"]
        out[f"command/tracking_vx_k_bin_{b}"] = conditional_mean(inside, column[f"tracking_vx_k_bin_{b}"])
        out[f"episode/falls_k_bin_{b}"] = column[f"fell_k_bin_{b}"] * samples
        out[f"episode/fall_rate_k_bin_{b}"] = conditional_mean(
            column[f"ended_k_bin_{b}"], column[f"fell_k_bin_{b}"]
        )
    for name, value in zip(REWARD_TERMS, np.asarray(metrics["reward_terms"]), strict=True):
        out[f"reward/{name}"] = float(value)
    for side in ("left", "right"):
        for kind in EVENT_KINDS:
            events = column[f"{kind}_count_{side}"]
            out[f"feet/{kind}_velocity_{side}"] = (
                column[f"{kind}_velocity_{side}"] / events if events else math.nan
            )
            out[f"feet/{kind}s_per_s_{side}"] = events / control_dt
        out[f"feet/v_max_{side}"] = column[f"v_max_{side}"]
    for name in (
        "loss",
        "policy_loss",
        "value_loss",
        "estimator_loss",
        "entropy",
        "kl",
        "clip_fraction",
        "learning_rate",
        "action_std",
    ):
        if name in metrics:
            out[f"learner/{name}"] = float(metrics[name])
    return out


@dataclasses.dataclass
class TrainResult:
    run_dirs: list[pathlib.Path]
    iteration: int
    env_steps: int
    """Env steps of each run (every run of a batch steps the same number)."""
    compile_s: float
    train_s: float
    steps_per_s: float
    """Env steps per second of the whole batch (every run's together)."""
    iteration_s: list[float]
    """Wall time of each iteration of this invocation (the first includes CUDA graph capture)."""
    iteration_end: list[float]
    """When each iteration of this invocation ended (``time.time()``, s; runs in other processes
    line up by it)."""
    last: list[dict[str, float]]
    """Each run's scalars of the last iteration."""


def export_run(
    run_dir: pathlib.Path, env: QuietWalkEnv | None = None
) -> tuple[pathlib.Path, pathlib.Path, float]:
    """Write ``policy.onnx`` and ``policy.json`` from the run's newest checkpoint (its own, or its
    batch's: ``run_folder.checkpoint_of``; ``env``, when given, is the batch's); verify the ONNX.

    Returns the two paths and the largest ONNX-vs-JAX difference found on random histories.

    Raises:
        CheckpointError: if the run has no readable checkpoint, or the ONNX disagrees with JAX.
    """
    config = load_config(run_dir)
    networks = make_actor_critic(config.ppo, n_actions=12)
    checkpoints, run = checkpoint_of(run_dir)
    checkpoint = Checkpointer(checkpoints).restore_policy(networks, run=run)
    history_length, num_obs = config.env.observations.history_length, checkpoint.num_obs
    model = policy_to_onnx(networks, checkpoint.params, checkpoint.obs_normalizer, history_length, num_obs)
    error = verify_onnx(
        model, networks, checkpoint.params, checkpoint.obs_normalizer, history_length, num_obs
    )
    if not error <= EXPORT_TOLERANCE:
        raise CheckpointError(
            f"exported ONNX differs from the JAX policy by {error:.2e} (> {EXPORT_TOLERANCE})"
        )
    if env is None:
        mj_model, layout = build_model(config.env)
        metadata = deployment_metadata(config.env, mj_model, layout)
    else:
        metadata = env.deployment_metadata(run)
    metadata = {
        "format": POLICY_FORMAT,
        "onnx": {
            "file": "policy.onnx",
            "inputs": {"history": ["batch", history_length, num_obs]},
            "outputs": {"actions": ["batch", 12], "velocity_estimate": ["batch", 3]},
            "history_order": "oldest frame first, newest last",
            "normalization": "inside the graph (running mean/std of training)",
            "max_abs_error_vs_jax": error,
        },
        "training": {
            "config": config.config,
            "seed": config.seed,
            "num_envs": config.num_envs,
            "iteration": checkpoint.iteration,
            "env_steps": checkpoint.env_steps,
        },
        **metadata,
    }
    onnx_path, json_path = write_policy(run_dir, model, metadata)
    return onnx_path, json_path, error


class _RunLog:
    """TensorBoard and ``metrics.jsonl`` of one run of this invocation.

    Only process 0 of a run keeps them; on the other processes (``active=False``) every method does
    nothing.
    """

    def __init__(self, run_dir: pathlib.Path, start: int, active: bool):
        self.active = active
        if not active:
            return
        self.writer = tensorboardX.SummaryWriter(str(run_dir / TENSORBOARD_DIR))
        metrics_path = run_dir / METRICS_FILE
        truncate_metrics(metrics_path, start)
        self.metrics_log = metrics_path.open("a")

    def iteration(self, done: int, step: int, train_s: float, scalars: dict[str, float]) -> None:
        """Log one finished iteration (``done`` counts it) at ``step`` env steps of the run."""
        if not self.active:
            return
        for name, value in scalars.items():
            if np.isfinite(value):
                self.writer.add_scalar(name, value, step)
        finite = {k: float(v) if np.isfinite(v) else None for k, v in scalars.items()}
        line = {"iteration": done, "env_steps": step, "time/train_s": train_s, **finite}
        self.metrics_log.write(json.dumps(line) + "\n")
        self.metrics_log.flush()

    def close(self) -> None:
        if self.active:
            self.writer.close()
            self.metrics_log.close()


def touchdown_text(touchdown: list[float]) -> str:
    """The log line's touchdown velocities (left/right, m/s), or 'none landed' in an iteration without any."""
    if all(math.isnan(v) for v in touchdown):
        return "none landed"
    return "/".join(f"{v:.2f}" for v in touchdown) + " m/s"


def k_bins_text(scalars: dict[str, float]) -> str:
    """The log line's vx tracking and fall rate per K bin (``-`` where no world's K was in the bin)."""

    def shown(value: float) -> str:
        return "-" if math.isnan(value) else f"{value:.2f}"

    bins = " ".join(
        f"{b / K_BINS:.2f}-{(b + 1) / K_BINS:.2f}: {shown(scalars[f'command/tracking_vx_k_bin_{b}'])}"
        f"/{shown(scalars[f'episode/fall_rate_k_bin_{b}'])}"
        for b in range(K_BINS)
    )
    return f"K bin: tracking/fall rate {bins}"


class Trainer:
    """Everything a batch of runs needs; :meth:`run` trains from scratch or from the newest checkpoint.

    ``runs`` share every field of their configs but the variant ones (:func:`check_batch`); the first
    run's says how many worlds each run has, on which device, for how long and with which PPO
    settings. The batch's checkpoints are in ``checkpoint_dir``.

    In a run over several processes (``qw_warp.training.distributed``, initialised before) every process
    builds one: it simulates worlds ``world_offset ... world_offset + num_envs / num_processes - 1`` of
    every run and the PPO iteration runs under ``shard_map`` over the processes' devices. With one
    process the mesh has one device and nothing else changes. Process 0 alone writes the run folders,
    with every world's state in its checkpoints.
    """

    def __init__(self, runs: list[Run], checkpoint_dir: pathlib.Path, resume: bool = False):
        self.started = time.perf_counter()
        check_batch(runs)
        self.runs, self.resume = runs, resume
        self.config = config = runs[0].config
        resolve_device(config.device)  # picks JAX's platform before process_count() starts it
        processes = jax.process_count()
        if config.num_envs % processes:
            raise ConfigError(f"--num-envs {config.num_envs} must be a multiple of the {processes} processes")
        self.local_envs = config.num_envs // processes
        self.world_offset = jax.process_index() * self.local_envs
        self.is_main = is_main()
        self.mesh = device_mesh()
        check_fits_device(config, len(runs), self.local_envs)  # before anything is allocated or written
        self.env = QuietWalkEnv(
            [run.config.env for run in runs],
            num_envs=self.local_envs,
            device=config.device,
            seed=[run.config.seed for run in runs],
            world_offset=self.world_offset,
        )
        self.checkpointer = (
            Checkpointer(checkpoint_dir, keep=config.keep_checkpoints) if self.is_main else None
        )
        self.train_seconds = 0.0
        """Training time of the earlier invocations of this batch (from the checkpoint)."""
        self.k_levels = [0.0 if run.config.env.noise_penalty.k_curriculum else 1.0 for run in runs]
        """Each run's level of the K curriculum (from the checkpoint when resuming)."""
        self._set_k_levels()  # before the first reset samples K
        self.train_state, self.env_state = self._initial_state()
        self._set_k_levels()
        self.saved_iteration = int(host_replicated(self.train_state.iteration)[0]) if resume else None
        """Iteration of the newest checkpoint of this batch, if any."""

    def _set_k_levels(self) -> None:
        for r, level in enumerate(self.k_levels):
            self.env.set_k_level(level, run=r)

    def _initial_state(self) -> tuple[TrainState, tuple[()]]:
        """The learners as global arrays (``last_step`` split by world) and the env state."""
        env = self.env
        env_state, first = env.env_reset()
        runs = len(self.runs)
        states = [
            init_train_state(
                jax.random.PRNGKey(run.config.seed),
                self.config.ppo,
                env.num_obs,
                env.history_length,
                env.num_privileged,
                env.num_actions,
                jax.tree.map(lambda x, r=r: x.reshape(runs, -1, *x.shape[1:])[r], first),
            )
            for r, run in enumerate(self.runs)
        ]
        train_state = stack_runs(states)
        if self.resume:
            train_state = self._restore(train_state)
        return to_global(train_state, train_state_specs(train_state, AXIS), self.mesh), env_state

    def _restore(self, train_state: TrainState) -> TrainState:
        """Process 0 reads the newest checkpoint and sends it to all; each process loads its worlds."""
        runs = len(self.runs)
        template = (
            train_state.replace(last_step=gather_worlds(jax.device_get(train_state.last_step), runs)),
            self._simulator_state(),
        )

        def load() -> tuple[TrainState, dict[str, np.ndarray]]:
            train, simulator, metadata = self.checkpointer.restore(*template)
            saved = metadata.get("runs", [{"name": self.runs[0].name, "config": metadata.get("config")}])
            names = [entry.get("name") for entry in saved]
            if names != [run.name for run in self.runs]:
                raise CheckpointError(
                    f"checkpoint holds the runs {', '.join(map(str, names))}, not "
                    f"{', '.join(run.name for run in self.runs)}"
                )
            for entry, run in zip(saved, self.runs, strict=True):
                saved_config = from_dict(
                    TrainConfig, entry["config"], where=f"checkpoint config of {run.name}"
                )
                saved_fields, fields = _comparable(saved_config), _comparable(run.config)
                if saved_fields != fields:
                    diff = [k for k in fields if saved_fields.get(k) != fields[k]]
                    raise CheckpointError(
                        f"checkpoint of {run.name} was written with a different config "
                        f"(fields: {', '.join(diff)})"
                    )
            self.train_seconds = float(metadata.get("train_s", 0.0))
            levels = metadata.get("k_level", 1.0)
            self.k_levels = [float(x) for x in (levels if isinstance(levels, list) else [levels])]
            return train, simulator

        train, simulator = broadcast_from_main(load, template)
        self.k_levels = [agree_float(level) for level in self.k_levels]  # process 0's, from the checkpoint
        self.env.load_simulator_state(self._local(simulator))
        return train.replace(
            last_step=local_worlds(train.last_step, self.world_offset, self.local_envs, runs)
        )

    def _local(self, simulator: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """This process's worlds of every run, out of the run-major simulator state of every world."""
        shared = {name: simulator[name] for name in QuietWalkEnv.SHARED_STATE}
        worlds = {name: value for name, value in simulator.items() if name not in shared}
        return {**local_worlds(worlds, self.world_offset, self.local_envs, len(self.runs)), **shared}

    def _simulator_state(self) -> dict[str, np.ndarray]:
        """The simulator state of every world of every run, run-major (every process calls it)."""
        state = self.env.simulator_state()
        shared = {name: state.pop(name) for name in QuietWalkEnv.SHARED_STATE}
        return {**gather_worlds(state, len(self.runs)), **shared}

    def _save(self, train_state: TrainState, train_s: float) -> None:
        """Write a checkpoint of every world from process 0 (every process calls it)."""
        runs = len(self.runs)
        train_state, simulator = gather(train_state), self._simulator_state()
        last = jax.tree.map(
            lambda x: run_major(np.asarray(x), jax.process_count(), runs), train_state.last_step
        )
        train_state = train_state.replace(last_step=last)
        if self.is_main:
            metadata = {
                "iteration": int(train_state.iteration[0]),
                "env_steps": int(train_state.env_steps[0]),
                "train_s": train_s,
                "k_level": self.k_levels,
                "runs": [{"name": run.name, "config": to_dict(run.config)} for run in self.runs],
            }
            self.checkpointer.save(train_state, simulator, metadata)
        self.saved_iteration = int(train_state.iteration[0])

    def run(self, progress: bool = True) -> TrainResult:
        config, env, runs = self.config, self.env, self.runs
        total = config.total_iterations()
        train_state, env_state = self.train_state, self.env_state
        start = int(host_replicated(train_state.iteration)[0])
        if start >= total:
            raise ConfigError(f"the run is at iteration {start} already; ask for more with --iterations")

        pinned = None if config.ppo.normalize_commands else PinnedFeatures(*env.command_masks())
        t0 = time.perf_counter()
        iteration = compile_train_iteration(
            env.env_step, config.ppo, self.mesh, train_state, env_state, pinned
        )
        compile_s = time.perf_counter() - t0
        samples = config.num_envs * config.ppo.num_steps  # per run
        logs = [_RunLog(run.run_dir, start, active=self.is_main) for run in runs]
        bar = tqdm(
            total=total, initial=start, unit="it", disable=not (progress and self.is_main), dynamic_ncols=True
        )
        time_limit_s = math.inf if config.max_minutes is None else 60.0 * config.max_minutes
        last: list[dict[str, float]] = [{} for _ in runs]
        finished_return = [math.nan] * len(runs)  # of the latest iteration in which episodes ended
        iteration_s: list[float] = []
        iteration_end: list[float] = []
        penalty_share = [1.0] * len(runs)  # each run's share of Eq. 12's scale until its ramp moves it

        def say(line: str) -> None:
            """A line above the progress bar (process 0 alone)."""
            if self.is_main:
                bar.write(line)

        try:
            for it in range(start, total):
                for r, run in enumerate(runs):
                    fraction = noise_penalty_fraction(it + 1, run.config.env.noise_penalty)
                    if fraction != penalty_share[r]:
                        env.set_noise_penalty_fraction(fraction, run=r)
                        penalty_share[r] = fraction
                t0 = time.perf_counter()
                new_state, env_state, metrics = iteration(train_state, env_state)
                metrics = host_replicated(metrics)
                elapsed = time.perf_counter() - t0
                diverged = [
                    run.name for r, run in enumerate(runs) if not np.isfinite(float(metrics["loss"][r]))
                ]
                if diverged:
                    saved = (
                        "no checkpoint was written: start again in another --out"
                        if self.saved_iteration is None
                        else f"the checkpoint of iteration {self.saved_iteration} is intact"
                    )
                    raise SimulationError(
                        f"the PPO loss of {', '.join(diverged)} became non-finite at iteration {it + 1} "
                        f"({saved}); check what can make training diverge: --ppo.learning-rate, "
                        "--ppo.gamma, --ppo.max-grad-norm, --env.sim.timestep and the reward scales"
                    )
                train_state = new_state
                iteration_s.append(elapsed)
                iteration_end.append(time.time())
                invocation_s = sum(iteration_s)
                train_s = self.train_seconds + invocation_s
                done = it + 1
                env_steps = host_replicated(train_state.env_steps)
                # Process 0's clock decides, so that every process stops after the same iteration.
                out_of_time = config.max_minutes is not None and agree(invocation_s >= time_limit_s)
                statuses = []
                for r, run in enumerate(runs):
                    scalars = summarize({k: v[r] for k, v in metrics.items()}, samples, env.control_dt)
                    last[r] = scalars
                    if scalars["episode/overflow_resets"] > 0:
                        bits = int(np.asarray(metrics["info_max"][r])[INFO_FIELDS.index("overflow")])
                        say(
                            f"[{done}] {run.name}: {scalars['episode/overflow_resets']:.0f} world(s) reset "
                            "after " + overflow_message(bits, config.env)
                        )
                    scalars["perf/env_steps_per_s"] = samples / elapsed
                    scalars["command/k_level"] = self.k_levels[r]
                    scalars["reward/noise_penalty_fraction"] = penalty_share[r]
                    # The metrics are reduced over every process, so each takes the same decision;
                    # process 0's is used all the same, so that the processes' K ranges cannot part.
                    k_level = agree_float(
                        next_k_level(
                            self.k_levels[r],
                            scalars["command/tracking_vx_upper_k"],
                            scalars["episode/falls"],
                            scalars["episode/count"],
                            run.config.env.noise_penalty,
                        )
                    )
                    if k_level != self.k_levels[r]:
                        self.k_levels[r] = k_level
                        env.set_k_level(k_level, run=r)
                    if scalars["episode/count"]:
                        finished_return[r] = scalars["episode/return"]
                    touchdown = [scalars[f"feet/touchdown_velocity_{side}"] for side in ("left", "right")]
                    shown_return = (
                        "none ended yet" if math.isnan(finished_return[r]) else f"{finished_return[r]:.2f}"
                    )
                    status = (
                        f"return {shown_return} | falls {scalars['episode/falls']:.0f} | "
                        f"td {touchdown_text(touchdown)} | "
                        f"K {scalars['command/k_mean']:.2f} (level {scalars['command/k_level']:.2f})"
                    )
                    statuses.append(status)
                    logs[r].iteration(done, int(env_steps[r]), train_s, scalars)
                    if done % config.log_every == 0 or done == total or out_of_time:
                        terms = " ".join(f"{n}={scalars[f'reward/{n}']:+.4f}" for n in REWARD_TERMS)
                        say(
                            f"[{done}] {run.name} | {train_s:.0f} s | {samples / elapsed:,.0f} steps/s | "
                            f"{status} | {k_bins_text(scalars)} | {terms}"
                        )
                bar.set_postfix_str(
                    f"{len(runs) * samples / elapsed:,.0f} steps/s | "
                    + " | ".join(
                        f"{run.name}: {s.split(' | ')[0]}" for run, s in zip(runs, statuses, strict=True)
                    ),
                    refresh=False,
                )
                bar.update()
                if done % config.checkpoint_every == 0 or done == total or out_of_time:
                    self._save(train_state, train_s)
                if out_of_time:
                    say(f"stopping at iteration {done}: --max-minutes {config.max_minutes} reached")
                    break
        finally:
            bar.close()
            for log in logs:
                log.close()
        end_iteration = int(host_replicated(train_state.iteration)[0])
        end_steps = int(host_replicated(train_state.env_steps)[0])
        train_s = sum(iteration_s)
        if self.is_main:
            session = {
                "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                "device": jax.devices()[0].device_kind,
                "num_processes": jax.process_count(),
                "num_envs": config.num_envs,
                "batch": [run.name for run in runs],
                "start_iteration": start,
                "end_iteration": end_iteration,
                "env_steps": end_steps,
                "compile_s": round(compile_s, 2),
                "train_s": round(train_s, 2),
                "wall_s": round(time.perf_counter() - self.started, 2),
            }
            for run in runs:
                sessions_path = run.run_dir / SESSIONS_FILE
                _write_jsonl(sessions_path, [*read_jsonl(sessions_path), session])
            if config.export:
                for run in runs:
                    export_run(run.run_dir, env)
        return TrainResult(
            run_dirs=[run.run_dir for run in runs],
            iteration=end_iteration,
            env_steps=end_steps,
            compile_s=compile_s,
            train_s=train_s,
            steps_per_s=len(runs) * samples * len(iteration_s) / train_s if train_s else math.nan,
            iteration_s=iteration_s,
            iteration_end=iteration_end,
            last=last,
        )
