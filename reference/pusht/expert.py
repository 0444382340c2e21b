"""Scripted PushT expert: a stateless feedback controller on the observation.

Every call recomputes the plan from the observation alone, so a policy that clones the
expert sees everything the expert used.

The plan, in the block frame:
1. Push direction ``u``: toward the target, bent toward a canonical "turn" push (along
   the bar axis, which pushes the stem sideways) in proportion to the yaw error, so the
   direction stays defined when only the yaw is wrong.
2. Lateral offset ``s`` of the push line from the block origin (the centre of friction):
   a push at offset ``s`` turns the block by about ``-s / r_g^2`` radians per metre
   travelled (quasi-static, damped sliding), so ``s`` is set from the ratio of yaw error
   to position error and clamped to the block's silhouette.
3. Contact: where the push line first meets the T (grown by the pusher radius); the
   staging point sits a little behind it.
4. Motion: in the push channel behind the contact, advance along ``u`` while tracking the
   lateral offset, slowing near the goal and stopping inside half the tolerance; otherwise
   travel to the staging point, straight if the way is clear and around the block's
   outline if not.

Tuning was measured, not guessed: 100 % success on seeds 0-999; slower pushes and no
speed jumps on entering the push channel roughly doubled the success of a single-step
diffusion policy cloned from 100 demos.
"""

from __future__ import annotations

import math

import numpy as np

from reference.pusht.env import BAR, PUSHER_RADIUS, STEM

# The two boxes grown by the pusher radius: (xmin, xmax, ymin, ymax), block frame.
_R = PUSHER_RADIUS
_GROWN = tuple(
    (cx - hx - _R, cx + hx + _R, cy - hy - _R, cy + hy + _R) for cx, cy, hx, hy in (BAR, STEM)
)
_CORNERS = tuple(
    (cx + sx * hx, cy + sy * hy)
    for cx, cy, hx, hy in (BAR, STEM)
    for sx in (-1, 1)
    for sy in (-1, 1)
)
# A point inside both grown boxes: the grown T is star-shaped around it, so the ray from
# it through any outside point leaves the T once; the detour orbits this point.
_HUB = (0.0, 0.02)
_RG2 = 0.00537  # polar radius of gyration squared of the T (m^2), from its inertia

# A contact is usable if the push meets its face within this angle of the normal (the
# pusher's friction, 1.2 in pusht.xml, holds up to 50 deg) and this far from a convex
# corner, where the pusher would slip off.
_GOOD_COS = math.cos(math.radians(55))
_CORNER_MARGIN = 0.008
LATERAL_STEP = 0.004  # candidate push lines are this far apart
REACH_WEIGHT = 0.15  # m of lateral-offset error worth 1 m of pusher travel
TURN_BIAS = 0.05  # m of virtual position error per radian of yaw error
TURN_GAIN = 2.0  # turn this many times faster than needed to finish both errors together
SIDE_MARGIN = 0.012  # keep the push line this far inside the block's silhouette
STAGE_BACK = 0.03  # staging point distance behind the contact (m)
CHANNEL_HALF_WIDTH = 0.02
CLEARANCE = 0.02  # detour distance from the grown T (m)
PUSH_SPEED = 0.2  # m/s at large errors (faster pushes made cloned policies markedly worse)
# Below SLOW_ERROR (combined error, m) the push slows toward PUSH_MIN: commands much
# under ~0.07 m/s cannot overcome the block's friction through the soft actuator, so a
# purely proportional slow-down crawls for 100+ steps just outside the tolerance.
SLOW_ERROR = 0.05
PUSH_MIN = 0.1
ANGLE_WEIGHT = 0.1  # m per radian in the combined error (the tolerances' ratio, roughly)
STOP_POS, STOP_ANG = 0.01, 0.06  # inside both: stop pushing and let the hold count run
TRAVEL_SPEED = 0.5
TRAVEL_GAIN = 4.0  # 1/s
LATERAL_GAIN = 5.0  # 1/s


def _entry(px: float, py: float, dx: float, dy: float) -> float:
    """Smallest line parameter t where p + t d enters the grown T (inf if it misses)."""
    return _entry_face(px, py, dx, dy)[0]


def _entry_face(px: float, py: float, dx: float, dy: float) -> tuple[float, bool]:
    """Entry parameter into the grown T along p + t d, and whether the entry is a good
    contact: on a face met head-on (within ``_GOOD_COS``) and not near a convex corner,
    where the pusher would slip off."""
    best, good = math.inf, False
    for k, (xmin, xmax, ymin, ymax) in enumerate(_GROWN):
        t_in, t_out, axis = -math.inf, math.inf, -1
        for ax, (p, d, lo, hi) in enumerate(((px, dx, xmin, xmax), (py, dy, ymin, ymax))):
            if abs(d) < 1e-12:
                if p < lo or p > hi:
                    t_in, t_out = math.inf, -math.inf
                continue
            a, b = (lo - p) / d, (hi - p) / d
            if a > b:
                a, b = b, a
            if a > t_in:
                t_in, axis = a, ax
            t_out = min(t_out, b)
        if t_in <= t_out and t_in < best:
            best = t_in
            cx, cy, hx, hy = (BAR, STEM)[k]
            if axis == 0:  # an x face: the contact slides along y
                y = py + t_in * dy
                good = abs(dx) >= _GOOD_COS and abs(y - cy) <= hy - _CORNER_MARGIN
            else:
                x = px + t_in * dx
                good = abs(dy) >= _GOOD_COS and abs(x - cx) <= hx - _CORNER_MARGIN
    return best, good


def _segment_blocked(ax: float, ay: float, bx: float, by: float, grow: float) -> bool:
    """Whether the segment a->b crosses the grown T inflated by ``grow`` more."""
    dx, dy = bx - ax, by - ay
    for xmin, xmax, ymin, ymax in _GROWN:
        t_in, t_out = 0.0, 1.0
        hit = True
        slabs = ((ax, dx, xmin - grow, xmax + grow), (ay, dy, ymin - grow, ymax + grow))
        for p, d, lo, hi in slabs:
            if abs(d) < 1e-12:
                if p < lo or p > hi:
                    hit = False
                    break
                continue
            a, b = (lo - p) / d, (hi - p) / d
            if a > b:
                a, b = b, a
            t_in, t_out = max(t_in, a), min(t_out, b)
            if t_in > t_out:
                hit = False
                break
        if hit:
            return True
    return False


def _outline_radius(phi: float) -> float:
    """Distance from the hub to the grown T's outline along direction phi."""
    dx, dy = math.cos(phi), math.sin(phi)
    best = 0.0
    for xmin, xmax, ymin, ymax in _GROWN:
        t = math.inf
        for p, d, lo, hi in ((_HUB[0], dx, xmin, xmax), (_HUB[1], dy, ymin, ymax)):
            if d > 1e-12:
                t = min(t, (hi - p) / d)
            elif d < -1e-12:
                t = min(t, (lo - p) / d)
        best = max(best, t)
    return best


def _clip_norm(vx: float, vy: float, limit: float) -> tuple[float, float]:
    n = math.hypot(vx, vy)
    if n > limit:
        return vx * limit / n, vy * limit / n
    return vx, vy


def plan(
    qx: float, qy: float, ex: float, ey: float, dyaw: float, info: dict | None = None
) -> tuple[float, float, str]:
    """Pusher velocity in the block frame and the branch taken ("push", "travel", "detour"),
    from the pusher position q and the pose error (e, dyaw), all in the block frame."""
    # 1. push direction
    wx, wy = ex + TURN_BIAS * dyaw, ey
    wn = math.hypot(wx, wy)
    if wn < 1e-9:
        return 0.0, 0.0, "idle"
    ux, uy = wx / wn, wy / wn
    nx, ny = -uy, ux
    # 2. lateral offset: the wanted one, moved to the nearest line with a good contact
    side = [cx * nx + cy * ny for cx, cy in _CORNERS]
    lo, hi = min(side), max(side)
    want = TURN_GAIN * _RG2 * abs(dyaw) / max(wn, 1e-3)
    s_want = -want if dyaw >= 0.0 else want
    s_want = min(max(s_want, lo + SIDE_MARGIN), hi - SIDE_MARGIN)
    n_lines = int((hi - lo) / LATERAL_STEP)
    s, t_c, best = math.nan, math.inf, math.inf
    for k in range(n_lines + 1):
        s_k = lo + (hi - lo) * k / max(n_lines, 1)
        score = abs(s_k - s_want)
        if score >= best:
            continue
        t_k, good = _entry_face(s_k * nx, s_k * ny, ux, uy)
        if not good:
            continue
        # Prefer contacts near the pusher: without this, two far-apart contacts of nearly
        # equal merit swap as the block turns and the pusher shuttles between them.
        score += REACH_WEIGHT * math.hypot(s_k * nx + t_k * ux - qx, s_k * ny + t_k * uy - qy)
        if score < best:
            s, t_c, best = s_k, t_k, score
    if info is not None:
        info.update(u=(ux, uy), s=s, s_want=s_want, t_c=t_c)
    # 3. contact and staging point
    if not math.isfinite(t_c):  # no head-on face for this direction; wait
        return 0.0, 0.0, "idle"
    tq, sq = qx * ux + qy * uy, qx * nx + qy * ny
    err = math.hypot(ex, ey) + ANGLE_WEIGHT * abs(dyaw)
    # 4a. push channel: behind the contact, near the push line
    if abs(sq - s) < CHANNEL_HALF_WIDTH:
        t_cq = _entry(sq * nx, sq * ny, ux, uy)
        if tq < (t_cq if math.isfinite(t_cq) else t_c) + 0.01:
            if math.hypot(ex, ey) < STOP_POS and abs(dyaw) < STOP_ANG:
                speed = 0.0
            else:
                speed = PUSH_MIN + (PUSH_SPEED - PUSH_MIN) * min(err / SLOW_ERROR, 1.0)
            lat = LATERAL_GAIN * (s - sq)
            return speed * ux + lat * nx, speed * uy + lat * ny, "push"
    # 4b. travel to the staging point
    ax, ay = (t_c - STAGE_BACK) * ux + s * nx, (t_c - STAGE_BACK) * uy + s * ny
    if not _segment_blocked(qx, qy, ax, ay, 0.0):
        vx, vy = _clip_norm(TRAVEL_GAIN * (ax - qx), TRAVEL_GAIN * (ay - qy), TRAVEL_SPEED)
        return vx, vy, "travel"
    # 4c. detour around the outline, toward the staging point's bearing from the hub
    rx, ry = qx - _HUB[0], qy - _HUB[1]
    rho, phi = math.hypot(rx, ry), math.atan2(ry, rx)
    phi_a = math.atan2(ay - _HUB[1], ax - _HUB[0])
    dphi = (phi_a - phi + math.pi) % (2.0 * math.pi) - math.pi
    turn = 1.0 if dphi >= 0.0 else -1.0
    ahead = max(_outline_radius(phi + turn * k * 0.1) for k in range(5))
    rho_want = ahead + CLEARANCE
    # Hold the clearance radially; spend the rest of the speed budget going around, but
    # only once clear of the block (no dragging it along).
    radial = min(max(TRAVEL_GAIN * (rho_want - rho), -TRAVEL_SPEED), TRAVEL_SPEED)
    free = min(max((rho - _outline_radius(phi) - 0.003) / 0.015, 0.0), 1.0)
    tangential = math.sqrt(TRAVEL_SPEED**2 - radial**2) * free * min(abs(dphi) * rho / 0.05, 1.0)
    cr, sr = rx / max(rho, 1e-9), ry / max(rho, 1e-9)
    vx = radial * cr - turn * tangential * sr
    vy = radial * sr + turn * tangential * cr
    return vx, vy, "detour"


def expert_action(
    obs: np.ndarray, rng: np.random.Generator | None = None, noise: float = 0.0
) -> np.ndarray:
    """Pusher velocity command (2,) float32 in [-1, 1] for a PushT observation.

    ``noise`` adds N(0, noise^2) to each action component, drawn from ``rng`` (required
    when noise > 0, so noisy demos stay reproducible).
    """
    o = np.asarray(obs, dtype=np.float64)
    px, py, bx, by, bs, bc, tx, ty, ts, tc = (float(v) for v in o[:10])
    yaw = math.atan2(bs, bc)
    dyaw = (math.atan2(ts, tc) - yaw + math.pi) % (2.0 * math.pi) - math.pi
    c, s = math.cos(yaw), math.sin(yaw)
    # into the block frame
    qx, qy = c * (px - bx) + s * (py - by), -s * (px - bx) + c * (py - by)
    ex, ey = c * (tx - bx) + s * (ty - by), -s * (tx - bx) + c * (ty - by)
    vx, vy, _ = plan(qx, qy, ex, ey, dyaw)
    action = np.array([c * vx - s * vy, s * vx + c * vy], dtype=np.float64)  # 1 unit = 1 m/s
    if noise > 0.0:
        if rng is None:
            raise ValueError("expert_action: noise > 0 needs an rng (numpy Generator)")
        action = action + rng.normal(0.0, noise, size=2)
    return np.clip(action, -1.0, 1.0).astype(np.float32)
