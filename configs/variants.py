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
