"""Range and finiteness rules for every numeric and tuple field of the configs, checked before a run
starts (``configs.env``, ``configs.ppo``, ``configs.train``).

:data:`RULES` is one table: for each config dataclass, a rule per field. :func:`validate` walks a
config (nested dataclasses and tuples of them included), checks every field against its rule, the
``Literal`` fields against their choices (a hand-edited ``config.json`` is not checked by tyro) and the
pairs of :data:`ORDERED` against each other, and raises ``ConfigError`` naming the flag as the user
types it::

    --ppo.learning-rate must be a finite number > 0, got nan

``tests/test_validation.py`` fails for a numeric or tuple field without a rule, so a field added later
gets one. Scripts check their own argument dataclasses with :func:`check_fields` and the rule types here.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Mapping
from typing import Any, Literal

from configs.env import (
    CommandConfig,
    EnvConfig,
    GaitConfig,
    JointGroupGains,
    NoisePenaltyConfig,
    ObservationConfig,
    RandomizationConfig,
    RewardScales,
    RobotConfig,
    SimConfig,
    TerminationConfig,
)
from configs.ppo import PPOConfig
from configs.train import TrainConfig
from qw_warp.errors import ConfigError


def flag_name(prefix: str, field: str) -> str:
    """The flag tyro makes of ``field`` under ``prefix`` (``"--ppo."``, ``"learning_rate"``); under a
    prefix that is no flag (a field of a file, ``"env_config."``) the field keeps its name."""
    return prefix + (field.replace("_", "-") if prefix.startswith("--") else field)


@dataclasses.dataclass(frozen=True)
class Number:
    """An int or float (not a bool) that is finite and within ``[low, high]``.

    ``low_open`` / ``high_open`` exclude the bound, ``integer`` asks for an int, ``optional`` also
    accepts ``None``.
    """

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    optional: bool = False

    def describe(self) -> str:
        """``"a finite number > 0"``, ``"an integer >= 1"``, ``"a finite number in [0, 1]"``, ..."""
        kind = "an integer" if self.integer else "a finite number"
        if math.isinf(self.low) and math.isinf(self.high):
            text = kind
        elif math.isinf(self.high):
            text = f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        elif math.isinf(self.low):
            text = f"{kind} {'<' if self.high_open else '<='} {self.high:g}"
        else:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            text = f"{kind} in {left}{self.low:g}, {self.high:g}{right}"
        return f"{text} or None" if self.optional else text

    def accepts(self, value: object) -> bool:
        if value is None:
            return self.optional
        if isinstance(value, bool) or not isinstance(value, int if self.integer else int | float):
            return False
        if not math.isfinite(value):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def check(self, value: object, flag: str) -> None:
        if not self.accepts(value):
            raise ConfigError(f"{flag} must be {self.describe()}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class Interval:
    """A ``(low, high)`` pair, each end obeying ``bound``, with ``low <= high``."""

    bound: Number

    def check(self, value: object, flag: str) -> None:
        if not (isinstance(value, tuple) and len(value) == 2 and all(map(self.bound.accepts, value))):
            raise ConfigError(
                f"{flag} must be two numbers LOW HIGH, each {self.bound.describe()}, got {value!r}"
            )
        if value[0] > value[1]:
            raise ConfigError(f"{flag} must have LOW <= HIGH, got {value[0]!r} > {value[1]!r}")


@dataclasses.dataclass(frozen=True)
class Name:
    """A non-empty string (a body, joint or geom name, or part of one)."""

    def check(self, value: object, flag: str) -> None:
        if not (isinstance(value, str) and value.strip()):
            raise ConfigError(f"{flag} must be a non-empty name, got {value!r}")


@dataclasses.dataclass(frozen=True)
class NamedValue:
    """A ``(name, value)`` pair: a :class:`Name` and a value obeying ``value``."""

    value: Number

    def check(self, value: object, flag: str) -> None:
        if not (isinstance(value, tuple) and len(value) == 2):
            raise ConfigError(f"{flag} must be a pair NAME VALUE, got {value!r}")
        Name().check(value[0], f"{flag} name")
        self.value.check(value[1], f"{flag} ({value[0]})")


@dataclasses.dataclass(frozen=True)
class Record:
    """A config dataclass whose own fields are checked by :data:`RULES` (an entry of a tuple)."""

    def check(self, value: object, flag: str) -> None:
        if not dataclasses.is_dataclass(value) or isinstance(value, type):
            raise ConfigError(f"{flag} must be a config record, got {value!r}")
        validate(value, f"{flag}.")


@dataclasses.dataclass(frozen=True)
class Each:
    """A tuple of at least ``min_length`` entries, each obeying ``item`` (``unique``: no repeats)."""

    item: Number | Name | NamedValue | Record
    min_length: int = 1
    unique: bool = False

    def check(self, value: object, flag: str) -> None:
        if not isinstance(value, tuple) or len(value) < self.min_length:
            raise ConfigError(f"{flag} must hold at least {self.min_length} value(s), got {value!r}")
        for i, entry in enumerate(value):
            self.item.check(entry, f"{flag}[{i}]")
        repeated = [i for i, entry in enumerate(value) if entry in value[:i]] if self.unique else []
        if repeated:
            i = repeated[0]
            raise ConfigError(f"{flag} must not repeat an entry ({flag}[{i}] repeats {value[i]!r})")


Rule = Number | Interval | Name | NamedValue | Record | Each

FINITE = Number()
POSITIVE = Number(low=0.0, low_open=True)
NON_NEGATIVE = Number(low=0.0)
UNIT = Number(low=0.0, high=1.0)
"""A probability, fraction or K: in [0, 1]."""
COUNT = Number(low=1, integer=True)
NAMES = Each(Name(), unique=True)

RULES: Mapping[type, Mapping[str, Rule]] = {
    TrainConfig: {
        "num_envs": COUNT,
        "iterations": COUNT,
        "timesteps": Number(low=1, integer=True, optional=True),
        "max_minutes": Number(low=0.0, low_open=True, optional=True),
        "seed": Number(low=0, integer=True),
        "checkpoint_every": COUNT,
        "keep_checkpoints": COUNT,
        "log_every": COUNT,
    },
    PPOConfig: {
        "num_steps": COUNT,
        "num_epochs": COUNT,
        "num_minibatches": COUNT,
        "clip_epsilon": POSITIVE,
        "gamma": UNIT,
        "gae_lambda": UNIT,
        "learning_rate": POSITIVE,
        "desired_kl": POSITIVE,
        "max_grad_norm": POSITIVE,
        "value_coef": NON_NEGATIVE,
        "entropy_coef": NON_NEGATIVE,
        "estimator_coef": NON_NEGATIVE,
        "init_action_std": POSITIVE,
        "max_action_std": Number(low=0.0, low_open=True, optional=True),
        "latent_dim": COUNT,
        "encoder_hidden": Each(COUNT),
        "actor_hidden": Each(COUNT),
        "critic_hidden": Each(COUNT),
        "normalizer_epsilon": POSITIVE,
        "observation_clip": Number(low=0.0, low_open=True, optional=True),
    },
    SimConfig: {
        "timestep": POSITIVE,
        "substeps": COUNT,
        "iterations": COUNT,
        "ls_iterations": COUNT,
        "tolerance": NON_NEGATIVE,
        "ls_tolerance": NON_NEGATIVE,
        "nconmax": COUNT,
        "njmax": COUNT,
    },
    RobotConfig: {
        "foot_bodies": NAMES,
        "foot_geom_prefix": NAMES,
        "leg_joints": NAMES,
        "standing_pose": Each(NamedValue(FINITE), min_length=0, unique=True),
        "standing_height": POSITIVE,
        "action_scale": POSITIVE,
        "action_clip": POSITIVE,
        "gains": Each(Record(), unique=True),
    },
    JointGroupGains: {"kp": NON_NEGATIVE, "kd": NON_NEGATIVE, "effort_limit": POSITIVE},
    RewardScales: {
        "track_lin_vel_x": FINITE,
        "track_lin_vel_y": FINITE,
        "track_ang_vel_z": FINITE,
        "base_height": FINITE,
        "torques": FINITE,
        "lin_vel_z": FINITE,
        "orientation": FINITE,
        "ang_vel_xy": FINITE,
        "self_collisions": FINITE,
        "foot_slip": FINITE,
        "feet_air_time": FINITE,
        "action_rate": FINITE,
        "hip_deviation": FINITE,
        "noise_penalty": FINITE,
        "gait_contact": FINITE,
        "feet_phase": FINITE,
        "termination": FINITE,
        "tracking_sigma": POSITIVE,
        "lateral_tracking_sigma": POSITIVE,
        "yaw_tracking_sigma": POSITIVE,
        "height_tracking_sigma": POSITIVE,
        "air_time_target": NON_NEGATIVE,
        "deviation_joints": Each(Name(), min_length=0, unique=True),
    },
    GaitConfig: {
        "period_s": POSITIVE,
        "stance_fraction": Number(low=0.0, high=1.0, low_open=True, high_open=True),
        "swing_height": NON_NEGATIVE,
        "height_sigma": POSITIVE,
        "k_relief": UNIT,
    },
    NoisePenaltyConfig: {
        "h_max": POSITIVE,
        "k_min": UNIT,
        "k_max": UNIT,
        "k_fixed": UNIT,
        "contact_force_threshold": NON_NEGATIVE,
        "touchdown_min_air_s": NON_NEGATIVE,
        "impact_window_s": POSITIVE,
        "k_curriculum_step": Number(low=0.0, high=1.0, low_open=True),
        "k_curriculum_tracking": UNIT,
        "k_curriculum_fall_rate": UNIT,
        "scale_ramp_iterations": Number(low=0, integer=True),
    },
    CommandConfig: {
        "vx": Interval(FINITE),
        "vy": Interval(FINITE),
        "yaw_rate": Interval(FINITE),
        "base_height": Interval(POSITIVE),
        "nominal_base_height": POSITIVE,
        "resample_interval_s": POSITIVE,
        "standing_probability": UNIT,
    },
    RandomizationConfig: {
        "friction_range": Interval(NON_NEGATIVE),
        "added_mass_range": Interval(FINITE),
        "push_interval_s": POSITIVE,
        "push_force": NON_NEGATIVE,
        "push_duration_s": Interval(NON_NEGATIVE),
        "push_velocity": NON_NEGATIVE,
        "init_joint_noise": NON_NEGATIVE,
    },
    ObservationConfig: {
        "history_length": COUNT,
        "ang_vel_scale": POSITIVE,
        "joint_pos_scale": POSITIVE,
        "joint_vel_scale": POSITIVE,
        "command_scale": Each(POSITIVE),
        "ang_vel_noise": NON_NEGATIVE,
        "gravity_noise": NON_NEGATIVE,
        "joint_pos_noise": NON_NEGATIVE,
        "joint_vel_noise": NON_NEGATIVE,
    },
    TerminationConfig: {
        "episode_length_s": POSITIVE,
        "min_base_height": NON_NEGATIVE,
        "max_tilt": Number(low=0.0, high=math.pi, low_open=True),
    },
}
"""The rule of every numeric and tuple field, per config dataclass."""

ORDERED: tuple[tuple[type, str, str], ...] = (
    (PPOConfig, "init_action_std", "max_action_std"),
    (NoisePenaltyConfig, "k_min", "k_max"),
    (EnvConfig, "termination.min_base_height", "robot.standing_height"),
    (EnvConfig, "termination.min_base_height", "commands.nominal_base_height"),
)
"""Fields of one config (dotted paths below it) whose values must not decrease in this order."""


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def check_fields(obj: object, rules: Mapping[str, Rule], prefix: str = "--") -> None:
    """Check the fields of the dataclass ``obj`` that ``rules`` names; flags are ``prefix`` + field."""
    for field, rule in rules.items():
        rule.check(getattr(obj, field), flag_name(prefix, field))


def validate(config: object, prefix: str = "--") -> None:
    """Check ``config`` (a ``TrainConfig``, ``EnvConfig``, ``PPOConfig`` or a part of one) and every
    config nested in it against :data:`RULES`, its ``Literal`` fields and :data:`ORDERED`.

    Args:
        config: the dataclass to check.
        prefix: the flag prefix of its fields (``"--"`` for a ``TrainConfig``, ``"--env."`` for the
            ``EnvConfig`` inside one).

    Raises:
        ConfigError: naming the first field that breaks its rule and the value it has.
    """
    cls = type(config)
    check_fields(config, RULES.get(cls, {}), prefix)
    for field in dataclasses.fields(config):
        value, flag = getattr(config, field.name), flag_name(prefix, field.name)
        hint = _hints(cls)[field.name]
        if typing.get_origin(hint) is Literal and value not in typing.get_args(hint):
            choices = ", ".join(map(str, typing.get_args(hint)))
            raise ConfigError(f"{flag} must be one of {choices}, got {value!r}")
        if dataclasses.is_dataclass(value):
            validate(value, f"{flag}.")
    for owner, low, high in ORDERED:
        if cls is owner:
            low_value, high_value = _at(config, low), _at(config, high)
            if low_value is not None and high_value is not None and low_value > high_value:
                raise ConfigError(
                    f"{flag_name(prefix, low)} ({low_value!r}) must not exceed "
                    f"{flag_name(prefix, high)} ({high_value!r})"
                )


def _at(config: object, path: str) -> Any:
    for part in path.split("."):
        config = getattr(config, part)
    return config
