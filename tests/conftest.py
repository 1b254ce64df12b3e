"""Test setup: CPU JAX and Warp, the offline G1 model when ../shared/menagerie exists, and one JAX
compilation cache for the session."""

from __future__ import annotations

import atexit
import os
import pathlib
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The scripts the tests start import this checkout's packages, whatever else is installed (an editable
# install of another checkout, say).
_root = pathlib.Path(__file__).resolve().parents[1]
os.environ["PYTHONPATH"] = os.pathsep.join([str(_root), *filter(None, [os.environ.get("PYTHONPATH")])])
# The scripts the tests start (a dozen small training runs, benchmarks, evaluations) compile the same
# programs again and again: the network initialisers, the rollout, the update. A compilation cache
# shared by every process of the session, small programs included, loads them instead (executables
# are the same, so are the results). A fresh folder per session unless the caller names one.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _jax_cache = tempfile.mkdtemp(prefix="qw-warp-tests-jax-cache-")
    atexit.register(shutil.rmtree, _jax_cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _jax_cache
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
_shared = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and (_shared / "unitree_g1").is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
elif "MENAGERIE_ROOT" in os.environ:  # subprocess tests run in other folders
    os.environ["MENAGERIE_ROOT"] = os.path.abspath(os.environ["MENAGERIE_ROOT"])

import dataclasses  # noqa: E402

import warp as wp  # noqa: E402

from qw_warp.cli import mujoco_log  # noqa: E402

wp.config.log_level = wp.LOG_WARNING  # no banner, no module-load lines
mujoco_log(console=True)  # MuJoCo's warnings in the test output, never in MUJOCO_LOG.TXT

import pytest  # noqa: E402

from configs.env import EnvConfig, ObservationConfig, RandomizationConfig  # noqa: E402


def quiet_test_config(**overrides) -> EnvConfig:
    """The default env with randomisation, pushes and observation noise off (deterministic tests)."""
    config = EnvConfig(
        randomization=RandomizationConfig(friction=False, added_mass=False, push=False, init_joint_noise=0.0),
        observations=ObservationConfig(noise=False),
    )
    return dataclasses.replace(config, **overrides)


@pytest.fixture(scope="session")
def untrained_policy_folder(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A small untrained format-2 ``quiet`` policy for the test env
    (``test_sim2sim.write_untrained_policy``), written once per session: read it, never change it."""
    from test_sim2sim import write_untrained_policy

    folder = tmp_path_factory.mktemp("untrained-policy")
    write_untrained_policy(folder)
    return folder


@pytest.fixture(scope="session")
def warp_cpu():
    wp.init()
    return wp.get_device("cpu")
