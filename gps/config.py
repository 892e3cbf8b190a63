"""Typed configuration: strict construction from mappings, dotted overrides, JSON round trips.

Configurations are frozen dataclasses that validate their values in ``__post_init__``.
This module adds what a dataclass alone does not check: unknown keys, wrong types
(recursively through nested dataclasses, tuples and dicts), and ``--set a.b=value``
overrides parsed as Python/JSON literals.
"""

from __future__ import annotations

import ast
import dataclasses
import types
import typing
from typing import Any, Mapping

from gps.errors import UserError


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def check_value(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against annotation ``tp`` and return it in canonical form.

    Ints are accepted (and converted) where floats are expected, lists where tuples
    are, and mappings where dataclasses are (built strictly).

    Raises:
        UserError: naming ``where``, the expected type and the value.
    """
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in args:
            try:
                return check_value(value, option, where)
            except UserError as error:
                errors.append(str(error))
        raise UserError(f"{where}: expected {' or '.join(_type_name(a) for a in args)}, got {value!r}")
    if tp is type(None):
        if value is None:
            return None
        raise UserError(f"{where}: expected None, got {value!r}")
    if origin is typing.Literal:
        if value in args:
            return value
        raise UserError(f"{where}: expected one of {list(args)}, got {value!r}")
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            check_dataclass(value, where)
            return value
        if isinstance(value, Mapping):
            return from_mapping(tp, value, where)
        raise UserError(f"{where}: expected {tp.__name__} (a table of its fields), got {value!r}")
    if origin is tuple:
        if not isinstance(value, (tuple, list)):
            raise UserError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(check_value(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise UserError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(check_value(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin is dict or origin is Mapping:
        if not isinstance(value, Mapping):
            raise UserError(f"{where}: expected a table, got {value!r}")
        key_tp, value_tp = args if args else (Any, Any)
        return {check_value(k, key_tp, f"{where} key"): check_value(v, value_tp, f"{where}.{k}")
                for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise UserError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise UserError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise UserError(f"{where}: expected {tp.__name__}, got {value!r}")
    return value


def _construct(cls: type, kwargs: dict[str, Any], where: str):
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as error:
        raise UserError(f"{where}: {error}") from error


def from_mapping(cls: type, data: Mapping[str, Any], where: str = "config"):
    """Build dataclass ``cls`` from ``data``, rejecting unknown keys and wrong types."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    hints = _hints(cls)
    unknown = [key for key in data if key not in fields]
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(fields)})")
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


def apply_override(config: Any, dotted_key: str, value: Any, where: str = "--set", _full_key: str | None = None):
    """Return a copy of ``config`` with the field at ``dotted_key`` replaced by ``value``.

    Raises:
        UserError: for an unknown key, a wrong type or a value its dataclass rejects.
    """
    full_key = dotted_key if _full_key is None else _full_key
    head, _, rest = dotted_key.partition(".")
    if not dataclasses.is_dataclass(config):
        raise UserError(f"{where} {full_key}: {type(config).__name__} has no fields to set")
    names = [f.name for f in dataclasses.fields(config) if f.init]
    if head not in names:
        raise UserError(f"{where}: unknown key {head!r} in {full_key!r} (known: {', '.join(names)})")
    current = getattr(config, head)
    if rest:
        if isinstance(current, tuple) and rest.split(".")[0].isdigit():
            index_text, _, tail = rest.partition(".")
            index = int(index_text)
            if index >= len(current):
                raise UserError(f"{where} {full_key}: index {index} out of range ({len(current)} entries)")
            element = apply_override(current[index], tail, value, where, full_key) if tail else value
            new_value: Any = current[:index] + (element,) + current[index + 1:]
            new_value = check_value(new_value, _hints(type(config))[head], f"{where} {full_key}")
        else:
            new_value = apply_override(current, rest, value, where, full_key)
    else:
        new_value = check_value(value, _hints(type(config))[head], f"{where} {full_key}")
    try:
        return dataclasses.replace(config, **{head: new_value})
    except (ValueError, TypeError) as error:
        raise UserError(f"{where} {full_key}: {error}") from error


def parse_assignment(text: str) -> tuple[str, Any]:
    """Split ``a.b=value`` into the dotted key and the parsed value."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise UserError(f"--set {text!r}: expected KEY=VALUE, e.g. --set algorithm.step_size.base_kl_step=0.5")
    return key.strip(), parse_literal(value)
