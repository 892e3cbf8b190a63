"""The live progress display: one table per iteration, a status line while phases run."""

from __future__ import annotations

import contextlib
import sys
from typing import Iterator, Sequence

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from gps.task import Metric

#: Up to this many conditions the iteration table has a row per condition; beyond it (a
#: 100-condition task) the costliest few and the mean, min and max over all.
MAX_TABLE_CONDITIONS = 20
WORST_CONDITIONS = 5


class ProgressDisplay:
    """Prints per-iteration results to the terminal (plain lines when not a TTY)."""

    def __init__(self, quiet: bool = False, console: Console | None = None) -> None:
        self.quiet = quiet
        self.console = console or Console(file=sys.stdout, highlight=False)

    def message(self, text: str) -> None:
        if not self.quiet:
            self.console.print(text)

    @contextlib.contextmanager
    def phase(self, text: str) -> Iterator[None]:
        """A spinner with ``text`` while the block runs (terminal only)."""
        if self.quiet or not self.console.is_terminal:
            yield
            return
        with self.console.status(text, spinner="dots"):
            yield

    def iteration(self, record: dict, metrics: Sequence[Metric] = ()) -> None:
        """Show one ``metrics.jsonl`` record: its table (unless quiet), then its warnings (always).

        Args:
            metrics: the task's metrics, shown per condition (and the global policy's, when recorded).
        """
        if not self.quiet:
            self.console.print(self._iteration_table(record, metrics), crop=False)
        for warning in record.get("warnings", []):
            self.warning(f"iteration {record['iteration']}: {warning}")

    def _iteration_table(self, record: dict, metrics: Sequence[Metric]) -> Table:
        seconds = record["seconds"]
        M = len(record["cost"])
        # name=value: a wrapped title never parts a phase from its seconds.
        title = (f"iteration {record['iteration']} · {record['episodes_total']} episodes · "
                 + " ".join(f"{name}={value:.2f}s" for name, value in seconds.items()))
        if M > MAX_TABLE_CONDITIONS:
            title += (f"\n{M} conditions: the {WORST_CONDITIONS} costliest, then the mean, min and max "
                      "over all")
        shown = [m for m in metrics if m.name in record]
        policy = [m for m in shown if f"policy_{m.name}" in record]
        # (header, record key, format of one value); kl/target is two keys in one cell.
        columns = [("cost", "cost", "{:.2f}"), *((_header(m), m.name, "{:.4f}") for m in shown)]
        columns += [("success", "success_rate", "{:.0%}")] if "success_rate" in record else []
        columns += [("kl/target", ("kl", "kl_target"), "{:.1f}/{:.1f}"), ("eta", "eta", "{:.2g}"),
                    ("step", "step_mult", "{:.2g}"), ("PI² KL", "pi2_weight_kl", "{:.2g}")]
        columns += [(f"policy {_header(m)}", f"policy_{m.name}", "{:.4f}") for m in policy]
        # An algorithm shows what it records: PI² has no C-step (no kl, eta or step multiplier).
        columns = [c for c in columns if all(k in record for k in (c[1] if isinstance(c[1], tuple) else (c[1],)))]
        headers = ["cond"] + [header for header, _, _ in columns]
        values = {key: np.asarray(record[key], dtype=float) for _, keys, _ in columns
                  for key in (keys if isinstance(keys, tuple) else (keys,))}

        def cells(pick) -> list[str]:
            """One row: ``pick`` reduces each key's (M,) values to the one shown."""
            return [form.format(*(pick(values[k]) for k in (keys if isinstance(keys, tuple) else (keys,))))
                    .replace("%", " %") for _, keys, form in columns]

        if M <= MAX_TABLE_CONDITIONS:
            rows = [[str(m), *cells(lambda v: v[m])] for m in range(M)]
        else:
            worst = np.argsort(-values["cost"], kind="stable")[:WORST_CONDITIONS]
            rows = [[str(m), *cells(lambda v: v[m])] for m in worst]
            rows += [[name, *cells(reduce)] for name, reduce in (("mean", np.mean), ("min", np.min), ("max", np.max))]
        return _table(title, headers, rows)

    def warning(self, text: str) -> None:
        """A line on stderr, shown even when quiet: something worked around that the user should know."""
        print(f"gps: warning: {text}", file=sys.stderr)

    def evaluation(self, record: dict) -> None:
        """Show a ``gps eval`` record: per condition and overall the success rate, the mean and max
        of each of the task's metrics (named in ``record["metrics"]``) and the mean cost."""
        if self.quiet:
            return
        evaluated = record.get("evaluated", "global_policy").replace("_", " ")
        title = (f"{evaluated} at iteration {record['iteration']}, {record['conditions']} conditions, "
                 f"{record['episodes_per_condition']} episode(s) each")
        metrics = [Metric(**spec) for spec in record["metrics"]]
        headers = ["condition", "success"]
        for metric in metrics:
            headers += [f"mean {_header(metric)}", f"max {_header(metric)}"]
        headers.append("cost")
        summaries = [(str(m), summary) for m, summary in enumerate(record["per_condition"])]
        summaries.append(("all", record["overall"]))
        rows = []
        for name, summary in summaries:
            cells = [name, f"{100 * summary['success_rate']:.0f} %"]
            for metric in metrics:
                cells += [f"{summary[f'mean_{metric.name}']:.4f}", f"{summary[f'max_{metric.name}']:.4f}"]
            rows.append([*cells, f"{summary['mean_cost']:.2f}"])
        self.console.print(_table(title, headers, rows), crop=False)


def _table(title: str, headers: list[str], rows: list[list[str]]) -> Table:
    """A right-aligned table whose columns never shrink below their widest cell: on a narrow
    terminal or a log (80 columns) a row runs long rather than printing ``986.0…``."""
    table = Table(title=title, title_justify="left", show_edge=False, pad_edge=False)
    for i, header in enumerate(headers):
        width = max([len(Text.from_markup(header).plain)] + [len(row[i]) for row in rows])
        table.add_column(header, justify="right", no_wrap=True, min_width=width)
    for row in rows:
        table.add_row(*row)
    return table


def _header(metric: Metric) -> str:
    """A metric's table header: its short name and unit, e.g. ``dist [m]``."""
    return escape(f"{metric.column} [{metric.unit}]" if metric.unit else metric.column)  # "[m]" is not markup
