"""Rollouts in this process (``sampling.backend = "local"``): the per-rollout loop, or every
rollout of a request stepped together on ``mujoco.batch`` threads where the agent can."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from gps.policy import Policy
from gps.samples import SampleBatch
from gps.sampling.base import Request, Sampler, SamplesMany
from gps.sampling.config import SamplingConfig
from gps.task import Agent, TimesRendering


def roll_out(agent: Agent, policies: Sequence[Policy], conditions: Sequence[int], noises: Sequence[np.ndarray],
             batch: bool, threads: int) -> list[SampleBatch]:
    """Policy i from condition i with noise i, (N_i, T, dU), for every i: through the agent's
    ``sample_many`` with ``batch`` (an agent that has one), else one ``sample`` call per entry."""
    if batch and isinstance(agent, SamplesMany):
        return agent.sample_many(policies, conditions, noises, threads=threads)
    return [agent.sample(policy, condition, noise) for policy, condition, noise in zip(policies, conditions, noises)]


class LocalSampler(Sampler):
    """Runs each request in this process when its result is asked for.

    Args:
        agent: the simulator the rollouts run on.
        config: ``batch`` and ``threads`` are read (the backend is this one whatever it says).
    """

    def __init__(self, agent: Agent, config: SamplingConfig = SamplingConfig()) -> None:
        super().__init__()
        self.agent = agent
        self.batch = config.batch and isinstance(agent, SamplesMany)
        self.threads = config.threads
        self._request: Request | None = None

    def _start(self, request: Request) -> None:
        self._request = request

    def _finish(self) -> tuple[list[SampleBatch], dict[str, float]]:
        (policies, conditions, noises), self._request = self._request, None
        timed = isinstance(self.agent, TimesRendering)
        before = self.agent.rendering_seconds if timed else 0.0
        batches = roll_out(self.agent, policies, conditions, noises, self.batch, self.threads)
        rendering = self.agent.rendering_seconds - before if timed else 0.0
        return batches, ({"rendering": rendering} if rendering > 0 else {})

    def close(self) -> None:
        super().close()
        self._request = None
