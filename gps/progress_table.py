"""``metrics.jsonl`` flattened to one number per column: ``progress.csv``, for pandas, spreadsheets and
plotting tools that read what Stable-Baselines3's ``progress.csv`` holds.

A record's per-condition lists become three columns each, ``<key>/mean``, ``<key>/min`` and
``<key>/max`` (booleans count as 0 and 1, so the mean of ``step_rejected`` is the fraction of
conditions; None entries, such as an unchecked ``model_spread``, are left out); scalars keep their key;
nested tables (``seconds``) join their keys with ``/``; ``warnings`` becomes their count. The file is
rewritten whole from ``metrics.jsonl`` after each iteration, so its columns are the union over the
run and it always matches the metrics after a resume.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Mapping

from gps.io import atomic_write_bytes, read_jsonl

PROGRESS_FILE = "progress.csv"
#: Columns first in every table, in this order; the others follow sorted.
LEADING = ("iteration", "episodes_total", "env_steps_total")


def flat_metrics(record: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """One metrics record as ``{column: number}`` (see the module docstring)."""
    flat: dict[str, float] = {}
    for key, value in record.items():
        name = f"{prefix}{key}"
        if key == "warnings" and not prefix:
            flat[name] = float(len(value))
        elif isinstance(value, Mapping):
            flat.update(flat_metrics(value, prefix=f"{name}/"))
        elif isinstance(value, (list, tuple)):
            numbers = [float(v) for v in value if isinstance(v, (int, float))]
            if numbers:
                flat[f"{name}/mean"] = math.fsum(numbers) / len(numbers)
                flat[f"{name}/min"] = min(numbers)
                flat[f"{name}/max"] = max(numbers)
        elif isinstance(value, (int, float)):
            flat[name] = float(value)
    return flat


def progress_csv(records: list[Mapping[str, Any]]) -> str:
    """The CSV text of ``records`` (one row each); a column a record lacks is an empty cell."""
    rows = [flat_metrics(record) for record in records]
    present = set().union(*rows) if rows else set()
    columns = [c for c in LEADING if c in present] + sorted(present - set(LEADING))
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if c not in row else _cell(row[c]) for c in columns])
    return buffer.getvalue()


def write_progress_csv(run_dir: Path, metrics_file: str) -> None:
    """Rewrite ``run_dir/progress.csv`` from ``run_dir/metrics_file`` (atomically)."""
    records = read_jsonl(Path(run_dir) / metrics_file)
    atomic_write_bytes(Path(run_dir) / PROGRESS_FILE, progress_csv(records).encode())


def _cell(value: float) -> str:
    return str(int(value)) if value.is_integer() and abs(value) < 2**53 else repr(value)
