"""The one check of a policy folder (``qw_warp.policy.folder``) against mutants of a valid ``policy.json``
(hypothesis): each drops a key or a list entry, puts NaN or inf in a number, shortens or lengthens a
list, or changes a value's JSON type, anywhere in the file. Every mutant is either refused with one
message that names the field (or a field that holds it), or accepted and run the same as the shipped
file by every reader: the robot runner's commands, the C MuJoCo runner's walk, the stand-alone runner
of ``tests/minimal_runner.py`` (which rebuilds the simulation from ``policy.json`` alone) and the fields
the card, the viewer and the evaluation read. Nothing in between: no other exception, no different run.

The robot's form of the check (``scripts/deploy_g1.py``: no MuJoCo, so no check against the model)
meets the same rule for what the robot runs.
"""

from __future__ import annotations

import copy
import json
import math
import pathlib
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from typing import Any

import jsonschema
import minimal_runner
import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from qw_warp.errors import QwWarpError
from qw_warp.evaluation.cards import use_section
from qw_warp.evaluation.sim2sim import PolicyRunner, mujoco_walk_model, observation_noise_levels, start_walks
from qw_warp.policy.folder import (
    POLICY_FORMAT,
    SCHEMA_FILE,
    check_policy,
    field_name,
    policy_schema,
)
from qw_warp.policy.onnx_policy import OnnxPolicy
from qw_warp.robot.g1_runner import G1Runner, MotorLayout, Remote, RobotState, SafetyLimits, State
from qw_warp.sim.metadata import check_against_model
from qw_warp.sim.metrics import policy_seed, policy_variant, trained_ks
from qw_warp.viewer.loop import default_command

ROOT = pathlib.Path(__file__).resolve().parents[1]
QUIET = ROOT / "policies" / "quiet"
BASE: dict[str, Any] = json.loads((QUIET / "policy.json").read_text())
GRAPH = (QUIET / "policy.onnx").read_bytes()


def nodes(value: Any, path: tuple[str | int, ...] = ()) -> Iterator[tuple[str | int, ...]]:
    """The path of every value in ``value``, containers and leaves, the root left out."""
    if path:
        yield path
    children = (
        value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    )
    for key, child in children:
        yield from nodes(child, (*path, key))


def at(value: Any, path: tuple[str | int, ...]) -> Any:
    for key in path:
        value = value[key]
    return value


OTHER_VALUES = ["text", 7, True, None, [], {}]


def json_type(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return repr(value)[:4]
    return "number" if isinstance(value, int | float) else type(value).__name__


KINDS: dict[str, Callable[[Any], bool]] = {
    "drop": lambda value: True,
    "non-finite": lambda value: json_type(value) == "number",
    "shorten": lambda value: isinstance(value, list) and bool(value),
    "lengthen": lambda value: isinstance(value, list) and bool(value),
    "type": lambda value: True,
}
"""What a mutant does, and where it can: drop the key or list entry, put NaN or inf in a number, drop
a list's last entry or repeat it, give the place a value of another JSON type."""
PLACES = {
    kind: {
        key: places
        for key in BASE
        if (places := [p for p in nodes(BASE) if p[0] == key and fits(at(BASE, p))])
    }
    for kind, fits in KINDS.items()
}
"""Every place each kind can change, by top-level field (a field is drawn first, then a place in it:
the simulation section alone holds most places)."""


@st.composite
def mutants(draw: st.DrawFn) -> tuple[tuple[str | int, ...], str, dict[str, Any]]:
    """A place in the shipped policy.json, what was done there, and the mutant."""
    kind = draw(st.sampled_from(sorted(KINDS)))
    path = draw(st.sampled_from(PLACES[kind][draw(st.sampled_from(sorted(PLACES[kind])))]))
    value = at(BASE, path)
    mutant = copy.deepcopy(BASE)
    parent, key = at(mutant, path[:-1]), path[-1]
    if kind == "drop":
        del parent[key]
    elif kind == "non-finite":
        parent[key] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "shorten":
        parent[key] = value[:-1]
    elif kind == "lengthen":
        parent[key] = [*value, copy.deepcopy(value[-1])]
    else:
        parent[key] = draw(st.sampled_from([v for v in OTHER_VALUES if json_type(v) != json_type(value)]))
    return path, kind, mutant


def names_the_field(message: str, path: tuple[str | int, ...]) -> bool:
    """Whether ``message`` names the field at ``path`` or one that holds it (``pd_gains[3].kp``,
    ``pd_gains[3]``, ``pd_gains``), as a name of its own (``gait`` is not named by ``gait_clock``)."""
    names = [field_name(path[:n]) for n in range(1, len(path) + 1)]
    return any(re.search(rf"(?<![\w.\[]){re.escape(name)}(?![\w])", message) for name in names)


def standing(remote: Remote, now: float, layout: MotorLayout) -> RobotState:
    """The G1 at its standing pose, upright and still (``layout``: the shipped policy's)."""
    q = np.zeros(29)
    q[layout.motor] = layout.stand
    zeros = np.zeros(29)
    upright = np.array([1.0, 0.0, 0.0, 0.0])
    return RobotState(int(now * 1000), 5, q, zeros, zeros, upright, np.zeros(3), np.zeros(3), remote, now)


SHIPPED_LAYOUT = MotorLayout.from_policy(BASE)


def robot_run(folder: pathlib.Path) -> list[bytes]:
    """Every command the robot runner sends from passive through a stand-up and hold into 8 walking
    steps, on the shipped policy's standing robot."""
    runner = G1Runner(OnnxPolicy(folder), SafetyLimits(stand_s=0.5))
    sent, now = [], 0.0
    for keys in [(), ("start",), *[()] * 27, ("A",), *[()] * 8]:
        now += runner.dt
        cmd = runner.step(standing(Remote(keys=frozenset(keys)), now, SHIPPED_LAYOUT), now)
        sent.append(np.concatenate([cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau, cmd.enabled]).tobytes())
    assert runner.state is State.WALK
    return sent


def mujoco_run(folder: pathlib.Path, meta: dict[str, Any]) -> bytes:
    """Four control steps of the C MuJoCo runner (the sim-to-sim walk's parts) from the exact standing
    pose at the viewer's default command."""
    sim = mujoco_walk_model(meta)
    datas = start_walks(sim, 1, np.random.default_rng(0), noise=False)
    runner = PolicyRunner(folder, sim.model, 1, observation_noise_levels(sim.config, False))
    command = default_command(meta)[None]
    for _ in range(4):
        runner.observe(datas, command)
        runner.act(datas)
        mujoco.mj_step(sim.model, datas[0], nstep=sim.substeps)
    return datas[0].qpos.tobytes()


def minimal_run(folder: pathlib.Path) -> tuple[bytes, list[tuple[float, int, str, float]]]:
    """``tests/minimal_runner.py``'s walk of 0.1 s: the model it rebuilds from the simulation section,
    its own policy stepper and impact events."""
    walk = minimal_runner.walk(folder, 0.1)
    return walk.qpos.tobytes(), [(e.time, e.foot, e.kind, e.velocity) for e in walk.events]


def fields_read(meta: dict[str, Any]) -> tuple[Any, ...]:
    """What the model card, ship_policy.py and the evaluation read of ``policy.json`` besides."""
    training, onnx = meta["training"], meta["onnx"]
    return (
        use_section(meta),
        trained_ks(meta),
        policy_variant(meta),
        policy_seed(meta),
        training["iteration"],
        training["env_steps"],
        onnx["max_abs_error_vs_jax"],
    )


def everything(folder: pathlib.Path) -> tuple[Any, ...]:
    meta = json.loads((folder / "policy.json").read_text())
    return robot_run(folder), mujoco_run(folder, meta), minimal_run(folder), fields_read(meta)


def robot_only(folder: pathlib.Path) -> tuple[Any, ...]:
    return (robot_run(folder),)


def deploy_check(metadata: Any) -> None:
    """The check ``scripts/deploy_g1.py`` makes (no MuJoCo): the folder's, then the G1's motors."""
    check_policy(metadata, GRAPH, "POLICY p/policy.json", "POLICY p/policy.onnx")
    MotorLayout.from_policy(metadata)


def full_check(metadata: Any) -> None:
    """The check of every script that simulates: the folder's, then against the model."""
    check_policy(metadata, GRAPH, "POLICY p/policy.json", "POLICY p/policy.onnx", check_against_model)


def run_mutant(metadata: dict[str, Any], run: Callable[[pathlib.Path], tuple[Any, ...]]) -> tuple[Any, ...]:
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder)
        shutil.copy(QUIET / "policy.onnx", path / "policy.onnx")
        (path / "policy.json").write_text(json.dumps(metadata))
        return run(path)


SHIPPED_RUNS = {run: run_mutant(BASE, run) for run in (everything, robot_only)}
PROPERTY = settings(
    max_examples=400,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


@pytest.mark.parametrize(
    ("check", "run"), [(full_check, everything), (deploy_check, robot_only)], ids=["simulating", "robot"]
)
@PROPERTY
@given(case=mutants())
def test_a_mutant_is_refused_naming_its_field_or_runs_as_the_shipped_file(
    check: Callable[[Any], None], run: Callable[[pathlib.Path], tuple[Any, ...]], case: tuple
) -> None:
    path, kind, mutant = case
    try:
        check(mutant)
    except QwWarpError as err:
        event(f"{kind}: refused")
        message = str(err)
        assert "\n" not in message
        assert names_the_field(message, path), (kind, field_name(path), message)
        return
    event(f"{kind}: accepted")
    assert run_mutant(mutant, run) == SHIPPED_RUNS[run], (kind, field_name(path))


def test_the_shipped_policies_pass_the_schema_file_as_any_validator_reads_it() -> None:
    """The schema is a valid JSON Schema (2020-12) file in the package, of today's format, that the
    shipped policy.json files pass as they are."""
    schema = json.loads(SCHEMA_FILE.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema == policy_schema() and POLICY_FORMAT == "qw-warp policy 2"
    for name in ("quiet", "baseline", "ablation"):
        metadata = json.loads((ROOT / "policies" / name / "policy.json").read_text())
        assert list(jsonschema.Draft202012Validator(schema).iter_errors(metadata)) == []
        full_check(metadata)
