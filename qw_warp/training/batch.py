"""The runs of a batch (``train_warp.py --runs``): each run's name, config and folder, and the rule of what
they may differ in. Nothing here imports JAX or Warp, so that the command line is checked before either
loads."""

from __future__ import annotations

import dataclasses
import pathlib

from configs.train import TrainConfig
from configs.variants import differing_shared_fields
from qw_warp.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Run:
    """One run of a batch: its name, its fully resolved config and its folder."""

    name: str
    config: TrainConfig
    run_dir: pathlib.Path


def check_batch(runs: list[Run]) -> None:
    """Raise ``ConfigError`` unless the runs may train as one batch: distinct names, and configs equal
    in every field but the variant (``config``), the seed and ``configs.variants.VARIANT_FIELDS`` (the
    env's per-world parameters)."""
    names = [run.name for run in runs]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ConfigError(
            f"--runs names {', '.join(duplicates)} more than once; every run needs its own name"
        )
    first = runs[0].config
    for run in runs[1:]:
        differ = [
            f.name
            for f in dataclasses.fields(TrainConfig)
            if f.name not in ("config", "seed", "env")
            and getattr(run.config, f.name) != getattr(first, f.name)
        ]
        if differ:
            raise ConfigError(
                f"run {run.name} differs from {runs[0].name} in {', '.join(differ)}, which every run of "
                "a batch shares"
            )
    differ = differing_shared_fields([run.config.env for run in runs])
    if differ:
        raise ConfigError(
            "the runs of a batch may differ only in their variant, seed and Eq. 12's scale ramp; these "
            f"differ too: env.{', env.'.join(differ)}"
        )
