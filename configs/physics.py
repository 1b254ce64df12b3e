"""Named physics settings: presets of ``SimConfig`` and the ``PRESET:field=value,...`` text that names
one with fields changed (``scripts/bench_physics.py --settings``, ``scripts/physics_guard.py``).

    parse_setting("old")                          # the physics every shipped policy was trained with
    parse_setting("new:cone=elliptic,njmax=128")  # the walking collision set, two fields changed
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Literal

from configs.env import SimConfig
from configs.validation import validate
from qw_warp.errors import ConfigError

OLD = SimConfig(
    collisions="full",
    nconmax=64,
    njmax=400,
    cone="pyramidal",
    iterations=10,
    ls_iterations=20,
    tolerance=1e-8,
    ls_tolerance=0.01,
)
"""The physics of every shipped policy's training (written out: it stays put when the defaults move)."""

PRESETS: dict[str, SimConfig] = {
    "old": OLD,
    "new": dataclasses.replace(OLD, collisions="walking", nconmax=40, njmax=256),  # SimConfig's defaults
}
"""Named settings. ``new``'s budgets, from the largest needs measured on the CPU (2026-12-16, MuJoCo
Warp on Warp's CPU device, 64 worlds, 50 control steps after 150 of each stream; C MuJoCo, 300 s of
random actions with std 0.5, 1 and 2 and fallen robots left on the floor for 1 s): 28 contacts in one
world (both soles flat: 14 capsules x 2 contacts each), 20 per world pooled over the batch, 112 rows
in one world (28 x 4 for pyramidal condim 3) in MuJoCo Warp, 160 rows in C MuJoCo's wildest flailing;
and training with the ``full`` set at 8192 worlds overflowed 192 rows. ``nconmax`` 40 is 1.4 x 28 (a
batch in which every world stands on two flat feet), ``njmax`` 256 is 1.6 x 160 and above the 192
that overflowed. ``scripts/bench_physics.py`` on the GPU measures the same needs at 8192 worlds and
recommends budgets from them."""


def parse_setting(text: str) -> SimConfig:
    """``PRESET`` or ``PRESET:field=value,field=value`` as a ``SimConfig``.

    Raises:
        ConfigError: on an unknown preset or field, a value that is not of the field's type or one
            outside the field's range (``configs.validation``).
    """
    preset, _, overrides = text.partition(":")
    if preset not in PRESETS:
        raise ConfigError(f"setting {text!r}: unknown preset {preset!r} (presets: {', '.join(PRESETS)})")
    hints = typing.get_type_hints(SimConfig)
    fields = {f.name for f in dataclasses.fields(SimConfig)}
    changes: dict[str, Any] = {}
    for item in filter(None, overrides.split(",")):
        name, equals, value = item.partition("=")
        if not equals or name not in fields:
            raise ConfigError(f"setting {text!r}: {item!r} is not FIELD=VALUE of a SimConfig field")
        hint = hints[name]
        if typing.get_origin(hint) is Literal:
            if value not in typing.get_args(hint):
                raise ConfigError(f"setting {text!r}: {name} must be one of {typing.get_args(hint)}")
            changes[name] = value
        else:
            try:
                changes[name] = hint(value)
            except ValueError:
                raise ConfigError(f"setting {text!r}: {name}={value!r} is not a {hint.__name__}") from None
    sim = dataclasses.replace(PRESETS[preset], **changes)
    validate(sim, f"setting {text!r}: ")
    return sim
