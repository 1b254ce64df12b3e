"""Export a training run's policy: ``RUN_DIR/policy.onnx`` and ``RUN_DIR/policy.json``.

    python scripts/export_onnx.py runs/quiet-20261214-101500

The ONNX graph holds the observation normalisation, the estimator encoder and the actor; it is
checked against the JAX policy with onnxruntime (to 1e-5) before anything is written.
"""

from __future__ import annotations

import dataclasses
import pathlib

import tyro

from qw_warp.cli import run
from qw_warp.train import export_run


@dataclasses.dataclass(frozen=True)
class ExportArgs:
    run_dir: tyro.conf.Positional[pathlib.Path]
    """The training run folder (holds config.json and checkpoints/)."""


def main(args: ExportArgs) -> None:
    onnx_path, json_path, error = export_run(args.run_dir)
    print(f"wrote {onnx_path} and {json_path} (max |onnx - jax| = {error:.1e})")


if __name__ == "__main__":
    run(main, ExportArgs, description=__doc__)
