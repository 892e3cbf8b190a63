"""Typed configuration: strict construction from mappings, dotted overrides, JSON round trips.

Configurations are frozen dataclasses derived from :class:`Config`, which checks every field's type
when one is built; each states its ranges in ``__post_init__`` through :mod:`gps.checks`. This
module adds what a dataclass alone does not check: unknown keys, wrong types (recursively through
nested dataclasses, tuples and dicts), and ``--set a.b=value``
overrides parsed as Python/JSON literals. Every float field of every config must be finite
(``inf``, ``nan`` and overflowing literals such as ``1e999`` are refused), and every int must fit
in 64 bits. An override that gives a table for a config merges it into the current value field by
field; anything else replaces the value.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import math
import numbers
import re
import types
import typing
from typing import Any, Mapping

import numpy as np

from gps.errors import ConfigError


_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1
_INDEX = re.compile(r"[0-9]+")  # ASCII digits only: str.isdigit() also accepts '²'


def _shown(value: Any, limit: int = 40) -> str:
    """``repr(value)``, shortened: a 400-digit literal must not make a 400-character message."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def _type_name(tp: Any) -> str:
    """``tp`` as a reader writes it: ``float``, ``None``, ``tuple[float, float]``."""
    if tp is type(None):
        return "None"
    if typing.get_args(tp):
        return str(tp).replace("typing.", "")
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The resolved field annotations of dataclass ``cls`` (a class's annotations never change)."""
    return typing.get_type_hints(cls)


class Config:
    """The base of every configuration dataclass (frozen): its fields' types are checked when it is built.

    However the config was made (a hyperparameter file, TOML, ``--set``, ``dataclasses.replace``),
    each field is checked against its annotation by :func:`check_value` and kept in canonical form:
    an int given for a float becomes a float, a list given for a tuple a tuple, a table given for a
    nested config that config. Nested configs are checked once, when they are built themselves. A
    subclass states its ranges in its own ``__post_init__``, through :mod:`gps.checks`, after calling
    this one.

    Raises:
        ConfigError: naming the class, the field, the expected type and the value.
    """

    def __post_init__(self) -> None:
        cls = type(self)
        hints = _hints(cls)
        for f in dataclasses.fields(self):
            if f.init:
                value = getattr(self, f.name)
                canonical = check_value(value, hints[f.name], f"{cls.__name__}.{f.name}", deep=False)
                if canonical is not value:
                    object.__setattr__(self, f.name, canonical)


def check_value(value: Any, tp: Any, where: str, deep: bool = True) -> Any:
    """Check ``value`` against annotation ``tp`` and return it in canonical form.

    Ints are accepted (and converted) where floats are expected, lists and numpy arrays where
    tuples are, numpy scalars where Python numbers are, and mappings where dataclasses are (built
    strictly). A dataclass instance is checked
    field by field too unless ``deep`` is false (a :class:`Config` checked itself when built).

    Raises:
        ConfigError: naming ``where``, the expected type and the value.
    """
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        return _check_union(value, typing.get_args(tp), where, deep)
    if origin is typing.Literal:
        if value in typing.get_args(tp):
            return value
        raise ConfigError(f"{where}: expected one of {list(typing.get_args(tp))}, got {value!r}")
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _check_config(value, tp, where, deep)
    if origin is tuple:
        return _check_tuple(value, typing.get_args(tp), where, deep)
    if origin is dict or origin is Mapping:
        return _check_table(value, typing.get_args(tp), where, deep)
    if tp in _SCALARS:
        return _SCALARS[tp](value, where)
    if tp is type(None) or isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    return value


def _check_union(value: Any, options: tuple[Any, ...], where: str, deep: bool) -> Any:
    for option in options:
        try:
            return check_value(value, option, where, deep)
        except ConfigError:
            pass
    raise ConfigError(f"{where}: expected {' or '.join(_type_name(a) for a in options)}, got {value!r}")


def _check_config(value: Any, tp: type, where: str, deep: bool) -> Any:
    if isinstance(value, tp):
        if deep:
            check_dataclass(value, where)
        return value
    if isinstance(value, Mapping):
        return from_mapping(tp, value, where)
    raise ConfigError(f"{where}: expected {tp.__name__} (a table of its fields), got {value!r}")


def _check_tuple(value: Any, args: tuple[Any, ...], where: str, deep: bool) -> tuple:
    if isinstance(value, np.ndarray) and value.ndim > 0:  # what numpy code builds: a tuple of Python numbers
        value = value.tolist()
    if not isinstance(value, (tuple, list)):
        raise ConfigError(f"{where}: expected a list, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:
        items = tuple(check_value(v, args[0], f"{where}[{i}]", deep) for i, v in enumerate(value))
    elif args and len(args) != len(value):
        raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
    elif not args:
        items = tuple(value)
    else:
        items = tuple(check_value(v, a, f"{where}[{i}]", deep) for i, (v, a) in enumerate(zip(value, args)))
    # A tuple already in canonical form is kept as it is (memoised condition tuples stay the same object).
    same = isinstance(value, tuple) and all(a is b for a, b in zip(items, value))
    return value if same else items


def _check_table(value: Any, args: tuple[Any, ...], where: str, deep: bool) -> dict:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a table, got {value!r}")
    key_tp, value_tp = args if args else (Any, Any)
    return {check_value(k, key_tp, f"{where} key", deep): check_value(v, value_tp, f"{where}.{k}", deep)
            for k, v in value.items()}


def _check_float(value: Any, where: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an int beyond the float range
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(f"{where}: expected a finite number, got {_shown(value)}")
    return number


def _check_int(value: Any, where: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{where}: expected an integer, got {value!r}")
    if not _INT_MIN <= value <= _INT_MAX:
        raise ConfigError(f"{where}: integer {_shown(value)} is out of range (it must fit in 64 bits)")
    return int(value)


def _check_bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    return value


def _check_str(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    return value


_SCALARS = types.MappingProxyType({float: _check_float, int: _check_int, bool: _check_bool, str: _check_str})


def _construct(cls: type, kwargs: dict[str, Any], where: str):
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"{where}: {error}") from error


def from_mapping(cls: type, data: Mapping[str, Any], where: str = "config"):
    """Build dataclass ``cls`` from ``data``, rejecting unknown keys and wrong types."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    hints = _hints(cls)
    unknown = [key for key in data if key not in fields]
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(fields)})")
    kwargs = {key: check_value(value, hints[key], f"{where}.{key}") for key, value in data.items()}
    return _construct(cls, kwargs, where)


def check_dataclass(config: Any, where: str = "config") -> None:
    """Check every field of a constructed dataclass tree against its annotation."""
    hints = _hints(type(config))
    for f in dataclasses.fields(config):
        if f.init:
            check_value(getattr(config, f.name), hints[f.name], f"{where}.{f.name}")


def to_mapping(config: Any) -> Any:
    """A JSON-ready view of a dataclass tree (tuples become lists)."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return {f.name: to_mapping(getattr(config, f.name)) for f in dataclasses.fields(config) if f.init}
    if isinstance(config, (tuple, list)):
        return [to_mapping(v) for v in config]
    if isinstance(config, Mapping):
        return {str(k): to_mapping(v) for k, v in config.items()}
    return config


def config_rows(config: Any, prefix: str = "") -> list[tuple[str, str, str]]:
    """Every leaf of a dataclass tree as ``(dotted key, type, value)``, the keys ``--set`` takes: nested
    configs, and tuples of them (``task.agent.conditions.0.target``), are entered; other values shown
    as their repr."""
    rows = []
    hints = _hints(type(config))
    for f in dataclasses.fields(config):
        if not f.init:
            continue
        value, key = getattr(config, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            rows += config_rows(value, f"{key}.")
        elif isinstance(value, tuple) and value and all(dataclasses.is_dataclass(v) for v in value):
            for index, item in enumerate(value):
                rows += config_rows(item, f"{key}.{index}.")
        else:
            rows.append((key, _type_name(hints.get(f.name, type(value))), repr(to_mapping(value))))
    return rows


def parse_literal(text: str) -> Any:
    """Parse an override's value: a Python/JSON literal, or else the bare string.

    ``true``/``false``/``null`` are accepted as in JSON.
    """
    lowered = text.strip()
    json_words = {"true": True, "false": False, "null": None}
    if lowered in json_words:
        return json_words[lowered]
    try:
        return ast.literal_eval(lowered)
    except (ValueError, SyntaxError):
        return text


def _field_hint(config: Any, name: str) -> Any:
    return _hints(type(config))[name]


def _element_hint(tp: Any, index: int) -> Any:
    args = typing.get_args(tp)
    if typing.get_origin(tp) is not tuple or not args:
        return Any
    if len(args) == 2 and args[1] is Ellipsis:
        return args[0]
    return args[index] if index < len(args) else Any


def _assign(current: Any, value: Any, tp: Any, label: str) -> Any:
    """``value`` checked against ``tp`` as the new value of a field that now holds ``current``.

    A table given for a config is merged into ``current`` field by field; a list given for a
    tuple merges element by element where both hold configs. A field annotated ``Any`` that
    holds a config (the experiment's ``task`` and ``algorithm``) keeps that config's type.
    """
    if dataclasses.is_dataclass(current) and not isinstance(current, type):
        if isinstance(value, Mapping):
            for key, item in value.items():
                if not isinstance(key, str):
                    raise ConfigError(f"{label}: table keys must be field names, got {key!r}")
                current = _set_path(current, [key], item, f"{label}.{key}")
            return current
        if tp is Any:
            tp = type(current)
    elif isinstance(current, tuple) and isinstance(value, (list, tuple)):
        value = tuple(_assign(current[i], item, _element_hint(tp, i), f"{label}[{i}]") if i < len(current)
                      else item for i, item in enumerate(value))
    return check_value(value, tp, label)


def _set_path(config: Any, parts: list[str], value: Any, label: str) -> Any:
    """A copy of ``config`` with the value at path ``parts`` replaced; ``label`` names the whole key."""
    head, rest = parts[0], parts[1:]
    if isinstance(config, tuple):
        if not _INDEX.fullmatch(head):
            raise ConfigError(f"{label}: {head!r} is not an index of a list of {len(config)} entries")
        index = int(head)
        if index >= len(config):
            raise ConfigError(f"{label}: index {index} out of range ({len(config)} entries)")
        # The caller checks the new tuple against its annotation; a table merges into a config element.
        element = _set_path(config[index], rest, value, label) if rest else _assign(config[index], value, Any, label)
        return config[:index] + (element,) + config[index + 1:]
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise ConfigError(f"{label}: {type(config).__name__} has no fields to set")
    names = [f.name for f in dataclasses.fields(config) if f.init]
    if head not in names:
        raise ConfigError(f"{label}: unknown key {head!r} (known: {', '.join(names)})")
    current, tp = getattr(config, head), _field_hint(config, head)
    if rest:
        new_value = _set_path(current, rest, value, label)
        if isinstance(current, tuple):
            new_value = check_value(new_value, tp, label)
    else:
        new_value = _assign(current, value, tp, label)
    try:
        return dataclasses.replace(config, **{head: new_value})
    except (ValueError, TypeError) as error:
        raise ConfigError(f"{label}: {error}") from error


def split_key(dotted_key: str, where: str = "--set") -> list[str]:
    """The parts of ``a.b.0.c``; an empty part (``a..b``, ``a.b.``, ``.a``) is an error."""
    parts = dotted_key.split(".")
    if any(not part or part != part.strip() for part in parts):
        raise ConfigError(f"{where} {dotted_key!r}: a dotted key needs a name between every pair of dots, "
                        "with no spaces around it")
    return parts


def apply_override(config: Any, dotted_key: str, value: Any, where: str = "--set"):
    """Return a copy of ``config`` with the field at ``dotted_key`` replaced by ``value``.

    A table (``{'l1': 0.2}``) given for a config changes only the fields it names.

    Raises:
        ConfigError: for an unknown or malformed key, a wrong type or a value its dataclass rejects.
    """
    return _set_path(config, split_key(dotted_key, where), value, f"{where} {dotted_key}")


def parse_assignment(text: str) -> tuple[str, Any]:
    """Split ``a.b=value`` into the dotted key and the parsed value."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. --set algorithm.local.step_size.base_kl_step=0.5")
    return key.strip(), parse_literal(value)
