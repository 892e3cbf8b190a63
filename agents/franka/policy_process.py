"""The deployed policy in a process of its own, so that the 1 kHz loop never waits for it.

pylibfranka's ``readOnce`` blocks for most of each 1 ms cycle while holding Python's GIL, so a
policy on a thread of the loop's process only runs in the gaps between cycles: an action that
takes 0.05 ms alone then takes milliseconds. In its own process it runs at once; the loop posts
(t, x) through a pipe and polls for the action without blocking, and a stalled or dead policy is
noticed instead of stopping the loop.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class RunPolicy:
    """Builds a run's global policy, noiseless, as ``act(t, x, condition) -> u`` (N·m), in the policy
    process.

    A vision policy sees the camera image a simulated camera takes of the task's scene with the arm
    at the measured joint angles (x's ``joint_pos``) and the condition's target: the image the
    policy was trained on, rendered as the rollouts render it.

    Args:
        run_dir: the run folder.
        iteration: its checkpoint.
        conditions: the task's conditions the deployment uses (``train`` or ``test``), whose scenes a
            vision policy's images show.
    """

    run_dir: Path
    iteration: int
    conditions: str = "train"

    def __call__(self) -> Callable[[int, np.ndarray, int], np.ndarray]:
        from gps.api import load_run
        from gps.evaluation import trained_policy

        run = load_run(self.run_dir, self.iteration)
        task = run.config.task.build(conditions=self.conditions)
        policy = trained_policy(run.folder, run.config, run.iteration, task)
        noise = np.zeros(task.agent.dU)
        camera = task.config.agent.camera if policy.policy.uses_images else None
        joints = task.layout["joint_pos"]

        def act(t: int, x: np.ndarray, condition: int) -> np.ndarray:
            if camera is None:
                return policy.act(t, x, noise)
            image = task.agent.render(condition, x[joints], camera.height, camera.width, camera.camera)
            return policy.act(t, x, noise, observation={"image": np.ascontiguousarray(image.transpose(2, 0, 1))})

        act(0, task.agent.initial_state(0), 0)  # the first call pays for lazy initialisation
        return act


def _serve(connection, build_act: Callable) -> None:
    """The policy process: build the policy, say so, then answer (t, x, condition) with (t, u, seconds)."""
    import torch

    torch.set_num_threads(1)  # one small network; the robot's loop needs the other core
    try:
        act = build_act()
    except Exception as error:
        connection.send(("failed", f"{type(error).__name__}: {error}"))
        return
    connection.send(("ready", None))
    while True:
        try:
            request = connection.recv()
        except EOFError:
            return
        if request is None:
            return
        t, x, condition = request
        start = time.perf_counter()
        try:
            action = np.asarray(act(t, x, condition), dtype=np.float64)
        except Exception as error:  # handed to the loop, which stops the robot and reports it
            connection.send((t, f"{type(error).__name__}: {error}", 0.0))
            continue
        connection.send((t, action, time.perf_counter() - start))


class PolicyFailed(Exception):
    """The policy raised, or its process died (the message says which)."""


class PolicyProcess:
    """A policy served by a child process: :meth:`request` posts (t, x, condition), :meth:`poll`
    returns the action once it has arrived.

    Args:
        build_act: a picklable callable, run in the child, that returns ``act(t, x, condition) -> u``.
        start_timeout: seconds to wait for the child to build the policy.

    Raises:
        PolicyFailed: the child could not build the policy or did not answer in time.
    """

    def __init__(self, build_act: Callable, start_timeout: float = 120.0) -> None:
        context = multiprocessing.get_context("spawn")  # no fork of a process holding a robot connection
        self._connection, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, build_act), name="gps-deploy-policy", daemon=True)
        self._process.start()
        child.close()
        self.seconds: list[float] = []  # how long each action took in the child, s
        if not self._connection.poll(start_timeout):
            self.close()
            raise PolicyFailed(f"the policy process did not start within {start_timeout:g} s")
        status, message = self._receive()
        if status != "ready":
            self.close()
            raise PolicyFailed(f"the policy could not be built: {message}")

    def _receive(self):
        try:
            return self._connection.recv()
        except (EOFError, OSError):
            raise PolicyFailed("the policy process died") from None

    def request(self, t: int, x: np.ndarray, condition: int = 0) -> None:
        try:
            self._connection.send((t, np.asarray(x, dtype=np.float64), int(condition)))
        except (BrokenPipeError, OSError):
            raise PolicyFailed("the policy process died") from None

    def poll(self) -> tuple[int, np.ndarray] | None:
        """(t, u) of the next answer, or None while it is being computed.

        Raises:
            PolicyFailed: the policy raised (its message) or the process died.
        """
        try:
            ready = self._connection.poll()
        except (EOFError, OSError):
            raise PolicyFailed("the policy process died") from None
        if not ready:
            return None
        t, action, seconds = self._receive()
        if isinstance(action, str):
            raise PolicyFailed(f"the policy failed at step {t}: {action}")
        self.seconds.append(seconds)
        return t, action

    def drain(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the answer to an outstanding request and drop it (a condition
        that ended while its action was being computed must not hand it to the next); whether it came."""
        try:
            if not self._connection.poll(timeout):
                return False
        except (EOFError, OSError):
            return False
        try:
            self._receive()
        except PolicyFailed:
            return False
        return True

    def close(self, timeout: float = 2.0) -> None:
        """Ask the child to end, and end it if it does not (a stalled policy) within ``timeout`` s."""
        try:
            self._connection.send(None)
        except (BrokenPipeError, OSError):
            pass
        self._process.join(timeout)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout)
        self._connection.close()

    def __enter__(self) -> "PolicyProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
