"""``configs.validation``: every numeric and tuple field of the configs has a rule, every rule rejects
what it should with a message naming the flag, and the shipped variants pass."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

import pytest

from configs.env import EnvConfig, JointGroupGains
from configs.ppo import PPOConfig
from configs.train import TrainConfig
from configs.validation import (
    ORDERED,
    RULES,
    Each,
    Interval,
    Name,
    NamedValue,
    Number,
    Record,
    Rule,
    flag_name,
    validate,
)
from configs.variants import VARIANTS
from qw_warp.errors import ConfigError


def _is_dataclass_type(hint: Any) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _needs_rule(hint: Any) -> bool:
    """Numbers, tuples and optional numbers need a rule; bools, strings and ``Literal`` choices not."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_needs_rule(arg) for arg in typing.get_args(hint) if arg is not type(None))
    return origin is tuple or hint in (int, float)


def _config_fields(root: type) -> list[tuple[type, str, Any]]:
    """``(dataclass, field, type)`` of every field below ``root``, into nested dataclasses and tuples
    of them."""
    found, todo, seen = [], [root], set()
    while todo:
        cls = todo.pop()
        if cls in seen:
            continue
        seen.add(cls)
        for name, hint in typing.get_type_hints(cls).items():
            if name not in {f.name for f in dataclasses.fields(cls)}:
                continue  # a ClassVar
            found.append((cls, name, hint))
            inner = [hint, *typing.get_args(hint)]
            todo.extend(t for t in inner if _is_dataclass_type(t))
    return found


FIELDS = _config_fields(TrainConfig)


def test_the_walk_reaches_every_config_dataclass() -> None:
    assert {cls for cls, _, _ in FIELDS} >= {TrainConfig, EnvConfig, PPOConfig, JointGroupGains}


def test_every_numeric_and_tuple_field_has_a_rule() -> None:
    missing = [
        f"{cls.__name__}.{name}"
        for cls, name, hint in FIELDS
        if _needs_rule(hint) and name not in RULES.get(cls, {})
    ]
    assert not missing, f"add a rule to configs.validation.RULES for: {', '.join(missing)}"


def test_every_rule_names_a_field() -> None:
    fields = {(cls, name) for cls, name, _ in FIELDS}
    stale = [
        f"{cls.__name__}.{name}"
        for cls, names in RULES.items()
        for name in names
        if (cls, name) not in fields
    ]
    assert not stale
    for owner, low, high in ORDERED:
        for path in (low, high):
            cls = owner
            for part in path.split("."):
                assert (cls, part) in fields, f"{owner.__name__}: {path}"
                cls = typing.get_type_hints(cls)[part]


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_the_variants_and_the_defaults_pass(variant: str) -> None:
    validate(TrainConfig(config=variant, env=VARIANTS[variant]()))


def _broken(rule: Rule) -> object:
    """A value that ``rule`` must reject."""
    if isinstance(rule, Number):
        return math.nan
    if isinstance(rule, Interval):
        return (1.0, math.nan)
    if isinstance(rule, NamedValue):
        return ("joint", math.inf)
    if isinstance(rule, Name):
        return ""
    if isinstance(rule, Record):
        return "not a record"
    assert isinstance(rule, Each)
    return (_broken(rule.item),)


def _default(cls: type) -> Any:
    if cls is JointGroupGains:
        return JointGroupGains("knee", 150.0, 4.0, 139.0)
    return cls()


RULED = [(cls, name) for cls, names in RULES.items() for name in names]


@pytest.mark.parametrize(("cls", "name"), RULED, ids=[f"{c.__name__}.{n}" for c, n in RULED])
def test_every_rule_rejects_a_broken_value_naming_the_flag(cls: type, name: str) -> None:
    config = dataclasses.replace(_default(cls), **{name: _broken(RULES[cls][name])})
    with pytest.raises(ConfigError, match=f"^{flag_name('--x.', name)}"):
        validate(config, "--x.")


def test_messages_name_the_flag_as_typed() -> None:
    def message(**ppo: Any) -> str:
        with pytest.raises(ConfigError) as err:
            validate(TrainConfig(ppo=PPOConfig(**ppo)))
        return str(err.value)

    assert message(learning_rate=math.nan) == "--ppo.learning-rate must be a finite number > 0, got nan"
    assert message(gamma=1.01) == "--ppo.gamma must be a finite number in [0, 1], got 1.01"
    assert message(num_steps=0) == "--ppo.num-steps must be an integer >= 1, got 0"
    assert message(num_epochs=2.0) == "--ppo.num-epochs must be an integer >= 1, got 2.0"
    assert message(actor_hidden=(512, 0)) == "--ppo.actor-hidden[1] must be an integer >= 1, got 0"
    assert (
        message(init_action_std=2.0)
        == "--ppo.init-action-std (2.0) must not exceed --ppo.max-action-std (1.0)"
    )
    validate(TrainConfig(ppo=PPOConfig(max_action_std=None, observation_clip=None)))  # None: off


def test_nested_ranges_choices_and_records() -> None:
    env = EnvConfig()

    def message(config: EnvConfig) -> str:
        with pytest.raises(ConfigError) as err:
            validate(config, "--env.")
        return str(err.value)

    commands = dataclasses.replace(env.commands, vx=(1.0, -1.0))
    assert message(dataclasses.replace(env, commands=commands)) == (
        "--env.commands.vx must have LOW <= HIGH, got 1.0 > -1.0"
    )
    sim = dataclasses.replace(env.sim, solver="gauss")
    assert (
        message(dataclasses.replace(env, sim=sim))
        == "--env.sim.solver must be one of newton, cg, got 'gauss'"
    )
    gains = (*env.robot.gains[:2], dataclasses.replace(env.robot.gains[2], kd=-1.0))
    robot = dataclasses.replace(env.robot, gains=gains)
    assert message(dataclasses.replace(env, robot=robot)) == (
        "--env.robot.gains[2].kd must be a finite number >= 0, got -1.0"
    )
    termination = dataclasses.replace(env.termination, min_base_height=0.8)
    assert "--env.termination.min-base-height (0.8) must not exceed --env.robot.standing-height" in message(
        dataclasses.replace(env, termination=termination)
    )
