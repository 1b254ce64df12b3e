"""Typed configs to JSON and back, including files written by earlier versions."""

from __future__ import annotations

import pytest

from configs.env import EnvConfig, GaitConfig
from configs.ppo import PPOConfig
from configs.serialize import from_dict, to_dict
from configs.train import TrainConfig
from qw_warp.errors import ConfigError


def test_round_trip_keeps_every_field() -> None:
    config = TrainConfig(env=EnvConfig(gait=GaitConfig(period_s=0.7)), ppo=PPOConfig(latent_dim=8))
    assert from_dict(TrainConfig, to_dict(config)) == config


def test_a_file_from_before_a_field_existed_means_what_it_meant_then() -> None:
    saved = to_dict(TrainConfig())
    penalty = saved["env"]["noise_penalty"]
    del saved["env"]["gait"], penalty["k_curriculum"], penalty["touchdown_min_air_s"]
    del saved["ppo"]["max_action_std"], saved["ppo"]["normalize_commands"]
    old = from_dict(TrainConfig, saved)
    assert old.env.gait.clock is False  # no clock: its policy observes 47 values
    assert old.env.noise_penalty.k_curriculum is False
    assert old.env.noise_penalty.touchdown_min_air_s == 0.0  # every contact onset was a touchdown
    assert old.ppo.max_action_std is None
    assert old.ppo.normalize_commands is True  # running statistics on the commands, as it trained
    with_clock = to_dict(TrainConfig())
    del with_clock["env"]["gait"]["k_relief"]
    assert from_dict(TrainConfig, with_clock).env.gait.k_relief == 0.0  # the clock paid at every K
    # A missing field without a legacy value takes today's default.
    del saved["env"]["sim"]["njmax"]
    assert from_dict(TrainConfig, saved).env.sim.njmax == EnvConfig().sim.njmax


def test_unknown_field_is_a_clear_error() -> None:
    saved = to_dict(EnvConfig())
    saved["rewards"]["loudness"] = 1.0
    with pytest.raises(ConfigError, match=r"config.rewards: unknown field\(s\) loudness"):
        from_dict(EnvConfig, saved)


def test_the_variants_differ_in_eq12_and_its_input_alone() -> None:
    """The paper's controlled comparison: the same rewards, observations, commands, randomisation,
    physics and termination; only Eq. 12's scale and the noise penalty's velocity source and K differ."""
    from configs.variants import VARIANTS

    configs = {name: to_dict(make()) for name, make in VARIANTS.items()}
    quiet = configs["quiet"]
    for name, config in configs.items():
        for section, value in config.items():
            if section == "noise_penalty":
                continue
            if section == "rewards":
                rest = {k: v for k, v in value.items() if k != "noise_penalty"}
                assert rest == {k: v for k, v in quiet["rewards"].items() if k != "noise_penalty"}, name
            else:
                assert value == quiet[section], (name, section)
        penalty = {
            k: v
            for k, v in config["noise_penalty"].items()
            if k not in ("velocity_source", "k_mode", "k_fixed")
        }
        assert penalty == {
            k: v
            for k, v in quiet["noise_penalty"].items()
            if k not in ("velocity_source", "k_mode", "k_fixed")
        }
    assert configs["baseline"]["rewards"]["noise_penalty"] == 0.0
    assert (
        configs["baseline"]["noise_penalty"]["k_mode"] == "fixed"
        and configs["baseline"]["noise_penalty"]["k_fixed"] == 0.0
    )
    ablation = configs["ablation"]["noise_penalty"]
    assert (
        ablation["velocity_source"] == "com" and ablation["k_mode"] == "fixed" and ablation["k_fixed"] == 1.0
    )
    assert not ablation["k_curriculum"]  # K = 1 from the first iteration
    assert (
        quiet["noise_penalty"]["velocity_source"] == "corners"
        and quiet["noise_penalty"]["k_mode"] == "uniform"
    )
    assert (
        quiet["gait"]["k_relief"] == 0.0 and quiet["gait"]["free_descent"]
    )  # K reaches the reward only via Eq. 12
