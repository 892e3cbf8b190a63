"""The Franka Panda: MuJoCo scene, pinocchio kinematics, and one module per task (reach)."""

from agents.rendering import select_gl_backend

select_gl_backend()  # before anything imports dm_control

from agents.panda.conditions import ReachCondition, default_reach_conditions, default_test_conditions  # noqa: E402
from agents.panda.reach import PandaReachAgent, PandaReachConfig  # noqa: E402

__all__ = [
    "PandaReachAgent",
    "PandaReachConfig",
    "ReachCondition",
    "default_reach_conditions",
    "default_test_conditions",
]
