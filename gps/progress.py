"""The live progress display: one table per iteration, a status line while phases run."""

from __future__ import annotations

import contextlib
import sys
from typing import Iterator

from rich.console import Console
from rich.table import Table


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

    def iteration(self, record: dict) -> None:
        """Show one ``metrics.jsonl`` record: its table (unless quiet), then its warnings (always)."""
        if not self.quiet:
            self.console.print(self._iteration_table(record))
        for warning in record.get("warnings", []):
            self.warning(f"iteration {record['iteration']}: {warning}")

    def _iteration_table(self, record: dict) -> Table:
        seconds = record["seconds"]
        title = (f"iteration {record['iteration']} · {record['episodes_total']} episodes · "
                 + " ".join(f"{name} {value:.2f}s" for name, value in seconds.items()))
        table = Table(title=title, title_justify="left", show_edge=False, pad_edge=False)
        for column in ("cond", "cost", "dist [m]", "kl/target", "eta", "step"):
            table.add_column(column, justify="right")
        if "policy_final_distance" in record:
            table.add_column("policy dist [m]", justify="right")
        for m, cost in enumerate(record["cost"]):
            row = [str(m), f"{cost:.2f}", f"{record['final_distance'][m]:.4f}",
                   f"{record['kl'][m]:.1f}/{record['kl_target'][m]:.1f}", f"{record['eta'][m]:.2g}",
                   f"{record['step_mult'][m]:.2g}"]
            if "policy_final_distance" in record:
                row.append(f"{record['policy_final_distance'][m]:.4f}")
            table.add_row(*row)
        return table

    def warning(self, text: str) -> None:
        """A line on stderr, shown even when quiet: something worked around that the user should know."""
        print(f"gps: warning: {text}", file=sys.stderr)

    def evaluation(self, record: dict) -> None:
        """Show a ``gps eval`` record: per condition and overall success and distances."""
        if self.quiet:
            return
        table = Table(title=f"global policy at iteration {record['iteration']}, {record['conditions']} conditions, "
                            f"{record['episodes_per_condition']} episode(s) each", title_justify="left",
                      show_edge=False, pad_edge=False)
        for column in ("condition", "success", "mean dist [m]", "max dist [m]", "cost"):
            table.add_column(column, justify="right")
        rows = [(str(m), summary) for m, summary in enumerate(record["per_condition"])]
        rows.append(("all", record["overall"]))
        for name, summary in rows:
            table.add_row(name, f"{100 * summary['success_rate']:.0f} %", f"{summary['mean_final_distance']:.4f}",
                          f"{summary['max_final_distance']:.4f}", f"{summary['mean_cost']:.2f}")
        self.console.print(table)
