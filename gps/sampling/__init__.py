"""Sampling: the rollouts of an iteration, behind one :class:`Sampler` interface.

* :class:`LocalSampler` — in this process: the per-rollout loop, or ``mujoco.batch`` threads.
* :class:`BackgroundSampler` — in a worker process, so that rollouts submitted early (the next
  iteration's, ``sampling.overlap``) run while this process trains.
* :class:`RaySampler` — on Ray actors (``sampling.backend = "ray"``).

:func:`make_sampler` picks one from the experiment's ``[sampling]`` section. Every backend gives the
same samples bit for bit, so the choice changes speed only. :class:`IterationRollouts` is the
training loop's view of its sampler: an iteration's rollouts with their noise, the next ones
submitted ahead.
"""

from __future__ import annotations

from typing import Any

from gps.sampling.ahead import IterationRollouts
from gps.sampling.background import BackgroundSampler
from gps.sampling.base import Sampler, SamplesMany
from gps.sampling.config import BACKENDS, SamplingConfig
from gps.sampling.local import LocalSampler, roll_out
from gps.sampling.ray_backend import RaySampler, check_ray_address, require_ray
from gps.task import Agent

__all__ = ["BACKENDS", "BackgroundSampler", "IterationRollouts", "LocalSampler", "RaySampler", "Sampler", "SamplesMany",
           "SamplingConfig", "check_ray_address", "make_sampler", "require_ray", "roll_out"]


def make_sampler(config: SamplingConfig, agent: Agent, task_config: Any, submits_early: bool = False) -> Sampler:
    """The sampler ``config`` asks for.

    Args:
        config: the experiment's ``[sampling]`` section.
        agent: this process's simulator (the local backend's).
        task_config: the config that built ``agent``'s task, which worker processes and Ray actors build again.
        submits_early: whether the caller will submit rollouts before it needs them (an algorithm
            that announces its next sampling policies); with ``overlap`` on the local backend they
            then run in a worker process.
    """
    if config.backend == "ray":
        return RaySampler(task_config, config)
    if config.overlap and submits_early:
        return BackgroundSampler(task_config, config)
    return LocalSampler(agent, config)
