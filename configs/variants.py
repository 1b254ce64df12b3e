"""The paper's three policies as short overrides of the base environment (Section 3.1).

* ``quiet``: the proposed method: corner velocities (Eq. 2), noise penalty (Eq. 12), K ~ U[0, 1]
  resampled at every reset (Section 2.4).
* ``baseline``: HOMIE-style walking without the noise penalty (K is fixed at 0 in the command).
* ``ablation``: the penalty on the foot's centre-of-mass velocity instead of the corners, K fixed at 1.
"""

from __future__ import annotations

import dataclasses

from configs.env import EnvConfig, NoisePenaltyConfig, RewardScales


def quiet() -> EnvConfig:
    return EnvConfig()


def baseline() -> EnvConfig:
    return EnvConfig(
        rewards=RewardScales(noise_penalty=0.0),
        noise_penalty=NoisePenaltyConfig(k_mode="fixed", k_fixed=0.0),
    )


def ablation() -> EnvConfig:
    return dataclasses.replace(
        EnvConfig(), noise_penalty=NoisePenaltyConfig(velocity_source="com", k_mode="fixed", k_fixed=1.0)
    )


VARIANTS = {"quiet": quiet, "baseline": baseline, "ablation": ablation}
