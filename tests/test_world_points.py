"""The peg task's world-frame peg points (``PandaPegConfig.world_points``): where the arm's own
kinematics puts the peg, identical in the per-rollout and batched loops, and the hole-relative
points plus the hole's bottom and the inserted offsets; off, the state is unchanged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import hyperparams.peg_insert
from agents.panda.kinematics import PandaKinematics
from agents.panda.peg import INSERTED, PEG_POINTS, PandaPegAgent, PandaPegConfig
from tests.random_controllers import random_controllers
from tests.test_batch_sampling import assert_identical


@pytest.fixture(scope="module")
def agent():
    config = dataclasses.replace(hyperparams.peg_insert.task.agent, T=15, world_points=True)
    return PandaPegAgent(config)


def test_world_points_follow_the_slices_of_the_default_state(agent):
    plain = PandaPegAgent(dataclasses.replace(agent.config, world_points=False))
    assert agent.layout.fields == plain.layout.fields + (("peg_points", 6),)
    np.testing.assert_array_equal(agent.initial_state(1)[:plain.dX], plain.initial_state(1))


def test_world_points_are_the_kinematics_of_the_joints_and_the_hole_relative_points_shifted(agent):
    rng = np.random.default_rng(0)
    controllers = random_controllers(agent, rng, gain=0.02, sigma=2.0, count=2)
    batches = [agent.sample(c, m, agent.make_noise(rng, 2)) for m, c in enumerate(controllers)]
    kinematics = PandaKinematics(PEG_POINTS)
    for condition, batch in enumerate(batches):
        world = batch.state("peg_points")  # (N, T, 6)
        q = batch.state("joint_pos")
        assert np.ptp(world, axis=1).max() > 0.05  # the arm moved
        expected = np.array([[kinematics.ee_points(q[n, t]).ravel() for t in range(agent.T)] for n in range(2)])
        np.testing.assert_allclose(world, expected, atol=1e-9)
        hole = agent.config.conditions[condition].hole_bottom
        shifted = batch.state("ee_points").reshape(2, agent.T, 2, 3) + hole + np.asarray(INSERTED)
        np.testing.assert_allclose(world, shifted.reshape(2, agent.T, 6), atol=1e-12)


@pytest.mark.parametrize("threads", [1, 2])
def test_the_batched_loop_reads_the_same_world_points(agent, threads):
    rng = np.random.default_rng(1)
    controllers = random_controllers(agent, rng, gain=0.02, sigma=2.0)
    conditions = list(range(agent.n_conditions))
    noises = [agent.make_noise(rng, 2) for _ in controllers]
    reference = [agent.sample(c, m, e) for c, m, e in zip(controllers, conditions, noises)]
    assert_identical(reference, agent.sample_many(controllers, conditions, noises, threads=threads))


def test_world_points_must_be_a_bool():
    with pytest.raises(ValueError, match="world_points: expected true or false"):
        PandaPegConfig(world_points=1)
