"""What the tasks share whose conditions are seeds of a foreign simulator's own initialisation
(dm_control's suite, :mod:`agents.dmc`; gymnasium's MuJoCo envs, :mod:`agents.gym_mujoco`): the
rollout loop, which seeds a build runs, the perturbed repeats of a seed, the smooth cost, and the task
methods that only pass through to the agent."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gps.checks import batch_array, condition_index, non_negative, not_empty, positive, require
from gps.config import Config
from gps.costs import (ActionCost, ActionCostConfig, StateBoundsCost, StateBoundsCostConfig, StateCost,
                       StateCostConfig, WeightedSumCost)
from gps.policy import Policy
from gps.samples import SampleBatch
from gps.task import CONDITION_SETS


def check_seeds(where: str, seeds: tuple[int, ...]) -> None:
    """Every seed a valid seed of the simulator's initialisation (``numpy.random.RandomState``): 0 ≤ seed < 2**32."""
    require(all(0 <= seed < 2**32 for seed in seeds), f"{where} must be ints in [0, 2**32), got {seeds!r}")


@dataclass(frozen=True)
class SeededTaskConfig(Config):
    """What the configs of the seeded tasks share: the agent, the held-out seeds, the samples per
    condition and the terms of the smooth cost (:func:`smooth_cost`); a task's config adds its success test.

    Args:
        agent: the simulator's task or env, its training seeds and the training horizon (each task's own config).
        test_seeds: held-out seeds for ``gps eval --conditions test``.
        samples_per_condition: rollouts per condition per iteration.
        action_weight: w of the action cost 0.5 w Σ_i (u_i / bound_i)² per step.
        state_costs: the state terms of the cost (``gps.costs.StateCost``), summed; at least one.
        bounds_costs: soft bounds on state slices (``gps.costs.StateBoundsCost``).
    """

    agent: Any
    test_seeds: tuple[int, ...] = tuple(range(1000, 1016))
    samples_per_condition: int = 5
    action_weight: float = 1e-3
    state_costs: tuple[StateCostConfig, ...] = ()
    bounds_costs: tuple[StateBoundsCostConfig, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        name = type(self).__name__
        positive(f"{name}.samples_per_condition", self.samples_per_condition)
        non_negative(f"{name}.action_weight", self.action_weight)
        not_empty(f"{name}.state_costs", self.state_costs)
        check_seeds(f"{name}.test_seeds", self.test_seeds)


def chosen_seeds(train: tuple[int, ...], test: tuple[int, ...], conditions: str, episodes: int,
                 initial_joint_noise: float) -> tuple[int, ...]:
    """The seeds of the training (``"train"``), held-out (``"test"``) or ``"all"`` conditions, after
    checking the build's other arguments; ValueError naming a bad one."""
    seeds = {"train": train, "test": test, "all": train + test}.get(conditions)
    if seeds is None:
        raise ValueError(f"conditions must be one of {CONDITION_SETS}, got {conditions!r}")
    if not seeds:
        raise ValueError("the task defines no test seeds")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes!r}")
    if not 0 <= initial_joint_noise < math.inf:
        raise ValueError(f"initial_joint_noise must be finite and non-negative, got {initial_joint_noise}")
    return seeds


def repeated_starts(seeds: tuple[int, ...], episodes: int, seed: int, initial_joint_noise: float, nq: int,
                    perturbed: np.ndarray) -> tuple[tuple[int, ...], tuple[tuple[float, ...], ...]]:
    """Each seed repeated ``episodes`` times, and the qpos offset (nq,) of every repeat: zero for the
    first, N(0, initial_joint_noise²) on the ``perturbed`` qpos indices for the others, drawn from
    ``seed`` in condition order (the same seed gives the same starts). No offsets for one episode."""
    offsets: list[tuple[float, ...]] = []
    if episodes > 1:
        rng = np.random.default_rng(seed)
        for _ in seeds:
            offsets.append((0.0,) * nq)
            for _ in range(episodes - 1):
                offset = np.zeros(nq)
                offset[perturbed] = initial_joint_noise * rng.standard_normal(len(perturbed))
                offsets.append(tuple(offset.tolist()))
    return tuple(s for s in seeds for _ in range(episodes)), tuple(offsets)


def smooth_cost(action_scale: np.ndarray, action_weight: float, state_costs: tuple[StateCostConfig, ...],
                bounds_costs: tuple[StateBoundsCostConfig, ...]) -> WeightedSumCost:
    """0.5 ``action_weight`` Σ_i (u_i / scale_i)² per step, plus the state and bounds terms, summed."""
    weights = tuple(float(w) for w in action_weight / action_scale**2)
    return WeightedSumCost(terms=((ActionCost(ActionCostConfig(weights=weights)), 1.0),)
                           + tuple((StateCost(c), 1.0) for c in state_costs)
                           + tuple((StateBoundsCost(c), 1.0) for c in bounds_costs))


class SeededAgent:
    """The rollout loop of an agent that restores a condition's start (``start_episode(condition) -> env``),
    reads the state (``observe(env, x)``) and steps the simulator's own step with an action
    (``apply_action(env, u, out, condition, n, t)``, writing the clipped action into ``out``); it has
    ``T``, ``dU``, ``dX``, ``layout`` and ``n_conditions``."""

    def initial_state(self, condition: int) -> np.ndarray:
        """The state x_0 of a condition, (dX,)."""
        x = np.empty(self.dX)
        self.observe(self.start_episode(condition), x)
        return x

    def sample(self, policy: Policy, condition: int, noise: np.ndarray) -> SampleBatch:
        """Roll out N episodes of T steps of ``policy`` from ``condition``.

        Args:
            policy: anything with ``act(t, x, noise) -> u`` (u: (dU,)).
            condition: index of the condition.
            noise: standard-normal, time-smoothed noise, (N, T, dU).
        Returns:
            a SampleBatch with X (N, T, dX) (x_t is the state at which u_t is applied), U (N, T, dU)
            clipped actions, and the noise.
        Raises:
            SimulationError: the simulator reports an invalid state, or a non-finite action.
        """
        condition_index(condition, self.n_conditions)
        noise = batch_array("noise", noise, (self.T, self.dU))
        N = noise.shape[0]
        X, U = np.empty((N, self.T, self.dX)), np.empty((N, self.T, self.dU))
        for n in range(N):  # the simulator is stateful: rollouts and steps are sequential
            env = self.start_episode(condition)
            for t in range(self.T):
                self.observe(env, X[n, t])
                self.apply_action(env, policy.act(t, X[n, t], noise[n, t]), U[n, t], condition, n, t)
        return SampleBatch(X=X, U=U, noise=noise, layout=self.layout)


class SeededTask:
    """The protocol fields a seeded task fills from its config (a :class:`SeededTaskConfig`), its smooth
    cost, and the task methods that pass through to an agent with ``initial_state``, ``action_gains``,
    ``layout`` and the action bounds ``action_low``, ``action_high`` (dU,)."""

    image_shape = None  # no camera

    def __init__(self, config: SeededTaskConfig, agent) -> None:
        self.config = config
        self.agent = agent
        self.layout = agent.layout
        self.samples_per_condition = config.samples_per_condition
        self.noise_smoothing = config.agent.noise_smoothing
        self.cost = smooth_cost(self.action_scale(), config.action_weight, config.state_costs, config.bounds_costs)

    def initial_state(self, condition: int) -> np.ndarray:
        """The state x_0 of a condition, (dX,)."""
        return self.agent.initial_state(condition)

    def action_scale(self) -> np.ndarray:
        """The largest |action| the simulator allows per dimension, (dU,)."""
        return np.maximum(np.abs(self.agent.action_low), np.abs(self.agent.action_high))

    def action_gains(self, condition: int) -> np.ndarray:
        """Joint acceleration per unit action at the condition's start, (dU,)."""
        return self.agent.action_gains(condition)
