"""Background sampling (``sampling.overlap``): the worker process's samples, errors and a vision run's
metrics are those of sampling in the driver, and a resumed run matches an uninterrupted one."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import hyperparams.arm_reach_vision as vision  # noqa: E402
from agents.camera import CameraConfig  # noqa: E402
from agents.errors import SimulationError  # noqa: E402
from agents.rendering import RenderingUnavailableError  # noqa: E402
from gps.cli import main  # noqa: E402
from gps.sampling import BackgroundSampler, LocalSampler, SamplingConfig  # noqa: E402
from tests.random_controllers import random_controllers  # noqa: E402

EXPERIMENT = Path(__file__).resolve().parents[1] / "experiments" / "arm_reach_vision"


def _conditions_literal(conditions) -> str:
    return json.dumps([{"initial_qpos": list(c.initial_qpos), "target": list(c.target)} for c in conditions])


def _small_vision_task():
    agent = dataclasses.replace(vision.task.agent, conditions=vision.task.agent.conditions[:3], T=12,
                                camera=CameraConfig(height=24, width=24))
    return dataclasses.replace(vision.task, agent=agent)


def test_background_samples_and_errors_are_the_drivers():
    task_config = _small_vision_task()
    try:
        agent = task_config.build().agent
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    rng = np.random.default_rng(3)
    controllers = random_controllers(agent, rng, count=3, cov_offset=0.0)
    noises = [agent.make_noise(rng, n) for n in (2, 1, 2)]
    here = LocalSampler(agent).sample(controllers, [0, 1, 2], noises)
    background = BackgroundSampler(task_config, SamplingConfig())
    try:
        background.submit(controllers, [0, 1, 2], noises)
        assert background.pending
        there, seconds = background.result()
        for a, b in zip(here, there):
            for name in ("X", "U", "noise", "ee_jacobians", "images"):
                np.testing.assert_array_equal(getattr(b, name), getattr(a, name), strict=True, err_msg=name)
        assert seconds["sampling_background"] >= seconds["rendering"] > 0
        # A blow-up is raised in the driver when it collects the samples, with the driver's message.
        k = controllers[1].k.copy()
        k[4] = np.nan
        controllers[1] = dataclasses.replace(controllers[1], k=k)
        with pytest.raises(SimulationError) as expected:
            LocalSampler(agent).sample(controllers, [0, 1, 2], noises)
        background.submit(controllers, [0, 1, 2], noises)
        with pytest.raises(SimulationError) as got:
            background.result()
        assert str(got.value) == str(expected.value)
        with pytest.raises(RuntimeError, match="no sampling request is pending"):
            background.result()
        # Closing with a request pending discards it and stops the worker at once.
        background.submit(controllers[:1], [0], noises[:1])
        process = background._process
        clock = time.perf_counter()
        background.close()
        assert not process.is_alive() and time.perf_counter() - clock < 5
    finally:
        background.close()


def test_background_sampling_runs_the_local_backend_only():
    with pytest.raises(ValueError, match="local backend only"):
        BackgroundSampler(_small_vision_task(), SamplingConfig(backend="ray"))
    with pytest.raises(ValueError, match="SamplingConfig.overlap: expected true or false"):
        SamplingConfig(overlap=1)


def _records(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_a_vision_run_has_the_same_metrics_with_and_without_overlap_and_resumes(tmp_path):
    """MDGPS on a small arm_reach_vision: the rollouts of iterations 1 and 2 run during the S-steps
    of iterations 0 and 1, and every metric but the seconds is that of the sequential run."""
    overrides = [f"task.agent.conditions={_conditions_literal(vision.task.agent.conditions[:2])}",
                 "task.agent.T=12", "task.agent.camera.height=24", "task.agent.camera.width=24",
                 "task.samples_per_condition=2", "algorithm.policy.sstep.iterations=15",
                 "algorithm.policy.sstep.batch_size=16"]
    sets = [arg for override in overrides for arg in ("--set", override)]
    runs = {name: tmp_path / name for name in ("sequential", "overlap", "resumed")}
    try:
        assert main(["--quiet", "run", str(EXPERIMENT), "--iterations", "3", "--out", str(runs["sequential"]),
                     "--set", "sampling.overlap=false", *sets]) == 0
    except RenderingUnavailableError as error:
        pytest.skip(f"no OpenGL backend: {error}")
    assert main(["--quiet", "run", str(EXPERIMENT), "--iterations", "3", "--out", str(runs["overlap"]), *sets]) == 0
    assert main(["--quiet", "run", str(EXPERIMENT), "--iterations", "1", "--out", str(runs["resumed"]), *sets]) == 0
    assert main(["--quiet", "resume", str(runs["resumed"]), "--iterations", "3"]) == 0

    records = {name: _records(run_dir) for name, run_dir in runs.items()}
    metrics = {name: [{k: v for k, v in r.items() if k != "seconds"} for r in rs] for name, rs in records.items()}
    assert [r["iteration"] for r in metrics["overlap"]] == [0, 1, 2]
    assert metrics["overlap"] == metrics["sequential"]
    assert metrics["resumed"] == metrics["sequential"]
    policy = "checkpoints/iteration_0002/policy.safetensors"
    assert (runs["overlap"] / policy).read_bytes() == (runs["sequential"] / policy).read_bytes()
    assert (runs["resumed"] / policy).read_bytes() == (runs["sequential"] / policy).read_bytes()
    # Which rollouts ran in the background: after the first iteration of each invocation.
    background = {name: ["sampling_background" in r["seconds"] for r in rs] for name, rs in records.items()}
    assert background == {"sequential": [False, False, False], "overlap": [False, True, True],
                          "resumed": [False, False, True]}
    for record in records["overlap"][1:]:
        assert record["seconds"]["sampling_background"] >= record["seconds"]["rendering"] > 0
    assert json.loads((runs["sequential"] / "config.json").read_text())["sampling"]["overlap"] is False
