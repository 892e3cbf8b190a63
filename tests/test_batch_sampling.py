"""Batched sampling on MuJoCo's batch stepping against the per-rollout loop, the reference.

For the same controllers and noise, ``MujocoAgent.sample_many`` must give exactly the samples of
``MujocoAgent.sample`` called once per condition (states, actions, Jacobians, costs: bit for bit),
on any number of threads, and raise the loop's error when a rollout fails; a run must give the same
metrics with batching on and off.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import hyperparams.arm_reach
import hyperparams.peg_insert
from agents.errors import SimulationError
from agents.panda import PandaReachAgent, PandaReachConfig
from gps.cli import main
from gps.controllers import LinearGaussianController
from gps.controllers.stacked import StackedControllers
from gps.errors import UserError
from gps.experiment import config_from_json, load_experiment
from gps.sampling import LocalSampler, SamplingConfig
from tests.random_controllers import random_controllers


def loop_and_batch(agent, controllers, conditions, noises, threads):
    reference = [agent.sample(c, m, e) for c, m, e in zip(controllers, conditions, noises)]
    batched = agent.sample_many(controllers, conditions, noises, threads=threads)
    return reference, batched


def assert_identical(reference, batched, cost=None):
    assert len(reference) == len(batched)
    for a, b in zip(reference, batched):
        for name in ("X", "U", "noise", "ee_jacobians"):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name), strict=True, err_msg=name)
        assert b.images is None and a.images is None
        assert b.layout == a.layout
        if cost is not None:
            np.testing.assert_array_equal(cost.evaluate(b).l, cost.evaluate(a).l, strict=True)


@pytest.mark.parametrize("hyperparameters", [hyperparams.arm_reach, hyperparams.peg_insert], ids=["arm_reach", "peg_insert"])
@pytest.mark.parametrize("threads", [1, 2])
def test_batched_samples_are_the_loops_bit_for_bit(hyperparameters, threads):
    task = hyperparameters.task.build()
    agent = task.agent
    rng = np.random.default_rng(7)
    controllers = random_controllers(agent, rng)
    noises = [agent.make_noise(rng, 3) for _ in controllers]
    conditions = list(range(agent.n_conditions))
    assert len(conditions) >= 4  # several conditions stepped together
    reference, batched = loop_and_batch(agent, controllers, conditions, noises, threads)
    assert_identical(reference, batched, task.cost)
    # The rollouts went somewhere: the test is not comparing arrays of a resting arm.
    assert all(np.ptp(b.X[:, :, :7], axis=1).max() > 0.3 for b in batched)


def test_any_order_repeats_and_sample_counts():
    """Conditions in any order, one twice, different sample counts (one entry with none)."""
    task = hyperparams.arm_reach.task.build()
    agent = task.agent
    rng = np.random.default_rng(3)
    controllers = random_controllers(agent, rng, count=4)
    conditions = [2, 0, 2, 3]
    noises = [agent.make_noise(rng, n) if n else np.zeros((0, agent.T, agent.dU)) for n in (2, 1, 0, 4)]
    reference, batched = loop_and_batch(agent, controllers, conditions, noises, 2)
    assert [b.N for b in batched] == [2, 1, 0, 4]
    assert_identical(reference, batched, task.cost)


def test_stacked_controllers_act_row_for_row_as_each_controller():
    rng = np.random.default_rng(0)
    T, dU, dX = 6, 7, 33
    controllers = [LinearGaussianController.from_covariance(rng.normal(size=(T, dU, dX)), rng.normal(size=(T, dU)),
                                                            np.tile(np.eye(dU), (T, 1, 1)) * (i + 1))
                   for i in range(3)]
    stacked = StackedControllers.from_controllers(controllers)
    which = np.array([0, 0, 2, 1, 2, 2, 0])
    x, noise = rng.normal(size=(7, dX)), rng.normal(size=(7, dU))
    for t in range(T):
        expected = np.stack([controllers[w].act(t, x[i], noise[i]) for i, w in enumerate(which)])
        np.testing.assert_array_equal(stacked.act(t, which, x, noise), expected, strict=True)
    with pytest.raises(ValueError, match="shape"):
        StackedControllers.from_controllers([controllers[0], LinearGaussianController.from_covariance(
            np.zeros((T, dU, 5)), np.zeros((T, dU)), np.tile(np.eye(dU), (T, 1, 1)))])


def failure_of(call):
    with pytest.raises(SimulationError) as error:
        call()
    return str(error.value)


def test_a_non_finite_action_raises_the_loops_error():
    agent = PandaReachAgent(PandaReachConfig(T=20))
    rng = np.random.default_rng(1)
    controllers = random_controllers(agent, rng)
    for m, step in ((1, 9), (3, 4)):  # the loop meets condition 1's NaN first, though condition 3's comes sooner
        k = controllers[m].k.copy()
        k[step] = np.nan
        controllers[m] = dataclasses.replace(controllers[m], k=k)
    noises = [agent.make_noise(rng, 2) for _ in controllers]
    conditions = list(range(4))
    expected = failure_of(lambda: [agent.sample(c, m, e) for c, m, e in zip(controllers, conditions, noises)])
    assert expected.startswith("condition 1, sample 0, step 9: the policy returned a non-finite action")
    assert failure_of(lambda: agent.sample_many(controllers, conditions, noises, threads=2)) == expected


@pytest.mark.parametrize("damping, max_qacc", [(200.0, 1e300), (2000.0, 1e300), (0.5, 50.0)])
def test_a_blow_up_raises_the_loops_error(damping, max_qacc):
    """Explicit RK4 with strong damping at a 50 ms step diverges: huge states reset by MuJoCo (caught by
    its warnings), or |qacc| over a low limit. With damping 200 the batch sees the bad state one step
    before the loop does, and replays the rollout to raise the loop's error."""
    agent = PandaReachAgent(PandaReachConfig(T=30, physics_timestep=0.05, control_period=0.05, integrator="RK4",
                                             joint_damping=damping, max_qacc=max_qacc))
    rng = np.random.default_rng(2)
    controllers = random_controllers(agent, rng, gain=0.0, sigma=1.0, count=2)
    noises = [agent.make_noise(rng, 2) for _ in controllers]
    expected = failure_of(lambda: [agent.sample(c, m, e) for c, m, e in zip(controllers, [1, 0], noises)])
    assert expected.startswith("condition 1, sample ")
    assert failure_of(lambda: agent.sample_many(controllers, [1, 0], noises, threads=2)) == expected


def test_policies_that_are_not_controllers_roll_out_one_by_one():
    class Hold:  # any Policy: the batched path does not apply, the loop does
        def act(self, t, x, noise, observation=None):
            return np.full(7, 0.5)

    agent = PandaReachAgent(PandaReachConfig(T=10))
    noises = [np.zeros((2, 10, 7))] * 2
    batched = LocalSampler(agent, SamplingConfig(threads=2)).sample([Hold(), Hold()], [0, 1], noises)
    assert_identical([agent.sample(Hold(), m, noises[m]) for m in (0, 1)], batched)


def test_camera_agents_keep_their_rendering_path():
    from agents.camera import CameraConfig
    from agents.rendering import RenderingUnavailableError

    try:
        agent = PandaReachAgent(PandaReachConfig(T=5, camera=CameraConfig()))
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    rng = np.random.default_rng(4)
    controllers = random_controllers(agent, rng, count=2)
    noises = [agent.make_noise(rng, 2) for _ in controllers]
    reference, batched = loop_and_batch(agent, controllers, [0, 1], noises, 2)
    for a, b in zip(reference, batched):
        np.testing.assert_array_equal(b.X, a.X, strict=True)
        np.testing.assert_array_equal(b.images, a.images, strict=True)
        assert b.images.shape == (2, 5, *CameraConfig().image_shape)


def test_sample_many_checks_its_inputs():
    agent = PandaReachAgent(PandaReachConfig(T=10))
    controllers = random_controllers(agent, np.random.default_rng(0), count=1)
    with pytest.raises(ValueError, match="one policy and one noise"):
        agent.sample_many(controllers, [0, 1], [np.zeros((1, 10, 7))])
    with pytest.raises(ValueError, match="noise must be"):
        agent.sample_many(controllers, [0], [np.zeros((1, 11, 7))])
    with pytest.raises(IndexError):
        agent.sample_many(controllers, [9], [np.zeros((1, 10, 7))])
    with pytest.raises(ValueError, match="threads"):
        agent.sample_many(controllers, [0], [np.zeros((1, 10, 7))], threads=0)


# ------------------------------------------------------------------ the experiment's [sampling] section

def write_reach_experiment(folder: Path, body: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "experiment.toml").write_text('task = "arm_reach"\nalgorithm = "traj_opt"\niterations = 2\n'
                                            '[set]\n"task.samples_per_condition" = 3\n' + body)
    return folder


def test_the_sampling_section_is_read_overridden_and_validated(tmp_path):
    exp = write_reach_experiment(tmp_path / "exp", "[sampling]\nthreads = 2\n")
    config, _ = load_experiment(exp)
    assert config.sampling == SamplingConfig(backend="local", batch=True, threads=2)
    config, _ = load_experiment(exp, ["sampling.batch=false"])
    assert config.sampling == SamplingConfig(batch=False, threads=2)
    for bad, message in (("sampling.threads=0", "threads must be > 0"),
                         ("sampling.backend='cluster'", "expected one of"),
                         ("sampling.workers=0", "workers must be > 0"),
                         ("sampling.address=''", "address must be a non-empty string"),
                         ("sampling.overlap=1", "sampling.overlap: expected true or false"),
                         ("sampling.nodes=2", "unknown key 'nodes'")):
        with pytest.raises(UserError, match=message):
            load_experiment(exp, [bad])
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "experiment.toml").write_text('task = "arm_reach"\nalgorithm = "traj_opt"\nsampling = 3\n')
    with pytest.raises(UserError, match=r"\[sampling\] must be a table"):
        load_experiment(bad)
    # config.json round trip; a run recorded before the section existed gets the defaults.
    saved = config.to_json()
    assert saved["sampling"] == {"backend": "local", "batch": False, "threads": 2, "workers": 2, "address": None,
                                 "overlap": True}
    assert config_from_json(saved) == config
    del saved["sampling"]["overlap"]  # recorded before sampling.overlap existed
    assert config_from_json(saved) == config
    del saved["sampling"]
    assert config_from_json(saved).sampling == SamplingConfig()


def test_a_run_has_the_same_metrics_batched_on_two_threads_and_one_by_one(tmp_path):
    exp = write_reach_experiment(tmp_path / "exp")
    records = {}
    for name, sets in (("loop", ["sampling.batch=false"]), ("batch", ["sampling.threads=2"])):
        run_dir = tmp_path / name
        args = ["--quiet", "run", str(exp), "--out", str(run_dir)]
        assert main(args + [item for s in sets for item in ("--set", s)]) == 0
        records[name] = [{k: v for k, v in json.loads(line).items() if k != "seconds"}
                         for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        with np.load(run_dir / "checkpoints" / "iteration_0001" / "state.npz", allow_pickle=False) as arrays:
            records[name + " state"] = {key: arrays[key] for key in arrays.files}
    assert len(records["loop"]) == 2
    assert records["batch"] == records["loop"]
    assert records["batch state"].keys() == records["loop state"].keys()
    for key, value in records["loop state"].items():
        np.testing.assert_array_equal(records["batch state"][key], value, strict=True, err_msg=key)


def test_the_ray_backend_without_ray_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the 'ray' extra were not installed
    exp = write_reach_experiment(tmp_path / "exp")
    assert main(["--quiet", "run", str(exp), "--out", str(tmp_path / "run"), "--set", "sampling.backend=ray"]) == 2
    assert not (tmp_path / "run").exists()
