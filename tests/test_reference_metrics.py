"""Behaviour kept bit for bit: short runs of the shipped experiments, and of the sampling backends,
reproduce the metrics committed under ``tests/reference_metrics/`` (see ``tests/reference_runs.py``,
which also records them)."""

from __future__ import annotations

import functools
import json

import pytest

from tests.reference_runs import CASES, PLATFORM_FILE, ReferenceCase, pinned_environment, pinned_platform_key, run_case


@functools.cache
def _platform_under(pins: tuple[tuple[str, str], ...]) -> dict[str, str]:
    """The platform key under ``pins``, asked once per test session."""
    return pinned_platform_key(dict(pins))


def first_difference(expected, actual, path: str = "") -> str | None:
    """Where two JSON values first differ, as ``key[index]...: expected vs actual``; None if equal."""
    if isinstance(expected, dict) and isinstance(actual, dict):
        for key in sorted(set(expected) | set(actual)):
            if key not in expected or key not in actual:
                return f"{path}.{key}: present in only one of them"
            found = first_difference(expected[key], actual[key], f"{path}.{key}")
            if found:
                return found
        return None
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return f"{path}: {len(expected)} entries vs {len(actual)}"
        for index, (a, b) in enumerate(zip(expected, actual)):
            found = first_difference(a, b, f"{path}[{index}]")
            if found:
                return found
        return None
    return None if expected == actual and type(expected) is type(actual) else f"{path}: {expected!r} vs {actual!r}"


def test_first_difference_finds_the_first_changed_bit():
    assert first_difference({"a": [1.0, 2.0]}, {"a": [1.0, 2.0]}) is None
    assert first_difference({"a": [1.0, 2.0]}, {"a": [1.0, 2.0000000000000004]}) == ".a[1]: 2.0 vs 2.0000000000000004"
    assert "present in only one" in first_difference({"a": 1}, {"b": 1})
    assert first_difference([1], [1.0]) == "[0]: 1 vs 1.0"


def test_an_avx512_cpu_is_held_to_references_recorded_at_avx2(monkeypatch):
    import torch

    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: "AVX512")
    pins = pinned_environment({"torch_cpu_capability": "AVX2"})
    assert pins["ATEN_CPU_CAPABILITY"] == "avx2" and pins["ONEDNN_MAX_CPU_ISA"] == "AVX2"
    assert "X86_V3" not in pins["NPY_DISABLE_CPU_FEATURES"].split()
    assert pinned_environment({"torch_cpu_capability": "AVX512"}) == {}
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: "AVX2")
    assert pinned_environment({"torch_cpu_capability": "AVX2"}) == {}


def test_under_the_pins_a_fresh_interpreter_dispatches_at_avx2():
    pins = pinned_environment({"torch_cpu_capability": "AVX2"})
    if not pins:
        pytest.skip("this CPU has no AVX-512 to hold back")
    assert pinned_platform_key(pins)["torch_cpu_capability"] == "AVX2"


@pytest.mark.parametrize("case", CASES, ids=lambda case: case.name)
def test_a_reference_run_reproduces_its_committed_metrics(case: ReferenceCase, tmp_path):
    recorded = json.loads(PLATFORM_FILE.read_text())
    pins = pinned_environment(recorded)
    here = _platform_under(tuple(sorted(pins.items())))
    if recorded != here:
        pytest.skip(f"references recorded on {recorded}, this is {here}: floating point is bit-reproducible "
                    f"only on the same platform (record them here with python -m tests.reference_runs)")
    expected = [json.loads(line) for line in case.reference_file.read_text().splitlines()]
    actual = run_case(case, tmp_path, pins)
    assert len(actual) == len(expected) == case.iterations
    for iteration, (want, got) in enumerate(zip(expected, actual)):
        difference = first_difference(want, got)
        assert difference is None, f"{case.name} iteration {iteration}: {difference}"
