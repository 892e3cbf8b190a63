"""A hyperparameter file states only what differs from the defaults: no keyword argument of a config
call in ``hyperparams/*.py`` gives a field the value it has by default."""

from __future__ import annotations

import ast
import dataclasses
import importlib
from pathlib import Path

import pytest

HYPERPARAMS = sorted(p for p in (Path(__file__).parents[1] / "hyperparams").glob("*.py") if p.name != "__init__.py")


def _default(field: dataclasses.Field):
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return dataclasses.MISSING


def _literal(node: ast.expr, namespace: dict):
    """The value a keyword argument spells out: a literal, or a config built with no arguments."""
    if isinstance(node, ast.Call) and not node.args and not node.keywords and isinstance(node.func, ast.Name):
        cls = namespace.get(node.func.id)
        return cls() if isinstance(cls, type) and dataclasses.is_dataclass(cls) else dataclasses.MISSING
    try:
        return ast.literal_eval(node)
    except ValueError:
        return dataclasses.MISSING


def _same(default, value) -> bool:
    if isinstance(default, tuple) and isinstance(value, (tuple, list)):
        return len(default) == len(value) and all(_same(d, v) for d, v in zip(default, value))
    return type(default) is type(value) and default == value or (
        {type(default), type(value)} <= {int, float} and default == value)


def restated_defaults(path: Path) -> list[str]:
    namespace = vars(importlib.import_module(f"hyperparams.{path.stem}"))
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
            continue
        cls = namespace.get(node.func.id)
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            continue
        defaults = {f.name: _default(f) for f in dataclasses.fields(cls)}
        for keyword in node.keywords:
            default = defaults.get(keyword.arg, dataclasses.MISSING)
            value = _literal(keyword.value, namespace)
            if default is not dataclasses.MISSING and value is not dataclasses.MISSING and _same(default, value):
                found.append(f"{path.name}:{keyword.lineno} {cls.__name__}({keyword.arg}=...) is its default")
    return found


@pytest.mark.parametrize("path", HYPERPARAMS, ids=lambda path: path.stem)
def test_no_keyword_restates_a_default(path):
    assert restated_defaults(path) == []


def test_the_check_finds_a_restated_default(tmp_path, monkeypatch):
    package = tmp_path / "hyperparams"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "restating.py").write_text("from gps.traj_opt.step_size import StepSizeConfig\n"
                                          "a = StepSizeConfig(base_kl_step=1.0, max_step_mult=2.0)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in [m for m in list(importlib.sys.modules) if m == "hyperparams" or m.startswith("hyperparams.")]:
        monkeypatch.delitem(importlib.sys.modules, name)
    assert restated_defaults(package / "restating.py") == ["restating.py:2 StepSizeConfig(base_kl_step=...) is its default"]
