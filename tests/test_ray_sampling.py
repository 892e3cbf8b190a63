"""The Ray backend against the local one: the same samples, metrics and errors on 2 loopback workers.

The cluster is a local one on 127.0.0.1 with usage statistics off (``gps.sampling.RaySampler``): nothing
reaches the network. Skipped where the ``ray`` extra is not installed.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # before Ray's import: its node address is 127.0.0.1
ray = pytest.importorskip("ray", reason="the Ray backend needs the 'ray' extra: pip install -e '.[ray]'")

import hyperparams.arm_reach  # noqa: E402
from agents.errors import SimulationError  # noqa: E402
from gps.cli import main  # noqa: E402
from gps.sampling import LocalSampler, RaySampler, SamplingConfig  # noqa: E402
from gps.sampling.ray_backend import chunks  # noqa: E402
from tests.random_controllers import random_controllers  # noqa: E402

RAY = SamplingConfig(backend="ray", workers=2)


@pytest.fixture(scope="module", autouse=True)
def loopback_cluster():
    mp = pytest.MonkeyPatch()
    mp.delenv("RAY_ADDRESS", raising=False)  # never an outside cluster
    mp.setenv("RAY_USAGE_STATS_ENABLED", "0")
    yield
    mp.undo()


def test_the_cluster_is_on_the_loopback_interface():
    task_config = dataclasses.replace(hyperparams.arm_reach.task,
                                      agent=dataclasses.replace(hyperparams.arm_reach.task.agent, T=30))
    agent = task_config.build().agent
    controllers = random_controllers(agent, np.random.default_rng(0), count=1, cov_offset=0.0)
    with RaySampler(task_config, RAY) as sampler:
        sampler.sample(controllers, [0], [np.zeros((2, 30, 7))])
        assert ray.util.get_node_ip_address() == "127.0.0.1"
        assert all(node["NodeManagerAddress"] == "127.0.0.1" for node in ray.nodes())
    assert not ray.is_initialized()  # the sampler stopped the local cluster it started


def test_chunks_split_rollouts_in_order_and_evenly():
    assert chunks([5, 5, 5, 5], 2) == [[(0, 0, 5), (1, 0, 5)], [(2, 0, 5), (3, 0, 5)]]
    assert chunks([3, 4], 3) == [[(0, 0, 2)], [(0, 2, 3), (1, 0, 1)], [(1, 1, 4)]]
    assert chunks([1], 2) == [[], [(0, 0, 1)]]


def test_ray_samples_are_the_local_ones():
    task_config = dataclasses.replace(hyperparams.arm_reach.task,
                                      agent=dataclasses.replace(hyperparams.arm_reach.task.agent, T=30))
    agent = task_config.build().agent
    rng = np.random.default_rng(5)
    controllers = random_controllers(agent, rng, count=4, cov_offset=0.0)
    noises = [agent.make_noise(rng, n) for n in (3, 2, 3, 1)]  # 9 rollouts: a condition split between workers
    local = LocalSampler(agent, SamplingConfig(batch=False)).sample(controllers, [0, 1, 2, 3], noises)
    sampler = RaySampler(task_config, RAY)
    remote = sampler.sample(controllers, [0, 1, 2, 3], noises)
    for a, b in zip(local, remote):
        for name in ("X", "U", "noise", "ee_jacobians"):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name), strict=True, err_msg=name)
    # A failure is the one the local backend raises first, though another worker failed too.
    for m, step in ((1, 20), (3, 2)):
        k = controllers[m].k.copy()
        k[step] = np.nan
        controllers[m] = dataclasses.replace(controllers[m], k=k)
    with pytest.raises(SimulationError) as expected:
        LocalSampler(agent).sample(controllers, [0, 1, 2, 3], noises)
    with sampler, pytest.raises(SimulationError) as got:
        sampler.sample(controllers, [0, 1, 2, 3], noises)
    assert str(got.value) == str(expected.value)
    assert str(expected.value).startswith("condition 1, sample 0, step 20")


def test_arm_reach_has_the_same_metrics_locally_and_on_two_ray_workers(tmp_path):
    exp = tmp_path / "exp"
    exp.mkdir()
    (exp / "experiment.toml").write_text('task = "arm_reach"\nalgorithm = "traj_opt"\niterations = 3\n'
                                         '[set]\n"task.samples_per_condition" = 5\n')
    records = {}
    for name, sets in (("local", []), ("ray", ["--set", "sampling.backend=ray", "--set", "sampling.workers=2"])):
        run_dir = tmp_path / name
        assert main(["--quiet", "run", str(exp), "--out", str(run_dir)] + sets) == 0
        records[name] = [{k: v for k, v in json.loads(line).items() if k != "seconds"}
                         for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in records["ray"]] == [0, 1, 2]
    assert records["ray"] == records["local"]
    assert json.loads((tmp_path / "ray" / "config.json").read_text())["sampling"]["backend"] == "ray"
