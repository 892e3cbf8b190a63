"""Experiments: an ``experiment.toml`` naming a task, an algorithm and overrides.

An experiment folder holds ``experiment.toml``::

    task = "arm_reach"          # hyperparams/arm_reach.py
    algorithm = "traj_opt"      # a key of that file's ``algorithms``
    iterations = 12
    seed = 0

    [set]                       # optional dotted overrides
    "task.samples_per_condition" = 5

    [sampling]                  # optional: how rollouts run (gps.sampling.SamplingConfig)
    threads = 2

The hyperparameter file ``hyperparams/<task>.py`` defines ``task`` (a frozen
dataclass with a ``build()`` method returning the task: agent, cost, conditions)
and ``algorithms`` (a dict from algorithm name to its frozen config dataclass).
"""

from __future__ import annotations

import dataclasses
import importlib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence

from gps.checks import non_negative, positive
from gps.config import Config, apply_override, check_dataclass, check_value, from_mapping, parse_assignment, split_key
from gps.config import to_mapping
from gps.errors import UserError, deferred_interrupts
from gps.sampling import SamplingConfig

EXPERIMENT_FILE = "experiment.toml"
_EXPERIMENT_KEYS = frozenset({"task", "algorithm", "iterations", "seed", "set", "description", "sampling",
                              "tensorboard", "wandb"})
# What config.json holds besides the config itself: the overrides applied and the experiment folder.
_RUN_CONFIG_KEYS = ("task_name", "algorithm_name", "iterations", "seed", "task", "algorithm", "overrides",
                    "experiment", "sampling", "tensorboard", "wandb")
# They pick the hyperparameter file and its algorithm entry: an override cannot change them.
_FIXED_KEYS = MappingProxyType({"task_name": "task", "algorithm_name": "algorithm"})


@dataclass(frozen=True)
class ExperimentConfig(Config):
    """Everything a run needs, resolved from the experiment, its hyperparameters and overrides.

    Args:
        task_name: the hyperparameter module's name (``hyperparams/<task_name>.py``).
        algorithm_name: which algorithm to run (``traj_opt``, ``mdgps``, ``badmm``).
        task: the task's config dataclass (agent, costs, conditions, samples per condition).
        algorithm: the algorithm's config dataclass.
        iterations: number of iterations to run.
        seed: the run's seed; every iteration's random draws derive from it.
        sampling: how the rollouts run (batched or one by one, threads); changes no number.
        tensorboard: also write TensorBoard event files under ``RUN_DIR/tensorboard/``
            (:mod:`gps.tensorboard_log`; the ``tensorboard`` extra).
        wandb: also log to Weights & Biases, offline unless ``WANDB_MODE`` says otherwise, under
            ``RUN_DIR/wandb/`` (:mod:`gps.wandb_log`; the ``wandb`` extra).
    """

    task_name: str
    algorithm_name: str
    task: Any
    algorithm: Any
    iterations: int = 10
    seed: int = 0
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    tensorboard: bool = False
    wandb: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("ExperimentConfig.iterations", self.iterations)
        non_negative("ExperimentConfig.seed", self.seed)


    def to_json(self) -> dict:
        return {"task_name": self.task_name, "algorithm_name": self.algorithm_name,
                "iterations": self.iterations, "seed": self.seed,
                "task": to_mapping(self.task), "algorithm": to_mapping(self.algorithm),
                "sampling": to_mapping(self.sampling), "tensorboard": self.tensorboard, "wandb": self.wandb}


def _import_hyperparams(task_name: str):
    if not task_name.isidentifier():
        raise UserError(f"task {task_name!r} is not a valid hyperparameter module name")
    module_name = f"hyperparams.{task_name}"
    try:
        with deferred_interrupts():  # it imports the agents and algorithms: MuJoCo, pinocchio, torch
            module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        if error.name in (module_name, "hyperparams"):
            raise UserError(f"no hyperparameter file hyperparams/{task_name}.py for task {task_name!r}") from None
        raise UserError(f"hyperparams/{task_name}.py: cannot import {error.name!r}") from None
    except (TypeError, ValueError, UserError) as error:
        raise UserError(f"hyperparams/{task_name}.py: {error}") from None
    for attribute in ("task", "algorithms"):
        if not hasattr(module, attribute):
            raise UserError(f"hyperparams/{task_name}.py must define {attribute!r}")
    if not dataclasses.is_dataclass(module.task):
        raise UserError(f"hyperparams/{task_name}.py: 'task' must be a config dataclass")
    if not isinstance(module.algorithms, Mapping):
        raise UserError(f"hyperparams/{task_name}.py: 'algorithms' must be a dict of algorithm configs")
    return module


def hyperparameter_defaults(task_name: str, algorithm_name: str) -> tuple[Any, Any]:
    """The task config and algorithm config a hyperparameter file defines, type-checked."""
    module = _import_hyperparams(task_name)
    if algorithm_name not in module.algorithms:
        raise UserError(f"hyperparams/{task_name}.py defines no algorithm {algorithm_name!r} "
                        f"(it has: {', '.join(module.algorithms)})")
    task, algorithm = module.task, module.algorithms[algorithm_name]
    check_dataclass(task, f"hyperparams/{task_name}.py task")
    check_dataclass(algorithm, f"hyperparams/{task_name}.py algorithms[{algorithm_name!r}]")
    return task, algorithm


#: The experiment folders this repository ships, which ``gps run NAME`` finds by name.
SHIPPED_EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def shipped_experiment_names() -> list[str]:
    """Names of the shipped experiments (folders under :data:`SHIPPED_EXPERIMENTS` with an experiment file)."""
    if not SHIPPED_EXPERIMENTS.is_dir():
        return []
    return sorted(path.parent.name for path in SHIPPED_EXPERIMENTS.glob(f"*/{EXPERIMENT_FILE}"))


def resolve_experiment_dir(exp_dir: Path) -> Path:
    """``exp_dir`` itself if it exists or is a path; a bare name that is not a folder here names a
    shipped experiment (``arm_reach`` → ``experiments/arm_reach`` of this repository)."""
    exp_dir = Path(exp_dir)
    if exp_dir.exists() or len(exp_dir.parts) != 1:
        return exp_dir
    shipped = SHIPPED_EXPERIMENTS / exp_dir.name
    return shipped if (shipped / EXPERIMENT_FILE).is_file() else exp_dir


def read_experiment_file(exp_dir: Path) -> dict:
    exp_dir = Path(exp_dir)
    if not exp_dir.exists():
        if len(exp_dir.parts) == 1:
            raise UserError(f"experiment {str(exp_dir)!r} is neither a folder nor a shipped experiment "
                            f"(shipped: {', '.join(shipped_experiment_names())})")
        raise UserError(f"experiment folder {exp_dir} does not exist")
    if not exp_dir.is_dir():
        raise UserError(f"experiment path {exp_dir} is not a folder")
    path = exp_dir / EXPERIMENT_FILE
    if not path.is_file():
        raise UserError(f"experiment folder {exp_dir} has no {EXPERIMENT_FILE}")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"{path}: not valid TOML ({error})") from None
    unknown = sorted(set(data) - _EXPERIMENT_KEYS)
    if unknown:
        raise UserError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(_EXPERIMENT_KEYS))})")
    for key in ("task", "algorithm"):
        if not isinstance(data.get(key), str):
            raise UserError(f"{path}: {key!r} must be a string naming the {key}")
    if "description" in data and not isinstance(data["description"], str):
        raise UserError(f"{path}: 'description' must be a string, got {data['description']!r}")
    if "set" in data and not isinstance(data["set"], dict):
        raise UserError(f"{path}: [set] must be a table of dotted keys")
    if "sampling" in data and not isinstance(data["sampling"], dict):
        raise UserError(f"{path}: [sampling] must be a table (backend, batch, threads)")
    return data


def apply_overrides(config: ExperimentConfig, overrides: Sequence[tuple[str, Any]], where: str) -> ExperimentConfig:
    """Apply ``(dotted key, value)`` pairs in order; ``task_name`` and ``algorithm_name`` are refused."""
    for key, value in overrides:
        head = split_key(key, where)[0]
        if head in _FIXED_KEYS:
            raise UserError(f"{where} {key}: cannot be overridden; it is the experiment's "
                            f"{_FIXED_KEYS[head]!r} entry in {EXPERIMENT_FILE}")
        config = apply_override(config, key, value, where)
    return config


def load_experiment(exp_dir: Path, set_args: Sequence[str] = (), iterations: int | None = None,
                    seed: int | None = None) -> tuple[ExperimentConfig, list[str]]:
    """Resolve an experiment folder into a config.

    Order: hyperparameter defaults, then the experiment's ``[sampling]`` and ``[set]`` tables, then the
    command line's ``--set`` assignments, then ``--iterations`` and ``--seed``.

    Returns:
        The config and the list of overrides applied (as ``key=value`` strings).
    """
    data = read_experiment_file(exp_dir)
    task, algorithm = hyperparameter_defaults(data["task"], data["algorithm"])
    try:
        config = ExperimentConfig(task_name=data["task"], algorithm_name=data["algorithm"], task=task,
                                  algorithm=algorithm)
    except ValueError as error:
        raise UserError(f"{exp_dir}/{EXPERIMENT_FILE}: {error}") from None
    file_overrides = [(key, data[key]) for key in ("iterations", "seed", "sampling", "tensorboard", "wandb")
                      if key in data]
    file_overrides += list(data.get("set", {}).items())
    config = apply_overrides(config, file_overrides, f"{exp_dir}/{EXPERIMENT_FILE}")
    cli_overrides = [parse_assignment(text) for text in set_args]
    config = apply_overrides(config, cli_overrides, "--set")
    if iterations is not None:
        config = apply_overrides(config, [("iterations", iterations)], "--iterations")
    if seed is not None:
        config = apply_overrides(config, [("seed", seed)], "--seed")
    applied = [f"{k}={v!r}" for k, v in file_overrides + cli_overrides]
    return config, applied


def config_from_json(data: Mapping[str, Any], where: str = "config.json") -> ExperimentConfig:
    """Rebuild a run's saved config (``config.json``) strictly, for ``gps resume``.

    Every key must be known and every value of its type; the task and algorithm are rebuilt
    field by field against the hyperparameter file's config classes.
    """
    unknown = [key for key in data if key not in _RUN_CONFIG_KEYS]
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(_RUN_CONFIG_KEYS)})")
    missing = [key for key in _RUN_CONFIG_KEYS[:6] if key not in data]
    if missing:
        raise UserError(f"{where}: missing key {missing[0]!r}")
    task_name = check_value(data["task_name"], str, f"{where} task_name")
    algorithm_name = check_value(data["algorithm_name"], str, f"{where} algorithm_name")
    check_value(data.get("overrides", []), tuple[str, ...], f"{where} overrides")
    check_value(data.get("experiment", ""), str, f"{where} experiment")
    # Runs recorded before the [sampling] section have none: the defaults.
    sampling = from_mapping(SamplingConfig, check_value(data.get("sampling", {}), dict, f"{where} sampling"),
                            f"{where} sampling")
    task_default, algorithm_default = hyperparameter_defaults(task_name, algorithm_name)
    task = from_mapping(type(task_default), check_value(data["task"], dict, f"{where} task"), f"{where} task")
    algorithm = from_mapping(type(algorithm_default), check_value(data["algorithm"], dict, f"{where} algorithm"),
                             f"{where} algorithm")
    try:
        return ExperimentConfig(task_name=task_name, algorithm_name=algorithm_name, task=task, algorithm=algorithm,
                                iterations=check_value(data["iterations"], int, f"{where} iterations"),
                                seed=check_value(data["seed"], int, f"{where} seed"), sampling=sampling,
                                # Runs recorded before the option have none: off.
                                tensorboard=check_value(data.get("tensorboard", False), bool,
                                                        f"{where} tensorboard"),
                                wandb=check_value(data.get("wandb", False), bool, f"{where} wandb"))
    except ValueError as error:
        raise UserError(f"{where}: {error}") from None
