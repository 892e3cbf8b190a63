"""benchmarks/bench_model_free.py in small: SB3's SAC and PPO train on gps/PandaReach-v0 for a few hundred
steps, the evaluation reports each condition's final distance as GPS's rollout gives it, and the
success rule and GPS's curves read as documented."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import agents.gym_env  # noqa: F401  (registers the environments)

pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (pip install -e '.[baselines]')")

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_model_free.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_model_free", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        del sys.modules[spec.name]


def test_evaluation_gives_each_condition_the_final_distance_of_gps_rollout(bench):
    """A fixed action sequence, played by the evaluation, ends where GPS's agent ends with those torques."""
    env = gymnasium.make(bench.ENV_ID)
    task = env.unwrapped.task
    agent = task.agent
    actions = 0.2 * np.random.default_rng(3).uniform(-1.0, 1.0, (agent.T, agent.dU))
    step = {"t": 0}

    def predict(observation):  # the actions in order, episode after episode
        action = actions[step["t"] % agent.T]
        step["t"] += 1
        return action

    success, distance = bench.evaluate_conditions(env, predict)
    assert success.shape == distance.shape == (agent.n_conditions,) == (4,)

    class Fixed:
        def act(self, t, x, noise, observation=None):
            return actions[t] * agent.action_limits

    for condition in range(agent.n_conditions):
        batch = agent.sample(Fixed(), condition, np.zeros((1, agent.T, agent.dU)))
        assert distance[condition] == pytest.approx(task.metrics(batch)["final_distance"][0], abs=1e-12)
        assert success[condition] == task.success(batch)[0]
    assert np.all(distance > 0.05)  # small random torques leave every target unreached


# Smaller than SB3's defaults, to be quick: SAC's 10⁶-transition buffer, 256-sample batches and 100 random steps, PPO's
# 2048-step rollouts and 10 epochs (the benchmark keeps the defaults).
SMALL = {"sac": {"buffer_size": 1000, "batch_size": 64, "learning_starts": 200}, "ppo": {"n_steps": 150, "batch_size": 50, "n_epochs": 2}}


@pytest.mark.parametrize("algorithm", ["sac", "ppo"])
def test_sb3_trains_and_the_curve_is_written_as_it_goes(bench, algorithm, tmp_path):
    path = tmp_path / f"curve_{algorithm}.jsonl"
    curve = bench.train(algorithm, steps=300, seed=0, eval_every=150, curve_path=path, log=lambda line: None,
                        overrides=SMALL[algorithm])
    assert [e.env_steps for e in curve] == [0, 150, 300]
    for evaluation in curve:
        assert len(evaluation.final_distance) == 4 and all(0.0 < d < 3.0 for d in evaluation.final_distance)
    assert bench.read_curve(path) == curve


def test_steps_to_success_needs_two_evaluations_in_a_row(bench):
    def curve(*rows):
        return [bench.Evaluation(1000 * i, tuple(row), (0.0,) * len(row)) for i, row in enumerate(rows)]

    ok, miss = (True, True), (True, False)
    assert bench.steps_to_success(curve(miss, ok, miss, ok, ok, ok)) == 3000
    assert bench.steps_to_success(curve(ok, miss, ok)) is None
    assert bench.steps_to_success(curve(miss, ok, ok)) == 1000
    assert bench.steps_to_success([]) is None


def test_gps_curve_reads_a_runs_metrics(bench, tmp_path):
    records = [{"iteration": 0, "env_steps_total": 2000, "success_rate": [1.0, 0.8], "final_distance": [0.01, 0.06],
                "policy_success_rate": [0.0, 1.0], "policy_final_distance": [0.2, 0.03]},
               {"iteration": 1, "env_steps_total": 4000, "success_rate": [1.0, 1.0], "final_distance": [0.01, 0.02],
                "policy_success_rate": [1.0, 1.0], "policy_final_distance": [0.02, 0.03]}]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records) + '{"iteration": 2, "env')
    local = bench.gps_curve(tmp_path, "success_rate")
    assert [(e.env_steps, e.success, e.final_distance) for e in local] == [
        (2000, (True, False), (0.01, 0.06)), (4000, (True, True), (0.01, 0.02))]
    policy = bench.gps_curve(tmp_path, "policy_success_rate")
    assert [e.success for e in policy] == [(False, True), (True, True)]
    assert [e.final_distance for e in policy] == [(0.2, 0.03), (0.02, 0.03)]
    summary = bench.summarise({"sac": [bench.Evaluation(0, (False, False), (0.5, 0.5)),
                                       bench.Evaluation(80_000, (True, False), (0.01, 0.5))],
                               "trajopt": local + local[-1:]})
    assert summary["trajopt"]["steps_to_success"] == 4000
    assert summary["sac"]["steps_to_success"] is None and summary["sac"]["best_fraction"] == 0.5
    assert (summary["sac"]["closest_worst_distance"], summary["sac"]["closest_at"]) == (0.5, 0)  # the first of a tie
    assert (summary["trajopt"]["closest_worst_distance"], summary["trajopt"]["closest_at"]) == (0.02, 4000)
    assert summary["ratios"]["sac/trajopt"] == {"ratio": 20.0, "lower_bound": True}
