"""The runs of a batch as the command line names them (``train_warp.py --runs``).

An entry is ``[NAME=]VARIANT:SEED[:ramp=N]``: the variant (``configs.variants``), the seed of the run's
networks and random streams, and optionally Eq. 12's scale ramp (``NoisePenaltyConfig.
scale_ramp_iterations``, iterations), so that a ramped ``quiet``/``ablation`` pair can train beside the
paper's unramped one. Those are all an entry may set: everything else is shared by every run of the
batch and set by the ordinary flags. The default name is ``VARIANT_sSEED``, with ``_rampN`` when a
ramp is given: ``quiet_s0``, ``ablation_s1_ramp400``.
"""

from __future__ import annotations

import dataclasses
import re

from configs.variants import VARIANTS
from qw_warp.errors import ConfigError

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
"""A run name: a folder name that needs no quoting."""


@dataclasses.dataclass(frozen=True)
class RunEntry:
    """One run of a batch."""

    name: str
    variant: str
    """``quiet``, ``baseline`` or ``ablation``."""
    seed: int
    scale_ramp_iterations: int | None = None
    """Eq. 12's scale ramp of this run; ``None``: the one every run gets from the flags."""

    def text(self) -> str:
        """The entry as the command line writes it."""
        ramp = "" if self.scale_ramp_iterations is None else f":ramp={self.scale_ramp_iterations}"
        return f"{self.name}={self.variant}:{self.seed}{ramp}"


def parse_run_entry(text: str) -> RunEntry:
    """The entry ``text`` (see the module docstring).

    Raises:
        ConfigError: naming the entry and what is wrong with it: an unknown variant, a seed that is not
            a non-negative integer, a ramp that is not one, a bad name, or a setting other than
            ``ramp`` (every other field is the batch's, shared by every run).
    """
    where = f"--runs entry {text!r}"
    name, sep, spec = text.partition("=") if "=" in text.split(":", 1)[0] else ("", "", text)
    parts = spec.split(":")
    if len(parts) < 2 or not parts[0] or not parts[1]:
        raise ConfigError(f"{where} is not [NAME=]VARIANT:SEED[:ramp=N] (e.g. quiet:0)")
    variant, seed_text, *options = parts
    if variant not in VARIANTS:
        raise ConfigError(f"{where}: unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")
    if not seed_text.isdigit():
        raise ConfigError(f"{where}: the seed must be a non-negative integer, got {seed_text!r}")
    ramp = None
    for option in options:
        key, _, value = option.partition("=")
        if key != "ramp":
            raise ConfigError(
                f"{where} sets {key!r}, which every run of a batch shares: an entry sets only its "
                "variant, its seed and ramp=N (Eq. 12's scale ramp); set the rest with the ordinary flags"
            )
        if not value.isdigit():
            raise ConfigError(f"{where}: ramp must be a non-negative integer of iterations, got {value!r}")
        ramp = int(value)
    if sep and not NAME.fullmatch(name):
        raise ConfigError(f"{where}: the name {name!r} must be letters, digits, '_', '.' and '-'")
    default = f"{variant}_s{int(seed_text)}" + ("" if ramp is None else f"_ramp{ramp}")
    return RunEntry(name=name or default, variant=variant, seed=int(seed_text), scale_ramp_iterations=ramp)


def parse_run_entries(texts: tuple[str, ...] | list[str]) -> list[RunEntry]:
    """Every entry of ``--runs``, with distinct names.

    Raises:
        ConfigError: for the first bad entry, or for a name given twice.
    """
    entries = [parse_run_entry(text) for text in texts]
    names = [entry.name for entry in entries]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ConfigError(
            f"--runs names {', '.join(duplicates)} more than once; give each run its own seed or name "
            "(NAME=VARIANT:SEED)"
        )
    return entries
