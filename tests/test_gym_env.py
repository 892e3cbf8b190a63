"""The gymnasium environments: gymnasium's own checker, and an episode equal to GPS's rollout."""

from __future__ import annotations

import dataclasses
import importlib
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from agents.gym_env import ENVIRONMENTS, GPSTaskEnv, task_observation
from agents.panda.conditions import ReachCondition
from gps.algorithms.global_policy import observed_indices


@pytest.fixture(scope="module")
def envs() -> dict:
    """One environment per registered id, built once (building the vision tasks takes a while)."""
    return {env_id: gymnasium.make(env_id, render_mode="rgb_array", width=64, height=48) for env_id in ENVIRONMENTS}


@pytest.mark.parametrize("env_id", list(ENVIRONMENTS))
def test_check_env_passes_without_warnings(envs, env_id):
    env = envs[env_id].unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    # The state is unbounded (velocities, and MuJoCo's soft joint limits let angles pass the URDF's),
    # as in gymnasium's own MuJoCo environments, which draw the same two notes; nothing else may warn.
    unbounded = ("minimum value is -infinity", "maximum value is infinity")
    assert [str(w.message) for w in caught if not any(note in str(w.message) for note in unbounded)] == []
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 10


class FixedActions:
    """A policy that plays a fixed torque sequence U (T, dU), whatever the state."""

    def __init__(self, U: np.ndarray) -> None:
        self.U = U

    def act(self, t, x, noise, observation=None):
        return self.U[t]


@pytest.mark.parametrize("env_id", ["gps/PandaReach-v0", "gps/PegInsert-v0", "gps/PandaReachVision-v0"])
def test_episode_equals_the_gps_rollout(envs, env_id):
    """Driven by the same torques, the environment visits GPS's states (and images), observes what the
    global policy would, and earns minus GPS's cost."""
    env = envs[env_id].unwrapped
    module = importlib.import_module(f"hyperparams.{ENVIRONMENTS[env_id]}")
    task = module.task.build()
    agent = task.agent
    condition = agent.n_conditions - 1
    actions = 0.3 * np.random.default_rng(0).uniform(-1.0, 1.0, (agent.T, agent.dU))
    batch = agent.sample(FixedActions(actions * agent.action_limits), condition, np.zeros((1, agent.T, agent.dU)))

    obs, info = env.reset(seed=1, options={"condition": condition})
    assert info == {"condition": condition}
    observations, rewards = [obs], []
    for t in range(agent.T):
        obs, reward, terminated, truncated, info = env.step(actions[t])
        observations.append(obs)
        rewards.append(reward)
        assert not terminated and truncated == (t == agent.T - 1)
    episode = env.episode
    np.testing.assert_allclose(episode.X, batch.X, rtol=0, atol=1e-12)
    np.testing.assert_allclose(episode.U, batch.U, rtol=0, atol=1e-12)
    observed = observed_indices(agent.layout, task_observation(module, None))
    states = [o["state"] if isinstance(o, dict) else o for o in observations]
    np.testing.assert_array_equal(np.array(states[:-1]), batch.X[0][:, observed].astype(np.float32))
    if batch.images is not None:
        np.testing.assert_array_equal(episode.images, batch.images)
        np.testing.assert_array_equal(np.array([o["image"] for o in observations[:-1]]), batch.images[0])
    cost = task.cost.evaluate(batch)
    np.testing.assert_allclose(-np.array(rewards), cost.l[0], rtol=1e-12, atol=1e-12)
    assert abs(-sum(rewards) - cost.l.sum()) <= 1e-12 * abs(cost.l.sum())
    assert info["is_success"] == bool(task.success(batch)[0])
    for name, values in task.metrics(batch).items():
        assert info[name] == pytest.approx(float(values[0]), abs=1e-12)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(actions[0])


def test_is_success_is_the_task_success_test(envs):
    """Holding still (gravity is compensated) fails a target 20+ cm away and succeeds on one placed at
    the tool's start: ``is_success`` and the metrics are the task's, at the last step."""
    env = envs["gps/PandaReach-v0"].unwrapped
    start = env.task.config.agent.conditions[0]
    obs, _ = env.reset(options={"condition": 0})
    tool = np.asarray(start.target) + obs[env.agent.layout["ee_points"]][:3].astype(np.float64)
    at_tool = dataclasses.replace(env.task.config, agent=dataclasses.replace(
        env.task.config.agent, conditions=(start, ReachCondition(start.initial_qpos, tuple(tool.tolist())))))
    held = GPSTaskEnv("arm_reach", task_config=at_tool)
    outcomes = []
    for condition in (0, 1):
        held.reset(options={"condition": condition})
        for _ in range(held.agent.T):
            _, _, _, truncated, info = held.step(np.zeros(held.agent.dU))
        assert truncated and info["is_success"] == bool(held.task.success(held.episode)[0])
        outcomes.append((info["is_success"], info["final_distance"]))
    assert outcomes[0][0] is False and outcomes[0][1] > 0.2
    assert outcomes[1][0] is True and outcomes[1][1] < 0.01


def test_conditions_are_drawn_with_the_seed_and_actions_are_clipped(envs):
    env = envs["gps/PandaReach-v0"].unwrapped
    drawn = [env.reset(seed=seed)[1]["condition"] for seed in range(40)]
    assert drawn == [env.reset(seed=seed)[1]["condition"] for seed in range(40)]
    assert set(drawn) == set(range(env.agent.n_conditions))
    with pytest.raises(ValueError, match="condition"):
        env.reset(options={"condition": env.agent.n_conditions})
    results = []
    for action in (np.full(7, 1.0), np.full(7, 5.0)):
        env.reset(options={"condition": 0})
        results.append(env.step(action)[:2])
    np.testing.assert_array_equal(results[0][0], results[1][0])
    assert env.episode.U[0, 0].tolist() == env.torque_limits.tolist()


def test_observation_is_what_the_global_policy_sees():
    """A task whose policy observes named slices (the vision task: joints and hand besides the image)
    gives those, in the policy's order."""
    import hyperparams.arm_reach_vision as vision

    env = gymnasium.make("gps/PandaReachVision-v0").unwrapped
    obs, _ = env.reset(seed=0)
    layout = env.agent.layout
    assert set(obs) == {"image", "state"}
    assert obs["image"].shape == env.task.image_shape and obs["image"].dtype == np.uint8
    env.step(np.zeros(env.agent.dU))
    x0 = env.episode.X[0, 0]
    observed = vision.algorithms["mdgps"].policy.observed_state
    assert observed == ("joint_pos", "joint_vel", "ee_point_vel", "ee_world_points")
    np.testing.assert_array_equal(obs["state"], np.concatenate([x0[layout[name]] for name in observed]).astype(np.float32))
    np.testing.assert_array_equal(obs["image"], env.episode.images[0, 0])
    with pytest.raises(ValueError, match="render_mode"):
        GPSTaskEnv(render_mode="human")


def test_held_out_conditions_and_the_registered_episode_length(envs):
    import hyperparams.arm_reach as reach

    for env_id, env in envs.items():
        assert env.spec.max_episode_steps == env.unwrapped.agent.T  # EPISODE_STEPS stays true to the files
    held_out = gymnasium.make("gps/PandaReach-v0", conditions="test").unwrapped
    assert held_out.agent.n_conditions == len(reach.task.test_conditions)
    assert held_out.agent.config.conditions == tuple(reach.task.test_conditions)
    everything = gymnasium.make("gps/PandaReach-v0", conditions="all").unwrapped
    assert everything.agent.n_conditions == len(reach.task.agent.conditions) + len(reach.task.test_conditions)
    with pytest.raises(ValueError, match="conditions must be"):
        gymnasium.make("gps/PandaReach-v0", conditions="held-out")
