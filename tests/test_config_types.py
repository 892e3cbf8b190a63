"""Every configuration checks its fields' types when it is built, however it is built (gps.config.Config).

The configs are found by walking the subclasses of :class:`gps.config.Config` after importing every
module of ``gps`` and ``agents``, so a new config is covered without being listed here; a config
whose ``__post_init__`` forgets ``super().__post_init__()`` fails.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
import typing
from pathlib import Path

import numpy as np
import pytest

import agents
import gps
from gps.config import Config, check_dataclass
from gps.errors import ConfigError

#: modules that need an optional extra or a display to import
_OPTIONAL = ()


def _import_everything() -> None:
    for package in (gps, agents):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if not info.name.startswith(_OPTIONAL):
                importlib.import_module(info.name)


def _configs() -> list[type]:
    _import_everything()
    found, stack = [], list(Config.__subclasses__())
    while stack:
        cls = stack.pop()
        stack.extend(cls.__subclasses__())
        if dataclasses.is_dataclass(cls) and cls not in found:
            found.append(cls)
    return sorted(found, key=lambda cls: (cls.__module__, cls.__qualname__))


def _example(cls: type):
    """A valid instance: the defaults, or for a config with required fields the one a shipped default holds."""
    try:
        return cls()
    except (TypeError, ValueError):  # required fields, or defaults that are not a valid config alone
        pass
    from agents.panda.peg import PegTaskConfig
    from agents.panda.push import PushTaskConfig
    from agents.panda.reach import ReachTaskConfig
    from gps.experiment import load_experiment

    holders = {
        "ArmCondition": lambda: agents.panda.conditions.ArmCondition(agents.panda.conditions.READY_QPOS),
        "ReachCondition": lambda: ReachTaskConfig().agent.conditions[0],
        "PegCondition": lambda: PegTaskConfig().agent.conditions[0],
        "PushCondition": lambda: PushTaskConfig().agent.conditions[0],
        "StateCostConfig": lambda: PushTaskConfig().block_cost,
        "StateBoundsCostConfig": lambda: gps.costs.StateBoundsCostConfig("joint_pos", (-1.0,), (1.0,)),
        "ActionCostConfig": lambda: gps.costs.ActionCostConfig((1.0, 2.0)),
        "Metric": lambda: gps.task.Metric("distance", "distance to target", "m", "dist"),
        "WeightedSumCost": lambda: gps.costs.WeightedSumCost(
            ((gps.costs.ActionCost(gps.costs.ActionCostConfig((1.0,))), 1.0),)),
        "RolloutConfig": lambda: ReachTaskConfig().agent.rollout(),
        "SeededTaskConfig": lambda: agents.seeded.SeededTaskConfig(agent=agents.dmc.SuiteAgentConfig(),
                                                                   state_costs=agents.dmc.SuiteTaskConfig().state_costs),
        "GymTaskConfig": lambda: importlib.import_module("hyperparams.gym_reacher").task,
        "GymAgentConfig": lambda: importlib.import_module("hyperparams.gym_reacher").task.agent,
        "ExperimentConfig": lambda: load_experiment(Path(__file__).parents[1] / "experiments" / "arm_reach")[0],
    }
    return holders[cls.__name__]()


#: a wrong value for a field of each simple type
_WRONG = {float: "1.0", int: 1.5, bool: 1, str: 3}


def _wrong_value(hint):
    """A value of the wrong type for a field annotated ``hint``, or None where this test has none."""
    if hint in _WRONG:
        return _WRONG[hint]
    if typing.get_origin(hint) is tuple and typing.Any not in typing.get_args(hint):
        return (object(),)  # no element type admits it (a fixed-length tuple also has the wrong length)
    if dataclasses.is_dataclass(hint):
        return 3
    return None

CONFIGS = _configs()


def test_the_walk_finds_the_configs():
    names = {cls.__name__ for cls in CONFIGS}
    assert {"ExperimentConfig", "SamplingConfig", "KLConstrainedLQR", "SStepConfig", "NetworkConfig",
            "ReachTaskConfig", "PandaReachConfig", "ReachCondition", "SuiteTaskConfig", "CameraConfig",
            "StateCostConfig", "MDGPSConfig", "BADMMConfig", "PILQRMDGPSConfig"} <= names


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda cls: cls.__name__)
def test_a_wrong_type_is_refused_at_construction_naming_the_field(cls):
    example = _example(cls)
    check_dataclass(example)  # the example itself is valid all the way down
    hints = typing.get_type_hints(cls)
    checked = 0
    for field in dataclasses.fields(cls):
        wrong = _wrong_value(hints[field.name]) if field.init else None
        if wrong is None:
            continue
        with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{field.name}\b"):
            dataclasses.replace(example, **{field.name: wrong})
        checked += 1
    assert checked > 0, f"{cls.__name__} has no field this test can give a wrong type"


def test_values_are_kept_in_canonical_form():
    from agents.panda.conditions import ReachCondition
    from gps.policy_opt.networks import NetworkConfig

    condition = ReachCondition(initial_qpos=np.zeros(7), target=[np.float32(0.5), 0, 1])
    assert condition.initial_qpos == (0.0,) * 7 and type(condition.target[0]) is float
    assert type(condition.target[1]) is float and condition.target == (0.5, 0.0, 1.0)
    network = NetworkConfig(hidden=[8, np.int64(8)], temperature=2)
    assert network.hidden == (8, 8) and type(network.hidden[1]) is int and type(network.temperature) is float


def test_ranges_are_one_error_type_too():
    from gps.policy_opt.trainer import SStepConfig

    with pytest.raises(ConfigError, match="SStepConfig.learning_rate must be > 0"):
        SStepConfig(learning_rate=0.0)
    assert issubclass(ConfigError, ValueError)
