"""The S-step's convergence test: a held-out split of the rows and a stop once their loss stops falling."""

from __future__ import annotations

import numpy as np
import pytest

from gps.errors import ConfigError
from gps.policy_opt import GlobalPolicy, NetworkConfig, PolicyInputs, PolicyTrainer, SStepConfig, SStepConvergence
from gps.policy_opt.trainer import _ConvergenceTest

OBS_DIM, ACTION_DIM, HORIZON = 3, 2, 4


def _problem(num: int, noise: float, seed: int = 0):
    """obs (num, 3), targets A o + b + noise, identity precisions, time steps cycling 0..3."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(num, OBS_DIM))
    A, b = rng.normal(size=(ACTION_DIM, OBS_DIM)), rng.normal(size=ACTION_DIM)
    targets = obs @ A.T + b + noise * rng.normal(size=(num, ACTION_DIM))
    precisions = np.broadcast_to(np.eye(ACTION_DIM), (num, ACTION_DIM, ACTION_DIM)).copy()
    return PolicyInputs(obs), targets, precisions, np.arange(num) % HORIZON


def _policy() -> GlobalPolicy:
    return GlobalPolicy(NetworkConfig(kind="mlp", hidden=(32, 32)), OBS_DIM, ACTION_DIM, HORIZON, seed=0)


def test_the_split_holds_out_the_fraction_and_keeps_the_rest_for_training():
    test = _ConvergenceTest.split(200, SStepConvergence(holdout_fraction=0.1), stream_seed=[0, 3, 2])
    train, check = test.training_rows.numpy(), test.check_rows.numpy()
    assert len(check) == 20 and len(train) == 180
    assert sorted(np.concatenate((train, check)).tolist()) == list(range(200))
    again = _ConvergenceTest.split(200, SStepConvergence(holdout_fraction=0.1), stream_seed=[0, 3, 2])
    assert np.array_equal(again.check_rows.numpy(), check)  # seeded
    other = _ConvergenceTest.split(200, SStepConvergence(holdout_fraction=0.1), stream_seed=[0, 4, 2])
    assert not np.array_equal(other.check_rows.numpy(), check)
    assert len(_ConvergenceTest.split(2, SStepConvergence(holdout_fraction=0.9), [0, 0, 2]).training_rows) == 1


def test_the_rule_stops_after_patience_checks_without_a_relative_improvement():
    rule = _ConvergenceTest(None, None, SStepConvergence(check_every=10, patience=2, min_improvement=0.1,
                                                        min_iterations=0))
    losses = iter([1.0, 0.5, 0.46, 0.47, 0.3, 0.29, 0.28])
    stops = [step for step in range(1, 71) if rule.converged(step, lambda: next(losses))]
    # 0.46 and 0.47 are not 10 % below 0.5: the second of them stops it.
    assert stops[0] == 40
    assert rule.history[:4] == [(10, 1.0), (20, 0.5), (30, 0.46), (40, 0.47)]


def test_the_rule_never_stops_before_min_iterations():
    rule = _ConvergenceTest(None, None, SStepConvergence(check_every=10, patience=1, min_iterations=50))
    assert [step for step in range(1, 61) if rule.converged(step, lambda: 1.0)] == [50, 60]


def test_an_easy_fit_stops_early_and_a_noisy_split_still_fits():
    inputs, targets, precisions, steps = _problem(512, noise=0.05)
    config = SStepConfig(learning_rate=3e-3, iterations=3000, convergence=SStepConvergence())
    result = PolicyTrainer(config).train(_policy(), inputs, targets, precisions, steps)
    assert 100 <= result.loss_history.shape[0] < 3000  # it stopped, after min_iterations
    assert result.loss_history.shape[0] % 50 == 0
    full = PolicyTrainer(SStepConfig(learning_rate=3e-3, iterations=3000)).train(_policy(), inputs, targets,
                                                                                 precisions, steps)
    assert full.loss_history.shape == (3000,)
    # Stopped where the held-out loss stopped falling: within a small factor of the full run's fit,
    # which the label noise floors (2 dims × 0.05²).
    assert result.final_loss < 3 * max(full.final_loss, 2 * 0.05**2)


@pytest.mark.parametrize("bad", [dict(holdout_fraction=0.0), dict(holdout_fraction=1.0), dict(check_every=0),
                                 dict(patience=0), dict(min_improvement=-0.1)])
def test_bad_convergence_settings_are_refused(bad):
    with pytest.raises((ConfigError, ValueError), match="SStepConvergence"):
        SStepConvergence(**bad)
