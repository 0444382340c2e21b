"""The page's generated panels: the ring scatter and the PushT replay (inline SVG, built from
the blessed figure data), the wall-clock table, objectives and reading pointers."""

from __future__ import annotations

import math

from markupsafe import Markup, escape

from site_render.prose import format_value

RING_SIZE = 460       # viewBox side, px
RING_EXTENT = 1.5     # world units from the centre to an edge
SECTORS = 8
CLOUDS = (("target", "target (training data)"), ("regression", "regression (MSE)"),
          ("diffusion", "diffusion samples"))


def _n(value: float, digits: int = 1) -> str:
    """A compact SVG number: fixed digits, no trailing zeros, no '-0'."""
    text = f"{value:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _ring_xy(x: float, y: float) -> tuple[str, str]:
    scale = RING_SIZE / (2 * RING_EXTENT)
    return _n(RING_SIZE / 2 + x * scale), _n(RING_SIZE / 2 - y * scale)


def _circles(points: list[list[float]], r: float = 2.2) -> str:
    out = []
    for x, y in points:
        cx, cy = _ring_xy(x, y)
        out.append(f'<circle cx="{cx}" cy="{cy}" r="{r}"/>')
    return "".join(out)


def _ring_frame() -> str:
    """Eight sector spokes, the unit-ring guide and the centre dot."""
    c = RING_SIZE / 2
    scale = RING_SIZE / (2 * RING_EXTENT)
    parts = [f'<rect class="ring-bg" width="{RING_SIZE}" height="{RING_SIZE}"/>']
    for k in range(SECTORS):  # ring_stats' sector edges sit at multiples of 45 degrees
        a = 2 * math.pi * k / SECTORS
        x, y = _ring_xy(RING_EXTENT * math.cos(a), RING_EXTENT * math.sin(a))
        parts.append(f'<line class="spoke" x1="{_n(c)}" y1="{_n(c)}" x2="{x}" y2="{y}"/>')
    parts.append(f'<circle class="unit-ring" cx="{_n(c)}" cy="{_n(c)}" r="{_n(scale)}"/>')
    parts.append(f'<circle class="centre" cx="{_n(c)}" cy="{_n(c)}" r="3"/>')
    return "".join(parts)


def _stats_line(stats: dict) -> str:
    return (f"{stats['modes_covered']}/{SECTORS} sectors, mean radius "
            f"{format_value(stats['mean_radius'], 'f2')}, {format_value(stats['ring_hit'], 'pct')}"
            " on the ring")


def ring_panel(ring: dict) -> Markup:
    """Small multiples, one per step count (all visible without JavaScript); with JavaScript
    a 2 / 10 / 100 control shows one of them at full size."""
    steps = list(ring["config"]["steps"])
    shared = (f'<svg class="defs" width="0" height="0" aria-hidden="true"><defs>'
              f'<g id="ring-target-pts" class="cloud target">'
              f'{_circles(ring["target"]["points"])}</g>'
              f'<g id="ring-regression-pts" class="cloud regression">'
              f'{_circles(ring["regression"]["points"])}</g></defs></svg>')
    frame = _ring_frame()
    views = []
    for k in steps:
        run = ring["diffusion"][f"steps_{k}"]
        label = f"{k} denoising steps"
        views.append(
            f'<figure class="ring-view" data-steps="{k}">'
            f'<svg viewBox="0 0 {RING_SIZE} {RING_SIZE}" role="img" aria-label="{escape(label)}: '
            f'{len(run["points"])} diffusion samples over the ring">'
            f'{frame}<use href="#ring-target-pts"/>'
            f'<g class="cloud diffusion" data-steps="{k}">{_circles(run["points"])}</g>'
            f'<use href="#ring-regression-pts"/></svg>'
            f'<figcaption><b>{escape(label)}</b><br><span class="swatch diffusion"></span> '
            f'diffusion: {escape(_stats_line(run))}</figcaption></figure>')
    control = "".join(
        f'<button type="button" data-steps-button="{k}" aria-pressed="false">{k}</button>'
        for k in steps)
    kept, total = len(ring["target"]["points"]), ring["target"]["n_samples"]
    legend = "".join(f'<li><span class="swatch {key}"></span> {escape(text)}</li>'
                     for key, text in CLOUDS)
    regress = ring["regression"]
    return Markup(
        f'<figure class="panel ring-panel" data-ring data-default="{steps[-1]}">'
        f'<div class="steps-control needs-js" role="group" aria-label="denoising steps">'
        f'denoising steps: {control}</div>{shared}'
        f'<div class="ring-views">{"".join(views)}</div>'
        f'<ul class="legend">{legend}</ul>'
        f'<figcaption>The ring: {kept} of {total} real samples per cloud, drawn by the reference '
        f'code at seed {ring["provenance"]["seed"]}; the numbers use all {total}. '
        f'<span class="swatch regression"></span> regression (any step count): '
        f'{escape(_stats_line(regress))}. Spokes mark the {SECTORS} sectors '
        f'<code>ring_stats</code> counts; the dashed circle is the unit ring.</figcaption>'
        f'</figure>')


# ---------------------------------------------------------------- PushT
def _t_outline(bar: list[float], stem: list[float]) -> str:
    """The T as one polygon in the block frame (bar on top of a centred stem)."""
    bx, by, bw, bh = bar
    sx, sy, sw, sh = stem
    if abs((sy + sh) - (by - bh)) > 1e-6 or abs(sx - bx) > 1e-6:
        # Not the usual T: two rectangles still show the shape, the seam aside.
        return " ".join(f"M{_n(cx - w, 4)} {_n(cy - h, 4)}h{_n(2 * w, 4)}v{_n(2 * h, 4)}"
                        f"h{_n(-2 * w, 4)}z" for cx, cy, w, h in (bar, stem))
    pts = [(bx - bw, by + bh), (bx + bw, by + bh), (bx + bw, by - bh), (sx + sw, sy + sh),
           (sx + sw, sy - sh), (sx - sw, sy - sh), (sx - sw, sy + sh), (bx - bw, by - bh)]
    return "M" + "L".join(f"{_n(x, 4)} {_n(y, 4)}" for x, y in pts) + "z"


def _unwrap(angles: list[float]) -> list[float]:
    """Continuous yaw: poses are wrapped to [-pi, pi), an animation must not spin at the seam."""
    out = angles[:1]
    for a in angles[1:]:
        d = (a - out[-1] + math.pi) % (2 * math.pi) - math.pi
        out.append(out[-1] + d)
    return out


def _pose_transform(x: float, y: float, yaw: float) -> str:
    return f"translate({_n(x, 4)} {_n(y, 4)}) rotate({_n(math.degrees(yaw), 2)})"


def _rollout_svg(rollout: dict, geometry: dict, frames_total: int, label: str) -> str:
    hz = geometry["control_hz"]
    block, pusher, target = rollout["block"], rollout["pusher"], rollout["target"]
    pad = frames_total - len(block)  # hold the last pose so both replays loop in step
    block = block + [block[-1]] * pad
    pusher = pusher + [pusher[-1]] * pad
    yaws = _unwrap([b[2] for b in block])
    dur = f"{_n((frames_total - 1) / hz, 1)}s"
    shape = _t_outline(geometry["bar"], geometry["stem"])
    half, wall = geometry["table"], geometry["wall"]
    trail = " ".join(f"{_n(x, 4)},{_n(y, 4)}" for x, y in rollout["pusher"])
    moves = ";".join(f"{_n(b[0], 4)} {_n(b[1], 4)}" for b in block)
    turns = ";".join(_n(math.degrees(a), 2) for a in yaws)
    pushes = ";".join(f"{_n(x, 4)} {_n(y, 4)}" for x, y in pusher)
    first, last = rollout["block"][0], rollout["block"][-1]
    radius = geometry["pusher_radius"]
    px, py = rollout["pusher"][-1]
    return (
        f'<svg class="pusht" viewBox="{_n(-half, 3)} {_n(-half, 3)} {_n(2 * half, 3)} '
        f'{_n(2 * half + 0.03, 3)}" role="img" aria-label="{escape(label)}">'
        f'<rect class="walls" x="{_n(-half, 3)}" y="{_n(-half, 3)}" width="{_n(2 * half, 3)}" '
        f'height="{_n(2 * half, 3)}"/>'
        f'<rect class="table" x="{_n(-wall, 3)}" y="{_n(-wall, 3)}" width="{_n(2 * wall, 3)}" '
        f'height="{_n(2 * wall, 3)}"/>'
        f'<g transform="scale(1 -1)">'  # world y points up
        f'<path class="target" transform="{_pose_transform(*target[0])}" d="{shape}"/>'
        f'<g class="poster"><polyline class="trail" points="{trail}"/>'
        f'<path class="start" transform="{_pose_transform(*first)}" d="{shape}"/>'
        f'<path class="final" transform="{_pose_transform(*last)}" d="{shape}"/>'
        f'<circle class="pusher-final" r="{_n(radius, 4)}" '
        f'transform="translate({_n(px, 4)} {_n(py, 4)})"/></g>'
        f'<g class="anim"><g class="block">'
        f'<animateTransform attributeName="transform" type="translate" dur="{dur}" '
        f'repeatCount="indefinite" values="{moves}"/>'
        f'<animateTransform attributeName="transform" type="rotate" additive="sum" dur="{dur}" '
        f'repeatCount="indefinite" values="{turns}"/><path d="{shape}"/></g>'
        f'<circle class="pusher" r="{_n(radius, 4)}">'
        f'<animateTransform attributeName="transform" type="translate" dur="{dur}" '
        f'repeatCount="indefinite" values="{pushes}"/></circle></g></g>'
        f'<rect class="clock-track" x="{_n(-half, 3)}" y="{_n(half + 0.012, 3)}" '
        f'width="{_n(2 * half, 3)}" height="0.01"/>'
        f'<rect class="clock anim" x="{_n(-half, 3)}" y="{_n(half + 0.012, 3)}" width="0" '
        f'height="0.01"><animate attributeName="width" dur="{dur}" repeatCount="indefinite" '
        f'values="0;{_n(2 * half, 3)}"/></rect></svg>')


def pusht_panel(pusht: dict) -> Markup:
    geometry, policies = pusht["geometry"], pusht["policies"]
    hz = geometry["control_hz"]
    frames_total = max(len(p["rollout"]["block"]) for p in policies.values()) + hz  # + 1 s hold
    shown = pusht["shown_episode"]
    cards = []
    titles = {"full": "the full step budget", "few_steps": "--break few_steps"}
    for key in ("full", "few_steps"):
        policy = policies[key]
        rollout = policy["rollout"]
        steps = rollout["control_steps"]
        outcome = (f"solved in {steps} control steps" if rollout["success"] else
                   f"not solved in {steps} control steps; the block ends "
                   f"{format_value(rollout['final_pos_err'] * 100, 'f1')} cm and "
                   f"{format_value(rollout['final_yaw_err'], 'f2')} rad from the target")
        label = f"{policy['denoising_steps']} denoising steps, {titles[key]}"
        cards.append(
            f'<figure class="pusht-view" data-policy="{key}">'
            f'{_rollout_svg(rollout, geometry, frames_total, label)}'
            f'<figcaption><b>{escape(label)}</b><br>This episode: {escape(outcome)}.<br>'
            f'All {policy["episodes"]} held-out episodes: {policy["successes"]} solved, '
            f'{format_value(policy["success_rate"], "pct")} (95{chr(160)}% interval '
            f'{format_value(policy["success_ci95"], "range_pct")}).</figcaption></figure>')
    return Markup(
        f'<figure class="panel pusht-panel"><div class="pusht-views">{"".join(cards)}</div>'
        f'<figcaption>PushT, recorded: held-out episode {shown["episode"]} (seed {shown["seed"]}), '
        f'{escape(shown["rule"])}. Dashed: the target pose; faint outline: the start; the red '
        f'line: the pusher\'s path; the bar under each table is the clock ({hz} control steps per '
        f'second, replayed in real time). The replay is SVG animation, no script; the poster '
        f'under it shows the same run without motion.</figcaption></figure>')


# ---------------------------------------------------------------- small tables
def wallclock_panel(tiers: list[dict], rows: dict[str, object], measure: str) -> Markup:
    body = []
    for tier in tiers:
        row = rows.get(tier["id"])
        if row is not None and row.status == "MEASURED":
            value = f"~{escape(row.minutes)} min (measured)"
            when = f"{escape(row.date)}, commit <code>{escape(row.commit)}</code>"
            status = '<span class="measured">MEASURED</span>'
        else:
            value, when = "not yet measured", f"<code>{escape(measure)} {escape(tier['id'])}</code>"
            status = '<span class="pending">PENDING</span>'
        body.append(f'<tr data-tier="{escape(tier["id"])}"><td>{escape(tier["label"])}</td>'
                    f'<td>{value}</td><td>{status}</td><td>{when}</td></tr>')
    return Markup(
        '<table class="wallclock"><thead><tr><th>hardware tier</th><th>expected wall-clock</th>'
        f'<th>status</th><th>measured on / how to measure</th></tr></thead><tbody>{"".join(body)}'
        '</tbody></table>')


def objectives_panel(objectives: list[dict]) -> Markup:
    items = "".join(f"<li>{escape(o['text'])}</li>" for o in objectives)
    return Markup(f'<ol class="objectives">{items}</ol>')


def reading_panel(reading: dict) -> Markup:
    repo, commit = reading["repo"], reading["commit"]
    items = []
    for p in reading["pointers"]:
        anchor = ""
        if "start" in p:
            anchor = f"#L{p['start']}" + (f"-L{p['end']}" if "end" in p else "")
        lines = (f", lines {p['start']}\u2013{p['end']}" if "end" in p else
                 f", from line {p['start']}" if "start" in p else "")
        url = f"https://github.com/{repo}/blob/{commit}/{p['file']}{anchor}"
        items.append(f'<li><a href="{escape(url)}"><code>{escape(p["what"])}</code></a> in '
                     f'<code>{escape(p["file"])}</code>{escape(lines)}: {escape(p["why"])}.</li>')
    return Markup(f'<p class="reading-source">Chi et al., <code>{escape(repo)}</code> at commit '
                  f'<code>{escape(commit)}</code>:</p><ul class="reading">{"".join(items)}</ul>')
