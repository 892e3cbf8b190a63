"""Short reference runs whose metrics are committed under ``tests/reference_metrics/``: the
behaviour a restructuring of the code must keep bit for bit (``tests/test_reference_metrics.py``).

Each case is ``gps run`` of a shipped experiment for a few iterations at seed 0, through the
command line in a fresh interpreter, sometimes with a sampling backend chosen by ``--set``. What is
compared is every record of ``metrics.jsonl`` except its ``seconds`` (wall times). JSON keeps a
float's shortest repr, which reads back as the same double, so equal files mean equal bits.

Floating point is bit-reproducible only on the same instruction set and the same builds of the
numerical libraries, so the references carry the platform they were recorded on
(``platform.json``); elsewhere the test says so and skips instead of failing on rounding. A CPU
with more than the recorded instruction set (AVX-512 where the references were recorded at AVX2)
runs the cases with torch, oneDNN and numpy told to dispatch no further than the recorded level
(:func:`pinned_environment`), which reproduces the recorded bits.

Record them again (only when a change of behaviour is intended, and say so in the commit)::

    python -m tests.reference_runs [CASE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REFERENCE_DIR = Path(__file__).resolve().parent / "reference_metrics"
PLATFORM_FILE = REFERENCE_DIR / "platform.json"


@dataclass(frozen=True)
class ReferenceCase:
    """One reference run: ``gps run EXPERIMENT --iterations N --seed 0 --set ...``."""

    name: str
    experiment: str
    iterations: int
    overrides: tuple[str, ...] = ()

    @property
    def reference_file(self) -> Path:
        return REFERENCE_DIR / f"{self.name}.jsonl"


CASES: tuple[ReferenceCase, ...] = (
    ReferenceCase("arm_reach", "arm_reach", 3),
    # The per-rollout loop in the main process: no mujoco.batch threads, no background worker.
    ReferenceCase("arm_reach_serial", "arm_reach", 2, ("sampling.batch=false", "sampling.overlap=false")),
    ReferenceCase("arm_reach_ray", "arm_reach", 2, ("sampling.backend=ray", "sampling.workers=2")),
    ReferenceCase("arm_reach_mdgps", "arm_reach_mdgps", 2),
    ReferenceCase("arm_reach_badmm", "arm_reach_badmm", 2),
    ReferenceCase("arm_reach_vision", "arm_reach_vision", 2),
    ReferenceCase("peg_insert", "peg_insert", 2),
    ReferenceCase("push_block_pilqr", "push_block_pilqr", 2),
    ReferenceCase("dmc_reacher_hard", "dmc_reacher_hard", 2),
)


def platform_key() -> dict[str, str]:
    """What decides the bits of a run's floating point: the CPU (its model, the vector instruction
    set torch dispatches on, the kernels numpy's BLAS chose for it) and the versions of the
    numerical libraries."""
    import mujoco
    import numpy
    import scipy
    import scipy.linalg  # noqa: F401 - loads scipy's BLAS, so that the list below does not depend on what ran before
    import threadpoolctl
    import torch

    blas = sorted({f"{info['internal_api']} {info.get('architecture')}" for info in threadpoolctl.threadpool_info()
                   if info.get("user_api") == "blas"})
    return {"cpu": _cpu_model(), "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "blas": ", ".join(blas), "torch": torch.__version__, "numpy": numpy.__version__,
            "scipy": scipy.__version__, "mujoco": mujoco.__version__}


def pinned_environment(recorded: dict[str, str]) -> dict[str, str]:
    """Environment variables under which this CPU dispatches as the recorded platform did, where it
    can: on an AVX-512 CPU, with references recorded at AVX2, torch's kernels (``ATEN_CPU_CAPABILITY``),
    oneDNN's convolutions (``ONEDNN_MAX_CPU_ISA``) and numpy's SIMD loops (``NPY_DISABLE_CPU_FEATURES``:
    its dispatch targets above X86_V3) are held at AVX2. Empty where no such pin applies."""
    import torch
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    if recorded.get("torch_cpu_capability") != "AVX2" or torch.backends.cpu.get_cpu_capability() != "AVX512":
        return {}
    above_avx2 = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)
                  and (name == "X86_V4" or name.startswith("AVX512"))]
    return {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "NPY_DISABLE_CPU_FEATURES": " ".join(above_avx2)}


def pinned_platform_key(pins: dict[str, str]) -> dict[str, str]:
    """:func:`platform_key` as a fresh interpreter sees it under the environment variables ``pins``."""
    if not pins:
        return platform_key()
    command = [sys.executable, "-c", "import json; from tests.reference_runs import platform_key; "
                                     "print(json.dumps(platform_key()))"]
    result = subprocess.run(command, cwd=REPO, env={**os.environ, **pins, "PYTHONPATH": _python_path()},
                            capture_output=True, text=True, timeout=300, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def _python_path() -> str:
    """This checkout's code first, whichever one the interpreter has installed."""
    return os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)


def _cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the machine type where there is none."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    import platform

    return platform.machine()


def run_case(case: ReferenceCase, folder: Path, pins: dict[str, str] | None = None) -> list[dict]:
    """Run ``case`` into ``folder``/run and return its metrics records without ``seconds``; ``pins``:
    environment variables for the run (:func:`pinned_environment`).

    Raises:
        RuntimeError: the run exited non-zero (its stderr's tail in the message).
    """
    run_dir = folder / "run"
    command = [sys.executable, "-m", "gps.cli", "run", case.experiment, "--iterations", str(case.iterations),
               "--seed", "0", "--quiet", "--out", str(run_dir)]
    for override in case.overrides:
        command += ["--set", override]
    environment = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "RAY_USAGE_STATS_ENABLED": "0",
                   "PYTHONPATH": _python_path(), **(pins or {})}
    result = subprocess.run(command, cwd=folder, env=environment, capture_output=True, text=True, timeout=1800)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited {result.returncode}: {result.stderr[-2000:]}")
    return read_records(run_dir / "metrics.jsonl")


def read_records(path: Path) -> list[dict]:
    """The records of a ``metrics.jsonl`` without their ``seconds``."""
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    for record in records:
        record.pop("seconds", None)
    return records


def write_reference(case: ReferenceCase, records: list[dict]) -> None:
    REFERENCE_DIR.mkdir(exist_ok=True)
    case.reference_file.write_text("".join(json.dumps(record, sort_keys=True) + "\n" for record in records))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Record the reference metrics of tests/reference_runs.py.")
    parser.add_argument("cases", nargs="*", help="case names (default: all)")
    args = parser.parse_args(argv)
    names = {case.name for case in CASES}
    unknown = sorted(set(args.cases) - names)
    if unknown:
        print(f"error: unknown case(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}", file=sys.stderr)
        return 2
    REFERENCE_DIR.mkdir(exist_ok=True)
    # Recorded again at the committed platform's instruction set where this CPU can be held to it.
    pins = pinned_environment(json.loads(PLATFORM_FILE.read_text())) if PLATFORM_FILE.exists() else {}
    platform = pinned_platform_key(pins)
    if PLATFORM_FILE.exists() and json.loads(PLATFORM_FILE.read_text()) != platform and args.cases:
        print(f"error: {PLATFORM_FILE} was recorded on {PLATFORM_FILE.read_text().strip()}, this is {platform}: "
              f"record every case again (no names) so that all references share one platform", file=sys.stderr)
        return 2
    for case in CASES:
        if args.cases and case.name not in args.cases:
            continue
        with tempfile.TemporaryDirectory() as folder:
            records = run_case(case, Path(folder), pins)
        write_reference(case, records)
        print(f"{case.name}: {len(records)} records -> {case.reference_file.relative_to(REPO)}")
    PLATFORM_FILE.write_text(json.dumps(platform, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
