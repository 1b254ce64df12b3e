"""Every script refuses bad input before it writes: one ``error:`` line on stderr, exit status 2, no
traceback, and no file or folder created (issue 20).

Each case runs a script in a fresh temporary folder that holds the files the case names (``@name``
tokens, built by :data:`FIXTURES` and, from an untrained format-2 policy written once per session, by
:data:`POLICY_FIXTURES`) and compares the folder's tree before and after. The cases run ahead of their
tests, as many at a time as there are cores (:func:`outcomes`): each is still its own process.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import math
import os
import pathlib
import shutil
import socket
import subprocess
from collections.abc import Callable
from typing import Any

import numpy as np
import onnx
import pytest
from onnx import numpy_helper
from script_runs import ROOT, SCRIPTS, contents, run
from unitree_folder import SYNTHETIC_OBSERVATION_SIZE, synthetic_deploy_yaml, write_unitree_folder

from configs.serialize import to_dict
from configs.train import TrainConfig
from qw_warp.robot.g1_dds import is_loopback

POLICY = ROOT / "policies" / "quiet"


def _config(change: Callable[[dict[str, Any]], object] = lambda data: None) -> str:
    """A run's ``config.json`` (CPU, 8 worlds), changed in place by ``change``."""
    data = to_dict(TrainConfig(device="cpu", num_envs=8))
    change(data)
    return json.dumps(data)


def _run_folder(
    tmp: pathlib.Path,
    config: str | bytes | None = None,
    checkpoint: bool = True,
    policy: Callable[[pathlib.Path], object] | None = None,
) -> pathlib.Path:
    """A folder that looks like a finished run: ``config.json`` (a folder when ``config`` is None),
    ``checkpoints/1/`` and the shipped quiet policy, then ``policy(folder)`` to spoil it."""
    folder = tmp / "run"
    folder.mkdir()
    if config is None:
        (folder / "config.json").mkdir()
    elif isinstance(config, bytes):
        (folder / "config.json").write_bytes(config)
    else:
        (folder / "config.json").write_text(config)
    if checkpoint:
        (folder / "checkpoints" / "1").mkdir(parents=True)
        (folder / "checkpoints" / "1" / "checksums.json").write_text("{}")  # a checkpoint whose save ended
    for name in ("policy.onnx", "policy.json"):
        shutil.copyfile(POLICY / name, folder / name)
    if policy is not None:
        policy(folder)
    return folder


def _batch_folder(tmp: pathlib.Path) -> pathlib.Path:
    """A folder that looks like a batch of two runs (``train_warp.py --runs quiet:0 baseline:0``):
    ``batch.json``, the batch's ``checkpoints/1/`` and a run folder with ``config.json`` per run."""
    folder = tmp / "batch"
    (folder / "checkpoints" / "1").mkdir(parents=True)
    names = ["quiet_s0", "baseline_s0"]
    (folder / "batch.json").write_text(json.dumps({"format": "qw-warp batch 1", "runs": names}))
    for name in names:
        (folder / name).mkdir()
        (folder / name / "config.json").write_text(_config(_set(("config",), name.split("_s")[0])))
    return folder


def _set(path: tuple[str, ...], value: object) -> Callable[[dict[str, Any]], None]:
    def change(data: dict[str, Any]) -> None:
        for key in path[:-1]:
            data = data[key]
        data[path[-1]] = value

    return change


def _policy_json(change: Callable[[dict[str, Any]], object]) -> Callable[[pathlib.Path], None]:
    def spoil(folder: pathlib.Path) -> None:
        metadata = json.loads((folder / "policy.json").read_text())
        change(metadata)
        (folder / "policy.json").write_text(json.dumps(metadata))

    return spoil


def _file(name: str, content: str) -> Callable[[pathlib.Path], pathlib.Path]:
    def make(tmp: pathlib.Path) -> pathlib.Path:
        (tmp / name).write_text(content)
        return tmp / name

    return make


def _empty_folder(tmp: pathlib.Path) -> pathlib.Path:
    (tmp / "empty").mkdir()
    return tmp / "empty"


def _unitree(
    name: str, deploy_yaml: str | None = None, inputs: int = SYNTHETIC_OBSERVATION_SIZE, onnx: bool = True
) -> Callable[[pathlib.Path], pathlib.Path]:
    """A synthetic unitree_rl_lab folder ``name`` (``tests/unitree_folder.py``), spoilt by a
    ``deploy_yaml`` of its own, an ONNX input of ``inputs`` values or no ONNX file."""

    def make(tmp: pathlib.Path) -> pathlib.Path:
        folder = tmp / name
        if not folder.exists():  # a case may name the same folder twice
            write_unitree_folder(folder, deploy_yaml, inputs)
            if not onnx:
                (folder / "exported" / "policy.onnx").unlink()
        return folder

    return make


def _fifo(tmp: pathlib.Path) -> pathlib.Path:
    os.mkfifo(tmp / "fifo")
    return tmp / "fifo"


def _socket(tmp: pathlib.Path) -> pathlib.Path:
    """A socket file (bound by a process that is gone: the file stays)."""
    with socket.socket(socket.AF_UNIX) as server:
        server.bind(str(tmp / "socket"))
    return tmp / "socket"


def _symlink(name: str, target: str) -> Callable[[pathlib.Path], pathlib.Path]:
    def make(tmp: pathlib.Path) -> pathlib.Path:
        os.symlink(target, tmp / name)
        if target == "loop-b":
            os.symlink(name, tmp / "loop-b")
        return tmp / name

    return make


HEIGHT_SCAN = "  height_scan:\n    params: {}\n    clip: null\n    scale: [1.0]\n    history_length: 1\n"
"""An observation term of Isaac Lab that Unitree's deploy code does not register."""


def _shipped(tmp: pathlib.Path) -> pathlib.Path:
    """A copy of the shipped quiet policy folder, model card and all."""
    shutil.copytree(POLICY, tmp / "shipped")
    return tmp / "shipped"


def _not_a_run(tmp: pathlib.Path) -> pathlib.Path:
    """A folder holding something that is not a training run."""
    (tmp / "notes").mkdir()
    (tmp / "notes" / "todo.txt").write_text("keep me")
    return tmp / "notes"


def _report(main: object) -> Callable[[pathlib.Path], pathlib.Path]:
    """An evaluate.py ``report.json`` whose ``main`` (the settings play_mujoco compares with) is ``main``."""
    return _file("report.json", json.dumps({"protocol": {}, "main": main}))


def _eleven_actions(declared: bool) -> Callable[[pathlib.Path], None]:
    """``policy.onnx`` with an actor that computes 11 actions, declared as 11 (``declared``) or still
    as 12."""

    def spoil(folder: pathlib.Path) -> None:
        model = onnx.load(str(folder / "policy.onnx"))
        for tensor in model.graph.initializer:
            if tensor.name in ("actor.output.kernel", "actor.output.bias"):
                cut = numpy_helper.to_array(tensor)[..., :11]
                tensor.CopyFrom(numpy_helper.from_array(np.ascontiguousarray(cut), tensor.name))
        if declared:
            actions = next(o for o in model.graph.output if o.name == "actions")
            actions.type.tensor_type.shape.dim[1].dim_value = 11
        onnx.save(model, str(folder / "policy.onnx"))

    return spoil


def _diverging(folder: pathlib.Path) -> None:
    """A policy that passes every check but whose simulation diverges: its env_config's PD gains a
    million times stiffer (and effort limits out of the way), policy.json derived from that config."""
    from configs.env import EnvConfig
    from configs.serialize import from_dict
    from qw_warp.sim.metadata import deployment_metadata
    from qw_warp.sim.model import build_model

    metadata = json.loads((folder / "policy.json").read_text())
    config = from_dict(EnvConfig, metadata["env_config"])
    gains = tuple(dataclasses.replace(g, kp=g.kp * 1e6, effort_limit=1e9) for g in config.robot.gains)
    config = dataclasses.replace(config, robot=dataclasses.replace(config.robot, gains=gains))
    derived = deployment_metadata(config, *build_model(config))
    (folder / "policy.json").write_text(json.dumps({**metadata, **derived}))


ISSUE_41_POLICIES: dict[str, Callable[[pathlib.Path], None]] = {
    "11-actions": _eleven_actions(declared=True),
    "computes-11": _eleven_actions(declared=False),
    "11-joints": _policy_json(lambda m: m.update(joint_names=m["joint_names"][:11])),
    "nan-pose": _policy_json(lambda m: m["standing_pose"].__setitem__(3, math.nan)),
    "nan-kp": _policy_json(lambda m: m["pd_gains"][3].__setitem__("kp", math.nan)),
    "no-scales": _policy_json(lambda m: m.pop("observation_scales")),
    "rate-0": _policy_json(lambda m: m.update(control_rate_hz=0)),
}
"""The policy folders of issue 41 that went wrong, as spoilers of a copy of a policy."""
ISSUE_41_MESSAGES = {
    "11-actions": "policy.onnx: expected an output actions [batch, 12]",
    "computes-11": "policy.onnx computes actions of shape [1, 11]",
    "11-joints": "joint_names must hold 12 entries, got 11",
    "nan-pose": "standing_pose[3] must be a finite number, got nan",
    "nan-kp": "pd_gains[3].kp must be a finite number, got nan",
    "no-scales": "it has no observation_scales",
    "rate-0": "control_rate_hz must be > 0, got 0",
}

FIXTURES: dict[str, Callable[[pathlib.Path], pathlib.Path]] = {
    "run": lambda tmp: _run_folder(tmp, _config()),
    "batch": _batch_folder,
    "run-config-folder": lambda tmp: _run_folder(tmp, None),
    "run-config-broken": lambda tmp: _run_folder(tmp, '{"num_envs": 8,'),
    "run-config-binary": lambda tmp: _run_folder(tmp, b"\x89PNG\r\n\x1a\n\xff\xfe"),
    "run-config-list": lambda tmp: _run_folder(tmp, "[1, 2, 3]"),
    "run-config-unknown": lambda tmp: _run_folder(tmp, _config(_set(("ppo", "loudness"), 1.0))),
    "run-config-nan": lambda tmp: _run_folder(tmp, _config(_set(("ppo", "learning_rate"), math.nan))),
    "run-config-type": lambda tmp: _run_folder(tmp, _config(_set(("num_envs",), "many"))),
    "run-config-tuple": lambda tmp: _run_folder(tmp, _config(_set(("env", "commands", "vx"), 3))),
    "run-config-range": lambda tmp: _run_folder(tmp, _config(_set(("env", "noise_penalty", "k_max"), 2.0))),
    "run-no-checkpoint": lambda tmp: _run_folder(tmp, _config(), checkpoint=False),
    "run-not-exported": lambda tmp: _run_folder(
        tmp, _config(), policy=lambda folder: (folder / "policy.onnx").unlink()
    ),
    "run-policy-broken": lambda tmp: _run_folder(
        tmp, _config(), policy=lambda folder: (folder / "policy.json").write_text("{")
    ),
    "run-policy-joints": lambda tmp: _run_folder(
        tmp, _config(), policy=_policy_json(lambda m: m.update(joint_names=m["joint_names"][:11]))
    ),
    "run-policy-keys": lambda tmp: _run_folder(
        tmp, _config(), policy=_policy_json(lambda m: m.pop("history_length"))
    ),
    "run-policy-onnx": lambda tmp: _run_folder(
        tmp, _config(), policy=lambda folder: (folder / "policy.onnx").write_bytes(b"\x08\x07garbage")
    ),
    "file": _file("file.txt", "a file, not a folder"),
    "json-broken": _file("broken.json", '{"vx_0.4": '),
    "json-list": _file("list.json", "[1, 2]"),
    "json-object": _file("object.json", '{"rows": []}'),
    "empty": _empty_folder,
    "report-other": _report({"baseline": {}}),
    "report-main-list": _report(["quiet K=1"]),
    "report-entry-empty": _report({"quiet K=1": {"falls": 0}}),
    "remote-key": _file("remote.json", '[{"t": 0.5, "keys": ["Z"]}]'),
    "remote-unordered": _file("remote.json", '[{"t": 2.0}, {"t": 1.0}]'),
    "remote-stick": _file("remote.json", '[{"t": 0.0, "ly": 2}]'),
    "remote-field": _file("remote.json", '[{"t": 0.0, "vx": 0.4}]'),
    "unitree": _unitree("unitree"),
    "unitree-quiet": _unitree("quiet-g1"),
    "unitree-no-onnx": _unitree("unitree-no-onnx", onnx=False),
    "unitree-onnx-size": _unitree("unitree-onnx-size", inputs=SYNTHETIC_OBSERVATION_SIZE - 29),
    "unitree-joint": _unitree("unitree-joint", synthetic_deploy_yaml(joint_names="[.*, left_hand_joint]")),
    "unitree-term": _unitree("unitree-term", synthetic_deploy_yaml(extra_term=HEIGHT_SCAN)),
    "unitree-action": _unitree("unitree-action", synthetic_deploy_yaml(action_term="JointVelocityAction")),
    "unitree-not-yaml": _unitree("unitree-not-yaml", "joint_ids_map: [0, 1\nstep_dt: 0.02\n"),
    "unitree-tag": _unitree(
        "unitree-tag",
        synthetic_deploy_yaml().replace(
            "python/object/apply:builtins.slice", "python/object/apply:os.system"
        ),
    ),
    "fifo": _fifo,
    "socket": _socket,
    "dangling": _symlink("dangling", "nowhere"),
    "loop": _symlink("loop-a", "loop-b"),
    "shipped": _shipped,
    "not-a-run": _not_a_run,
    **{
        f"run-{name}": lambda tmp, spoil=spoil: _run_folder(tmp, _config(), policy=spoil)
        for name, spoil in ISSUE_41_POLICIES.items()
    },
}
"""``@name`` -> how to build it in the case's folder (``@name/rest`` names a path below it)."""


def _truncate(name: str) -> Callable[[pathlib.Path], None]:
    def spoil(folder: pathlib.Path) -> None:
        data = (folder / name).read_bytes()
        (folder / name).write_bytes(data[: len(data) // 2])

    return spoil


POLICY_FIXTURES: dict[str, Callable[[pathlib.Path], object]] = {
    "policy": lambda folder: None,
    "policy-no-onnx": lambda folder: (folder / "policy.onnx").unlink(),
    "policy-json-broken": lambda folder: (folder / "policy.json").write_text("{not json"),
    "policy-json-list": lambda folder: (folder / "policy.json").write_text("[1, 2]"),
    "policy-keys": _policy_json(lambda m: m.pop("history_length")),
    "policy-joints": _policy_json(lambda m: m.update(joint_names=m["joint_names"][:10])),
    "policy-history": _policy_json(lambda m: m.update(history_length=m["history_length"] - 1)),
    "policy-no-env-config": _policy_json(lambda m: m.pop("env_config")),
    "policy-env-config-unknown": _policy_json(lambda m: m["env_config"].update(loudness=1.0)),
    "policy-onnx-truncated": _truncate("policy.onnx"),
    "policy-no-ranges": _policy_json(lambda m: [entry.pop("joint_range") for entry in m["pd_gains"]]),
    "policy-card": lambda folder: shutil.copy(POLICY / "MODEL_CARD.md", folder / "MODEL_CARD.md"),
    **{f"policy-{name}": spoil for name, spoil in ISSUE_41_POLICIES.items()},
    "policy-diverges": _diverging,
}
"""``@name`` -> how to spoil a copy of the untrained policy, made as the folder ``name`` in the case's
folder."""

# Small runs, so that an input that is not refused ends soon (and fails the test by what it wrote).
TRAIN_DEFAULTS = ("--device", "cpu", "--num-envs", "8", "--iterations", "1")  # out: runs/<config>-<stamp>
BENCH_ENV_DEFAULTS = ("--device", "cpu", "--num-envs", "2", "--rollout-steps", "2", "--repeats", "1")
BENCH_TRAIN_DEFAULTS = ("--device", "cpu", "--num-envs", "2", "--iterations", "1")
BENCH_SCALING_DEFAULTS = ("--device", "cpu", "--num-gpus", "1", "--envs-per-gpu", "2", "--iterations", "1")
EVALUATE_DEFAULTS = ("--quick", "--no-mujoco", "--episodes", "1", "--duration-s", "0.1", "--warmup-s", "0")
PLAY_DEFAULTS = ("--seconds", "0.1", "--warmup-s", "0", "--episodes", "1")  # out: none, or --out/--video
# The viewer writes nothing; a slipped input serves a page for 0.1 s and fails by its exit status.
VIEWER_DEFAULTS = ("--viewer", "web", "--duration-s", "0.1", "--no-open-browser")
BENCH_PLAY_DEFAULTS = ("--seconds", "0.1", "--warmup-s", "0", "--no-browser")  # out: none, or --out
ROLLOUT_DEFAULTS = (
    "--episodes",
    "1",
    "--seconds",
    "0.1",
    "--warmup-s",
    "0",
    "--num-envs",
    "1",
    "--steps",
    "1",
)
BENCH_PHYSICS_DEFAULTS = (
    *("--device", "cpu", "--num-envs", "1", "--warmup-steps", "1", "--window-steps", "1", "--repeats", "1"),
    *("--settings", "old", "--states", "walk"),
)
TRAIN_CASES = [
    (["--ppo.learning-rate", "nan"], "--ppo.learning-rate must be a finite number > 0, got nan"),
    (["--ppo.learning-rate", "-1e-3"], "--ppo.learning-rate must be a finite number > 0, got -0.001"),
    (["--env.sim.timestep", "-0.005"], "--env.sim.timestep must be a finite number > 0"),
    (["--ppo.gamma", "nan"], "--ppo.gamma must be a finite number in [0, 1], got nan"),
    (["--ppo.num-steps", "0"], "--ppo.num-steps must be an integer >= 1, got 0"),
    (["--ppo.num-minibatches", "5"], "--ppo.num-minibatches 5 must divide --ppo.num-steps 24"),
    (["--env.sim.substeps", "2.5"], "--env.sim.substeps"),
    (["--env.commands.vx", "1.0", "-1.0"], "--env.commands.vx must have LOW <= HIGH"),
    (["--env.noise-penalty.k-fixed", "1.5"], "--env.noise-penalty.k-fixed must be a finite number in [0, 1]"),
    (["--num-envs", "0"], "--num-envs must be an integer >= 1, got 0"),
    (["--iterations", "0"], "--iterations must be an integer >= 1, got 0"),
    (["--max-minutes", "0"], "--max-minutes must be a finite number > 0 or None, got 0.0"),
    (["--num-envs", "abc"], "--num-envs: invalid literal for int()"),
    (["--device", "tpu"], "unknown --device 'tpu'"),
    (["--config", "loud"], "unknown --config 'loud'"),
    (["--env.rewards.loudness", "1"], "unknown option(s) --env.rewards.loudness"),
    (["--out", "@file"], "exists and is not a folder"),
    (["--out", "@file/run"], "is a file, not a folder"),
    (["--out", "/proc/qw-warp-run"], "/proc is not writable"),
    (["--out", "@run"], "already holds a run"),
    (["--runs", "quiet:0", "quiet:0"], "--runs names quiet_s0 more than once"),
    (["--runs", "quiet:0", "q=baseline:1", "q=ablation:2"], "--runs names q more than once"),
    (["--runs", "loud:0"], "unknown variant 'loud'"),
    (["--runs", "quiet:-1"], "the seed must be a non-negative integer, got '-1'"),
    (["--runs", "quiet:1.5"], "the seed must be a non-negative integer, got '1.5'"),
    (["--runs", "quiet"], "is not [NAME=]VARIANT:SEED[:ramp=N]"),
    (["--runs", "quiet:0:ramp=-5"], "ramp must be a non-negative integer of iterations, got '-5'"),
    (["--runs", "quiet:0:ppo.gamma=0.9"], "sets 'ppo.gamma', which every run of a batch shares"),
    (
        ["--runs", "quiet:0", "baseline:0", "--seed", "3"],
        "--runs names each run's variant and seed; drop --seed",
    ),
    (["--runs", "quiet:0", "--config", "baseline"], "drop --config"),
    (["--runs", "quiet:0", "baseline:0", "--out", "@batch"], "already holds a run"),
    (["--num-envs", "200000000"], "GiB of cpu memory"),
    (
        ["--runs", "quiet:0", "baseline:0", "--num-envs", "100000000"],
        "2 run(s) x 100000000 worlds need about",
    ),
    (["--out", "@shipped"], "--out shipped holds a shipped policy (policy.json, policy.onnx, MODEL_CARD.md)"),
    (["--out", "@not-a-run"], "--out notes holds todo.txt, which is no training run"),
    (["--out", "@dangling"], "--out dangling: dangling is a dangling symlink"),
    (["--out", "@loop"], "--out loop-a: loop-a is a symlink loop"),
]
RESUME_CASES = [
    (["--resume"], "--resume needs --out RUN_DIR"),
    (["--resume", "--out", "missing"], "missing is not a training run folder"),
    (["--resume", "--out", "@run-config-broken"], "run/config.json"),
    (["--resume", "--out", "@run-config-range"], "--env.noise-penalty.k-max must be"),
    (["--resume", "--out", "@run-no-checkpoint"], "has no checkpoint"),
    (
        ["--resume", "--out", "@batch", "--runs", "quiet:0", "ablation:0"],
        "differs from the runs of the batch",
    ),
    (["--resume", "--out", "@run", "--runs", "quiet:0"], "holds one run, not a batch"),
    (
        ["--resume", "--out", "@run", "--ppo.learning-rate", "5e-4", "--num-envs", "16", "--device", "cuda"],
        "cannot honour --ppo.learning-rate, --num-envs, --device (only",
    ),
]
EXPORT_CASES = [
    ([], "Missing from"),
    (["missing"], "RUN_DIR missing is not a training run folder"),
    (["@file"], "is not a training run folder"),
    (["@empty"], "is not a training run folder"),
    (["@run-config-folder"], "is not a training run folder"),
    (["@run-config-broken"], "run config run/config.json"),
    (["@run-config-binary"], "codec can't decode"),
    (["@run-config-list"], "expected an object"),
    (["@run-config-unknown"], "unknown field(s) loudness"),
    (["@run-config-nan"], "--ppo.learning-rate must be a finite number > 0, got nan"),
    (["@run-config-type"], "--num-envs must be an integer >= 1, got 'many'"),
    (["@run-config-tuple"], "expected a list"),
    (["@run-config-range"], "--env.noise-penalty.k-max must be a finite number in [0, 1], got 2.0"),
    (["@run-no-checkpoint"], "has no checkpoint"),
    (["@batch"], "is a batch of 2 runs, not one run: name one of its runs"),
    (["@run", "second"], "unknown option(s) second"),
    (["@run", "--fast"], "unknown option(s) --fast"),
]
RESUME_LENGTH_CASES = [  # --iterations not appended: these ask for no more than the run has
    (["--resume", "--out", "@run", "--iterations", "1"], "--out run is at iteration 1 already"),
]
SHIP_CASES = [
    (["@run"], "Missing from"),
    (["missing", "dest"], "RUN_DIR missing is not a training run folder"),
    (["@run-config-broken", "dest"], "run/config.json"),
    (["@run-not-exported", "dest"], "has no policy.onnx"),
    (["@run-policy-broken", "dest"], "run/policy.json"),
    (["@run-policy-joints", "dest"], "joint_names must hold 12 entries, got 11"),
    (["@run-policy-keys", "dest"], "it has no history_length"),
    (["@run-policy-onnx", "dest"], "is not a valid ONNX model"),
    (["@run", "dest", "--report", "missing.json"], "--report missing.json"),
    (["@run", "dest", "--report", "@json-broken"], "--report broken.json"),
    (["@run", "dest", "--report", "@json-object"], "is not a report.json of scripts/evaluate.py"),
    (["@run", "dest", "--report", "@json-list"], "holds a JSON list, not an object"),
    (["@run", "dest", "--report", "@empty"], "--report empty"),
    (["@run", "@file"], "DEST file.txt exists and is not a folder"),
    (["@run", "@file/dest"], "is a file, not a folder"),
    (["@run", "/proc/qw-warp-ship"], "/proc is not writable"),
    (["@run", "dest", "--force"], "unknown option(s) --force"),
    (
        ["@run", "dest", "--report", "@report-other"],
        "holds no evaluation of variant 'quiet' (its settings: baseline)",
    ),
    (["@run", "dest", "--report", "@report-main-list"], "main must be an object of settings, got list"),
    (["@run", "dest", "--report", "@report-entry-empty"], "its quiet settings lack what a card quotes"),
]
BENCH_ENV_CASES = [
    (["--num-envs", "0"], "--num-envs[0] must be an integer >= 1, got 0"),
    (["--num-envs", "8", "-4"], "--num-envs[1] must be an integer >= 1, got -4"),
    (["--num-envs", "abc"], "--num-envs"),
    (["--num-envs"], "--num-envs"),
    (["--rollout-steps", "0"], "--rollout-steps must be an integer >= 1, got 0"),
    (["--repeats", "-1"], "--repeats must be an integer >= 1, got -1"),
    (["--repeats", "nan"], "--repeats"),
    (["--device", "tpu"], "invalid choice 'tpu'"),
    (["--config", "loud"], "invalid choice 'loud'"),
    (["--out", "@empty"], "--out empty is a folder, not a file"),
    (["--out", "missing/bench.json"], "does not exist"),
    (["--out", "@file/bench.json"], "file.txt is a regular file, not a folder"),
    (["--out", "/proc/qw-warp-bench.json"], "/proc is not writable"),
    (["--fast"], "unknown option(s) --fast"),
    (["extra"], "unknown option(s) extra"),
    (["--setting", "loud"], "setting 'loud': unknown preset 'loud'"),
    (["--setting", "new:njmax=0"], "setting 'new:njmax=0': njmax must be an integer >= 1"),
]
BENCH_TRAIN_CASES = [
    (["--num-envs", "0"], "--num-envs[0] must be an integer >= 1, got 0"),
    (["--num-envs", "4", "0"], "--num-envs[1] must be an integer >= 1, got 0"),
    (["--num-envs", "four"], "--num-envs"),
    (["--iterations", "0"], "--iterations must be an integer >= 1, got 0"),
    (["--iterations", "nan"], "--iterations"),
    (["--graph-modes", "cuda_graph"], "invalid choice 'cuda_graph'"),
    (["--graph-modes", "warp", "warp"], "--graph-modes must not repeat an entry"),
    (["--rollouts", "unrolled"], "invalid choice 'unrolled'"),
    (["--rollouts"], "--rollouts"),
    (["--matmul-precision", "ultra"], "invalid choice 'ultra'"),
    (["--device", "tpu"], "invalid choice 'tpu'"),
    (["--out", "@empty"], "is a folder, not a file"),
    (["--out", "missing/train.json"], "does not exist"),
    (["--out", "/proc/qw-warp-train.json"], "/proc is not writable"),
    (["--slow"], "unknown option(s) --slow"),
    (["--settings", "old", "fast"], "setting 'fast': unknown preset 'fast'"),
    (["--settings", "new:cone=round"], "setting 'new:cone=round': cone must be one of"),
    (["--settings", "old", "old"], "--settings must not repeat an entry"),
    (["--settings"], "--settings"),
]
BENCH_SCALING_CASES = [
    (["--num-gpus", "0"], "--num-gpus[0] must be an integer >= 1, got 0"),
    (["--num-gpus", "1", "-2"], "--num-gpus[1] must be an integer >= 1, got -2"),
    (["--num-gpus", "two"], "--num-gpus"),
    (["--num-gpus"], "--num-gpus"),
    (["--envs-per-gpu", "0"], "--envs-per-gpu must be an integer >= 1, got 0"),
    (["--envs-per-gpu", "1e3"], "--envs-per-gpu"),
    (["--iterations", "-6"], "--iterations must be an integer >= 1, got -6"),
    (["--device", "tpu"], "invalid choice 'tpu'"),
    (["--config", "loud"], "invalid choice 'loud'"),
    (["--out", "@empty"], "is a folder, not a file"),
    (["--out", "missing/scaling.json"], "does not exist"),
    (["--out", "@file/scaling.json"], "file.txt is a regular file, not a folder"),
    (["--out", "/proc/qw-warp-scaling.json"], "/proc is not writable"),
    (["--gpus", "2"], "unknown option(s) --gpus 2"),
    (["extra"], "unknown option(s) extra"),
]
EVALUATE_CASES = [  # out: eval_report/ (the default --out)
    ([], "give at least one policy folder"),
    (["missing"], "POLICY missing is not a folder"),
    (["@file"], "POLICY file.txt is not a folder"),
    (["@empty"], "POLICY empty has neither policy.json (a qw-warp policy"),
    (["@policy-json-broken"], "POLICY policy-json-broken/policy.json"),
    (["@policy-keys"], "it has no history_length"),
    (["@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["@policy-onnx-truncated"], "policy-onnx-truncated/policy.onnx is not a valid ONNX model"),
    (["@policy-no-env-config"], "policy.json: it has no env_config"),
    (["@policy", "@policy"], "are both variant 'quiet' with training seed 0"),
    (["@unitree-no-onnx"], "has params/deploy.yaml but no exported/policy.onnx"),
    (
        ["@unitree-onnx-size"],
        f"expected one input obs [batch, {SYNTHETIC_OBSERVATION_SIZE}] (the observation deploy.yaml",
    ),
    (["@unitree-joint"], "joint_names: 'left_hand_joint' names no joint of the G1 model"),
    (["@unitree-term"], "unknown observation term(s) height_scan"),
    (["@unitree-action"], "unknown action term(s) JointVelocityAction"),
    (["@unitree-not-yaml"], "unitree-not-yaml/params/deploy.yaml is not YAML"),
    (["@unitree-tag"], "uses the YAML tag 'tag:yaml.org,2002:python/object/apply:os.system'"),
    (["@unitree", "@unitree"], "are both unitree_rl_lab folders named 'unitree'"),
    (["@unitree-quiet"], "must not begin with quiet, baseline, ablation"),
    (
        ["@policy", "@unitree", "--randomize"],
        "POLICY unitree is a unitree_rl_lab policy, which walks in C MuJoCo",
    ),
    (["@policy", "--episodes", "0"], "--episodes must be an integer in [1, 100000], got 0"),
    (["@policy", "--sweep-episodes", "1.5"], "--sweep-episodes"),
    (["@policy", "--push-trials", "-2"], "--push-trials must be an integer in [1, 100000], got -2"),
    (["@policy", "--duration-s", "nan"], "--duration-s must be a finite number in (0, 3600], got nan"),
    (["@policy", "--warmup-s", "inf"], "--warmup-s must be a finite number in [0, 600], got inf"),
    (["@policy", "--seed", "-1"], "--seed must be an integer in [0, 2.14748e+09], got -1"),
    (
        ["@policy", "--no-quick", "--duration-s", "1"],
        "the push settings need --warmup-s + --duration-s >= 4.5",
    ),
    (["@policy", "--device", "tpu"], "invalid choice 'tpu'"),
    (["@policy", "--out", "@file"], "--out file.txt exists and is not a folder"),
    (["@policy", "--out", "@file/report"], "is a file, not a folder"),
    (["@policy", "--out", "/proc/qw-warp-eval"], "/proc is not writable"),
    (["@policy", "--fast"], "unknown option(s) --fast"),
]
PLAY_CASES = [
    ([], "Missing from"),
    (["missing"], "POLICY missing is not a folder"),
    (["@policy-no-onnx"], "has no policy.onnx"),
    (["@policy-json-broken"], "POLICY policy-json-broken/policy.json"),
    (["@policy-json-list"], "holds a JSON list, not an object"),
    (["@policy-keys"], "it has no history_length"),
    (["@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["@policy-history"], "expected one input history [batch, 5, 49]"),
    (["@policy-onnx-truncated"], "is not a valid ONNX model"),
    (["@policy-no-env-config"], "policy.json: it has no env_config"),
    (["@policy-env-config-unknown"], "env_config: unknown field(s) loudness"),
    (["@policy", "--k", "nan"], "--k must be a finite number in [0, 1], got nan"),
    (["@policy", "--k", "1.5"], "--k must be a finite number in [0, 1], got 1.5"),
    (["@policy", "--vx", "inf"], "--vx must be a finite number in [-2, 2], got inf"),
    (["@policy", "--height", "nan"], "--height must be a finite number in [0.3, 1], got nan"),
    (["@policy", "--yaw-rate", "fast"], "--yaw-rate"),
    (["@policy", "--seconds", "-1"], "--seconds must be a finite number in (0, 3600], got -1.0"),
    (["@policy", "--warmup-s", "0.1"], "--warmup-s must be a finite number in [0, 0.1), got 0.1"),
    (["@policy", "--episodes", "0"], "--episodes must be an integer in [1, 4096], got 0"),
    (
        ["@policy", "--video-fps", "0", "--video", "walk.gif"],
        "--video-fps must be a finite number in (0, 50]",
    ),
    (["@policy", "--video", "walk.gif", "--video-size", "8", "8"], "--video-size 8 x 8"),
    (["@policy", "--video", "@empty"], "--video empty is a folder, not a file"),
    (["@policy", "--out", "no/such/summary.json"], "does not exist"),
    (["@policy", "--out", "@file/summary.json"], "file.txt is a regular file, not a folder"),
    (["@policy", "--out", "/proc/qw-warp-play.json"], "/proc is not writable"),
    (["@policy", "--report", "@report-other"], "has no 'quiet K=1' (it has: baseline); see --label"),
    (["@policy", "--report", "@report-other", "--vx", "0.3"], "--report compares the report's main setting"),
    (["@policy", "--report", "@report-other", "--stiff"], "--report compares the report's main setting"),
    (["@policy", "--report", "missing.json"], "--report missing.json"),
    (["@policy", "--report", "@json-broken"], "--report broken.json"),
    (["@policy", "--report", "@json-list"], "holds a JSON list, not an object"),
    (["@policy", "--report", "@json-object"], "is not an evaluation report: it has no main"),
    (["@policy", "--report", "@report-main-list"], "main must be an object of settings, got list"),
    (["@policy", "--report", "@report-entry-empty"], "its 'quiet K=1' is not an evaluation summary"),
    (["@policy", "--fast"], "unknown option(s) --fast"),
    (["@unitree-term"], "unknown observation term(s) height_scan"),
    (["@unitree", "--k", "1"], "is a unitree_rl_lab policy, which takes no K command"),
    (["@unitree", "--height", "0.7"], "takes no base-height command"),
    (["@unitree", "--yaw-rate", "0.5"], "--yaw-rate 0.5 is beyond [-0.2, 0.2]"),
    (["@unitree", "--report", "@report-other"], "a unitree_rl_lab policy walks in C MuJoCo only"),
]
VIEWER_CASES = [
    ([], "Missing from"),
    (["missing"], "POLICY missing is not a folder"),
    (["@file"], "POLICY file.txt is not a folder"),
    (["@empty"], "POLICY empty has neither policy.json"),
    (["@policy-json-broken"], "POLICY policy-json-broken/policy.json"),
    (["@policy-onnx-truncated"], "policy-onnx-truncated/policy.onnx is not a valid ONNX model"),
    (["@unitree"], "give it as --compare beside a qw-warp policy"),
    (["@policy", "--compare", "@unitree-joint"], "'left_hand_joint' names no joint of the G1 model"),
    (["@policy", "--compare", "missing"], "--compare missing is not a folder"),
    (["@policy", "--compare", "@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["@policy", "--vx", "5"], "--vx must be a finite number in ["),
    (["@policy", "--vy", "-1"], "--vy must be a finite number in ["),
    (["@policy", "--yaw-rate", "nan"], "--yaw-rate must be a finite number in ["),
    (["@policy", "--height", "0.5"], "(POLICY's command range in policy.json)"),
    (["@policy", "--k", "1.5"], "--k must be a finite number in [0, 1], got 1.5"),
    (["@policy", "--port", "0"], "--port must be an integer in [1, 65535], got 0"),
    (["@policy", "--port", "70000"], "--port must be an integer in [1, 65535], got 70000"),
    (["@policy", "--port", "@busy-port"], "is in use on 127.0.0.1; pick another with --port"),
    (["@policy", "--speed", "2"], "--speed must be one of 1, 0.5, 0.25, 0.1, 0.05, got 2"),
    (["@policy", "--viewer", "vr"], "invalid choice 'vr'"),
    (["@policy", "--duration-s", "0"], "--duration-s must be a finite number in (0,"),
    (["@policy", "--seed", "-1"], "--seed must be an integer in [0, 2.14748e+09], got -1"),
    (["@policy", "--fast"], "unknown option(s) --fast"),
]
BENCH_PLAY_CASES = [
    (["--policy", "missing"], "--policy missing is not a folder"),
    (["--policy", "@file"], "--policy file.txt is not a folder"),
    (["--policy", "@empty"], "--policy empty has no policy.onnx"),
    (["--policy", "@policy-json-broken"], "--policy policy-json-broken/policy.json"),
    (["--policy", "@policy-onnx-truncated"], "is not a valid ONNX model"),
    (["--compare", "@unitree"], "--compare unitree is a unitree_rl_lab policy"),
    (["--compare", "missing"], "--compare missing is not a folder"),
    (["--compare", "@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["--seconds", "0"], "--seconds must be a finite number in (0, 3600], got 0.0"),
    (["--seconds", "nan"], "--seconds must be a finite number in (0, 3600], got nan"),
    (["--warmup-s", "-1"], "--warmup-s must be a finite number in [0, 3600], got -1.0"),
    (["--seed", "-1"], "--seed must be an integer in [0, 2.14748e+09], got -1"),
    (["--window", "100", "100"], "--window 100 100: each side must be 320-4096 pixels"),
    (["--out", "@empty"], "--out empty is a folder, not a file"),
    (["--out", "missing/play.json"], "does not exist"),
    (["--out", "/proc/qw-warp-play.json"], "/proc is not writable"),
    (["--fast"], "unknown option(s) --fast"),
    (["extra"], "unknown option(s) extra"),
]
ROLLOUT_CASES = [  # writes nothing when it runs either: a slipped input fails by its exit status
    (["--episodes", "0"], "--episodes must be an integer in [1, 65536], got 0"),
    (["--episodes", "two"], "--episodes"),
    (["--seconds", "-1"], "--seconds must be a finite number in (0, 3600], got -1.0"),
    (["--seconds", "nan"], "--seconds must be a finite number in (0, 3600], got nan"),
    (["--warmup-s", "0.1"], "--warmup-s must be a finite number in [0, 0.1), got 0.1"),
    (["--vx", "inf"], "--vx must be a finite number in [-2, 2], got inf"),
    (["--k", "nan"], "--k must be a finite number in [0, 1], got nan"),
    (["--k", "1.5"], "--k must be a finite number in [0, 1], got 1.5"),
    (["--actions", "zero", "--num-envs", "0"], "--num-envs must be an integer in [1, 1.04858e+06], got 0"),
    (["--actions", "zero", "--steps", "0"], "--steps must be an integer in [1, 1.67772e+07], got 0"),
    (["--actions", "random", "--action-std", "-1"], "--action-std must be a finite number in [0, 10]"),
    (["--seed", "-3"], "--seed must be an integer in [0, 2.14748e+09], got -3"),
    (["--actions", "none"], "invalid choice 'none'"),
    (["--config", "loud"], "invalid choice 'loud'"),
    (["--device", "tpu"], "invalid choice 'tpu'"),
    (["missing"], "POLICY missing is not a folder"),
    (["@policy-json-broken"], "POLICY policy-json-broken/policy.json"),
    (["@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["@policy-onnx-truncated"], "is not a valid ONNX model"),
    (["@policy-no-env-config"], "policy.json: it has no env_config"),
    (["--fast"], "unknown option(s) --fast"),
]
BENCH_PHYSICS_CASES = [
    (["--num-envs", "0"], "--num-envs[0] must be an integer >= 1, got 0"),
    (["--num-envs", "1", "-2"], "--num-envs[1] must be an integer >= 1, got -2"),
    (["--num-envs", "abc"], "--num-envs"),
    (["--warmup-steps", "-1"], "--warmup-steps must be an integer >= 0, got -1"),
    (["--window-steps", "0"], "--window-steps must be an integer >= 1, got 0"),
    (["--repeats", "0"], "--repeats must be an integer >= 1, got 0"),
    (["--trace-steps", "-1"], "--trace-steps must be an integer >= 0, got -1"),
    (["--random-action-std", "nan"], "--random-action-std must be a finite number >= 0, got nan"),
    (["--recommend-margin", "0.5"], "--recommend-margin must be a finite number >= 1, got 0.5"),
    (["--seed", "-1"], "--seed must be an integer in [0, 4.29497e+09], got -1"),
    (["--settings", "loud"], "setting 'loud': unknown preset 'loud'"),
    (["--settings", "new:cone=round"], "setting 'new:cone=round': cone must be one of"),
    (["--settings", "new:iterations=2.5"], "iterations='2.5' is not a int"),
    (["--settings", "new:nconmax=0"], "setting 'new:nconmax=0': nconmax must be an integer >= 1, got 0"),
    (["--settings", "new:tolerance=nan"], "tolerance must be a finite number >= 0, got nan"),
    (["--settings", "old", "old"], "--settings must not repeat an entry"),
    (["--states", "walk", "walk"], "--states must not repeat an entry"),
    (["--states", "fly"], "invalid choice 'fly'"),
    (["--warmup-setting", "old:njmax=-8"], "njmax must be an integer >= 1, got -8"),
    (["--policy", "missing"], "--policy missing is not a folder"),
    (["--policy", "@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["--policy", "@policy-onnx-truncated"], "is not a valid ONNX model"),
    (["--policy", "@policy-no-env-config"], "policy.json: it has no env_config"),
    (["--out", "@empty"], "--out empty is a folder, not a file"),
    (["--out", "missing/physics.json"], "does not exist"),
    (["--out", "/proc/qw-warp-physics.json"], "/proc is not writable"),
    (["--device", "tpu"], "invalid choice 'tpu'"),
    (["--fast"], "unknown option(s) --fast"),
]
GUARD_CASES = [
    (["--settings", "old"], "--settings needs a reference and at least one setting to compare with it"),
    (["--settings", "old", "old"], "--settings must not repeat an entry"),
    (["--settings", "old", "loud"], "setting 'loud': unknown preset 'loud'"),
    (["--settings", "old", "new:njmax=0"], "setting 'new:njmax=0': njmax must be an integer >= 1, got 0"),
    (["--policy", "missing"], "--policy missing is not a folder"),
    (["--policy", "@policy-onnx-truncated"], "is not a valid ONNX model"),
    (["--policy", "@policy-no-env-config"], "policy.json: it has no env_config"),
    (["--episodes", "1"], "--episodes must be an integer in [2, 100000], got 1"),
    (["--duration-s", "0"], "--duration-s must be a finite number in (0, 3600], got 0.0"),
    (["--tolerance", "0"], "--tolerance must be a finite number in (0, 1], got 0.0"),
    (["--tolerance", "nan"], "--tolerance must be a finite number in (0, 1], got nan"),
    (["--seed", "-1"], "--seed must be an integer in [0, 2.14748e+09], got -1"),
    (["--out", "@empty"], "--out empty is a folder, not a file"),
    (["--out", "missing/guard.json"], "does not exist"),
    (["--device", "tpu"], "invalid choice 'tpu'"),
    (["--fast"], "unknown option(s) --fast"),
]
UPGRADE_CASES = [  # rewrites policy.json (and the card) in place: every case must stop before that
    ([], "Missing from"),
    (["missing"], "POLICY missing is not a folder"),
    (["@file"], "POLICY file.txt is not a folder"),
    (["@empty"], "POLICY empty has no policy.onnx"),
    (["@unitree"], "POLICY unitree is a unitree_rl_lab policy (params/deploy.yaml, no policy.json)"),
    (["@policy-no-onnx"], "has no policy.onnx"),
    (["@policy-json-broken"], "POLICY policy-json-broken/policy.json"),
    (["@policy-json-list"], "holds a JSON list, not an object"),
    (["@policy-keys"], "it has no history_length"),
    (["@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["@policy-history"], "history"),
    (["@policy-no-env-config"], "policy.json: it has no env_config"),
    (["@policy-env-config-unknown"], "unknown field(s) loudness"),
    (["@policy-onnx-truncated"], "policy-onnx-truncated/policy.onnx is not a valid ONNX model"),
    (["@policy", "--report", "missing.json"], "--report missing.json"),
    (["@policy", "--report", "@json-broken"], "--report broken.json"),
    (["@policy", "--report", "@json-list"], "holds a JSON list, not an object"),
    (["@policy", "--report", "@json-object"], "is not a report.json of scripts/evaluate.py"),
    (["@policy", "--report", "@report-other"], "has no MODEL_CARD.md to refresh"),
    (["@policy-card", "--report", "@report-other"], "holds no evaluation of variant 'quiet'"),
    (["@policy", "--fast"], "unknown option(s) --fast"),
    (["@policy", "second"], "unknown option(s) second"),
]
LO = ("--net", "lo")
NOT_LOOPBACK = next((name for _, name in socket.if_nameindex() if not is_loopback(name)), None)
"""A network interface of this machine where a robot could be (``None`` on a machine with none)."""
NOBODY = ("--domain", "231", "--wait-s", "0.3")  # a domain where no robot answers, should a case slip
DEPLOY_CASES = [  # against no robot: every case must stop before DDS starts, but the one that waits for it
    ([*LO], "Missing from"),
    (["missing", *LO], "POLICY missing is not a folder"),
    (["@file", *LO], "POLICY file.txt is not a folder"),
    (["@empty", *LO], "POLICY empty has no policy.onnx"),
    (["@unitree", *LO], "is a unitree_rl_lab policy"),
    (["@policy-no-onnx", *LO], "has no policy.onnx"),
    (["@policy-json-broken", *LO], "POLICY policy-json-broken/policy.json"),
    (["@policy-json-list", *LO], "holds a JSON list, not an object"),
    (["@policy-keys", *LO], "it has no history_length"),
    (["@policy-joints", *LO], "joint_names must hold 12 entries, got 10"),
    (["@policy-no-ranges", *LO], "it has no pd_gains[0].joint_range"),
    (["@policy-history", *LO], "expected one input history [batch, 5, 49]"),
    (["@policy-onnx-truncated", *LO], "policy.onnx is not a valid ONNX model"),
    (["@policy"], "--net"),
    (["@policy", "--net", "nosuch0"], "--net 'nosuch0' is not a network interface here"),
    (["@policy", *LO, "--domain", "300"], "--domain must be an integer in [0, 232], got 300"),
    (["@policy", *LO, "--max-tilt", "0"], "--max-tilt must be a finite number in (0, 1.5], got 0.0"),
    (["@policy", *LO, "--stand-speed", "nan"], "--stand-speed must be a finite number in (0, 5], got nan"),
    (["@policy", *LO, "--lost-after", "0.5"], "--lost-after must be a finite number in [1, 50], got 0.5"),
    (["@policy", *LO, "--seconds", "-1"], "--seconds must be a finite number in (0, 86400], got -1.0"),
    (["@policy", *LO, "--deadband", "0.5"], "--deadband must be a finite number in [0, 0.5), got 0.5"),
    (["@policy", *LO, "--send-hz", "20"], "--send-hz must be a finite number in [50, 1000], got 20.0"),
    (["@policy", *LO, "--send-hz", "1e4"], "--send-hz must be a finite number in [50, 1000], got 10000.0"),
    (["@policy", *LO, "--send-hz", "75"], "--send-hz 75 must be a whole multiple of the policy's control"),
    (["@policy", *LO, "--send-hz", "nan"], "--send-hz must be a finite number in [50, 1000], got nan"),
    (
        ["@policy", *LO, "--lockstep", "--send-hz", "500"],
        "--lockstep sends one LowCmd_ per control period (sim_robot.py --lockstep advances one per LowCmd_)",
    ),
    (["@policy", *LO, "--sim", "unitree"], "invalid choice 'unitree'"),
    (
        ["@policy", *LO, "--sim", "unitree-mujoco", "--lockstep"],
        "--sim unitree-mujoco: unitree_mujoco's tick stays 0 and it steps on its own clock",
    ),
    *(
        [
            (
                ["@policy", "--net", NOT_LOOPBACK, "--sim", "unitree-mujoco"],
                "--sim unitree-mujoco takes LowState_ unchecked, so it runs on a loopback interface only",
            )
        ]
        if NOT_LOOPBACK
        else []
    ),
    (["@policy", *LO, "--out", "@empty"], "--out empty is a folder, not a file"),
    (["@policy", *LO, "--out", "missing/run.json"], "does not exist"),
    (["@policy", *LO, "--fast"], "unknown option(s) --fast"),
    (["@policy", *LO, *NOBODY], "no LowState_ arrived on rt/lowstate within 0.3 s"),
]
SIM_CASES = [  # sim_robot.py would wait for a runner: every case must stop before DDS starts
    ([], "Missing from"),
    (["missing"], "POLICY missing is not a folder"),
    (["@unitree"], "this script runs qw-warp's own policies only (evaluate.py, play.py --compare"),
    (["@policy-json-broken"], "POLICY policy-json-broken/policy.json"),
    (["@policy-no-env-config"], "policy.json: it has no env_config"),
    (["@policy-onnx-truncated"], "is not a valid ONNX model"),
    (["@policy", "--domain", "-1"], "--domain must be an integer in [0, 232], got -1"),
    (["@policy", "--net", "nosuch0"], "--net 'nosuch0' is not a network interface here"),
    (["@policy", "--physics-hz", "500"], "--physics-hz must be a finite number in [1000, 20000], got 500.0"),
    (["@policy", "--physics-hz", "1010"], "must be a whole multiple of the policy's 50 Hz"),
    (
        ["@policy", "--like", "unitree-mujoco", "--physics-hz", "100"],
        "--physics-hz must be a finite number in [200, 20000], got 100.0",
    ),
    (["@policy", "--like", "unitree-mujoco", "--physics-hz", "230"], "must be a whole multiple of the"),
    (
        ["@policy", "--like", "unitree-mujoco", "--lockstep"],
        "--like unitree-mujoco runs in real time, as Unitree's simulator does",
    ),
    (["@policy", "--like", "unitree_mujoco"], "invalid choice 'unitree_mujoco'"),
    (["@policy", "--like", "unitree-mujoco", "--state-hz", "600"], "--state-hz must be a finite number in"),
    (["@policy", "--state-hz", "10"], "--state-hz must be a finite number in [50, 1000], got 10.0"),
    (["@policy", "--drop", "1"], "--drop must be a finite number in [0, 1), got 1.0"),
    (["@policy", "--noise-q", "nan"], "--noise-q must be a finite number in [0, 10], got nan"),
    (["@policy", "--latency-ms", "-5"], "--latency-ms must be a finite number in [0, 1000], got -5.0"),
    (["@policy", "--push-at", "inf"], "--push-at must be a finite number in [0, 86400], got inf"),
    (["@policy", "--mode-machine", "300"], "--mode-machine must be an integer in [0, 255], got 300"),
    (["@policy", "--remote", "missing.json"], "--remote missing.json"),
    (["@policy", "--remote", "@json-object"], "a scripted remote is a non-empty JSON list of entries"),
    (["@policy", "--remote", "@remote-key"], "entry 0's keys must be a list of R1, L1"),
    (
        ["@policy", "--remote", "@remote-unordered"],
        "entry 1 needs a finite time t (s) no earlier than the last",
    ),
    (["@policy", "--remote", "@remote-stick"], "entry 0's ly must be a number in [-1, 1]"),
    (["@policy", "--remote", "@remote-field"], "entry 0 has unknown field(s) vx"),
    (["@policy", "--measure-from", "1"], "--measure-from measures for --out; give --out too"),
    (["@policy", "--out", "@empty"], "--out empty is a folder, not a file"),
    (["@policy", "--fast"], "unknown option(s) --fast"),
]
BENCH_G1_CASES = [  # runs two robots' worth of processes when an input slips: every case must stop first
    (["--policy", "missing"], "--policy missing is not a folder"),
    (["--policy", "@file"], "--policy file.txt is not a folder"),
    (["--policy", "@empty"], "--policy empty has no policy.onnx"),
    (["--policy", "@policy-json-broken"], "--policy policy-json-broken/policy.json"),
    (["--policy", "@policy-joints"], "joint_names must hold 12 entries, got 10"),
    (["--policy", "@policy-no-ranges"], "it has no pd_gains[0].joint_range"),
    (["--policy", "@policy-onnx-truncated"], "is not a valid ONNX model"),
    (["--policy", "@policy-no-env-config"], "policy.json: it has no env_config"),
    (["--domain", "233"], "--domain must be an integer in [0, 232], got 233"),
    (["--domain", "many"], "--domain"),
    (["--state-hz", "2000"], "--state-hz must be a finite number in [50, 1000], got 2000.0"),
    (["--send-hz", "40"], "--send-hz must be a finite number in [50, 1000], got 40.0"),
    (["--send-hz", "120"], "--send-hz 120 must be a whole multiple of the policy's control rate"),
    (["--net", "nosuch0"], "--net 'nosuch0' is not a network interface here"),
    (["--out", "@empty"], "--out empty is a folder, not a file"),
    (["--out", "missing/g1.json"], "does not exist"),
    (["--out", "/proc/qw-warp-g1.json"], "/proc is not writable"),
    (["--figure", "@file"], "--figure file.txt: the figure is a PNG file (.png)"),
    (["--figure", "missing/walk.png"], "does not exist"),
    (["--fast"], "unknown option(s) --fast"),
    (["extra"], "unknown option(s) extra"),
]
POLICY_ARGS = {
    "rollout.py": [*ROLLOUT_DEFAULTS, "@policy-{}"],
    "evaluate.py": [*EVALUATE_DEFAULTS, "@policy-{}"],
    "play.py": [*VIEWER_DEFAULTS, "@policy-{}"],
    "play_mujoco.py": [*PLAY_DEFAULTS, "@policy-{}"],
    "deploy_g1.py": ["@policy-{}", *LO, *NOBODY],
    "sim_robot.py": ["--domain", "231", "@policy-{}"],
    "ship_policy.py": ["@run-{}", "dest"],
    "upgrade_policy.py": ["@policy-{}"],
    "bench_g1_runner.py": ["--policy", "@policy-{}"],
    "bench_play.py": [*BENCH_PLAY_DEFAULTS, "--policy", "@policy-{}"],
    "bench_physics.py": [*BENCH_PHYSICS_DEFAULTS, "--policy", "@policy-{}"],
    "physics_guard.py": ["--policy", "@policy-{}"],
}
"""How each script that takes a policy folder is given one (``{}``: the case's name)."""
ISSUE_41_POLICY_CASES = [
    (script, [token.format(name) for token in args], ISSUE_41_MESSAGES[name])
    for script, args in POLICY_ARGS.items()
    for name in ISSUE_41_POLICIES
]
"""The policy folders of issue 41 that went wrong, each refused by every script that takes one."""
NOT_UTF8 = os.fsdecode(b"caf\xe9")
ODD = {
    "@fifo": "FIFO (named pipe)",
    "@socket": "a socket",
    "/dev/null": "a character device",
    "@dangling": "is a dangling symlink",
    "@loop": "is a symlink loop",
    NOT_UTF8: "the path is not valid UTF-8",
}
"""Paths that are neither a regular file nor a folder (or not to be looked at), and what is said of them."""
OUTPUTS = [
    ("train_warp.py", [*TRAIN_DEFAULTS, "--out"], ("@fifo", NOT_UTF8)),
    ("evaluate.py", [*EVALUATE_DEFAULTS, "@policy", "--out"], ("@socket", "@dangling")),
    ("ship_policy.py", ["@run"], ("@loop", "/dev/null")),
    ("play_mujoco.py", [*PLAY_DEFAULTS, "@policy", "--out"], ("@fifo", "@dangling")),
    ("play_mujoco.py", [*PLAY_DEFAULTS, "@policy", "--video"], ("@socket", NOT_UTF8)),
    ("deploy_g1.py", ["@policy", *LO, *NOBODY, "--out"], ("/dev/null", "@loop")),
    ("sim_robot.py", ["--domain", "231", "@policy", "--out"], ("/dev/null", "@fifo")),
    ("bench_env.py", [*BENCH_ENV_DEFAULTS, "--out"], ("@socket", "@loop")),
    ("bench_train.py", [*BENCH_TRAIN_DEFAULTS, "--out"], ("@dangling", NOT_UTF8)),
    ("bench_scaling.py", [*BENCH_SCALING_DEFAULTS, "--out"], ("@fifo", "@loop")),
    ("bench_physics.py", [*BENCH_PHYSICS_DEFAULTS, "--out"], ("/dev/null", "@dangling")),
    ("physics_guard.py", ["--out"], ("@socket", NOT_UTF8)),
    ("bench_play.py", [*BENCH_PLAY_DEFAULTS, "--out"], ("@fifo", "@loop")),
    ("bench_g1_runner.py", ["--out"], ("/dev/null", "@dangling")),
]
"""Every output path of every script (but the run folder export_onnx.py writes in, which must be a run),
each given two of :data:`ODD`."""
INPUTS = [
    ("ship_policy.py", ["@run", "dest", "--report"]),
    ("upgrade_policy.py", ["@policy-card", "--report"]),
    ("play_mujoco.py", [*PLAY_DEFAULTS, "@policy", "--report"]),
    ("sim_robot.py", ["--domain", "231", "@policy", "--remote"]),
]
"""The JSON files scripts read, each given a FIFO (which would be read forever)."""
ISSUE_41_PATH_CASES = [
    *[(script, [*args, path], ODD[path]) for script, args, paths in OUTPUTS for path in paths],
    *[(script, [*args, "@fifo"], "fifo is a FIFO (named pipe), not a JSON file") for script, args in INPUTS],
]
DIVERGING_CASES = [  # no report, figure or MUJOCO_LOG.TXT may be left behind: the folder is compared
    ("evaluate.py", [*EVALUATE_DEFAULTS, "@policy-diverges"], "the MuJoCo Warp simulation diverged"),
    ("rollout.py", [*ROLLOUT_DEFAULTS, "@policy-diverges"], "the MuJoCo Warp simulation diverged"),
    (
        "play_mujoco.py",
        [*PLAY_DEFAULTS, "@policy-diverges", "--out", "summary.json"],
        "the C MuJoCo simulation of walk 0 diverged at t = ",
    ),
    (
        "play.py",
        [*VIEWER_DEFAULTS, "@policy-diverges"],
        "the viewer's simulation stopped: the C MuJoCo simulation of walk 0 diverged",
    ),
]
"""A simulation that diverges stops the evaluation, the sim-to-sim runner and the viewer with one line."""
CASES = [
    *ISSUE_41_POLICY_CASES,
    *DIVERGING_CASES,
    *ISSUE_41_PATH_CASES,
    *[("train_warp.py", args, message) for args, message in RESUME_LENGTH_CASES],
    *[("upgrade_policy.py", args, message) for args, message in UPGRADE_CASES],
    *[("bench_g1_runner.py", args, message) for args, message in BENCH_G1_CASES],
    *[("deploy_g1.py", args, message) for args, message in DEPLOY_CASES],
    *[("sim_robot.py", ["--domain", "231", *args], message) for args, message in SIM_CASES],
    *[("train_warp.py", [*TRAIN_DEFAULTS, *args], message) for args, message in TRAIN_CASES],
    *[("train_warp.py", [*args, "--iterations", "2"], message) for args, message in RESUME_CASES],
    *[("export_onnx.py", args, message) for args, message in EXPORT_CASES],
    *[("ship_policy.py", args, message) for args, message in SHIP_CASES],
    *[("bench_env.py", [*BENCH_ENV_DEFAULTS, *args], message) for args, message in BENCH_ENV_CASES],
    *[("bench_train.py", [*BENCH_TRAIN_DEFAULTS, *args], message) for args, message in BENCH_TRAIN_CASES],
    *[
        ("bench_scaling.py", [*BENCH_SCALING_DEFAULTS, *args], message)
        for args, message in BENCH_SCALING_CASES
    ],
    *[("evaluate.py", [*EVALUATE_DEFAULTS, *args], message) for args, message in EVALUATE_CASES],
    *[("play_mujoco.py", [*PLAY_DEFAULTS, *args], message) for args, message in PLAY_CASES],
    *[("play.py", [*VIEWER_DEFAULTS, *args], message) for args, message in VIEWER_CASES],
    *[("bench_play.py", [*BENCH_PLAY_DEFAULTS, *args], message) for args, message in BENCH_PLAY_CASES],
    *[("rollout.py", [*ROLLOUT_DEFAULTS, *args], message) for args, message in ROLLOUT_CASES],
    *[
        ("bench_physics.py", [*BENCH_PHYSICS_DEFAULTS, *args], message)
        for args, message in BENCH_PHYSICS_CASES
    ],
    *[("physics_guard.py", args, message) for args, message in GUARD_CASES],
]
SCRIPT_NAMES = list(dict.fromkeys(script for script, _, _ in CASES))
BAD_INPUT_TEST = "test_bad_input_is_one_line_and_writes_nothing"


def _uses_policy(args: list[str]) -> bool:
    return any(token[1:].partition("/")[0] in POLICY_FIXTURES for token in args if token.startswith("@"))


def _resolve(token: str, tmp: pathlib.Path, policy: Callable[[], pathlib.Path]) -> str:
    """``@name`` or ``@name/rest``: the fixture built in ``tmp`` (a policy one from a copy of
    ``policy()``), relative to it; other tokens as they are."""
    if not token.startswith("@"):
        return token
    name, _, rest = token[1:].partition("/")
    if name in POLICY_FIXTURES:
        path = tmp / name
        if not path.exists():  # a case may name the same folder twice
            shutil.copytree(policy(), path)
            POLICY_FIXTURES[name](path)
        path = path.relative_to(tmp)
    else:
        path = FIXTURES[name](tmp).relative_to(tmp)
    return str(path / rest) if rest else str(path)


@dataclasses.dataclass(frozen=True)
class Outcome:
    """A case's run: what the script printed and returned, and its folder's tree before and after."""

    result: subprocess.CompletedProcess[str]
    before: dict[str, str]
    after: dict[str, str]


@pytest.fixture(scope="module")
def outcomes(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> dict[tuple[str, tuple[str, ...]], Outcome]:
    """Every case this session selected, run ahead of the tests, as many at a time as there are cores
    (at most 4): ``(script, args)`` -> its outcome. A case's files are built first, in its own folder;
    each run is a process of its own, started as a user starts it (the checks are what a test would
    make of a run of its own)."""
    cases = {
        (item.callspec.params["script"], tuple(item.callspec.params["args"]))
        for item in request.session.items
        if getattr(item, "originalname", None) == BAD_INPUT_TEST
    }
    policy = (
        request.getfixturevalue("untrained_policy_folder")
        if any(_uses_policy(list(args)) for _, args in cases)
        else None
    )
    busy = socket.socket()  # @busy-port: a port something listens on
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = str(busy.getsockname()[1])
    prepared = []
    for script, args in sorted(cases):
        folder = tmp_path_factory.mktemp("case")
        argv = [port if token == "@busy-port" else _resolve(token, folder, lambda: policy) for token in args]
        prepared.append(((script, args), folder, argv))

    def run_case(folder: pathlib.Path, script: str, argv: list[str]) -> Outcome:
        before = contents(folder)
        result = run(SCRIPTS / script, *argv, cwd=folder)
        return Outcome(result, before, contents(folder))

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    workers = max(1, min(4, cores))
    with busy, concurrent.futures.ThreadPoolExecutor(workers) as pool:
        futures = {key: pool.submit(run_case, folder, key[0], argv) for key, folder, argv in prepared}
    return {key: future.result() for key, future in futures.items()}


@pytest.mark.parametrize(
    ("script", "args", "message"), CASES, ids=[f"{s} {' '.join(a)}" for s, a, _ in CASES]
)
def test_bad_input_is_one_line_and_writes_nothing(
    outcomes: dict[tuple[str, tuple[str, ...]], Outcome], script: str, args: list[str], message: str
) -> None:
    outcome = outcomes[script, tuple(args)]
    result = outcome.result
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()  # nothing from the libraries either
    assert line.startswith("error: ") and message in line, line
    assert outcome.after == outcome.before


def test_case_counts() -> None:
    """At least 15 bad inputs for every script (every ``scripts/*.py`` with a command line)."""
    entry_points = {p.name for p in SCRIPTS.glob("*.py") if "__main__" in p.read_text()}
    assert set(SCRIPT_NAMES) == entry_points
    counts = {script: sum(case[0] == script for case in CASES) for script in SCRIPT_NAMES}
    assert min(counts.values()) >= 15, counts


@pytest.mark.parametrize("script", SCRIPT_NAMES)
def test_help_lists_verbose_and_exits_0(tmp_path: pathlib.Path, script: str) -> None:
    result = run(SCRIPTS / script, "--help", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "--verbose" in result.stdout and not result.stderr
    assert contents(tmp_path) == {}


def test_resume_honours_no_export_and_output_is_quiet(tmp_path: pathlib.Path) -> None:
    small = ["--device", "cpu", "--num-envs", "2", "--ppo.num-steps", "4", "--no-progress"]
    first = run(SCRIPTS / "train_warp.py", *small, "--iterations", "1", "--out", "run", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    # Quiet by default: no Warp banner, module loads or CUDA driver warning.
    assert not first.stderr.strip(), first.stderr[-3000:]
    assert "Warp " not in first.stdout and "Module " not in first.stdout, first.stdout[-3000:]
    policy = [tmp_path / "run" / name for name in ("policy.onnx", "policy.json")]
    exported = [path.stat().st_mtime_ns for path in policy]

    resumed = run(
        SCRIPTS / "train_warp.py",
        *("--resume", "--out", "run", "--iterations", "2", "--no-export", "--no-progress"),
        cwd=tmp_path,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "done: iteration 2" in resumed.stdout and "policy:" not in resumed.stdout
    assert [path.stat().st_mtime_ns for path in policy] == exported
    assert (tmp_path / "run" / "checkpoints" / "2").is_dir()
