"""The paper's three policies as short overrides of the base environment (Section 3.1).

The paper's comparison is controlled: the three variants have the same rewards, observations,
networks, PPO settings, domain randomisation, worlds, env steps and seeds, and differ in Eq. 12 and
its input alone (``tests/test_configs.py`` checks that nothing else differs):

* ``quiet``: the proposed method: Eq. 12 on the fastest-descending sole corner (Eq. 2) weighted by the
  lowest corner's height, K ~ U[0, 1] resampled at every reset (Section 2.4).
* ``baseline``: no Eq. 12 (its scale is 0; the K command is 0, as it is trained and deployed).
* ``ablation``: Eq. 12 on the foot's centre-of-mass velocity weighted by the centre of mass's height,
  K fixed at 1 from the first iteration.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from configs.env import EnvConfig, NoisePenaltyConfig


def quiet() -> EnvConfig:
    return EnvConfig()


def baseline() -> EnvConfig:
    base = EnvConfig()
    return dataclasses.replace(
        base,
        rewards=dataclasses.replace(base.rewards, noise_penalty=0.0),
        noise_penalty=NoisePenaltyConfig(k_mode="fixed", k_fixed=0.0),
    )


def ablation() -> EnvConfig:
    return dataclasses.replace(
        EnvConfig(), noise_penalty=NoisePenaltyConfig(velocity_source="com", k_mode="fixed", k_fixed=1.0)
    )


VARIANTS = {"quiet": quiet, "baseline": baseline, "ablation": ablation}

VARIANT_FIELDS = (
    "rewards.noise_penalty",
    "noise_penalty.velocity_source",
    "noise_penalty.k_mode",
    "noise_penalty.k_min",
    "noise_penalty.k_max",
    "noise_penalty.k_fixed",
    "noise_penalty.scale_ramp_iterations",
)
"""The ``EnvConfig`` fields (dotted) in which the runs of one batch may differ: Eq. 12's scale, its input
(sole corners or the foot's centre of mass), how K is drawn, and Eq. 12's scale ramp. Everything else is
shared, so a batch is a controlled comparison by construction (``qw_warp.sim.env.QuietWalkEnv`` takes
one world group per run and makes these per-world parameters of the same kernels)."""


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, f"{name}."))
        else:
            out[name] = value
    return out


def shared_fields(config: EnvConfig) -> dict[str, Any]:
    """``config`` as flat dotted fields, less :data:`VARIANT_FIELDS`."""
    return {k: v for k, v in _flat(dataclasses.asdict(config)).items() if k not in VARIANT_FIELDS}


def differing_shared_fields(configs: Sequence[EnvConfig]) -> list[str]:
    """The dotted fields outside :data:`VARIANT_FIELDS` in which any of ``configs`` differs from the first."""
    first = shared_fields(configs[0])
    differ: list[str] = []
    for config in configs[1:]:
        fields = shared_fields(config)
        differ += [k for k in first if fields[k] != first[k] and k not in differ]
    return differ
