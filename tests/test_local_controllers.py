"""The local-controller layer: its config's validation, its one checkpoint scheme, its step adaptation,
and that TrajOpt, MDGPS and BADMM all nest it."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from gps.algorithms import ALGORITHMS, algorithm_classes, build_algorithm
from gps.algorithms.local_controllers import (LARGE_ETA, LastCStep, LocalControllerConfig, LocalControllers,
                                              LocalControllerState, ModelFit, cost_estimates, laplace_costs,
                                              model_and_cstep_metrics)
from gps.cli import main
from gps.config import apply_override, from_mapping, to_mapping
from gps.dynamics.prior import DynamicsPriorConfig
from gps.errors import ConfigError, UserError
from gps.noise import make_noise
from gps.traj_opt.step_size import adapt_step_mult


@pytest.fixture(scope="module")
def point_mass():
    from hyperparams import point_mass

    return point_mass


@pytest.fixture(scope="module")
def task(point_mass):
    return point_mass.task.build()


def sample(task, policies, iteration: int):
    agent = task.agent
    return [agent.sample(policy, m, make_noise(np.random.default_rng([iteration, m]), task.samples_per_condition,
                                               agent.T, agent.dU, 1.0))
            for m, policy in enumerate(policies)]


# -- the config ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [
    {"initial_eta": 0.0}, {"initial_eta": -1.0}, {"initial_step_mult": 0.0}, {"initial_eta": math.nan},
    {"initial_step_mult": math.inf}, {"initial_eta": "1"}, {"initial_eta": True}, {"prior_per_condition": 1},
    {"dynamics": {"max_clusters": 0}}, {"dynamics": {"max_clusterz": 4}}, {"step_size": None},
])
def test_config_rejects_bad_values(bad):
    with pytest.raises(ConfigError, match=next(iter(bad))):
        LocalControllerConfig(**bad)


def test_a_table_given_for_a_nested_config_builds_it():
    config = LocalControllerConfig(dynamics={"max_clusters": 4}, step_size={"base_kl_step": 0.5})
    assert config.dynamics == DynamicsPriorConfig(max_clusters=4)
    assert config.step_size.base_kl_step == 0.5


def test_config_is_frozen_and_round_trips_through_a_mapping():
    config = LocalControllerConfig(dynamics=DynamicsPriorConfig(max_clusters=4), initial_eta=2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.initial_eta = 3.0
    assert from_mapping(LocalControllerConfig, json.loads(json.dumps(to_mapping(config)))) == config


def test_every_algorithm_config_nests_it_under_local(point_mass):
    for name, (config_class, algorithm_class) in algorithm_classes().items():
        assert algorithm_class.name == name
        assert config_class().local == LocalControllerConfig()
        config = point_mass.algorithms[name]
        overridden = apply_override(config, "local.step_size.base_kl_step", 0.5)
        assert overridden.local.step_size.base_kl_step == 0.5 and overridden.local.dynamics == config.local.dynamics
        with pytest.raises(UserError, match="unknown key 'step_size'"):
            apply_override(config, "step_size.base_kl_step", 0.5)
        with pytest.raises(UserError, match="initial_eta must be > 0"):
            apply_override(config, "local.initial_eta", -1.0)


def test_the_registry_builds_each_algorithm_on_the_layer(point_mass, task):
    assert set(ALGORITHMS) == {"traj_opt", "mdgps", "badmm", "pi2", "pilqr", "pilqr_mdgps"}
    for name in ALGORITHMS:
        algorithm = build_algorithm(name, point_mass.algorithms[name], task)
        assert isinstance(algorithm.local, LocalControllers) and algorithm.local.config is algorithm.config.local
        assert isinstance(algorithm.initial_state().local, LocalControllerState)
    with pytest.raises(UserError, match="needs a MDGPSConfig"):
        build_algorithm("mdgps", point_mass.algorithms["traj_opt"], task)
    with pytest.raises(UserError, match="unknown algorithm 'ilqg'"):
        build_algorithm("ilqg", point_mass.algorithms["traj_opt"], task)


# -- the state and its checkpoint scheme ---------------------------------------------------------------------------


def assert_same_local_state(restored: LocalControllerState, state: LocalControllerState) -> None:
    np.testing.assert_array_equal(restored.eta, state.eta)
    np.testing.assert_array_equal(restored.step_mult, state.step_mult)
    for new, old in zip(restored.controllers, state.controllers):
        for name in ("K", "k", "cov"):
            np.testing.assert_array_equal(getattr(new, name), getattr(old, name))
    assert len(restored.priors) == len(state.priors)
    for new, old in zip(restored.priors, state.priors):
        assert new.to_arrays().keys() == old.to_arrays().keys()
        for key, value in old.to_arrays().items():
            np.testing.assert_array_equal(new.to_arrays()[key], value)
    assert (restored.last is None) == (state.last is None)
    if state.last is not None:
        for new, old in zip(restored.last.reference, state.last.reference):
            np.testing.assert_array_equal(new.K, old.K)
            np.testing.assert_array_equal(new.cov, old.cov)
        for new, old in zip(restored.last.dynamics, state.last.dynamics):
            np.testing.assert_array_equal(new.F, old.F)
        for new, old in zip(restored.last.costs, state.last.costs):
            np.testing.assert_array_equal(new.C, old.C)


@pytest.mark.parametrize("per_condition", [True, False])
def test_checkpoint_round_trip(point_mass, task, per_condition):
    local = LocalControllers(dataclasses.replace(point_mass.algorithms["traj_opt"].local,
                                                 prior_per_condition=per_condition), task)
    state = local.initial_state()
    assert len(state.priors) == (task.agent.n_conditions if per_condition else 1)
    restored = local.from_arrays(*local.to_arrays(state))
    assert_same_local_state(restored, state)

    samples = sample(task, state.controllers, 0)
    models = local.fit(state, samples, seed=0, iteration=0, seconds={}, sampled=state.controllers)
    fitted = dataclasses.replace(state, priors=models.fit.priors,
                                 last=LastCStep(reference=state.controllers, dynamics=models.fit.dynamics,
                                                costs=models.costs))
    arrays, meta = local.to_arrays(fitted)
    assert all(key.startswith("local/") for key in arrays) and meta["has_last"]
    assert_same_local_state(local.from_arrays(arrays, json.loads(json.dumps(meta))), fitted)


def test_checkpoint_for_another_task_or_prior_layout_is_refused(point_mass, task):
    local = LocalControllers(point_mass.algorithms["traj_opt"].local, task)
    arrays, meta = local.to_arrays(local.initial_state())
    with pytest.raises(UserError, match="conditions"):
        local.from_arrays(arrays, {**meta, "n_conditions": 3})
    shared = LocalControllers(dataclasses.replace(local.config, prior_per_condition=False), task)
    with pytest.raises(UserError, match="dynamics prior"):
        shared.from_arrays(arrays, meta)
    with pytest.raises(UserError, match="missing array 'local/eta'"):
        local.from_arrays({k: v for k, v in arrays.items() if k != "local/eta"}, meta)
    with pytest.raises(UserError, match="local/step_mult"):
        local.from_arrays({**arrays, "local/step_mult": np.ones(3)}, meta)


def test_every_algorithm_checkpoints_the_local_controllers_alike(point_mass, task, tmp_path):
    """The same local arrays, under the same names, whatever the algorithm; the rest is the algorithm's own."""
    own = {"traj_opt": {"reference_samples"}, "mdgps": {"policy_prior"},
           "badmm": {"policy_prior", "dual", "policy_weight"}, "pi2": set(), "pilqr": {"reference_samples"},
           "pilqr_mdgps": {"policy_prior"}}
    for name in ALGORITHMS:
        algorithm = build_algorithm(name, point_mass.algorithms[name], task)
        state = algorithm.initial_state()
        state, _ = algorithm.iterate(state, sample(task, algorithm.sampling_policies(state), 0), 0, seed=0)
        folder = tmp_path / name
        folder.mkdir()
        algorithm.save_checkpoint(state, folder)
        with np.load(folder / "state.npz", allow_pickle=False) as stored:
            keys = set(stored.files)
        local_keys = {key for key in keys if key.startswith("local/")}
        assert local_keys == set(algorithm.local.to_arrays(state.local)[0])
        assert {key.split("/")[0] for key in keys - local_keys} == own[name]
        meta = json.loads((folder / "state.json").read_text())
        # PI² solves no C-step on a model: it keeps no last models
        assert meta["format"] == 2 and meta["algorithm"] == name and meta["local"]["has_last"] == (name != "pi2")
        assert_same_local_state(algorithm.load_checkpoint(folder).local, state.local)


def test_a_checkpoint_of_the_previous_format_is_one_line_exit_2(tmp_path, capsys):
    exp = tmp_path / "exp"
    exp.mkdir()
    (exp / "experiment.toml").write_text('task = "point_mass"\nalgorithm = "traj_opt"\niterations = 1\n')
    run_dir = tmp_path / "run"
    assert main(["--quiet", "run", str(exp), "--out", str(run_dir)]) == 0
    meta_path = run_dir / "checkpoints" / "iteration_0000" / "state.json"
    meta = json.loads(meta_path.read_text())
    del meta["format"]  # as format-1 checkpoints were written
    meta_path.write_text(json.dumps(meta))
    capsys.readouterr()
    assert main(["resume", str(run_dir), "--iterations", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "has format 1" in err and "start a new run" in err and len(err.splitlines()) == 1


# -- step adaptation ----------------------------------------------------------------------------------------------


def test_step_adaptation_compares_the_right_controllers_under_the_right_models(point_mass, task):
    """previous: the last reference under the last models; predicted: the last C-step's output under the
    same; actual: the achieved controllers (by default that output) under this iteration's models."""
    local = LocalControllers(point_mass.algorithms["traj_opt"].local, task)
    state = local.initial_state()
    first = local.fit(state, sample(task, state.controllers, 0), 0, 0, {}, sampled=state.controllers)
    solved = tuple(type(c).from_covariance(c.K, c.k + 0.5, c.cov) for c in state.controllers)
    achieved = tuple(type(c).from_covariance(c.K, c.k - 0.5, c.cov) for c in state.controllers)
    state = dataclasses.replace(state, controllers=solved, priors=first.fit.priors,
                                last=LastCStep(reference=state.controllers,
                                               dynamics=first.fit.dynamics, costs=first.costs))
    second = local.fit(state, sample(task, solved, 1), 0, 1, {}, sampled=solved)
    dynamics, costs = second.fit.dynamics, second.costs
    estimates = cost_estimates(state.last, solved, dynamics, costs)
    np.testing.assert_array_equal(estimates.previous, laplace_costs(first.fit.dynamics, state.last.reference,
                                                                    first.costs))
    np.testing.assert_array_equal(estimates.predicted, laplace_costs(first.fit.dynamics, solved, first.costs))
    np.testing.assert_array_equal(estimates.actual, laplace_costs(dynamics, solved, costs))
    measured = cost_estimates(state.last, solved, dynamics, costs, achieved=achieved)
    np.testing.assert_array_equal(measured.predicted, estimates.predicted)
    np.testing.assert_array_equal(measured.actual, laplace_costs(dynamics, achieved, costs))
    assert not np.array_equal(measured.actual, estimates.actual)
    step = local.config.step_size
    np.testing.assert_array_equal(local.adapted_step_mult(state, dynamics, costs, achieved=achieved),
                                  adapt_step_mult(state.step_mult, measured.previous, measured.predicted,
                                                  measured.actual, step))


def test_a_large_eta_is_a_warning_that_names_the_condition_and_its_bound():
    fit = ModelFit(priors=(), dynamics=(), regularization=np.zeros(3), spread_ratio=np.full(3, np.nan))
    quiet = model_and_cstep_metrics(fit, {}, np.array([0.5, LARGE_ETA / 10, 3.0]), np.full(3, 100.0))
    assert "warnings" not in quiet
    metrics = model_and_cstep_metrics(fit, {2: "no positive-definite Q_uu"}, np.array([0.5, 1e6, 1e16]),
                                      np.array([100.0, 1.0, 1.0]))
    assert metrics["warnings"] == [
        "condition 2: kept its reference controller: no positive-definite Q_uu",
        "condition 1: η 1e+06 >= 10000: its KL bound of 1 nats, not its cost, sets its controller, "
        "which stays at its reference",
    ]
