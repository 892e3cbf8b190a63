"""The robot side for tests and demos: franka-sim, a server of the Franka robot's network protocol
on MuJoCo, in a virtual environment of its own, on loopback.

franka-sim pins versions of numpy and MuJoCo older than the project's, so it cannot share the
project's environment: it plays the robot, which is a separate machine in real life.
:func:`ensure_robot_sim_venv` creates its environment once; :class:`FrankaSimServer` starts the
server with the project's Panda (:mod:`agents.franka.sim_model`) for the lifetime of a ``with``
block and stops it by its process id.

As a program (``python -m agents.franka.robot_sim``, what ``make robot-sim`` runs) it creates the
environment and serves until Ctrl+C.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from agents.franka.sim_model import write_sim_robot_model
from agents.panda.model import PandaSceneConfig
from gps.checks import positive
from gps.config import Config
from gps.errors import UserError

#: What the robot side's environment installs: franka-sim brings its own numpy and MuJoCo.
ROBOT_SIM_REQUIREMENT = "franka-sim==1.1.7"
#: The default place of that environment, beside the project's ``.venv``.
DEFAULT_VENV = Path(__file__).resolve().parents[2] / ".venv-robot-sim"
SERVER_PROGRAM = "run-franka-sim-server"
#: The Franka command port; libfranka always connects to it.
COMMAND_PORT = 1337
#: The line franka-sim logs once it accepts a client.
READY_LINE = "Server ready for new client connection"


class RobotSimUnavailable(UserError):
    """The robot side's environment cannot be created or its server cannot start (the reason)."""


def robot_sim_program(venv: Path = DEFAULT_VENV) -> Path:
    """The server program inside ``venv``."""
    return Path(venv) / "bin" / SERVER_PROGRAM


def ensure_robot_sim_venv(venv: Path = DEFAULT_VENV, python: str | None = None, timeout: float = 900.0) -> Path:
    """The franka-sim environment at ``venv``, created (``python -m venv``, then pip) if it lacks
    the server program; returns the program's path. ``python`` defaults to the interpreter running
    this (a venv made from a venv's interpreter is based on the same installation).

    Raises:
        RobotSimUnavailable: the environment could not be created (pip's last line says why).
    """
    program = robot_sim_program(venv)
    if program.is_file():
        return program
    steps = ([python or sys.executable, "-m", "venv", str(venv)],
             [str(Path(venv) / "bin" / "python"), "-m", "pip", "install", "--quiet", ROBOT_SIM_REQUIREMENT])
    for step in steps:
        try:
            result = subprocess.run(step, capture_output=True, text=True, timeout=timeout)
        except (OSError, subprocess.TimeoutExpired) as error:
            raise RobotSimUnavailable(f"cannot create the robot simulator's environment at {venv}: {error}") from None
        if result.returncode != 0:
            last = (result.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise RobotSimUnavailable(f"cannot create the robot simulator's environment at {venv} "
                                      f"({' '.join(step[-2:])} failed: {last})")
    if not program.is_file():
        raise RobotSimUnavailable(f"{ROBOT_SIM_REQUIREMENT} installed no {SERVER_PROGRAM} in {venv}")
    return program


def port_in_use(port: int = COMMAND_PORT, host: str = "127.0.0.1") -> bool:
    """Whether something already listens on ``host:port`` (another robot simulator, say)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.2)
        return probe.connect_ex((host, port)) == 0


@dataclass(frozen=True)
class RobotSimConfig(Config):
    """How the simulated robot is started.

    Args:
        arm: the simulated arm's joint damping, armature and integrator (its timestep is
            franka-sim's 1 ms); a deployment test uses the trained task's
            (``task.agent.scene()``), so only the step and the interface differ.
        enforce_motion_limits: abort a motion that breaks a limit (torque rate, joint limits …) with
            the robot's reflex, as the real robot does; off, franka-sim only logs the violation.
        enforce_comm_constraints: abort a motion after 20 lost command cycles in a row.
        start_timeout: seconds to wait for the server to accept clients.
    """

    arm: PandaSceneConfig = field(default_factory=PandaSceneConfig)
    enforce_motion_limits: bool = True
    enforce_comm_constraints: bool = False
    start_timeout: float = 60.0

    def __post_init__(self) -> None:
        super().__post_init__()
        positive("RobotSimConfig.start_timeout", self.start_timeout)


class FrankaSimServer:
    """franka-sim serving the project's Panda on loopback for the lifetime of a ``with`` block.

    Args:
        config: the simulated robot.
        venv: the robot side's environment (:func:`ensure_robot_sim_venv` creates it).
        workdir: where the arm's MJCF and the server's log go (default: a temporary folder).

    Attributes:
        log_path: the server's output (stdout and stderr), read to know when it is ready.
        process: the server process while it runs.
    """

    host = "127.0.0.1"

    def __init__(self, config: RobotSimConfig = RobotSimConfig(), venv: Path = DEFAULT_VENV,
                 workdir: Path | None = None) -> None:
        self.config = config
        self.venv = Path(venv)
        self._tempdir = None if workdir is not None else tempfile.TemporaryDirectory(prefix="gps-robot-sim-")
        self.workdir = Path(workdir if workdir is not None else self._tempdir.name)
        self.log_path = self.workdir / "franka_sim.log"
        self.process: subprocess.Popen | None = None

    def command(self) -> list[str]:
        """The server's command line."""
        config = self.config
        return [str(robot_sim_program(self.venv)), "--no-gripper",
                "--enforce-motion-limits" if config.enforce_motion_limits else "--no-enforce-motion-limits",
                "--enforce-comm-constraints" if config.enforce_comm_constraints else "--no-enforce-comm-constraints"]

    def start(self) -> "FrankaSimServer":
        """Write the arm's model, start the server and wait until it accepts clients.

        Raises:
            RobotSimUnavailable: no environment, the port is taken, or the server exits or stays
                silent past ``start_timeout`` (its last log line says why).
        """
        program = robot_sim_program(self.venv)
        if not program.is_file():
            raise RobotSimUnavailable(f"no robot simulator at {program}; create it with 'make robot-sim-venv'")
        if port_in_use(COMMAND_PORT, self.host):
            raise RobotSimUnavailable(f"port {COMMAND_PORT} on {self.host} is taken: another robot server runs")
        model = write_sim_robot_model(self.workdir, self.config.arm)
        env = dict(os.environ, FR3_MJCF=str(model.mjcf), PYTHONUNBUFFERED="1")
        env.pop("PYTHONPATH", None)  # the robot side's own packages only
        with open(self.log_path, "wb") as log:
            self.process = subprocess.Popen(self.command(), stdout=log, stderr=subprocess.STDOUT, env=env,
                                            stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + self.config.start_timeout
        while READY_LINE not in self.log():
            if self.process.poll() is not None:
                last = self.log_tail()
                self.process = None
                raise RobotSimUnavailable(f"the robot simulator exited at start: {last}")
            if time.monotonic() > deadline:
                self.stop()
                raise RobotSimUnavailable(f"the robot simulator did not start within {self.config.start_timeout:g} s")
            time.sleep(0.1)
        return self

    def log(self) -> str:
        """The server's output so far."""
        return self.log_path.read_text(errors="replace") if self.log_path.is_file() else ""

    def log_tail(self) -> str:
        """The server's last line of output."""
        lines = self.log().strip().splitlines()
        return lines[-1] if lines else "(no output)"

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the server by its process id: SIGINT (its Ctrl+C), then SIGKILL after ``timeout`` s."""
        process, self.process = self.process, None
        if process is None or process.poll() is not None:
            return
        for number, wait in ((signal.SIGINT, timeout), (signal.SIGKILL, timeout)):
            try:
                os.killpg(process.pid, number)
            except ProcessLookupError:
                return
            try:
                process.wait(wait)
                return
            except subprocess.TimeoutExpired:
                continue

    def __enter__(self) -> "FrankaSimServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        if self._tempdir is not None:
            self._tempdir.cleanup()


def main(argv: list[str] | None = None) -> int:
    """Create the robot side's environment and serve the Panda on loopback until Ctrl+C."""
    parser = argparse.ArgumentParser(prog="python -m agents.franka.robot_sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--venv", type=Path, default=DEFAULT_VENV, help="the robot side's environment")
    parser.add_argument("--create-only", action="store_true", help="create the environment and exit")
    parser.add_argument("--no-enforce-motion-limits", action="store_true",
                        help="log limit violations instead of aborting the motion")
    args = parser.parse_args(argv)
    try:
        program = ensure_robot_sim_venv(args.venv)
        if args.create_only:
            print(f"robot simulator ready: {program}")
            return 0
        config = RobotSimConfig(enforce_motion_limits=not args.no_enforce_motion_limits)
        with FrankaSimServer(config, args.venv) as server:
            print(f"franka-sim serves the Panda on {server.host} (log: {server.log_path}); Ctrl+C stops it",
                  flush=True)
            while server.process is not None and server.process.poll() is None:
                time.sleep(0.5)
            print(f"the robot simulator stopped: {server.log_tail()}", file=sys.stderr)
            return 1
    except RobotSimUnavailable as error:
        print(f"robot-sim: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
