"""The chapter's Markdown dialect: CommonMark (+ tables) with three additions, parsed by one
markdown-it instance so that `check` and `build` see exactly the same structure.

- `{{#include reference/diffusion.py#core}}` on a line of its own: a code panel of that region.
- `{{#panel ring}}` on a line of its own: one of the page's generated panels (PANELS).
- `{{ ring.diffusion.steps_100.ring_hit | pct }}` inline: a value from the figure data.
- `$...$` and `$$...$$`: LaTeX, converted to MathML at build time (no JavaScript).
- `{{#fold ex1, ex2: TITLE}}` ... `{{#endfold}}`, each on a line of its own: the blocks between
  sit in a closed <details> that says it states those exercises' outcomes (site_render.outcomes
  checks that every outcome the page states is inside one, after the exercise's question).
Raw HTML is not allowed (it is shown escaped).
"""

from __future__ import annotations

import dataclasses
import re

from markdown_it import MarkdownIt
from markdown_it.rules_block import StateBlock
from markdown_it.rules_inline import StateInline
from markdown_it.token import Token

PANELS = ("objectives", "prerequisites", "ring", "ring_seeds", "pusht", "results",
          "wallclock", "predictions", "exercises", "reading")
INCLUDE = re.compile(r"\{\{#include\s+([^\s#{}]+)#([a-z0-9_]+)\s*\}\}")
PANEL = re.compile(r"\{\{#panel\s+([a-z0-9_]+)\s*\}\}")
FOLD = re.compile(r"\{\{#fold\s+(ex\d+(?:\s*,\s*ex\d+)*)\s*(?::\s*([^{}]*?))?\s*\}\}")
ENDFOLD = re.compile(r"\{\{#endfold\s*\}\}")
REF = re.compile(r"\{\{\s*([a-z][a-z0-9_]*)((?:\.[a-z0-9_]+)+)\s*(?:\|\s*([a-z0-9_]+)\s*)?\}\}")
CLAIM_MARK = re.compile(r"\{\{\s*claim:\s*[a-z0-9_]+\s*\}\}")
FORMATS = ("pct", "pct1", "f1", "f2", "f3", "int", "range_pct", "range_f2", "range_int",
           "text")
RANGES = ("range_pct", "range_f2", "range_int")
# Numbers that read as measurements when typed into prose by hand.
MEASURED_LOOKING = re.compile(
    r"(?<!\w)(?<!\d\.)(\d+(?:\.\d+)?\s*%"                            # 25 %, 0.5%
    r"|\d+(?:\.\d+)?\s*(?:ms|s|sec|seconds?|min|minutes?|h|hours?)\b"  # 3 s, 4 min
    r"|\d+/\d+"                                                         # 8/8
    r"|\d+\.\d+)(?!\w|\.\d)")                                           # 0.97 (and 0.97.)
# The same inside LaTeX: a decimal, a percentage (95\%) or a fraction typed as a/b. Whole
# numbers (T, 2, 10^{-6}) are not refused; a decimal must be a declared constant of the method.
MATH_MEASURED = re.compile(r"(?<![\w.])(\d+(?:\.\d+)?(?=\s*\\?%)|\d+/\d+|\d+\.\d+)(?![\w.]\d)")


@dataclasses.dataclass(frozen=True)
class Problem:
    file: str
    line: int  # 1-based; 0 when the problem is about the whole file
    message: str
    blocking: bool = True  # False: the page can still be built (a check failure all the same)

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.message}" if self.line else \
            f"{self.file}: {self.message}"


# ---------------------------------------------------------------- parser rules
def _directive_block(state: StateBlock, start: int, end: int, silent: bool) -> bool:
    pos = state.bMarks[start] + state.tShift[start]
    if state.sCount[start] - state.blkIndent >= 4 or not state.src.startswith("{{#", pos):
        return False
    if silent:
        return True
    token = state.push("directive", "", 0)
    token.map = [start, start + 1]
    token.content = state.src[pos:state.eMarks[start]].rstrip()
    state.line = start + 1
    return True


def _math_block(state: StateBlock, start: int, end: int, silent: bool) -> bool:
    pos = state.bMarks[start] + state.tShift[start]
    first = state.src[pos:state.eMarks[start]].strip()
    if state.sCount[start] - state.blkIndent >= 4 or not first.startswith("$$"):
        return False
    if silent:
        return True
    lines, line = [first[2:]], start
    while not lines[-1].rstrip().endswith("$$") or (line == start and len(first) < 4):
        line += 1
        if line >= end:  # unclosed: keep the rest as math, check reports it
            break
        lines.append(state.src[state.bMarks[line] + state.tShift[line]:state.eMarks[line]])
    body = "\n".join(lines).rstrip()
    closed = body.endswith("$$")
    token = state.push("math_block", "math", 0)
    token.map = [start, line + 1]
    token.content = body[:-2].strip() if closed else body.strip()
    token.meta = {"closed": closed}
    state.line = line + 1
    return True


def _math_inline(state: StateInline, silent: bool) -> bool:
    src, pos = state.src, state.pos
    if src[pos] != "$" or src.startswith("$$", pos) or pos + 1 >= len(src) or \
            src[pos + 1].isspace():
        return False
    close = pos + 1
    while True:  # a closing $ is not escaped, not after a space, not before a digit
        close = src.find("$", close)
        if close < 0:
            return False
        if src[close - 1] not in " \t\n\\" and not src[close + 1:close + 2].isdigit():
            break
        close += 1
    if close == pos + 1:
        return False
    if not silent:
        token = state.push("math_inline", "math", 0)
        token.content = src[pos + 1:close]
        token.meta = {"offset": src.count("\n", 0, pos)}
    state.pos = close + 1
    return True


def _figure_ref(state: StateInline, silent: bool) -> bool:
    src, pos = state.src, state.pos
    if not src.startswith("{{", pos):
        return False
    close = src.find("}}", pos + 2)
    stop = len(src) if close < 0 else close + 2
    if not silent:
        token = state.push("figure_ref", "", 0)
        token.content = src[pos:stop]
        token.meta = {"offset": src.count("\n", 0, pos), "closed": close >= 0}
    state.pos = stop
    return True


def make_markdown(chapter_syntax: bool = True, highlight=None) -> MarkdownIt:
    """The parser. `chapter_syntax=False` (exercise prompts): math only, no directives or refs,
    so text written elsewhere cannot pull figures or code into the page."""
    md = MarkdownIt("commonmark", {"html": False, "highlight": highlight}).enable("table")
    md.block.ruler.before("fence", "math_block", _math_block,
                          {"alt": ["paragraph", "reference", "blockquote", "list"]})
    md.inline.ruler.before("escape", "math_inline", _math_inline)
    if chapter_syntax:
        md.block.ruler.before("fence", "directive", _directive_block,
                              {"alt": ["paragraph", "reference", "blockquote", "list"]})
        md.inline.ruler.before("escape", "figure_ref", _figure_ref)
    return md


# ---------------------------------------------------------------- walking the tokens
@dataclasses.dataclass
class Located:
    token: Token
    line: int  # 1-based source line


def walk(tokens: list[Token]):
    """Every block token and every inline child, with its 1-based source line."""
    for token in tokens:
        base = token.map[0] + 1 if token.map else 0
        yield Located(token, base)
        if token.type == "inline" and token.children:
            breaks = 0
            for child in token.children:
                if child.type in ("softbreak", "hardbreak"):
                    breaks += 1
                offset = child.meta.get("offset", breaks) if child.meta else breaks
                yield Located(child, base + offset)


def resolve_ref(raw: str, figures: dict[str, dict]) -> tuple[object, str]:
    """(value, format) of a template reference; ValueError says what is wrong."""
    match = REF.fullmatch(raw)
    if not match:
        raise ValueError(f"malformed reference {raw!r}: write "
                         "{{ FIGURE.path.to.value | FORMAT }}"
                         f" (FIGURE one of {', '.join(sorted(figures)) or 'none'})")
    name, path, fmt = match.group(1), match.group(2)[1:], match.group(3) or ""
    if name not in figures:
        raise ValueError(f"{raw}: no figure {name!r} (known: {', '.join(sorted(figures))})")
    node: object = figures[name]
    walked = []
    for key in path.split("."):
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):
            node, walked = node[int(key)], walked + [key]
            continue
        if not isinstance(node, dict) or key not in node:
            options = ", ".join(sorted(node)) if isinstance(node, dict) else "none: not an object"
            raise ValueError(f"{raw}: {name}.{'.'.join(walked + [key])} is not in the figure data "
                             f"(keys there: {options}); a stale or mistyped reference")
        node, walked = node[key], walked + [key]
    if fmt and fmt not in FORMATS:
        raise ValueError(f"{raw}: unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    ok = isinstance(node, (int, float, str)) and not isinstance(node, bool) or (
        fmt in RANGES and isinstance(node, list) and len(node) == 2)
    if not ok:
        raise ValueError(f"{raw}: {name}.{path} is a {type(node).__name__}, not a single value")
    format_value(node, fmt)  # raises on a value/format mismatch
    return node, fmt


def format_value(value, fmt: str) -> str:
    nbsp = "\u00a0"
    try:
        if fmt == "pct":
            return f"{value * 100:.0f}{nbsp}%"
        if fmt == "pct1":
            return f"{value * 100:.1f}{nbsp}%"
        if fmt in ("f1", "f2", "f3"):
            return f"{value:.{fmt[1]}f}"
        if fmt == "int":
            if float(value) != int(value):
                raise ValueError(f"{value} is not a whole number")
            return str(int(value))
        if fmt in RANGES:  # [min, max] over seeds (or an interval); one number when they agree
            lo, hi = value
            if fmt == "range_pct":
                lo, hi, unit = f"{lo * 100:.0f}", f"{hi * 100:.0f}", f"{nbsp}%"
            elif fmt == "range_f2":
                lo, hi, unit = f"{lo:.2f}", f"{hi:.2f}", ""
            else:
                lo, hi, unit = format_value(lo, "int"), format_value(hi, "int"), ""
            return f"{lo}{unit}" if lo == hi else f"{lo}\u2013{hi}{unit}"
        if fmt == "text" or isinstance(value, (int, str)):
            return str(value)
        return f"{value:.2f}"
    except (TypeError, ValueError) as err:
        raise ValueError(f"format {fmt or 'default'} does not fit {value!r}: {err}") from None


def scan_prose(tokens: list[Token], rel: str, figures: dict[str, dict],
               region_names: dict[str, list[str] | None],
               plain_numbers: set[str], constants: set[str] | None = None) -> list[Problem]:
    """Everything wrong with the prose: directives that do not resolve, references to figure
    values that do not exist, and measured-looking numbers typed by hand, in the text or inside
    math (where only the declared constants of the method may stand)."""
    constants = constants or set()
    problems = []
    fold_open: int | None = None  # the line of the fold we are in
    for item in walk(tokens):
        token, line = item.token, item.line
        if token.type == "directive":
            problems += _check_directive(token.content, rel, line, region_names)
            is_fold = FOLD.fullmatch(token.content) or ENDFOLD.fullmatch(token.content)
            if is_fold and token.level:
                # Inside a quote or a list item the browser would end the <details> with that
                # block, and what follows would show unfolded.
                problems.append(Problem(rel, line, f"{token.content}: a fold opens and closes "
                                        "at the top level of the prose, not inside a quote or "
                                        "a list"))
            if FOLD.fullmatch(token.content):
                if fold_open is not None:
                    problems.append(Problem(rel, line, "a fold inside the fold opened at line "
                                            f"{fold_open}: close that one first "
                                            "({{#endfold})"))
                fold_open = line
            elif ENDFOLD.fullmatch(token.content):
                if fold_open is None:
                    problems.append(Problem(rel, line, "{{#endfold}} without a {{#fold ...}} "
                                            "before it"))
                fold_open = None
        elif token.type == "figure_ref":
            if CLAIM_MARK.fullmatch(token.content.strip()):
                continue  # a claim marker: site_render.claims checks it
            if not token.meta["closed"]:
                problems.append(Problem(rel, line, f"unclosed '{{{{' in {token.content[:40]!r}"))
            elif token.content.startswith("{{#"):
                problems.append(Problem(rel, line, f"{token.content}: a directive must stand on a "
                                        "line of its own, with blank lines around it"))
            else:
                try:
                    resolve_ref(token.content, figures)
                except ValueError as err:
                    problems.append(Problem(rel, line, str(err)))
        elif token.type in ("math_block", "math_inline"):
            if token.type == "math_block" and not token.meta["closed"]:
                problems.append(Problem(rel, line, "display math opened with $$ is never closed"))
            for match in MATH_MEASURED.finditer(token.content):
                if match.group(1) not in constants:
                    problems.append(Problem(rel, line, (
                        f"{match.group(1)!r} inside math ${token.content.strip()[:50]}$ reads "
                        "as a measurement: take it from the figure data ({{ ring.… }}), or, if "
                        "it is a constant of the method, declare it in chapter.toml "
                        "[[constants]] with the code that defines it"), blocking=False))
        elif token.type == "text":
            for match in MEASURED_LOOKING.finditer(token.content):
                if match.group(1) not in plain_numbers:
                    problems.append(Problem(rel, line, (
                        f"{match.group(1)!r} looks like a measured number typed by hand: take it "
                        "from the figure data ({{ ring.… }} / {{ pusht.… }}); a constant of the "
                        "method goes in math ($0.999$) or code (`0.999`)"), blocking=False))
    if fold_open is not None:
        problems.append(Problem(rel, fold_open, "this fold is never closed: end it with "
                                "{{#endfold}} on a line of its own"))
    return problems


def scan_plain_text(text: str, rel: str, where: str, plain_numbers: set[str]) -> list[Problem]:
    """Hand-typed measurements in text that is not Markdown (chapter.toml's objectives...)."""
    return [Problem(rel, 0, f"{where}: {m.group(1)!r} looks like a measured number typed by "
                    "hand; the page's measured numbers come from the figure data", blocking=False)
            for m in MEASURED_LOOKING.finditer(text) if m.group(1) not in plain_numbers]


def _check_directive(text: str, rel: str, line: int,
                     region_names: dict[str, list[str] | None]) -> list[Problem]:
    include, panel = INCLUDE.fullmatch(text), PANEL.fullmatch(text)
    if FOLD.fullmatch(text) or ENDFOLD.fullmatch(text):
        return []
    if include:
        file, region = include.groups()
        if file not in region_names:
            return [Problem(rel, line, f"include of {file}: only files listed in chapter.toml "
                            f"[code] regions can be included ({', '.join(region_names)})")]
        if region_names[file] is None:  # its layout error is reported already
            return []
        if region not in region_names[file]:
            return [Problem(rel, line, f"include {file}#{region}: {file} has no region "
                            f"{region!r} (its regions: {', '.join(region_names[file])})")]
        return []
    if panel:
        if panel.group(1) not in PANELS:
            return [Problem(rel, line, f"unknown panel {panel.group(1)!r} "
                            f"(panels: {', '.join(PANELS)})")]
        return []
    return [Problem(rel, line, f"malformed directive {text!r}: write "
                    "{{#include FILE#REGION}}, {{#panel NAME}}, {{#fold ex1, ex2: TITLE}} or "
                    "{{#endfold}}")]
