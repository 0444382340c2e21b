"""`python -m site_render build`: one self-contained index.html from chapter/, the code regions
and the blessed figure data. Never writes the ledger: blessing is a separate, explicit step."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import jinja2
from markupsafe import Markup, escape
from pygments import highlight
from pygments.formatters import HtmlFormatter
from pygments.lexers import get_lexer_by_name
from pygments.util import ClassNotFound

from reference.atomic import write_text_atomic
from site_render import answers, mathfont, panels, prose
from site_render.check import run_checks
from site_render.claims import CLAIM
from site_render.exercises import ExerciseView, load_exercises
from site_render.mathml import to_mathml
from site_render.outcomes import question_line
from site_render.project import (
    ROOT,
    ChapterError,
    current_regions,
    learner_minutes,
    load_chapter,
    load_figure,
    read_ledger,
    read_wallclock,
)
from site_render.regions import SHORT, Region, RegionError

TEMPLATES = Path(__file__).with_name("templates")
FORMATTER = HtmlFormatter(nowrap=True)


class BuildError(Exception):
    """The page cannot be built; the message names file:line."""


@dataclasses.dataclass
class BuildResult:
    path: Path
    warnings: list[str]


def _highlight(code: str, lang: str, _attrs=None) -> str:
    try:
        lexer = get_lexer_by_name(lang or "text")
    except ClassNotFound:
        return ""  # markdown-it escapes the code itself
    return highlight(code, lexer, FORMATTER)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"


def _python(code: str) -> str:
    # stripnl=False: a chunk that starts with blank lines must keep them (folds split regions)
    return highlight(code, get_lexer_by_name("python", stripnl=False), FORMATTER)


def code_panel(rel: str, region: Region, folds: list[answers.Fold] | None = None) -> Markup:
    """A region as a code panel; the lines of each fold (an exercise's answer) sit in a closed
    <details> in place. Every line of the region is in the panel, in order."""
    lines = region.body.splitlines(keepends=True)
    parts, at = [], 0
    for fold in folds or []:
        if fold.first > at:
            parts.append(f'<pre class="hl"><code>{_python("".join(lines[at:fold.first]))}'
                         '</code></pre>')
        first, last = fold.file_lines(region)
        parts.append(
            f'<details class="answer" data-exercise="{escape(fold.exercise)}">'
            f'<summary>Folded: <code>{escape(fold.signature)}</code> is the answer to '
            f'<a href="#exercise-{escape(fold.exercise)}">{escape(fold.exercise)}</a> '
            f'(lines {first}\u2013{last}). Open it once you have solved the exercise.</summary>'
            f'<pre class="hl"><code>{_python("".join(lines[fold.first:fold.last + 1]))}'
            '</code></pre></details>')
        at = fold.last + 1
    if at < len(lines) or not parts:
        parts.append(f'<pre class="hl"><code>{_python("".join(lines[at:]))}</code></pre>')
    body = "".join(parts)
    title = f"{Path(rel).name}#{region.name}"
    return Markup(
        f'<figure class="code-panel" id="code-{escape(region.name)}" '
        f'data-sha256="{region.sha256}">'
        f'<figcaption><span class="code-title">{escape(title)}</span> '
        f'<span class="code-meta">{escape(rel)}, lines {region.first_line}\u2013{region.last_line}'
        f' \u00b7 sha256 <code class="fp" title="{region.sha256}">{region.sha256[:SHORT]}</code>'
        f'</span></figcaption><div class="code-body">{body}</div></figure>')


def outcome_fold(exercises: str, title: str | None) -> str:
    """The opening of a fold of exercises' outcomes: a closed <details> (no script needed)
    whose summary says what it holds and to predict first; ENDFOLD closes it."""
    ids = [e.strip() for e in exercises.split(",")]
    links = " and ".join(f'<a href="#exercise-{escape(e)}">{escape(e)}</a>' for e in ids)
    many = "s" if len(ids) > 1 else ""
    return (f'<details class="outcome" data-exercises="{escape(" ".join(ids))}"><summary>'
            f'<span class="outcome-title">{escape(title or "Measured")}</span> '
            f'<span class="outcome-note">states the outcome of {links}: open it once you have '
            f'committed your prediction{many}</span></summary><div class="outcome-body">\n')


class _Renderer:
    """markdown-it render rules for the chapter's additions; errors carry file:line."""

    def __init__(self, rel: str, figures: dict, regions: dict[str, dict[str, Region]],
                 panel_html: dict[str, Markup],
                 folds: dict[tuple[str, str], list[answers.Fold]] | None = None):
        self.rel, self.figures, self.regions, self.panels = rel, figures, regions, panel_html
        self.folds = folds or {}
        self.mathml: dict[int, str] = {}

    def prepare(self, tokens, region_names, plain_numbers) -> None:
        """Everything that can fail, with exact lines, before any rendering."""
        blocking = [p for p in prose.scan_prose(tokens, self.rel, self.figures, region_names,
                                                plain_numbers) if p.blocking]
        if blocking:
            raise BuildError("\n".join(map(str, blocking)))
        for item in prose.walk(tokens):
            token = item.token
            if token.type in ("math_inline", "math_block"):
                display = "block" if token.type == "math_block" else "inline"
                try:
                    self.mathml[id(token)] = to_mathml(token.content, display)
                except Exception as err:  # latex2mathml raises many kinds; all mean bad LaTeX
                    raise BuildError(f"{self.rel}:{item.line}: LaTeX {token.content!r} does not "
                                     f"convert to MathML: {err}") from None

    def fail(self, message: str):
        # Only reached if prepare() let something through; its messages carry the lines.
        raise BuildError(f"{self.rel}: {message}")

    def install(self, md) -> None:
        # markdown-it binds a rule to its renderer (first argument); ours live on this object.
        for name, rule in (("directive", self.directive), ("figure_ref", self.figure_ref),
                           ("math_inline", self.math), ("math_block", self.math),
                           ("heading_open", self.heading_open)):
            md.add_render_rule(name, lambda _renderer, *args, rule=rule: rule(*args))

    def directive(self, tokens, idx, options, env) -> str:
        token = tokens[idx]
        if m := prose.INCLUDE.fullmatch(token.content):
            file, name = m.groups()
            region = self.regions.get(file, {}).get(name)
            if region is None:
                self.fail(f"include {file}#{name} does not resolve (see `python -m site_render "
                          "check`)")
            return code_panel(file, region, self.folds.get((file, name))) + "\n"
        if (m := prose.PANEL.fullmatch(token.content)) and m.group(1) in self.panels:
            return self.panels[m.group(1)] + "\n"
        if m := prose.FOLD.fullmatch(token.content):
            return outcome_fold(m.group(1), m.group(2))
        if prose.ENDFOLD.fullmatch(token.content):
            return "</div></details>\n"
        self.fail(f"unknown directive {token.content!r}")

    def figure_ref(self, tokens, idx, options, env) -> str:
        token = tokens[idx]
        if claim := CLAIM.fullmatch(token.content.strip()):  # checked by `check`, not shown
            return f'<span class="claim" data-claim="{escape(claim.group(1))}"></span>'
        try:
            value, fmt = prose.resolve_ref(token.content, self.figures)
        except ValueError as err:
            self.fail(str(err))
        source = token.content.strip("{} ").split("|")[0].strip()
        return (f'<span class="fig" data-source="{escape(source)}">'
                f'{escape(prose.format_value(value, fmt))}</span>')

    def math(self, tokens, idx, options, env) -> str:
        token = tokens[idx]
        mathml = self.mathml[id(token)]
        return _display(mathml) if token.type == "math_block" else mathml

    def heading_open(self, tokens, idx, options, env) -> str:
        token = tokens[idx]
        return f'<{token.tag} id="{_slug(tokens[idx + 1].content)}">'


def _render_markdown(md, text: str) -> Markup:
    """Exercise text (written elsewhere): math converted, any failure shown as plain text."""
    try:
        return Markup(md.render(text))
    except Exception:
        return Markup(f"<p>{escape(text)}</p>")


def _plain_math(tokens, idx, options, env) -> str:
    """Math in exercise text: converted on the fly; LaTeX that does not convert shows as code."""
    token = tokens[idx]
    block = token.type == "math_block"
    try:
        mathml = to_mathml(token.content, "block" if block else "inline")
    except Exception:
        mathml = f"<code>{escape(token.content)}</code>"
    return _display(mathml) if block else mathml


def _display(mathml: str) -> str:
    """Display math in its own box. A phone-width column scrolls a wide equation sideways (the
    box shows a shadow on the side with more to see) rather than shrinking it to an unreadable
    size."""
    return f'<div class="math">{mathml}</div>\n'


def _exercise_html(views: list[ExerciseView], plain_md, times: dict | None = None) -> list[dict]:
    out = []
    for v in views:
        minutes, why = (times or {}).get(v.id, (None, ""))
        out.append({"view": v, "prompt": _render_markdown(plain_md, v.prompt),
                    "minutes": minutes, "minutes_why": why,
                    "hint": _render_markdown(plain_md, v.hint) if v.hint else "",
                    "choices": [(key, Markup(plain_md.renderInline(text)))
                                for key, text in v.choices]})
    return out


def build(root: Path = ROOT, out_dir: Path | None = None) -> BuildResult:
    """Render the page; BuildError if it cannot be. Drift found by the checks does not stop the
    build, it is listed in a banner at the top of the page and returned as warnings."""
    try:
        chapter = load_chapter(root)
        regions = current_regions(chapter)
        figures = {name: load_figure(chapter, name) for name in chapter.figure_names}
        rows = {r.tier: r for r in read_wallclock(chapter)}
        prose_rel = chapter.rel("prose")
        text = chapter.path(prose_rel).read_text(encoding="utf-8")
    except (ChapterError, RegionError, OSError) as err:
        raise BuildError(str(err)) from None
    meta = chapter.meta
    views, exercise_error = load_exercises(root)
    plain_md = prose.make_markdown(chapter_syntax=False, highlight=_highlight)
    for name in ("math_inline", "math_block"):
        plain_md.add_render_rule(name, lambda _renderer, *args: _plain_math(*args))
    panel_html = {}
    for name, figure, render in (("ring", "ring", panels.ring_panel),
                                 ("pusht", "pusht", panels.pusht_panel),
                                 ("ring_seeds", "ring", panels.ring_seeds_panel),
                                 ("results", "pusht", panels.results_panel)):
        try:
            panel_html[name] = render(figures[figure])
        except (KeyError, IndexError, TypeError, ValueError) as err:
            raise BuildError(f"{chapter.figure_rel(figure)}: not the shape the {name} panel reads "
                             f"({type(err).__name__}: {err}): re-run "
                             f"`{meta['figures']['command']}`") from None
    panel_html |= {
        "wallclock": panels.wallclock_panel(meta["wallclock"]["tiers"], rows,
                                            meta["wallclock"]["measure"]),
        "objectives": panels.objectives_panel(meta.get("objectives", [])),
        "reading": panels.reading_panel(meta["reading"]),
        "prerequisites": panels.prerequisites_panel(meta.get("prerequisites", [])),
    }
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES),
                             autoescape=True, undefined=jinja2.StrictUndefined)
    # With a predictions panel in the prose, the predict-then-run cards stand there (asked
    # before anything on the page states their outcome) and the exercises panel points up at
    # them; without one, every card is in the exercises panel.
    cards = _exercise_html(views, plain_md, learner_minutes(chapter, views))
    md = prose.make_markdown(highlight=_highlight)
    tokens = md.parse(text)
    asked_first = question_line(tokens)[1] == "predictions"
    predicts = [c for c in cards if c["view"].is_predict] if asked_first else []
    template = env.get_template("exercises.html.j2")
    panel_html["predictions"] = Markup(template.render(
        exercises=predicts, pointers=[], note="", panel="predictions")) if predicts else Markup()
    panel_html["exercises"] = Markup(template.render(
        exercises=[c for c in cards if c not in predicts], pointers=[c["view"] for c in predicts],
        note=exercise_error, panel="exercises"))
    folds, fold_problems = answers.folds(meta, regions,
                                         None if exercise_error else [v.id for v in views])
    if fold_problems:
        raise BuildError("\n".join(map(str, fold_problems)))
    renderer = _Renderer(prose_rel, figures, {f: {r.name: r for r in found}
                                              for f, found in regions.items()}, panel_html,
                         folds)
    renderer.install(md)
    renderer.prepare(tokens, {f: [r.name for r in found] for f, found in regions.items()},
                     set(meta.get("prose", {}).get("plain_numbers", [])))
    body = Markup(md.renderer.render(tokens, md.options, {}))
    toc = [(_slug(tokens[i + 1].content), tokens[i + 1].content)
           for i, t in enumerate(tokens) if t.type == "heading_open" and t.tag == "h2"]
    warnings = [str(p) for p in run_checks(root)]
    if exercise_error:
        warnings.append(exercise_error)
    try:
        ledger = read_ledger(chapter)
    except ChapterError:
        ledger = {}
    try:
        font_css, font_sha = mathfont.font_face(re.findall(r"<math\b.*?</math>", body, re.S))
    except mathfont.MathFontError as err:
        raise BuildError(f"math font: {err}") from None
    html = env.get_template("page.html.j2").render(
        meta=meta, body=body, toc=toc, warnings=warnings, short=SHORT,
        font={"family": mathfont.FAMILY, "file": mathfont.FONT_FILE, "package": mathfont.PACKAGE,
              "sha256": font_sha},
        ledger_table=panels.wallclock_ledger(meta["wallclock"]["tiers"], rows,
                                             meta["wallclock"]["measure"]),
        reviews=[(v.id, v.title, v.status, (v.draft_note or {}).get("generator", ""))
                 for v in views],
        regions=[(rel, r, ledger.get(rel, {}).get(r.name) == r.sha256)
                 for rel, found in regions.items() for r in found],
        figures=[(chapter.figure_rel(n), figures[n]["provenance"]) for n in chapter.figure_names],
        css=Markup(font_css + (TEMPLATES / "page.css").read_text() +
                   FORMATTER.get_style_defs(".hl")),
        head_js=Markup((TEMPLATES / "head.js").read_text()),
        js=Markup((TEMPLATES / "page.js").read_text()))
    out_dir = out_dir or root / "build" / "site"
    path = out_dir / "index.html"
    write_text_atomic(path, html)
    return BuildResult(path, warnings)
