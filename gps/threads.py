"""Scoped thread limits for the many small numerical calls of rollouts and the control core."""

from __future__ import annotations

import contextlib
from typing import Iterator

from threadpoolctl import threadpool_limits


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """One BLAS thread and one torch thread inside the block; the previous settings are restored.

    Per-step policy inference and small matrices gain nothing from a second thread and lose much to
    synchronisation on a busy 2-core machine (measured: one MLP action 0.85 ms on 1 thread against
    30 ms on 2 while another process ran; the GMM refit 2.5× faster on one BLAS thread).
    """
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(previous)
