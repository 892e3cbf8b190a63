"""The ``[sampling]`` section of an experiment: which :class:`~gps.sampling.Sampler` runs the rollouts.

Every setting here changes only the speed of sampling, never a sample: the noise is drawn before
any rollout, and the batched path of an agent reproduces its per-rollout loop bit for bit. A run
resumed with other settings therefore continues with the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from gps.checks import positive, require
from gps.config import Config

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class SamplingConfig(Config):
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
        super().__post_init__()
        positive("sampling.threads", self.threads)
        positive("sampling.workers", self.workers)
        require(self.address is None or bool(self.address.strip()),
                f"sampling.address must be a non-empty string or None, got {self.address!r}")
