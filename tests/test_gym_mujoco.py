"""gymnasium MuJoCo envs as GPS agents: a rollout is the env's own reset and step bit for bit, the
state's points are the env's bodies, the env's own return is reported, and the experiments run and
are evaluated through the command line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from agents.errors import SimulationError
from agents.gym_mujoco import GymAgentConfig, GymTaskConfig
from gps.cli import main
from gps.errors import ConfigError
from gps.task import ScoresEpisodes
from hyperparams import gym_pusher, gym_reacher
from tests.run_records import short_seeded_run_evaluated

ROOT = Path(__file__).resolve().parents[1]


class FixedActions:
    """Plays a fixed action sequence U (T, dU), whatever the state."""

    def __init__(self, U: np.ndarray) -> None:
        self.U = U

    def act(self, t, x, noise, observation=None):
        return self.U[min(t, len(self.U) - 1)]


def small(module, T: int, seeds=(3, 11)):
    config = module.task
    return dataclasses.replace(config, agent=dataclasses.replace(config.agent, seeds=seeds, T=T))


@pytest.mark.parametrize("module", [gym_pusher, gym_reacher], ids=["pusher", "reacher"])
def test_a_rollout_is_the_envs_own_reset_and_step_bit_for_bit(module):
    task = small(module, T=25).build()
    agent = task.agent
    U = np.random.default_rng(0).uniform(agent.action_low, agent.action_high, (agent.T, agent.dU))
    batch = agent.sample(FixedActions(U), 1, np.zeros((2, agent.T, agent.dU)))  # twice: the start is restored
    env = gymnasium.make(module.task.agent.env_id)
    env.reset(seed=11)
    data = env.unwrapped.data
    for t in range(agent.T):
        for n in range(2):
            x = batch.X[n, t]
            np.testing.assert_array_equal(x[task.layout["joint_pos"]], data.qpos[:agent.dU])
            np.testing.assert_array_equal(x[task.layout["joint_vel"]], data.qvel[:agent.dU])
            np.testing.assert_array_equal(x[task.layout["other_pos"]], data.qpos[agent.dU:])
            np.testing.assert_array_equal(x[task.layout["other_vel"]], data.qvel[agent.dU:])
        env.step(U[t])
    np.testing.assert_array_equal(batch.U[0], np.clip(U, agent.action_low, agent.action_high))


def test_points_are_the_envs_body_positions():
    task = small(gym_pusher, T=5).build()
    x = task.initial_state(0)
    env = gymnasium.make("Pusher-v5")
    env.reset(seed=3)
    unwrapped = env.unwrapped
    np.testing.assert_array_equal(x[task.layout["tip_to_object"]],
                                  unwrapped.get_body_com("tips_arm") - unwrapped.get_body_com("object"))
    np.testing.assert_array_equal(x[task.layout["object_to_goal"]],
                                  unwrapped.get_body_com("object") - unwrapped.get_body_com("goal"))
    assert task.layout.fields == (("joint_pos", 7), ("joint_vel", 7), ("other_pos", 4), ("other_vel", 4),
                                  ("tip_to_object", 3), ("object_to_goal", 3))


def test_the_env_episode_return_is_the_envs():
    task = small(gym_reacher, T=10).build()
    assert isinstance(task, ScoresEpisodes)
    U = np.random.default_rng(1).uniform(-1, 1, (10, 2))
    env = gymnasium.make("Reacher-v5")
    env.reset(seed=11)
    total, steps, done = 0.0, 0, False
    while not done:  # the policy keeps its last step's action past the training horizon
        _, reward, terminated, truncated, _ = env.step(U[min(steps, 9)])
        total, steps, done = total + reward, steps + 1, terminated or truncated
    assert steps == env.spec.max_episode_steps == 50
    assert task.score_episode(FixedActions(U), 1) == {"env_return": pytest.approx(total, abs=0),
                                                      "env_final_reward": reward}


def test_build_repeats_and_held_out_seeds():
    config = dataclasses.replace(small(gym_reacher, T=5, seeds=(0, 1)), test_seeds=(1000, 1001))
    test = config.build("test", episodes=2, seed=3, initial_joint_noise=0.05)
    assert test.agent.config.seeds == (1000, 1000, 1001, 1001)
    x0, x1 = test.initial_state(0), test.initial_state(1)
    np.testing.assert_array_equal(x0, config.build("test").initial_state(0))  # the first repeat: the env's start
    assert 0 < np.abs(x1[:2] - x0[:2]).max() < 0.3  # the next perturbs the arm's joints
    np.testing.assert_array_equal(x1[test.layout["other_pos"]], x0[test.layout["other_pos"]])  # not the target
    with pytest.raises(ValueError, match="conditions"):
        config.build("validation")


def test_bad_settings_are_one_clear_error():
    with pytest.raises(ValueError, match="gymnasium cannot make 'Nowhere-v0'"):
        GymTaskConfig(agent=GymAgentConfig(env_id="Nowhere-v0", points=(("d", "a", "b"),)),
                      state_costs=gym_reacher.task.state_costs, success_point="d").build()
    with pytest.raises(ValueError, match="has no body 'hand'"):
        dataclasses.replace(gym_reacher.task, agent=dataclasses.replace(
            gym_reacher.task.agent, points=(("fingertip_to_target", "hand", "target"),))).build()
    with pytest.raises(ConfigError, match="success_point 'nowhere'"):
        dataclasses.replace(gym_reacher.task, success_point="nowhere")
    with pytest.raises(ConfigError, match="T must be at least 2"):
        GymAgentConfig(env_id="Reacher-v5", T=1)


def test_a_non_finite_action_is_a_simulation_error():
    task = small(gym_reacher, T=5).build()
    actions = np.zeros((5, 2))
    actions[3, 1] = np.nan
    with pytest.raises(SimulationError, match="condition 1, sample 0, step 3: the policy returned a non-finite action"):
        task.agent.sample(FixedActions(actions), 1, np.zeros((1, 5, 2)))


@pytest.mark.parametrize("experiment, conditions", [("gym_pusher", "train"), ("gym_pusher_mdgps", "test"),
                                                    ("gym_reacher", "train")])
def test_experiment_runs_and_eval_reports_the_envs_return(tmp_path, experiment, conditions):
    """One short iteration of each experiment through the CLI; gps eval reports the env's return."""
    record = short_seeded_run_evaluated(tmp_path, experiment, conditions)
    points = ["final_tip_to_object"] if experiment.startswith("gym_pusher") else []
    assert [metric["name"] for metric in record["metrics"]] == ["final_distance", *points, "env_return",
                                                                "env_final_reward"]
    assert len(record["per_condition"]) == (2 if conditions == "train" else 1)
    for summary in record["per_condition"] + [record["overall"]]:
        assert summary["mean_env_return"] < 0.0  # every step of both envs' rewards is a penalty


def test_eval_video_renders_through_the_envs_own_view(tmp_path):
    run_dir, video = tmp_path / "run", tmp_path / "reacher.gif"
    assert main(["--quiet", "run", str(ROOT / "experiments" / "gym_reacher"), "--iterations", "1", "--out", str(run_dir),
                 "--set", "task.agent.T=6", "--set", "task.agent.seeds=[0,1]", "--set", "task.samples_per_condition=2"]) == 0
    assert main(["--quiet", "eval", str(run_dir), "--conditions", "train", "--video", str(video),
                 "--video-size", "96x64"]) == 0
    from PIL import Image

    with Image.open(video) as clip:
        assert clip.size == (96, 64) and clip.n_frames == 12  # two episodes of 6 steps, one after the other
    assert main(["eval", str(run_dir), "--video", str(tmp_path / "x.gif"), "--camera", "nope"]) == 2


def test_the_state_holds_qpos_and_qvel():
    task = small(gym_pusher, T=5).build()
    x = task.initial_state(1)
    qpos, qvel = task.agent.qpos_qvel(x)
    np.testing.assert_array_equal(qpos, task.agent.env.data.qpos)
    np.testing.assert_array_equal(qvel, task.agent.env.data.qvel)
