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


def steps_control(name: str, steps: list[int], default: int, what: str) -> str:
    """A row of radio buttons that picks one of the views that follow it: plain HTML and CSS
    (`:checked ~`), so it works with JavaScript off. The views must be the `.views` sibling
    right after it, one child per step count, in the same order."""
    parts = []
    for k in steps:
        ident = f"{name}-steps-{k}"
        checked = " checked" if k == default else ""
        parts.append(f'<input type="radio" class="steps-radio" name="{name}-steps" id="{ident}" '
                     f'value="{k}"{checked}><label for="{ident}">{k}</label>')
    return (f'<p class="steps-label" id="{name}-steps-label">{escape(what)}</p>'
            + "".join(parts))


def _nb(text: str) -> str:
    """A value that must not break across lines (a range like 3-19 %)."""
    return f'<span class="nb">{escape(text)}</span>'


def _seeds_label(seeds: list) -> str:
    seeds = [int(s) for s in seeds]
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"seeds {seeds[0]}\u2013{seeds[-1]}"
    return "seeds " + ", ".join(map(str, seeds))


def ring_panel(ring: dict) -> Markup:
    """One view per step count, picked by a 2 / 10 / 100 control that needs no JavaScript."""
    steps = list(ring["config"]["steps"])
    seeds = ring["config"]["seeds"]
    shared = (f'<svg class="defs" width="0" height="0" aria-hidden="true"><defs>'
              f'<g id="ring-target-pts" class="cloud target">'
              f'{_circles(ring["target"]["points"])}</g>'
              f'<g id="ring-regression-pts" class="cloud regression">'
              f'{_circles(ring["regression"]["points"])}</g></defs></svg>')
    frame = _ring_frame()
    views = []
    for k in steps:
        run = ring["diffusion"][f"steps_{k}"]
        spread = ring["across"]["diffusion"][f"steps_{k}"]["ring_hit"]
        label = f"{k} denoising steps"
        views.append(
            f'<figure class="ring-view view" data-steps="{k}">'
            f'<svg viewBox="0 0 {RING_SIZE} {RING_SIZE}" role="img" aria-label="{escape(label)}: '
            f'{len(run["points"])} diffusion samples over the ring">'
            f'{frame}<use href="#ring-target-pts"/>'
            f'<g class="cloud diffusion" data-steps="{k}">{_circles(run["points"])}</g>'
            f'<use href="#ring-regression-pts"/></svg>'
            f'<figcaption><b>{escape(label)}</b><br><span class="swatch diffusion"></span> '
            f'diffusion: {escape(_stats_line(run))} (on the ring at {_seeds_label(seeds)}: '
            f'{_nb(format_value(spread, "range_pct"))})</figcaption></figure>')
    kept, total = len(ring["target"]["points"]), ring["target"]["n_samples"]
    legend = "".join(f'<li><span class="swatch {key}"></span> {escape(text)}</li>'
                     for key, text in CLOUDS)
    regress = ring["regression"]
    return Markup(
        f'<figure class="panel ring-panel" data-ring>'
        f'<div class="switch" role="radiogroup" aria-labelledby="ring-steps-label">'
        f'{steps_control("ring", steps, steps[-1], "Denoising steps:")}{shared}'
        f'<div class="views ring-views">{"".join(views)}</div></div>'
        f'<ul class="legend">{legend}</ul>'
        f'<figcaption>The ring: {kept} of {total} real samples per cloud, drawn by the reference '
        f'code at seed {ring["config"]["picture_seed"]}; the numbers use all {total}. '
        f'<span class="swatch regression"></span> regression (any step count): '
        f'{escape(_stats_line(regress))}. Spokes mark the {SECTORS} sectors '
        f'<code>ring_stats</code> counts; the dashed circle is the unit ring.</figcaption>'
        f'</figure>')


# ---------------------------------------------------------------- standalone pictures
# A run writes these next to its metrics.json (reference/plumbing.py, RunRecord). The page
# styles its inline SVG with page.css; a file opened on its own carries the page's colours.
FILE_STYLE = (
    "text{font:12px sans-serif;fill:#333}.title{font-weight:bold}"
    ".ring-bg{fill:#fbfbf8}.spoke{stroke:#d6d6cf;stroke-width:1}"
    ".unit-ring{fill:none;stroke:#8d8d86;stroke-width:1.2;stroke-dasharray:5 4}.centre{fill:#333}"
    ".target{fill:#9aa0a6;fill-opacity:.55}.diffusion{fill:#1f5fd6;fill-opacity:.8}"
    ".regression{fill:#e8590c;fill-opacity:.85}"
    ".frame{fill:#fbfbf8;stroke:#8d8d86}.grid{stroke:#e3e3dd}"
    ".raw{fill:none;stroke:#1f5fd6;stroke-opacity:.35;stroke-width:1}"
    ".smooth{fill:none;stroke:#1f5fd6;stroke-width:1.8}")
LOSS_WIDTH, LOSS_PANEL = 640, 200  # px: one panel per loss history, stacked
LOSS_LEFT, LOSS_RIGHT, LOSS_TOP, LOSS_BOTTOM = 64, 16, 30, 36


def _svg_file(width: int, height: int, label: str, body: str) -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" '
            f'width="{width}" height="{height}" role="img" aria-label="{escape(label)}">'
            f'<style>{FILE_STYLE}</style>{body}</svg>\n')


def ring_svg(clouds: dict[str, list[list[float]]]) -> str:
    """The ring toy's point clouds (any of CLOUDS' keys: target, regression, diffusion) on
    the page's frame, with a legend, as a standalone SVG file. Drawn in the page's order."""
    shown = [(key, text) for key, text in CLOUDS if key in clouds]
    order = sorted(shown, key=lambda kt: ("target", "diffusion", "regression").index(kt[0]))
    body = [_ring_frame()]
    body += [f'<g class="cloud {key}">{_circles(clouds[key])}</g>' for key, _ in order]
    for row, (key, text) in enumerate(shown):
        y = RING_SIZE + 20 + 20 * row
        body.append(f'<circle class="{key}" cx="16" cy="{y - 4}" r="5"/><text x="28" y="{y}">'
                    f'{escape(text)}: {len(clouds[key])} points</text>')
    height = RING_SIZE + 16 + 20 * len(shown)
    return _svg_file(RING_SIZE, height, "ring toy: training ring and model samples",
                     "".join(body))


def _moving_mean(values: list[float], window: int) -> list[float]:
    """Mean of the last `window` values at each point (fewer at the start)."""
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v - (values[i - window] if i >= window else 0.0)
        out.append(total / min(i + 1, window))
    return out


def _loss_panel(title: str, per: str, values: list[float], top: float) -> str:
    """One loss history on a log scale (linear if a value is <= 0): every value as a faint
    line and, for long noisy histories, their moving mean over 2 % of the run on top."""
    log = min(values) > 0
    scale = math.log10 if log else float
    ys = [scale(v) for v in values]
    lo, hi = min(ys), max(ys)
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    x0, x1 = LOSS_LEFT, LOSS_WIDTH - LOSS_RIGHT
    y0, y1 = top + LOSS_TOP, top + LOSS_PANEL - LOSS_BOTTOM
    n = len(values)

    def xy(i: int, y: float) -> str:
        x = x0 + (x1 - x0) * i / max(1, n - 1)
        return f"{_n(x)},{_n(y1 - (y1 - y0) * (y - lo) / (hi - lo))}"

    parts = [f'<text class="title" x="{x0}" y="{_n(top + 18)}">{escape(title)}, per {escape(per)}'
             f' ({n} values, last {values[-1]:.3g}{", log scale" if log else ""})</text>',
             f'<rect class="frame" x="{x0}" y="{_n(y0)}" width="{x1 - x0}" '
             f'height="{_n(y1 - y0)}"/>']
    for k in range(5):  # five gridlines, labelled with the loss they stand for
        y = lo + (hi - lo) * k / 4
        py = _n(y1 - (y1 - y0) * k / 4)
        value = 10 ** y if log else y
        parts.append(f'<line class="grid" x1="{x0}" y1="{py}" x2="{x1}" y2="{py}"/>'
                     f'<text x="{x0 - 6}" y="{py}" text-anchor="end" dy="4">{value:.3g}</text>')
    for i in sorted({0, (n - 1) // 2, n - 1}):
        x = _n(x0 + (x1 - x0) * i / max(1, n - 1))
        parts.append(f'<text x="{x}" y="{_n(y1 + 16)}" text-anchor="middle">{i + 1}</text>')
    parts.append(f'<text x="{_n((x0 + x1) / 2)}" y="{_n(y1 + 30)}" text-anchor="middle">'
                 f'{escape(per)}</text>')
    parts.append(f'<polyline class="raw" points="{" ".join(xy(i, y) for i, y in enumerate(ys))}"/>')
    if n >= 100:
        smooth = [scale(v) for v in _moving_mean(values, n // 50)]
        parts.append(f'<polyline class="smooth" '
                     f'points="{" ".join(xy(i, y) for i, y in enumerate(smooth))}"/>')
    return "".join(parts)


def loss_curves_svg(curves: list[tuple[str, str, list[float]]]) -> str:
    """Loss histories, one panel each, as a standalone SVG file. `curves`: (title, what one
    value is per, e.g. "iteration" or "epoch", the values), plain floats."""
    empty = [title for title, _, values in curves if not values]
    if empty:
        raise ValueError(f"no loss values to draw for {', '.join(empty)}")
    body = "".join(_loss_panel(title, per, list(values), i * LOSS_PANEL)
                   for i, (title, per, values) in enumerate(curves))
    return _svg_file(LOSS_WIDTH, LOSS_PANEL * len(curves), "loss curves", body)


def ring_seeds_panel(ring: dict) -> Markup:
    """Every seed's ring statistics: the evidence behind the toy's claims."""
    steps = list(ring["config"]["steps"])
    head = ("<th>seed</th><th>regression: mean radius</th>"
            f"<th>regression, width {ring['config']['wide_model_dim']}: mean radius</th>"
            "<th>Gaussian blob: on the ring</th>"
            + "".join(f"<th>diffusion, {k} steps: on the ring (sectors)</th>" for k in steps))
    rows = []
    for seed, run in ring["seeds"].items():
        cells = [f"<td>{escape(seed)}</td>",
                 f"<td>{format_value(run['regression']['mean_radius'], 'f2')}</td>",
                 f"<td>{format_value(run['regression_wide']['mean_radius'], 'f2')}</td>",
                 f"<td>{format_value(run['blob']['ring_hit'], 'pct')}</td>"]
        for k in steps:
            d = run["diffusion"][f"steps_{k}"]
            cells.append(f"<td>{format_value(d['ring_hit'], 'pct')} "
                         f"({d['modes_covered']}/{SECTORS})</td>")
        rows.append(f'<tr data-seed="{escape(seed)}">{"".join(cells)}</tr>')
    return Markup(f'<table class="seeds ring-seeds"><thead><tr>{head}</tr></thead>'
                  f'<tbody>{"".join(rows)}</tbody></table>')


def results_panel(pusht: dict) -> Markup:
    """The published chapter's results table: untrained and trained success with 95 % Wilson
    intervals and mean return, per seed and pooled over every held-out episode."""
    full = pusht["config"]["full_steps"]
    episodes = pusht["config"]["eval_episodes"]

    def cells(run: dict) -> str:
        return (f'<td>{run["successes"]}/{run["episodes"]}</td>'
                f'<td>{format_value(run["success_rate"], "pct")} '
                f'<span class="ci">({format_value(run["success_ci95"], "range_pct")})</span></td>'
                f'<td>{format_value(run["mean_return"], "f1")}</td>')
    rows = [f'<tr data-seed="{escape(seed)}"><td>{escape(seed)}</td>{cells(run["untrained"])}'
            f'{cells(run[full])}</tr>' for seed, run in pusht["seeds"].items()]
    pooled = pusht["pooled"]
    rows.append(f'<tr class="pooled" data-seed="pooled"><td>pooled</td>{cells(pooled["untrained"])}'
                f'{cells(pooled[full])}</tr>')
    sub = "<th>solved</th><th>success (95 % interval)</th><th>mean return</th>"
    return Markup(
        '<table class="seeds results"><thead><tr><th rowspan="2">seed</th>'
        '<th colspan="3">untrained denoiser</th><th colspan="3">trained policy</th></tr>'
        f'<tr>{sub}{sub}</tr></thead><tbody>{"".join(rows)}</tbody>'
        f'<caption>PushT at the default configuration, {episodes} held-out episodes per seed '
        f'({_seeds_label(pusht["config"]["seeds"])}); the pooled row counts all '
        f'{pooled[full]["episodes"]} episodes. Return is summed per episode: closer to zero is '
        'better.</caption></table>')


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
    """One recorded replay per step count, all from the same held-out start, picked by the
    same JavaScript-free control as the ring's."""
    geometry, policies = pusht["geometry"], pusht["policies"]
    steps = list(pusht["config"]["steps"])
    hz = geometry["control_hz"]
    keys = [f"steps_{k}" for k in steps]
    frames_total = max(len(policies[k]["rollout"]["block"]) for k in keys) + hz  # + 1 s hold
    shown = pusht["shown_episode"]
    pooled = pusht["pooled"]
    seeds = _seeds_label(pusht["config"]["seeds"])
    cards = []
    for k, key in zip(steps, keys, strict=True):
        policy = policies[key]
        rollout = policy["rollout"]
        n = rollout["control_steps"]
        outcome = (f"solved in {n} control steps" if rollout["success"] else
                   f"not solved in {n} control steps; the block ends "
                   f"{format_value(rollout['final_pos_err'] * 100, 'f1')} cm and "
                   f"{format_value(rollout['final_yaw_err'], 'f2')} rad from the target")
        label = f"{k} denoising steps (trained and sampled with {k})"
        cards.append(
            f'<figure class="pusht-view view" data-steps="{k}" data-policy="{key}">'
            f'{_rollout_svg(rollout, geometry, frames_total, label)}'
            f'<figcaption><b>{escape(label)}</b><br>This episode: {escape(outcome)}.<br>'
            f'All {policy["episodes"]} held-out episodes at seed {shown["run_seed"]}: '
            f'{policy["successes"]} solved, {format_value(policy["success_rate"], "pct")} '
            f'(95{chr(160)}% interval {_nb(format_value(policy["success_ci95"], "range_pct"))});'
            f' {seeds} pooled: {format_value(pooled[key]["success_rate"], "pct")} of '
            f'{pooled[key]["episodes"]} (interval '
            f'{_nb(format_value(pooled[key]["success_ci95"], "range_pct"))}).</figcaption>'
            '</figure>')
    return Markup(
        f'<figure class="panel pusht-panel">'
        f'<div class="switch" role="radiogroup" aria-labelledby="pusht-steps-label">'
        f'{steps_control("pusht", steps, steps[-1], "Denoising steps:")}'
        f'<div class="views pusht-views">{"".join(cards)}</div></div>'
        f'<figcaption>PushT, recorded: held-out episode {shown["episode"]} (seed {shown["seed"]}), '
        f'{escape(shown["rule"])}. Dashed: the target pose; faint outline: the start; the red '
        f'line: the pusher\'s path; the bar under the table is the clock ({hz} control steps per '
        f'second, replayed in real time). The replay is SVG animation, no script; the poster '
        f'under it shows the same run without motion.</figcaption></figure>')


# ---------------------------------------------------------------- small tables
def wallclock_panel(tiers: list[dict], rows: dict[str, object], measure: str) -> Markup:
    """What a learner needs: how long the default run takes where it was measured. Tiers not
    measured yet, commits and how to measure are in the colophon (wallclock_ledger)."""
    body = []
    for tier in tiers:
        row = rows.get(tier["id"])
        if row is not None and row.status == "MEASURED":
            body.append(f'<tr data-tier="{escape(tier["id"])}"><td>{escape(tier["label"])}</td>'
                        f'<td>~{escape(row.minutes)} min</td></tr>')
    if not body:
        return Markup('<p class="wallclock-none">The default run has not been timed on any '
                      'kind of machine yet.</p>')
    return Markup(
        '<table class="wallclock"><thead><tr><th>machine</th><th>expected wall-clock of '
        f'<code>make run</code></th></tr></thead><tbody>{"".join(body)}</tbody></table>')


def wallclock_ledger(tiers: list[dict], rows: dict[str, object], measure: str) -> Markup:
    """The colophon's view: every tier, measured or not, with where and how."""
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
        '<table class="wallclock-ledger"><thead><tr><th>hardware tier</th><th>wall-clock</th>'
        f'<th>status</th><th>measured on / how to measure</th></tr></thead><tbody>'
        f'{"".join(body)}</tbody></table>')


def prerequisites_panel(prerequisites: list[dict]) -> Markup:
    if not prerequisites:
        return Markup("")
    items = "".join(f'<li><a href="{escape(p["href"])}">Chapter {escape(p["number"])}</a>: '
                    f'{escape(p["why"])}</li>' for p in prerequisites)
    return Markup(f'<aside class="prerequisites"><p><b>Before this chapter</b></p>'
                  f'<ul>{items}</ul></aside>')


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
