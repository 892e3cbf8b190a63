"""gps: guided policy search for robot arms.

The algorithms live here and never import a simulator; simulators and robots
live in the sibling package ``agents``.
"""

__version__ = "0.1.0"
