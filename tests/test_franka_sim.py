"""Deployment end to end: the real client library (pylibfranka) against a real Franka protocol
server (franka-sim, in its own environment, on loopback) simulating the project's Panda.

Skipped, with the reason, only where the robot side's environment cannot be created or its server
cannot start. The policies here are fixed torque laws served by the same policy process as a
trained run's, so that each test provokes one behaviour; the last tests deploy a trained run
through ``gps deploy``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.franka.deploy import CYCLE, MOVE, POLICY, DeployConfig, Episode, run_episode
from agents.franka.deployment import connect, joint_guard
from agents.franka.observation import ReachObservation
from agents.franka.policy_process import PolicyProcess
from agents.franka.robot_sim import (DEFAULT_VENV, FrankaSimServer, RobotSimConfig, RobotSimUnavailable,
                                     ensure_robot_sim_venv)
from agents.panda.kinematics import PandaKinematics
from agents.panda.model import urdf_torque_limits
from gps.cli import main
from hyperparams import arm_reach_mdgps
from tests.run_records import experiment_folder

pylibfranka = pytest.importorskip("pylibfranka", reason="the deploy extra (pylibfranka) is not installed")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """franka-sim on loopback for this module, aborting motions on limit violations like the robot."""
    try:
        ensure_robot_sim_venv(DEFAULT_VENV)
        sim = FrankaSimServer(RobotSimConfig(), DEFAULT_VENV, tmp_path_factory.mktemp("robot_sim")).start()
    except RobotSimUnavailable as error:
        pytest.skip(f"no robot simulator: {error}")
    yield sim
    sim.stop()


@pytest.fixture(scope="module")
def robot(server):
    return connect(server.host)


class ConstantTorque:
    """A policy that always commands ``torque`` (N·m); from ``stall_at_step`` on it hangs ``seconds``."""

    def __init__(self, torque, stall_at_step: int | None = None, seconds: float = 0.0) -> None:
        self.torque = np.asarray(torque, dtype=np.float64)
        self.stall_at_step, self.seconds = stall_at_step, seconds

    def __call__(self):
        def act(t, x, condition):
            if self.stall_at_step is not None and t >= self.stall_at_step:
                time.sleep(self.seconds)
            return self.torque
        return act


def episode(duration_steps: int = 6, condition: int = 0) -> Episode:
    task = arm_reach_mdgps.task.build()
    kinematics = PandaKinematics()
    observation = ReachObservation(task.layout, task.target(condition), kinematics)
    start = np.asarray(task.config.agent.conditions[condition].initial_qpos)
    return Episode(start=start, observe=observation, distance=observation.tcp_distance, steps=duration_steps,
                   control_period=0.05,
                   inertia=np.diag(kinematics.mass_matrix(start)) + task.config.agent.joint_armature)


def deploy(robot, policy_builder, config: DeployConfig = DeployConfig(), steps: int = 6):
    with PolicyProcess(policy_builder) as policy:
        return run_episode(robot, episode(steps), policy, config, joint_guard(config), urdf_torque_limits())


def test_a_short_deployment_runs_in_lock_step_within_the_torque_and_rate_limits(robot):
    torque = np.array([2.0, -1.5, 1.0, 1.0, 0.3, -0.3, 0.2])
    outcome = deploy(robot, ConstantTorque(torque))
    assert outcome.errors == [] and outcome.stopped_by is None
    log = outcome.log.arrays()
    # Lock step: one state per 1 ms cycle on the robot's clock, missed cycles aside (they are counted).
    ticks = np.rint(np.diff(log["robot_time"]) / CYCLE)
    assert ticks.min() >= 1
    assert np.mean(ticks == 1) > 0.9
    # The robot reached the start before the policy took over, and then moved under the policy.
    assert outcome.start_error is not None and outcome.start_error < DeployConfig().start_tolerance
    policy_rows = log["phase"] == POLICY
    assert policy_rows.sum() >= 0.9 * 6 * 50 and (log["phase"] == MOVE).any()
    assert np.abs(log["dq"][policy_rows]).max() > 0.05
    # Commands: within the joint limits, at most 800 N·m/s per cycle, zero at the end.
    sent = log["torque"].astype(np.float64)
    assert np.all(np.abs(sent) <= urdf_torque_limits() + 1e-6)
    assert np.abs(np.diff(sent, axis=0)).max() <= 0.8 * 1000.0 * CYCLE + 1e-5
    np.testing.assert_allclose(sent[-1], 0.0, atol=1e-6)
    np.testing.assert_allclose(sent[policy_rows][-60], torque, atol=1e-5)  # the policy's command, held
    assert len(outcome.distances) == 6
    assert outcome.final_distance is not None


def test_without_the_rate_limiter_the_robots_reflex_is_caught_reported_and_recovered(robot):
    outcome = deploy(robot, ConstantTorque([6.0, 0, 0, 0, 0, 0, 0]), DeployConfig(rate_limit=False))
    assert len(outcome.errors) == 1
    assert "controller_torque_discontinuity" in outcome.errors[0]
    assert "\n" not in outcome.errors[0]
    assert robot.read_once().robot_mode == pylibfranka.RobotMode.Idle  # recovered
    again = deploy(robot, ConstantTorque(np.zeros(7)), steps=2)  # and it moves again
    assert again.errors == []


def test_a_stalled_policy_ends_in_a_clean_stop_with_a_true_message(robot):
    outcome = deploy(robot, ConstantTorque(np.full(7, 0.5), stall_at_step=2, seconds=5.0), steps=10)
    assert outcome.errors == []
    assert outcome.policy_failed
    assert outcome.stopped_by.startswith("the policy stalled: no action for 0.2 s at step 2")
    log = outcome.log.arrays()
    np.testing.assert_allclose(log["torque"][-1], 0.0, atol=1e-6)
    policy_start = log["robot_time"][np.argmax(log["phase"] == POLICY)]
    assert log["robot_time"][-1] - policy_start < 1.0  # stopped at the timeout, not after the 5 s stall


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One-iteration runs: arm_reach_mdgps (a global policy) and arm_reach's traj_opt (none)."""
    root = tmp_path_factory.mktemp("deploy_runs")
    short = {"task.agent.T": 10, "task.samples_per_condition": 2}
    mdgps = experiment_folder(root, "arm_reach_mdgps", "mdgps", 1,
                              dict(short, **{"algorithm.policy.sstep.iterations": 20}), name="mdgps")
    traj_opt = experiment_folder(root, "arm_reach", "traj_opt", 1, short, name="traj_opt")
    for experiment in (mdgps, traj_opt):
        assert main(["--quiet", "run", str(experiment), "--out", str(experiment / "run")]) == 0
    return {"mdgps": mdgps / "run", "traj_opt": traj_opt / "run"}


def client_sessions(server) -> int:
    return server.log().count("Closing client connection")


@pytest.mark.parametrize("case", ["missing run", "no global policy", "condition out of range"])
def test_bad_input_gets_one_line_exit_2_and_nothing_is_sent(server, runs, tmp_path, capsys, case):
    run = {"missing run": tmp_path / "nowhere", "no global policy": runs["traj_opt"],
           "condition out of range": runs["mdgps"]}[case]
    extra = ["--condition", "16"] if case == "condition out of range" else []
    before = client_sessions(server)
    assert main(["deploy", str(run), "--robot", server.host, *extra]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("gps: error:") and "\n" not in error
    assert {"missing run": "nowhere", "no global policy": "traj_opt",
            "condition out of range": "16"}[case] in error
    assert client_sessions(server) == before
    assert not (run / "deploy.json").exists()


def test_an_unreachable_robot_gets_one_line_and_exit_2(server, runs, capsys):
    server.stop()
    try:
        assert main(["deploy", str(runs["mdgps"]), "--robot", server.host]) == 2
    finally:
        server.start()
    error = capsys.readouterr().err.strip()
    assert error.startswith(f"gps: error: cannot connect to the robot at {server.host}") and "\n" not in error
    assert not (runs["mdgps"] / "deploy.json").exists()


def test_sigint_during_a_deployment_stops_the_robot_and_writes_the_report(server, runs, tmp_path):
    report = tmp_path / "interrupted.json"
    process = subprocess.Popen([sys.executable, "-m", "gps.cli", "deploy", str(runs["mdgps"]), "--robot", server.host,
                                "--report", str(report)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = process.stdout.readline()  # condition 0 is done; condition 1 is moving
    assert first.startswith("condition 0:"), first + process.stderr.read()
    time.sleep(0.5)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert err.strip().splitlines()[-1] == (f"gps: interrupted (SIGINT); the robot was stopped at zero torque; "
                                            f"the report so far is in {report}")
    record = json.loads(report.read_text())
    assert len(record["per_condition"]) in (1, 2) and all(r["errors"] == [] for r in record["per_condition"])
    last = record["per_condition"][-1]
    if len(record["per_condition"]) == 2:  # the signal came during condition 1's motion (else just after it)
        assert last["stopped_by"] == "interrupted (SIGINT)"
    streams = np.load(report.with_suffix(".npz"))
    np.testing.assert_allclose(streams[f"c{last['condition']}/torque"][-1], 0.0, atol=1e-6)


def test_gps_deploy_drives_a_trained_run_and_writes_its_report(server, runs, tmp_path, capsys):
    run = runs["mdgps"]
    assert main(["deploy", str(run), "--robot", server.host, "--dry-run", "--condition", "3"]) == 0
    out = capsys.readouterr().out
    assert "condition 3: move" in out and "nothing was sent to the robot" in out
    assert not (run / "deploy.json").exists()
    status = main(["deploy", str(run), "--robot", server.host, "--condition", "3", "--duration", "0.3"])
    out = capsys.readouterr().out
    assert status == 0, out
    record = json.loads((run / "deploy.json").read_text())
    (report,) = record["per_condition"]
    assert report["condition"] == 3 and report["errors"] == []
    assert report["cycles"] > 300 and report["loop_period_ms"]["p50"] is not None
    assert report["max_torque_rate"] <= 800.0 + 1e-3
    assert len(report["distance_per_step"]) == 6
    streams = np.load(run / "deploy.npz")
    assert streams["c3/q"].shape == (report["cycles"], 7)
    assert "condition 3:" in out and "of 1 conditions within 5 cm" in out
    held_out = tmp_path / "held_out.json"
    assert main(["--quiet", "deploy", str(run), "--robot", server.host, "--conditions", "test", "--condition", "7",
                 "--duration", "0.1", "--report", str(held_out)]) == 0
    record = json.loads(held_out.read_text())
    assert record["conditions"] == "test" and record["per_condition"][0]["condition"] == 7
    assert main(["deploy", str(run), "--robot", server.host, "--conditions", "test", "--condition", "8"]) == 2
    assert "the run has 8 held-out conditions (0-7)" in capsys.readouterr().err


@pytest.fixture(scope="module")
def vision_run(tmp_path_factory):
    """One short iteration of arm_reach_vision on 2 conditions: an image policy."""
    import hyperparams.arm_reach_vision as vision
    from tests.test_vision_smoke import _conditions_literal

    run_dir = tmp_path_factory.mktemp("deploy_vision") / "run"
    sets = [f"task.agent.conditions={_conditions_literal(vision.task.agent.conditions[:2])}",
            f"task.test_conditions={_conditions_literal(vision.task.test_conditions[:2])}",
            "task.agent.T=10", "task.samples_per_condition=2", "algorithm.policy.sstep.iterations=10",
            "algorithm.policy.scenes=16", "algorithm.policy.sstep.pretrain_iterations=5"]
    experiment = Path(__file__).resolve().parents[1] / "experiments" / "arm_reach_vision"
    assert main(["--quiet", "run", str(experiment), "--iterations", "1", "--out", str(run_dir),
                 *[item for value in sets for item in ("--set", value)]]) == 0
    return run_dir


def test_a_vision_policy_sees_the_image_its_rollouts_saw(vision_run):
    """The policy process renders the task's camera at the measured joints: its action at a
    condition's start is the simulated rollout's first action."""
    from agents.franka.policy_process import RunPolicy
    from gps.api import load_run
    from gps.evaluation import trained_policy

    run = load_run(vision_run)
    task = run._task()
    act = RunPolicy(vision_run, run.iteration)()
    policy = trained_policy(run.folder, run.config, run.iteration, task)
    for condition in (0, 1):
        batch = task.agent.sample(policy, condition, np.zeros((1, task.config.agent.T, 7)))
        np.testing.assert_allclose(act(0, batch.X[0, 0], condition), batch.U[0, 0], rtol=0, atol=1e-6)


def test_gps_deploy_drives_a_vision_policy_with_simulated_camera_frames(server, vision_run):
    assert main(["--quiet", "deploy", str(vision_run), "--robot", server.host, "--condition", "1",
                 "--duration", "0.2"]) == 0
    (report,) = json.loads((vision_run / "deploy.json").read_text())["per_condition"]
    assert report["errors"] == [] and report["stopped_by"] is None
    assert len(report["distance_per_step"]) == 4 and report["policy_ms"]["p50"] is not None
