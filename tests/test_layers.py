"""The package's layers (``qw_warp/__init__.py``) are kept by import-linter's contracts in
``pyproject.toml``: the tree as it is passes them, and an import that crosses a layer, or brings JAX
into the robot runner, breaks them (as CI's ``lint-imports`` would fail)."""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LINT_IMPORTS = shutil.which("lint-imports", path=str(pathlib.Path(sys.executable).parent))


def lint_imports(tree: pathlib.Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` over the packages in ``tree`` (their copies, not the installed ones)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run(
        [LINT_IMPORTS, "--config", str(tree / "pyproject.toml"), "--no-cache"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )


@pytest.fixture
def tree(tmp_path: pathlib.Path) -> pathlib.Path:
    for name in ("qw_warp", "configs"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def add_line(path: pathlib.Path, line: str) -> None:
    path.write_text(path.read_text() + f"\n{line}  # noqa\n")


pytestmark = pytest.mark.skipif(LINT_IMPORTS is None, reason="import-linter is not installed (the dev extra)")


def test_the_tree_keeps_every_contract(tree: pathlib.Path) -> None:
    result = lint_imports(tree)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("robot/g1_runner.py", "import jax", "neither JAX, Warp nor MuJoCo"),
        ("robot/g1_dds.py", "import mujoco", "neither JAX, Warp nor MuJoCo"),
        ("policy/folder.py", "from qw_warp.sim import metadata", "neither JAX, Warp nor MuJoCo"),
        ("sim/metrics.py", "from qw_warp.training import train", "layers"),
        ("policy/onnx_policy.py", "from qw_warp.evaluation import report", "layers"),
        ("training/train.py", "from qw_warp.evaluation import evaluate", "layers"),
        ("kernels/gait.py", "from qw_warp.sim import env", "kernels import nothing"),
        ("checks.py", "from qw_warp.policy import folder", "The ground"),
    ],
)
def test_an_import_across_a_layer_breaks_a_contract(
    tree: pathlib.Path, module: str, line: str, contract: str
) -> None:
    add_line(tree / "qw_warp" / module, line)
    result = lint_imports(tree)
    assert result.returncode != 0
    broken = [row for row in result.stdout.splitlines() if row.endswith("BROKEN")]
    assert any(contract in row for row in broken), result.stdout
