"""Weights & Biases logging of a run (``RUN_DIR/wandb/``): every column of ``progress.csv`` as a
scalar per iteration, the run's resolved configuration as the W&B run's config. Needs the ``wandb``
extra; off by default.

It never needs the network: the W&B run is offline unless ``WANDB_MODE`` says otherwise
(``WANDB_MODE=online`` with a logged-in ``wandb``), and an offline run is uploaded later with
``wandb sync RUN_DIR/wandb/offline-run-*``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

from gps.errors import UserError
from gps.progress_table import flat_metrics

WANDB_DIR = "wandb"
#: W&B's project of the runs, unless ``WANDB_PROJECT`` names another.
DEFAULT_PROJECT = "gps"


def require_wandb() -> None:
    """UserError unless the wandb package can be imported."""
    try:
        import wandb  # noqa: F401
    except ImportError as error:
        raise UserError(f"wandb = true needs the wandb package ({error}); install it with pip install -e '.[wandb]'") \
            from None


class WandbLog:
    """Logs each iteration's record to a W&B run kept under ``folder`` (a resume starts another W&B run
    in the same folder, its steps continuing from the resumed iteration).

    Args:
        folder: where W&B keeps the run (``RUN_DIR``; it writes ``RUN_DIR/wandb/``).
        name: the W&B run's name (the run folder's).
        config: the run's resolved configuration (``config.json``).
    """

    def __init__(self, folder: Path, name: str, config: Mapping[str, Any]) -> None:
        import wandb

        mode = os.environ.get("WANDB_MODE", "offline")
        self._run = wandb.init(dir=str(folder), name=name, config=dict(config), mode=mode,
                               project=os.environ.get("WANDB_PROJECT", DEFAULT_PROJECT),
                               settings=wandb.Settings(console="off", silent=True))

    def __call__(self, record: Mapping[str, Any]) -> None:
        step = int(record["iteration"])
        self._run.log({tag: value for tag, value in flat_metrics(record).items() if tag != "iteration"}, step=step)

    def close(self) -> None:
        self._run.finish()
