"""Export a training run's policy: ``RUN_DIR/policy.onnx`` and ``RUN_DIR/policy.json``.

    python scripts/export_onnx.py runs/quiet-20261214-101500

The ONNX graph holds the observation normalisation, the estimator encoder and the actor; it is
checked against the JAX policy with onnxruntime (to 1e-5), and both files with the one check of a policy
folder (``qw_warp.policy.folder``), before anything is written. ``RUN_DIR`` must be a run folder (a
valid ``config.json`` and a checkpoint) that this process can write in.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated

import tyro

from qw_warp.checks import check_output_dir
from qw_warp.cli import run
from qw_warp.training.run_folder import check_run_folder


@dataclasses.dataclass(frozen=True)
class ExportArgs:
    run_dir: tyro.conf.Positional[Annotated[pathlib.Path, tyro.conf.arg(metavar="RUN_DIR")]]
    """The training run folder (holds config.json and checkpoints/)."""


def main(args: ExportArgs) -> None:
    check_run_folder(args.run_dir, "RUN_DIR", needs_checkpoint=True)
    check_output_dir(args.run_dir, "RUN_DIR")
    # Imported once the input is checked: bad input is refused without the seconds it takes to load.
    from qw_warp.training.train import export_run

    onnx_path, json_path, error = export_run(args.run_dir)
    print(f"wrote {onnx_path} and {json_path} (max |onnx - jax| = {error:.1e})")


if __name__ == "__main__":
    run(main, ExportArgs, description=__doc__)
