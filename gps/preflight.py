"""What a run is checked for before its folder is written: its task and algorithm build, its episodes
are long enough, its devices exist, its optional dependencies are installed, its Ray cluster answers."""

from __future__ import annotations

import dataclasses
from typing import Any

from gps.algorithms import build_algorithm
from gps.algorithms.base import Algorithm
from gps.errors import UserError, deferred_interrupts
from gps.experiment import ExperimentConfig
from gps.sampling import check_ray_address, require_ray
from gps.task import Task
from gps.tensorboard_log import require_tensorboard
from gps.wandb_log import require_wandb

MIN_STEPS = 2  # the dynamics are fitted on (x_t, u_t, x_{t+1}): an episode needs two steps at least


def build_task_and_algorithm(config: ExperimentConfig) -> tuple[Task, Algorithm]:
    """The run's task and algorithm, refusing with a ``UserError`` what cannot run here."""
    with deferred_interrupts():  # building imports extension modules lazily (pinocchio, dm_control, torch)
        try:
            task = config.task.build()
        except (ValueError, TypeError) as error:
            raise UserError(f"task {config.task_name!r}: {error}") from None
        if task.agent.T < MIN_STEPS:
            raise UserError(f"task {config.task_name!r}: episodes of T={task.agent.T} step(s) are too short "
                            f"to run; fitting dynamics needs T >= {MIN_STEPS}")
        check_devices(config.algorithm, "algorithm")
        if config.tensorboard:
            require_tensorboard()
        if config.wandb:
            require_wandb()
        if config.sampling.backend == "ray":
            require_ray()
            check_ray_address(config.sampling.address)
        return task, build_algorithm(config.algorithm_name, config.algorithm, task)


def check_devices(config: Any, where: str) -> None:
    """Every ``device`` field in the config tree ``config`` (labelled ``where``) names a torch device
    this machine has."""
    for f in dataclasses.fields(config):
        value, label = getattr(config, f.name), f"{where}.{f.name}"
        if f.name == "device" and isinstance(value, str) and value != "cpu":
            _check_device(value, label)
        for item in value if isinstance(value, tuple) else (value,):
            if dataclasses.is_dataclass(item) and not isinstance(item, type):
                check_devices(item, label)


def _check_device(value: str, label: str) -> None:
    import torch

    from gps.policy_opt import resolve_device

    try:
        resolve_device(value)
    except ValueError as error:
        raise UserError(f"{label}: {error}") from None
    index = value.partition(":")[2]
    if index.isdecimal() and int(index) >= torch.cuda.device_count():
        raise UserError(f"{label}: {value!r} asks for a CUDA device this machine does not have "
                        f"({torch.cuda.device_count()} found)")
