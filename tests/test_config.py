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


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan"), 10**400])
def test_floats_must_be_finite_everywhere(value):
    with pytest.raises(UserError, match="inner.gain: expected a finite number"):
        apply_override(Outer(), "inner.gain", value)
    with pytest.raises(UserError, match=r"weights\[1\]: expected a finite number"):
        from_mapping(Outer, {"weights": [1.0, value]})
    with pytest.raises(UserError, match=r"config.weights\[0\]: expected a finite number"):
        check_dataclass(Outer(weights=(value,)))  # as in a hyperparameter file


def test_ints_must_fit_in_64_bits():
    assert apply_override(Outer(), "count", 2**63 - 1).count == 2**63 - 1
    with pytest.raises(UserError, match="out of range"):
        apply_override(Outer(), "count", 2**63)


def test_a_table_merges_into_the_current_config():
    config = apply_override(Outer(inner=Inner(3.0, "b")), "inner", {"gain": 5})
    assert config.inner == Inner(5.0, "b")
    with pytest.raises(UserError, match="inner.gian: unknown key 'gian'"):
        apply_override(Outer(), "inner", {"gian": 5})
    with pytest.raises(UserError, match="expected Inner"):
        apply_override(Outer(), "inner", 5)


def test_a_list_of_tables_merges_element_by_element():
    config = apply_override(Outer(points=(Inner(1.0, "b"), Inner(2.0))), "points", [{"gain": 4.0}, {}, {"mode": "b"}])
    assert config.points == (Inner(4.0, "b"), Inner(2.0), Inner(1.0, "b"))


def test_a_field_of_any_type_keeps_its_config_type():
    @dataclass(frozen=True)
    class Holder:
        part: object = field(default_factory=Inner)

    from typing import Any

    Holder.__annotations__["part"] = Any
    assert apply_override(Holder(), "part", {"gain": 2.0}).part == Inner(2.0)
    with pytest.raises(UserError, match="expected Inner"):
        apply_override(Holder(), "part", "not a config")


@pytest.mark.parametrize("key, expected", [
    ("inner.gain.", "a name between every pair of dots"),
    ("inner..gain", "a name between every pair of dots"),
    (".inner", "a name between every pair of dots"),
    ("inner. gain", "a name between every pair of dots"),
    ("points.².gain", "'²' is not an index"),
    ("points.-1.gain", "'-1' is not an index"),
    ("count.0", "int has no fields to set"),
])
def test_malformed_keys_are_refused(key, expected):
    with pytest.raises(UserError, match=expected):
        apply_override(Outer(), key, 1.0)


def test_a_table_for_a_list_element_merges_into_it():
    config = apply_override(Outer(points=(Inner(1.0, "b"), Inner(2.0))), "points.0", {"gain": 7.0})
    assert config.points == (Inner(7.0, "b"), Inner(2.0))
    with pytest.raises(UserError, match="expected a number"):
        apply_override(Outer(), "weights.0", "heavy")
