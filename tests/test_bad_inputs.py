"""Every script refuses bad input before it writes: one ``error:`` line on stderr, exit status 2, no
traceback, and no file or folder created (issue 20).

Each case runs a script in a fresh temporary folder that holds the files the case names (``@name``
tokens, built by :data:`FIXTURES`) and compares the folder's tree before and after.
"""

from __future__ import annotations

import json
import math
import pathlib
import shutil
from collections.abc import Callable
from typing import Any

import pytest
from script_runs import ROOT, SCRIPTS, run, tree

from configs.serialize import to_dict
from configs.train import TrainConfig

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
    for name in ("policy.onnx", "policy.json"):
        shutil.copyfile(POLICY / name, folder / name)
    if policy is not None:
        policy(folder)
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


FIXTURES: dict[str, Callable[[pathlib.Path], pathlib.Path]] = {
    "run": lambda tmp: _run_folder(tmp, _config()),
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
}
"""``@name`` -> how to build it in the case's folder (``@name/rest`` names a path below it)."""

# Small runs, so that an input that is not refused ends soon (and fails the test by what it wrote).
TRAIN_DEFAULTS = ("--device", "cpu", "--num-envs", "8", "--iterations", "1")  # out: runs/<config>-<stamp>
BENCH_ENV_DEFAULTS = ("--device", "cpu", "--num-envs", "2", "--rollout-steps", "2", "--repeats", "1")
BENCH_TRAIN_DEFAULTS = ("--device", "cpu", "--num-envs", "2", "--iterations", "1")
BENCH_SCALING_DEFAULTS = ("--device", "cpu", "--num-gpus", "1", "--envs-per-gpu", "2", "--iterations", "1")
TRAIN_CASES = [
    (["--ppo.learning-rate", "nan"], "--ppo.learning-rate must be a finite number > 0, got nan"),
    (["--ppo.learning-rate", "-1e-3"], "--ppo.learning-rate must be a finite number > 0, got -0.001"),
    (["--env.sim.timestep", "-0.005"], "--env.sim.timestep must be a finite number > 0"),
    (["--ppo.gamma", "nan"], "--ppo.gamma must be a finite number in [0, 1], got nan"),
    (["--ppo.num-steps", "0"], "--ppo.num-steps must be an integer >= 1, got 0"),
    (["--ppo.num-minibatches", "5"], "must divide"),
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
]
RESUME_CASES = [
    (["--resume"], "--resume needs --out RUN_DIR"),
    (["--resume", "--out", "missing"], "missing is not a training run folder"),
    (["--resume", "--out", "@run-config-broken"], "run/config.json"),
    (["--resume", "--out", "@run-config-range"], "--env.noise-penalty.k-max must be"),
    (["--resume", "--out", "@run-no-checkpoint"], "has no checkpoint"),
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
    (["@run", "second"], "unknown option(s) second"),
    (["@run", "--fast"], "unknown option(s) --fast"),
]
SHIP_CASES = [
    (["@run"], "Missing from"),
    (["missing", "dest"], "RUN_DIR missing is not a training run folder"),
    (["@run-config-broken", "dest"], "run/config.json"),
    (["@run-not-exported", "dest"], "has no policy.onnx"),
    (["@run-policy-broken", "dest"], "run/policy.json"),
    (["@run-policy-joints", "dest"], "joint_names must be the 12 leg joints"),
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
    (["--out", "@file/bench.json"], "does not exist"),
    (["--out", "/proc/qw-warp-bench.json"], "/proc is not writable"),
    (["--fast"], "unknown option(s) --fast"),
    (["extra"], "unknown option(s) extra"),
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
    (["--out", "@file/scaling.json"], "does not exist"),
    (["--out", "/proc/qw-warp-scaling.json"], "/proc is not writable"),
    (["--gpus", "2"], "unknown option(s) --gpus 2"),
    (["extra"], "unknown option(s) extra"),
]
CASES = [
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
]


def _resolve(token: str, tmp: pathlib.Path) -> str:
    """``@name`` or ``@name/rest``: the fixture built in ``tmp``, relative to it; other tokens as they are."""
    if not token.startswith("@"):
        return token
    name, _, rest = token[1:].partition("/")
    path = FIXTURES[name](tmp).relative_to(tmp)
    return str(path / rest) if rest else str(path)


@pytest.mark.parametrize(
    ("script", "args", "message"), CASES, ids=[f"{s} {' '.join(a)}" for s, a, _ in CASES]
)
def test_bad_input_is_one_line_and_writes_nothing(
    tmp_path: pathlib.Path, script: str, args: list[str], message: str
) -> None:
    argv = [_resolve(token, tmp_path) for token in args]
    before = tree(tmp_path)
    result = run(SCRIPTS / script, *argv, cwd=tmp_path)
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()  # nothing from the libraries either
    assert line.startswith("error: ") and message in line, line
    assert tree(tmp_path) == before


def test_case_counts() -> None:
    """At least 15 bad inputs for every script."""
    counts = {script: sum(case[0] == script for case in CASES) for script, _, _ in CASES}
    assert len(counts) == 6 and min(counts.values()) >= 15, counts


@pytest.mark.parametrize(
    "script",
    [
        "train_warp.py",
        "export_onnx.py",
        "ship_policy.py",
        "bench_env.py",
        "bench_train.py",
        "bench_scaling.py",
    ],
)
def test_help_lists_verbose_and_exits_0(tmp_path: pathlib.Path, script: str) -> None:
    result = run(SCRIPTS / script, "--help", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "--verbose" in result.stdout and not result.stderr
    assert tree(tmp_path) == set()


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
