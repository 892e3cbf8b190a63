"""dm_control suite tasks as GPS agents: the rollout is the suite's own, the cost's expansion is exact,
and an experiment runs and is evaluated (with the suite's return) through the command line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agents.dmc import SuiteAgentConfig, SuiteTaskConfig, _load_suite
from gps.cli import main
from gps.task import ScoresEpisodes
from hyperparams import dmc_finger_turn_hard, dmc_reacher_hard
from tests.run_records import short_seeded_run_evaluated

ROOT = Path(__file__).resolve().parents[1]
LINKS = 0.12  # reacher's arm and hand: shoulder to wrist and wrist to finger, metres


class FixedActions:
    """Plays a fixed action sequence U (T, dU), whatever the state."""

    def __init__(self, U: np.ndarray) -> None:
        self.U = U

    def act(self, t, x, noise, observation=None):
        return self.U[t]


class JacobianTranspose:
    """Drives reacher's finger to the target from the GPS state: u = gain Jᵀ to_target − damping q̇."""

    def act(self, t, x, noise, observation=None):
        q, qd, to_target = x[0:2], x[2:4], x[4:6]
        s0, c0, s01, c01 = np.sin(q[0]), np.cos(q[0]), np.sin(q.sum()), np.cos(q.sum())
        J = LINKS * np.array([[-s0 - s01, -s01], [c0 + c01, c01]])  # ∂finger/∂q
        return 40.0 * J.T @ to_target - 0.1 * qd


@pytest.fixture(scope="module")
def task():
    config = dataclasses.replace(dmc_reacher_hard.task,
                                 agent=dataclasses.replace(dmc_reacher_hard.task.agent, seeds=(3, 11), T=150))
    return config.build()


def suite_steps(seed: int, policy, steps: int):
    """Step a fresh suite environment of ``seed``: its observations after reset and after each step,
    flattened as GPS's state (qpos, qvel, to_target), its rewards and the actions the policy chose."""
    env = _load_suite().load("reacher", "hard", task_kwargs={"random": seed})
    step = env.reset()
    states, rewards, actions = [], [], []
    for t in range(steps):
        x = np.concatenate([step.observation["position"], step.observation["velocity"], step.observation["to_target"]])
        states.append(x)
        actions.append(np.clip(policy.act(t, x, None), -1.0, 1.0))
        step = env.step(actions[-1])
        rewards.append(step.reward)
    return np.array(states), np.array(rewards), np.array(actions)


def test_layout_and_suite_quantities(task):
    agent = task.agent
    assert agent.layout.fields == (("joint_pos", 2), ("joint_vel", 2), ("to_target", 2))
    assert (agent.dU, agent.T, agent.n_conditions) == (2, 150, 2)
    assert agent.dt == pytest.approx(0.02)
    np.testing.assert_array_equal(agent.action_low, [-1.0, -1.0])
    np.testing.assert_array_equal(agent.action_high, [1.0, 1.0])
    # reacher-hard rewards 1 within target radius (0.015 m) + finger radius (0.01 m)
    assert task.success_radius == pytest.approx(0.025)
    assert isinstance(task, ScoresEpisodes)
    assert (task.action_gains(0) > 0).all()


@pytest.mark.parametrize("condition", [0, 1])
def test_rollout_equals_stepping_the_suite(task, condition):
    """With the same actions, the agent's zero-noise rollout visits exactly the suite's states, and
    the suite rewards exactly the states the task's success test passes."""
    agent = task.agent
    seed = agent.config.seeds[condition]
    states, rewards, actions = suite_steps(seed, JacobianTranspose(), agent.T)
    batch = agent.sample(FixedActions(actions), condition, np.zeros((1, agent.T, agent.dU)))
    np.testing.assert_array_equal(batch.X[0], states)
    np.testing.assert_array_equal(batch.U[0], actions)
    np.testing.assert_array_equal(task.initial_state(condition), states[0])
    # reward r_t is earned by the state after action t: x_{t+1}
    inside = np.linalg.norm(batch.state("to_target")[0, 1:], axis=-1) <= task.success_radius
    np.testing.assert_array_equal(rewards[:-1], inside.astype(float))
    assert rewards.sum() > 10  # the controller does reach: the comparison covers both rewards
    # the agent's own policy loop gives the same rollout as the fixed actions
    again = agent.sample(JacobianTranspose(), condition, np.zeros((1, agent.T, agent.dU)))
    np.testing.assert_array_equal(again.X, batch.X)


def test_suite_episode_return_is_the_suites(task):
    """score_episode runs the suite's whole episode (1000 steps) and sums its own rewards."""
    _, rewards, _ = suite_steps(task.agent.config.seeds[1], JacobianTranspose(), 1000)
    total, last, steps = task.agent.suite_episode(JacobianTranspose(), 1)
    assert steps == 1000
    assert total == pytest.approx(rewards.sum()) and last == rewards[-1]
    assert task.score_episode(JacobianTranspose(), 1) == {"suite_return": total, "suite_final_reward": last}
    assert total > 500


def test_cost_derivatives_match_finite_differences(task):
    agent = task.agent
    rng = np.random.default_rng(0)
    U = rng.uniform(-1.0, 1.0, (agent.T, agent.dU))
    batch = agent.sample(FixedActions(U), 0, np.zeros((1, agent.T, agent.dU)))
    expansion = task.cost.evaluate(batch)
    steps = [0, 40, agent.T - 1]
    h = 1e-6

    def cost_at(X, U):
        return task.cost.evaluate(dataclasses.replace(batch, X=X, U=U))

    for i in range(agent.layout.dim + agent.dU):
        X_plus, X_minus, U_plus, U_minus = batch.X.copy(), batch.X.copy(), batch.U.copy(), batch.U.copy()
        if i < agent.layout.dim:
            X_plus[..., i] += h
            X_minus[..., i] -= h
        else:
            U_plus[..., i - agent.layout.dim] += h
            U_minus[..., i - agent.layout.dim] -= h
        plus, minus = cost_at(X_plus, U_plus), cost_at(X_minus, U_minus)
        gradient = np.concatenate([expansion.lx, expansion.lu], axis=-1)[0, steps, i]
        np.testing.assert_allclose((plus.l - minus.l)[0, steps] / (2 * h), gradient, rtol=1e-5, atol=1e-6)
        # second derivatives: central differences of the gradient (column i of the Hessian)
        hessian = np.block([[expansion.lxx, np.swapaxes(expansion.lux, -1, -2)], [expansion.lux, expansion.luu]])
        numeric = (np.concatenate([plus.lx, plus.lu], -1) - np.concatenate([minus.lx, minus.lu], -1)) / (2 * h)
        np.testing.assert_allclose(numeric[0, steps], hessian[0, steps, :, i], rtol=1e-4, atol=1e-4)


def test_build_repeats_and_held_out_seeds():
    config = dataclasses.replace(dmc_reacher_hard.task, test_seeds=(1000, 1001),
                                 agent=dataclasses.replace(dmc_reacher_hard.task.agent, seeds=(0, 1), T=5))
    test = config.build("test", episodes=2, seed=3, initial_joint_noise=0.05)
    assert test.agent.config.seeds == (1000, 1000, 1001, 1001)
    x0, x1 = test.initial_state(0), test.initial_state(1)
    fresh = config.build("test")
    np.testing.assert_array_equal(x0, fresh.initial_state(0))  # the first repeat is the suite's own start
    assert 0 < np.abs(x1[:2] - x0[:2]).max() < 0.3  # the next one perturbed
    np.testing.assert_array_equal(x1[2:4], 0.0)
    with pytest.raises(ValueError, match="conditions"):
        config.build("validation")
    with pytest.raises(ValueError, match="no task"):
        SuiteTaskConfig(agent=SuiteAgentConfig(task="impossible")).build()
    with pytest.raises(ValueError, match="no observation"):
        SuiteTaskConfig(agent=SuiteAgentConfig(observations=("nowhere",))).build()
    with pytest.raises(ValueError, match="T must"):
        SuiteAgentConfig(T=1)


@pytest.mark.parametrize("experiment, conditions, radius", [("dmc_reacher_hard", "train", 0.025),
                                                            ("dmc_reacher_hard_mdgps", "test", 0.025),
                                                            ("dmc_finger_turn_hard", "train", 0.03)])
def test_experiment_runs_and_eval_reports_the_suite_return(tmp_path, experiment, conditions, radius):
    """One short iteration of each experiment through the CLI; gps eval reports the suite's return."""
    record = short_seeded_run_evaluated(tmp_path, experiment, conditions)
    assert [metric["name"] for metric in record["metrics"]] == ["final_distance", "suite_return", "suite_final_reward"]
    assert record["success_radius"] == pytest.approx(radius)
    assert len(record["per_condition"]) == (2 if conditions == "train" else 1)
    for summary in record["per_condition"] + [record["overall"]]:
        assert 0.0 <= summary["mean_suite_return"] <= 1000.0


def test_a_non_finite_action_is_a_simulation_error(task):
    from agents.errors import SimulationError

    actions = np.zeros((task.agent.T, task.agent.dU))
    actions[3, 1] = np.nan
    with pytest.raises(SimulationError, match="condition 1, sample 0, step 3: the policy returned a non-finite action"):
        task.agent.sample(FixedActions(actions), 1, np.zeros((1, task.agent.T, task.agent.dU)))


def test_eval_video_renders_through_the_suites_physics(tmp_path):
    import imageio.v3 as iio

    from agents.video import poster_paths

    run_dir = tmp_path / "run"
    sets = ["--set", "task.agent.T=10", "--set", "task.agent.seeds=[0,1]", "--set", "task.samples_per_condition=2"]
    assert main(["--quiet", "run", str(ROOT / "experiments" / "dmc_reacher_hard"), "--iterations", "1",
                 "--out", str(run_dir), *sets]) == 0
    video = tmp_path / "clip.gif"
    assert main(["--quiet", "eval", str(run_dir), "--video", str(video), "--video-size", "96x64"]) == 0
    frames = iio.imread(video, index=None)
    assert frames.shape[1:3] == (64, 96) and frames.shape[0] >= 2
    assert all(path.is_file() for path in poster_paths(video, 2))
    assert main(["eval", str(run_dir), "--video", str(tmp_path / "x.gif"), "--camera", "nope"]) == 2


def test_a_contact_task_with_an_unactuated_joint_steps_the_suite_bit_for_bit():
    """finger-turn_hard: the spinner's hinge is in the state as ``other_pos``/``other_vel``; a rollout
    is the suite's own stepping, and the final distance is the tip's distance to the target's centre."""
    config = dataclasses.replace(dmc_finger_turn_hard.task, agent=dataclasses.replace(
        dmc_finger_turn_hard.task.agent, seeds=(4,), T=40))
    task = config.build()
    agent = task.agent
    assert agent.layout.fields == (("joint_pos", 2), ("joint_vel", 2), ("other_pos", 1), ("other_vel", 1),
                                   ("dist_to_target", 1), ("target_position", 2))
    U = np.random.default_rng(2).uniform(-1, 1, (agent.T, agent.dU))
    batch = agent.sample(FixedActions(U), 0, np.zeros((1, agent.T, agent.dU)))
    env = _load_suite().load("finger", "turn_hard", task_kwargs={"random": 4})
    env.reset()
    for t in range(agent.T):
        qpos, qvel = agent.qpos_qvel(batch.X[0, t])
        np.testing.assert_array_equal(qpos, env.physics.data.qpos)
        np.testing.assert_array_equal(qvel, env.physics.data.qvel)
        to_target = np.linalg.norm(env.physics.to_target())  # the tip to the target's centre at x_t
        env.step(U[t])
    assert task.success_radius == pytest.approx(0.03)
    assert task.final_distances(batch)[0] == pytest.approx(to_target, abs=1e-12)
    assert task.initial_state(0).shape == (agent.dX,) and (task.action_gains(0) > 0).all()
