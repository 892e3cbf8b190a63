"""The error raised when trajectory optimisation cannot produce a controller."""

from gps.errors import RunError


class TrajOptError(RunError, ValueError):
    """Trajectory optimisation failed: non-finite inputs or no positive-definite Q_uu at any allowed η."""
