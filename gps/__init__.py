"""gps: guided policy search for robot arms.

The algorithms live here and never import a simulator; simulators and robots
live in the sibling package ``agents``.
"""

__version__ = "0.1.0"


def __getattr__(name: str):
    """``gps.load_run`` (:mod:`gps.api`), imported on first use so that ``import gps`` stays light."""
    if name in ("load_run", "TrainedRun"):
        from gps import api

        return getattr(api, name)
    raise AttributeError(f"module 'gps' has no attribute {name!r}")
