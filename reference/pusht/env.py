"""PushT environment: a pusher pushes a T-shaped block onto a fixed target pose.

The MuJoCo model lives in ``pusht.xml`` next to this file. One ``PushTEnv`` owns one
``MjData``; the compiled ``MjModel`` is shared by all envs in the process (it is
read-only during simulation), so creating 50 envs side by side is cheap.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

XML_PATH = Path(__file__).with_name("pusht.xml")

# T geometry in the block frame (metres), mirrored from pusht.xml: (centre x, centre y,
# half width, half height) of the two boxes. The expert and the page use these.
BAR = (0.0, 0.0425, 0.1, 0.025)
STEM = (0.0, -0.0575, 0.025, 0.075)
PUSHER_RADIUS = 0.015

_MODEL: mujoco.MjModel | None = None


def _model() -> mujoco.MjModel:
    global _MODEL
    if _MODEL is None:
        _MODEL = mujoco.MjModel.from_xml_path(str(XML_PATH))
    return _MODEL


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def distance_to_tee(px: float, py: float, bx: float, by: float, yaw: float) -> float:
    """Euclidean distance from a point to the T outline (0 inside)."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = px - bx, py - by
    lx, ly = c * dx + s * dy, -s * dx + c * dy  # point in the block frame
    best = math.inf
    for cx, cy, hx, hy in (BAR, STEM):
        ox = max(abs(lx - cx) - hx, 0.0)
        oy = max(abs(ly - cy) - hy, 0.0)
        best = min(best, math.hypot(ox, oy))
    return best


class PushTEnv:
    """Top-down planar PushT with a 10-number state observation.

    obs = [pusher x, y, block x, y, sin(yaw), cos(yaw), target x, y, sin, cos].
    action = pusher velocity command (2 floats), clipped to [-1, 1]; one unit is 1 m/s.
    """

    MAX_STEPS = 300
    OBS_DIM = 10
    ACT_DIM = 2
    CONTROL_HZ = 10
    SUBSTEPS = 10  # physics steps of 0.01 s per control step
    TARGET = (0.0, 0.0, 0.0)  # x, y, yaw
    POS_TOL = 0.03
    ANG_TOL = 0.20
    HOLD_STEPS = 5
    SUCCESS_BONUS = 1.0
    BLOCK_RADIUS_RANGE = (0.10, 0.24)
    PUSHER_RANGE = 0.32
    PUSHER_MIN_DIST = 0.13  # from the block centre
    # Also keep the pusher this far from the T's surface at reset: a pusher drawn
    # 0.13 m from the centre can still sit inside the stem (which reaches 0.1475 m
    # with the pusher radius), and an overlap would fling the block on the first step.
    PUSHER_MIN_CLEARANCE = 0.01

    def __init__(self) -> None:
        self.model = _model()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = {
            name: int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])
            for name in ("block_x", "block_y", "block_yaw", "pusher_x", "pusher_y")
        }
        self._bx, self._by = self._qadr["block_x"], self._qadr["block_y"]
        self._byaw = self._qadr["block_yaw"]
        self._px, self._py = self._qadr["pusher_x"], self._qadr["pusher_y"]
        tx, ty, tyaw = self.TARGET
        self._target_obs = np.array([tx, ty, math.sin(tyaw), math.cos(tyaw)], dtype=np.float32)
        self._steps = 0
        self._hold = 0
        self._succeeded = False
        self._done = True

    # ------------------------------------------------------------------ state
    def _obs(self) -> np.ndarray:
        q = self.data.qpos
        yaw = float(q[self._byaw])
        obs = np.empty(self.OBS_DIM, dtype=np.float32)
        obs[0] = q[self._px]
        obs[1] = q[self._py]
        obs[2] = q[self._bx]
        obs[3] = q[self._by]
        obs[4] = math.sin(yaw)
        obs[5] = math.cos(yaw)
        obs[6:] = self._target_obs
        return obs

    def errors(self) -> tuple[float, float]:
        """(position error in m, yaw error in rad wrapped to [0, pi])."""
        q = self.data.qpos
        tx, ty, tyaw = self.TARGET
        pos_err = math.hypot(float(q[self._bx]) - tx, float(q[self._by]) - ty)
        ang_err = abs(wrap_angle(float(q[self._byaw]) - tyaw))
        return pos_err, ang_err

    def poses(self) -> dict[str, tuple[float, ...]]:
        """Current poses: block (x, y, yaw), pusher (x, y), target (x, y, yaw)."""
        q = self.data.qpos
        return {
            "block": (float(q[self._bx]), float(q[self._by]), wrap_angle(float(q[self._byaw]))),
            "pusher": (float(q[self._px]), float(q[self._py])),
            "target": tuple(float(v) for v in self.TARGET),
        }

    # ------------------------------------------------------------------ API
    def reset(self, seed: int) -> np.ndarray:
        """Start the episode that ``seed`` determines and return its first observation."""
        rng = np.random.Generator(np.random.PCG64(seed))
        lo, hi = self.BLOCK_RADIUS_RANGE
        radius = rng.uniform(lo, hi)
        direction = rng.uniform(-math.pi, math.pi)
        yaw = rng.uniform(-math.pi, math.pi)
        tx, ty, _ = self.TARGET
        bx = tx + radius * math.cos(direction)
        by = ty + radius * math.sin(direction)
        while True:
            px, py = rng.uniform(-self.PUSHER_RANGE, self.PUSHER_RANGE, size=2)
            if (
                math.hypot(px - bx, py - by) > self.PUSHER_MIN_DIST
                and distance_to_tee(px, py, bx, by, yaw) > PUSHER_RADIUS + self.PUSHER_MIN_CLEARANCE
            ):
                break
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[self._bx] = bx
        d.qpos[self._by] = by
        d.qpos[self._byaw] = yaw
        d.qpos[self._px] = px
        d.qpos[self._py] = py
        mujoco.mj_forward(self.model, d)
        self._steps = 0
        self._hold = 0
        self._succeeded = False
        self._done = False
        return self._obs()

    def step(self, action) -> tuple[np.ndarray, float, bool, dict]:
        """Apply one pusher velocity command for 0.1 s (10 physics steps)."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.ACT_DIM), -1.0, 1.0)
        d = self.data
        d.ctrl[:] = a
        m = self.model
        for _ in range(self.SUBSTEPS):
            mujoco.mj_step(m, d)
        self._steps += 1
        pos_err, ang_err = self.errors()
        if pos_err < self.POS_TOL and ang_err < self.ANG_TOL:
            self._hold += 1
        else:
            self._hold = 0
        reward = -0.5 * (pos_err / 0.5 + ang_err / math.pi)
        success = self._hold >= self.HOLD_STEPS
        if success and not self._succeeded:
            reward += self.SUCCESS_BONUS  # paid once; the episode ends here
            self._succeeded = True
        # Stepping past the end is allowed (batched evaluation may keep finished envs
        # in lockstep); done stays True and the bonus is never paid twice.
        self._done = self._done or self._succeeded or self._steps >= self.MAX_STEPS
        info = {
            "success": self._succeeded,
            "pos_err": pos_err,
            "ang_err": ang_err,
            "steps": self._steps,
            "hold": self._hold,
        }
        return self._obs(), float(reward), self._done, info
