"""PushT as a Gymnasium environment, registered as ``z2r/PushT-v0``.

    import gymnasium as gym
    env = gym.make("reference.pusht.gym_env:z2r/PushT-v0")   # imports this module, then makes it
    obs, info = env.reset(seed=0)                   # the same episode as PushTEnv().reset(0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

A thin adapter over ``PushTEnv``, whose own API (``reset(seed) -> obs``, ``step -> (obs, reward,
done, info)``) the reference program uses and keeps. Success ends an episode as *terminated*;
running out of control steps as *truncated*. ``info["is_success"]`` is the key lerobot-eval reads.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from reference.pusht.env import PushTEnv

ENV_ID = "z2r/PushT-v0"
# The arena's walls stand at +-0.41 m (pusht.xml); 0.5 leaves room for soft-contact
# penetration, so a position never falls outside the declared box.
POSITION_BOUND = 0.5


class PushTGymEnv(gymnasium.Env):
    """``PushTEnv`` behind Gymnasium's API (no rendering: the page draws recorded poses)."""

    metadata = {"render_modes": [], "render_fps": PushTEnv.CONTROL_HZ}

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise ValueError(f"PushTGymEnv draws nothing: render_mode must be None, "
                             f"not {render_mode!r}")
        self.render_mode = None
        self._env = PushTEnv()
        # obs = [pusher x, y, block x, y, sin, cos, target x, y, sin, cos]
        p, u = POSITION_BOUND, 1.0
        low = np.array([-p, -p, -p, -p, -u, -u, -p, -p, -u, -u], dtype=np.float32)
        self.observation_space = spaces.Box(low=low, high=-low, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(PushTEnv.ACT_DIM,), dtype=np.float32)

    @property
    def pusht(self) -> PushTEnv:
        """The wrapped env (poses, errors)."""
        return self._env

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # An explicit seed picks PushTEnv's episode of that seed; without one, the next episode
        # seed comes from Gymnasium's generator (itself seeded by the last explicit seed).
        episode = seed if seed is not None else int(self.np_random.integers(2**31))
        obs = self._env.reset(episode)
        pos_err, ang_err = self._env.errors()
        info = {"episode_seed": episode, "pos_err": pos_err, "ang_err": ang_err,
                "is_success": False}
        return obs, info

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, done, info = self._env.step(action)
        terminated = bool(info["success"])
        truncated = bool(done and not terminated)
        return obs, reward, terminated, truncated, {**info, "is_success": terminated}


def register() -> None:
    """Register ``z2r/PushT-v0`` (once; importing this module does it)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=PushTGymEnv,
                           max_episode_steps=PushTEnv.MAX_STEPS)


register()
