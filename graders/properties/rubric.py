"""Points for understanding: an exercise's rubric turns its checks into points.

A code exercise declares, in its metadata, `EXERCISE["rubric"]`: a list of items, each one
named piece of understanding with its points, the checks (property keys of its grader) that
show it, and the items it builds on:

    {"item": "forward_process", "title": "...", "points": 4,
     "checks": ["agrees_with_reference", "unit_power"], "needs": [],
     "why": "what this item shows the learner understood, and why it is worth its points"}

An item is earned when every one of its checks passes and every item it needs is earned. So a
check that holds for many wrong functions (leaves its inputs unchanged, returns a tensor) earns
nothing on its own: the item that holds it needs the item that shows the formula. A
half-right answer earns the items it got right. An exercise without a rubric (a drafted one)
gets one item per check, with equal shares.
"""

from __future__ import annotations

import dataclasses
from typing import Any


class RubricError(ValueError):
    """The rubric does not fit its grader (a problem of the exercise, not of the learner)."""


@dataclasses.dataclass(frozen=True)
class Item:
    key: str
    title: str
    points: float
    checks: tuple[str, ...]
    needs: tuple[str, ...] = ()
    why: str = ""


# Parsed rubrics by definition: a grading asks for its exercise's rubric once per result and
# the Gradescope runner again per test, and the same exercise id can carry another rubric under
# another root (a test's copy, a class's harness), so the key is the definition itself.
_PARSED: dict[tuple[str, tuple[tuple[str, str], ...], float], tuple[Item, ...]] = {}


def items(meta: dict[str, Any], check_titles: dict[str, str], points: float) -> list[Item]:
    """The exercise's rubric, checked against its grader's checks (key -> title); parsed once
    per definition (the rubric literal, the checks and the points), a fresh list each call."""
    declared = meta.get("rubric")
    key = (repr(declared), tuple(check_titles.items()), float(points))
    if key not in _PARSED:
        _PARSED[key] = tuple(_parse(declared, check_titles, float(points)))
    return list(_PARSED[key])


def _parse(declared: Any, check_titles: dict[str, str], points: float) -> list[Item]:
    if declared is None:
        share = points / len(check_titles)
        return [Item(key, title, share, (key,)) for key, title in check_titles.items()]
    if not isinstance(declared, list) or not declared:
        raise RubricError("EXERCISE['rubric'] must be a non-empty list of items")
    found: list[Item] = []
    for entry in declared:
        if not isinstance(entry, dict):
            raise RubricError("each rubric item must be a dict")
        unknown = set(entry) - {"item", "title", "points", "checks", "needs", "why"}
        if unknown:
            raise RubricError(f"rubric item {entry.get('item')!r}: unknown keys {sorted(unknown)}")
        key, title = entry.get("item"), entry.get("title")
        value, checks = entry.get("points"), entry.get("checks")
        needs = entry.get("needs", [])
        if not (isinstance(key, str) and isinstance(title, str) and title
                and isinstance(value, (int, float)) and value > 0
                and isinstance(checks, list) and checks and isinstance(needs, list)):
            raise RubricError(f"rubric item {key!r} needs an item key, a title, positive "
                              "points and a non-empty list of checks")
        missing = [c for c in checks if c not in check_titles]
        if missing:
            raise RubricError(f"rubric item {key!r} names checks its grader does not have: "
                              f"{', '.join(map(str, missing))}")
        earlier = {i.key for i in found}
        if any(n not in earlier for n in needs):
            raise RubricError(f"rubric item {key!r} needs items that are not listed before it")
        found.append(Item(key, title, float(value), tuple(checks), tuple(needs),
                          str(entry.get("why", ""))))
    uncovered = [k for k in check_titles if not any(k in i.checks for i in found)]
    if uncovered:
        raise RubricError(f"checks no rubric item counts: {', '.join(uncovered)}")
    total = sum(i.points for i in found)
    if abs(total - points) > 1e-9:
        raise RubricError(f"the rubric's points add up to {total:g}, the exercise's to "
                          f"{points:g}")
    return found


def earned(rubric: list[Item], outputs: dict[str, str | None]) -> list[tuple[Item, bool, str]]:
    """Each item, whether it is earned, and why not: `outputs` maps each check's key to None
    (it passed) or its failure text (a check missing from it failed)."""
    done: set[str] = set()
    graded = []
    for item in rubric:
        failing = [outputs.get(key) or key for key in item.checks
                   if outputs.get(key, "") is not None]
        lacking = [n for n in item.needs if n not in done]
        ok = not failing and not lacking
        if ok:
            done.add(item.key)
        why = "\n".join(failing)
        if lacking and not failing:
            titles = {i.key: i.title for i in rubric}
            why = "counts once this is right: " + "; ".join(titles[n] for n in lacking)
        graded.append((item, ok, why))
    return graded
