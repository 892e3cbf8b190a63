"""The Python API (``gps.load_run``): a trained run's policy drives the gymnasium environment of its
task, and what it does there is what ``gps eval`` measured."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import gps
from gps.cli import main
from gps.errors import UserError

pytest.importorskip("mujoco")

REPO = Path(__file__).resolve().parents[1]


def _conditions_literal(conditions) -> str:
    return json.dumps([{"initial_qpos": list(c.initial_qpos), "target": list(c.target)} for c in conditions])


def short_run(root: Path, experiment: str, *extra: str) -> Path:
    import hyperparams.arm_reach_mdgps as reach

    run_dir = root / experiment
    overrides = [f"task.agent.conditions={_conditions_literal(reach.task.agent.conditions[:2])}",
                 f"task.test_conditions={_conditions_literal(reach.task.test_conditions[:2])}",
                 "task.agent.T=30", "task.samples_per_condition=2", *extra]
    argv = ["--quiet", "run", str(REPO / "experiments" / experiment), "--out", str(run_dir), "--iterations", "2"]
    assert main(argv + [item for o in overrides for item in ("--set", o)]) == 0
    return run_dir


@pytest.fixture(scope="module")
def mdgps_run(tmp_path_factory) -> Path:
    return short_run(tmp_path_factory.mktemp("api"), "arm_reach_mdgps", "algorithm.policy.sstep.iterations=50")


def drive(env, act, condition: int) -> dict:
    """One episode of ``env`` from ``condition`` with actions ``act(obs, t)``; the last step's info."""
    obs, _ = env.reset(options={"condition": condition})
    for t in range(env.agent.T):
        obs, _, terminated, truncated, info = env.step(act(obs, t))
    assert truncated and not terminated
    return info


def test_the_readme_snippet_drives_the_gym_env_as_gps_eval_measured(mdgps_run, tmp_path):
    run = gps.load_run(mdgps_run)
    assert run.iteration == 1 and [r["iteration"] for r in run.metrics] == [0, 1]
    assert run.config.algorithm_name == "mdgps"
    policy = run.policy()
    record = run.evaluate(conditions="train", out=tmp_path / "eval.json")
    assert json.loads((tmp_path / "eval.json").read_text()) == record
    env = run.env()
    for condition, evaluated in enumerate(record["per_condition"]):
        info = drive(env, lambda obs, t: policy.predict(obs), condition)
        assert info["final_distance"] == pytest.approx(evaluated["mean_final_distance"], rel=1e-5, abs=1e-6)
    obs, _ = env.reset(options={"condition": 0})
    action = policy.predict(obs)
    assert action.dtype == np.float32 and action.shape == env.action_space.shape and env.action_space.contains(action)
    np.testing.assert_allclose(action, np.clip(policy.torques(obs) / env.torque_limits, -1, 1), rtol=1e-6)
    batch = np.stack([obs, obs])  # a batch gives each row's action (to float32 rounding)
    np.testing.assert_allclose(policy.torques(batch), np.stack([policy.torques(obs)] * 2), rtol=1e-5, atol=1e-6)


def test_an_earlier_iteration_and_bad_requests(mdgps_run):
    run = gps.load_run(mdgps_run, iteration=0)
    assert run.iteration == 0
    assert not np.array_equal(run.policy().torques(np.zeros(run.policy().global_policy.obs_dim)),
                              gps.load_run(mdgps_run).policy().torques(np.zeros(run.policy().global_policy.obs_dim)))
    with pytest.raises(UserError, match="no checkpoint of iteration 7"):
        gps.load_run(mdgps_run, iteration=7)
    with pytest.raises(UserError, match="does not exist"):
        gps.load_run(mdgps_run / "missing")
    with pytest.raises(UserError, match="state policy takes the observed state"):
        gps.load_run(mdgps_run).policy().predict({"obs": np.zeros(3)})


def test_a_traj_opt_runs_local_controllers_drive_the_env_as_gps_eval_measured(tmp_path):
    run = gps.load_run(short_run(tmp_path, "arm_reach"))
    controllers = run.policy()
    record = run.evaluate(out=tmp_path / "eval.json")  # traj_opt: its training conditions
    assert record["evaluated"] == "local_controllers" and record["conditions"] == "train"
    env = run.env()
    for condition, evaluated in enumerate(record["per_condition"]):
        info = drive(env, lambda obs, t: controllers.predict(obs, t, condition), condition)
        assert info["final_distance"] == pytest.approx(evaluated["mean_final_distance"], rel=1e-5, abs=1e-6)


def test_gps_eval_and_export_go_through_the_trained_run(mdgps_run, tmp_path, monkeypatch):
    """One door: the commands call ``gps.load_run(RUN).evaluate`` / ``.export``, and a user calling them
    gets what the commands wrote."""
    import warnings

    import torch

    from gps.api import TrainedRun

    calls = []
    for name in ("evaluate", "export"):
        def spy(self, *args, _method=getattr(TrainedRun, name), _name=name, **kwargs):
            calls.append((_name, self.iteration, args, kwargs))
            return _method(self, *args, **kwargs)

        monkeypatch.setattr(TrainedRun, name, spy)
    cli_eval, clip = tmp_path / "cli.json", tmp_path / "clip.gif"
    assert main(["--quiet", "eval", str(mdgps_run), "--conditions", "train", "--out", str(cli_eval),
                 "--video", str(clip), "--video-size", "64x48"]) == 0
    assert main(["--quiet", "export", str(mdgps_run), "--out", str(tmp_path / "cli.pt")]) == 0
    assert [(name, iteration) for name, iteration, _, _ in calls] == [("evaluate", 1), ("export", 1)]
    assert calls[0][3]["video"] == clip and calls[0][3]["video_size"] == (64, 48)
    run = gps.load_run(mdgps_run)
    record = run.evaluate(conditions="train", out=tmp_path / "api.json", video=tmp_path / "api.gif",
                          video_size=(64, 48))
    assert {**record, "video": None} == {**json.loads(cli_eval.read_text()), "video": None}
    assert (tmp_path / "api.gif").stat().st_size > 1000
    path = run.export(tmp_path / "api.pt")
    assert path == tmp_path / "api.pt"
    obs = torch.zeros((1, run.policy().global_policy.obs_dim))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit is deprecated in favour of torch.export
        exported = [torch.jit.load(str(p))(obs) for p in (tmp_path / "cli.pt", path)]
    torch.testing.assert_close(exported[0], exported[1])
    np.testing.assert_allclose(exported[1].detach().numpy()[0], run.policy().torques(obs.numpy()[0]), rtol=1e-5, atol=1e-6)
