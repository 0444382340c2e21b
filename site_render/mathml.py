"""LaTeX to MathML for the page: latex2mathml, then the few repairs its output needs to render
as a reader expects in a MathML Core browser (Chromium) with the page's math font.

- Norms. `\\lVert y - c \\rVert^2` comes out as two loose `<mo>‖</mo>`, the closing one the
  base of the square's `<msup>`: the browser stretches the first to the height of the whole
  row and leaves the second small. Each `\\lVert ... \\rVert` is therefore written as
  `\\left\\lVert ... \\right\\rVert`, one `<mrow>` fenced by a matching pair (the square then
  applies to the whole norm, as in print), both bars at text size as TeX sets a bare
  `\\lVert`; only an authored `\\left\\lVert` asks them to grow.
- `\\sim` comes out as an identifier `<mi>~</mi>` set tight against its neighbours; it is the
  relation U+223C, an `<mo>` that gets a relation's spacing from the operator dictionary.
- Accents: the spacing ASCII ^ and ~ become the modifier letters, marked as accents, so the
  browser centres them with the font's top-accent attachment instead of setting them as a
  raised character beside the base.
"""

from __future__ import annotations

import re

import latex2mathml.converter

_ACCENTS = {"&#x0005E;": "&#x002C6;", "&#x0007E;": "&#x002DC;"}  # ^ ~ as accents: ˆ ˜
_TOKEN = re.compile(r"\\[A-Za-z]+\s*|\\.|[{}]|[^\\{}]+")
_SIZING = re.compile(r"\\(?:left|right|[bB]igg?[lrm]?)\s*")


def fence_norms(tex: str) -> str:
    """Each bare `\\lVert ... \\rVert` pair, at the same brace depth, as
    `\\left\\lVert ... \\right\\rVert`; a bar sized by its author (`\\bigl\\lVert`) or left
    without a partner stays as written."""
    out: list[str] = []
    opened: list[tuple[int, int]] = []  # (index in out, brace depth) of bare \lVert
    depth = 0
    for token in _TOKEN.findall(tex):
        word = token.rstrip()
        sized = bool(out) and _SIZING.fullmatch(out[-1]) is not None
        if token == "{":
            depth += 1
        elif token == "}":
            depth -= 1
            opened = [(i, d) for i, d in opened if d <= depth]
        elif word == "\\lVert" and not sized:
            opened.append((len(out), depth))
        elif word == "\\rVert" and not sized and opened and opened[-1][1] == depth:
            first, _ = opened.pop()
            out[first] = "\\left\\lVert "
            token = "\\right\\rVert "
        out.append(token)
    return "".join(out)


def tidy_mathml(mathml: str) -> str:
    """latex2mathml's output repaired: accents as math accents, `~` as the relation ∼."""
    def accent(match: re.Match) -> str:
        opening, base, mo_attrs, char = match.groups()
        if "accent=" not in opening:
            opening = opening[:-1] + ' accent="true">'
        return f'{opening}{base}<mo{mo_attrs}>{_ACCENTS.get(char, char)}</mo></mover>'
    mathml = re.sub(r'(<mover[^>]*>)(<mi>[^<]*</mi>|<mrow><mi>[^<]*</mi></mrow>)'
                    r'<mo([^>]*)>(&#x0005E;|&#x0007E;|&#x000AF;)</mo></mover>', accent, mathml)
    # \sim: an identifier "~" outside any accent is the tilde operator, a relation.
    return mathml.replace("<mi>&#x0007E;</mi>", "<mo>&#x0223C;</mo>")


_STRETCHED_NORM = re.compile(
    r'<mo stretchy="true" fence="true" form="(prefix|postfix)">&#x02016;</mo>')


def _unstretch_norms(mathml: str) -> str:
    """A bare \\lVert is the text-size bar in TeX; only \\left\\lVert asks it to grow."""
    return _STRETCHED_NORM.sub(r'<mo stretchy="false" fence="true" form="\1">&#x02016;</mo>',
                               mathml)


def to_mathml(tex: str, display: str = "inline") -> str:
    """MathML for `tex` (display "inline" or "block"); raises what latex2mathml raises on
    LaTeX it cannot read."""
    fenced = fence_norms(tex)
    mathml = latex2mathml.converter.convert(fenced, display=display)
    if fenced != tex and not re.search(r"\\left\s*\\lVert", tex):
        mathml = _unstretch_norms(mathml)  # only norms this module fenced
    return tidy_mathml(mathml)
