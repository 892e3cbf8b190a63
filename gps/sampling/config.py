"""The ``[sampling]`` section of an experiment: which :class:`~gps.sampling.Sampler` runs the rollouts.

Every setting here changes only the speed of sampling, never a sample: the noise is drawn before
any rollout, and the batched path of an agent reproduces its per-rollout loop bit for bit. A run
resumed with other settings therefore continues with the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class SamplingConfig:
    """Where and how the rollouts of an iteration run.

    Args:
        backend: ``"local"``: in this process; ``"ray"``: on ``workers`` Ray actors, each holding its
            own simulator (:class:`gps.sampling.RaySampler`; needs the ``ray`` extra).
        batch: step every rollout of every condition of an iteration together (an agent that can
            batch, such as the MuJoCo agents with linear-Gaussian controllers, does; others, global
            torch policies and camera agents included, roll out one by one). False: the per-rollout
            loop, the reference implementation. Both give identical samples.
        threads: threads of the batch stepping, the caller's included (≥ 1; ignored without
            ``batch``; with Ray, per worker). The samples are the same for any number.
        workers: Ray actors (``backend = "ray"`` only).
        address: the Ray cluster to join (``ray.init(address=...)``); None: ``RAY_ADDRESS`` if set,
            else a local cluster on 127.0.0.1 started for this process.
        overlap: where the algorithm fixes the next iteration's sampling policies before its
            iteration ends (off-policy MDGPS: the C-step's controllers, before the S-step), submit
            their rollouts at once, so that they run while the iteration finishes: with the local
            backend in a worker process on another core (:class:`gps.sampling.BackgroundSampler`,
            which then runs all of the run's rollouts), with Ray on its actors. False: every
            iteration samples after the last one ended, with the local backend in this process.
    """

    backend: Literal["local", "ray"] = "local"
    batch: bool = True
    threads: int = 1
    workers: int = 2
    address: str | None = None
    overlap: bool = True

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"sampling.backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if not isinstance(self.batch, bool):
            raise ValueError(f"sampling.batch must be true or false, got {self.batch!r}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1:
            raise ValueError(f"sampling.threads must be a positive int, got {self.threads!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"sampling.workers must be a positive int, got {self.workers!r}")
        if not isinstance(self.overlap, bool):
            raise ValueError(f"sampling.overlap must be true or false, got {self.overlap!r}")
        if self.address is not None and (not isinstance(self.address, str) or not self.address.strip()):
            raise ValueError(f"sampling.address must be a non-empty string or None, got {self.address!r}")
