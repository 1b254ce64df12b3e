"""Typed configuration: the environment (``configs.env``), PPO (``configs.ppo``) and the paper's variants."""

from __future__ import annotations

from configs.env import EnvConfig
from configs.variants import VARIANTS
from qw_warp.errors import ConfigError


def get_env_config(name: str) -> EnvConfig:
    """The environment configuration of a named variant (``quiet``, ``baseline`` or ``ablation``)."""
    try:
        return VARIANTS[name]()
    except KeyError:
        raise ConfigError(f"unknown config {name!r}; expected one of {', '.join(VARIANTS)}") from None
