"""TensorBoard event files of a run (``RUN_DIR/tensorboard/``): every column of ``progress.csv`` as a
scalar per iteration — per condition the mean, min and max of each metric (``cost/mean``,
``final_distance/max``), and the seconds of each phase (``seconds/sstep``) — so that a GPS run sits in
TensorBoard beside a Stable-Baselines3 one. Needs the ``tensorboard`` extra."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from gps.errors import UserError
from gps.progress_table import flat_metrics

TENSORBOARD_DIR = "tensorboard"


def require_tensorboard() -> None:
    """UserError unless torch's TensorBoard writer can be imported."""
    try:
        import tensorboard  # noqa: F401
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError as error:
        raise UserError(f"tensorboard = true needs the tensorboard package ({error}); "
                        "install it with pip install -e '.[tensorboard]'") from None


class TensorBoardLog:
    """Appends each iteration's record to the event files under ``folder`` (a resume adds a file)."""

    def __init__(self, folder: Path) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(log_dir=str(folder))

    def __call__(self, record: Mapping[str, Any]) -> None:
        step = int(record["iteration"])
        for tag, value in flat_metrics(record).items():
            if tag != "iteration":
                self._writer.add_scalar(tag, value, global_step=step)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
