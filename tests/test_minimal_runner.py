"""``tests/minimal_runner.py``, a C MuJoCo runner written from ``policy.json`` and ``policy.onnx`` alone,
against the project's own model, runner and evaluation.

If ``policy.json`` (format ``qw-warp policy 2``) says enough to rebuild the simulation, an outsider's
runner that knows nothing of ``qw_warp`` builds the same MjModel, walks the same trajectory and counts
the same impacts as the project's C MuJoCo machinery (``qw_warp.evaluation.sim2sim``), and its walk of the
shipped
quiet policy lands as fast as the Warp evaluation in ``docs/results/report.json`` says.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys

import jax
import minimal_runner
import mujoco
import numpy as np
import pytest
from conftest import quiet_test_config
from test_sim2sim import export_fields

from configs.env import EnvConfig, GaitConfig
from configs.ppo import PPOConfig
from configs.serialize import from_dict
from qw_warp.agents.networks import make_actor_critic
from qw_warp.agents.normalizer import init_normalizer
from qw_warp.evaluation.evaluate import Setting
from qw_warp.evaluation.sim2sim import PolicyRunner, walk_mujoco
from qw_warp.kernels.foot_contact import EVENT_KINDS
from qw_warp.kernels.observations import observation_terms, privileged_terms, terms_size
from qw_warp.policy.export import POLICY_FORMAT, policy_to_onnx, write_policy
from qw_warp.sim.metadata import deployment_metadata
from qw_warp.sim.metrics import FEET
from qw_warp.sim.model import build_model

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED_QUIET = ROOT / "policies" / "quiet"
REPORT = ROOT / "docs" / "results" / "report.json"
RUNNER_SOURCE = pathlib.Path(minimal_runner.__file__)
ALLOWED_IMPORTS = {
    "__future__",
    "dataclasses",
    "json",
    "math",
    "os",
    "pathlib",
    "mujoco",
    "numpy",
    "onnxruntime",
}


def untrained_policy(folder: pathlib.Path, config: EnvConfig) -> pathlib.Path:
    """A small untrained policy for ``config``, exported as training exports one (format 2)."""
    mjm, layout = build_model(config)
    clock = config.gait.clock
    num_obs, num_privileged = terms_size(observation_terms(clock)), terms_size(privileged_terms(clock))
    history = config.observations.history_length
    networks = make_actor_critic(PPOConfig(encoder_hidden=(16,), actor_hidden=(16,), critic_hidden=(16,)), 12)
    params = networks.init(jax.random.PRNGKey(1), history, num_obs, num_privileged)
    normalizer = init_normalizer(num_obs)
    model = policy_to_onnx(networks, params, normalizer, history, num_obs)
    metadata = {
        **export_fields(model, networks, params, normalizer, history, num_obs),
        **deployment_metadata(config, mjm, layout),
    }
    write_policy(folder, model, metadata)
    return folder


def upgraded_policy(source: pathlib.Path, folder: pathlib.Path, **env_changes) -> pathlib.Path:
    """A copy of a policy folder whose ``policy.json`` is rewritten in format 2 from its own env config
    (what ``scripts/export_onnx.py`` would write for it today), with ``env_changes`` applied to that
    config (``observations``, ``randomization``: the C MuJoCo walk's noise)."""
    old = json.loads((source / "policy.json").read_text())
    config = from_dict(EnvConfig, old["env_config"], where="policy.json env_config")
    config = dataclasses.replace(config, **env_changes)
    mjm, layout = build_model(config)
    folder.mkdir(parents=True)
    shutil.copy(source / "policy.onnx", folder / "policy.onnx")
    metadata = {**old, **deployment_metadata(config, mjm, layout), "format": POLICY_FORMAT}
    (folder / "policy.json").write_text(json.dumps(metadata, indent=2))
    return folder


def noise_free(config: EnvConfig) -> dict:
    """``env_changes`` of a walk from the exact standing pose without observation noise."""
    return {
        "observations": dataclasses.replace(config.observations, noise=False),
        "randomization": dataclasses.replace(config.randomization, init_joint_noise=0.0),
    }


@pytest.fixture(scope="module")
def untrained(tmp_path_factory) -> pathlib.Path:
    return untrained_policy(tmp_path_factory.mktemp("untrained"), quiet_test_config())


@pytest.fixture(scope="module")
def quiet_format2(tmp_path_factory) -> pathlib.Path:
    """The shipped quiet policy in format 2, to walk now (the shipped file is format 1)."""
    old = json.loads((SHIPPED_QUIET / "policy.json").read_text())
    config = from_dict(EnvConfig, old["env_config"], where="policy.json env_config")
    return upgraded_policy(SHIPPED_QUIET, tmp_path_factory.mktemp("quiet") / "quiet", **noise_free(config))


# ---------------------------------------------------------------------------------- only the files
def test_runner_source_imports_nothing_of_the_project() -> None:
    tree = ast.parse(RUNNER_SOURCE.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add((node.module or "").split(".")[0])
    assert imported <= ALLOWED_IMPORTS, imported - ALLOWED_IMPORTS


def test_runner_walks_without_loading_the_project(untrained: pathlib.Path) -> None:
    """In a fresh interpreter outside the repository, a short walk loads neither ``qw_warp`` nor
    ``configs``."""
    script = (
        "import sys\n"
        f"sys.path.insert(0, {str(RUNNER_SOURCE.parent)!r})\n"
        "import minimal_runner\n"
        f"walk = minimal_runner.walk({str(untrained)!r}, seconds=0.1)\n"
        "assert len(walk.qpos) == 6, len(walk.qpos)\n"
        "loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('qw_warp', 'configs'))\n"
        "print('loaded:', loaded)\n"
        "sys.exit(1 if loaded else 0)\n"
    )
    env = {**os.environ, "MENAGERIE_ROOT": os.environ["MENAGERIE_ROOT"]}
    env.pop("PYTHONPATH", None)
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=untrained, env=env, timeout=120
    )
    assert result.returncode == 0, result.stdout + result.stderr[-3000:]
    assert "loaded: []" in result.stdout


# ---------------------------------------------------------------------------------- vs the project
def assert_same_model(ours: mujoco.MjModel, project: mujoco.MjModel) -> None:
    for size in ("nq", "nv", "nu", "nbody", "njnt", "ngeom", "nexclude", "nmesh"):
        assert getattr(ours, size) == getattr(project, size), size
    for name in (
        "timestep",
        "integrator",
        "solver",
        "cone",
        "iterations",
        "ls_iterations",
        "tolerance",
        "ls_tolerance",
        "disableflags",
        "enableflags",
        "gravity",
        "impratio",
        "noslip_iterations",
    ):
        np.testing.assert_array_equal(getattr(ours.opt, name), getattr(project.opt, name), err_msg=name)
    fields = (
        "actuator_trnid",
        "actuator_gaintype",
        "actuator_biastype",
        "actuator_gainprm",
        "actuator_biasprm",
        "actuator_ctrllimited",
        "actuator_forcelimited",
        "actuator_forcerange",
        "geom_type",
        "geom_bodyid",
        "geom_contype",
        "geom_conaffinity",
        "geom_condim",
        "geom_priority",
        "geom_friction",
        "geom_solref",
        "geom_solimp",
        "geom_solmix",
        "geom_margin",
        "geom_gap",
        "geom_pos",
        "geom_quat",
        "body_mass",
        "body_inertia",
        "body_ipos",
        "body_pos",
        "dof_armature",
        "dof_damping",
        "dof_frictionloss",
        "jnt_range",
        "exclude_signature",
        "qpos0",
    )
    for name in fields:
        np.testing.assert_array_equal(getattr(ours, name), getattr(project, name), err_msg=name)
    # sizes too, except the floor plane's (infinite either way; its third entry only draws the grid)
    floor = mujoco.mj_name2id(project, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    others = np.arange(project.ngeom) != floor
    np.testing.assert_array_equal(ours.geom_size[others], project.geom_size[others])
    assert np.all(ours.geom_size[floor, :2] == 0) and np.all(project.geom_size[floor, :2] == 0)


@pytest.mark.parametrize("collisions", ["walking", "full"])
def test_runner_model_equals_the_project_model(tmp_path, collisions: str) -> None:
    base = quiet_test_config()
    config = dataclasses.replace(base, sim=dataclasses.replace(base.sim, collisions=collisions))
    folder = untrained_policy(tmp_path, config)
    meta = minimal_runner.load_metadata(folder)
    assert meta["format"] == POLICY_FORMAT
    project_config = from_dict(EnvConfig, meta["env_config"], where="policy.json env_config")
    assert_same_model(minimal_runner.build_model(meta), build_model(project_config)[0])


def test_policy_json_carries_a_configured_line_search_tolerance(tmp_path) -> None:
    base = quiet_test_config()
    config = dataclasses.replace(base, sim=dataclasses.replace(base.sim, ls_tolerance=0.05))
    meta = minimal_runner.load_metadata(untrained_policy(tmp_path, config))
    assert build_model(config)[0].opt.ls_tolerance == pytest.approx(0.05)
    assert minimal_runner.build_model(meta).opt.ls_tolerance == pytest.approx(0.05)


def project_walk(folder: pathlib.Path, steps: int, command: np.ndarray) -> np.ndarray:
    """The project's C MuJoCo loop (``PolicyRunner`` + ``mj_step`` on ``build_model``'s model) from the
    standing pose without noise: ``[steps + 1, nq]`` qpos."""
    meta = json.loads((folder / "policy.json").read_text())
    config = from_dict(EnvConfig, meta["env_config"], where="policy.json env_config")
    model, layout = build_model(config)
    data = mujoco.MjData(model)
    data.qpos[:] = layout.qpos_stand
    data.ctrl[:] = layout.ctrl_stand
    mujoco.mj_forward(model, data)
    runner = PolicyRunner(folder, model)
    substeps = round(config.sim.control_dt / model.opt.timestep)
    qpos = [data.qpos.copy()]
    for _ in range(steps):
        runner.observe([data], command[None])
        runner.act([data])
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        qpos.append(data.qpos.copy())
    return np.asarray(qpos)


def test_first_50_steps_equal_the_project_runner(untrained: pathlib.Path) -> None:
    meta = minimal_runner.load_metadata(untrained)
    command = np.array([0.4, 0.0, 0.0, meta["nominal_command"][3], 1.0])
    ours = minimal_runner.walk(untrained, seconds=1.0, vx=0.4, k=1.0, min_height=-1.0)
    theirs = project_walk(untrained, 50, command)
    assert ours.qpos.shape == theirs.shape == (51, ours.model.nq)
    np.testing.assert_allclose(ours.qpos, theirs, rtol=0, atol=1e-9)
    assert np.abs(theirs[-1] - theirs[0]).max() > 0.01  # the policy did move the robot


def event_sums(events: list[minimal_runner.Event], after_s: float) -> dict[str, float]:
    """The minimal runner's events in the env's ``<kind>_<stat>_<foot>`` sums."""
    sums: dict[str, float] = {}
    for side in FEET:
        for kind in EVENT_KINDS:
            chosen = [e for e in events if e.kind == kind and FEET[e.foot] == side and e.time >= after_s]
            closed = [e for e in chosen if not math.isnan(e.impulse)]
            sums[f"{kind}_count_{side}"] = len(chosen)
            sums[f"{kind}_velocity_{side}"] = sum(e.velocity for e in chosen)
            sums[f"{kind}_closed_{side}"] = len(closed)
            sums[f"{kind}_peak_force_{side}"] = sum(e.peak_force for e in closed)
            sums[f"{kind}_impulse_{side}"] = sum(e.impulse for e in closed)
    return sums


@pytest.mark.parametrize("which", ["quiet", "untrained"])
def test_walk_and_impacts_equal_walk_mujoco(which: str, quiet_format2: pathlib.Path, untrained) -> None:
    """At 0.4 m/s, K = 1: five seconds of the shipped quiet policy (touchdowns), and the untrained
    policy until ``walk_mujoco`` calls its fall (re-contacts and touchdowns as it collapses). The
    minimal runner gives the same pelvis heights as ``qw_warp.evaluation.sim2sim.walk_mujoco`` and the same
    impact
    events as its Warp ``foot_statistics`` (counts, velocity sums, closed windows' peak force and
    impulse, per foot and kind)."""
    folder, seconds = (quiet_format2, 5.0) if which == "quiet" else (untrained, 3.0)
    recording, _ = walk_mujoco(folder, [Setting(vx=0.4, k=1.0)], episodes=1, seconds=seconds)
    done = np.flatnonzero(recording.done[:, 0])
    steps = int(done[0]) + 1 if done.size else len(recording.done)  # the rows up to the fall
    assert (which == "quiet") == (steps == len(recording.done))
    ours = minimal_runner.walk(folder, seconds=steps * recording.control_dt, vx=0.4, k=1.0, min_height=-1.0)
    assert len(ours.qpos) == steps + 1
    np.testing.assert_allclose(ours.qpos[1:, 2], recording.base_height[:steps, 0], rtol=0, atol=1e-9)
    mine = event_sums(ours.events, 0.0)
    if which == "quiet":
        assert not ours.fell
        assert mine["touchdown_count_left"] >= 5 and mine["touchdown_count_right"] >= 5
    else:
        assert mine["recontact_count_left"] + mine["recontact_count_right"] >= 3
    for name, value in mine.items():
        project = float(recording.column(name)[:steps, 0].sum())
        # the project's sums run in float32; a window still open at the end counts in neither
        assert project == pytest.approx(value, rel=1e-5, abs=1e-5), name
    assert ours.impact_velocity() > 0.1


# ---------------------------------------------------------------------------------- the shipped policy
def test_shipped_quiet_policy_lands_as_the_warp_evaluation_says() -> None:
    """The shipped quiet policy in the minimal runner at vx 0.4 m/s, K = 1, from the standing pose with
    noise-free observations: no fall over the evaluation's warm-up and measured span, and its pooled
    mean impact velocity (every event of both feet after the warm-up) within 2 % of the Warp
    evaluation's paired walk of the same setting (``report["sim2sim"]["quiet K=1"]["warp"]``, the
    walk the project's C MuJoCo runner is checked against). One walk each, not episodes: the paired
    walks differ only by the simulator and the runner, while 16 noisy episodes spread by about 2 %."""
    meta = json.loads((SHIPPED_QUIET / "policy.json").read_text())
    assert meta["format"] == POLICY_FORMAT and "simulation" in meta
    report = json.loads(REPORT.read_text())
    protocol = report["protocol"]
    warmup, duration = protocol["warmup_s"], protocol["duration_s"]
    walk = minimal_runner.walk(SHIPPED_QUIET, seconds=warmup + duration, vx=0.4, k=1.0)
    assert not walk.fell and walk.qpos[:, 2].min() > 0.45
    warp = report["sim2sim"]["quiet K=1"]["warp"]["both"]["impacts"]["velocity"]["mean"]
    ours = walk.impact_velocity(warmup)
    assert ours == pytest.approx(warp, rel=0.02), f"minimal runner {ours:.4f} m/s, Warp {warp:.4f} m/s"


def test_gait_clock_phase_and_terms_follow_policy_json(untrained: pathlib.Path) -> None:
    """The runner builds the observation from ``observation_terms`` in order, with the clock at the
    policy's period: the same first observation as the project's runner."""
    meta = minimal_runner.load_metadata(untrained)
    assert [t["name"] for t in meta["observation_terms"]][5] == "gait_clock"
    assert meta["gait"]["period_s"] == GaitConfig().period_s
    model = minimal_runner.build_model(meta)
    data = mujoco.MjData(model)
    data.qpos[:] = meta["simulation"]["initial_qpos"]
    data.qvel[:] = np.random.default_rng(0).normal(size=model.nv)
    command = np.array([0.3, -0.1, 0.2, 0.7, 0.5])
    ours = minimal_runner.Controller(untrained, meta, model, command)
    theirs = PolicyRunner(untrained, model)
    for step in (0, 7, 13):
        ours.steps = theirs.episode_step = step
        np.testing.assert_array_equal(ours.observation(data), theirs.observe_one(data, command))
