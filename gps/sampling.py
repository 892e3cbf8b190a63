"""How an iteration's rollouts are run: the ``[sampling]`` section of an experiment.

Every setting here changes only the speed of sampling, never a sample: the noise is drawn before
any rollout, and the batched path of an agent reproduces its per-rollout loop bit for bit. A run
resumed with other settings therefore continues with the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Protocol, Sequence, runtime_checkable

import numpy as np

from gps.policy import Policy
from gps.samples import SampleBatch
from gps.task import Agent

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class SamplingConfig:
    """Where and how the rollouts of an iteration run.

    Args:
        backend: ``"local"``: in this process; ``"ray"``: on ``workers`` Ray actors, each holding its
            own simulator (``gps.ray_sampling``; needs the ``ray`` extra).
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
            iteration ends (off-policy MDGPS: the C-step's controllers, before the S-step), roll
            them out in a worker process (``gps.background_sampling``) while the iteration finishes,
            on another core. Local backend only (with Ray the rollouts run in order). False: every
            iteration samples in the driver, after the last one ended.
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


@runtime_checkable
class SamplesMany(Protocol):
    """An agent that rolls out several conditions' policies in one call, with the samples that
    ``[agent.sample(p, c, e) for p, c, e in zip(policies, conditions, noises)]`` would give."""

    def sample_many(self, policies: Sequence[Policy], conditions: Sequence[int], noises: Sequence[np.ndarray],
                    threads: int = 1) -> list[SampleBatch]:
        ...


def sample_conditions(agent: Agent, policies: Sequence[Policy], conditions: Sequence[int],
                      noises: Sequence[np.ndarray], config: SamplingConfig, task_config: Any = None) -> list[SampleBatch]:
    """Roll out ``policies[i]`` from ``conditions[i]`` with ``noises[i]`` (N_i, T, dU) for every i.

    Args:
        agent: the local agent (``backend = "local"``).
        task_config: the config that built the agent's task, which Ray workers build again
            (``backend = "ray"``).
    Returns:
        one SampleBatch per entry, the same whatever ``config`` says.
    """
    if config.backend == "ray":
        if task_config is None:
            raise ValueError("the Ray backend needs the task config to build the workers' simulators")
        from gps.ray_sampling import ray_sample

        return ray_sample(task_config, policies, conditions, noises, config.workers, config.address, config.batch,
                          config.threads)
    if config.batch and isinstance(agent, SamplesMany):
        return agent.sample_many(policies, conditions, noises, threads=config.threads)
    return [agent.sample(policy, condition, noise) for policy, condition, noise in zip(policies, conditions, noises)]
