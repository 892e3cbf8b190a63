"""How an iteration's rollouts are run: the ``[sampling]`` section of an experiment.

Every setting here changes only the speed of sampling, never a sample: the noise is drawn before
any rollout, and the batched path of an agent reproduces its per-rollout loop bit for bit. A run
resumed with other settings therefore continues with the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, Sequence, runtime_checkable

import numpy as np

from gps.policy import Policy
from gps.samples import SampleBatch
from gps.task import Agent

BACKENDS = ("local",)


@dataclass(frozen=True)
class SamplingConfig:
    """Where and how the rollouts of an iteration run.

    Args:
        backend: ``"local"``: in this process.
        batch: step every rollout of every condition of an iteration together (an agent that can
            batch, such as the MuJoCo agents with linear-Gaussian controllers, does; others, global
            torch policies and camera agents included, roll out one by one). False: the per-rollout
            loop, the reference implementation. Both give identical samples.
        threads: threads of the batch stepping, the caller's included (≥ 1; ignored without
            ``batch``). The samples are the same for any number.
    """

    backend: Literal["local"] = "local"
    batch: bool = True
    threads: int = 1

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"sampling.backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if not isinstance(self.batch, bool):
            raise ValueError(f"sampling.batch must be true or false, got {self.batch!r}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1:
            raise ValueError(f"sampling.threads must be a positive int, got {self.threads!r}")


@runtime_checkable
class SamplesMany(Protocol):
    """An agent that rolls out several conditions' policies in one call, with the samples that
    ``[agent.sample(p, c, e) for p, c, e in zip(policies, conditions, noises)]`` would give."""

    def sample_many(self, policies: Sequence[Policy], conditions: Sequence[int], noises: Sequence[np.ndarray],
                    threads: int = 1) -> list[SampleBatch]:
        ...


def sample_conditions(agent: Agent, policies: Sequence[Policy], conditions: Sequence[int],
                      noises: Sequence[np.ndarray], config: SamplingConfig) -> list[SampleBatch]:
    """Roll out ``policies[i]`` from ``conditions[i]`` with ``noises[i]`` (N_i, T, dU) for every i.

    Returns:
        one SampleBatch per entry, the same whatever ``config`` says.
    """
    if config.batch and isinstance(agent, SamplesMany):
        return agent.sample_many(policies, conditions, noises, threads=config.threads)
    return [agent.sample(policy, condition, noise) for policy, condition, noise in zip(policies, conditions, noises)]
