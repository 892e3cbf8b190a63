"""One deployment on a Franka: libfranka's 1 kHz torque loop driving a trained policy.

Every 1 ms cycle the robot sends its state and expects a torque (gravity excluded: the robot
compensates it, as MuJoCo's ``gravcomp`` did in training). One condition is one torque motion in
four phases:

* **move**: a PD law brings the arm along a minimum-jerk path to the condition's start
  (:mod:`agents.franka.start_motion`) and holds it there until it has settled;
* **policy**: every control period (the task's, e.g. 50 ms) the state x is rebuilt from the
  measured joints (:mod:`agents.franka.observation`) and handed to the policy in its own process
  (:mod:`agents.franka.policy_process`); its action is the torque target until the next one
  arrives, so a slow policy never blocks the loop and a stalled one is noticed;
* **brake** (after a joint-margin breach): the target is the move's joint damping alone;
* **stop**: the target is zero; once the command is zero the motion is finished.

Every command passes the :class:`agents.franka.safety.TorqueShaper` (joint torque limits, torque
rate under libfranka's 1000 N·m/s). A libfranka error (a reflex) ends the condition: it is
reported in one line and the robot is recovered with ``automatic_error_recovery``.
"""

from __future__ import annotations

import gc
import math
import signal
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from agents.franka.policy_process import PolicyFailed, PolicyProcess
from agents.franka.safety import JointGuard, TorqueShaper
from agents.franka.start_motion import StartMotion
from gps.checks import fraction, non_negative, positive
from gps.config import Config
from gps.errors import interrupt_signal

#: libfranka's bound on the commanded torque's rate of change, N·m/s.
ROBOT_MAX_TORQUE_RATE = 1000.0
#: libfranka's control cycle, s.
CYCLE = 1e-3
#: Cycles over which the robot reports ``control_command_success_rate``.
SUCCESS_RATE_WINDOW = 100
MOVE, POLICY, BRAKE, STOP = 0, 1, 2, 3
PHASE_NAMES = ("move", "policy", "brake", "stop")


@dataclass(frozen=True)
class DeployConfig(Config):
    """How a policy is run on the robot.

    Args:
        duration: seconds of policy control per condition; None: the task's episode (T control
            periods). Past the episode the policy keeps acting at its last time step.
        rate_margin: the fraction of libfranka's 1000 N·m/s torque-rate bound the commands use.
        joint_limit_margin: stop this far inside a joint's position limit, rad.
        velocity_fraction: stop above this fraction of a joint's speed limit.
        start_speed: the fastest joint's peak speed on the way to the start, rad/s.
        start_tolerance: the policy takes over once every joint is this close to the start, rad …
        start_velocity_tolerance: … and slower than this, rad/s.
        start_timeout: seconds after the path's end to settle before the condition is given up.
        policy_timeout: seconds without the requested action after which the policy counts as stalled.
        brake_time: seconds of joint damping after a margin breach, before the torque goes to zero.
        rate_limit: False sends each clipped command unshaped, so the robot's own reflex fires:
            for tests of that reflex only, never on a robot.
    """

    duration: float | None = None
    rate_margin: float = 0.8
    joint_limit_margin: float = 0.05
    velocity_fraction: float = 0.9
    start_speed: float = 0.5
    start_tolerance: float = 0.01
    start_velocity_tolerance: float = 0.02
    start_timeout: float = 3.0
    policy_timeout: float = 0.2
    brake_time: float = 0.5
    rate_limit: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.duration is not None:
            positive("DeployConfig.duration", self.duration)
        fraction("DeployConfig.rate_margin", self.rate_margin)
        non_negative("DeployConfig.joint_limit_margin", self.joint_limit_margin)
        fraction("DeployConfig.velocity_fraction", self.velocity_fraction)
        for name in ("start_speed", "start_tolerance", "start_velocity_tolerance", "start_timeout",
                     "policy_timeout", "brake_time"):
            positive(f"DeployConfig.{name}", getattr(self, name))


@dataclass(frozen=True)
class Episode:
    """One condition to deploy.

    Args:
        start: its initial joint angles, rad, (7,).
        observe: x (dX,) from measured q (rad) and q̇ (rad/s).
        distance: distance to the goal at q, metres.
        steps: the task's time steps (T); the policy's time-varying parts end at its last.
        control_period: seconds per time step.
        inertia: each joint's effective inertia at the start, kg·m², (7,): the move's and the
            brake's gains follow from it.
        condition: the condition's index in its task (a vision policy's images show its scene).
    """

    start: np.ndarray
    observe: Callable[[np.ndarray, np.ndarray], np.ndarray]
    distance: Callable[[np.ndarray], float]
    steps: int
    control_period: float
    inertia: np.ndarray
    condition: int = 0


class CycleLog:
    """The state and command stream of one condition, one row per cycle, in preallocated arrays that
    double when full: a row costs no new Python objects, so the loop does not feed the garbage
    collector (its pauses grew with the stream and cost cycles).

    Args:
        capacity: rows to allocate first.
    """

    def __init__(self, capacity: int = 16384) -> None:
        self.rows = 0
        self._times = np.empty((capacity, 2))  # the robot's clock (s since the motion began), this machine's (s)
        self._joints = np.empty((capacity, 4, 7), dtype=np.float32)  # q (rad), q̇ (rad/s), sent and target τ (N·m)
        self._phase = np.empty(capacity, dtype=np.int8)

    def add(self, robot_time: float, wall_time: float, q, dq, torque, target, phase: int) -> None:
        if self.rows == len(self._phase):
            self._times, self._joints, self._phase = (np.concatenate([a, np.empty_like(a)])
                                                      for a in (self._times, self._joints, self._phase))
        row = self.rows
        self._times[row] = robot_time, wall_time
        joints = self._joints[row]
        joints[0], joints[1], joints[2], joints[3] = q, dq, torque, target
        self._phase[row] = phase
        self.rows = row + 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The stream: ``robot_time`` and ``wall_time`` (n,) float64 s; ``q``, ``dq``, ``torque``,
        ``target`` (n, 7) float32; ``phase`` (n,) int8 (``PHASE_NAMES``)."""
        n, joints = self.rows, self._joints[:self.rows]
        return {"robot_time": self._times[:n, 0].copy(), "wall_time": self._times[:n, 1].copy(),
                "q": joints[:, 0].copy(), "dq": joints[:, 1].copy(), "torque": joints[:, 2].copy(),
                "target": joints[:, 3].copy(), "phase": self._phase[:n].copy()}


@dataclass
class EpisodeOutcome:
    """What happened in one condition (the report adds the statistics of its log)."""

    log: CycleLog
    distances: list = field(default_factory=list)  # to the goal at each policy time step, m
    start_error: float | None = None  # max |q − start| when the policy took over, rad
    final_distance: float | None = None  # at the end of the policy phase, m
    stopped_by: str | None = None  # why the condition ended early (a margin, a stall, an interrupt)
    errors: list = field(default_factory=list)  # libfranka errors, one line each
    late_steps: int = 0  # time steps whose action came after the next step began
    policy_seconds: list = field(default_factory=list)  # how long each action took to compute, s
    command_success_rate: float = 1.0  # the robot's lowest control_command_success_rate (after its window)
    interrupted: int = 0  # the signal (SIGINT, SIGTERM) that stopped the condition, 0 if none
    policy_failed: bool = False  # the policy raised, died or stalled: the deployment ends here


class _Phases:
    """The phase machine of one condition's motion (see the module docstring)."""

    def __init__(self, episode: Episode, config: DeployConfig, guard: JointGuard, q0: np.ndarray) -> None:
        self.episode, self.config, self.guard = episode, config, guard
        self.motion = StartMotion(q0, episode.start, episode.inertia, config.start_speed)
        self.phase = MOVE
        self.policy_start = math.inf
        self.brake_start = math.inf
        self.requested = -1  # the last time step whose action was requested
        self.pending_since: float | None = None  # robot time of the unanswered request
        self.late_step = -1
        self.target = np.zeros(7)
        self.duration = config.duration if config.duration is not None else episode.steps * episode.control_period
        self.steps = math.ceil(self.duration / episode.control_period - 1e-9)  # time steps of policy control

    def stop(self, outcome: EpisodeOutcome, reason: str | None) -> None:
        if self.phase != STOP and outcome.stopped_by is None:
            outcome.stopped_by = reason
        self.phase = STOP

    def target_torque(self, now: float, q: np.ndarray, dq: np.ndarray, worker: PolicyProcess,
                      outcome: EpisodeOutcome) -> np.ndarray:
        """The torque target of this cycle at robot time ``now`` (s since the motion began)."""
        if self.phase in (MOVE, POLICY):
            breach = self.guard.breach(q, dq)
            if breach is not None:
                outcome.stopped_by = breach
                self.phase, self.brake_start = BRAKE, now
        if self.phase == MOVE:
            return self._move(now, q, dq, worker, outcome)
        if self.phase == POLICY:
            return self._policy(now, q, dq, worker, outcome)
        if self.phase == BRAKE:
            if now - self.brake_start >= self.config.brake_time:
                self.phase = STOP
            return -self.motion.damping * dq
        return np.zeros(7)

    def _move(self, now, q, dq, worker, outcome) -> np.ndarray:
        config = self.config
        settled = (now >= self.motion.duration and np.max(np.abs(q - self.episode.start)) < config.start_tolerance
                   and np.max(np.abs(dq)) < config.start_velocity_tolerance)
        if settled:
            outcome.start_error = float(np.max(np.abs(q - self.episode.start)))
            self.phase, self.policy_start = POLICY, now
            return self._policy(now, q, dq, worker, outcome)
        if now > self.motion.duration + config.start_timeout:
            self.stop(outcome, f"the arm did not settle at the condition's start within {config.start_timeout:g} s "
                               f"of the path's end (off by {np.max(np.abs(q - self.episode.start)):.3f} rad)")
            return np.zeros(7)
        return self.motion.torque(now, q, dq)

    def _policy(self, now, q, dq, worker, outcome) -> np.ndarray:
        episode, elapsed = self.episode, now - self.policy_start
        try:
            answer = worker.poll()
        except PolicyFailed as failure:
            outcome.policy_failed = True
            self.stop(outcome, str(failure))
            return np.zeros(7)
        if answer is not None:
            self.target, self.pending_since = answer[1], None
        if elapsed >= self.duration:
            outcome.final_distance = episode.distance(q)
            self.stop(outcome, None)
            return np.zeros(7)
        step = int(elapsed / episode.control_period + 1e-9)
        if step >= self.steps:
            return self.target
        if step > self.requested and self.pending_since is None:
            try:
                worker.request(min(step, episode.steps - 1), episode.observe(q, dq), episode.condition)
            except PolicyFailed as failure:
                outcome.policy_failed = True
                self.stop(outcome, str(failure))
                return np.zeros(7)
            outcome.distances.append(episode.distance(q))
            self.requested, self.pending_since = step, now
        elif step > self.requested and step != self.late_step:  # the last action is still being computed
            outcome.late_steps += 1
            self.late_step = step
        if self.pending_since is not None and now - self.pending_since > self.config.policy_timeout:
            outcome.policy_failed = True
            self.stop(outcome, f"the policy stalled: no action for {self.config.policy_timeout:g} s at step "
                               f"{self.requested}")
            return np.zeros(7)
        return self.target


def run_episode(robot, episode: Episode, policy: PolicyProcess, config: DeployConfig, guard: JointGuard,
                torque_limits: np.ndarray) -> EpisodeOutcome:
    """Deploy one condition on ``robot`` (a ``pylibfranka.Robot``) as one torque motion, with the
    policy served by ``policy``.

    The robot ends at rest with zero commanded torque, unless libfranka aborted the motion, in
    which case the error is in ``outcome.errors`` and the robot has been recovered.
    """
    import pylibfranka

    outcome = EpisodeOutcome(log=CycleLog())
    shaper = TorqueShaper(torque_limits, config.rate_margin * ROBOT_MAX_TORQUE_RATE, CYCLE, config.rate_limit)
    answered = len(policy.seconds)
    phases = None
    # No garbage collection inside the 1 kHz loop: a pause is a missed cycle. What the loop leaves
    # behind is collected before the next motion.
    gc.collect()
    gc.disable()
    try:
        control = robot.start_torque_control()
        state, _ = control.readOnce()
        phases = _Phases(episode, config, guard, np.array(state.q))
        origin = state.time.to_sec()
        while True:
            try:
                state, _ = control.readOnce()
                q, dq = np.array(state.q), np.array(state.dq)
                now = state.time.to_sec() - origin
                if outcome.log.rows >= SUCCESS_RATE_WINDOW:  # the robot's rate is over the last 100 cycles
                    outcome.command_success_rate = min(outcome.command_success_rate,
                                                       state.control_command_success_rate)
                target = phases.target_torque(now, q, dq, policy, outcome)
                torque = shaper(target)
                finished = phases.phase == STOP and shaper.at_rest()
                command = pylibfranka.Torques(torque.tolist())
                command.motion_finished = finished
                control.writeOnce(command)
                outcome.log.add(now, time.perf_counter(), q, dq, torque, target, phases.phase)
                if finished:
                    break
            except KeyboardInterrupt as interrupt:  # bring the torque to zero first; the caller reports it
                outcome.interrupted = interrupt_signal(interrupt)
                phases.stop(outcome, f"interrupted ({signal.Signals(outcome.interrupted).name})")
    except robot_errors() as error:
        outcome.errors.append(one_line(error))
        recover(robot, outcome)
    finally:
        gc.enable()
        if phases is not None and phases.pending_since is not None and not outcome.policy_failed:
            if not policy.drain(config.policy_timeout):
                outcome.policy_failed = True
                outcome.stopped_by = outcome.stopped_by or "the policy's last action never came"
        outcome.policy_seconds = list(policy.seconds[answered:])
    return outcome


def robot_errors() -> tuple[type, ...]:
    """pylibfranka's exception types (a reflex is a ``ControlException``; none derives from another)."""
    import pylibfranka

    return (pylibfranka.FrankaException, pylibfranka.ControlException, pylibfranka.CommandException,
            pylibfranka.NetworkException, pylibfranka.InvalidOperationException, pylibfranka.RealtimeException)


def one_line(error: Exception) -> str:
    """A libfranka exception as one line."""
    return " ".join(str(error).split()) or type(error).__name__


def recover(robot, outcome: EpisodeOutcome) -> None:
    """``automatic_error_recovery`` after an aborted motion; a failure to recover is reported too."""
    try:
        robot.automatic_error_recovery()
    except robot_errors() as error:
        outcome.errors.append(f"automatic error recovery failed: {one_line(error)}")
