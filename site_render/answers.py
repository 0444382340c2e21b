"""Which lines of a code region answer an exercise. Declared in one place, chapter.toml
`[[answers]]` (exercise, region, function); the code panel shows those lines folded behind a
closed `<details>` that names the exercise. The fingerprint and the include still cover the
whole region: folding changes how the lines are shown, never which lines are there."""

from __future__ import annotations

import ast
import dataclasses

from site_render.prose import Problem
from site_render.regions import Region


@dataclasses.dataclass(frozen=True)
class Fold:
    exercise: str
    function: str
    first: int      # 0-based index of the first folded line in the region body
    last: int       # 0-based index of the last folded line (inclusive)
    signature: str  # the def line, shown in the fold's summary

    def file_lines(self, region: Region) -> tuple[int, int]:
        return region.first_line + self.first, region.first_line + self.last


def _function_span(region: Region, name: str) -> tuple[int, int, str] | None:
    """(first, last, def line) of a top-level definition; None if absent; SyntaxError if the
    region does not parse on its own."""
    tree = ast.parse(region.body)
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and \
                node.name == name:
            first = min([node.lineno] + [d.lineno for d in node.decorator_list]) - 1
            line = region.body.splitlines()[node.lineno - 1].strip()
            return first, node.end_lineno - 1, line.rstrip(":")
    return None


def folds(meta: dict, regions: dict[str, list[Region]],
          exercises: list[str] | None) -> tuple[dict[tuple[str, str], list[Fold]],
                                                list[Problem]]:
    """The folds of every region, keyed by (file, region name), and a problem for each
    declaration that does not resolve."""
    out: dict[tuple[str, str], list[Fold]] = {}
    problems: list[Problem] = []
    rel = "chapter/chapter.toml"
    known = set(exercises or ())  # None: the exercises could not be read (reported elsewhere)
    for i, spec in enumerate(meta.get("answers", []), start=1):
        where = f"[[answers]] entry {i}"
        if not isinstance(spec, dict) or not all(isinstance(spec.get(k), str) for k in
                                                 ("exercise", "region", "function")):
            problems.append(Problem(rel, 0, f"{where}: needs exercise, region "
                                    "(FILE#REGION) and function, all strings"))
            continue
        exercise, target, function = spec["exercise"], spec["region"], spec["function"]
        if exercises is not None and exercise not in known:
            problems.append(Problem(rel, 0, f"{where}: exercise {exercise!r} is not one of "
                                    f"exercises/ ({', '.join(sorted(known))})"))
        file, _, name = target.partition("#")
        if file not in regions:
            problems.append(Problem(rel, 0, f"{where}: {file} is not a file listed in [code] "
                                    "regions"))
            continue
        region = next((r for r in regions[file] if r.name == name), None)
        if region is None:
            problems.append(Problem(rel, 0, f"{where}: {file} has no region {name!r}"))
            continue
        try:
            span = _function_span(region, function)
        except SyntaxError as err:
            problems.append(Problem(rel, 0, (
                f"{where}: {target} does not parse as Python on its own (line "
                f"{region.first_line + (err.lineno or 1) - 1} of {file}: {err.msg}), so the "
                f"lines that answer {exercise} cannot be found")))
            continue
        if span is None:
            problems.append(Problem(rel, 0, (
                f"{where}: no top-level def or class {function!r} in {target} (the lines that "
                f"answer {exercise} must be one whole definition)")))
            continue
        fold = Fold(exercise, function, *span)
        taken = out.setdefault((file, name), [])
        if any(not (fold.last < f.first or fold.first > f.last) for f in taken):
            problems.append(Problem(rel, 0, f"{where}: {function!r} overlaps another fold"))
            continue
        taken.append(fold)
    for found in out.values():
        found.sort(key=lambda f: f.first)
    return out, problems
