"""Strict configuration: unknown keys, wrong types, overrides, JSON round trips."""

from dataclasses import dataclass, field
from typing import Literal

import pytest

from gps.config import apply_override, check_dataclass, from_mapping, parse_assignment, to_mapping
from gps.errors import UserError


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    mode: Literal["a", "b"] = "a"

    def __post_init__(self):
        if self.gain < 0:
            raise ValueError(f"gain must be non-negative, got {self.gain}")


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=Inner)
    count: int = 3
    weights: tuple[float, ...] = (1.0, 2.0)
    points: tuple[Inner, ...] = (Inner(), Inner(2.0))
    name: str | None = None


def test_override_nested_value_and_int_to_float():
    config = apply_override(Outer(), "inner.gain", 2)
    assert config.inner.gain == 2.0 and isinstance(config.inner.gain, float)


def test_override_unknown_key_names_it():
    with pytest.raises(UserError, match="unknown key 'gian'"):
        apply_override(Outer(), "inner.gian", 2.0)


def test_override_wrong_type_names_key():
    with pytest.raises(UserError, match="inner.gain: expected a number"):
        apply_override(Outer(), "inner.gain", "fast")
    with pytest.raises(UserError, match="expected an integer"):
        apply_override(Outer(), "count", 2.5)
    with pytest.raises(UserError, match="expected one of"):
        apply_override(Outer(), "inner.mode", "c")


def test_override_value_rejected_by_validation():
    with pytest.raises(UserError, match="gain must be non-negative"):
        apply_override(Outer(), "inner.gain", -1.0)


def test_override_tuple_element():
    config = apply_override(Outer(), "points.1.gain", 5.0)
    assert config.points[1].gain == 5.0 and config.points[0].gain == 1.0
    with pytest.raises(UserError, match="out of range"):
        apply_override(Outer(), "points.7.gain", 5.0)


def test_parse_assignment():
    assert parse_assignment("a.b=0.5") == ("a.b", 0.5)
    assert parse_assignment("a=true") == ("a", True)
    assert parse_assignment("a=[1, 2]") == ("a", [1, 2])
    assert parse_assignment("a=hello") == ("a", "hello")
    with pytest.raises(UserError, match="KEY=VALUE"):
        parse_assignment("novalue")


def test_round_trip_through_mapping():
    config = Outer(inner=Inner(3.0, "b"), count=4, name="x")
    assert from_mapping(Outer, to_mapping(config)) == config


def test_from_mapping_rejects_unknown_key():
    with pytest.raises(UserError, match="unknown key 'extra'"):
        from_mapping(Outer, {"extra": 1})


def test_check_dataclass_catches_wrong_type_in_constructed_config():
    with pytest.raises(UserError, match="count: expected an integer"):
        check_dataclass(Outer(count="3"))
