"""The PushT task: MuJoCo env, scripted expert, LeRobot demo writer (``demos``, lazy)."""

from reference.pusht.env import PushTEnv
from reference.pusht.expert import expert_action

__all__ = ["PushTEnv", "expert_action"]
