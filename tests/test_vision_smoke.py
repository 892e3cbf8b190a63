"""A short end-to-end run of the visuomotor experiment (experiments/arm_reach_vision), then ``gps eval``.

Two training and two test conditions, 20 steps, 32×32 images, 16 random scenes and 20 S-step gradient
steps: it checks
that the image policy trains, is evaluated and writes its metrics and videos, not that it succeeds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gps.cli import main

pytest.importorskip("mujoco")

EXPERIMENT = Path(__file__).resolve().parents[1] / "experiments" / "arm_reach_vision"


def _conditions_literal(conditions) -> str:
    return json.dumps([{"initial_qpos": list(c.initial_qpos), "target": list(c.target)} for c in conditions])


def test_planar_conditions_lie_on_the_plane_and_are_reachable():
    from agents.panda.conditions import planar_reach_conditions, solve_tcp_ik
    from agents.panda.kinematics import PandaKinematics

    train = planar_reach_conditions(4, seed=7, height=0.3, x_range=(0.35, 0.55), y_range=(-0.25, 0.25))
    test = planar_reach_conditions(4, seed=1234, height=0.3, x_range=(0.35, 0.55), y_range=(-0.25, 0.25),
                                   min_separation=0.03, exclude=train)
    assert train == planar_reach_conditions(4, seed=7, height=0.3, x_range=(0.35, 0.55), y_range=(-0.25, 0.25))
    kinematics = PandaKinematics()
    for condition in train + test:
        target = np.asarray(condition.target)
        assert target[2] == pytest.approx(0.3) and 0.35 <= target[0] <= 0.55 and abs(target[1]) <= 0.25
        q, residual = solve_tcp_ik(kinematics, np.asarray(condition.initial_qpos), target)
        assert residual < 1e-3
        assert np.all(q >= kinematics.lower_limits) and np.all(q <= kinematics.upper_limits)
        assert np.linalg.norm(kinematics.ee_points(q)[0] - target) < 1e-3
    for condition in test:
        assert min(np.linalg.norm(np.subtract(condition.target, c.target)) for c in train) >= 0.03


@pytest.fixture(scope="module")
def vision_run(tmp_path_factory) -> Path:
    import hyperparams.arm_reach_vision as vision

    root = tmp_path_factory.mktemp("vision")
    run_dir = root / "run"
    overrides = [
        f"task.agent.conditions={_conditions_literal(vision.task.agent.conditions[:2])}",
        f"task.test_conditions={_conditions_literal(vision.task.test_conditions[:2])}",
        "task.agent.T=20",
        "task.agent.camera.height=32",
        "task.agent.camera.width=32",
        "task.samples_per_condition=3",
        "algorithm.policy.sstep.iterations=20",
        "algorithm.policy.sstep.batch_size=32",
        "algorithm.policy.scenes=16",
        "algorithm.policy.sstep.pretrain_iterations=5",
    ]
    args = ["--quiet", "run", str(EXPERIMENT), "--iterations", "2", "--out", str(run_dir)]
    for override in overrides:
        args += ["--set", override]
    assert main(args) == 0
    return run_dir


def test_vision_run_writes_policy_metrics(vision_run):
    records = [json.loads(line) for line in (vision_run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in records] == [0, 1]
    for record in records:
        for key in ("policy_final_distance", "policy_cost", "policy_loss", "kl_policy", "seconds"):
            assert key in record, key
        assert len(record["policy_final_distance"]) == len(record["policy_cost"]) == 2
        assert np.isfinite(record["policy_loss"]) and np.all(np.isfinite(record["kl_policy"]))
        assert {"sampling", "dynamics", "cstep", "sstep", "total"} <= set(record["seconds"])
    config = json.loads((vision_run / "config.json").read_text())
    assert "visuomotor" in json.dumps(config)


def test_vision_eval_on_test_conditions_and_video(vision_run, tmp_path):
    assert main(["--quiet", "eval", str(vision_run), "--conditions", "test"]) == 0
    record = json.loads((vision_run / "eval.json").read_text())
    assert {"run", "iteration", "conditions", "per_condition", "overall", "success_distance"} <= set(record)
    assert record["conditions"] == "test" and record["iteration"] == 1
    assert len(record["per_condition"]) == 2
    assert {"episodes", "success_rate", "mean_final_distance", "max_final_distance", "mean_cost"} <= set(record["overall"])
    video = tmp_path / "x.gif"
    assert main(["--quiet", "eval", str(vision_run), "--conditions", "train", "--video", str(video)]) == 0
    assert video.is_file() and video.stat().st_size > 0


def test_an_unknown_video_camera_is_refused_before_any_rollout(vision_run, tmp_path, capsys, monkeypatch):
    from agents.rollout import MujocoAgent

    def no_rollout(*args, **kwargs):
        raise AssertionError("a rollout ran before the camera was checked")

    monkeypatch.setattr(MujocoAgent, "sample", no_rollout)
    before = (vision_run / "eval.json").read_bytes() if (vision_run / "eval.json").exists() else None
    video = tmp_path / "clip.gif"
    assert main(["eval", str(vision_run), "--video", str(video), "--camera", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--video: camera 'nope' is not in the model" in err and "workspace" in err and len(err.splitlines()) == 1
    assert not video.exists()
    assert ((vision_run / "eval.json").read_bytes() if before is not None else None) == before


def test_videos_are_captioned_per_episode_with_posters_and_a_grid(vision_run, tmp_path):
    import imageio.v3 as iio

    from agents.video import poster_paths

    pytest.importorskip("imageio_ffmpeg")
    video = tmp_path / "clip.mp4"  # every frame kept (a GIF merges the identical ones of the outcome)
    assert main(["--quiet", "eval", str(vision_run), "--conditions", "train", "--video", str(video),
                 "--video-size", "160x120"]) == 0
    frames = iio.imread(video, index=None)[..., :3]
    T, hold = 20, 20  # the smoke run's episodes, and a second (20 steps of 0.05 s) of the outcome
    assert frames.shape == (2 * (T + hold), 120, 160, 3)
    first, second = frames[0].astype(int), frames[T + hold].astype(int)  # the two episodes' first frames
    bar = slice(0, 12)
    assert np.abs(first[bar] - second[bar]).max() > 100  # the title names the condition
    assert np.abs(first[bar, :, 0] - 20).mean() < 40  # on a dark bar
    end = frames[T - 1]  # the outcome banner at the bottom of the episode's last frame, green or red
    colour = end[-3, 2].astype(int)
    assert (colour[1] > 120 and colour[0] < 80) or (colour[0] > 150 and colour[1] < 80)
    posters = poster_paths(video, 2)
    assert all(p.is_file() and p.stat().st_mode & 0o777 == 0o644 & ~_umask() for p in posters)
    side_by_side = tmp_path / "grid.gif"
    assert main(["--quiet", "eval", str(vision_run), "--conditions", "train", "--video", str(side_by_side),
                 "--video-size", "64x48", "--video-layout", "grid"]) == 0
    assert iio.imread(side_by_side, index=None).shape[1:3] == (48, 128)  # two episodes in one row


def test_a_video_larger_than_the_renderer_is_refused_before_any_rollout(vision_run, tmp_path, capsys, monkeypatch):
    from agents.rollout import MujocoAgent

    monkeypatch.setattr(MujocoAgent, "sample", lambda *a, **k: (_ for _ in ()).throw(AssertionError("rolled out")))
    assert main(["eval", str(vision_run), "--video", str(tmp_path / "big.gif"), "--video-size", "4000x3000"]) == 2
    assert "exceeds the scene's offscreen buffer of 640x480" in capsys.readouterr().err


def _umask() -> int:
    import os

    umask = os.umask(0)
    os.umask(umask)
    return umask
