"""Errors raised by simulated agents."""

from gps.errors import RunError


class SimulationError(RunError, RuntimeError):
    """The simulator blew up (NaN or runaway accelerations) during a rollout."""
