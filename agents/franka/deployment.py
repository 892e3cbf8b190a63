"""``gps deploy``: a trained run's global policy on a Franka, condition by condition, with a report.

Everything that can be wrong with the input is checked before the robot is commanded: the run,
its policy (a global policy; a vision policy's camera must render here), the task (a reach, whose
state the robot's joints measure), the conditions and the connection. Then each chosen condition
(training or held-out) is deployed
(:func:`agents.franka.deploy.run_episode`); the first libfranka error ends the deployment. The
report (JSON) and the state and command stream (``.npz``) are written at the end, also after an
interrupt.
"""

from __future__ import annotations

import dataclasses
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from agents.franka.deploy import (CYCLE, PHASE_NAMES, POLICY, DeployConfig, Episode, EpisodeOutcome, one_line,
                                  robot_errors, run_episode)
from agents.franka.observation import ReachObservation
from agents.franka.policy_process import PolicyFailed, PolicyProcess, RunPolicy
from agents.franka.safety import JointGuard
from agents.franka.start_motion import StartMotion
from agents.panda.kinematics import PandaKinematics
from agents.panda.model import urdf_joint_limits, urdf_torque_limits, urdf_velocity_limits
from gps.errors import RunInterrupted, UserError, interrupt_signal
from gps.io import atomic_save_npz, atomic_write_json, check_can_create

REPORT_FILE = "deploy.json"


class DeploymentInterrupted(RunInterrupted):
    """SIGINT or SIGTERM during a deployment: the robot was brought to zero torque and the report of
    the conditions so far was written."""

    def __init__(self, report: Path, signal_number: int) -> None:
        self.report = Path(report)
        super().__init__(self.report.parent, 0, signal_number)

    def describe(self) -> str:
        name = signal.Signals(self.signal_number).name
        return f"interrupted ({name}); the robot was stopped at zero torque; the report so far is in {self.report}"


@dataclass(frozen=True)
class DeployTarget:
    """A run's policy, ready for the robot: what :func:`prepare` checked and built.

    Args:
        run_dir: the run folder.
        iteration: the checkpoint used.
        task: the run's task (training conditions).
        policy: what builds the policy in its process (:class:`agents.franka.policy_process.RunPolicy`).
        conditions: the training conditions to deploy, in order.
    """

    run_dir: Path
    iteration: int
    task: object
    policy: object
    conditions: tuple[int, ...]

    def episode(self, condition: int, kinematics: PandaKinematics) -> Episode:
        """Condition ``condition`` as an :class:`agents.franka.deploy.Episode`."""
        task, agent_config = self.task, self.task.config.agent
        observation = ReachObservation(task.layout, task.target(condition), kinematics)
        start = np.asarray(agent_config.conditions[condition].initial_qpos, dtype=np.float64)
        inertia = np.diag(kinematics.mass_matrix(start)) + agent_config.joint_armature
        return Episode(start=start, observe=observation, distance=observation.tcp_distance, steps=agent_config.T,
                       control_period=agent_config.control_period, inertia=inertia,
                       condition=condition)


def prepare(run_dir: Path, iteration: int | None = None, condition: int | None = None,
            conditions: str = "train") -> DeployTarget:
    """Load and check what a deployment needs, before any connection (``UserError`` on bad input).

    ``conditions`` is ``train`` (the run's training conditions) or ``test`` (its task's held-out
    targets, which the policy never saw)."""
    from agents.panda.reach import ReachTask
    from gps.api import load_run
    from gps.evaluation import policy_config, trained_policy

    run = load_run(run_dir, iteration)
    policy_config(run.config, action="deploy")
    if conditions not in ("train", "test"):
        raise UserError(f"conditions must be 'train' or 'test', got {conditions!r}")
    try:
        task = run.config.task.build(conditions=conditions)
    except (ValueError, TypeError) as error:
        raise UserError(f"cannot build the task's {conditions} conditions: {error}") from None
    if not isinstance(task, ReachTask):
        raise UserError(f"gps deploy drives reach tasks, whose state the robot's joints measure; run {run_dir} "
                        f"is a {type(task).__name__} ({run.config.task_name})")
    if trained_policy(run.folder, run.config, run.iteration, task).policy.uses_images:
        # Its images come from a simulated camera of the task's scene at the measured joint angles.
        check_camera(task)
    n = task.agent.n_conditions
    if condition is not None and not 0 <= condition < n:
        which = "training" if conditions == "train" else "held-out"
        raise UserError(f"--condition {condition} is out of range: the run has {n} {which} conditions (0-{n - 1})")
    chosen = tuple(range(n)) if condition is None else (condition,)
    return DeployTarget(run_dir=Path(run_dir), iteration=run.iteration, task=task,
                        policy=RunPolicy(Path(run_dir), run.iteration, conditions), conditions=chosen)


def check_camera(task) -> None:
    """A vision policy's simulated camera renders here, or ``UserError`` naming what is missing."""
    camera = task.config.agent.camera
    try:
        task.agent.render(0, np.asarray(task.config.agent.conditions[0].initial_qpos), camera.height, camera.width,
                          camera.camera)
    except Exception as error:  # no OpenGL backend, an unknown camera
        raise UserError(f"this run's policy needs camera images, which cannot be rendered here: {error}") from None


def connect(host: str):
    """A ``pylibfranka.Robot`` at ``host`` (real-time scheduling not required), or ``UserError``."""
    try:
        import pylibfranka
    except ImportError:
        raise UserError("gps deploy needs pylibfranka: pip install -e '.[deploy]'") from None
    try:
        return pylibfranka.Robot(host, pylibfranka.RealtimeConfig.kIgnore)
    except (pylibfranka.FrankaException, RuntimeError) as error:  # pylibfranka's others are RuntimeErrors
        raise UserError(f"cannot connect to the robot at {host}: {' '.join(str(error).split())}") from None


def joint_guard(config: DeployConfig) -> JointGuard:
    """The margins of ``config`` on the Panda URDF's joint position and speed limits."""
    lower, upper = urdf_joint_limits()
    return JointGuard(lower, upper, urdf_velocity_limits(), config.joint_limit_margin, config.velocity_fraction)


def episode_report(condition: int, outcome: EpisodeOutcome, success_distance: float, target: np.ndarray) -> dict:
    """The JSON-ready report of one condition: loop timing, commands, distances, success and errors."""
    log = outcome.log.arrays()
    robot_time, wall = log["robot_time"], log["wall_time"]
    elapsed_cycles = np.maximum(np.rint(np.diff(robot_time) / CYCLE), 1.0)
    periods_ms = np.diff(wall) * 1e3
    torque_rates = np.abs(np.diff(log["torque"].astype(np.float64), axis=0)) / (elapsed_cycles[:, None] * CYCLE)
    in_policy = log["phase"] == POLICY
    final = outcome.final_distance
    return {
        "condition": condition,
        "target": [float(v) for v in target],
        "cycles": int(robot_time.size),
        "missed_cycles": int(np.sum(elapsed_cycles - 1.0)),
        "loop_period_ms": _percentiles(periods_ms),
        "max_torque_rate": float(torque_rates.max()) if torque_rates.size else 0.0,
        "max_abs_torque": [float(v) for v in np.abs(log["torque"]).max(axis=0)] if robot_time.size else [],
        "policy_cycles": int(in_policy.sum()),
        "late_steps": outcome.late_steps,
        "policy_ms": _percentiles(np.asarray(outcome.policy_seconds) * 1e3),
        "start_error": outcome.start_error,
        "distance_per_step": [float(d) for d in outcome.distances],
        "final_distance": final,
        "success": bool(final is not None and final < success_distance and not outcome.errors),
        "stopped_by": outcome.stopped_by,
        "errors": list(outcome.errors),
        "min_command_success_rate": float(outcome.command_success_rate),
        "phases_seen": sorted({PHASE_NAMES[p] for p in log["phase"]}),
    }


def _percentiles(values: np.ndarray) -> dict:
    if values.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99)),
            "max": float(values.max())}


def summary(reports: list[dict], success_distance: float) -> dict:
    """The deployment over its conditions: success rate, distances, loop timing and errors."""
    finals = [r["final_distance"] for r in reports if r["final_distance"] is not None]
    return {"conditions": len(reports), "success_distance": success_distance,
            "success_rate": float(np.mean([r["success"] for r in reports])) if reports else 0.0,
            "mean_final_distance": float(np.mean(finals)) if finals else None,
            "max_final_distance": float(np.max(finals)) if finals else None,
            "missed_cycles": int(sum(r["missed_cycles"] for r in reports)),
            "max_torque_rate": max((r["max_torque_rate"] for r in reports), default=0.0),
            "loop_period_ms_p50": _median([r["loop_period_ms"]["p50"] for r in reports]),
            "loop_period_ms_p99": max((r["loop_period_ms"]["p99"] or 0.0 for r in reports), default=None),
            "errors": [e for r in reports for e in r["errors"]],
            "stopped": [f"condition {r['condition']}: {r['stopped_by']}" for r in reports if r["stopped_by"]]}


def progress_line(report: dict) -> str:
    """One condition's outcome in one line, for the terminal."""
    distance = report["final_distance"]
    where = "did not finish" if distance is None else f"ends {distance * 100:.1f} cm from its target"
    verdict = "reached" if report["success"] else "missed"
    periods = report["loop_period_ms"]
    extra = [f"stopped: {report['stopped_by']}"] if report["stopped_by"] else []
    extra += report["errors"]
    loop = (f"loop p50 {periods['p50']:.2f} ms, p99 {periods['p99']:.2f} ms" if periods["p50"] is not None else "no loop")
    return (f"condition {report['condition']}: {verdict}, {where}; {loop}, {report['missed_cycles']} missed cycles, "
            f"torque rate ≤ {report['max_torque_rate']:.0f} N·m/s" + "".join(f"; {e}" for e in extra))


def summary_line(record: dict) -> str:
    """The deployment's outcome in one line."""
    s = record["summary"]
    reached = round(s["success_rate"] * s["conditions"])
    return (f"{reached} of {s['conditions']} conditions within {s['success_distance'] * 100:g} cm; "
            f"{s['missed_cycles']} missed cycles; wrote {record['report']}")


def _median(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def dry_run(run_dir: Path, host: str, iteration: int | None = None, condition: int | None = None,
            config: DeployConfig = DeployConfig(), conditions: str = "train") -> list[str]:
    """What :func:`deploy_run` would do, checked as far as it can be without commanding the robot:
    the run and its policy, the connection, and the robot's state (one read); one line per
    condition. Nothing is sent to the robot and nothing is written."""
    target = prepare(run_dir, iteration, condition, conditions)
    robot = connect(host)
    try:
        state = robot.read_once()
    except robot_errors() as error:
        raise UserError(f"cannot read the robot's state at {host}: {one_line(error)}") from None
    q = np.array(state.q)
    breach = joint_guard(config).breach(q, np.array(state.dq))
    lines = [f"robot at {host}: mode {state.robot_mode.name}, joints {np.round(q, 3).tolist()} rad"
             + (f"; outside the margins: {breach}" if breach else "")]
    kinematics = PandaKinematics()
    act = target.policy()  # in this process: the one the deployment's policy process builds
    for index in target.conditions:
        episode = target.episode(index, kinematics)
        move = StartMotion(q, episode.start, episode.inertia, config.start_speed)
        joint = int(np.argmax(np.abs(episode.start - q)))
        torque = act(0, episode.observe(episode.start, np.zeros(7)), index)
        duration = config.duration if config.duration is not None else episode.steps * episode.control_period
        lines.append(f"condition {index}: move {abs(episode.start[joint] - q[joint]):.3f} rad at most (joint "
                     f"{joint + 1}) in {move.duration:.1f} s to its start, then {duration:g} s of policy control "
                     f"toward {np.round(target.task.target(index), 3).tolist()} m; first torque "
                     f"{np.round(torque, 2).tolist()} N·m")
    lines.append("dry run: nothing was sent to the robot")
    return lines


def deploy_run(run_dir: Path, host: str, iteration: int | None = None, condition: int | None = None,
               config: DeployConfig = DeployConfig(), report_path: Path | None = None,
               on_condition: Callable[[dict], None] | None = None,
               conditions: str = "train") -> dict:
    """Deploy the run's policy on the robot at ``host`` and write the report and the stream log.

    Args:
        run_dir, iteration: the run and its checkpoint (default: the latest).
        host: the robot's address (``127.0.0.1`` for franka-sim on loopback).
        condition: one condition; None: all of them, in order.
        conditions: ``train`` (the run's training conditions) or ``test`` (held-out targets).
        config: the deployment's limits and timing.
        report_path: the report (default ``RUN_DIR/deploy.json``); the stream goes beside it
            (``.npz``, one set of arrays per condition, keys ``c<i>/<name>``).
        on_condition: called with each condition's report as it completes (progress output).

    Returns:
        ``{"run_dir", "iteration", "host", "conditions", "report", "log", "config", "summary",
        "per_condition": [...]}``, as written.
    """
    target = prepare(run_dir, iteration, condition, conditions)
    report_path = Path(report_path) if report_path is not None else Path(run_dir) / REPORT_FILE
    log_path = report_path.with_suffix(".npz")
    check_can_create(report_path, "deployment report")
    robot = connect(host)
    kinematics = PandaKinematics()
    guard, limits = joint_guard(config), urdf_torque_limits()
    success_distance = target.task.config.success_distance
    reports, streams, interrupted = [], {}, False
    try:
        policy = PolicyProcess(target.policy)
    except PolicyFailed as failure:
        raise UserError(str(failure)) from None
    try:
        with policy:
            for index in target.conditions:
                outcome = run_episode(robot, target.episode(index, kinematics), policy, config, guard, limits)
                reports.append(episode_report(index, outcome, success_distance, target.task.target(index)))
                streams.update({f"c{index}/{name}": values for name, values in outcome.log.arrays().items()})
                if on_condition is not None:
                    on_condition(reports[-1])
                if outcome.errors or outcome.interrupted or outcome.policy_failed:
                    interrupted = outcome.interrupted
                    break
    except KeyboardInterrupt as interrupt:  # between two conditions' motions: no torque is being commanded
        interrupted = interrupt_signal(interrupt)
    record = {"run_dir": str(run_dir), "iteration": target.iteration, "host": host, "conditions": conditions,
              "report": str(report_path),
              "log": str(log_path), "config": dataclasses.asdict(config),
              "summary": summary(reports, success_distance), "per_condition": reports}
    atomic_write_json(report_path, record)
    atomic_save_npz(log_path, streams)
    if interrupted:
        raise DeploymentInterrupted(report_path, interrupted)
    return record
