"""The policies shipped in ``policies/`` still load with this code, build the observation their ONNX
file takes, and act in a short C MuJoCo walk without falling (what a user runs before a robot); the
reference policy in ``policies/reference/`` is Unitree's files unchanged."""

from __future__ import annotations

import hashlib
import pathlib
import re

import jax.numpy as jnp
import numpy as np
import onnxruntime
import pytest

from qw_warp.evaluation.evaluate import Setting, summarize
from qw_warp.evaluation.sim2sim import walk_mujoco
from qw_warp.policy.jax_policy import load_policy
from qw_warp.policy.unitree import check_unitree_folder

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = sorted(path.parent for path in (ROOT / "policies").glob("*/policy.onnx"))


def test_every_variant_is_shipped() -> None:
    assert [folder.name for folder in SHIPPED] == ["ablation", "baseline", "quiet"]


@pytest.mark.parametrize("folder", SHIPPED, ids=[folder.name for folder in SHIPPED])
def test_shipped_policy_loads_and_matches_its_onnx(folder: pathlib.Path) -> None:
    policy = load_policy(folder)
    assert policy.variant == folder.name
    config = policy.env_config  # raises if the observation layout no longer matches the ONNX input
    assert config.gait.clock == (policy.num_obs == 49)
    shape = (3, policy.history_length, policy.num_obs)
    history = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    session = onnxruntime.InferenceSession(str(folder / "policy.onnx"), providers=["CPUExecutionProvider"])
    expected, _velocity_estimate = session.run(None, {"history": history})
    np.testing.assert_allclose(np.asarray(policy.actions(jnp.asarray(history))), expected, atol=1e-4)


def test_shipped_quiet_policy_walks_in_c_mujoco() -> None:
    policy = ROOT / "policies" / "quiet"
    recording, _ = walk_mujoco(policy, [Setting(vx=0.4, k=1.0)], episodes=2, seconds=4.0)
    summary = summarize(recording, 0, 1.0, tuple(f"j{j}" for j in range(12)), 0.1)
    assert summary["falls"] == 0
    assert summary["tracking"]["vx"]["mean"] > 0.3
    assert all(summary["impacts"][side]["touchdown"]["events"] >= 4 for side in ("left", "right"))


def test_reference_policy_is_unitrees_files_unchanged() -> None:
    """policies/reference/unitree-g1-velocity-v0 holds Unitree's files with the hashes SOURCE.md gives
    (git blob and sha256 of the upstream commit), its licence and notice, and reads as a policy."""
    folder = ROOT / "policies" / "reference" / "unitree-g1-velocity-v0"
    rows = re.findall(
        r"^\| `([^`]+)` \| `[^`]+` \| `([0-9a-f]{40})` \| `([0-9a-f]{64})` \|$",
        (folder / "SOURCE.md").read_text(),
        re.M,
    )
    assert sorted(name for name, _, _ in rows) == ["LICENSE", "exported/policy.onnx", "params/deploy.yaml"]
    for name, blob, sha256 in rows:
        data = (folder / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == sha256, name
        assert hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest() == blob, name
    assert "Apache License" in (folder / "LICENSE").read_text()
    assert "e72a072c4db68b79a816b3b89bf3b6a0525d113e" in (folder / "NOTICE").read_text()
    deploy = check_unitree_folder(folder, "POLICY")
    assert (deploy.observation_size, len(deploy.joint_names), deploy.step_dt) == (480, 29, 0.02)
