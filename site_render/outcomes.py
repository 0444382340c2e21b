"""Predictions before answers: what the page states about a predict-then-run exercise's outcome
stays out of sight until the learner has committed.

chapter.toml declares, per exercise, what states its outcome:

    [[predictions]]
    exercise = "ex2"
    outcomes = ["ring.**.diffusion.steps_2.ring_hit"]   # figure paths: * one key, ** any keys
    panels = ["ring", "ring_seeds"]                     # panels that show it

The exercise's question is on the page where `{{#panel predictions}}` stands (or, without that
panel, `{{#panel exercises}}`). Every figure reference matching one of `outcomes`, every claim
marker whose predicates read such a path, and every listed panel must come after the question
and inside a fold `{{#fold EX: TITLE}} ... {{#endfold}}` that names the exercise: a closed
<details>, so the page states nothing until the learner opens it, with or without JavaScript.
"""

from __future__ import annotations

import dataclasses
from fnmatch import fnmatchcase

from markdown_it.token import Token

from site_render.claims import CLAIM, PredicateError, parse_predicate
from site_render.prose import FOLD, PANEL, PANELS, REF, Problem, walk

TOML = "chapter/chapter.toml"


@dataclasses.dataclass(frozen=True)
class Declared:
    exercise: str
    outcomes: tuple[str, ...]
    panels: tuple[str, ...]

    def matches(self, path: str) -> bool:
        return any(_matches(p.split("."), path.split(".")) for p in self.outcomes)


def _matches(pattern: list[str], path: list[str]) -> bool:
    """A dotted path against a pattern: `*` in a key matches within that key, a key `**` any
    number of keys (none included)."""
    if not pattern:
        return not path
    if pattern[0] == "**":
        return _matches(pattern[1:], path) or (bool(path) and _matches(pattern, path[1:]))
    return bool(path) and fnmatchcase(path[0], pattern[0]) and _matches(pattern[1:], path[1:])


def declared(meta: dict, toml_text: str = "") -> tuple[list[Declared], list[Problem]]:
    """The `[[predictions]]` entries, and a problem for each malformed one."""
    out, problems = [], []
    lines = toml_text.splitlines()
    for i, spec in enumerate(meta.get("predictions", []), start=1):
        exercise = spec.get("exercise") if isinstance(spec, dict) else None
        line = next((n for n, text in enumerate(lines, start=1)
                     if exercise and text.strip() == f'exercise = "{exercise}"'
                     and n > 1 and lines[n - 2].strip() == "[[predictions]]"), 0)
        where = f"[[predictions]] entry {i}"
        outcomes = spec.get("outcomes", []) if isinstance(spec, dict) else None
        panels = spec.get("panels", []) if isinstance(spec, dict) else None
        if not isinstance(exercise, str) or not isinstance(outcomes, list) or \
                not isinstance(panels, list) or \
                not all(isinstance(x, str) for x in [*outcomes, *panels]):
            problems.append(Problem(TOML, line, f"{where}: needs exercise (an id), outcomes "
                                    "(figure paths) and panels (panel names), all strings"))
            continue
        unknown = [p for p in panels if p not in PANELS]
        if unknown:
            problems.append(Problem(TOML, line, f"{where}: no panel {', '.join(unknown)} "
                                    f"(panels: {', '.join(PANELS)})"))
        out.append(Declared(exercise, tuple(outcomes), tuple(panels)))
    return out, problems


def question_line(tokens: list[Token]) -> tuple[int | None, str]:
    """(line, panel name) where the page asks the predict-then-run questions."""
    found = {}
    for item in walk(tokens):
        if item.token.type == "directive" and (m := PANEL.fullmatch(item.token.content)):
            found.setdefault(m.group(1), item.line)
    for name in ("predictions", "exercises"):
        if name in found:
            return found[name], name
    return None, ""


def _claim_paths(meta: dict, claim_id: str) -> list[str]:
    spec = meta.get("claims", {}).get(claim_id)
    holds = spec.get("holds", []) if isinstance(spec, dict) else []
    paths: list[str] = []
    for text in holds if isinstance(holds, list) else []:
        try:
            paths += parse_predicate(str(text)).paths
        except PredicateError:
            continue  # site_render.claims reports it
    return paths


def _stated(token: Token, meta: dict) -> tuple[str, list[str], str | None] | None:
    """(how the problem names it, the figure paths it states, the panel it is) of a token that
    can state an outcome, else None."""
    content = token.content.strip()
    if token.type == "directive" and (m := PANEL.fullmatch(content)):
        return f"the {m.group(1)} panel", [], m.group(1)
    if token.type != "figure_ref":
        return None
    if claim := CLAIM.fullmatch(content):
        return f"the claim {content}", _claim_paths(meta, claim.group(1)), None
    if ref := REF.fullmatch(content):
        return f"{{{{ {ref.group(1)}{ref.group(2)} }}}}", [ref.group(1) + ref.group(2)], None
    return None


def check_outcomes(meta: dict, tokens: list[Token], rel: str, toml_text: str = "",
                   predict_ids: list[str] | None = None) -> list[Problem]:
    """Every stated outcome of a declared exercise after its question and inside a fold naming
    it; every fold naming predict-then-run exercises whose questions come before it.
    `predict_ids`: the page's predict-then-run exercises (None: unknown, not checked)."""
    entries, problems = declared(meta, toml_text)
    asked, asked_in = question_line(tokens)
    where_asked = f"the {asked_in} panel, line {asked}" if asked else "nowhere on the page"
    if predict_ids is not None:
        for entry in entries:
            if entry.exercise not in predict_ids:
                problems.append(Problem(TOML, 0, (
                    f"[[predictions]] {entry.exercise}: not a predict-then-run exercise of "
                    f"exercises/ ({', '.join(predict_ids) or 'there are none'})")))
    fold: tuple[int, set[str]] | None = None  # (line, exercises) of the fold we are in
    for item in walk(tokens):
        token, line = item.token, item.line
        if token.type == "directive" and (m := FOLD.fullmatch(token.content.strip())):
            names = {n.strip() for n in m.group(1).split(",")}
            fold = (line, names)
            for name in sorted(names):
                if predict_ids is not None and name not in predict_ids:
                    problems.append(Problem(rel, line, (
                        f"this fold names {name}, which is not a predict-then-run exercise of "
                        f"exercises/ ({', '.join(predict_ids) or 'there are none'})")))
                elif asked is None or line < asked:
                    problems.append(Problem(rel, line, (
                        f"this fold of {name}'s outcome comes before its question "
                        f"({where_asked}): ask first, then fold the answer")))
            continue
        if token.type == "directive" and token.content.strip().startswith("{{#endfold"):
            fold = None
            continue
        if token.type == "directive" and token.content.strip() == "{{#panel predictions}}" \
                and line != asked:
            problems.append(Problem(rel, line, (
                f"a second predictions panel (the first is at line {asked}): each question is "
                "asked once, its card's id is the exercise's link target")))
        stated = _stated(token, meta)
        if stated is None:
            continue
        what, paths, panel = stated
        for entry in entries:
            if not (panel in entry.panels or any(entry.matches(p) for p in paths)):
                continue
            ex = entry.exercise
            if asked is None or line < asked:
                problems.append(Problem(rel, line, (
                    f"{what} states the outcome of {ex} before its question ({where_asked}): "
                    f"a learner reads it before predicting. Move it after the question, inside "
                    f"{{{{#fold {ex}: ...}}}} ... {{{{#endfold}}}}")))
            elif fold is None:
                problems.append(Problem(rel, line, (
                    f"{what} states the outcome of {ex} outside a fold: put it inside "
                    f"{{{{#fold {ex}: ...}}}} ... {{{{#endfold}}}}, closed until the learner "
                    "has predicted")))
            elif ex not in fold[1]:
                problems.append(Problem(rel, line, (
                    f"{what} states the outcome of {ex} inside the fold of line {fold[0]}, "
                    f"which names only {', '.join(sorted(fold[1]))}: add {ex} to it")))
    return problems
